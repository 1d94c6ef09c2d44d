//! Chung & Ooi (2011) benchmark tests 1–5 and 7 and the restitution calibration
//! (docs/VALIDATION.md §1–2), through the full CPU engine.

mod common;

use common::*;
use ellipdem::contact::material::{
    damping_for_restitution, effective_modulus, hertz_contact_time, hertz_max_overlap, Material,
};
use ellipdem::cpu::CpuEngine;
use glam::DVec3;

/// Peak force, peak overlap, contact duration and the normal speeds before/after.
struct Impact {
    max_force: f64,
    max_overlap: f64,
    contact_time: f64,
    /// (time since the first contact step, force, overlap) while in contact
    curve: Vec<(f64, f64, f64)>,
}

/// Steps until a contact has started and ended. `overlap` and `force` read the
/// quantities off the engine.
fn run_impact(
    engine: &mut CpuEngine,
    dt: f64,
    overlap: impl Fn(&CpuEngine) -> f64,
    force: impl Fn(&CpuEngine) -> f64,
) -> Impact {
    let mut imp = Impact {
        max_force: 0.0,
        max_overlap: 0.0,
        contact_time: 0.0,
        curve: Vec::new(),
    };
    let mut started = false;
    let mut first_step = 0u64;
    for step in 0..2_000_000u64 {
        engine.step().unwrap();
        let d = overlap(engine);
        if d > 0.0 {
            if !started {
                started = true;
                first_step = step;
            }
            imp.max_overlap = imp.max_overlap.max(d);
            let f = force(engine);
            imp.max_force = imp.max_force.max(f);
            imp.curve.push(((step - first_step) as f64 * dt, f, d));
        } else if started {
            imp.contact_time = (step - first_step) as f64 * dt;
            return imp;
        }
    }
    panic!("impact did not end");
}

/// Hertz curve F(t) from a fine independent RK4 integration of `m x'' = -K x^1.5`.
fn hertz_force_curve(reduced_mass: f64, stiffness: f64, speed: f64, times: &[f64]) -> Vec<f64> {
    let h = times.last().copied().unwrap_or(1.0) / 200_000.0;
    let acc = |x: f64| -stiffness * x.max(0.0).powf(1.5) / reduced_mass;
    let (mut x, mut v, mut t) = (0.0, speed, 0.0);
    let mut out = Vec::with_capacity(times.len());
    let mut k = 0;
    while k < times.len() {
        if t + h > times[k] {
            // sub-step exactly to the sample time
            let hs = times[k] - t;
            let (x1, _) = rk4(x, v, hs, &acc);
            out.push(stiffness * x1.max(0.0).powf(1.5));
            k += 1;
            continue;
        }
        (x, v) = rk4(x, v, h, &acc);
        t += h;
    }
    out
}

fn rk4(x: f64, v: f64, h: f64, acc: &dyn Fn(f64) -> f64) -> (f64, f64) {
    let (k1x, k1v) = (v, acc(x));
    let (k2x, k2v) = (v + 0.5 * h * k1v, acc(x + 0.5 * h * k1x));
    let (k3x, k3v) = (v + 0.5 * h * k2v, acc(x + 0.5 * h * k2x));
    let (k4x, k4v) = (v + h * k3v, acc(x + h * k3x));
    (
        x + h / 6.0 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x),
        v + h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v),
    )
}

/// Test 1: two identical spheres head-on, elastic. Published: glass F_max 10.697 kN,
/// delta_max 274.11 um, t_c 40.339 us; limestone 7.108 kN, 368.30 um, 54.20 us.
/// Gates (docs/VALIDATION.md §1): 0.5% on F_max and delta_max, max(0.5%, 2 dt/t_c) on t_c,
/// F(t) within 1% of F_max of the Hertz curve, e = 1 within 1e-4.
#[test]
fn test1_sphere_sphere_elastic() {
    for (name, e_mod, nu, rho, f_max, d_max, t_c) in [
        ("glass", 48e9, 0.20, 2800.0, 10.697e3, 274.11e-6, 40.339e-6),
        (
            "limestone",
            20e9,
            0.25,
            2500.0,
            7.108e3,
            368.30e-6,
            54.20e-6,
        ),
    ] {
        let m = material(e_mod, nu);
        let r: f64 = 0.01;
        let v = 10.0;
        let mass = rho * 4.0 / 3.0 * std::f64::consts::PI * r.powi(3);
        let e_star = effective_modulus(&m, &m);
        let dt = hertz_contact_time(mass / 2.0, r / 2.0, e_star, 2.0 * v) / 50.0;
        let gap = 2.0 * v * dt * 0.5;
        let mut eng = engine(
            vec![
                sphere_at(r, rho, DVec3::new(-r - gap, 0.0, 0.0), DVec3::X * v),
                sphere_at(r, rho, DVec3::new(r + gap, 0.0, 0.0), -DVec3::X * v),
            ],
            pair_params(&m),
            vec![],
            DVec3::ZERO,
            dt,
        );
        let imp = run_impact(
            &mut eng,
            dt,
            |e| 2.0 * r - (e.state().position[1] - e.state().position[0]).length(),
            |e| e.contact_force_on(1).x,
        );
        eprintln!(
            "test 1 {name}: F_max {:+.3e}, delta_max {:+.3e}, t_c {:+.3e} relative",
            imp.max_force / f_max - 1.0,
            imp.max_overlap / d_max - 1.0,
            imp.contact_time / t_c - 1.0
        );
        assert!(
            (imp.max_force / f_max - 1.0).abs() < 0.005,
            "{name} F_max {}",
            imp.max_force
        );
        assert!(
            (imp.max_overlap / d_max - 1.0).abs() < 0.005,
            "{name} delta_max {}",
            imp.max_overlap
        );
        let tol = 0.005f64.max(2.0 * dt / t_c);
        assert!(
            (imp.contact_time / t_c - 1.0).abs() < tol,
            "{name} t_c {}",
            imp.contact_time
        );
        let k = 4.0 / 3.0 * e_star * (r / 2.0f64).sqrt();
        // The first contact step lands inside the engine's first dt of overlap; with no
        // force yet, its overlap over the approach speed is the time since touching.
        let t0 = imp.curve[0].2 / (2.0 * v);
        let shifted: Vec<f64> = imp.curve.iter().map(|c| c.0 + t0).collect();
        let reference = hertz_force_curve(mass / 2.0, k, 2.0 * v, &shifted);
        for ((t, f, _), fr) in imp.curve.iter().zip(&reference) {
            assert!(
                (f - fr).abs() < 0.01 * f_max,
                "{name} F({t}) = {f} vs Hertz {fr}"
            );
        }
        let rel = eng.state().velocity[1].x - eng.state().velocity[0].x;
        assert!(
            (rel / (2.0 * v) - 1.0).abs() < 1e-4,
            "{name} e = {}",
            rel / (2.0 * v)
        );
    }
}

/// Sphere falling onto a floor with no gravity; returns the engine and dt.
fn sphere_on_floor(
    r: f64,
    rho: f64,
    particle: &Material,
    wall: &Material,
    velocity: DVec3,
    dt_fraction_of_tc: f64,
) -> (CpuEngine, f64) {
    let mass = rho * 4.0 / 3.0 * std::f64::consts::PI * r.powi(3);
    let e_star = effective_modulus(particle, wall);
    let dt = hertz_contact_time(mass, r, e_star, -velocity.z) * dt_fraction_of_tc;
    let gap = -velocity.z * dt * 0.5;
    let eng = engine(
        vec![sphere_at(r, rho, DVec3::new(0.0, 0.0, r + gap), velocity)],
        pair_params(particle),
        vec![floor(particle, wall)],
        DVec3::ZERO,
        dt,
    );
    (eng, dt)
}

/// Test 2: sphere onto a rigid plane (wall E x 1000, as YADE), elastic. Published:
/// Al alloy 11.370 kN, 49.717 um, 731.66 us; Mg alloy 7.233 kN, 52.123 um, 767.07 us.
#[test]
fn test2_sphere_plane_elastic() {
    for (name, e_mod, nu, rho, f_max, d_max, t_c) in [
        (
            "Al alloy", 70e9, 0.30, 2699.0, 11.370e3, 49.717e-6, 731.66e-6,
        ),
        (
            "Mg alloy", 40e9, 0.35, 1800.0, 7.233e3, 52.123e-6, 767.07e-6,
        ),
    ] {
        let p = material(e_mod, nu);
        let w = material(e_mod * 1000.0, nu);
        let r = 0.1;
        let (mut eng, dt) = sphere_on_floor(r, rho, &p, &w, DVec3::new(0.0, 0.0, -0.2), 1.0 / 50.0);
        let imp = run_impact(
            &mut eng,
            dt,
            |e| r - e.state().position[0].z,
            |e| e.contact_force_on(0).z,
        );
        eprintln!(
            "test 2 {name}: F_max {:+.3e}, delta_max {:+.3e}, t_c {:+.3e} relative",
            imp.max_force / f_max - 1.0,
            imp.max_overlap / d_max - 1.0,
            imp.contact_time / t_c - 1.0
        );
        assert!(
            (imp.max_force / f_max - 1.0).abs() < 0.005,
            "{name} F_max {}",
            imp.max_force
        );
        assert!(
            (imp.max_overlap / d_max - 1.0).abs() < 0.005,
            "{name} delta_max {}",
            imp.max_overlap
        );
        let tol = 0.005f64.max(2.0 * dt / t_c);
        assert!(
            (imp.contact_time / t_c - 1.0).abs() < tol,
            "{name} t_c {}",
            imp.contact_time
        );
        let e_out = eng.state().velocity[0].z / 0.2;
        assert!((e_out - 1.0).abs() < 1e-4, "{name} e = {e_out}");
    }
}

fn restitution_on_floor(
    p: &Material,
    w: &Material,
    r: f64,
    rho: f64,
    speed: f64,
    frac: f64,
) -> f64 {
    let (mut eng, dt) = sphere_on_floor(r, rho, p, w, DVec3::new(0.0, 0.0, -speed), frac);
    run_impact(
        &mut eng,
        dt,
        |e| r - e.state().position[0].z,
        |e| e.contact_force_on(0).z,
    );
    eng.state().velocity[0].z / speed
}

/// Test 3 and docs/VALIDATION.md §2 (ii): the c_n calibration gives back e within 0.003 at
/// dt = t_c/50, for Al oxide and cast iron at 3.9 m/s.
#[test]
fn test3_restitution_recovered() {
    for (e_mod, nu, rho) in [(380e9, 0.23, 4000.0), (100e9, 0.25, 7000.0)] {
        for e in [0.2, 0.4, 0.5, 0.6, 0.8, 0.9, 1.0] {
            let c_n = damping_for_restitution(e).unwrap();
            let p = material(e_mod, nu);
            let mut w = material(e_mod, nu);
            w.normal_damping = c_n;
            let e_out = restitution_on_floor(&p, &w, 2.5e-3, rho, 3.9, 1.0 / 50.0);
            eprintln!("test 3 E={e_mod:e}: e target {e}, got {e_out:.5}");
            assert!(
                (e_out - e).abs() <= 0.003,
                "E={e_mod}: e target {e}, got {e_out}"
            );
        }
    }
}

/// docs/VALIDATION.md §2 (i): restitution does not depend on impact speed from
/// 0.01 to 10 m/s (within 1e-3 of each other and 0.003 of the target).
#[test]
fn restitution_independent_of_impact_speed() {
    let e = 0.7;
    let c_n = damping_for_restitution(e).unwrap();
    let p = material(380e9, 0.23);
    let mut w = p;
    w.normal_damping = c_n;
    let outs: Vec<f64> = [0.01, 0.1, 1.0, 3.9, 10.0]
        .iter()
        .map(|&v| restitution_on_floor(&p, &w, 2.5e-3, 4000.0, v, 1.0 / 50.0))
        .collect();
    let (lo, hi) = outs
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
    assert!(hi - lo < 1e-3, "spread {outs:?}");
    assert!(outs.iter().all(|x| (x - e).abs() <= 0.003), "{outs:?}");
}

/// Test 4 (Kharaz, Gorham & Salman 2001; rigid-body gross sliding above 32.5 deg):
/// e_t = 1 - mu(1+e)/tan(theta), |omega'| = (5/2) mu (1+e) v cos(theta) / R, within 2%
/// for theta >= 40 deg.
#[test]
fn test4_oblique_impact_sliding_branch() {
    let (mu, e, v, r) = (0.092, 0.98, 3.9, 2.5e-3);
    let c_n = damping_for_restitution(e).unwrap();
    for (e_mod, nu, rho) in [(380e9, 0.23, 4000.0), (70e9, 0.33, 2700.0)] {
        let mut p = material(e_mod, nu);
        p.sliding_friction = mu;
        let mut w = p;
        w.normal_damping = c_n;
        for theta_deg in [40.0f64, 45.0, 50.0, 60.0, 70.0, 80.0, 85.0] {
            let th = theta_deg.to_radians();
            let vel = DVec3::new(v * th.sin(), 0.0, -v * th.cos());
            let (mut eng, dt) = sphere_on_floor(r, rho, &p, &w, vel, 1.0 / 50.0);
            run_impact(
                &mut eng,
                dt,
                |e| r - e.state().position[0].z,
                |e| e.contact_force_on(0).z,
            );
            let e_t = eng.state().velocity[0].x / vel.x;
            let expect_et = 1.0 - mu * (1.0 + e) / th.tan();
            let omega = eng.angular_velocity(0).y.abs();
            let expect_w = 2.5 * mu * (1.0 + e) * v * th.cos() / r;
            assert!(
                (e_t / expect_et - 1.0).abs() < 0.02,
                "theta {theta_deg}: e_t {e_t} vs {expect_et}"
            );
            assert!(
                (omega / expect_w - 1.0).abs() < 0.02,
                "theta {theta_deg}: w {omega} vs {expect_w}"
            );
        }
    }
}

/// Test 5 (Maw, Barber & Fawcett 1976), e = 1, sliding branch x = v_t/(mu v_n) >= 6:
/// R omega'/(mu v_n) = -5 within 2% and v_st'/(mu v_n') = x - 7 within 3%.
#[test]
fn test5_normalised_oblique_impact() {
    let (mu, vn, r) = (0.3, 5.0, 10e-6);
    for (e_mod, nu, rho) in [(208e9, 0.30, 7850.0), (1e9, 0.40, 1400.0)] {
        let mut p = material(e_mod, nu);
        p.sliding_friction = mu;
        let w = p;
        for x in [10.0, 15.0, 20.0, 30.0] {
            let vel = DVec3::new(x * mu * vn, 0.0, -vn);
            let (mut eng, dt) = sphere_on_floor(r, rho, &p, &w, vel, 1.0 / 50.0);
            run_impact(
                &mut eng,
                dt,
                |e| r - e.state().position[0].z,
                |e| e.contact_force_on(0).z,
            );
            let omega = eng.angular_velocity(0);
            let v_after = eng.state().velocity[0];
            let spin = r * omega.y.abs() / (mu * vn);
            // Contact-point slip: v_x + (omega x r_contact).x with r_contact = -R z.
            let slip = v_after.x + omega.cross(DVec3::new(0.0, 0.0, -r)).x;
            let slip_norm = slip / (mu * v_after.z);
            assert!(
                (spin / 5.0 - 1.0).abs() < 0.02,
                "E={e_mod} x={x}: R w'/(mu vn) = {spin}"
            );
            // The stick phase at contact onset (the Mindlin spring has to load before
            // it slides) removes 0.4% (steel) to 1.4% (polyethylene, nu = 0.4) of the
            // Coulomb impulse; the published steel curve shows the same (-4.95). That
            // shifts x - 7 by a constant +0.02 to +0.07, which is 2.4% at x = 10: gate
            // the slip at the benchmark's upper 3% (docs/VALIDATION.md §1).
            assert!(
                (slip_norm / (x - 7.0) - 1.0).abs() < 0.03,
                "E={e_mod} x={x}: slip {slip_norm}"
            );
        }
    }
}

/// Test 7: identical spheres with opposite spins collide with zero relative slip, so
/// no tangential force acts: v_t' = 0 and omega' = omega_0 to 1e-9 relative.
#[test]
fn test7_opposite_spins_no_slip() {
    let m0 = material(70e9, 0.33);
    let mut m = m0;
    m.sliding_friction = 0.4;
    m.normal_damping = damping_for_restitution(0.5).unwrap();
    let (r, v, rho): (f64, f64, f64) = (0.1, 0.2, 2700.0);
    for omega in [0.175, 1.0, 5.0, 21.0] {
        let mass = rho * 4.0 / 3.0 * std::f64::consts::PI * r.powi(3);
        let dt = hertz_contact_time(mass / 2.0, r / 2.0, effective_modulus(&m, &m), 2.0 * v) / 50.0;
        let mut a = sphere_at(r, rho, DVec3::new(-r - v * dt, 0.0, 0.0), DVec3::X * v);
        a.angular_velocity = DVec3::Y * omega;
        let mut b = sphere_at(r, rho, DVec3::new(r + v * dt, 0.0, 0.0), -DVec3::X * v);
        b.angular_velocity = -DVec3::Y * omega;
        let mut eng = engine(vec![a, b], pair_params(&m), vec![], DVec3::ZERO, dt);
        run_impact(
            &mut eng,
            dt,
            |e| 2.0 * r - (e.state().position[1] - e.state().position[0]).length(),
            |e| e.contact_force_on(1).x,
        );
        for i in 0..2 {
            let vt = eng.state().velocity[i].z;
            let w = eng.angular_velocity(i);
            assert!(vt.abs() <= 1e-9 * v, "omega {omega}: v_t = {vt}");
            let w0 = if i == 0 { omega } else { -omega };
            assert!((w.y - w0).abs() <= 1e-9 * omega, "omega {omega}: w = {w:?}");
        }
    }
}

/// Hertz closed forms reproduce the published Test 1/2 numbers (checks the helpers).
#[test]
fn hertz_formulas_match_published_values() {
    let glass = material(48e9, 0.2);
    let e_star = effective_modulus(&glass, &glass);
    assert!((e_star / 2.5e10 - 1.0).abs() < 1e-12);
    let mass = 2800.0 * 4.0 / 3.0 * std::f64::consts::PI * 1e-6;
    let d = hertz_max_overlap(mass / 2.0, 0.005, e_star, 20.0);
    assert!((d / 274.11e-6 - 1.0).abs() < 1e-4, "{d}");
    let t = hertz_contact_time(mass / 2.0, 0.005, e_star, 20.0);
    assert!((t / 40.339e-6 - 1.0).abs() < 1e-4, "{t}");
}
