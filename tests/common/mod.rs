//! Shared fixtures for the integration tests.
#![allow(dead_code)]

use ellipdem::contact::geometry::SolverSettings;
use ellipdem::contact::law::PairParams;
use ellipdem::contact::material::{particle_pair_params, wall_pair_params, Material};
use ellipdem::contact::walls::Plane;
use ellipdem::contact::OverlapDefinition;
use ellipdem::cpu::CpuEngine;
use ellipdem::engine::{EngineSetup, ParticleInit, Wall, WallSpec};
use ellipdem::shape::Ellipsoid;
use glam::{DQuat, DVec3};

pub fn material(youngs_modulus: f64, poisson_ratio: f64) -> Material {
    Material {
        youngs_modulus,
        poisson_ratio,
        sliding_friction: 0.0,
        rolling_friction: 0.0,
        normal_damping: 0.0,
        tangential_damping: 0.0,
    }
}

pub fn sphere_at(radius: f64, density: f64, position: DVec3, velocity: DVec3) -> ParticleInit {
    ParticleInit {
        shape: Ellipsoid::sphere(radius),
        density,
        position,
        orientation: DQuat::IDENTITY,
        velocity,
        angular_velocity: DVec3::ZERO,
    }
}

/// Engine with the given particles, optional walls, gravity and dt, in a box four bounding
/// radii beyond the particles.
pub fn engine(
    particles: Vec<ParticleInit>,
    particle_params: PairParams,
    walls: Vec<WallSpec>,
    gravity: DVec3,
    dt: f64,
) -> CpuEngine {
    engine_in_box(particles, particle_params, walls, gravity, dt, 0.0)
}

/// `engine` in a box `margin` (m) wider on every side: a particle whose centre leaves the
/// box is parked as escaped, so a test whose particles travel far gives them room.
pub fn engine_in_box(
    particles: Vec<ParticleInit>,
    particle_params: PairParams,
    walls: Vec<WallSpec>,
    gravity: DVec3,
    dt: f64,
    margin: f64,
) -> CpuEngine {
    let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
    for p in &particles {
        lo = lo.min(p.position - p.shape.bounding_radius() * 4.0 - margin);
        hi = hi.max(p.position + p.shape.bounding_radius() * 4.0 + margin);
    }
    CpuEngine::new(&EngineSetup {
        particles,
        walls,
        particle_params,
        gravity,
        dt,
        overlap: OverlapDefinition::Projected,
        solver: SolverSettings::REFERENCE,
        domain_min: lo,
        domain_max: hi,
        sink_height: None,
    })
    .expect("engine builds")
}

/// A floor plane z = 0 with the given materials.
pub fn floor(particle: &Material, wall: &Material) -> WallSpec {
    WallSpec {
        wall: Wall::Plane(Plane {
            point: DVec3::ZERO,
            normal: DVec3::Z,
        }),
        params: wall_pair_params(particle, wall),
    }
}

pub fn pair_params(m: &Material) -> PairParams {
    particle_pair_params(m)
}

/// Deterministic uniform numbers in [0, 1) (SplitMix64), so tests need no seed crate.
pub struct Rng(pub u64);

impl Rng {
    pub fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E3779B97F4A7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58476D1CE4E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D049BB133111EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
    pub fn unit_vector(&mut self) -> DVec3 {
        loop {
            let v = DVec3::new(
                self.range(-1.0, 1.0),
                self.range(-1.0, 1.0),
                self.range(-1.0, 1.0),
            );
            let l = v.length();
            if l > 1e-3 && l <= 1.0 {
                return v / l;
            }
        }
    }
    /// Uniform random rotation (Shoemake 1992).
    pub fn rotation(&mut self) -> DQuat {
        let (u1, u2, u3) = (self.next(), self.next(), self.next());
        let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
        let tau = std::f64::consts::TAU;
        DQuat::from_xyzw(
            a * (tau * u2).sin(),
            a * (tau * u2).cos(),
            b * (tau * u3).sin(),
            b * (tau * u3).cos(),
        )
        .normalize()
    }
}
