//! Tests of `contact::geometry` (the deepest-point solves), kept apart from the solver.

use super::*;
use glam::DQuat;

/// The tests' random numbers: a 64-bit LCG, uniform on [0, 1).
struct Random(std::cell::Cell<u64>);

impl Random {
    fn new(seed: u64) -> Self {
        Self(std::cell::Cell::new(seed))
    }

    fn uniform(&self) -> f64 {
        let next = self
            .0
            .get()
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        self.0.set(next);
        (next >> 11) as f64 / (1u64 << 53) as f64
    }

    /// A spheroid of aspect ratio 0.2 to 5 (log-uniform) at a random orientation: its
    /// shape, rotation and shape matrix.
    fn spheroid(&self) -> (Ellipsoid, DMat3, DMat3) {
        let shape = Ellipsoid::spheroid(0.004, 0.2 * 25f64.powf(self.uniform()));
        let q = DQuat::from_xyzw(
            self.uniform(),
            self.uniform(),
            self.uniform(),
            self.uniform(),
        );
        let r = DMat3::from_quat((q - DQuat::from_xyzw(0.5, 0.5, 0.5, 0.5)).normalize());
        let m = r * DMat3::from_diagonal(shape.inverse_square_axes()) * r.transpose();
        (shape, r, m)
    }
}

#[test]
fn secular_solver_finds_global_minimum_against_brute_force() {
    let m = DMat3::from_cols(
        DVec3::new(2.0, 0.3, -0.4),
        DVec3::new(0.3, -1.0, 0.2),
        DVec3::new(-0.4, 0.2, 0.5),
    );
    for b in [
        DVec3::new(0.1, -0.2, 0.3),
        DVec3::new(3.0, 1.0, -2.0),
        DVec3::ZERO,
    ] {
        let s = minimize_quadratic_on_unit_sphere(&m, b, &SolverSettings::REFERENCE);
        let f = |u: DVec3| u.dot(m * u) + 2.0 * b.dot(u);
        let mut best = f64::INFINITY;
        for i in 0..400 {
            for j in 0..200 {
                let th = std::f64::consts::PI * (j as f64 + 0.5) / 200.0;
                let ph = 2.0 * std::f64::consts::PI * i as f64 / 400.0;
                let u = DVec3::new(th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos());
                best = best.min(f(u));
            }
        }
        assert!(s.converged);
        assert!(
            f(s.u) <= best + 1e-9,
            "b={b:?}: {} vs brute {}",
            f(s.u),
            best
        );
        assert!((s.u.length() - 1.0).abs() < 1e-14);
    }
}

#[test]
fn warm_and_cold_starts_agree() {
    let a = Ellipsoid::new(DVec3::new(0.003, 0.002, 0.001));
    let b = Ellipsoid::new(DVec3::new(0.002, 0.002, 0.004));
    let ra = DMat3::from_quat(DQuat::from_euler(glam::EulerRot::XYZ, 0.2, 0.4, -0.3));
    let rb = DMat3::from_quat(DQuat::from_euler(glam::EulerRot::XYZ, -1.0, 0.1, 0.7));
    let d = DVec3::new(0.0045, 0.001, 0.0005);
    let qb = rb * DMat3::from_diagonal(b.inverse_square_axes()) * rb.transpose();
    let other = Quadric::ellipsoid(qb, d);
    let s = SolverSettings::REFERENCE;
    let cold = deepest_point(&a, &ra, &other, None, &s);
    assert!(cold.converged && cold.cold_start && cold.multiplier > 0.0);
    let body = ra.transpose() * (cold.offset * 1.01 + DVec3::new(1e-5, 0.0, 0.0));
    let warm = deepest_point(
        &a,
        &ra,
        &other,
        Some(WarmPoint {
            body_offset: body,
            multiplier: cold.multiplier * 0.9,
        }),
        &s,
    );
    assert!(warm.converged && !warm.cold_start);
    assert!((warm.offset - cold.offset).length() < 1e-15);
}

/// The stopping rule against the exact point (Newton run to its fixed point) over
/// 20 000 random overlapping spheroid pairs spanning the validated range (aspect
/// ratios 0.2 to 5, overlaps 1e-4 to 5e-2 of the contact extent, warm starts from
/// the solution of a configuration moved by 1e-4 to 1e-2 of the size): every
/// answer is within `tolerance` of the largest semi-axis, and the constant behind
/// the rule holds (`K` stays below [`NEWTON_ERROR_CONSTANT`] wherever the error is
/// above rounding).
#[test]
fn newton_stops_within_tolerance_of_the_exact_point() {
    let random = Random::new(11);
    let uniform = || random.uniform();
    let settings = SolverSettings::REFERENCE;
    let (mut worst_error, mut worst_constant) = (0.0f64, 0.0f64);
    for _ in 0..20_000 {
        let vector = || DVec3::new(uniform(), uniform(), uniform()) - DVec3::splat(0.5);
        let body = || random.spheroid();
        let ((si, ri, mi), (sj, rj, mj)) = (body(), body());
        let u = vector().normalize();
        let nudge = vector() * 0.004;
        let (overlap, size) = (
            10f64.powf(-4.0 + 2.7 * uniform()),
            10f64.powf(-4.0 + 2.0 * uniform()),
        );
        let extent = |s: &Ellipsoid, r: &DMat3| s.support_extent(r.transpose() * u);
        let d = (extent(&si, &ri) + extent(&sj, &rj)) * (1.0 - overlap);
        let nudge = nudge * size;
        let previous = deepest_point(
            &si,
            &ri,
            &Quadric::ellipsoid(mj, u * d + nudge),
            None,
            &settings,
        );
        let other = Quadric::ellipsoid(mj, u * d);
        let scale = si.bounding_radius();
        let newton = |iterations: u32, tolerance: f64| {
            let s = SolverSettings {
                tolerance,
                max_newton_iterations: iterations,
                ..settings
            };
            newton_lagrange(&mi, &other, previous.offset, previous.multiplier, scale, &s)
        };
        let exact = newton(12, 0.0).offset;
        let answer = newton(settings.max_newton_iterations, settings.tolerance);
        assert!(answer.converged && answer.multiplier > 0.0);
        worst_error = worst_error.max((answer.offset - exact).length() / scale);
        let mut last = previous.offset;
        for k in 1..6 {
            let x = newton(k, 0.0).offset;
            let (step, error) = ((x - last).length(), (x - exact).length());
            if error > 1e-14 * scale && step < 1e-3 * scale {
                worst_constant = worst_constant.max(error * scale / (step * step));
            }
            last = x;
        }
    }
    assert!(worst_error <= settings.tolerance, "error {worst_error:e}");
    assert!(
        worst_constant < NEWTON_ERROR_CONSTANT,
        "K {worst_constant:e}"
    );
}

/// The lockstep pair of warm solves (`warm_pair_newton`, then `finish_warm_solve`) gives each
/// body the answer `deepest_point_with` gives it alone, bit for bit: over random spheroid pairs
/// warm-started from a nearby configuration, and from starts bad enough (a point turned to the
/// far side) that Newton fails and the cold solve takes over, on one body or both.
#[test]
fn lockstep_solves_equal_sequential_ones_bitwise() {
    let random = Random::new(29);
    let uniform = || random.uniform();
    let settings = SolverSettings::REFERENCE;
    let (mut fallbacks, mut warm_answers) = (0, 0);
    for k in 0..4000 {
        let body = || random.spheroid();
        let ((si, ri, mi), (sj, rj, mj)) = (body(), body());
        let u = DVec3::new(uniform() - 0.5, uniform() - 0.5, uniform() - 0.5).normalize();
        let extent = |s: &Ellipsoid, r: &DMat3| s.support_extent(r.transpose() * u);
        let d = u * (extent(&si, &ri) + extent(&sj, &rj)) * (1.0 - 0.05 * uniform());
        let nudge = DVec3::new(uniform(), uniform(), uniform()) * 4e-5;
        let (other_i, other_j) = (Quadric::ellipsoid(mj, d), Quadric::ellipsoid(mi, -d));
        let previous = |s: &Ellipsoid, r: &DMat3, m: &DMat3, other: &DMat3, offset: DVec3| {
            let quadric = Quadric::ellipsoid(*other, offset);
            let p = deepest_point_with(s, r, m, &quadric, None, &settings);
            // Every third pair starts one body from the far side of itself.
            let flip = if k % 3 == 0 { -1.0 } else { 1.0 };
            WarmPoint {
                body_offset: r.transpose() * p.offset * flip,
                multiplier: p.multiplier,
            }
        };
        let wi = previous(&si, &ri, &mi, &mj, d + nudge);
        let wj = previous(&sj, &rj, &mj, &mi, -d - nudge);
        let input_i = SolveInput {
            shape: &si,
            rotation: &ri,
            shape_matrix: &mi,
            other: &other_i,
        };
        let input_j = SolveInput {
            shape: &sj,
            rotation: &rj,
            shape_matrix: &mj,
            other: &other_j,
        };
        let (newton_i, newton_j) = warm_pair_newton(&input_i, wi, &input_j, wj, &settings);
        let lockstep = (
            finish_warm_solve(newton_i, &input_i, &settings),
            finish_warm_solve(newton_j, &input_j, &settings),
        );
        let alone = (
            deepest_point_with(&si, &ri, &mi, &other_i, Some(wi), &settings),
            deepest_point_with(&sj, &rj, &mj, &other_j, Some(wj), &settings),
        );
        assert_eq!(lockstep, alone, "pair {k}");
        let cold = [lockstep.0, lockstep.1]
            .iter()
            .filter(|p| p.cold_start)
            .count();
        fallbacks += cold;
        warm_answers += 2 - cold;
    }
    // Both routes are exercised: Newton's answers and the cold solve after a failed one.
    assert!(
        fallbacks > 100 && warm_answers > 4000,
        "{fallbacks} cold, {warm_answers} warm"
    );
}
