//! `accuracy.svg`: each metric's error against the trajectory run's wall time, with
//! the Pareto front of the trajectory metric.

use crate::accuracy::AccuracyRow;
use crate::error::{Error, Result};
use std::path::Path;

/// Indices of the rows on the Pareto front of (wall time, error): no other row is
/// both faster and more accurate.
pub fn pareto_front(points: &[(f64, f64)]) -> Vec<usize> {
    (0..points.len())
        .filter(|&i| {
            !points.iter().enumerate().any(|(j, p)| {
                j != i
                    && p.0 <= points[i].0
                    && p.1 <= points[i].1
                    && (p.0 < points[i].0 || p.1 < points[i].1)
            })
        })
        .collect()
}

/// Log-log SVG of each metric's error against the trajectory run's wall time, one
/// series per metric, the Pareto-optimal settings of the trajectory metric ringed.
pub fn plot_error_against_time(rows: &[AccuracyRow], path: &Path) -> Result<()> {
    use plotters::prelude::*;
    let floor = 1e-16;
    type Series<'a> = (&'a str, Vec<(f64, f64)>, RGBColor);
    let series: Vec<Series> = vec![
        (
            "force",
            rows.iter()
                .map(|r| (r.wall_seconds, r.force_error.max(floor)))
                .collect(),
            BLUE,
        ),
        (
            "trajectory",
            rows.iter()
                .map(|r| (r.wall_seconds, r.trajectory_error.max(floor)))
                .collect(),
            RED,
        ),
        (
            "energy",
            rows.iter()
                .map(|r| (r.wall_seconds, r.energy_error.max(floor)))
                .collect(),
            GREEN,
        ),
    ];
    let all: Vec<(f64, f64)> = series.iter().flat_map(|s| s.1.iter().copied()).collect();
    let (x0, x1) = all
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.0), b.max(p.0)));
    let (y0, y1) = all
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.1), b.max(p.1)));
    let draw = || -> std::result::Result<(), Box<dyn std::error::Error>> {
        let root = SVGBackend::new(path, (900, 600)).into_drawing_area();
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                "error against run time (one knob at a time from dt = 0.2 t_R)",
                ("sans-serif", 18),
            )
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(70)
            .build_cartesian_2d(
                (x0 * 0.8..x1 * 1.25).log_scale(),
                (y0 * 0.5..y1 * 2.0).log_scale(),
            )?;
        chart
            .configure_mesh()
            .x_desc("wall time of the trajectory run (s)")
            .y_desc("error against the finest f64 run")
            .x_label_formatter(&|x| format!("{x:.2}"))
            .y_label_formatter(&|y| format!("{y:.0e}"))
            .draw()?;
        for (name, points, color) in &series {
            chart
                .draw_series(points.iter().map(|p| Circle::new(*p, 4, color.filled())))?
                .label(*name)
                .legend(move |(x, y)| Circle::new((x + 10, y), 4, color.filled()));
        }
        let traj = &series[1].1;
        let mut front: Vec<(f64, f64)> = pareto_front(traj).into_iter().map(|i| traj[i]).collect();
        front.sort_by(|a, b| a.0.total_cmp(&b.0));
        chart.draw_series(
            front
                .iter()
                .map(|p| Circle::new(*p, 9, RED.stroke_width(2))),
        )?;
        chart
            .draw_series(LineSeries::new(front.clone(), RED.stroke_width(1)))?
            .label("Pareto front (trajectory)");
        chart
            .configure_series_labels()
            .border_style(BLACK)
            .background_style(WHITE)
            .draw()?;
        root.present()?;
        Ok(())
    };
    draw().map_err(|e| Error::io(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pareto_front_keeps_only_undominated_points() {
        let pts = [(1.0, 5.0), (2.0, 3.0), (3.0, 4.0), (4.0, 1.0), (2.5, 3.0)];
        assert_eq!(pareto_front(&pts), vec![0, 1, 3]);
    }
}
