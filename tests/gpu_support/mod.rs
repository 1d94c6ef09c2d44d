//! Shared fixtures of the GPU tests: the device (one per test process) and the skip rule.
#![allow(dead_code)]

use ellipdem::gpu::GpuContext;
use std::sync::Arc;

/// The shared GPU context, or `None` (with a message) when no adapter exists. Under `CI=true`
/// a missing adapter is a failure: CI installs the software adapter (.ci/run), so the GPU
/// tests must run there for real.
pub fn context() -> Option<Arc<GpuContext>> {
    match GpuContext::shared() {
        Ok(c) => {
            eprintln!("GPU tests on {}", c.describe());
            Some(c)
        }
        Err(e) => {
            if std::env::var("CI").is_ok_and(|v| v == "true") {
                panic!("CI=true but no GPU adapter is available: {e}");
            }
            eprintln!("skipping GPU test, no adapter: {e}");
            None
        }
    }
}

use ellipdem::shape::{Ellipsoid, Pose};
use glam::DVec3;

/// Deterministic uniform numbers (the generator of tests/common, re-seeded per test).
pub use crate::common::Rng;

/// A spheroid with AR log-uniform in [0.2, 5] (as tests/ellipsoid_contact.rs draws them).
pub fn random_spheroid(rng: &mut Rng) -> Ellipsoid {
    let ar = (rng.range(0.2f64.ln(), 5f64.ln())).exp();
    Ellipsoid::spheroid(rng.range(2e-3, 1.2e-2), ar)
}

/// A triaxial ellipsoid with every axis ratio between 0.2 and 5.
pub fn random_ellipsoid(rng: &mut Rng) -> Ellipsoid {
    let a = rng.range(1e-3, 6e-3);
    let r1 = (rng.range(0.2f64.ln(), 5f64.ln())).exp();
    let r2 = (rng.range(0.2f64.ln(), 5f64.ln())).exp();
    let max = 1f64.max(r1).max(r2);
    let min = 1f64.min(r1).min(r2);
    if max / min > 5.0 {
        return Ellipsoid::new(DVec3::new(a, a * r1.sqrt(), a / r2.sqrt().max(1.0)));
    }
    Ellipsoid::new(DVec3::new(a, a * r1, a * r2))
}

/// Two bodies touching at a random surface point of `i` with common normal `n`, pushed
/// together by `push` along `n`, somewhere in a 0.3 m hopper-sized box.
pub fn tangent_pair(rng: &mut Rng, si: &Ellipsoid, sj: &Ellipsoid, push: f64) -> (Pose, Pose) {
    let pi = Pose::new(
        DVec3::new(
            rng.range(-0.15, 0.15),
            rng.range(-0.15, 0.15),
            rng.range(0.0, 0.3),
        ),
        rng.rotation(),
    );
    let n = rng.unit_vector();
    let touch_i = si.support_point(&pi, n);
    let qj = rng.rotation();
    let offset_j = sj.support_point(&Pose::new(DVec3::ZERO, qj), -n);
    (pi, Pose::new(touch_i - offset_j - n * push, qj))
}

use ellipdem::contact::geometry::SolverSettings;
use ellipdem::contact::material::{damping_for_restitution, rayleigh_time, Material};
use ellipdem::contact::OverlapDefinition;
use ellipdem::engine::{EngineSetup, ParticleInit, WallSpec};

/// Setup around `particles` with a domain four bounding radii beyond them (as tests/common).
pub fn setup(
    particles: Vec<ParticleInit>,
    material: &Material,
    walls: Vec<WallSpec>,
    gravity: DVec3,
    dt: f64,
) -> EngineSetup {
    let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
    for p in &particles {
        lo = lo.min(p.position - p.shape.bounding_radius() * 4.0);
        hi = hi.max(p.position + p.shape.bounding_radius() * 4.0);
    }
    EngineSetup {
        particles,
        walls,
        particle_params: crate::common::pair_params(material),
        gravity,
        dt,
        overlap: OverlapDefinition::Projected,
        solver: SolverSettings::REFERENCE,
        domain_min: lo,
        domain_max: hi,
        sink_height: None,
    }
}

/// A frictional, damped, rolling-resistant material of modulus `young` (Pa).
pub fn rough_material(young: f64) -> Material {
    let mut m = crate::common::material(young, 0.3);
    m.sliding_friction = 0.5;
    m.rolling_friction = 5e-5;
    m.normal_damping = damping_for_restitution(0.6).unwrap();
    m.tangential_damping = 0.2;
    m
}

/// Spheroids (AR 0.6 to 1.6, 4 mm) on a lattice whose bounding spheres just overlap, converging
/// on the centre so that the packing compresses into many simultaneous contacts (the scene of
/// tests/cpu_engine.rs), `nx ny nz` particles; dt = `dt_fraction` of the Rayleigh time.
pub fn dense_packing(
    seed: u64,
    dims: [usize; 3],
    dt_fraction: f64,
    young: f64,
) -> (EngineSetup, Material) {
    let mut rng = Rng(seed);
    let m = rough_material(young);
    let d = 0.004;
    let rb = Ellipsoid::spheroid(d, 1.6).bounding_radius();
    let spacing = 2.0 * rb - 0.05 * Ellipsoid::spheroid(d, 0.6).semi_axes.z;
    let centre = DVec3::new(
        dims[0] as f64 - 1.0,
        dims[1] as f64 - 1.0,
        dims[2] as f64 - 1.0,
    ) * 0.5
        * spacing;
    let mut particles = Vec::new();
    let mut min_curv = f64::MAX;
    for ix in 0..dims[0] {
        for iy in 0..dims[1] {
            for iz in 0..dims[2] {
                let shape = Ellipsoid::spheroid(d, rng.range(0.6, 1.6));
                min_curv = min_curv.min(shape.min_radius_of_curvature());
                let position = DVec3::new(ix as f64, iy as f64, iz as f64) * spacing
                    + DVec3::new(0.1, -0.05, 0.2);
                particles.push(ParticleInit {
                    shape,
                    density: 2500.0,
                    position,
                    orientation: rng.rotation(),
                    velocity: (centre + DVec3::new(0.1, -0.05, 0.2) - position) * 200.0
                        + rng.unit_vector() * 0.2,
                    angular_velocity: rng.unit_vector() * 20.0,
                });
            }
        }
    }
    let dt = dt_fraction * rayleigh_time(min_curv, 2500.0, &m);
    (setup(particles, &m, vec![], DVec3::ZERO, dt), m)
}

use ellipdem::contact::walls::{Cylinder, Plate};
use ellipdem::engine::Wall;

/// A small ellipsoid hopper: cylinder of radius `radius` (m) on the z axis, bottom plate at z = 0
/// with a central orifice of radius `orifice` (m), sink 1 cm below, `n` spheroids of 3 mm
/// (AR 0.5 to 2) on a loose lattice above the plate with random orientations and velocities.
pub fn small_hopper(
    seed: u64,
    n: usize,
    radius: f64,
    orifice: f64,
    young: f64,
    speed: f64,
) -> EngineSetup {
    let mut rng = Rng(seed);
    let m = rough_material(young);
    let wall_params = ellipdem::contact::material::wall_pair_params(&m, &m);
    let d = 0.003;
    let spacing = 2.05 * Ellipsoid::spheroid(d, 2.0).bounding_radius();
    let per_row = ((2.0 * radius / spacing) as i64 - 1).max(1);
    let mut particles = Vec::new();
    let mut min_curv = f64::MAX;
    let mut k = 0i64;
    while particles.len() < n {
        let (ix, iy, iz) = (
            k % per_row,
            (k / per_row) % per_row,
            k / (per_row * per_row),
        );
        k += 1;
        let offset = (per_row - 1) as f64 * 0.5;
        let xy = DVec3::new(ix as f64 - offset, iy as f64 - offset, 0.0) * spacing;
        if xy.length() + spacing > radius {
            continue;
        }
        let shape = Ellipsoid::spheroid(d, (rng.range(0.5f64.ln(), 2f64.ln())).exp());
        min_curv = min_curv.min(shape.min_radius_of_curvature());
        particles.push(ParticleInit {
            shape,
            density: 2500.0,
            position: xy + DVec3::Z * (spacing * (iz as f64 + 0.7)),
            orientation: rng.rotation(),
            velocity: rng.unit_vector() * speed,
            angular_velocity: rng.unit_vector() * 50.0,
        });
    }
    let walls = vec![
        WallSpec {
            wall: Wall::Cylinder(Cylinder {
                axis_point: DVec3::ZERO,
                axis: DVec3::Z,
                radius,
            }),
            params: wall_params,
        },
        WallSpec {
            wall: Wall::Plate(Plate {
                center: DVec3::ZERO,
                normal: DVec3::Z,
                orifice_radius: orifice,
            }),
            params: wall_params,
        },
    ];
    let dt = 0.2 * rayleigh_time(min_curv, 2500.0, &m);
    let top = particles.iter().map(|p| p.position.z).fold(0.0, f64::max);
    let mut s = setup(particles, &m, walls, DVec3::new(0.0, 0.0, -9.81), dt);
    s.domain_min = DVec3::new(-radius, -radius, -0.012);
    s.domain_max = DVec3::new(radius, radius, top + 0.01);
    s.sink_height = Some(-0.01);
    s
}
