//! Memory a GPU run will need, estimated before anything is allocated (the twin of
//! `cpu::footprint`): the device buffers of a scene, counted from the same sizes the engine
//! allocates, and the host's copies of a GPU run. A scene that cannot fit is refused with the
//! estimate and the limit instead of failing inside an allocation.
//!
//! What is known of the limit depends on the adapter. A software adapter (lavapipe) keeps
//! its device memory in host memory, so device and host bytes together are held against the
//! memory available (Linux `MemAvailable`). wgpu reports no device memory size for hardware
//! adapters: there, the per-binding limits are checked ([`super::buffers::Sizes::check`]),
//! the host bytes against the memory available, and an allocation the device refuses is
//! caught and reported with the estimate ([`allocation_error`]).

use super::buffers::Sizes;
use crate::error::{Error, Result};

/// Host bytes per particle of a GPU run besides the device buffers: the engine's host arrays
/// (mass properties, generations, about 60 B), the read-back of the particle records (144 B)
/// and the run's host copies (snapshot about 110 B, height band, setup), rounded up.
pub const HOST_BYTES_PER_PARTICLE: f64 = 500.0;

/// Device bytes of a scene's buffers: every storage buffer (both halves of the ping-ponged
/// wall histories), the uniforms, the per-step uniform of a submit of `steps_per_submit` steps
/// at `step_stride` bytes each, and the status staging buffer; each rounded up to 16 B as
/// `buffers::storage` allocates it.
pub fn device_bytes(sizes: &Sizes, steps_per_submit: u64, step_stride: u64) -> u64 {
    let round = |b: u64| b.max(16).next_multiple_of(16);
    let storage: u64 = sizes
        .storage_buffers()
        .iter()
        .map(|(name, bytes)| {
            let copies = if name.contains(" / ") { 2 } else { 1 };
            copies * round(*bytes)
        })
        .sum();
    let uniforms = [
        std::mem::size_of::<super::layout::SimParams>() as u64,
        (std::mem::size_of::<super::layout::Wall>() * super::layout::MAX_WALLS as usize) as u64,
        std::mem::size_of::<super::layout::ChunkInfo>() as u64,
        step_stride * (steps_per_submit + 1),
        (std::mem::size_of::<super::layout::Status>()
            + std::mem::size_of::<super::layout::DischargeLog>()) as u64,
    ];
    storage + uniforms.iter().map(|&b| round(b)).sum::<u64>()
}

/// Refuses `particles` particles whose device bytes (`device`) and host copies do not fit
/// `available` bytes of memory. `software`: the device memory is host memory (a CPU adapter).
/// No check where the available memory is unknown.
pub fn check_memory(
    particles: u64,
    device: u64,
    software: bool,
    available: Option<f64>,
) -> Result<()> {
    let Some(available) = available else {
        return Ok(());
    };
    let host = particles as f64 * HOST_BYTES_PER_PARTICLE;
    let needed = host + if software { device as f64 } else { 0.0 };
    if needed <= available {
        return Ok(());
    }
    let per_particle = needed / particles.max(1) as f64;
    let what = if software {
        format!(
            "the GPU engine on this software adapter keeps its device buffers ({:.1} GB) in host \
             memory",
            device as f64 / 1e9
        )
    } else {
        "the GPU engine's host copies".to_string()
    };
    Err(Error::config(
        "particles.count",
        particles,
        format!(
            "at most {} particles on this machine: {what}, about {per_particle:.0} bytes per \
             particle, {:.1} GB in all, and {:.1} GB of memory is available",
            (available / per_particle) as u64,
            needed / 1e9,
            available / 1e9
        ),
    ))
}

/// The error for buffers the device refused to allocate (an out-of-memory error caught while
/// the engine created them), with the estimate.
pub fn allocation_error(particles: u64, device: u64, adapter: &str, cause: &str) -> Error {
    Error::GpuTooLarge {
        message: format!(
            "the adapter {adapter} could not allocate the scene's buffers ({cause}): {particles} \
             particles need about {:.2} GB of device memory ({:.0} B per particle); use fewer \
             particles or a GPU with more memory",
            device as f64 / 1e9,
            device as f64 / particles.max(1) as f64
        ),
        largest_particles: 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn software_adapters_count_device_bytes_as_host_memory() {
        // 1e6 particles, 3.6 GB of device buffers, 2 GB available.
        let refused = check_memory(1_000_000, 3_600_000_000, true, Some(2e9)).unwrap_err();
        let message = refused.to_string();
        assert!(message.contains("particles.count"), "{message}");
        assert!(message.contains("at most 487804 particles"), "{message}");
        assert!(
            message.contains("2.0 GB of memory is available"),
            "{message}"
        );
        // The same scene on a hardware adapter: only the host copies (0.5 GB) count here.
        assert!(check_memory(1_000_000, 3_600_000_000, false, Some(2e9)).is_ok());
        // Unknown memory: no check.
        assert!(check_memory(1_000_000, 3_600_000_000, true, None).is_ok());
    }
}
