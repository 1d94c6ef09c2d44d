//! The orifice profiles: downward velocity v(r) and solid fraction phi(r) across the
//! orifice with their standard errors and the self-similar fits of Janda et al. (2012).

use super::{pad, plot_err, range};
use crate::analysis::orifice::{Profiles, SelfSimilarFit};
use crate::error::Result;
use plotters::prelude::*;
use std::path::Path;

pub const ORIFICE_SVG: &str = "orifice.svg";

/// Draws `out_dir/orifice.svg`; returns its file name.
pub fn orifice_profiles(
    out_dir: &Path,
    p: &Profiles,
    orifice_radius: f64,
    velocity_fit: Option<&SelfSimilarFit>,
    solid_fraction_fit: Option<&SelfSimilarFit>,
) -> Result<String> {
    let path = out_dir.join(ORIFICE_SVG);
    draw(&path, p, orifice_radius, velocity_fit, solid_fraction_fit)
        .map_err(|e| plot_err(&path, e))?;
    Ok(ORIFICE_SVG.to_string())
}

fn draw(
    path: &Path,
    p: &Profiles,
    r0: f64,
    velocity_fit: Option<&SelfSimilarFit>,
    solid_fraction_fit: Option<&SelfSimilarFit>,
) -> std::result::Result<(), String> {
    let root = SVGBackend::new(path, (1100, 450)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| format!("{e:?}"))?;
    let (left, right) = root.split_horizontally(550);
    let panels = [
        (
            &left,
            "downward velocity v (m/s)",
            &p.velocity,
            &p.velocity_error,
            velocity_fit,
        ),
        (
            &right,
            "solid fraction phi",
            &p.solid_fraction,
            &p.solid_fraction_error,
            solid_fraction_fit,
        ),
    ];
    for (area, name, y, e, fit) in panels {
        let x: Vec<f64> = p.mid_radius.iter().map(|r| r / r0).collect();
        let yr = pad(
            range(
                (0..y.len())
                    .flat_map(|b| [y[b] - e[b], y[b] + e[b]])
                    .chain([0.0]),
            ),
            0.08,
        );
        let mut chart = ChartBuilder::on(area)
            .caption(format!("{name} across the orifice"), ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..1.0, yr.0..yr.1)
            .map_err(|e| format!("{e:?}"))?;
        chart
            .configure_mesh()
            .x_desc("r / R0")
            .y_desc(name)
            .draw()
            .map_err(|e| format!("{e:?}"))?;
        let c = Palette99::pick(0).to_rgba();
        chart
            .draw_series(
                (0..y.len())
                    .filter(|&b| e[b].is_finite())
                    .map(|b| PathElement::new(vec![(x[b], y[b] - e[b]), (x[b], y[b] + e[b])], c)),
            )
            .map_err(|e| format!("{e:?}"))?;
        chart
            .draw_series(
                (0..y.len())
                    .filter(|&b| y[b].is_finite())
                    .map(|b| Circle::new((x[b], y[b]), 4, c.filled())),
            )
            .map_err(|e| format!("{e:?}"))?
            .label(format!(
                "measured, {} samples (1 standard error)",
                p.samples
            ))
            .legend(move |(x, y)| Circle::new((x + 10, y), 4, c.filled()));
        if let Some(f) = fit {
            let lc = Palette99::pick(1).to_rgba();
            let curve: Vec<(f64, f64)> = (0..100)
                .map(|k| {
                    let s = k as f64 / 100.0;
                    (s, f.amplitude * (1.0 - s * s).powf(f.exponent))
                })
                .collect();
            chart
                .draw_series(LineSeries::new(curve, lc.stroke_width(2)))
                .map_err(|e| format!("{e:?}"))?
                .label(format!(
                    "{:.3} (1 - (r/R0)^2)^{:.2}",
                    f.amplitude, f.exponent
                ))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], lc.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| format!("{e:?}"))?;
    }
    root.present().map_err(|e| format!("{e:?}"))?;
    Ok(())
}
