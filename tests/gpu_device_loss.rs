//! The shared GPU context after a device loss, and a hung submit reported as one (a file of its
//! own: it destroys the shared device, which would break any test running beside it in the same
//! process).

mod common;
mod gpu_support;

use ellipdem::engine::Engine;
use ellipdem::gpu::{GpuContext, GpuEngine, GpuOptions};
use std::sync::Arc;
use std::time::Duration;

/// Once its device is lost, `GpuContext::shared` hands out a fresh context with a working
/// device instead of the dead one.
#[test]
fn the_shared_context_is_rebuilt_after_a_device_loss() {
    let Some(first) = gpu_support::context() else {
        return;
    };
    assert!(!first.is_lost());
    first.device.destroy();
    assert!(first.is_lost(), "a destroyed device must read as lost");
    let second = GpuContext::shared().unwrap();
    assert!(
        !Arc::ptr_eq(&first, &second),
        "the dead context was handed out again"
    );
    assert!(!second.is_lost());
    // The new device works: it runs the precision probe and reads the result back.
    let outputs = ellipdem::gpu::precision::run_probe(&second).unwrap();
    assert_eq!(outputs.verdict(), Ok(()));
    assert!(Arc::ptr_eq(&second, &GpuContext::shared().unwrap()));
}

/// A submit that does not finish within the context's poll bound is reported as a lost device
/// (the work may still be running, so nothing read afterwards could be trusted), with the bound
/// and a pointer to the last checkpoint, instead of the host waiting forever. lavapipe runs
/// submits on a thread of its own, so a bound of one nanosecond expires before 64 steps of a
/// 151-particle hopper finish. A private context: this one is left for dead.
#[test]
fn a_submit_past_the_poll_bound_is_reported_as_a_hang() {
    if gpu_support::context().is_none() {
        return;
    }
    let context = Arc::new(GpuContext::new().unwrap());
    let setup = gpu_support::small_hopper(5, 151, 0.02, 0.006, 1e7, 1.0);
    let options = GpuOptions {
        steps_per_submit: 64,
        submit_target: None,
        ..Default::default()
    };
    // The bound by adapter kind: a software one shares the host's cores and gets longer.
    let expected = if context.info.device_type == wgpu::DeviceType::Cpu {
        ellipdem::gpu::device::SOFTWARE_POLL_TIMEOUT
    } else {
        ellipdem::gpu::device::DEFAULT_POLL_TIMEOUT
    };
    assert_eq!(context.poll_timeout(), expected);
    let mut engine = GpuEngine::new(&setup, context.clone(), options).unwrap();
    engine.advance(64).unwrap();
    context.set_poll_timeout(Duration::from_nanos(1));
    let error = engine.advance(64).unwrap_err().to_string();
    eprintln!("{error}");
    for part in [
        "did not finish within 0.000 s",
        "restart from the last checkpoint",
    ] {
        assert!(error.contains(part), "missing `{part}` in: {error}");
    }
    assert!(context.is_lost());
    assert!(engine.advance(1).is_err(), "a hung engine must not go on");
}
