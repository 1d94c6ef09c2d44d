//! Deepest points by the geometric potential method (docs/PHYSICS.md §2; Lin & Ng 1995, 1997).
//!
//! `C_i` is the point of the surface of ellipsoid `i` where the other body's potential
//! `G` is smallest. With `x` measured from the centre of `i`, it solves the Lagrange
//! system in four unknowns `(x, lambda)`:
//!
//! ```text
//!   grad G(x) + lambda grad F_i(x) = 0,    F_i(x) = x^T Q_i x - 1 = 0
//! ```
//!
//! which Newton's method solves from a warm start (the previous step's point, carried
//! in the body frame). The cold start, and the fallback whenever Newton leaves the
//! `lambda > 0` branch or hits its iteration cap, solves the same problem exactly in
//! the unit-sphere coordinates `x = R_i diag(a_i) u`: minimising a quadratic on the unit
//! sphere is the trust-region subproblem, whose global minimum is the unique root of the
//! secular equation `|(M + mu I)^-1 b| = 1` with `M + mu I` positive semidefinite
//! (Moré & Sorensen 1983). Newton on `1 - 1/|u(mu)|` converges monotonically there, so
//! the fallback cannot miss. Any Newton answer with `lambda > 0` against an ellipsoid is
//! the global minimum too (then `M + lambda I` is positive definite), so a converged warm
//! start never lands on the wrong critical point.
//!
//! `G` is any quadric: another ellipsoid's shape function, a plane, or the inside of a
//! cylinder, so one solver serves pairs and walls. Mirrored by `shaders/contact_detect.wgsl`.

use crate::linalg::{solve_spd, symmetric_eigenvalues, symmetric_eigenvector, Ldlt3};
use crate::shape::Ellipsoid;
use glam::{DMat3, DVec3};

/// Iteration caps and tolerance of the deepest-point solve.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SolverSettings {
    /// Distance allowed between the answer and the exact deepest point, as a fraction
    /// of the body's largest semi-axis `s`. Newton converges quadratically, so the error
    /// left after a step `dx` is at most `K |dx|^2 / s`; it stops once that bound,
    /// with `K` = [`NEWTON_ERROR_CONSTANT`], is below `tolerance s`, which saves the
    /// step that would only confirm convergence. 1e-12 is near machine precision.
    pub tolerance: f64,
    /// Newton iterations from a warm start before falling back to the exact cold solve.
    pub max_newton_iterations: u32,
    /// Safeguarded secular-equation iterations of the cold solve.
    pub max_secular_iterations: u32,
}

/// Bound on `K = |x_{k+1} - x*| s / |dx_k|^2`, Newton's quadratic-convergence constant for
/// the deepest-point system, made dimensionless by the body's largest semi-axis `s`.
/// The largest measured over spheroids of aspect ratio 0.2 to 5, overlaps of 1e-4 to
/// 5e-2 and warm starts up to 1e-2 `s` off is about 1e3
/// (`newton_stops_within_tolerance_of_the_exact_point`).
pub const NEWTON_ERROR_CONSTANT: f64 = 1e3;

impl SolverSettings {
    /// The reference: converged to near machine precision.
    pub const REFERENCE: SolverSettings = SolverSettings {
        tolerance: 1e-12,
        max_newton_iterations: 30,
        max_secular_iterations: 100,
    };
}

impl Default for SolverSettings {
    fn default() -> Self {
        Self::REFERENCE
    }
}

/// A quadric potential `G(x) = x^T Q x + 2 l . x + k`, with `x` measured from the
/// centre of the body whose deepest point is sought. Negative inside the other body
/// (or inside the wall material).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Quadric {
    pub q: DMat3,
    pub l: DVec3,
    pub k: f64,
}

impl Quadric {
    /// Shape function of an ellipsoid with shape matrix `shape_matrix` centred at
    /// `offset` from the origin: `(x - d)^T Q (x - d) - 1`.
    pub fn ellipsoid(shape_matrix: DMat3, offset: DVec3) -> Self {
        let qd = shape_matrix * offset;
        Self {
            q: shape_matrix,
            l: -qd,
            k: offset.dot(qd) - 1.0,
        }
    }

    /// Half-space wall: `(x - p) . m / scale`, negative on the wall side of the plane
    /// through `p` (relative to the origin) with unit normal `m` pointing out of the wall.
    pub fn half_space(point: DVec3, normal: DVec3, scale: f64) -> Self {
        Self {
            q: DMat3::ZERO,
            l: 0.5 * normal / scale,
            k: -point.dot(normal) / scale,
        }
    }

    /// Inside of a cylinder of radius `radius` about the axis through `axis_point`
    /// (relative to the origin) along unit `axis`: `1 - |P (x - a)|^2 / R^2`, negative
    /// in the wall material beyond the radius. `P = I - axis axis^T`.
    pub fn cylinder_inside(axis_point: DVec3, axis: DVec3, radius: f64) -> Self {
        let p = DMat3::IDENTITY - crate::linalg::outer(axis, axis);
        let inv_r2 = 1.0 / (radius * radius);
        let w = p * (-axis_point); // P (0 - a): radial offset of the origin
        Self {
            q: p * (-inv_r2),
            l: w * (-inv_r2),
            k: 1.0 - w.length_squared() * inv_r2,
        }
    }

    pub fn value(&self, x: DVec3) -> f64 {
        x.dot(self.q * x) + 2.0 * self.l.dot(x) + self.k
    }

    /// Half the gradient, `Q x + l`.
    pub fn half_gradient(&self, x: DVec3) -> DVec3 {
        self.q * x + self.l
    }
}

/// The solved deepest point of one body.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DeepestPoint {
    /// Surface point of the body, relative to its centre, world axes.
    pub offset: DVec3,
    /// Lagrange multiplier `lambda` (positive at the minimum).
    pub multiplier: f64,
    /// Potential of the other body at the point: negative means contact.
    pub potential: f64,
    /// Newton plus secular iterations spent.
    pub iterations: u32,
    /// Whether the solve met its tolerance.
    pub converged: bool,
    /// Whether the exact cold solve ran (no warm start, or the warm start failed).
    pub cold_start: bool,
}

/// Warm start for one deepest point: the previous answer in the body frame.
#[derive(Clone, Copy, Debug, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct WarmPoint {
    pub body_offset: DVec3,
    pub multiplier: f64,
}

/// The multiplier the GPU engine starts Newton from at a warm point `x` (world axes, from
/// the body's centre; `shaders/deepest_point.wgsl` is its f32 twin): the least-squares
/// solution of `grad G(x) + lambda grad F_i(x) = 0`, `lambda = -(Q_G x + l) . g / (g . g)`
/// with `g = Q_i x` (the factors of 2 cancel). At the deepest point it is the exact
/// multiplier, and near it it is off by the order of the point's own error, as a carried
/// multiplier is, so the GPU keeps only the points (docs/ENGINES.md, "No multipliers in a
/// GPU warm start"). Zero (a cold start) where `g` vanishes: `x = 0`, a warm start that is
/// not there. The CPU keeps its multipliers: here the estimate's division would sit on
/// the solve's chain of dependent divisions.
pub fn warm_multiplier(shape_matrix: &DMat3, other: &Quadric, x: DVec3) -> f64 {
    let g = *shape_matrix * x;
    let gg = g.dot(g);
    if gg > 0.0 {
        -other.half_gradient(x).dot(g) / gg
    } else {
        0.0
    }
}

/// Deepest point of ellipsoid `shape` (rotation `rotation`, centred at the origin)
/// with respect to the potential `other`.
pub fn deepest_point(
    shape: &Ellipsoid,
    rotation: &DMat3,
    other: &Quadric,
    warm: Option<WarmPoint>,
    settings: &SolverSettings,
) -> DeepestPoint {
    let shape_matrix =
        *rotation * DMat3::from_diagonal(shape.inverse_square_axes()) * rotation.transpose();
    deepest_point_with(shape, rotation, &shape_matrix, other, warm, settings)
}

/// [`deepest_point`] with the body's shape matrix `R diag(a^-2) R^T` given (as
/// `Ellipsoid::shape_matrix` computes it, so the answer has the same bits).
pub fn deepest_point_with(
    shape: &Ellipsoid,
    rotation: &DMat3,
    shape_matrix: &DMat3,
    other: &Quadric,
    warm: Option<WarmPoint>,
    settings: &SolverSettings,
) -> DeepestPoint {
    let scale = shape.bounding_radius();
    match warm.filter(|w| w.multiplier > 0.0) {
        Some(w) => {
            let start = *rotation * w.body_offset;
            let newton = newton_lagrange(shape_matrix, other, start, w.multiplier, scale, settings);
            let body = SolveInput {
                shape,
                rotation,
                shape_matrix,
                other,
            };
            finish_warm_solve(newton, &body, settings)
        }
        None => cold_deepest_point(shape, rotation, shape_matrix, other, scale, settings),
    }
}

/// A body of a pair as its deepest-point solve sees it: shape, rotation, shape matrix and
/// the other body's potential.
pub struct SolveInput<'a> {
    pub shape: &'a Ellipsoid,
    pub rotation: &'a DMat3,
    pub shape_matrix: &'a DMat3,
    pub other: &'a Quadric,
}

/// Both bodies' warm Newton solves of a pair in lockstep: each as [`deepest_point_with`]
/// runs it, bit for bit, but side by side. Each solve is a chain of dependent divisions
/// and roots; two independent chains together let the processor overlap them. Returns
/// the Newton answers, for [`finish_warm_solve`]: the caller keeps `j`'s only where `i`'s
/// point lies inside `j`, as it would have solved it only then.
pub fn warm_pair_newton(
    i: &SolveInput,
    warm_i: WarmPoint,
    j: &SolveInput,
    warm_j: WarmPoint,
    settings: &SolverSettings,
) -> (DeepestPoint, DeepestPoint) {
    let (scale_i, scale_j) = (i.shape.bounding_radius(), j.shape.bounding_radius());
    let mut a = NewtonSolve::warm(i.shape_matrix, i.other, i.rotation, warm_i);
    let mut b = NewtonSolve::warm(j.shape_matrix, j.other, j.rotation, warm_j);
    while !(a.done && b.done) {
        a.step(scale_i, settings);
        b.step(scale_j, settings);
    }
    (a.result(), b.result())
}

/// What [`deepest_point_with`] makes of a warm Newton answer for `body`: the answer if it
/// converged on the `lambda > 0` branch, else the exact cold solve (with the Newton
/// iterations counted).
pub fn finish_warm_solve(
    newton: DeepestPoint,
    body: &SolveInput,
    settings: &SolverSettings,
) -> DeepestPoint {
    if newton.converged && newton.multiplier > 0.0 {
        return newton;
    }
    let scale = body.shape.bounding_radius();
    let (shape, rotation, shape_matrix) = (body.shape, body.rotation, body.shape_matrix);
    let mut cold = cold_deepest_point(shape, rotation, shape_matrix, body.other, scale, settings);
    cold.iterations += newton.iterations;
    cold
}

/// Newton on the four Lagrange unknowns. The 4x4 KKT system
/// `[[H, g], [2 g^T, 0]] (dx, dlambda) = -(r1, r2)` with `H = Q_G + lambda Q_i`,
/// `g = Q_i x` is solved by its Schur complement, so only `H` is factorised (once, as
/// `L D L^T`, for both right-hand sides).
fn newton_lagrange(
    shape_matrix: &DMat3,
    other: &Quadric,
    start: DVec3,
    start_multiplier: f64,
    scale: f64,
    settings: &SolverSettings,
) -> DeepestPoint {
    let mut newton = NewtonSolve::new(shape_matrix, other, start, start_multiplier);
    while !newton.done {
        newton.step(scale, settings);
    }
    newton.result()
}

/// [`newton_lagrange`]'s state, one iteration per [`NewtonSolve::step`], so that two
/// solves can run in lockstep with the same arithmetic.
struct NewtonSolve<'a> {
    shape_matrix: &'a DMat3,
    other: &'a Quadric,
    x: DVec3,
    lambda: f64,
    iterations: u32,
    converged: bool,
    done: bool,
}

impl<'a> NewtonSolve<'a> {
    fn new(shape_matrix: &'a DMat3, other: &'a Quadric, start: DVec3, multiplier: f64) -> Self {
        Self {
            shape_matrix,
            other,
            x: start,
            lambda: multiplier,
            iterations: 0,
            converged: false,
            done: false,
        }
    }

    /// From a warm start: its point turned into the world by the body's rotation.
    fn warm(
        shape_matrix: &'a DMat3,
        other: &'a Quadric,
        rotation: &DMat3,
        warm: WarmPoint,
    ) -> Self {
        Self::new(
            shape_matrix,
            other,
            *rotation * warm.body_offset,
            warm.multiplier,
        )
    }

    /// One iteration; `done` once converged, at the cap, or where `H` is not positive
    /// definite or the step not finite. Nothing once done.
    #[inline]
    fn step(&mut self, scale: f64, settings: &SolverSettings) {
        if self.done {
            return;
        }
        if self.iterations >= settings.max_newton_iterations {
            self.done = true;
            return;
        }
        self.iterations += 1;
        let (x, lambda, other) = (self.x, self.lambda, self.other);
        let g = *self.shape_matrix * x;
        let r1 = other.half_gradient(x) + lambda * g;
        let r2 = x.dot(g) - 1.0;
        let h = other.q + *self.shape_matrix * lambda;
        let Some(factors) = Ldlt3::factor(&h) else {
            self.done = true;
            return;
        };
        let (a, b) = (factors.solve(r1), factors.solve(g));
        let d_lambda = (0.5 * r2 - g.dot(a)) / g.dot(b);
        let dx = -(a + b * d_lambda);
        self.x = x + dx;
        self.lambda = lambda + d_lambda;
        if !(self.x.is_finite() && self.lambda.is_finite()) {
            self.done = true;
            return;
        }
        if NEWTON_ERROR_CONSTANT * dx.length_squared() <= settings.tolerance * scale * scale {
            self.converged = true;
            self.done = true;
        }
    }

    fn result(&self) -> DeepestPoint {
        DeepestPoint {
            offset: self.x,
            multiplier: self.lambda,
            potential: self.other.value(self.x),
            iterations: self.iterations,
            converged: self.converged,
            cold_start: false,
        }
    }
}

/// Exact cold solve in unit-sphere coordinates, then one Newton polish in the
/// original unknowns so that warm and cold answers carry the same rounding.
fn cold_deepest_point(
    shape: &Ellipsoid,
    rotation: &DMat3,
    shape_matrix: &DMat3,
    other: &Quadric,
    scale: f64,
    settings: &SolverSettings,
) -> DeepestPoint {
    let t = *rotation * DMat3::from_diagonal(shape.semi_axes);
    let m = t.transpose() * other.q * t;
    let b = t.transpose() * other.l;
    let secular = minimize_quadratic_on_unit_sphere(&m, b, settings);
    let x = t * secular.u;
    // In these coordinates grad_u F_i = 2u, so the multiplier is the same mu.
    let polished = newton_lagrange(shape_matrix, other, x, secular.mu, scale, settings);
    let iterations = secular.iterations + polished.iterations;
    if polished.converged && polished.multiplier > 0.0 {
        return DeepestPoint {
            iterations,
            cold_start: true,
            ..polished
        };
    }
    DeepestPoint {
        offset: x,
        multiplier: secular.mu,
        potential: other.value(x),
        iterations,
        converged: secular.converged,
        cold_start: true,
    }
}

/// Result of the trust-region subproblem on the unit sphere.
#[derive(Clone, Copy, Debug)]
pub struct SphereMinimum {
    pub u: DVec3,
    pub mu: f64,
    pub iterations: u32,
    pub converged: bool,
}

/// Global minimum of `u^T M u + 2 b . u` on `|u| = 1` (`M` symmetric). Solves
/// `(M + mu I) u = -b` for the unique `mu >= -lambda_min(M)` with `|u| = 1` by Newton on
/// `psi(mu) = 1 - 1/|u(mu)|`, safeguarded by bisection on the bracket
/// `(-lambda_min, |b| - lambda_min]`, and handles the "hard case" where `b` has no
/// component along the lowest eigenvector.
pub fn minimize_quadratic_on_unit_sphere(
    m: &DMat3,
    b: DVec3,
    settings: &SolverSettings,
) -> SphereMinimum {
    let eig = symmetric_eigenvalues(m);
    let lambda_min = eig[0];
    let spread = (eig[2] - eig[0])
        .abs()
        .max(b.length())
        .max(f64::MIN_POSITIVE);
    let mut lo = -lambda_min;
    let mut hi = b.length() - lambda_min;
    let solve = |mu: f64| solve_spd(&(*m + DMat3::from_diagonal(DVec3::splat(mu))), -b);
    // Start where |u| >= 1 if we can: mu = max(0, lo) is left of the root whenever the
    // unconstrained minimum lies outside the sphere (the usual contact case).
    let mut mu = if lo < 0.0 {
        0.0
    } else {
        hi.min(lo + 0.5 * (hi - lo))
    };
    let mut iterations = 0;
    let mut best: Option<(DVec3, f64)> = None;
    while iterations < settings.max_secular_iterations {
        iterations += 1;
        let Some(u) = (if mu > lo { solve(mu) } else { None }) else {
            // Not positive definite: mu is at or left of the pole.
            lo = lo.max(mu);
            mu = 0.5 * (lo + hi);
            continue;
        };
        let norm = u.length();
        // 1e-13 is enough: the Newton polish in the original unknowns that follows
        // converges quadratically from here to machine precision.
        if (norm - 1.0).abs() <= 1e-13 {
            return SphereMinimum {
                u: u / norm,
                mu,
                iterations,
                converged: true,
            };
        }
        if norm > 1.0 {
            lo = mu;
        } else {
            hi = mu;
        }
        best = Some((u, mu));
        let w = solve_spd(&(*m + DMat3::from_diagonal(DVec3::splat(mu))), u).unwrap_or(u);
        let newton = mu + (norm - 1.0) * norm * norm / u.dot(w);
        mu = if newton > lo && newton < hi {
            newton
        } else {
            0.5 * (lo + hi)
        };
        if hi - lo <= 1e-15 * spread {
            break;
        }
    }
    // Either the bracket collapsed onto the pole (hard case) or the cap was hit.
    let (u, mu_best) = best.unwrap_or((DVec3::ZERO, hi));
    let norm = u.length();
    if norm < 1.0 && (mu_best - (-lambda_min)).abs() <= 1e-8 * spread {
        let e = symmetric_eigenvector(m, lambda_min);
        let along = (1.0 - norm * norm).max(0.0).sqrt();
        let cand = [u + e * along, u - e * along];
        let value = |v: DVec3| v.dot(*m * v) + 2.0 * b.dot(v);
        let pick = if value(cand[0]) <= value(cand[1]) {
            cand[0]
        } else {
            cand[1]
        };
        return SphereMinimum {
            u: pick.normalize(),
            mu: -lambda_min,
            iterations,
            converged: true,
        };
    }
    SphereMinimum {
        u: if norm > 0.0 { u / norm } else { DVec3::Z },
        mu: mu_best,
        iterations,
        converged: (norm - 1.0).abs() < 1e-10,
    }
}

#[cfg(test)]
#[path = "geometry_tests.rs"]
mod tests;
