//! Analytic friction and rolling tests (docs/VALIDATION.md §3; Ai, Chen, Rotter & Ooi 2011):
//! slip-to-roll of a sphere launched without spin, and constant rolling resistance.

mod common;

use common::*;
use ellipdem::contact::material::{
    damping_for_restitution, effective_modulus, rayleigh_time, Material,
};
use ellipdem::cpu::CpuEngine;
use glam::DVec3;

const G: f64 = 9.81;

/// A sphere resting on a floor at its Hertz equilibrium overlap.
fn resting_sphere(r: f64, rho: f64, p: &Material, w: &Material) -> (CpuEngine, f64) {
    let mass = rho * 4.0 / 3.0 * std::f64::consts::PI * r.powi(3);
    let k = 4.0 / 3.0 * effective_modulus(p, w) * r.sqrt();
    let overlap = (mass * G / k).powf(2.0 / 3.0);
    let dt = 0.1 * rayleigh_time(r, rho, p);
    // Room for the roll (up to about 0.3 m): outside the box the sphere would be parked.
    let eng = engine_in_box(
        vec![sphere_at(
            r,
            rho,
            DVec3::new(0.0, 0.0, r - overlap),
            DVec3::ZERO,
        )],
        pair_params(p),
        vec![floor(p, w)],
        DVec3::new(0.0, 0.0, -G),
        dt,
        1.0,
    );
    (eng, dt)
}

fn soft_material(mu: f64) -> Material {
    let mut m = material(1e9, 0.3);
    m.sliding_friction = mu;
    m.normal_damping = damping_for_restitution(0.5).unwrap();
    m.tangential_damping = 0.3;
    m
}

/// Launched at v0 without spin: rolling starts at t* = 2 v0/(7 mu g), after sliding
/// 12 v0^2/(49 mu g), and continues at 5/7 v0 with omega = v/R. Gate 0.5%.
#[test]
fn slip_to_roll_five_sevenths() {
    let (r, rho, mu, v0) = (0.01, 2500.0, 0.3, 1.0);
    let m = soft_material(mu);
    let (mut eng, dt) = resting_sphere(r, rho, &m, &m);
    eng.set_motion(0, DVec3::X * v0, DVec3::ZERO);
    let x0 = eng.state().position[0].x;
    let t_star = 2.0 * v0 / (7.0 * mu * G);
    let mut rolled_at = None;
    let steps = (3.0 * t_star / dt) as u64;
    for step in 1..=steps {
        eng.step().unwrap();
        let v = eng.state().velocity[0].x;
        let slip = v - r * eng.angular_velocity(0).y;
        if rolled_at.is_none() && slip < 1e-3 * v0 {
            rolled_at = Some((step as f64 * dt, eng.state().position[0].x - x0));
        }
    }
    let (t, slid) = rolled_at.expect("the sphere starts rolling");
    assert!(
        (t / t_star - 1.0).abs() < 0.005,
        "t* = {t}, expected {t_star}"
    );
    let expect_slid = 12.0 * v0 * v0 / (49.0 * mu * G);
    assert!(
        (slid / expect_slid - 1.0).abs() < 0.005,
        "slid {slid}, expected {expect_slid}"
    );
    let v = eng.state().velocity[0].x;
    assert!((v / (5.0 / 7.0 * v0) - 1.0).abs() < 0.005, "final v {v}");
    let w = eng.angular_velocity(0).y;
    assert!(
        (w * r / v - 1.0).abs() < 0.005,
        "omega R / v = {}",
        w * r / v
    );
}

/// Rolling without slip against a constant rolling torque mu_r |F_n| (mu_r a length):
/// deceleration (5/7) mu_r g / R and stop time 7 v0 R / (5 mu_r g), gate 1%; once
/// stopped it stays stopped (the regularised torque does not chatter).
#[test]
fn rolling_resistance_deceleration_and_stop() {
    let (r, rho, v0, mu_r) = (0.01, 2500.0, 0.3, 2e-4);
    let p = soft_material(0.5);
    let mut w = p;
    w.rolling_friction = mu_r;
    let (mut eng, dt) = resting_sphere(r, rho, &p, &w);
    eng.set_motion(0, DVec3::X * v0, DVec3::Y * (v0 / r));
    let decel = 5.0 / 7.0 * mu_r * G / r;
    let t_stop = v0 / decel;
    let mut samples = Vec::new();
    let mut stopped_at = None;
    let steps = (1.3 * t_stop / dt) as u64;
    for step in 1..=steps {
        eng.step().unwrap();
        let t = step as f64 * dt;
        let v = eng.state().velocity[0].x;
        if t > 0.2 * t_stop && t < 0.8 * t_stop && step % 50 == 0 {
            samples.push((t, v));
        }
        if stopped_at.is_none() && v <= 1e-4 * v0 {
            stopped_at = Some(t);
        }
    }
    // Least-squares slope of v(t) over the middle of the deceleration.
    let n = samples.len() as f64;
    let (st, sv) = samples
        .iter()
        .fold((0.0, 0.0), |(a, b), (t, v)| (a + t, b + v));
    let (mt, mv) = (st / n, sv / n);
    let (num, den) = samples.iter().fold((0.0, 0.0), |(a, b), (t, v)| {
        (a + (t - mt) * (v - mv), b + (t - mt) * (t - mt))
    });
    let slope = -num / den;
    assert!(
        (slope / decel - 1.0).abs() < 0.01,
        "deceleration {slope}, expected {decel}"
    );
    let t = stopped_at.expect("the sphere stops");
    assert!(
        (t / t_stop - 1.0).abs() < 0.01,
        "stop time {t}, expected {t_stop}"
    );
    let v = eng.state().velocity[0].length();
    let spin = eng.angular_velocity(0).length();
    assert!(
        v < 1e-4 * v0 && spin * r < 1e-4 * v0,
        "at rest: v {v}, omega R {}",
        spin * r
    );
}
