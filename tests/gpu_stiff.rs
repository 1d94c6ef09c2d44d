//! f32 precision on stiff materials. E = 1e11 Pa, 2 mm particles, resting in a
//! 0.3 m hopper: the GPU's overlaps and normal forces of resting contacts against the f64 reference.
//!
//! The scene is a free-standing column 0.3 m tall at x = 0.14 m (next to the side wall of a
//! 0.3 m hopper, where plain f32 coordinates would carry 1.5e-8 m of rounding), resting on the
//! plate, started at its analytic Hertz equilibrium: the contact under k particles carries k m g,
//! so its overlap is (3 k m g / (4 E* sqrt(R*)))^(2/3), from 1.5e-9 m at the top to 4e-8 m at the
//! bottom. Both engines run 1000 steps (damped); then every contact's overlap and normal force are
//! compared. Precision budget of the GPU (shaders/common/anchor.wgsl):
//! - spheres: anchored lengths and split radii, overlap to about 1e-13 m: every contact, top to
//!   bottom, within 1% (measured about 1e-4);
//! - oblate spheroids (deepest-point solver in f32): the two poles are solved to the rounding of
//!   F = x^T Q x - 1, about 1 eps each, and the overlap is formed without rounding at the
//!   particle's size (geometry_ellipsoid.wgsl), so its error is at most 2 eps x size (3e-10 m
//!   here; measured about 0.3 eps): 1% wherever the overlap exceeds 1e-8 m, the lower 5/6 of the
//!   column; above, the error is bounded by 2 eps x size / overlap.

mod common;
mod gpu_support;

use common::material;
use ellipdem::contact::material::{
    damping_for_restitution, rayleigh_time, wall_pair_params, Material, RayleighRadius,
};
use ellipdem::contact::walls::{Cylinder, Plate};
use ellipdem::cpu::CpuEngine;
use ellipdem::engine::{Engine, EngineSetup, PairLoad, ParticleInit, Wall, WallLoad, WallSpec};
use ellipdem::gpu::{GpuEngine, GpuOptions};
use ellipdem::shape::Ellipsoid;
use glam::{DQuat, DVec3};

const EPS: f64 = f32::EPSILON as f64;
const COLUMN: usize = 151;

fn stiff_material() -> Material {
    let mut m = material(1e11, 0.3);
    m.normal_damping = damping_for_restitution(0.5).unwrap();
    m
}

/// The column of `COLUMN` copies of `shape` (symmetry axis vertical), at its Hertz equilibrium.
fn column(shape: Ellipsoid) -> (EngineSetup, Vec<f64>) {
    let m = stiff_material();
    let e_star = ellipdem::contact::material::effective_modulus(&m, &m);
    let mass = shape.mass(2500.0);
    let (a, c) = (shape.semi_axes.x, shape.semi_axes.z);
    // Pole curvature of a spheroid on its symmetry axis: c / a^2 in both directions; R* of two
    // poles 1/(2 kappa), of a pole on a flat wall 1/kappa.
    let kappa = c / (a * a);
    let hertz =
        |load: f64, r_star: f64| (3.0 * load / (4.0 * e_star * r_star.sqrt())).powf(2.0 / 3.0);
    let g = 9.81;
    let mut overlaps = Vec::new();
    // Wall contact under COLUMN particles, then pair contacts under COLUMN - 1, ..., 1.
    overlaps.push(hertz(COLUMN as f64 * mass * g, 1.0 / kappa));
    let mut z = c - overlaps[0];
    let mut particles = Vec::new();
    for k in 0..COLUMN {
        particles.push(ParticleInit {
            shape,
            density: 2500.0,
            position: DVec3::new(0.14, 0.0, z),
            orientation: DQuat::IDENTITY,
            velocity: DVec3::ZERO,
            angular_velocity: DVec3::ZERO,
        });
        if k + 1 < COLUMN {
            let delta = hertz((COLUMN - 1 - k) as f64 * mass * g, 0.5 / kappa);
            overlaps.push(delta);
            z += 2.0 * c - delta;
        }
    }
    let wall_params = wall_pair_params(&m, &m);
    let walls = vec![
        WallSpec {
            wall: Wall::Cylinder(Cylinder {
                axis_point: DVec3::ZERO,
                axis: DVec3::Z,
                radius: 0.15,
            }),
            params: wall_params,
        },
        WallSpec {
            wall: Wall::Plate(Plate {
                center: DVec3::ZERO,
                normal: DVec3::Z,
                orifice_radius: 0.05,
            }),
            params: wall_params,
        },
    ];
    let dt = 0.2 * rayleigh_time(RayleighRadius::default().of(&shape), 2500.0, &m);
    let setup = EngineSetup {
        particles,
        walls,
        particle_params: ellipdem::contact::material::particle_pair_params(&m),
        gravity: DVec3::new(0.0, 0.0, -g),
        dt,
        overlap: Default::default(),
        solver: Default::default(),
        domain_min: DVec3::new(-0.15, -0.15, -0.01),
        domain_max: DVec3::new(0.15, 0.15, z + 0.01),
        sink_height: None,
    };
    (setup, overlaps)
}

/// (overlap, normal force) of every contact, bottom (wall) first, then pairs upwards.
fn contacts(walls: &[WallLoad], pairs: &[PairLoad]) -> Vec<(f64, f64)> {
    assert_eq!(walls.len(), 1, "the column stands on the plate only");
    let mut out = vec![(f64::NAN, -walls[0].force.z)];
    let mut pairs: Vec<&PairLoad> = pairs.iter().collect();
    pairs.sort_by_key(|p| p.i);
    out.extend(pairs.iter().map(|p| (p.overlap, -p.force_on_i.z)));
    out
}

/// Runs both engines and returns the per-contact relative errors of overlap and force (GPU vs
/// CPU), with the CPU's overlaps.
fn compare(shape: Ellipsoid) -> Vec<(f64, f64, f64)> {
    let Some(ctx) = gpu_support::context() else {
        return Vec::new();
    };
    let (setup, analytic) = column(shape);
    let mut cpu = CpuEngine::new(&setup).unwrap();
    let mut gpu = GpuEngine::new(&setup, ctx, GpuOptions::default()).unwrap();
    cpu.advance(1000).unwrap();
    gpu.advance(1000).unwrap();
    let c = contacts(&cpu.wall_loads().unwrap(), &cpu.pair_loads().unwrap());
    let g = contacts(&gpu.wall_loads().unwrap(), &gpu.pair_loads().unwrap());
    assert_eq!(c.len(), COLUMN);
    assert_eq!(g.len(), COLUMN);
    let mass = shape.mass(2500.0);
    let mut out = Vec::new();
    for k in 0..COLUMN {
        // The CPU stays at the analytic equilibrium (1e-6: the load is k m g to f64 rounding,
        // up to the damped residue of the start).
        let load = (COLUMN - k) as f64 * mass * 9.81;
        assert!(
            (c[k].1 / load - 1.0).abs() < 1e-3,
            "cpu contact {k}: force {} vs weight {load}",
            c[k].1
        );
        if k > 0 {
            assert!(
                (c[k].0 / analytic[k] - 1.0).abs() < 1e-3,
                "cpu contact {k}: overlap {} vs {}",
                c[k].0,
                analytic[k]
            );
            out.push((
                (g[k].0 / c[k].0 - 1.0).abs(),
                (g[k].1 / c[k].1 - 1.0).abs(),
                c[k].0,
            ));
        } else {
            out.push((f64::NAN, (g[k].1 / c[k].1 - 1.0).abs(), analytic[0]));
        }
    }
    out
}

#[test]
fn stiff_sphere_column_resting_contacts_within_one_percent() {
    let shape = Ellipsoid::sphere(0.001);
    let errors = compare(shape);
    if errors.is_empty() {
        return;
    }
    let (mut worst_overlap, mut worst_force) = (0.0f64, 0.0f64);
    for (k, &(e_overlap, e_force, overlap)) in errors.iter().enumerate() {
        assert!(
            e_force < 0.01,
            "contact {k} (overlap {overlap:.2e} m): force off by {:.3}%",
            100.0 * e_force
        );
        if k > 0 {
            assert!(
                e_overlap < 0.01,
                "contact {k} (overlap {overlap:.2e} m): overlap off by {:.3}%",
                100.0 * e_overlap
            );
            worst_overlap = worst_overlap.max(e_overlap);
        }
        worst_force = worst_force.max(e_force);
    }
    eprintln!(
        "sphere column: overlaps {:.2e} to {:.2e} m, worst GPU error: overlap {:.3e}, force {:.3e}",
        errors[COLUMN - 1].2,
        errors[1].2,
        worst_overlap,
        worst_force
    );
}

#[test]
fn stiff_spheroid_column_resting_contacts() {
    let shape = Ellipsoid::spheroid(0.002, 0.5);
    let errors = compare(shape);
    if errors.is_empty() {
        return;
    }
    let size = shape.bounding_radius();
    let (mut worst_bottom, mut worst_floor) = (0.0f64, 0.0f64);
    let mut bottom = 0;
    for (k, &(e_overlap, e_force, overlap)) in errors.iter().enumerate() {
        if k == 0 {
            assert!(
                e_force < 0.01,
                "wall contact: force off by {:.3}%",
                100.0 * e_force
            );
            continue;
        }
        // Everywhere: within the f32 floor of pole-to-pole overlaps, 2 eps x size (force: 1.5x).
        let floor = 2.0 * EPS * size / overlap;
        assert!(
            e_overlap < floor,
            "contact {k} (overlap {overlap:.2e} m): overlap off by {e_overlap:.3e} > {floor:.3e}"
        );
        assert!(
            e_force < 1.5 * floor,
            "contact {k} (overlap {overlap:.2e} m): force off by {e_force:.3e}"
        );
        worst_floor = worst_floor.max(e_overlap / floor);
        if overlap > 1e-8 {
            bottom += 1;
            assert!(
                e_overlap < 0.01 && e_force < 0.01,
                "contact {k} (overlap {overlap:.2e} m): {e_overlap:.3e} / {e_force:.3e}"
            );
            worst_bottom = worst_bottom.max(e_overlap).max(e_force);
        }
    }
    assert!(bottom > 40, "{bottom} contacts above 1e-8 m");
    eprintln!(
        "spheroid column (AR 0.5): {bottom} contacts above 1e-8 m within {:.3e}; all within {:.2} of the 2 eps size floor",
        worst_bottom, worst_floor
    );
}
