//! Free rotation on the GPU (docs/ENGINES.md, "GPU rotation"): each exact sub-rotation of the
//! splitting turns the body-frame momentum by a rotation, so its length |pi| = |L| may change
//! only by f32 rounding, never systematically. Real GPUs give sine and cosine to about 1e-6
//! (WGSL promises 2^-11); a rotation built from a (sin, cos) pair off the unit circle by that
//! much rescales the momentum by the same factor at every sub-rotation. The test injects such
//! an error (`GpuOptions::test_trig_error`) and checks |pi| over many steps.

mod common;
mod gpu_support;

use ellipdem::bench::bench_material;
use ellipdem::contact::material::particle_pair_params;
use ellipdem::engine::{Engine, EngineSetup, ParticleInit};
use ellipdem::gpu::{GpuEngine, GpuOptions};
use ellipdem::shape::Ellipsoid;
use glam::{DQuat, DVec3};

/// One prolate AR 2 spheroid alone, spinning near its intermediate axis (the tumbling case,
/// so every sub-rotation turns a momentum pair), no gravity.
fn spinning_spheroid() -> EngineSetup {
    let m = bench_material();
    EngineSetup {
        particles: vec![ParticleInit {
            shape: Ellipsoid::new(DVec3::new(0.004, 0.006, 0.009)),
            density: 2500.0,
            position: DVec3::new(0.0, 0.0, 0.0),
            orientation: DQuat::from_rotation_x(0.3) * DQuat::from_rotation_y(0.2),
            velocity: DVec3::ZERO,
            angular_velocity: DVec3::new(2.0, 30.0, 1.5),
        }],
        walls: vec![],
        particle_params: particle_pair_params(&m),
        gravity: DVec3::ZERO,
        dt: 5e-5,
        overlap: Default::default(),
        solver: Default::default(),
        domain_min: DVec3::splat(-0.1),
        domain_max: DVec3::splat(0.1),
        sink_height: None,
    }
}

/// The largest relative change of |pi| seen over `steps` steps, sampled every `every`.
fn momentum_drift(trig_error: f32, steps: u64, every: u64) -> Option<f64> {
    let ctx = gpu_support::context()?;
    let options = GpuOptions {
        test_trig_error: trig_error,
        ..GpuOptions::default()
    };
    let mut gpu = GpuEngine::new(&spinning_spheroid(), ctx, options).unwrap();
    let length = |gpu: &mut GpuEngine| gpu.save_state().unwrap().momentum[0].length();
    let start = length(&mut gpu);
    let mut worst = 0.0f64;
    for _ in 0..steps / every {
        gpu.advance(every).unwrap();
        worst = worst.max((length(&mut gpu) / start - 1.0).abs());
    }
    Some(worst)
}

/// An error of 1e-6 in every sine and cosine (what real GPUs give) leaves |pi| where exact ones
/// leave it: the rotation takes its half-angle pair back onto the unit circle and turns the
/// momentum by the versine, so no sin/cos error can rescale it. Before, the same error drifted
/// |pi| by 6.2e-2 over these 2e4 steps (exact sin/cos: 5.6e-4); now both give 2.7e-4 on lavapipe.
///
/// What remains is f32 rounding of the momentum update itself: near a steady spin a
/// component's change per step is a few ulps or less, and round-to-nearest drops or keeps the
/// same fraction of it each step, so it adds up rather than averaging out. The bound, 1e-3
/// (4x what lavapipe gives), guards that floor: the old full-angle cosine, rounded near 1,
/// doubled it, and a sin/cos error of 1e-6 would exceed it 60 times over.
#[test]
fn free_rotation_keeps_the_momentum_length_whatever_the_sin_cos_error() {
    let steps = std::env::var("ROTATION_STEPS").map_or(20_000, |s| s.parse().unwrap());
    let Some(exact) = momentum_drift(0.0, steps, steps / 10) else {
        return;
    };
    let perturbed = momentum_drift(1e-6, steps, steps / 10).unwrap();
    eprintln!(
        "|pi| drift over {steps} steps: exact sin/cos {exact:.3e}, error 1e-6 {perturbed:.3e}"
    );
    assert!(exact < 1e-3, "f32 floor exceeded: {exact:.3e}");
    assert!(
        perturbed < 1.1 * exact + 1e-6,
        "a sin/cos error of 1e-6 moved |pi| by {perturbed:.3e} against {exact:.3e} without it"
    );
}
