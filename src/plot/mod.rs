//! SVG plots with plotters' SVG backend: discharge rate against orifice
//! diameter with the Beverloo fit per aspect ratio, C and k against aspect ratio
//! with their fitted laws, velocity and solid-fraction maps with the stagnant zone
//! outlined, wall-stress profiles with the Janssen curve, and the orifice's velocity
//! and solid-fraction profiles with their self-similar fits (`orifice.rs`).
//!
//! Text is left to the SVG viewer (plotters' built-in font estimate sizes the
//! labels; no font files are needed). Error bars are drawn as line segments.

use crate::analysis::beverloo::{RatePoint, SweepFit};
use crate::analysis::fields::Fields;
use crate::analysis::wall_stress::{JanssenFit, StressProfile};
use crate::analysis::zones::Zones;
use crate::error::{Error, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;

mod accuracy;
mod orifice;
pub use accuracy::{pareto_front, plot_error_against_time as accuracy_plot};
pub use orifice::orifice_profiles;

fn plot_err(path: &Path, e: impl std::fmt::Debug) -> Error {
    Error::io(path, format!("plotting failed: {e:?}"))
}

/// Finite (min, max) of some values, widened when degenerate.
fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo <= 1e-12 * hi.abs().max(1e-300) {
        let pad = if hi.abs() > 0.0 { 0.1 * hi.abs() } else { 1.0 };
        return (lo - pad, hi + pad);
    }
    (lo, hi)
}

fn pad(r: (f64, f64), f: f64) -> (f64, f64) {
    let d = (r.1 - r.0) * f;
    (r.0 - d, r.1 + d)
}

/// A perceptually ordered colour scale (viridis anchors, linear in between), `t` in [0, 1].
pub fn colour(t: f64) -> RGBColor {
    const ANCHORS: [(u8, u8, u8); 6] = [
        (68, 1, 84),
        (65, 68, 135),
        (42, 120, 142),
        (34, 168, 132),
        (122, 209, 81),
        (253, 231, 37),
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let x = t * (ANCHORS.len() - 1) as f64;
    let i = (x.floor() as usize).min(ANCHORS.len() - 2);
    let f = x - i as f64;
    let mix = |a: u8, b: u8| (a as f64 + f * (b as f64 - a as f64)).round() as u8;
    let (a, b) = (ANCHORS[i], ANCHORS[i + 1]);
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// Vertical colour bar for `[lo, hi]` (labels in `unit`; `log`: values are log10).
fn colour_bar(
    area: &DrawingArea<SVGBackend, Shift>,
    lo: f64,
    hi: f64,
    label: &str,
) -> std::result::Result<(), String> {
    let mut chart = ChartBuilder::on(area)
        .margin(10)
        .margin_top(40)
        .margin_bottom(50)
        .margin_right(50)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..1.0, lo..hi)
        .map_err(|e| format!("{e:?}"))?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .disable_y_mesh()
        .disable_x_axis()
        .y_desc(label)
        .y_label_style(("sans-serif", 13))
        .axis_desc_style(("sans-serif", 14))
        .draw()
        .map_err(|e| format!("{e:?}"))?;
    let steps = 64;
    chart
        .draw_series((0..steps).map(|i| {
            let a = lo + (hi - lo) * i as f64 / steps as f64;
            let b = lo + (hi - lo) * (i + 1) as f64 / steps as f64;
            Rectangle::new(
                [(0.0, a), (1.0, b)],
                colour((i as f64 + 0.5) / steps as f64).filled(),
            )
        }))
        .map_err(|e| format!("{e:?}"))?;
    Ok(())
}

/// The stagnant-zone outline in the (r, z) half plane (m): from the inner radius on
/// the plate up the boundary to the wall.
pub fn stagnant_outline(zones: &Zones, radius: f64) -> Vec<(f64, f64)> {
    let Some(r0) = zones.inner_radius else {
        return Vec::new();
    };
    let mut pts = vec![(r0, 0.0)];
    let mut b = zones.boundary.clone();
    b.sort_by(|a, c| a.0.total_cmp(&c.0));
    pts.extend(b.iter().filter(|p| p.0 >= r0));
    if let Some(&last) = pts.last() {
        pts.push((radius, last.1));
    }
    pts
}

/// What one map shows: per-bin values, their colour range, a title and the bar's label.
struct MapLayer<'a> {
    values: &'a [f64],
    range: (f64, f64),
    title: &'a str,
    bar_label: &'a str,
}

/// One (r, z) map mirrored about the axis, the stagnant zone outlined.
fn field_map(
    path: &Path,
    f: &Fields,
    zones: &Zones,
    layer: &MapLayer,
    orifice_radius: f64,
) -> std::result::Result<(), String> {
    let (values, (lo, hi), title, bar_label) =
        (layer.values, layer.range, layer.title, layer.bar_label);
    let g = f.grid;
    let mm = 1e3;
    let (rmax, zmax) = (g.radius() * mm, g.top() * mm);
    let width = 800u32;
    let height = ((width as f64 - 160.0) * zmax / (2.0 * rmax) + 120.0).clamp(300.0, 1400.0) as u32;
    let root = SVGBackend::new(path, (width, height)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| format!("{e:?}"))?;
    let (left, right) = root.split_horizontally(width - 160);
    let mut chart = ChartBuilder::on(&left)
        .caption(title, ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(-rmax..rmax, 0.0..zmax)
        .map_err(|e| format!("{e:?}"))?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("r (mm)")
        .y_desc("z (mm)")
        .draw()
        .map_err(|e| format!("{e:?}"))?;
    let mut cells = Vec::new();
    for iz in 0..g.n_z {
        for ir in 0..g.n_r {
            let v = values[g.index(ir, iz)];
            if !v.is_finite() {
                continue;
            }
            let t = (v - lo) / (hi - lo);
            let (r1, r2) = (ir as f64 * g.dr * mm, (ir + 1) as f64 * g.dr * mm);
            let (z1, z2) = (iz as f64 * g.dz * mm, (iz + 1) as f64 * g.dz * mm);
            cells.push(Rectangle::new([(r1, z1), (r2, z2)], colour(t).filled()));
            cells.push(Rectangle::new([(-r2, z1), (-r1, z2)], colour(t).filled()));
        }
    }
    chart.draw_series(cells).map_err(|e| format!("{e:?}"))?;
    let outline = stagnant_outline(zones, g.radius());
    if outline.len() >= 2 {
        let right_side: Vec<(f64, f64)> = outline.iter().map(|p| (p.0 * mm, p.1 * mm)).collect();
        let left_side: Vec<(f64, f64)> = outline.iter().map(|p| (-p.0 * mm, p.1 * mm)).collect();
        let style = ShapeStyle::from(&RED).stroke_width(2);
        chart
            .draw_series([
                PathElement::new(right_side, style),
                PathElement::new(left_side, style),
            ])
            .map_err(|e| format!("{e:?}"))?
            .label("stagnant zone boundary")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED));
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| format!("{e:?}"))?;
    }
    // The plate, with the orifice gap.
    let plate = ShapeStyle::from(&BLACK).stroke_width(3);
    let r0 = orifice_radius * mm;
    chart
        .draw_series([
            PathElement::new(vec![(-rmax, 0.0), (-r0, 0.0)], plate),
            PathElement::new(vec![(r0, 0.0), (rmax, 0.0)], plate),
        ])
        .map_err(|e| format!("{e:?}"))?;
    colour_bar(&right, lo, hi, bar_label)?;
    root.present().map_err(|e| format!("{e:?}"))?;
    Ok(())
}

/// Writes `velocity_map.svg` (log10 of the mean-flow speed) and
/// `solid_fraction_map.svg`; returns their names.
pub fn field_maps(
    out_dir: &Path,
    f: &Fields,
    zones: &Zones,
    orifice_radius: f64,
) -> Result<Vec<String>> {
    let log_speed: Vec<f64> = f
        .flow_speed
        .iter()
        .zip(&f.solid_fraction)
        .map(|(&v, &phi)| {
            if v > 0.0 && phi > 0.05 {
                v.log10()
            } else {
                f64::NAN
            }
        })
        .collect();
    let (_, top) = range(log_speed.iter().copied());
    let bottom = if zones.threshold_speed > 0.0 {
        (zones.threshold_speed / 10.0).log10()
    } else {
        top - 4.0
    };
    let (lo, hi) = if top > bottom {
        (bottom, top)
    } else {
        (top - 4.0, top)
    };
    let velocity = out_dir.join("velocity_map.svg");
    let layer = MapLayer {
        values: &log_speed,
        range: (lo, hi),
        title: "time-averaged flow speed |<v>|, stagnant zone outlined",
        bar_label: "log10 |<v>| (m/s)",
    };
    field_map(&velocity, f, zones, &layer, orifice_radius).map_err(|e| plot_err(&velocity, e))?;
    let (_, phi_max) = range(f.solid_fraction.iter().copied());
    let solid = out_dir.join("solid_fraction_map.svg");
    let layer = MapLayer {
        values: &f.solid_fraction,
        range: (0.0, phi_max.max(0.7)),
        title: "time-averaged solid fraction, stagnant zone outlined",
        bar_label: "solid fraction",
    };
    field_map(&solid, f, zones, &layer, orifice_radius).map_err(|e| plot_err(&solid, e))?;
    Ok(vec![
        "velocity_map.svg".into(),
        "solid_fraction_map.svg".into(),
    ])
}

/// Wall-stress profiles: side wall against height (normal, shear, Janssen fit) and
/// bottom against radius, one colour per profile. Returns the file name.
pub fn wall_stress(
    path: &Path,
    curves: &[(&str, &StressProfile, Option<&JanssenFit>)],
) -> Result<String> {
    draw_wall_stress(path, curves).map_err(|e| plot_err(path, e))?;
    Ok(path
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default())
}

fn draw_wall_stress(
    path: &Path,
    curves: &[(&str, &StressProfile, Option<&JanssenFit>)],
) -> std::result::Result<(), String> {
    let root = SVGBackend::new(path, (1100, 520)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| format!("{e:?}"))?;
    let (left, right) = root.split_horizontally(600);
    let mm = 1e3;
    let stress_range = pad(
        range(
            curves
                .iter()
                .flat_map(|(_, p, fit)| {
                    let balance = fit
                        .filter(|f| f.sigma_v(0.0).is_some())
                        .map(|_| p.vertical.as_slice())
                        .unwrap_or(&[]);
                    p.side_normal
                        .iter()
                        .chain(&p.side_shear)
                        .chain(balance)
                        .copied()
                })
                .chain([0.0]),
        ),
        0.05,
    );
    let z_top = curves
        .iter()
        .flat_map(|(_, p, _)| p.heights.iter().copied())
        .fold(0.0, f64::max)
        * mm;
    let mut chart = ChartBuilder::on(&left)
        .caption("side wall", ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(stress_range.0..stress_range.1, 0.0..z_top.max(1e-3))
        .map_err(|e| format!("{e:?}"))?;
    chart
        .configure_mesh()
        .x_desc("stress (Pa)")
        .y_desc("z (mm)")
        .draw()
        .map_err(|e| format!("{e:?}"))?;
    for (i, (name, p, fit)) in curves.iter().enumerate() {
        let c = Palette99::pick(i).to_rgba();
        let normal: Vec<(f64, f64)> = p
            .heights
            .iter()
            .zip(&p.side_normal)
            .filter(|(_, s)| s.is_finite())
            .map(|(z, s)| (*s, z * mm))
            .collect();
        let shear: Vec<(f64, f64)> = p
            .heights
            .iter()
            .zip(&p.side_shear)
            .filter(|(_, s)| s.is_finite())
            .map(|(z, s)| (*s, z * mm))
            .collect();
        chart
            .draw_series(normal.iter().map(|&q| Circle::new(q, 3, c.filled())))
            .map_err(|e| format!("{e:?}"))?
            .label(format!("{name}: normal"))
            .legend(move |(x, y)| Circle::new((x + 10, y), 3, c.filled()));
        chart
            .draw_series(shear.iter().map(|&q| TriangleMarker::new(q, 4, c)))
            .map_err(|e| format!("{e:?}"))?
            .label(format!("{name}: shear"))
            .legend(move |(x, y)| TriangleMarker::new((x + 10, y), 4, c));
        if let Some(fit) = fit {
            let n = 100;
            let heights: Vec<f64> = (0..=n).map(|k| fit.surface * k as f64 / n as f64).collect();
            let curve: Vec<(f64, f64)> = heights
                .iter()
                .map(|&z| (fit.sigma_h(z), z * mm))
                .filter(|p| p.0.is_finite())
                .collect();
            chart
                .draw_series(LineSeries::new(curve, c.stroke_width(2)))
                .map_err(|e| format!("{e:?}"))?
                .label(format!(
                    "{name}: Janssen sigma_h, mu_w K = {:.3}, R2 = {:.3}",
                    fit.mu_w_k, fit.r_squared
                ))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                });
            if fit.sigma_v(0.0).is_some() {
                // Static bed: the force-balance vertical stress the law was fitted to.
                let balance: Vec<(f64, f64)> = p
                    .heights
                    .iter()
                    .zip(&p.vertical)
                    .filter(|(z, s)| s.is_finite() && **z < fit.surface)
                    .map(|(z, s)| (*s, z * mm))
                    .collect();
                chart
                    .draw_series(balance.iter().map(|&q| Cross::new(q, 3, c)))
                    .map_err(|e| format!("{e:?}"))?
                    .label(format!("{name}: sigma_v (force balance)"))
                    .legend(move |(x, y)| Cross::new((x + 10, y), 3, c));
                let v_curve: Vec<(f64, f64)> = heights
                    .iter()
                    .filter_map(|&z| fit.sigma_v(z).map(|s| (s, z * mm)))
                    .collect();
                chart
                    .draw_series(LineSeries::new(v_curve, c.mix(0.6).stroke_width(1)))
                    .map_err(|e| format!("{e:?}"))?
                    .label(format!(
                        "{name}: Janssen sigma_v, K = {:.2}",
                        fit.k.unwrap_or(f64::NAN)
                    ))
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.mix(0.6)));
            }
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|e| format!("{e:?}"))?;
    let r_max = curves
        .iter()
        .map(|(_, p, _)| p.hopper_radius)
        .fold(0.0, f64::max)
        * mm;
    let bottom_range = pad(
        range(
            curves
                .iter()
                .flat_map(|(_, p, _)| p.bottom_normal.iter().chain(&p.bottom_shear).copied())
                .chain([0.0]),
        ),
        0.05,
    );
    let mut chart = ChartBuilder::on(&right)
        .caption("bottom", ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..r_max.max(1e-3), bottom_range.0..bottom_range.1)
        .map_err(|e| format!("{e:?}"))?;
    chart
        .configure_mesh()
        .x_desc("r (mm)")
        .y_desc("stress (Pa)")
        .draw()
        .map_err(|e| format!("{e:?}"))?;
    for (i, (name, p, _)) in curves.iter().enumerate() {
        let c = Palette99::pick(i).to_rgba();
        let normal: Vec<(f64, f64)> = p
            .radii
            .iter()
            .zip(&p.bottom_normal)
            .filter(|(_, s)| s.is_finite())
            .map(|(r, s)| (r * mm, *s))
            .collect();
        chart
            .draw_series(LineSeries::new(normal.clone(), c.stroke_width(2)))
            .map_err(|e| format!("{e:?}"))?
            .label(format!("{name}: normal"))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
        chart
            .draw_series(normal.iter().map(|&q| Circle::new(q, 3, c.filled())))
            .map_err(|e| format!("{e:?}"))?;
        let shear: Vec<(f64, f64)> = p
            .radii
            .iter()
            .zip(&p.bottom_shear)
            .filter(|(_, s)| s.is_finite())
            .map(|(r, s)| (r * mm, *s))
            .collect();
        chart
            .draw_series(shear.iter().map(|&q| TriangleMarker::new(q, 4, c)))
            .map_err(|e| format!("{e:?}"))?
            .label(format!("{name}: radial shear"))
            .legend(move |(x, y)| TriangleMarker::new((x + 10, y), 4, c));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|e| format!("{e:?}"))?;
    root.present().map_err(|e| format!("{e:?}"))?;
    Ok(())
}

/// `beverloo.svg`: W against D0, measured points with 2-sigma error bars and the
/// fitted law per aspect ratio (drawn with the group's mean bulk density).
pub fn beverloo(path: &Path, fit: &SweepFit, points: &[RatePoint]) -> Result<()> {
    draw_beverloo(path, fit, points).map_err(|e| plot_err(path, e))
}

fn draw_beverloo(
    path: &Path,
    fit: &SweepFit,
    points: &[RatePoint],
) -> std::result::Result<(), String> {
    let root = SVGBackend::new(path, (800, 560)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| format!("{e:?}"))?;
    let mm = 1e3;
    let xr = pad(range(points.iter().map(|p| p.orifice_diameter * mm)), 0.08);
    let yr = pad(
        range(
            points
                .iter()
                .flat_map(|p| [p.rate + 2.0 * p.rate_error, p.rate - 2.0 * p.rate_error])
                .chain([0.0]),
        ),
        0.05,
    );
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "discharge rate and Beverloo fits per aspect ratio",
            ("sans-serif", 18),
        )
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(xr.0..xr.1, yr.0.max(0.0)..yr.1)
        .map_err(|e| format!("{e:?}"))?;
    chart
        .configure_mesh()
        .x_desc("orifice diameter D0 (mm)")
        .y_desc("W (kg/s)")
        .draw()
        .map_err(|e| format!("{e:?}"))?;
    let mut ars: Vec<f64> = points.iter().map(|p| p.aspect_ratio).collect();
    ars.sort_by(f64::total_cmp);
    ars.dedup();
    for (i, ar) in ars.iter().enumerate() {
        let c = Palette99::pick(i).to_rgba();
        let group: Vec<&RatePoint> = points.iter().filter(|p| p.aspect_ratio == *ar).collect();
        let bars: Vec<PathElement<(f64, f64)>> = group
            .iter()
            .map(|p| {
                let x = p.orifice_diameter * mm;
                PathElement::new(
                    vec![
                        (x, p.rate - 2.0 * p.rate_error),
                        (x, p.rate + 2.0 * p.rate_error),
                    ],
                    c,
                )
            })
            .collect();
        chart.draw_series(bars).map_err(|e| format!("{e:?}"))?;
        let series = chart
            .draw_series(
                group
                    .iter()
                    .map(|p| Circle::new((p.orifice_diameter * mm, p.rate), 4, c.filled())),
            )
            .map_err(|e| format!("{e:?}"))?;
        match fit.per_aspect_ratio.iter().find(|f| f.aspect_ratio == *ar) {
            Some(f) => {
                series
                    .label(format!(
                        "AR {ar}: C = {:.3} +- {:.3}, k = {:.2} +- {:.2}",
                        f.c, f.c_ci95, f.k, f.k_ci95
                    ))
                    .legend(move |(x, y)| Circle::new((x + 10, y), 4, c.filled()));
                let start = (f.k * f.mean_equivalent_diameter * mm).max(xr.0);
                let n = 100;
                let curve: Vec<(f64, f64)> = (0..=n)
                    .filter_map(|k| {
                        let d0 = start + (xr.1 - start) * k as f64 / n as f64;
                        let gap = d0 / mm - f.k * f.mean_equivalent_diameter;
                        (gap > 0.0).then(|| {
                            (
                                d0,
                                f.c * f.mean_bulk_density * f.gravity.sqrt() * gap.powf(2.5),
                            )
                        })
                    })
                    .filter(|p| p.1 <= yr.1)
                    .collect();
                chart
                    .draw_series(LineSeries::new(curve, c.stroke_width(2)))
                    .map_err(|e| format!("{e:?}"))?;
            }
            None => {
                series
                    .label(format!("AR {ar} (not fitted)"))
                    .legend(move |(x, y)| Circle::new((x + 10, y), 4, c.filled()));
            }
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|e| format!("{e:?}"))?;
    root.present().map_err(|e| format!("{e:?}"))?;
    Ok(())
}

/// `c_k.svg`: C and k against AR (log axis) with 95% intervals and the fitted laws.
pub fn c_and_k(path: &Path, fit: &SweepFit) -> Result<()> {
    draw_c_and_k(path, fit).map_err(|e| plot_err(path, e))
}

fn draw_c_and_k(path: &Path, fit: &SweepFit) -> std::result::Result<(), String> {
    let root = SVGBackend::new(path, (1100, 480)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| format!("{e:?}"))?;
    let (left, right) = root.split_horizontally(550);
    let per = &fit.per_aspect_ratio;
    let (a_lo, a_hi) = range(per.iter().map(|f| f.aspect_ratio));
    let (a_lo, a_hi) = (a_lo / 1.3, a_hi * 1.3);
    type Get = fn(&crate::analysis::beverloo::BeverlooFit) -> (f64, f64);
    type Panel<'a, 'b> = (
        &'a DrawingArea<SVGBackend<'b>, Shift>,
        &'static str,
        Get,
        Option<&'a crate::analysis::beverloo::ShapeLaw>,
    );
    let panels: [Panel; 2] = [
        (&left, "C", |f| (f.c, f.c_ci95), fit.c_of_ar.as_ref()),
        (&right, "k", |f| (f.k, f.k_ci95), fit.k_of_ar.as_ref()),
    ];
    // The shared-k fit: its C per AR beside the free-k C's, its k as a band.
    let shared: Vec<(f64, f64, f64)> = fit
        .shared_k
        .iter()
        .flat_map(|s| s.per_aspect_ratio.iter())
        .map(|c| (c.aspect_ratio, c.c, c.c_ci95))
        .collect();
    for (area, name, get, law) in panels {
        let extra: Vec<f64> = match (name, &fit.shared_k) {
            ("C", Some(_)) => shared.iter().flat_map(|s| [s.1 - s.2, s.1 + s.2]).collect(),
            ("k", Some(s)) => vec![s.k - s.k_ci95, s.k + s.k_ci95],
            _ => Vec::new(),
        };
        let yr = pad(
            range(
                per.iter()
                    .flat_map(|f| {
                        let (v, e) = get(f);
                        [v - e, v + e]
                    })
                    .chain(extra),
            ),
            0.1,
        );
        let mut chart = ChartBuilder::on(area)
            .caption(format!("{name} against aspect ratio"), ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d((a_lo..a_hi).log_scale(), yr.0..yr.1)
            .map_err(|e| format!("{e:?}"))?;
        chart
            .configure_mesh()
            .x_desc("aspect ratio (log scale)")
            .y_desc(name)
            .draw()
            .map_err(|e| format!("{e:?}"))?;
        let c = Palette99::pick(0).to_rgba();
        chart
            .draw_series(per.iter().map(|f| {
                let (v, e) = get(f);
                PathElement::new(vec![(f.aspect_ratio, v - e), (f.aspect_ratio, v + e)], c)
            }))
            .map_err(|e| format!("{e:?}"))?;
        chart
            .draw_series(
                per.iter()
                    .map(|f| Circle::new((f.aspect_ratio, get(f).0), 4, c.filled())),
            )
            .map_err(|e| format!("{e:?}"))?
            .label(format!("{name} per AR (95% interval)"))
            .legend(move |(x, y)| Circle::new((x + 10, y), 4, c.filled()));
        if let Some(law) = law {
            let lc = Palette99::pick(1).to_rgba();
            let n = 120;
            let curve: Vec<(f64, f64)> = (0..=n)
                .map(|k| {
                    let a = (a_lo.ln() + (a_hi.ln() - a_lo.ln()) * k as f64 / n as f64).exp();
                    (a, law.eval(a))
                })
                .filter(|p| p.1 >= yr.0 && p.1 <= yr.1)
                .collect();
            chart
                .draw_series(LineSeries::new(curve, lc.stroke_width(2)))
                .map_err(|e| format!("{e:?}"))?
                .label(law.form.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], lc.stroke_width(2))
                });
        }
        let sc = Palette99::pick(3).to_rgba();
        match (name, &fit.shared_k) {
            ("C", Some(s)) => {
                // Drawn 6% to the right of the free-k points so both stay visible.
                chart
                    .draw_series(shared.iter().map(|&(a, v, e)| {
                        PathElement::new(vec![(a * 1.06, v - e), (a * 1.06, v + e)], sc)
                    }))
                    .map_err(|e| format!("{e:?}"))?;
                chart
                    .draw_series(
                        shared
                            .iter()
                            .map(|&(a, v, _)| TriangleMarker::new((a * 1.06, v), 5, sc.filled())),
                    )
                    .map_err(|e| format!("{e:?}"))?
                    .label(format!("C at one shared k = {:.2} (95%)", s.k))
                    .legend(move |(x, y)| TriangleMarker::new((x + 10, y), 5, sc.filled()));
            }
            ("k", Some(s)) => {
                chart
                    .draw_series(std::iter::once(Rectangle::new(
                        [(a_lo, s.k - s.k_ci95), (a_hi, s.k + s.k_ci95)],
                        sc.mix(0.2).filled(),
                    )))
                    .map_err(|e| format!("{e:?}"))?
                    .label(format!(
                        "one shared k = {:.2} +- {:.2} (95%)",
                        s.k, s.k_ci95
                    ))
                    .legend(move |(x, y)| {
                        Rectangle::new([(x, y - 4), (x + 20, y + 4)], sc.mix(0.2).filled())
                    });
            }
            _ => {}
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
