//! Wall stress and Janssen (docs/VALIDATION.md §6): binning of synthetic wall
//! loads, the force-balance vertical stress, the Janssen fit on an exact and a noisy
//! synthetic profile, and the real test: fill a bed, lower the base to mobilise the
//! wall friction, and recover the input wall friction from the fit.

use ellipdem::analysis::fields::Grid;
use ellipdem::analysis::wall_stress::{
    fit_janssen, janssen_test, StressAccumulator, StressProfile,
};
use ellipdem::config::scene;
use ellipdem::engine::{Snapshot, WallLoad};
use ellipdem::run::Backend;
use glam::{DQuat, DVec3};
use std::f64::consts::PI;

/// Side-wall contacts of known force, at known heights, and plate contacts: the
/// binned stresses are the force sums over the band or ring area; the column
/// balance gives (weight above - wall shear above) / (pi R^2).
#[test]
fn accumulator_bins_forces_into_stresses() {
    let (radius, dz) = (0.02, 0.002);
    let grid = Grid::new(radius, dz, 0.02);
    let mut acc = StressAccumulator::new(grid, 0.005);
    let mut snap = Snapshot::default();
    // Ten particles of weight 0.01 N, one per row centre.
    for iz in 0..10 {
        snap.position.push(DVec3::new(0.0, 0.0, grid.z_center(iz)));
        snap.velocity.push(DVec3::ZERO);
        snap.orientation.push(DQuat::IDENTITY);
        snap.angular_velocity.push(DVec3::ZERO);
        snap.active.push(true);
    }
    let mut loads = Vec::new();
    for iz in 0..10 {
        let z = grid.z_center(iz) + 0.0004;
        for a in 0..4 {
            let phi = a as f64 * 0.5 * PI + 0.3;
            let er = DVec3::new(phi.cos(), phi.sin(), 0.0);
            // Outward normal force 0.1 N, downward drag on the wall 0.002 N.
            loads.push(WallLoad {
                wall: 0,
                particle: iz as u32,
                point: er * radius + DVec3::new(0.0, 0.0, z),
                force: 0.1 * er - 0.002 * DVec3::Z,
                normal: er,
            });
        }
    }
    // Plate: a contact in ring 3 pressing 0.05 N down, one inside the orifice rim ring.
    loads.push(WallLoad {
        wall: 1,
        particle: 0,
        point: DVec3::new(grid.r_center(3), 0.0, 0.0),
        force: DVec3::new(0.0, 0.0, -0.05),
        normal: -DVec3::Z,
    });
    acc.add(&snap, &loads, 0.01, 0.0, 0.0);
    let p = acc.profile().unwrap();
    let band = 2.0 * PI * radius * grid.dz;
    for iz in 0..10 {
        assert!((p.side_normal[iz] - 0.4 / band).abs() < 1e-9 * p.side_normal[iz]);
        assert!((p.side_shear[iz] - 0.008 / band).abs() < 1e-9 * p.side_shear[iz]);
        assert!(p.side_hoop[iz].abs() < 1e-12);
        // Above row centre iz: particles iz..9 (10 - iz of them, the one at the centre
        // included) and wall contacts of rows iz..9.
        let expected =
            (0.01 * (10 - iz) as f64 - 0.008 * (10 - iz) as f64) / (PI * radius * radius);
        assert!(
            (p.vertical[iz] - expected).abs() < 1e-9,
            "row {iz}: {} vs {expected}",
            p.vertical[iz]
        );
    }
    let ring = PI * ((4.0 * grid.dr).powi(2) - (3.0 * grid.dr).powi(2));
    assert!((p.bottom_normal[3] - 0.05 / ring).abs() < 1e-9 * p.bottom_normal[3]);
    // Rings fully inside the orifice have no plate area: no stress value.
    assert!(p.bottom_normal[0].is_nan() && p.bottom_area[0] == 0.0);
    assert!((p.plate_force - 0.05).abs() < 1e-12 && (p.weight - 0.1).abs() < 1e-12);
}

fn janssen_profile(
    mu_w: f64,
    k: f64,
    rho: f64,
    diameter: f64,
    height: f64,
    noise: &[f64],
) -> StressProfile {
    let grid = Grid::new(0.5 * diameter, 0.002, height);
    let lambda = diameter / (4.0 * mu_w * k);
    let g = 9.81;
    let heights: Vec<f64> = (0..grid.n_z).map(|iz| grid.z_center(iz)).collect();
    let sigma_v: Vec<f64> = heights
        .iter()
        .map(|z| rho * g * lambda * (1.0 - (-(height - z).max(0.0) / lambda).exp()))
        .collect();
    let sigma_h: Vec<f64> = sigma_v
        .iter()
        .enumerate()
        .map(|(i, s)| k * s * (1.0 + noise[i % noise.len()]))
        .collect();
    StressProfile {
        samples: 1,
        side_shear: sigma_h.iter().map(|s| mu_w * s).collect(),
        side_normal: sigma_h,
        side_hoop: vec![0.0; heights.len()],
        side_contacts: vec![1.0; heights.len()],
        vertical: sigma_v,
        radii: vec![0.01],
        bottom_area: vec![1.0],
        bottom_normal: vec![0.0],
        bottom_shear: vec![0.0],
        bottom_contacts: vec![0.0],
        plate_force: 0.0,
        wall_force: 0.0,
        weight: 0.0,
        hopper_radius: 0.5 * diameter,
        heights,
    }
}

/// An exact Janssen profile gives back mu_w K, K and mu_w to 1e-6 with R^2 = 1; with
/// +-3% noise on sigma_h, mu_w K within 5% and R^2 > 0.98.
#[test]
fn janssen_fit_recovers_a_synthetic_profile() {
    let (mu_w, k, rho, d, h) = (0.4, 0.55, 1500.0, 0.04, 0.12);
    let exact = janssen_profile(mu_w, k, rho, d, h, &[0.0]);
    let fit = fit_janssen(&exact, h, rho, 9.81, 0.004, mu_w, true).unwrap();
    assert!((fit.mu_w_k / (mu_w * k) - 1.0).abs() < 1e-6, "{fit:?}");
    assert!((fit.mu_w_mobilised - mu_w).abs() < 1e-9);
    assert!((fit.k.unwrap() - k).abs() < 1e-9);
    assert!((fit.mu_w_janssen.unwrap() - mu_w).abs() < 1e-6);
    assert!((fit.amplitude_over_rho_g_lambda - 1.0).abs() < 1e-6);
    assert!((fit.shear_mu_w_k.unwrap() / (mu_w * k) - 1.0).abs() < 1e-6);
    assert!((fit.sigma_h_mu_w_k.unwrap() / (mu_w * k) - 1.0).abs() < 1e-6);
    for z in [0.01, 0.05, 0.1] {
        let i = exact
            .heights
            .iter()
            .position(|h| (h - z).abs() < 0.0011)
            .unwrap();
        let zi = exact.heights[i];
        assert!((fit.sigma_h(zi) / exact.side_normal[i] - 1.0).abs() < 1e-6);
        assert!((fit.sigma_v(zi).unwrap() / exact.vertical[i] - 1.0).abs() < 1e-6);
    }
    assert!(fit.r_squared > 1.0 - 1e-12);
    // Rows within one d_v of the surface and of the plate are left out.
    assert!(
        fit.depth_range[0] >= 0.004 && fit.depth_range[1] <= h - 0.004,
        "{:?}",
        fit.depth_range
    );
    // Noisy sigma_h, fitted as a flowing bed's profile (sigma_h itself).
    let noisy = janssen_profile(mu_w, k, rho, d, h, &[0.03, -0.02, 0.01, -0.03, 0.02]);
    let fit = fit_janssen(&noisy, h, rho, 9.81, 0.004, mu_w, false).unwrap();
    assert!(fit.k.is_none());
    assert!(
        (fit.amplitude_over_rho_g_lambda / k - 1.0).abs() < 0.1,
        "{fit:?}"
    );
    assert!((fit.mu_w_k / (mu_w * k) - 1.0).abs() < 0.05, "{fit:?}");
    assert!(fit.r_squared > 0.98);
    // A linear (hydrostatic) profile is not Janssen: the saturation length runs away
    // and mu_w K drops far below the input.
    let mut hydro = exact.clone();
    for ((s, v), z) in hydro
        .side_normal
        .iter_mut()
        .zip(hydro.vertical.iter_mut())
        .zip(&hydro.heights)
    {
        *v = rho * 9.81 * (h - z).max(0.0);
        *s = 0.5 * *v;
    }
    for static_bed in [false, true] {
        let f = fit_janssen(&hydro, h, rho, 9.81, 0.004, mu_w, static_bed);
        assert!(
            f.as_ref().is_none_or(|f| f.mu_w_k < 0.2 * mu_w * k),
            "{f:?}"
        );
    }
}

/// The Janssen test bed (docs/VALIDATION.md §6): about 1000 spheres (d = 5 mm, soft E = 1e6
/// Pa for speed) filled to 2.5 D in a 40 mm cylinder, particle friction 0.5, wall
/// friction 0.4.
const JANSSEN_BED: &str = r#"{
  "name": "janssen",
  "hopper": { "diameter": 0.04, "orifice_diameter": 0.01 },
  "particles": { "fill_height": 0.1, "shape": { "kind": "sphere", "diameter": 0.005 } },
  "material": { "youngs_modulus": 1e6, "poisson_ratio": 0.3, "sliding_friction": 0.5, "rolling_friction": 5e-5 },
  "wall_material": { "youngs_modulus": 1e6, "poisson_ratio": 0.3, "sliding_friction": 0.4, "rolling_friction": 5e-5 },
  "fill": { "seed": 4, "max_time": 4.0 }
}"#;
const INPUT_WALL_FRICTION: f64 = 0.4;

fn janssen_report(name: &str) -> ellipdem::analysis::wall_stress::JanssenReport {
    let config = scene::parse(JANSSEN_BED, "janssen", &[]).unwrap();
    let dir = std::env::temp_dir().join(format!("ellipdem-test-{}-{name}", std::process::id()));
    let report = janssen_test(config, Backend::Cpu, None, Some(&dir)).unwrap();
    let fit = report.fit.as_ref().expect("a Janssen fit");
    eprintln!(
        "janssen: {} particles, surface {:.4} m, column density {:.1} kg/m^3; mu_w K = {:.4}, K = {:?}, \
         mu_w (Janssen) = {:?}, mu_w mobilised = {:.4}, A/(rho g lambda) = {:.4}, R2 = {:.4}, \
         plate/weight = {:.3}; poured bed (mu_w K, mobilised, R2): {:?}",
        report.particles,
        report.surface,
        report.column_density,
        fit.mu_w_k,
        fit.k,
        fit.mu_w_janssen,
        fit.mu_w_mobilised,
        fit.amplitude_over_rho_g_lambda,
        fit.r_squared,
        report.profile.plate_force / report.profile.weight,
        report.poured_fit.as_ref().map(|f| (f.mu_w_k, f.mu_w_mobilised, f.r_squared))
    );
    assert!(dir.join("janssen.svg").exists() && dir.join("janssen.csv").exists());
    report
}

/// Fill, lower the base by d/3 at 0.02 m/s (`JanssenProcedure::for_scene`), fit the
/// force-balance sigma_v with the measured column density (about 6 s on two cores).
/// Gates: the Janssen form fits, R^2 > 0.98 (docs/VALIDATION.md §6); the free-amplitude fit
/// agrees with the column weight, A / (rho_b g lambda) within 10% of 1; Janssen's
/// wall friction mu_w K / K agrees with the mobilised tau/sigma_h within 10% (the
/// law's own consistency); the mobilised friction is at most the input (Coulomb's
/// bound at every contact: a sign or area error would break it) and the base drop
/// mobilised most of it (above 0.6 of the input, and above the poured bed's); the
/// base carries less than the weight (H > D).
#[test]
fn janssen_fit_on_a_mobilised_bed_is_consistent() {
    let report = janssen_report("janssen");
    let fit = report.fit.as_ref().unwrap();
    assert!(fit.r_squared > 0.98, "{fit:?}");
    assert!(
        (fit.amplitude_over_rho_g_lambda - 1.0).abs() < 0.1,
        "{fit:?}"
    );
    let janssen_mu = fit.mu_w_janssen.expect("K from the force balance");
    assert!(
        (janssen_mu / fit.mu_w_mobilised - 1.0).abs() < 0.1,
        "{fit:?}"
    );
    assert!(
        fit.mu_w_mobilised <= INPUT_WALL_FRICTION * (1.0 + 1e-9),
        "{fit:?}"
    );
    assert!(fit.mu_w_mobilised > 0.6 * INPUT_WALL_FRICTION, "{fit:?}");
    let poured = report.poured_fit.as_ref().unwrap();
    assert!(poured.mu_w_mobilised < fit.mu_w_mobilised, "{poured:?}");
    assert!(report.profile.plate_force < report.profile.weight);
}

/// The issue's acceptance test: on a settled bed of AR 1.5 spheroids whose base is
/// lowered slowly, the Janssen wall friction (and the one mobilised at the wall,
/// tau/sigma) is the input wall friction within 10%. Measured 0.388-0.392 for 0.40
/// over seeds and bed heights.
///
/// Spheres are not used here on purpose: in the sphere bed above, wall spheres partly
/// roll down with the bed instead of sliding (about 30% of wall contacts slip at under
/// a fifth of the bed's speed), and the wall mobilises only about 0.31 of 0.40 however
/// slowly the base moves; spheroids cannot roll along the wall and mobilise it fully.
#[test]
fn janssen_wall_friction_equals_input_within_10_percent() {
    let config = scene::parse(
        JANSSEN_BED,
        "janssen",
        &[
            r#"particles.shape={"kind": "spheroid", "aspect_ratio": 1.5, "equivalent_diameter": 0.005}"#.to_string(),
            "particles.fill_height=0.08".to_string(),
        ],
    )
    .unwrap();
    let dir = std::env::temp_dir().join(format!(
        "ellipdem-test-{}-janssen-spheroids",
        std::process::id()
    ));
    let report = janssen_test(config, Backend::Cpu, None, Some(&dir)).unwrap();
    let fit = report.fit.as_ref().expect("a Janssen fit");
    eprintln!(
        "janssen (spheroids): mu_w K = {:.4}, R2 = {:.4}, mu_w (Janssen) = {:?}, mobilised = {:.4}",
        fit.mu_w_k, fit.r_squared, fit.mu_w_janssen, fit.mu_w_mobilised
    );
    assert!(fit.r_squared > 0.98, "{fit:?}");
    let janssen_mu = fit.mu_w_janssen.expect("K from the force balance");
    assert!(
        (janssen_mu / INPUT_WALL_FRICTION - 1.0).abs() < 0.1,
        "Janssen mu_w {janssen_mu} vs input {INPUT_WALL_FRICTION}: {fit:?}"
    );
    assert!(
        (fit.mu_w_mobilised / INPUT_WALL_FRICTION - 1.0).abs() < 0.1,
        "mobilised mu_w {} vs input {INPUT_WALL_FRICTION}",
        fit.mu_w_mobilised
    );
}
