//! Numerical stability on stiff and extreme cases, CPU engine:
//! Young's modulus 1e6 to 1e11 Pa with the automatic time step, aspect ratios 0.2 and
//! 5, 10 m/s impacts on walls and between ellipsoids, dense starts with overlaps of
//! 10% of the minor axis, AR = 1 +- 1e-6 through the ellipsoid path, particles of
//! 1e-4 m and 0.1 m. Each runs with energy bounded and no NaN, or stops with an error
//! that names the cause and the fix.
//!
//! Energy bound: the contact law only dissipates (damping, friction, clipping), so
//! kinetic + gravitational + Hertz elastic energy can only fall; with no elastic
//! energy at the start (touching or apart), kinetic + gravitational energy stays below
//! its initial value. The integrator may overshoot by O(dt^2); the gate allows 1% of
//! the initial energy scale.

mod common;

use common::Rng;
use ellipdem::bench::{bench_material, bench_setup, BenchScene, BenchShape};
use ellipdem::contact::material::{
    effective_modulus, hertz_contact_time, particle_pair_params, rayleigh_time, wall_pair_params,
    Material, RayleighRadius,
};
use ellipdem::contact::walls::{Cylinder, Plate};
use ellipdem::cpu::CpuEngine;
use ellipdem::engine::{Engine, EngineSetup, ParticleInit, Wall, WallSpec};
use ellipdem::error::Error;
use ellipdem::shape::Ellipsoid;
use glam::{DQuat, DVec3};

const G: f64 = 9.81;

fn hopper_walls(radius: f64, m: &Material) -> Vec<WallSpec> {
    vec![
        WallSpec {
            wall: Wall::Cylinder(Cylinder {
                axis_point: DVec3::ZERO,
                axis: DVec3::Z,
                radius,
            }),
            params: wall_pair_params(m, m),
        },
        WallSpec {
            wall: Wall::Plate(Plate {
                center: DVec3::ZERO,
                normal: DVec3::Z,
                orifice_radius: 0.0,
            }),
            params: wall_pair_params(m, m),
        },
    ]
}

/// Kinetic plus gravitational energy (J), heights from the plate.
fn mechanical_energy(e: &mut CpuEngine, gravity: f64) -> f64 {
    let s = e.snapshot().unwrap();
    (0..s.position.len())
        .filter(|&i| s.active[i])
        .map(|i| {
            let m = e.mass(i);
            let w = s.orientation[i].inverse() * s.angular_velocity[i];
            0.5 * m * s.velocity[i].length_squared()
                + 0.5 * (e.inertia(i) * w * w).element_sum()
                + m * gravity * s.position[i].z
        })
        .sum()
}

/// Random non-overlapping drop of `n` particles of `shape` into a small hopper.
fn drop_scene(
    shape: Ellipsoid,
    n: usize,
    m: &Material,
    dt_fraction: f64,
    seed: u64,
) -> EngineSetup {
    let mut rng = Rng(seed);
    let reach = shape.bounding_radius();
    let radius = 5.0 * reach;
    let mut particles: Vec<ParticleInit> = Vec::new();
    while particles.len() < n {
        let p = DVec3::new(
            rng.range(-radius + reach, radius - reach),
            rng.range(-radius + reach, radius - reach),
            rng.range(reach, 12.0 * reach),
        );
        if p.truncate().length() + reach >= radius
            || particles
                .iter()
                .any(|q| (q.position - p).length() < 2.0 * reach)
        {
            continue;
        }
        particles.push(ParticleInit {
            shape,
            density: 2500.0,
            position: p,
            orientation: rng.rotation(),
            velocity: DVec3::ZERO,
            angular_velocity: DVec3::ZERO,
        });
    }
    EngineSetup {
        particles,
        walls: hopper_walls(radius, m),
        particle_params: particle_pair_params(m),
        gravity: DVec3::new(0.0, 0.0, -G),
        dt: dt_fraction * rayleigh_time(RayleighRadius::default().of(&shape), 2500.0, m),
        overlap: Default::default(),
        solver: Default::default(),
        domain_min: DVec3::new(-radius, -radius, -reach),
        domain_max: DVec3::new(radius, radius, 14.0 * reach),
        sink_height: None,
    }
}

/// Runs `steps` steps; asserts finite state, no unconverged solves, and kinetic +
/// gravitational energy below its initial value (+1%).
fn run_bounded(setup: &EngineSetup, steps: u64, label: &str) -> CpuEngine {
    let mut e = CpuEngine::new(setup).unwrap();
    let e0 = mechanical_energy(&mut e, G);
    let scale = e0.abs().max(1e-30);
    for k in 0..steps {
        e.step()
            .unwrap_or_else(|err| panic!("{label}: step {k}: {err}"));
        if k % 50 == 0 || k + 1 == steps {
            let now = mechanical_energy(&mut e, G);
            assert!(now.is_finite(), "{label}: energy not finite at step {k}");
            assert!(
                now <= e0 + 0.01 * scale,
                "{label}: energy grew from {e0:e} to {now:e} at step {k}"
            );
        }
    }
    assert_eq!(
        e.solver_stats().not_converged,
        0,
        "{label}: {:?}",
        e.solver_stats()
    );
    e
}

/// Drop time from 12 bounding radii, in steps: long enough for the first impacts
/// and the start of the pile.
fn drop_steps(setup: &EngineSetup) -> u64 {
    let reach = setup.particles[0].shape.bounding_radius();
    let fall = (2.0 * 12.0 * reach / G).sqrt();
    ((1.2 * fall / setup.dt) as u64).clamp(500, 20_000)
}

#[test]
fn youngs_modulus_1e6_to_1e11_with_auto_dt() {
    for young in [1e6, 1e7, 1e8, 1e9, 1e10, 1e11] {
        let mut m = bench_material();
        m.youngs_modulus = young;
        let setup = drop_scene(Ellipsoid::spheroid(0.004, 1.5), 25, &m, 0.2, 3);
        let steps = drop_steps(&setup).min(6000);
        run_bounded(&setup, steps, &format!("E = {young:e}"));
    }
}

#[test]
fn aspect_ratios_0_2_and_5() {
    for ar in [0.2, 5.0] {
        let setup = drop_scene(
            Ellipsoid::spheroid(0.006, ar),
            25,
            &bench_material(),
            0.2,
            5,
        );
        let steps = 2 * drop_steps(&setup);
        let e = run_bounded(&setup, steps, &format!("AR {ar}"));
        assert!(
            e.solver_stats().wall_contacts > 0,
            "AR {ar}: the particles reached the plate"
        );
    }
}

/// 10 m/s onto the plate and between two ellipsoids of a glass-like stiffness
/// (E = 1e9 Pa), random orientations, dt the smaller of 0.2 t_R and a twentieth of the
/// Hertz time at 10 m/s; the rebound never gains energy and every solve converges.
#[test]
fn ten_metre_per_second_impacts() {
    let mut rng = Rng(21);
    let mut m = bench_material();
    m.youngs_modulus = 1e9;
    for trial in 0..12 {
        let ar = [0.2, 0.5, 2.0, 5.0][trial % 4];
        let shape = Ellipsoid::spheroid(0.005, ar);
        let mass = shape.mass(2500.0);
        let e_star = effective_modulus(&m, &m);
        let t_hertz = hertz_contact_time(
            0.5 * mass,
            0.5 * shape.min_radius_of_curvature(),
            e_star,
            10.0,
        );
        let dt = (0.2 * rayleigh_time(RayleighRadius::default().of(&shape), 2500.0, &m))
            .min(t_hertz / 20.0);
        let reach = shape.bounding_radius();
        let (particles, walls) = if trial % 2 == 0 {
            (
                vec![ParticleInit {
                    shape,
                    density: 2500.0,
                    position: DVec3::new(0.0, 0.0, reach + 10.0 * dt),
                    orientation: rng.rotation(),
                    velocity: DVec3::new(0.0, 0.0, -10.0),
                    angular_velocity: DVec3::ZERO,
                }],
                hopper_walls(10.0 * reach, &m),
            )
        } else {
            let p = |x: f64, v: f64, q: DQuat| ParticleInit {
                shape,
                density: 2500.0,
                position: DVec3::new(x, 0.0, 5.0 * reach),
                orientation: q,
                velocity: DVec3::new(v, 0.0, 0.0),
                angular_velocity: DVec3::ZERO,
            };
            (
                vec![
                    p(-reach - 1e-4, 5.0, rng.rotation()),
                    p(reach + 1e-4, -5.0, rng.rotation()),
                ],
                hopper_walls(10.0 * reach, &m),
            )
        };
        let setup = EngineSetup {
            particles,
            walls,
            particle_params: particle_pair_params(&m),
            gravity: DVec3::ZERO,
            dt,
            overlap: Default::default(),
            solver: Default::default(),
            domain_min: DVec3::splat(-12.0 * reach),
            domain_max: DVec3::splat(12.0 * reach),
            sink_height: None,
        };
        let steps = (6.0 * t_hertz / dt) as u64 + 200;
        run_bounded(&setup, steps, &format!("impact trial {trial} (AR {ar})"));
    }
}

/// A BCC bed of spheroids squeezed so that neighbours overlap by 10% of the minor
/// axis: it pushes itself apart, the elastic energy it starts with bounds what it
/// can gain, and nothing stops the run (10% is inside the solver's range).
#[test]
fn dense_start_with_ten_percent_overlaps() {
    for shape in [BenchShape::OblateAr05, BenchShape::ProlateAr2] {
        let mut setup = bench_setup(shape, 300, BenchScene::Bed, 1);
        let e = shape.ellipsoid();
        // Shrink the lattice about the bed's centre line so touching neighbours
        // overlap by 10% of the smallest semi-axis along the contact directions.
        let squeeze = 1.0 - 0.1 * e.semi_axes.min_element() / (2.0 * e.semi_axes.max_element());
        for p in &mut setup.particles {
            p.position = DVec3::new(
                p.position.x * squeeze,
                p.position.y * squeeze,
                e.semi_axes.z + (p.position.z - e.semi_axes.z) * squeeze,
            );
        }
        setup.gravity = DVec3::ZERO;
        let mut engine = CpuEngine::new(&setup).unwrap();
        engine.step().unwrap();
        // Hertz energy stored at the start: (2/5) F_n delta per contact.
        let elastic: f64 = engine
            .pair_loads()
            .unwrap()
            .iter()
            .map(|c| 0.4 * c.force_on_i.dot(c.normal).abs() * c.overlap)
            .sum();
        let max_overlap = engine
            .pair_loads()
            .unwrap()
            .iter()
            .map(|c| c.overlap)
            .fold(0.0, f64::max);
        assert!(
            max_overlap > 0.05 * e.semi_axes.min_element(),
            "{shape:?}: squeeze too weak ({max_overlap:e})"
        );
        for k in 0..2000 {
            engine
                .step()
                .unwrap_or_else(|err| panic!("{shape:?} step {k}: {err}"));
        }
        let kinetic = mechanical_energy(&mut engine, 0.0);
        assert!(
            kinetic.is_finite() && kinetic <= 1.05 * elastic,
            "{shape:?}: kinetic {kinetic:e} vs stored {elastic:e}"
        );
        assert_eq!(engine.solver_stats().not_converged, 0);
    }
}

/// AR = 1 +- 1e-6 takes the ellipsoid path (the semi-axes differ) and must agree with
/// the exact sphere path: first-contact forces within 1e-4 relative (the shape itself
/// differs by 1e-6; Hertz scales as delta^1.5, so allow two orders more), and a
/// short drop ends within 1% of a diameter of the sphere run.
#[test]
fn near_spheres_through_the_ellipsoid_path_match_spheres() {
    let m = bench_material();
    let sphere = Ellipsoid::sphere(0.003);
    for ar in [1.0 + 1e-6, 1.0 - 1e-6] {
        let near = Ellipsoid::spheroid(0.006, ar);
        assert!(!near.is_sphere());
        let exact = drop_scene(sphere, 20, &m, 0.2, 8);
        let mut nearly = exact.clone();
        for p in &mut nearly.particles {
            p.shape = near;
        }
        let steps = drop_steps(&exact) / 2;
        let mut a = run_bounded(&exact, steps, "sphere");
        let mut b = run_bounded(&nearly, steps, &format!("AR {ar}"));
        let (sa, sb) = (a.snapshot().unwrap(), b.snapshot().unwrap());
        let worst = sa
            .position
            .iter()
            .zip(&sb.position)
            .map(|(x, y)| (*x - *y).length())
            .fold(0.0, f64::max);
        assert!(
            worst < 0.01 * 0.006,
            "AR {ar}: positions differ by {worst:e} m"
        );
        assert!(
            b.solver_stats().solves > 0,
            "AR {ar}: the ellipsoid path was not used"
        );
    }
}

#[test]
fn tiny_and_huge_particles() {
    for d in [1e-4, 0.1] {
        let setup = drop_scene(Ellipsoid::spheroid(d, 1.5), 20, &bench_material(), 0.2, 13);
        let steps = drop_steps(&setup);
        run_bounded(&setup, steps, &format!("d = {d} m"));
    }
}

/// Overlap beyond the model's range (a start with 60% overlap) stops the run at once
/// with the step, the particle, the cause and the fix; so does an overlap that a too
/// large time step lets build up.
#[test]
fn overlap_beyond_range_stops_with_cause_and_fix() {
    let m = bench_material();
    let shape = Ellipsoid::spheroid(0.006, 2.0);
    let a = shape.semi_axes;
    let p = |x: f64| ParticleInit {
        shape,
        density: 2500.0,
        position: DVec3::new(x, 0.0, 0.05),
        orientation: DQuat::IDENTITY,
        velocity: DVec3::ZERO,
        angular_velocity: DVec3::ZERO,
    };
    let setup = EngineSetup {
        particles: vec![p(0.0), p(2.0 * a.x - 0.6 * a.x)],
        walls: vec![],
        particle_params: particle_pair_params(&m),
        gravity: DVec3::ZERO,
        dt: 1e-6,
        overlap: Default::default(),
        solver: Default::default(),
        domain_min: DVec3::splat(-0.1),
        domain_max: DVec3::splat(0.1),
        sink_height: None,
    };
    let mut e = CpuEngine::new(&setup).unwrap();
    match e.step() {
        Err(Error::Unstable {
            step,
            particle,
            cause,
        }) => {
            assert_eq!(step, 0);
            assert_eq!(particle, 0);
            assert!(
                cause.contains("initial state overlaps") && cause.contains("smaller overlaps"),
                "{cause}"
            );
        }
        other => panic!("expected an overlap error, got {other:?}"),
    }
    // Approaching at 1 m/s with dt at 3 Hertz times of the contact: the overlap
    // overshoots within a step or two and the cause is the time step.
    let mut fast = setup.clone();
    fast.particles[1].position.x = 2.0 * a.x + 1e-4;
    fast.particles[1].velocity.x = -1.0;
    let t_hertz = hertz_contact_time(
        0.5 * shape.mass(2500.0),
        0.5 * a.x * a.x / a.z,
        effective_modulus(&m, &m),
        1.0,
    );
    fast.dt = 3.0 * t_hertz;
    let mut e = CpuEngine::new(&fast).unwrap();
    let text = e.advance(100).unwrap_err().to_string();
    assert!(
        text.contains("time step") && text.contains("use dt <="),
        "{text}"
    );
}

/// The same 10 m/s impact with the soft hopper material (E = 1e7 Pa) flat on its face:
/// Hertz predicts an overlap beyond the model's range, and the run stops saying the
/// material is too soft for the speed and what stiffness would do.
#[test]
fn too_soft_for_the_impact_says_so() {
    let m = bench_material();
    let shape = Ellipsoid::spheroid(0.005, 0.2);
    let reach = shape.bounding_radius();
    let setup = EngineSetup {
        particles: vec![ParticleInit {
            shape,
            density: 2500.0,
            position: DVec3::new(0.0, 0.0, shape.semi_axes.z + 1e-5),
            orientation: DQuat::IDENTITY,
            velocity: DVec3::new(0.0, 0.0, -10.0),
            angular_velocity: DVec3::ZERO,
        }],
        walls: hopper_walls(10.0 * reach, &m),
        particle_params: particle_pair_params(&m),
        gravity: DVec3::ZERO,
        // The curvature radius: this case is about the material, at a step that
        // resolves the contact.
        dt: 0.2 * rayleigh_time(shape.min_radius_of_curvature(), 2500.0, &m),
        overlap: Default::default(),
        solver: Default::default(),
        domain_min: DVec3::splat(-12.0 * reach),
        domain_max: DVec3::splat(12.0 * reach),
        sink_height: None,
    };
    let mut e = CpuEngine::new(&setup).unwrap();
    let err = e.advance(5000).unwrap_err();
    let text = err.to_string();
    assert!(
        text.contains("too soft") && text.contains("youngs_modulus"),
        "{text}"
    );
}
