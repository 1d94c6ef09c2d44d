//! The modified Beverloo fit: per aspect ratio, `C` and `k` of
//!
//! ```text
//! W = C rho_b sqrt(g) (D0 - k d_v)^(5/2)        (docs/PHYSICS.md §5; Nedderman 1992, docs/VALIDATION.md §7)
//! ```
//!
//! by weighted nonlinear least squares over the orifice diameters of a sweep, with
//! `rho_b` each run's *measured* bulk density (not an assumed one) and weights from
//! each run's block-averaged standard error of `W`; then `C(AR)` and `k(AR)` as
//! quadratics in `ln AR` (a form that treats AR and 1/AR alike to first order and
//! whose extremum, if any, is free to sit away from spheres), with residuals.
//!
//! Confidence intervals: 95%, `t_{0.975, dof}` times the Jacobian standard error,
//! the covariance scaled by `max(1, chi2/dof)` ([`Fit::error_scale`]).

use super::fitting::{levenberg_marquardt, linear_fit, Fit};
use super::replicates::UnsteadyFill;
use crate::error::{Error, Result};
use serde::Serialize;
use serde_json::{json, Value};

/// One steady discharge measurement.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct RatePoint {
    /// Data line in the CSV it came from (1-based, header = line 1); 0 if synthetic.
    pub line: usize,
    pub aspect_ratio: f64,
    /// m
    pub orifice_diameter: f64,
    /// Volume-equivalent diameter d_v (m).
    pub equivalent_diameter: f64,
    /// Measured bulk density of the settled bed (kg/m^3).
    pub bulk_density: f64,
    /// m/s^2
    pub gravity: f64,
    /// W (kg/s)
    pub rate: f64,
    /// Standard error of W (kg/s).
    pub rate_error: f64,
}

/// Beverloo's rate; `None` when the orifice is narrower than the empty annulus.
pub fn beverloo_rate(c: f64, k: f64, p: &RatePoint) -> Option<f64> {
    let gap = p.orifice_diameter - k * p.equivalent_diameter;
    (gap > 0.0).then(|| c * p.bulk_density * p.gravity.sqrt() * gap.powf(2.5))
}

/// One measured point against its fitted value.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Residual {
    pub line: usize,
    pub orifice_diameter: f64,
    pub rate: f64,
    pub rate_error: f64,
    pub fitted_rate: f64,
    /// `rate - fitted_rate` (kg/s).
    pub residual: f64,
    /// Residual in units of the point's standard error.
    pub normalized: f64,
}

/// Beverloo fit for one aspect ratio.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BeverlooFit {
    pub aspect_ratio: f64,
    pub points: usize,
    pub c: f64,
    pub k: f64,
    pub c_standard_error: f64,
    pub k_standard_error: f64,
    /// Half-widths of the 95% intervals.
    pub c_ci95: f64,
    pub k_ci95: f64,
    /// Correlation of C and k (they trade off strongly over a narrow D0 range).
    pub correlation: f64,
    pub chi2: f64,
    pub dof: usize,
    pub reduced_chi2: Option<f64>,
    pub converged: bool,
    pub residuals: Vec<Residual>,
    /// Mean measured bulk density of the points (kg/m^3), for plotting curves.
    pub mean_bulk_density: f64,
    pub mean_equivalent_diameter: f64,
    pub gravity: f64,
    /// `C` with `k` held at [`REFERENCE_K`] (`None` if an orifice is below `k d_v`).
    pub c_at_reference_k: Option<FixedKFit>,
}

/// The `k` at which [`fit_c_at_fixed_k`] reports `C` for every fit: Beverloo, Leniger
/// & van de Velde (1961) found k = 1.4 +- 0.1 with C = 0.58 +- 0.05 for spheres; 1.5
/// is the value Nedderman (1992) recommends and most comparisons quote.
pub const REFERENCE_K: f64 = 1.5;

/// `C` of the Beverloo law with `k` held fixed: one parameter, so over a narrow range of
/// orifices its interval is far tighter than the free fit's `C`, which trades off
/// against `k` (their correlation is typically above 0.95).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FixedKFit {
    pub k: f64,
    pub c: f64,
    pub c_standard_error: f64,
    pub c_ci95: f64,
    pub reduced_chi2: Option<f64>,
}

/// `W = C f_i` with `f_i = rho_b sqrt(g) (D0 - k d_v)^(5/2)` is linear in `C`: a
/// weighted least-squares fit of one parameter, its error scaled by `max(1, chi2/dof)`
/// and its interval from Student's t with `n - 1` degrees of freedom, as for the free
/// fit ([`Fit::standard_errors`]). `None` when some orifice is at or below `k d_v` or a
/// rate error is not positive.
pub fn fit_c_at_fixed_k(points: &[RatePoint], k: f64) -> Option<FixedKFit> {
    let rows = points
        .iter()
        .map(|p| {
            let gap = p.orifice_diameter - k * p.equivalent_diameter;
            (gap > 0.0).then(|| vec![p.bulk_density * p.gravity.sqrt() * gap.powf(2.5)])
        })
        .collect::<Option<Vec<_>>>()?;
    let rates: Vec<f64> = points.iter().map(|p| p.rate).collect();
    let errors: Vec<f64> = points.iter().map(|p| p.rate_error).collect();
    let fit = linear_fit(&rows, &rates, &errors)?;
    Some(FixedKFit {
        k,
        c: fit.params[0],
        c_standard_error: fit.standard_errors()[0],
        c_ci95: fit.ci95()[0],
        reduced_chi2: fit.reduced_chi2().is_finite().then(|| fit.reduced_chi2()),
    })
}

fn distinct(values: impl Iterator<Item = f64>) -> usize {
    let mut v: Vec<f64> = values.collect();
    v.sort_by(f64::total_cmp);
    v.dedup_by(|a, b| (*a - *b).abs() <= 1e-12 * b.abs().max(1e-300));
    v.len()
}

/// Fits `C` and `k` to the points of one aspect ratio. Needs two distinct orifice
/// diameters (with exactly two the fit interpolates: dof 0, and the intervals only
/// propagate the W errors).
pub fn fit_beverloo(
    aspect_ratio: f64,
    points: &[RatePoint],
) -> std::result::Result<BeverlooFit, String> {
    if distinct(points.iter().map(|p| p.orifice_diameter)) < 2 {
        return Err(format!(
            "AR {aspect_ratio}: {} steady point(s) with {} distinct orifice diameter(s); C and k need at least 2",
            points.len(),
            distinct(points.iter().map(|p| p.orifice_diameter))
        ));
    }
    // Start from the linearised law: (W / (rho_b sqrt g))^(2/5) = C^(2/5) D0 - C^(2/5) k d_v,
    // linear in a = C^(2/5) and b = C^(2/5) k, with sigma_y = (2/5) y sigma_W / W.
    let rows: Vec<Vec<f64>> = points
        .iter()
        .map(|p| vec![p.orifice_diameter, -p.equivalent_diameter])
        .collect();
    let y: Vec<f64> = points
        .iter()
        .map(|p| (p.rate / (p.bulk_density * p.gravity.sqrt())).powf(0.4))
        .collect();
    let sy: Vec<f64> = points
        .iter()
        .zip(&y)
        .map(|(p, y)| 0.4 * y * p.rate_error / p.rate)
        .collect();
    let start = match linear_fit(&rows, &y, &sy) {
        Some(f) if f.params[0] > 0.0 => [f.params[0].powf(2.5), f.params[1] / f.params[0]],
        _ => [0.58, 1.5],
    };
    // Keep the start inside the domain D0 > k d_v for every point.
    let k_max = points
        .iter()
        .map(|p| p.orifice_diameter / p.equivalent_diameter)
        .fold(f64::INFINITY, f64::min);
    let start = [start[0], start[1].min(0.9 * k_max)];
    let model = |q: &[f64]| -> Option<Vec<(f64, Vec<f64>)>> {
        let (c, k) = (q[0], q[1]);
        points
            .iter()
            .map(|p| {
                let gap = p.orifice_diameter - k * p.equivalent_diameter;
                if !(gap > 0.0) || !(c > 0.0) {
                    return None;
                }
                let scale = p.bulk_density * p.gravity.sqrt();
                let f = c * scale * gap.powf(2.5);
                let df_dc = scale * gap.powf(2.5);
                let df_dk = -2.5 * c * scale * gap.powf(1.5) * p.equivalent_diameter;
                let s = p.rate_error;
                Some(((p.rate - f) / s, vec![-df_dc / s, -df_dk / s]))
            })
            .collect()
    };
    let fit: Fit = levenberg_marquardt(&start, model, 200).ok_or_else(|| {
        format!("AR {aspect_ratio}: the Beverloo fit found no solution (singular Jacobian)")
    })?;
    let (c, k) = (fit.params[0], fit.params[1]);
    let se = fit.standard_errors();
    let ci = fit.ci95();
    let residuals = points
        .iter()
        .map(|p| {
            let f = beverloo_rate(c, k, p).unwrap_or(0.0);
            Residual {
                line: p.line,
                orifice_diameter: p.orifice_diameter,
                rate: p.rate,
                rate_error: p.rate_error,
                fitted_rate: f,
                residual: p.rate - f,
                normalized: (p.rate - f) / p.rate_error,
            }
        })
        .collect();
    let n = points.len() as f64;
    Ok(BeverlooFit {
        aspect_ratio,
        points: points.len(),
        c,
        k,
        c_standard_error: se[0],
        k_standard_error: se[1],
        c_ci95: ci[0],
        k_ci95: ci[1],
        correlation: fit.correlation(0, 1),
        chi2: fit.chi2,
        dof: fit.dof(),
        reduced_chi2: fit.reduced_chi2().is_finite().then(|| fit.reduced_chi2()),
        converged: fit.converged,
        residuals,
        mean_bulk_density: points.iter().map(|p| p.bulk_density).sum::<f64>() / n,
        mean_equivalent_diameter: points.iter().map(|p| p.equivalent_diameter).sum::<f64>() / n,
        gravity: points.iter().map(|p| p.gravity).sum::<f64>() / n,
        c_at_reference_k: fit_c_at_fixed_k(points, REFERENCE_K),
    })
}

/// A fitted `y(AR) = sum_k p_k (ln AR)^k`, `k <= degree`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ShapeLaw {
    /// Human-readable form, e.g. `C(AR) = p0 + p1 ln(AR) + p2 ln(AR)^2`.
    pub form: String,
    pub degree: usize,
    pub coefficients: Vec<f64>,
    pub standard_errors: Vec<f64>,
    pub ci95: Vec<f64>,
    pub chi2: f64,
    pub dof: usize,
    pub reduced_chi2: Option<f64>,
    /// Aspect ratio at the extremum of the quadratic and whether it is a maximum,
    /// with a 95% interval from the delta method (in ln AR, mapped back).
    pub extremum: Option<Extremum>,
    pub residuals: Vec<LawResidual>,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Extremum {
    pub aspect_ratio: f64,
    pub maximum: bool,
    pub aspect_ratio_ci95: [f64; 2],
    pub value: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct LawResidual {
    pub aspect_ratio: f64,
    pub value: f64,
    pub standard_error: f64,
    pub fitted: f64,
    pub residual: f64,
    pub normalized: f64,
}

impl ShapeLaw {
    pub fn eval(&self, aspect_ratio: f64) -> f64 {
        let x = aspect_ratio.ln();
        self.coefficients
            .iter()
            .enumerate()
            .map(|(k, p)| p * x.powi(k as i32))
            .sum()
    }
}

/// Fits `values(AR)` (with standard errors) by a polynomial in `ln AR` of degree
/// `min(2, n - 1)`: quadratic from three aspect ratios up (with three it interpolates).
pub fn fit_shape_law(name: &str, data: &[(f64, f64, f64)]) -> Option<ShapeLaw> {
    let n = data.len();
    if n == 0 {
        return None;
    }
    let degree = 2.min(n - 1);
    let rows: Vec<Vec<f64>> = data
        .iter()
        .map(|(ar, _, _)| (0..=degree).map(|k| ar.ln().powi(k as i32)).collect())
        .collect();
    let y: Vec<f64> = data.iter().map(|d| d.1).collect();
    let s: Vec<f64> = data.iter().map(|d| d.2).collect();
    let fit = linear_fit(&rows, &y, &s)?;
    let terms = ["", " ln(AR)", " ln(AR)^2"];
    let form = format!(
        "{name}(AR) = {}",
        (0..=degree)
            .map(|k| format!("p{k}{}", terms[k]))
            .collect::<Vec<_>>()
            .join(" + ")
    );
    let se = fit.standard_errors();
    let ci = fit.ci95();
    let p = &fit.params;
    let extremum = (degree == 2 && p[2] != 0.0).then(|| {
        let x = -p[1] / (2.0 * p[2]);
        // Delta method on x* = -p1 / (2 p2).
        let g = [0.0, -1.0 / (2.0 * p[2]), p[1] / (2.0 * p[2] * p[2])];
        let scale = fit.error_scale();
        let mut var = 0.0;
        for a in 0..3 {
            for b in 0..3 {
                var += g[a] * g[b] * fit.covariance[a][b] * scale;
            }
        }
        let half = 1.959964 * var.max(0.0).sqrt();
        Extremum {
            aspect_ratio: x.exp(),
            maximum: p[2] < 0.0,
            aspect_ratio_ci95: [(x - half).exp(), (x + half).exp()],
            value: p[0] + p[1] * x + p[2] * x * x,
        }
    });
    let mut law = ShapeLaw {
        form,
        degree,
        coefficients: fit.params.clone(),
        standard_errors: se,
        ci95: ci,
        chi2: fit.chi2,
        dof: fit.dof(),
        reduced_chi2: fit.reduced_chi2().is_finite().then(|| fit.reduced_chi2()),
        extremum,
        residuals: Vec::new(),
    };
    law.residuals = data
        .iter()
        .map(|&(ar, v, s)| {
            let f = law.eval(ar);
            LawResidual {
                aspect_ratio: ar,
                value: v,
                standard_error: s,
                fitted: f,
                residual: v - f,
                normalized: (v - f) / s,
            }
        })
        .collect();
    Some(law)
}

/// Measured rates of the aspect ratios that share an orifice diameter, and which
/// flows fastest: the question the literature disagrees on (the paper: spheres; a
/// 2024 hourglass study: maxima near AR 0.6 and 1.5), answered with error bars.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Comparison {
    pub orifice_diameter: f64,
    /// `(AR, W, standard error)`, by AR.
    pub rates: Vec<(f64, f64, f64)>,
    pub fastest_aspect_ratio: f64,
    /// `(W_fastest - W_second) / sqrt(err_1^2 + err_2^2)`: above 2, the order of the two
    /// fastest is resolved at about 95%.
    pub lead_in_standard_errors: Option<f64>,
}

/// `C` of one aspect ratio in the shared-`k` fit.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SharedC {
    pub aspect_ratio: f64,
    pub points: usize,
    pub c: f64,
    pub c_standard_error: f64,
    pub c_ci95: f64,
}

/// One `k` for every aspect ratio, one `C` per aspect ratio, fitted jointly. Over a
/// narrow range of D0 (a few particle sizes above jamming, as on a small machine)
/// the per-AR `C` and `k` trade off almost perfectly (correlation near -1), so their
/// intervals are wide even where W is measured to 5%; with `k` shared, `C(AR)` is
/// determined by the rates' ratios at equal D0. Whether `k` really is shared is
/// tested against the free-`k` fits: `delta_chi2` (shared minus the sum of per-AR
/// chi2) is chi2-distributed with `delta_dof` degrees of freedom if it is.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SharedKFit {
    pub k: f64,
    pub k_standard_error: f64,
    pub k_ci95: f64,
    pub per_aspect_ratio: Vec<SharedC>,
    pub chi2: f64,
    pub dof: usize,
    pub reduced_chi2: Option<f64>,
    pub converged: bool,
    /// C(AR) as a quadratic in ln AR, fitted to the shared-k C's.
    pub c_of_ar: Option<ShapeLaw>,
    /// Its chi2 minus the summed chi2 of the per-AR (free k) fits over the same ARs.
    pub delta_chi2: Option<f64>,
    pub delta_dof: Option<usize>,
}

/// The shared-`k` fit over every aspect ratio with at least one steady point (an AR
/// with one point adds its own `C` and no information on `k`). `None` with fewer
/// than two aspect ratios or no degree of freedom.
pub fn fit_shared_k(points: &[RatePoint], per: &[BeverlooFit]) -> Option<SharedKFit> {
    let ars = distinct_values(points.iter().map(|p| p.aspect_ratio));
    let m = ars.len();
    if m < 2 || points.len() <= m + 1 {
        return None;
    }
    let group = |p: &RatePoint| ars.iter().position(|a| same(*a, p.aspect_ratio)).unwrap();
    let k_max = points
        .iter()
        .map(|p| p.orifice_diameter / p.equivalent_diameter)
        .fold(f64::INFINITY, f64::min);
    // Start: k from the per-AR fits (inverse-variance mean), inside D0 > k d_v; each C
    // then by weighted linear least squares at that k.
    let (kw, kwsum) = per
        .iter()
        .filter(|f| f.k_standard_error > 0.0 && f.k.is_finite())
        .fold((0.0, 0.0), |(s, w), f| {
            let wi = f.k_standard_error.powi(-2);
            (s + wi * f.k, w + wi)
        });
    let k0 = if kwsum > 0.0 { kw / kwsum } else { 1.5 }.clamp(0.0, 0.9 * k_max);
    let shape = |p: &RatePoint, k: f64| {
        let gap = p.orifice_diameter - k * p.equivalent_diameter;
        (gap > 0.0).then(|| p.bulk_density * p.gravity.sqrt() * gap.powf(2.5))
    };
    let mut start = vec![0.0; m + 1];
    for (g, &ar) in ars.iter().enumerate() {
        let (num, den) =
            points
                .iter()
                .filter(|p| same(p.aspect_ratio, ar))
                .fold((0.0, 0.0), |(n, d), p| {
                    let s = shape(p, k0).unwrap_or(0.0);
                    (
                        n + p.rate * s / p.rate_error.powi(2),
                        d + s * s / p.rate_error.powi(2),
                    )
                });
        start[g] = if den > 0.0 { num / den } else { 0.58 };
    }
    start[m] = k0;
    let model = |q: &[f64]| -> Option<Vec<(f64, Vec<f64>)>> {
        let k = q[m];
        points
            .iter()
            .map(|p| {
                let g = group(p);
                let c = q[g];
                let gap = p.orifice_diameter - k * p.equivalent_diameter;
                if !(gap > 0.0) || !(c > 0.0) {
                    return None;
                }
                let scale = p.bulk_density * p.gravity.sqrt();
                let f = c * scale * gap.powf(2.5);
                let mut grad = vec![0.0; m + 1];
                grad[g] = -scale * gap.powf(2.5) / p.rate_error;
                grad[m] = 2.5 * c * scale * gap.powf(1.5) * p.equivalent_diameter / p.rate_error;
                Some(((p.rate - f) / p.rate_error, grad))
            })
            .collect()
    };
    let fit = levenberg_marquardt(&start, model, 400)?;
    let se = fit.standard_errors();
    let ci = fit.ci95();
    let per_c: Vec<SharedC> = ars
        .iter()
        .enumerate()
        .map(|(g, &ar)| SharedC {
            aspect_ratio: ar,
            points: points.iter().filter(|p| same(p.aspect_ratio, ar)).count(),
            c: fit.params[g],
            c_standard_error: se[g],
            c_ci95: ci[g],
        })
        .collect();
    let c_data: Vec<(f64, f64, f64)> = per_c
        .iter()
        .filter(|c| c.c_standard_error > 0.0)
        .map(|c| (c.aspect_ratio, c.c, c.c_standard_error))
        .collect();
    // The free-k comparison needs every AR of this fit to have its own free-k fit, or a
    // single point (which its own C fits exactly: no chi2, no dof, in either fit).
    let comparable = ars.iter().all(|ar| {
        per.iter().any(|f| same(f.aspect_ratio, *ar))
            || points.iter().filter(|p| same(p.aspect_ratio, *ar)).count() == 1
    });
    let free_chi2: f64 = per.iter().map(|f| f.chi2).sum();
    let free_dof: usize = per.iter().map(|f| f.dof).sum();
    Some(SharedKFit {
        k: fit.params[m],
        k_standard_error: se[m],
        k_ci95: ci[m],
        per_aspect_ratio: per_c,
        chi2: fit.chi2,
        dof: fit.dof(),
        reduced_chi2: fit.reduced_chi2().is_finite().then(|| fit.reduced_chi2()),
        converged: fit.converged,
        c_of_ar: fit_shape_law("C (shared k)", &c_data),
        delta_chi2: comparable.then_some(fit.chi2 - free_chi2),
        delta_dof: comparable.then(|| fit.dof().saturating_sub(free_dof)),
    })
}

/// Everything `ellipdem fit` writes to `fit.json`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SweepFit {
    pub per_aspect_ratio: Vec<BeverlooFit>,
    /// Aspect ratios that could not be fitted, and why.
    pub not_fitted: Vec<String>,
    pub c_of_ar: Option<ShapeLaw>,
    pub k_of_ar: Option<ShapeLaw>,
    pub comparisons: Vec<Comparison>,
    /// Rows not used, with their line and reason (not steady, ...).
    pub excluded: Vec<String>,
    /// One k for all aspect ratios (see [`SharedKFit`]).
    pub shared_k: Option<SharedKFit>,
}

fn same(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1e-300)
}

/// The distinct values (by [`same`]), ascending: the aspect ratios or orifices of a sweep.
fn distinct_values(values: impl Iterator<Item = f64>) -> Vec<f64> {
    let mut v: Vec<f64> = values.collect();
    v.sort_by(f64::total_cmp);
    v.dedup_by(|a, b| same(*a, *b));
    v
}

/// What [`fit_over_fills`] gives: the fill groups, the merged point of each group that
/// has one, and the fit over those points.
#[derive(Clone, Debug)]
pub struct FillsFit {
    pub groups: Vec<super::replicates::FillGroup>,
    pub points: Vec<RatePoint>,
    pub fit: SweepFit,
}

/// What `ellipdem fit` fits: one point per (AR, D0), the mean over its fills with the
/// over-fill error (docs/PHYSICS.md §5; jammed fills become its jamming probability),
/// then [`fit_sweep`] over those points.
pub fn fit_over_fills(
    fills: &[RatePoint],
    unsteady: &[UnsteadyFill],
    excluded: Vec<String>,
) -> FillsFit {
    let groups = super::replicates::group_fills(fills, unsteady);
    let points: Vec<RatePoint> = groups.iter().filter_map(|g| g.merged).collect();
    let fit = fit_sweep(&points, excluded);
    FillsFit {
        groups,
        points,
        fit,
    }
}

/// Groups the points by aspect ratio, fits Beverloo per group, then C(AR) and k(AR).
pub fn fit_sweep(points: &[RatePoint], excluded: Vec<String>) -> SweepFit {
    let ars = distinct_values(points.iter().map(|p| p.aspect_ratio));
    let mut per = Vec::new();
    let mut not_fitted = Vec::new();
    for &ar in &ars {
        let group: Vec<RatePoint> = points
            .iter()
            .copied()
            .filter(|p| same(p.aspect_ratio, ar))
            .collect();
        match fit_beverloo(ar, &group) {
            Ok(f) => per.push(f),
            Err(e) => not_fitted.push(e),
        }
    }
    let c_data: Vec<(f64, f64, f64)> = per
        .iter()
        .filter(|f| f.c_standard_error > 0.0)
        .map(|f| (f.aspect_ratio, f.c, f.c_standard_error))
        .collect();
    let k_data: Vec<(f64, f64, f64)> = per
        .iter()
        .filter(|f| f.k_standard_error > 0.0)
        .map(|f| (f.aspect_ratio, f.k, f.k_standard_error))
        .collect();
    let d0s = distinct_values(points.iter().map(|p| p.orifice_diameter));
    let mut comparisons = Vec::new();
    for &d0 in &d0s {
        let mut rates: Vec<(f64, f64, f64)> = Vec::new();
        for &ar in &ars {
            // Replicates (same AR and D0, e.g. several seeds) are merged by the
            // inverse-variance weighted mean.
            let reps: Vec<&RatePoint> = points
                .iter()
                .filter(|p| same(p.orifice_diameter, d0) && same(p.aspect_ratio, ar))
                .collect();
            if reps.is_empty() {
                continue;
            }
            let wsum: f64 = reps.iter().map(|p| p.rate_error.powi(-2)).sum();
            let mean = reps
                .iter()
                .map(|p| p.rate * p.rate_error.powi(-2))
                .sum::<f64>()
                / wsum;
            rates.push((ar, mean, wsum.powf(-0.5)));
        }
        if rates.len() < 2 {
            continue;
        }
        let mut order: Vec<usize> = (0..rates.len()).collect();
        order.sort_by(|&a, &b| rates[b].1.total_cmp(&rates[a].1));
        let (first, second) = (rates[order[0]], rates[order[1]]);
        comparisons.push(Comparison {
            orifice_diameter: d0,
            fastest_aspect_ratio: first.0,
            lead_in_standard_errors: Some(
                (first.1 - second.1) / (first.2.powi(2) + second.2.powi(2)).sqrt(),
            ),
            rates,
        });
    }
    let shared_k = fit_shared_k(points, &per);
    SweepFit {
        per_aspect_ratio: per,
        not_fitted,
        c_of_ar: fit_shape_law("C", &c_data),
        k_of_ar: fit_shape_law("k", &k_data),
        comparisons,
        excluded,
        shared_k,
    }
}

/// The rows of a `sweep.csv` as `fit` reads them.
#[derive(Clone, Debug, Default)]
pub struct SweepRows {
    /// Steady runs.
    pub points: Vec<RatePoint>,
    /// Runs with a status other than steady whose aspect ratio and orifice parse: the
    /// jammed ones count towards their point's jamming probability.
    pub unsteady: Vec<UnsteadyFill>,
    /// One line per row not fitted, saying why.
    pub excluded: Vec<String>,
}

/// Reads the points of a `sweep.csv` (see `crate::sweep`): rows with status `steady`
/// are used; others are listed as excluded. Errors name the line, the column, the
/// value and what is allowed.
pub fn points_from_csv(text: &str, source: &str) -> Result<(Vec<RatePoint>, Vec<String>)> {
    let rows = rows_from_csv(text, source)?;
    Ok((rows.points, rows.excluded))
}

/// [`points_from_csv`], with the runs that gave no steady rate kept as [`UnsteadyFill`]s.
pub fn rows_from_csv(text: &str, source: &str) -> Result<SweepRows> {
    let table = crate::sweep::parse_csv(text, source)?;
    let col = |name: &str| -> Result<usize> {
        table.header.iter().position(|h| h == name).ok_or_else(|| {
            Error::config(
                format!("{source}: header"),
                format!("columns {}", table.header.join(",")),
                format!("a `{name}` column (as written by `ellipdem sweep`)"),
            )
        })
    };
    let (c_ar, c_d0, c_dv, c_rho, c_g, c_w, c_err, c_status) = (
        col("aspect_ratio")?,
        col("orifice_diameter")?,
        col("equivalent_diameter")?,
        col("bulk_density")?,
        col("gravity")?,
        col("rate")?,
        col("rate_error")?,
        col("status")?,
    );
    let mut points = Vec::new();
    let mut excluded = Vec::new();
    let mut unsteady = Vec::new();
    for (row_index, row) in table.rows.iter().enumerate() {
        let line = row_index + 2;
        let status = row[c_status].as_str();
        if status != "steady" {
            excluded.push(format!(
                "line {line}: status `{status}` (only steady runs are fitted)"
            ));
            if let (Ok(ar), Ok(d0)) = (
                row[c_ar].trim().parse::<f64>(),
                row[c_d0].trim().parse::<f64>(),
            ) {
                unsteady.push(UnsteadyFill {
                    line,
                    aspect_ratio: ar,
                    orifice_diameter: d0,
                    status: status.to_string(),
                });
            }
            continue;
        }
        let number = |c: usize, allowed: &str, ok: &dyn Fn(f64) -> bool| -> Result<f64> {
            let raw = row[c].trim();
            match raw.parse::<f64>() {
                Ok(v) if v.is_finite() && ok(v) => Ok(v),
                _ => Err(Error::config(
                    format!("{source}: line {line}, column `{}`", table.header[c]),
                    format!("\"{raw}\""),
                    allowed.to_string(),
                )),
            }
        };
        let positive = |v: f64| v > 0.0;
        points.push(RatePoint {
            line,
            aspect_ratio: number(
                c_ar,
                "an aspect ratio > 0 (ellipsoids of no single AR cannot be fitted)",
                &positive,
            )?,
            orifice_diameter: number(c_d0, "a length > 0 (m)", &positive)?,
            equivalent_diameter: number(c_dv, "a length > 0 (m)", &positive)?,
            bulk_density: number(c_rho, "a density > 0 (kg/m^3)", &positive)?,
            gravity: number(c_g, "an acceleration > 0 (m/s^2)", &positive)?,
            rate: number(
                c_w,
                "a discharge rate > 0 (kg/s) for a steady run",
                &positive,
            )?,
            rate_error: number(
                c_err,
                "a standard error > 0 (kg/s) for a steady run",
                &positive,
            )?,
        });
    }
    Ok(SweepRows {
        points,
        unsteady,
        excluded,
    })
}

impl SweepFit {
    pub fn to_json(&self) -> Value {
        json!({
            "model": "W = C rho_b sqrt(g) (D0 - k d_v)^(5/2); rho_b measured per run; weights 1/sigma_W^2; \
                      95% intervals t_{0.975,dof} x Jacobian standard error scaled by max(1, chi2/dof)",
            "per_aspect_ratio": self.per_aspect_ratio,
            "not_fitted": self.not_fitted,
            "c_of_ar": self.c_of_ar,
            "k_of_ar": self.k_of_ar,
                        "comparisons": self.comparisons,
            "excluded": self.excluded,
            "shared_k": self.shared_k,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn synthetic(c: f64, k: f64, ar: f64, noise: &[f64]) -> Vec<RatePoint> {
        let d = 0.004;
        [0.016, 0.020, 0.024, 0.028, 0.032]
            .iter()
            .zip(noise)
            .enumerate()
            .map(|(i, (&d0, &e))| {
                let mut p = RatePoint {
                    line: i + 2,
                    aspect_ratio: ar,
                    orifice_diameter: d0,
                    equivalent_diameter: d,
                    bulk_density: 1500.0 + 10.0 * i as f64,
                    gravity: 9.81,
                    rate: 0.0,
                    rate_error: 0.0,
                };
                let w = beverloo_rate(c, k, &p).unwrap();
                p.rate_error = 0.01 * w;
                p.rate = w + e * p.rate_error;
                p
            })
            .collect()
    }

    /// With k held at the value that made the data, C comes back exactly, and from
    /// noisy data within an interval narrower than the free fit's (one parameter);
    /// held at a k below the data's, C comes out lower (larger gaps `D0 - k d` carry
    /// the same rates) and chi2/dof shows the misfit.
    #[test]
    fn c_at_fixed_k_recovers_c_and_is_tighter() {
        let exact = fit_c_at_fixed_k(&synthetic(0.58, 1.5, 1.0, &[0.0; 5]), 1.5).unwrap();
        assert!((exact.c - 0.58).abs() < 1e-12, "{exact:?}");
        assert!(exact.reduced_chi2.unwrap() < 1e-20);
        let noisy = synthetic(0.58, 1.5, 1.0, &[0.8, -1.1, 0.4, 0.9, -0.7]);
        let free = fit_beverloo(1.0, &noisy).unwrap();
        let fixed = free.c_at_reference_k.clone().unwrap();
        assert_eq!(fixed.k, REFERENCE_K);
        assert!((fixed.c - 0.58).abs() < fixed.c_ci95, "{fixed:?}");
        assert!(fixed.c_ci95 < 0.5 * free.c_ci95, "{fixed:?} vs {free:?}");
        let other = fit_c_at_fixed_k(&synthetic(0.62, 2.1, 1.0, &[0.0; 5]), 1.5).unwrap();
        assert!(
            other.c < 0.62 && other.reduced_chi2.unwrap() > 10.0,
            "{other:?}"
        );
        // An orifice at k d_v has no Beverloo rate.
        let mut small = synthetic(0.58, 1.5, 1.0, &[0.0; 5]);
        small[0].orifice_diameter = 1.5 * small[0].equivalent_diameter;
        assert!(fit_c_at_fixed_k(&small, 1.5).is_none());
    }

    /// Exact synthetic data: C and k recovered to 1e-8; noisy data (1% errors, offsets
    /// of about one sigma): within their 95% intervals.
    #[test]
    fn recovers_known_c_and_k() {
        let exact = fit_beverloo(1.0, &synthetic(0.58, 1.5, 1.0, &[0.0; 5])).unwrap();
        assert!(
            (exact.c - 0.58).abs() < 1e-8 && (exact.k - 1.5).abs() < 1e-7,
            "{exact:?}"
        );
        let noisy = fit_beverloo(
            1.0,
            &synthetic(0.62, 2.1, 1.0, &[0.8, -1.1, 0.4, 0.9, -0.7]),
        )
        .unwrap();
        assert!((noisy.c - 0.62).abs() < noisy.c_ci95, "{noisy:?}");
        assert!((noisy.k - 2.1).abs() < noisy.k_ci95, "{noisy:?}");
        assert!(noisy.c_ci95 > 0.0 && noisy.c_ci95 < 0.1, "{noisy:?}");
        assert_eq!(noisy.dof, 3);
        // A wrong model fits badly: 2.5 is not 1.5 (rates from a 3/2 law).
        let mut bad = synthetic(0.58, 1.5, 1.0, &[0.0; 5]);
        for p in bad.iter_mut() {
            p.rate = 0.58
                * p.bulk_density
                * 9.81f64.sqrt()
                * (p.orifice_diameter - 0.006).powf(1.5)
                * 0.05;
            p.rate_error = 0.01 * p.rate;
        }
        let f = fit_beverloo(1.0, &bad).unwrap();
        assert!(f.reduced_chi2.unwrap() > 10.0, "{f:?}");
    }

    /// Shared k: three ARs with C = 0.50, 0.58, 0.54 and one k = 1.8 come back (exact data
    /// to 1e-7, noisy data within the intervals, tighter than any per-AR k); with k
    /// differing by AR (1.2, 1.8, 2.4) the shared fit fails its chi2 against the free fits.
    #[test]
    fn shared_k_recovers_one_k_and_detects_several() {
        let noise = [[0.0; 5]; 3];
        let fit_of = |cs: [f64; 3], ks: [f64; 3], noise: &[[f64; 5]; 3]| {
            let pts: Vec<RatePoint> = [0.5, 1.0, 2.0]
                .iter()
                .enumerate()
                .flat_map(|(g, &ar)| synthetic(cs[g], ks[g], ar, &noise[g]))
                .collect();
            fit_sweep(&pts, vec![])
        };
        let exact = fit_of([0.50, 0.58, 0.54], [1.8; 3], &noise)
            .shared_k
            .unwrap();
        assert!((exact.k - 1.8).abs() < 1e-7, "{exact:?}");
        for (c, want) in exact.per_aspect_ratio.iter().zip([0.50, 0.58, 0.54]) {
            assert!((c.c - want).abs() < 1e-7, "{exact:?}");
        }
        let noisy_noise = [
            [0.8, -1.1, 0.4, 0.9, -0.7],
            [-0.3, 0.6, -1.2, 0.2, 1.0],
            [1.1, 0.1, -0.5, -0.9, 0.4],
        ];
        let sweep = fit_of([0.50, 0.58, 0.54], [1.8; 3], &noisy_noise);
        let noisy = sweep.shared_k.unwrap();
        assert!((noisy.k - 1.8).abs() < noisy.k_ci95, "{noisy:?}");
        for (c, want) in noisy.per_aspect_ratio.iter().zip([0.50, 0.58, 0.54]) {
            assert!((c.c - want).abs() < c.c_ci95, "{noisy:?}");
        }
        let tightest_free = sweep
            .per_aspect_ratio
            .iter()
            .map(|f| f.k_ci95)
            .fold(f64::INFINITY, f64::min);
        assert!(noisy.k_ci95 < tightest_free, "{noisy:?}");
        assert_eq!((noisy.dof, noisy.delta_dof), (11, Some(2)));
        // Each AR's own k differs by 0.6 d_v: far outside 1% errors.
        let several = fit_of([0.50, 0.58, 0.54], [1.2, 1.8, 2.4], &noise)
            .shared_k
            .unwrap();
        assert!(several.delta_chi2.unwrap() > 100.0, "{several:?}");
    }

    /// C(AR) = 0.6 - 0.05 ln^2 AR and k(AR) = 1.5 + 0.3 ln^2 AR: the laws recover the
    /// coefficients and put the extremum at AR 1 (a maximum of C, a minimum of k).
    #[test]
    fn shape_laws_recover_quadratics_in_ln_ar() {
        let mut points = Vec::new();
        for ar in [0.3, 0.5, 1.0, 2.0, 3.0] {
            let x: f64 = f64::ln(ar);
            points.extend(synthetic(
                0.6 - 0.05 * x * x,
                1.5 + 0.3 * x * x,
                ar,
                &[0.0; 5],
            ));
        }
        let fit = fit_sweep(&points, vec![]);
        assert_eq!(fit.per_aspect_ratio.len(), 5);
        let c = fit.c_of_ar.unwrap();
        assert!(
            (c.coefficients[0] - 0.6).abs() < 1e-6 && (c.coefficients[2] + 0.05).abs() < 1e-6,
            "{c:?}"
        );
        let e = c.extremum.unwrap();
        assert!(e.maximum && (e.aspect_ratio - 1.0).abs() < 1e-4, "{e:?}");
        let k = fit.k_of_ar.unwrap();
        assert!(!k.extremum.unwrap().maximum);
        assert!((k.coefficients[2] - 0.3).abs() < 1e-5, "{k:?}");
        assert!(k.residuals.iter().all(|r| r.normalized.abs() < 1e-3));
        // Spheres flow fastest at every shared orifice in this synthetic set.
        assert!(fit
            .comparisons
            .iter()
            .all(|c| c.fastest_aspect_ratio == 1.0));
    }

    #[test]
    fn csv_errors_name_line_column_and_value() {
        let header = "point,aspect_ratio,orifice_diameter,equivalent_diameter,bulk_density,gravity,rate,rate_error,status\n";
        let text = format!("{header}a,1,0.02,0.004,1500,9.81,0.1,0.001,steady\nb,1,0.024,0.004,1500,9.81,abc,0.001,steady\n");
        let e = points_from_csv(&text, "sweep.csv").unwrap_err().to_string();
        assert!(
            e.contains("line 3") && e.contains("`rate`") && e.contains("abc"),
            "{e}"
        );
        let text = format!("{header}a,1,0.02,0.004,1500,9.81,,,jammed\n");
        let (p, ex) = points_from_csv(&text, "sweep.csv").unwrap();
        assert!(p.is_empty() && ex[0].contains("line 2") && ex[0].contains("jammed"));
        let e = points_from_csv("point,status\nx,steady\n", "s.csv")
            .unwrap_err()
            .to_string();
        assert!(e.contains("aspect_ratio"), "{e}");
        let f = fit_beverloo(1.0, &synthetic(0.58, 1.5, 1.0, &[0.0])[..1]).unwrap_err();
        assert!(f.contains("at least 2"), "{f}");
    }
}
