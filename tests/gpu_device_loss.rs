//! The shared GPU context after a device loss (a file of its own: it destroys the shared
//! device, which would break any test running beside it in the same process).

mod common;
mod gpu_support;

use ellipdem::gpu::GpuContext;
use std::sync::Arc;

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
