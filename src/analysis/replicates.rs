//! Fills of one sweep point: the same aspect ratio and orifice, several fill seeds.
//! Each fill is an independent realisation, so the scatter of W over fills is the
//! honest error of the point's mean; the block error of one run only sees the
//! correlation within that run (docs/PHYSICS.md §5). Jammed fills are counted, as a
//! jamming probability, never dropped silently: the mean W of a point is the mean over
//! the fills that did not jam.

use super::beverloo::RatePoint;
use super::fitting::student_t_quantile;
use serde::Serialize;

/// A fill that gave no steady rate, from its sweep row.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct UnsteadyFill {
    pub line: usize,
    pub aspect_ratio: f64,
    pub orifice_diameter: f64,
    /// `jammed`, `too_short`, `unsteady`, `failed`, ...
    pub status: String,
}

/// The statistics of one point over its fills.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FillGroup {
    pub aspect_ratio: f64,
    pub orifice_diameter: f64,
    /// Fills with any outcome.
    pub fills: usize,
    pub steady: usize,
    pub jammed: usize,
    /// Fills neither steady nor jammed (too short, unsteady, failed).
    pub other: usize,
    /// jammed / (steady + jammed), with its 95% Wilson score interval.
    pub jamming_probability: Option<f64>,
    pub jamming_interval: Option<(f64, f64)>,
    /// Mean W over the steady fills (kg/s).
    pub mean_rate: Option<f64>,
    /// Sample standard deviation over steady fills / sqrt(n) (n >= 2).
    pub over_fill_standard_error: Option<f64>,
    /// 95% t-interval of the mean over fills, `t_{0.975, n-1}` x that error.
    pub t_interval: Option<(f64, f64)>,
    /// The within-run errors combined: `(sum sigma_i^-2)^(-1/2)`.
    pub within_run_standard_error: Option<f64>,
    /// Over-fill error / within-run error: near 1 when the block errors account for
    /// the fill-to-fill scatter, above it when they do not.
    pub scatter_ratio: Option<f64>,
    /// The point `fit` uses: the mean over steady fills, with the larger of the
    /// over-fill and within-run errors (a lucky small scatter of two or three fills
    /// must not shrink the error below what each run measured), the fills' mean bulk
    /// density.
    pub merged: Option<RatePoint>,
}

fn same(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1e-300)
}

/// 95% Wilson score interval of `k` successes in `n` trials.
pub fn wilson_interval(k: usize, n: usize) -> Option<(f64, f64)> {
    if n == 0 {
        return None;
    }
    let z = 1.959_963_984_540_054;
    let (nf, p) = (n as f64, k as f64 / n as f64);
    let centre = (p + z * z / (2.0 * nf)) / (1.0 + z * z / nf);
    let half = z * (p * (1.0 - p) / nf + z * z / (4.0 * nf * nf)).sqrt() / (1.0 + z * z / nf);
    Some(((centre - half).max(0.0), (centre + half).min(1.0)))
}

fn group(
    aspect_ratio: f64,
    orifice_diameter: f64,
    steady: &[RatePoint],
    other: &[&UnsteadyFill],
) -> FillGroup {
    let n = steady.len();
    let jammed = other.iter().filter(|u| u.status == "jammed").count();
    let nf = n as f64;
    let mean = (n > 0).then(|| steady.iter().map(|p| p.rate).sum::<f64>() / nf);
    let over_fill = match mean {
        Some(m) if n >= 2 => {
            let var = steady.iter().map(|p| (p.rate - m).powi(2)).sum::<f64>() / (nf - 1.0);
            Some((var / nf).sqrt())
        }
        _ => None,
    };
    let within = (n > 0).then(|| {
        steady
            .iter()
            .map(|p| p.rate_error.powi(-2))
            .sum::<f64>()
            .powf(-0.5)
    });
    let t_interval = match (mean, over_fill) {
        (Some(m), Some(e)) => {
            let t = student_t_quantile(0.975, nf - 1.0);
            Some((m - t * e, m + t * e))
        }
        _ => None,
    };
    let merged = mean.map(|m| RatePoint {
        line: steady[0].line,
        rate: m,
        rate_error: over_fill.unwrap_or(0.0).max(within.unwrap_or(0.0)),
        bulk_density: steady.iter().map(|p| p.bulk_density).sum::<f64>() / nf,
        ..steady[0]
    });
    FillGroup {
        aspect_ratio,
        orifice_diameter,
        fills: n + other.len(),
        steady: n,
        jammed,
        other: other.len() - jammed,
        jamming_probability: (n + jammed > 0).then(|| jammed as f64 / (n + jammed) as f64),
        jamming_interval: wilson_interval(jammed, n + jammed),
        mean_rate: mean,
        over_fill_standard_error: over_fill,
        t_interval,
        within_run_standard_error: within,
        scatter_ratio: match (over_fill, within) {
            (Some(o), Some(w)) if w > 0.0 => Some(o / w),
            _ => None,
        },
        merged,
    }
}

/// Groups steady points and unsteady fills by (aspect ratio, orifice), in ascending
/// order of both.
pub fn group_fills(points: &[RatePoint], unsteady: &[UnsteadyFill]) -> Vec<FillGroup> {
    let mut keys: Vec<(f64, f64)> = points
        .iter()
        .map(|p| (p.aspect_ratio, p.orifice_diameter))
        .chain(
            unsteady
                .iter()
                .map(|u| (u.aspect_ratio, u.orifice_diameter)),
        )
        .collect();
    keys.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    keys.dedup_by(|a, b| same(a.0, b.0) && same(a.1, b.1));
    keys.into_iter()
        .map(|(ar, d0)| {
            let steady: Vec<RatePoint> = points
                .iter()
                .copied()
                .filter(|p| same(p.aspect_ratio, ar) && same(p.orifice_diameter, d0))
                .collect();
            let other: Vec<&UnsteadyFill> = unsteady
                .iter()
                .filter(|u| same(u.aspect_ratio, ar) && same(u.orifice_diameter, d0))
                .collect();
            group(ar, d0, &steady, &other)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(line: usize, d0: f64, rate: f64, err: f64) -> RatePoint {
        RatePoint {
            line,
            aspect_ratio: 2.0,
            orifice_diameter: d0,
            equivalent_diameter: 0.006,
            bulk_density: 1500.0 + line as f64,
            gravity: 9.81,
            rate,
            rate_error: err,
        }
    }

    /// Three fills of 1.0, 1.2, 1.4 (kg/s): mean 1.2, s = 0.2, SE 0.2/sqrt 3, t-interval
    /// with t(0.975, 2) = 4.303 (tables); one jammed fill of four: p = 1/4 with the
    /// Wilson interval [0.046, 0.699] (Newcombe 1998's formula, computed by hand).
    #[test]
    fn over_fill_statistics_and_jamming_probability() {
        let pts = [
            point(2, 0.03, 1.0, 0.01),
            point(3, 0.03, 1.2, 0.01),
            point(4, 0.03, 1.4, 0.01),
        ];
        let jam = UnsteadyFill {
            line: 5,
            aspect_ratio: 2.0,
            orifice_diameter: 0.03,
            status: "jammed".into(),
        };
        let g = group_fills(&pts, &[jam]);
        assert_eq!(g.len(), 1);
        let g = &g[0];
        assert_eq!((g.fills, g.steady, g.jammed, g.other), (4, 3, 1, 0));
        assert!((g.mean_rate.unwrap() - 1.2).abs() < 1e-12);
        let se = 0.2 / 3f64.sqrt();
        assert!((g.over_fill_standard_error.unwrap() - se).abs() < 1e-12);
        let (lo, hi) = g.t_interval.unwrap();
        assert!((hi - 1.2 - 4.302_65 * se).abs() < 1e-4 && (1.2 - lo - 4.302_65 * se).abs() < 1e-4);
        assert!((g.jamming_probability.unwrap() - 0.25).abs() < 1e-12);
        let (a, b) = g.jamming_interval.unwrap();
        assert!(
            (a - 0.0456).abs() < 1e-3 && (b - 0.6994).abs() < 1e-3,
            "{a} {b}"
        );
        // The scatter (0.115) dwarfs the runs' errors (0.01/sqrt 3): the fit gets it.
        let m = g.merged.unwrap();
        assert!((m.rate_error - se).abs() < 1e-12);
        assert!(g.scatter_ratio.unwrap() > 10.0);
        assert!((m.bulk_density - 1503.0).abs() < 1e-9);
    }

    /// A single fill keeps its own error; a point whose fills all jammed has no rate
    /// but a jamming probability of one.
    #[test]
    fn single_fills_and_all_jammed_points() {
        let jam = |line| UnsteadyFill {
            line,
            aspect_ratio: 2.0,
            orifice_diameter: 0.02,
            status: "jammed".into(),
        };
        let g = group_fills(&[point(2, 0.03, 1.0, 0.05)], &[jam(3), jam(4)]);
        assert_eq!(g.len(), 2);
        assert_eq!(g[0].orifice_diameter, 0.02);
        assert_eq!(g[0].jamming_probability, Some(1.0));
        assert!(g[0].merged.is_none() && g[0].mean_rate.is_none());
        assert_eq!(g[1].merged.unwrap().rate_error, 0.05);
        assert!(g[1].over_fill_standard_error.is_none() && g[1].t_interval.is_none());
    }
}
