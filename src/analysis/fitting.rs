//! Small least-squares toolkit for the analysis fits (Beverloo, Janssen, C(AR),
//! k(AR)): dense linear solves, weighted linear least squares, Levenberg–Marquardt
//! for a few parameters with the Jacobian covariance, and Student-t quantiles for
//! confidence intervals. Nothing here knows about granular physics.
//!
//! References: Press et al., *Numerical Recipes* (3rd ed.) §15.4 (linear least
//! squares), §15.5 (Levenberg–Marquardt and the covariance `(J^T J)^-1`), §6.4 (the
//! incomplete beta function and Student's distribution).

/// Solves `a x = b` by Gaussian elimination with partial pivoting; `None` when `a` is
/// singular to working precision.
pub fn solve(a: &[Vec<f64>], b: &[f64]) -> Option<Vec<f64>> {
    let n = b.len();
    let mut m: Vec<Vec<f64>> = a.to_vec();
    let mut x = b.to_vec();
    let scale = a
        .iter()
        .flat_map(|r| r.iter())
        .fold(0.0f64, |s, v| s.max(v.abs()));
    if !(scale > 0.0) || !scale.is_finite() {
        return None;
    }
    for col in 0..n {
        let pivot = (col..n).max_by(|&i, &j| m[i][col].abs().total_cmp(&m[j][col].abs()))?;
        if !(m[pivot][col].abs() > 1e-14 * scale) {
            return None;
        }
        m.swap(col, pivot);
        x.swap(col, pivot);
        let (upper, lower) = m.split_at_mut(col + 1);
        let pivot_row = &upper[col];
        for (offset, row) in lower.iter_mut().enumerate() {
            let f = row[col] / pivot_row[col];
            for (a, b) in row[col..].iter_mut().zip(&pivot_row[col..]) {
                *a -= f * b;
            }
            x[col + 1 + offset] -= f * x[col];
        }
    }
    for col in (0..n).rev() {
        let mut s = x[col];
        for k in col + 1..n {
            s -= m[col][k] * x[k];
        }
        x[col] = s / m[col][col];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// Inverse of a small matrix, column by column; `None` when singular.
pub fn invert(a: &[Vec<f64>]) -> Option<Vec<Vec<f64>>> {
    let n = a.len();
    let mut inv = vec![vec![0.0; n]; n];
    for col in 0..n {
        let mut e = vec![0.0; n];
        e[col] = 1.0;
        let x = solve(a, &e)?;
        for row in 0..n {
            inv[row][col] = x[row];
        }
    }
    Some(inv)
}

/// A least-squares fit of `p` parameters to `n` points.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Fit {
    pub params: Vec<f64>,
    /// `(J^T J)^-1` of the weighted residuals: the covariance when the weights are
    /// the true inverse standard errors.
    pub covariance: Vec<Vec<f64>>,
    /// Sum of squared weighted residuals.
    pub chi2: f64,
    pub points: usize,
    pub iterations: usize,
    pub converged: bool,
}

impl Fit {
    pub fn dof(&self) -> usize {
        self.points.saturating_sub(self.params.len())
    }

    /// `chi2 / dof` (NaN without degrees of freedom).
    pub fn reduced_chi2(&self) -> f64 {
        if self.dof() == 0 {
            f64::NAN
        } else {
            self.chi2 / self.dof() as f64
        }
    }

    /// Factor the covariance is scaled by for the reported errors: `max(1, chi2/dof)`.
    /// With the weights from measured standard errors, a scatter larger than those
    /// errors inflates the parameter errors (the errors were underestimated or the
    /// model misses something); a smaller scatter never shrinks them below what the
    /// measurement errors alone imply (with 3–6 points per fit, chi2/dof < 1 is mostly
    /// luck). Without degrees of freedom the factor is 1.
    pub fn error_scale(&self) -> f64 {
        let r = self.reduced_chi2();
        if r.is_finite() {
            r.max(1.0)
        } else {
            1.0
        }
    }

    /// Standard errors of the parameters (scaled by [`Fit::error_scale`]).
    pub fn standard_errors(&self) -> Vec<f64> {
        let s = self.error_scale();
        (0..self.params.len())
            .map(|i| (self.covariance[i][i] * s).max(0.0).sqrt())
            .collect()
    }

    /// Half-widths of the two-sided 95% confidence intervals: `t_{0.975, dof}` times
    /// the standard error (the normal quantile 1.96 when dof is 0, with a warning in
    /// the output: such an interval only reflects the input errors).
    pub fn ci95(&self) -> Vec<f64> {
        let t = if self.dof() > 0 {
            student_t_quantile(0.975, self.dof() as f64)
        } else {
            1.959964
        };
        self.standard_errors().iter().map(|e| t * e).collect()
    }

    /// Correlation coefficient of parameters `i` and `j`.
    pub fn correlation(&self, i: usize, j: usize) -> f64 {
        let c = &self.covariance;
        c[i][j] / (c[i][i] * c[j][j]).sqrt()
    }
}

/// Weighted linear least squares `y ~ sum_k p_k basis_k(x)`: `rows[i]` holds the
/// basis values of point `i`, `sigma[i]` its standard error.
pub fn linear_fit(rows: &[Vec<f64>], y: &[f64], sigma: &[f64]) -> Option<Fit> {
    let n = y.len();
    let p = rows.first()?.len();
    if n < p || rows.len() != n || sigma.len() != n {
        return None;
    }
    let mut ata = vec![vec![0.0; p]; p];
    let mut atb = vec![0.0; p];
    for i in 0..n {
        let w = 1.0 / (sigma[i] * sigma[i]);
        if !w.is_finite() || !(w > 0.0) {
            return None;
        }
        for a in 0..p {
            atb[a] += w * rows[i][a] * y[i];
            for b in 0..p {
                ata[a][b] += w * rows[i][a] * rows[i][b];
            }
        }
    }
    let covariance = invert(&ata)?;
    let params: Vec<f64> = (0..p)
        .map(|a| (0..p).map(|b| covariance[a][b] * atb[b]).sum())
        .collect();
    let chi2 = (0..n)
        .map(|i| {
            let f: f64 = (0..p).map(|a| params[a] * rows[i][a]).sum();
            ((y[i] - f) / sigma[i]).powi(2)
        })
        .sum();
    Some(Fit {
        params,
        covariance,
        chi2,
        points: n,
        iterations: 1,
        converged: true,
    })
}

/// Levenberg–Marquardt on weighted residuals. `model(p)` returns, for every point,
/// the weighted residual `(y_i - f_i(p)) / sigma_i` and its gradient with respect to
/// `p` (that is, `-(df_i/dp) / sigma_i`), or `None` where `p` is outside the model's
/// domain (the step is then rejected and the damping raised).
pub fn levenberg_marquardt<M>(start: &[f64], mut model: M, max_iterations: usize) -> Option<Fit>
where
    M: FnMut(&[f64]) -> Option<Vec<(f64, Vec<f64>)>>,
{
    let p = start.len();
    let mut params = start.to_vec();
    let mut current = model(&params)?;
    let chi2_of = |rows: &[(f64, Vec<f64>)]| rows.iter().map(|r| r.0 * r.0).sum::<f64>();
    let mut chi2 = chi2_of(&current);
    let mut lambda = 1e-3;
    let mut converged = false;
    let mut iterations = 0;
    while iterations < max_iterations {
        iterations += 1;
        // Normal equations of the linearised problem: (J^T J + lambda diag) dp = -J^T r.
        let mut jtj = vec![vec![0.0; p]; p];
        let mut jtr = vec![0.0; p];
        for (r, g) in &current {
            for a in 0..p {
                jtr[a] -= g[a] * r;
                for b in 0..p {
                    jtj[a][b] += g[a] * g[b];
                }
            }
        }
        let mut improved = false;
        for _ in 0..40 {
            let mut damped = jtj.clone();
            for a in 0..p {
                damped[a][a] += lambda * jtj[a][a].max(1e-300);
            }
            let Some(step) = solve(&damped, &jtr) else {
                lambda *= 10.0;
                continue;
            };
            let trial: Vec<f64> = (0..p).map(|a| params[a] + step[a]).collect();
            if let Some(rows) = model(&trial) {
                let trial_chi2 = chi2_of(&rows);
                if trial_chi2.is_finite() && trial_chi2 <= chi2 {
                    let small_step =
                        (0..p).all(|a| step[a].abs() <= 1e-10 * params[a].abs().max(1e-300));
                    let small_gain = chi2 - trial_chi2 <= 1e-12 * chi2.max(1e-300);
                    params = trial;
                    current = rows;
                    chi2 = trial_chi2;
                    lambda = (lambda / 10.0).max(1e-12);
                    improved = true;
                    if small_step || small_gain {
                        converged = true;
                    }
                    break;
                }
            }
            lambda *= 10.0;
        }
        if !improved {
            // No downhill step at any damping: we are at the minimum to precision.
            converged = true;
        }
        if converged {
            break;
        }
    }
    let mut jtj = vec![vec![0.0; p]; p];
    for (_, g) in &current {
        for a in 0..p {
            for b in 0..p {
                jtj[a][b] += g[a] * g[b];
            }
        }
    }
    let covariance = invert(&jtj)?;
    Some(Fit {
        params,
        covariance,
        chi2,
        points: current.len(),
        iterations,
        converged,
    })
}

/// `ln Gamma(x)` for `x > 0` (Lanczos, g = 7, 9 terms; ~1e-15 relative).
pub fn ln_gamma(x: f64) -> f64 {
    const G: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        // Reflection: Gamma(x) Gamma(1 - x) = pi / sin(pi x).
        return (std::f64::consts::PI / (std::f64::consts::PI * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = G[0];
    let t = x + 7.5;
    for (i, g) in G.iter().enumerate().skip(1) {
        a += g / (x + i as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// Continued fraction of the incomplete beta function (Numerical Recipes `betacf`).
fn beta_continued_fraction(a: f64, b: f64, x: f64) -> f64 {
    let tiny = 1e-300;
    let (qab, qap, qam) = (a + b, a + 1.0, a - 1.0);
    let mut c = 1.0;
    let mut d = 1.0 - qab * x / qap;
    if d.abs() < tiny {
        d = tiny;
    }
    d = 1.0 / d;
    let mut h = d;
    for m in 1..300 {
        let m = m as f64;
        let m2 = 2.0 * m;
        let aa = m * (b - m) * x / ((qam + m2) * (a + m2));
        d = 1.0 + aa * d;
        if d.abs() < tiny {
            d = tiny;
        }
        c = 1.0 + aa / c;
        if c.abs() < tiny {
            c = tiny;
        }
        d = 1.0 / d;
        h *= d * c;
        let aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2));
        d = 1.0 + aa * d;
        if d.abs() < tiny {
            d = tiny;
        }
        c = 1.0 + aa / c;
        if c.abs() < tiny {
            c = tiny;
        }
        d = 1.0 / d;
        let del = d * c;
        h *= del;
        if (del - 1.0).abs() < 1e-15 {
            break;
        }
    }
    h
}

/// Regularised incomplete beta function `I_x(a, b)`.
pub fn incomplete_beta(a: f64, b: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    if x >= 1.0 {
        return 1.0;
    }
    let front =
        (ln_gamma(a + b) - ln_gamma(a) - ln_gamma(b) + a * x.ln() + b * (1.0 - x).ln()).exp();
    if x < (a + 1.0) / (a + b + 2.0) {
        front * beta_continued_fraction(a, b, x) / a
    } else {
        1.0 - front * beta_continued_fraction(b, a, 1.0 - x) / b
    }
}

/// CDF of Student's t with `dof` degrees of freedom.
pub fn student_t_cdf(t: f64, dof: f64) -> f64 {
    let tail = 0.5 * incomplete_beta(0.5 * dof, 0.5, dof / (dof + t * t));
    if t >= 0.0 {
        1.0 - tail
    } else {
        tail
    }
}

/// Quantile of Student's t (bisection on the CDF; `p` in (0, 1)).
pub fn student_t_quantile(p: f64, dof: f64) -> f64 {
    if p == 0.5 {
        return 0.0;
    }
    if p < 0.5 {
        return -student_t_quantile(1.0 - p, dof);
    }
    let (mut lo, mut hi) = (0.0, 1.0);
    while student_t_cdf(hi, dof) < p && hi < 1e12 {
        hi *= 2.0;
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if student_t_cdf(mid, dof) < p {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo < 1e-12 * hi {
            break;
        }
    }
    0.5 * (lo + hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Table values of t_{0.975}: 12.706 (1), 4.303 (2), 2.571 (5), 2.228 (10), 1.960 (inf).
    #[test]
    fn student_t_quantiles_match_tables() {
        for (dof, t) in [
            (1.0, 12.7062),
            (2.0, 4.3027),
            (5.0, 2.5706),
            (10.0, 2.2281),
            (1e6, 1.9600),
        ] {
            let q = student_t_quantile(0.975, dof);
            assert!((q - t).abs() < 2e-4, "dof {dof}: {q} vs {t}");
        }
        assert!((ln_gamma(5.0) - 24f64.ln()).abs() < 1e-13);
        assert!((ln_gamma(0.5) - std::f64::consts::PI.sqrt().ln()).abs() < 1e-13);
    }

    /// A straight line with known noise: parameters within their errors, and the
    /// linear and nonlinear solvers agree.
    #[test]
    fn line_fit_linear_and_lm_agree() {
        let xs: Vec<f64> = (0..12).map(|i| i as f64).collect();
        let noise = [
            0.1, -0.2, 0.05, 0.15, -0.1, 0.0, 0.2, -0.15, 0.1, -0.05, 0.05, -0.1,
        ];
        let ys: Vec<f64> = xs
            .iter()
            .zip(noise)
            .map(|(x, e)| 2.0 + 0.5 * x + e)
            .collect();
        let sigma = vec![0.15; 12];
        let rows: Vec<Vec<f64>> = xs.iter().map(|&x| vec![1.0, x]).collect();
        let lin = linear_fit(&rows, &ys, &sigma).unwrap();
        let lm = levenberg_marquardt(
            &[0.0, 0.0],
            |p| {
                Some(
                    xs.iter()
                        .zip(&ys)
                        .map(|(&x, &y)| {
                            ((y - p[0] - p[1] * x) / 0.15, vec![-1.0 / 0.15, -x / 0.15])
                        })
                        .collect(),
                )
            },
            100,
        )
        .unwrap();
        for k in 0..2 {
            assert!(
                (lin.params[k] - lm.params[k]).abs() < 1e-9,
                "{lin:?} {lm:?}"
            );
            assert!((lin.covariance[k][k] - lm.covariance[k][k]).abs() < 1e-9);
        }
        let se = lin.standard_errors();
        assert!((lin.params[0] - 2.0).abs() < 3.0 * se[0]);
        assert!((lin.params[1] - 0.5).abs() < 3.0 * se[1]);
        assert!(lm.converged);
    }

    #[test]
    fn singular_systems_are_refused() {
        assert!(solve(&[vec![1.0, 2.0], vec![2.0, 4.0]], &[1.0, 2.0]).is_none());
        assert!(linear_fit(&[vec![1.0, 1.0], vec![1.0, 1.0]], &[1.0, 2.0], &[1.0, 1.0]).is_none());
    }
}
