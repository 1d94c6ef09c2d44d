//! Whole-engine invariants of the CPU reference: action = reaction (total linear
//! and angular momentum conserved in a dense frictional packing with rolling
//! friction and normal-offset torques), bitwise repeatability, clear instability errors.

mod common;

use common::*;
use ellipdem::contact::material::{damping_for_restitution, rayleigh_time, Material};
use ellipdem::cpu::CpuEngine;
use ellipdem::engine::{Engine, ParticleInit};
use ellipdem::error::Error;
use ellipdem::shape::Ellipsoid;
use glam::{DMat3, DVec3};

fn dense_packing(seed: u64, dt_fraction: f64, young: f64) -> (CpuEngine, Material) {
    let mut rng = Rng(seed);
    let mut m: Material = material(young, 0.3);
    m.sliding_friction = 0.5;
    m.rolling_friction = 5e-5;
    m.normal_damping = damping_for_restitution(0.6).unwrap();
    m.tangential_damping = 0.2;
    let d = 0.004;
    let mut particles = Vec::new();
    let mut min_curv = f64::MAX;
    // Spheroids on a lattice whose bounding spheres just overlap, converging on the
    // centre so that the packing compresses into many simultaneous contacts.
    let rb = Ellipsoid::spheroid(d, 1.6).bounding_radius();
    let spacing = 2.0 * rb - 0.05 * Ellipsoid::spheroid(d, 0.6).semi_axes.z;
    let centre = DVec3::new(2.0, 1.5, 1.5) * spacing;
    for ix in 0..5 {
        for iy in 0..4 {
            for iz in 0..4 {
                let shape = Ellipsoid::spheroid(d, rng.range(0.6, 1.6));
                min_curv = min_curv.min(shape.min_radius_of_curvature());
                let position = DVec3::new(ix as f64, iy as f64, iz as f64) * spacing;
                particles.push(ParticleInit {
                    shape,
                    density: 2500.0,
                    position,
                    orientation: rng.rotation(),
                    velocity: (centre - position) * 200.0 + rng.unit_vector() * 0.2,
                    angular_velocity: rng.unit_vector() * 20.0,
                });
            }
        }
    }
    let dt = dt_fraction * rayleigh_time(min_curv, 2500.0, &m);
    (
        engine(particles, pair_params(&m), vec![], DVec3::ZERO, dt),
        m,
    )
}

fn momenta(e: &mut CpuEngine) -> (DVec3, DVec3, f64, f64) {
    let s = e.snapshot().unwrap();
    let (mut p, mut l, mut p_scale, mut l_scale) = (DVec3::ZERO, DVec3::ZERO, 0.0, 0.0);
    for i in 0..s.position.len() {
        let m = e.mass(i);
        p += m * s.velocity[i];
        p_scale += m * s.velocity[i].length();
        let r = DMat3::from_quat(s.orientation[i]);
        let inertia = r * DMat3::from_diagonal(e.inertia(i)) * r.transpose();
        let spin = inertia * s.angular_velocity[i];
        let orbital = m * s.position[i].cross(s.velocity[i]);
        l += orbital + spin;
        l_scale += orbital.length() + spin.length();
    }
    (p, l, p_scale, l_scale)
}

/// Every contact adds +f to i and -f to j with torques from the same contact point,
/// so total momentum and angular momentum change only by rounding (1e-12 relative
/// over 1000 steps of a dense ellipsoid packing with friction, damping and rolling).
#[test]
fn dense_packing_conserves_momentum_and_angular_momentum() {
    let (mut e, _) = dense_packing(1, 0.2, 1e8);
    let (p0, l0, ps, ls) = momenta(&mut e);
    let mut contacts = 0;
    for _ in 0..1000 {
        e.step().unwrap();
        contacts = contacts.max(e.solver_stats().pair_contacts);
    }
    assert!(
        contacts > 20,
        "the packing must be dense: {contacts} contacts"
    );
    let (p1, l1, _, _) = momenta(&mut e);
    assert!(
        (p1 - p0).length() < 1e-12 * ps,
        "linear momentum {p0:?} -> {p1:?}"
    );
    assert!(
        (l1 - l0).length() < 1e-12 * ls,
        "angular momentum {l0:?} -> {l1:?}"
    );
    let stats = e.solver_stats();
    assert_eq!(stats.not_converged, 0);
    assert!(stats.mean_iterations() < 8.0, "{stats:?}");
}

#[test]
fn runs_are_bitwise_repeatable() {
    let run = || {
        let (mut e, _) = dense_packing(9, 0.2, 1e8);
        e.advance(150).unwrap();
        e.snapshot().unwrap()
    };
    assert_eq!(run(), run());
}

/// A time step far above the critical one stops the run with the step, the particle
/// and the cause, instead of producing NaN.
#[test]
fn oversized_time_step_stops_with_a_named_cause() {
    let (mut e, _) = dense_packing(3, 20.0, 1e8);
    let err = e.advance(2000).unwrap_err();
    match &err {
        Error::Unstable { cause, .. } => assert!(cause.contains("time step"), "{err}"),
        other => panic!("expected Unstable, got {other}"),
    }
    let text = err.to_string();
    assert!(text.contains("step") && text.contains("particle"), "{text}");
}
