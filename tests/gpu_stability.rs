//! Overlap-range errors of the GPU engine against the CPU reference (tests/stability.rs has the
//! CPU's own checks): the same scene stops both engines at the same step (1-based, 0 for the
//! initial state), on the same particle, with the same cause in the same words. Only the numbers
//! in the message may differ (f32 against f64 trajectories), so messages are compared with every
//! number masked; a different branch (initial state / time step / too soft) or a changed wording
//! fails.

mod common;
mod gpu_support;

use ellipdem::bench::bench_material;
use ellipdem::contact::material::{
    effective_modulus, hertz_contact_time, particle_pair_params, rayleigh_time, wall_pair_params,
};
use ellipdem::contact::walls::{Cylinder, Plate};
use ellipdem::cpu::CpuEngine;
use ellipdem::engine::{Engine, EngineSetup, ParticleInit, Wall, WallSpec};
use ellipdem::error::Error;
use ellipdem::gpu::{GpuEngine, GpuOptions};
use ellipdem::shape::Ellipsoid;
use glam::{DQuat, DVec3};

/// The message with every number (sign, digits, decimal point, exponent) replaced by `#`.
fn masked(text: &str) -> String {
    let c: Vec<char> = text.chars().collect();
    let digit = |k: usize| c.get(k).is_some_and(|d| d.is_ascii_digit());
    let mut out = String::new();
    let mut k = 0;
    while k < c.len() {
        if digit(k) || (c[k] == '-' && digit(k + 1)) {
            k += 1;
            loop {
                if digit(k) || (c.get(k) == Some(&'.') && digit(k + 1)) {
                    k += 1;
                } else if c.get(k) == Some(&'e')
                    && (digit(k + 1) || (matches!(c.get(k + 1), Some('-' | '+')) && digit(k + 2)))
                {
                    k += 2;
                } else {
                    break;
                }
            }
            out.push('#');
        } else {
            out.push(c[k]);
            k += 1;
        }
    }
    out
}

/// Runs `steps` on both engines; both must stop with the same overlap error. Returns the GPU's
/// cause.
fn same_error(setup: &EngineSetup, steps: u64, expected_step: Option<u64>) -> String {
    let Some(ctx) = gpu_support::context() else {
        return String::new();
    };
    let mut cpu = CpuEngine::new(setup).unwrap();
    let mut gpu = GpuEngine::new(setup, ctx, GpuOptions::default()).unwrap();
    let c = cpu.advance(steps).unwrap_err();
    let g = gpu.advance(steps).unwrap_err();
    eprintln!("cpu: {c}\ngpu: {g}");
    match (c, g) {
        (
            Error::Unstable {
                step: cs,
                particle: cp,
                cause: cc,
            },
            Error::Unstable {
                step: gs,
                particle: gp,
                cause: gc,
            },
        ) => {
            assert_eq!(gs, cs, "failing step");
            if let Some(s) = expected_step {
                assert_eq!(gs, s, "failing step");
            }
            assert_eq!(gp, cp, "failing particle");
            assert_eq!(masked(&gc), masked(&cc), "cause, numbers masked");
            gc
        }
        (c, g) => panic!("expected two Unstable errors, got {c} and {g}"),
    }
}

fn spheroid_at(shape: Ellipsoid, position: DVec3, velocity: DVec3) -> ParticleInit {
    ParticleInit {
        shape,
        density: 2500.0,
        position,
        orientation: DQuat::IDENTITY,
        velocity,
        angular_velocity: DVec3::ZERO,
    }
}

/// Two prolate spheroids side by side (tests/stability.rs overlap_beyond_range_...).
fn pair_setup(gap: f64, speed: f64, dt: f64) -> EngineSetup {
    let m = bench_material();
    let shape = Ellipsoid::spheroid(0.006, 2.0);
    let a = shape.semi_axes;
    EngineSetup {
        particles: vec![
            spheroid_at(shape, DVec3::new(0.0, 0.0, 0.05), DVec3::ZERO),
            spheroid_at(
                shape,
                DVec3::new(2.0 * a.x + gap, 0.0, 0.05),
                DVec3::new(-speed, 0.0, 0.0),
            ),
        ],
        walls: vec![],
        particle_params: particle_pair_params(&m),
        gravity: DVec3::ZERO,
        dt,
        overlap: Default::default(),
        solver: Default::default(),
        domain_min: DVec3::splat(-0.1),
        domain_max: DVec3::splat(0.1),
        sink_height: None,
    }
}

/// A start with 60% overlap: step 0, particle 0, "the initial state overlaps particle 1".
#[test]
fn initial_overlap_is_reported_like_the_cpu() {
    let a = Ellipsoid::spheroid(0.006, 2.0).semi_axes;
    let cause = same_error(&pair_setup(-0.6 * a.x, 0.0, 1e-6), 1, Some(0));
    assert!(
        cause.is_empty() || cause.contains("initial state overlaps particle 1"),
        "{cause}"
    );
}

/// 1 m/s head-on with dt at three Hertz contact times: the time step is the cause, with the dt
/// to use.
#[test]
fn unresolved_contact_names_the_time_step_like_the_cpu() {
    let m = bench_material();
    let shape = Ellipsoid::spheroid(0.006, 2.0);
    let a = shape.semi_axes;
    let t_hertz = hertz_contact_time(
        0.5 * shape.mass(2500.0),
        0.5 * a.x * a.x / a.z,
        effective_modulus(&m, &m),
        1.0,
    );
    let cause = same_error(&pair_setup(1e-4, 1.0, 3.0 * t_hertz), 100, None);
    assert!(
        cause.is_empty() || (cause.contains("with particle 1") && cause.contains("use dt <=")),
        "{cause}"
    );
}

/// A 10 m/s flat impact of an AR 0.2 lentil on the plate with the soft hopper material: Hertz
/// itself overshoots the range, so the material is the cause, with the stiffness needed.
#[test]
fn too_soft_material_is_reported_like_the_cpu() {
    let m = bench_material();
    let shape = Ellipsoid::spheroid(0.005, 0.2);
    let reach = shape.bounding_radius();
    let walls = vec![
        WallSpec {
            wall: Wall::Cylinder(Cylinder {
                axis_point: DVec3::ZERO,
                axis: DVec3::Z,
                radius: 10.0 * reach,
            }),
            params: wall_pair_params(&m, &m),
        },
        WallSpec {
            wall: Wall::Plate(Plate {
                center: DVec3::ZERO,
                normal: DVec3::Z,
                orifice_radius: 0.0,
            }),
            params: wall_pair_params(&m, &m),
        },
    ];
    let setup = EngineSetup {
        particles: vec![spheroid_at(
            shape,
            DVec3::new(0.0, 0.0, shape.semi_axes.z + 1e-5),
            DVec3::new(0.0, 0.0, -10.0),
        )],
        walls,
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
    let cause = same_error(&setup, 5000, None);
    assert!(
        cause.is_empty() || (cause.contains("with a wall") && cause.contains("too soft")),
        "{cause}"
    );
}

#[test]
fn masking_keeps_words_and_hides_numbers() {
    assert_eq!(
        masked("overlap 1.234e-5 m with particle 12 exceeds 50% (dt = 3.0e-6 s)"),
        "overlap # m with particle # exceeds #% (dt = # s)"
    );
}

/// Forces are primed by the first step, not at construction (engine::Engine): a particle
/// removed before it never interacts, wherever it started. Here it starts 60% into particle 0,
/// which would stop the run at step 0 if it were evaluated; instead particle 0 falls freely, as
/// on the CPU, and feels no contact force (exactly zero: nothing was ever added).
#[test]
fn particles_removed_before_the_first_step_never_interact() {
    let Some(ctx) = gpu_support::context() else {
        return;
    };
    let a = Ellipsoid::spheroid(0.006, 2.0).semi_axes;
    let mut setup = pair_setup(-0.6 * a.x, 0.0, 1e-5);
    setup.gravity = DVec3::new(0.0, 0.0, -9.81);
    let mut cpu = CpuEngine::new(&setup).unwrap();
    let mut gpu = GpuEngine::new(&setup, ctx, GpuOptions::default()).unwrap();
    cpu.remove(1).unwrap();
    gpu.remove(1).unwrap();
    cpu.advance(10).unwrap();
    gpu.advance(10).unwrap();
    let (force, _) = gpu.contact_forces().unwrap();
    assert_eq!(force[0], DVec3::ZERO);
    assert_eq!(cpu.contact_force_on(0), DVec3::ZERO);
    let (c, g) = (cpu.snapshot().unwrap(), gpu.snapshot().unwrap());
    // Free fall for 10 steps: z = z0 - g t^2 / 2 to f32 rounding of the velocity (1e-7 relative)
    // on the drop of 5e-8 m.
    let drop = 0.05 - c.position[0].z;
    assert!(
        (drop - 0.5 * 9.81 * 1e-8).abs() < 1e-12,
        "cpu drop {drop:e}"
    );
    assert!((g.position[0] - c.position[0]).length() < 1e-14, "{g:?}");
    assert!(!g.active[1] && !c.active[1]);
}

/// A particle whose f32 velocity is infinite (1e300 m/s in the f64 setup) leaves a
/// non-finite position after the first drift. The hash gives it no cell (a NaN must not
/// pick a cell index: shaders/hash.wgsl), so nothing writes out of bounds, and the run stops
/// at step 1 naming that particle and the cause.
#[test]
fn a_non_finite_position_is_reported_and_never_hashed() {
    let Some(ctx) = gpu_support::context() else {
        return;
    };
    let mut setup = pair_setup(0.02, 0.0, 1e-6);
    setup.particles[1].velocity = DVec3::new(0.0, 0.0, -1e300);
    let mut gpu = GpuEngine::new(&setup, ctx, GpuOptions::default()).unwrap();
    let err = gpu.advance(10).unwrap_err();
    eprintln!("{err}");
    match &err {
        Error::Unstable {
            step,
            particle,
            cause,
        } => {
            assert_eq!((*step, *particle), (1, 1), "{err}");
            assert!(cause.contains("no longer finite"), "{err}");
        }
        other => panic!("expected Unstable, got {other}"),
    }
}

/// 26 spheroids (AR 1 and 2) thrown outwards from a 3 x 3 x 3 lattice at 2-4.5 m/s without
/// gravity or walls leave the grid's box (the domain rounded up to whole cells): each is
/// parked and reported once by `take_escaped`, at the step a free flight predicts (`x0 + n dt
/// v` first outside `GridSpec::is_outside`, within one step for the f64 sum's rounding), none
/// as discharged, and the one at rest in the middle stays in play. The GPU engine reports the
/// same particles at the same steps (its f32 flight differs from the f64 one by far less than
/// a step's travel), so that none of them ever piles into a boundary cell of the hash.
#[test]
fn particles_that_leave_the_grid_are_parked_and_reported_like_the_cpu() {
    let mut particles = Vec::new();
    for k in 0..27 {
        let cell = DVec3::new((k % 3) as f64, ((k / 3) % 3) as f64, (k / 9) as f64) - 1.0;
        let shape = Ellipsoid::spheroid(0.004, if k % 2 == 0 { 1.0 } else { 2.0 });
        let direction = cell.normalize_or_zero();
        particles.push(spheroid_at(
            shape,
            cell * 0.012,
            direction * (2.0 + 0.1 * k as f64),
        ));
    }
    let material = ellipdem::bench::bench_material();
    let setup = gpu_support::setup(particles, &material, vec![], DVec3::ZERO, 1e-5);
    let steps = 1500;
    let mut cpu = CpuEngine::new(&setup).unwrap();
    cpu.advance(steps).unwrap();
    let escaped = cpu.take_escaped().unwrap();
    assert!(cpu.take_discharged().unwrap().is_empty());
    assert_eq!(escaped.len(), 26, "{escaped:?}");
    let grid = *cpu.grid();
    for e in &escaped {
        let p = &setup.particles[e.particle as usize];
        let predicted = (1..=steps)
            .find(|&n| grid.is_outside(p.position + n as f64 * setup.dt * p.velocity))
            .unwrap();
        assert!(
            e.step.abs_diff(predicted) <= 1,
            "particle {} escaped at step {}, a free flight predicts {predicted}",
            e.particle,
            e.step
        );
    }
    let snapshot = cpu.snapshot().unwrap();
    let active: Vec<usize> = (0..27).filter(|&i| snapshot.active[i]).collect();
    assert_eq!(active, vec![13], "only the particle at rest stays in play");
    assert!(cpu.take_escaped().unwrap().is_empty(), "reported once");

    let Some(ctx) = gpu_support::context() else {
        return;
    };
    let mut gpu = GpuEngine::new(&setup, ctx, GpuOptions::default()).unwrap();
    gpu.advance(steps).unwrap();
    assert_eq!(gpu.take_escaped().unwrap(), escaped);
    assert!(gpu.take_discharged().unwrap().is_empty());
    assert_eq!(gpu.snapshot().unwrap().active, snapshot.active);
}
