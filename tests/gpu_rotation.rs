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

/// |pi| = |L| stays within 1e-6 over 1e5 steps, with exact sines and cosines and with an error
/// of 1e-6 injected into every one (what real GPUs give). The rotation takes its half-angle pair
/// back onto the unit circle and turns the momentum by the versine, so no sin/cos error can
/// rescale it; the momentum is held split in two f32 (anchor.wgsl `SplitVec`, about 40 bits), so
/// the f32 rounding of each change no longer adds up. On lavapipe: 4.8e-9 exact and 1.1e-8 with
/// the error over 1e5 steps. With one f32 momentum the same run drifted by 2.7e-4 in 2e4 steps
/// (round-to-nearest keeps or drops the same fraction of a near-steady spin's tiny changes), and
/// before the half-angle pair by 6.2e-2 with the error injected.
#[test]
fn free_rotation_keeps_the_momentum_length_whatever_the_sin_cos_error() {
    let steps = std::env::var("ROTATION_STEPS").map_or(100_000, |s| s.parse().unwrap());
    let Some(exact) = momentum_drift(0.0, steps, steps / 10) else {
        return;
    };
    let perturbed = momentum_drift(1e-6, steps, steps / 10).unwrap();
    eprintln!(
        "|pi| drift over {steps} steps: exact sin/cos {exact:.3e}, error 1e-6 {perturbed:.3e}"
    );
    assert!(
        exact < 1e-6,
        "|pi| drifted by {exact:.3e} with exact sin/cos"
    );
    assert!(
        perturbed < 1e-6,
        "a sin/cos error of 1e-6 moved |pi| by {perturbed:.3e} (exact sin/cos: {exact:.3e})"
    );
}
