//! Torque-free asymmetric ellipsoid (Euler–Poinsot; docs/VALIDATION.md §5): world angular
//! momentum and energy conserved, the analytic Jacobi-elliptic solution with period
//! 4K(k)/lambda, and observed convergence order 2 +- 0.2.

mod common;

use common::*;
use ellipdem::contact::material::particle_pair_params;
use ellipdem::cpu::CpuEngine;
use ellipdem::engine::ParticleInit;
use ellipdem::shape::Ellipsoid;
use glam::{DQuat, DVec3};

/// Jacobi sn, cn, dn of (u | m) by the arithmetic–geometric mean (Abramowitz &
/// Stegun 16.4), and K(m) = pi / (2 AGM(1, sqrt(1-m))).
fn jacobi(u: f64, m: f64) -> (f64, f64, f64) {
    let mut a = vec![1.0f64];
    let mut c = vec![m.sqrt()];
    let mut b = (1.0 - m).sqrt();
    while c.last().unwrap().abs() > 1e-16 && a.len() < 40 {
        let an = *a.last().unwrap();
        a.push(0.5 * (an + b));
        c.push(0.5 * (an - b));
        b = (an * b).sqrt();
    }
    let n = a.len() - 1;
    let mut phi = 2f64.powi(n as i32) * a[n] * u;
    for k in (1..=n).rev() {
        phi = 0.5 * (phi + (c[k] / a[k] * phi.sin()).asin());
    }
    let (sn, cn) = (phi.sin(), phi.cos());
    (sn, cn, (1.0 - m * sn * sn).sqrt())
}

fn complete_elliptic_k(m: f64) -> f64 {
    let (mut a, mut b) = (1.0f64, (1.0 - m).sqrt());
    for _ in 0..40 {
        let an = 0.5 * (a + b);
        b = (a * b).sqrt();
        a = an;
    }
    std::f64::consts::PI / (2.0 * a)
}

/// Analytic body angular velocity for I1 < I2 < I3, L^2 > 2 E I2, starting with
/// omega_2 = 0, omega_1, omega_3 > 0 (Landau & Lifshitz §37): returns (omega(t), T).
struct Poinsot {
    amp: DVec3,
    lambda: f64,
    m: f64,
}

impl Poinsot {
    fn new(i: DVec3, w0: DVec3) -> Self {
        let two_e = (i * w0 * w0).element_sum();
        let l2 = (i * i * w0 * w0).element_sum();
        assert!(l2 > two_e * i.y && w0.y == 0.0);
        let amp = DVec3::new(
            ((two_e * i.z - l2) / (i.x * (i.z - i.x))).sqrt(),
            ((two_e * i.z - l2) / (i.y * (i.z - i.y))).sqrt(),
            ((l2 - two_e * i.x) / (i.z * (i.z - i.x))).sqrt(),
        );
        let lambda = ((i.z - i.y) * (l2 - two_e * i.x) / (i.x * i.y * i.z)).sqrt();
        let m = (i.y - i.x) * (two_e * i.z - l2) / ((i.z - i.y) * (l2 - two_e * i.x));
        Self { amp, lambda, m }
    }
    fn omega(&self, t: f64) -> DVec3 {
        let (sn, cn, dn) = jacobi(self.lambda * t, self.m);
        self.amp * DVec3::new(cn, sn, dn)
    }
    fn period(&self) -> f64 {
        4.0 * complete_elliptic_k(self.m) / self.lambda
    }
}

fn spinning_ellipsoid(w0: DVec3, dt: f64) -> CpuEngine {
    let p = ParticleInit {
        shape: Ellipsoid::new(DVec3::new(3e-3, 2e-3, 1e-3)),
        density: 2500.0,
        position: DVec3::ZERO,
        orientation: DQuat::IDENTITY,
        velocity: DVec3::ZERO,
        angular_velocity: w0,
    };
    engine(
        vec![p],
        particle_pair_params(&material(1e9, 0.3)),
        vec![],
        DVec3::ZERO,
        dt,
    )
}

fn body_omega(e: &CpuEngine) -> DVec3 {
    e.state().orientation[0].inverse() * e.angular_velocity(0)
}

#[test]
fn published_inertia_and_period() {
    // docs/VALIDATION.md §5: I = (6.2832, 12.566, 16.336)e-11, omega0 = (10, 0, 10): k^2 = 0.641026,
    // T = 1.152707 s.
    let e = spinning_ellipsoid(DVec3::new(10.0, 0.0, 10.0), 1e-4);
    let i = e.inertia(0);
    assert!((i.x / 6.2832e-11 - 1.0).abs() < 1e-4 && (i.z / 16.336e-11 - 1.0).abs() < 1e-4);
    let sol = Poinsot::new(i, DVec3::new(10.0, 0.0, 10.0));
    assert!((sol.m - 0.641026).abs() < 1e-6);
    assert!(
        (sol.period() / 1.152707 - 1.0).abs() < 1e-6,
        "T = {}",
        sol.period()
    );
}

/// Over 10 periods at dt = T/2000: |q| = 1 to 1e-12, world L conserved to 1e-12, energy
/// error bounded by 2e-5 and not drifting (the splitting is symplectic), omega(t)
/// on the Jacobi solution, and the observed period 4K/lambda within 1e-5.
#[test]
fn invariants_and_period_over_ten_periods() {
    let w0 = DVec3::new(10.0, 0.0, 10.0);
    let probe = spinning_ellipsoid(w0, 1.0);
    let sol = Poinsot::new(probe.inertia(0), w0);
    let period = sol.period();
    let dt = period / 2000.0;
    let mut e = spinning_ellipsoid(w0, dt);
    let i = e.inertia(0);
    let energy = |e: &CpuEngine| 0.5 * (i * body_omega(e) * body_omega(e)).element_sum();
    let (e0, l0) = (energy(&e), e.state().orientation[0] * (i * body_omega(&e)));
    let mut max_energy_error: [f64; 2] = [0.0, 0.0];
    let mut crossings = Vec::new();
    let mut prev = body_omega(&e).y;
    for step in 1..=20_000u64 {
        e.step().unwrap();
        let w = body_omega(&e);
        let rel = (energy(&e) / e0 - 1.0).abs();
        let half = if step <= 2000 { 0 } else { 1 };
        if step <= 2000 || step > 18_000 {
            max_energy_error[half] = max_energy_error[half].max(rel);
        }
        if prev < 0.0 && w.y >= 0.0 {
            let frac = -prev / (w.y - prev);
            crossings.push((step as f64 - 1.0 + frac) * dt);
        }
        prev = w.y;
        let l = e.state().orientation[0] * (i * w);
        assert!(
            (l - l0).length() <= 1e-12 * l0.length(),
            "L drift at step {step}"
        );
        assert!((e.state().orientation[0].length() - 1.0).abs() < 1e-12);
        let exact = sol.omega(step as f64 * dt);
        assert!(
            (w - exact).length() < 2e-3 * w0.length() * (1.0 + step as f64 / 2000.0),
            "omega at step {step}"
        );
    }
    eprintln!("energy error first/last period {max_energy_error:?}");
    assert!(
        max_energy_error[0] < 2e-5 && max_energy_error[1] < 2e-5,
        "energy error {max_energy_error:?}"
    );
    // Bounded, not drifting: the last period's error is no worse than twice the first's.
    assert!(
        max_energy_error[1] < 2.0 * max_energy_error[0] + 1e-12,
        "energy drift {max_energy_error:?}"
    );
    let observed: Vec<f64> = crossings.windows(2).map(|w| w[1] - w[0]).collect();
    assert!(observed.len() >= 8);
    for t in observed {
        assert!(
            (t / period - 1.0).abs() < 1e-5,
            "observed period {t}, 4K/lambda {period}"
        );
    }
}

/// Error of omega at t = 2T against the Jacobi solution halves twice as dt halves:
/// observed order log2(e1/e2) within 2 +- 0.2.
#[test]
fn convergence_order_two() {
    let w0 = DVec3::new(10.0, 0.0, 10.0);
    let probe = spinning_ellipsoid(w0, 1.0);
    let sol = Poinsot::new(probe.inertia(0), w0);
    let t_end = 2.0 * sol.period();
    let errors: Vec<f64> = [250u64, 500, 1000, 2000]
        .iter()
        .map(|&per_period| {
            let steps = 2 * per_period;
            let mut e = spinning_ellipsoid(w0, t_end / steps as f64);
            ellipdem::engine::Engine::advance(&mut e, steps).unwrap();
            (body_omega(&e) - sol.omega(t_end)).length()
        })
        .collect();
    eprintln!("omega errors at 2T for 250..2000 steps/period: {errors:?}");
    for pair in errors.windows(2) {
        let order = (pair[0] / pair[1]).log2();
        eprintln!("observed order {order:.3}");
        assert!(
            (order - 2.0).abs() <= 0.2,
            "observed order {order} from errors {errors:?}"
        );
    }
}
