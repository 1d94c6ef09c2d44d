//! Buffer sizes of a scene (checked against the device limits before anything is allocated),
//! buffer creation, and read-back through staging buffers.

use super::device::GpuContext;
use super::layout::*;
use super::shaders::SCAN_BLOCK;
use crate::error::{Error, Result};
use std::mem::size_of;

// A build carries pair histories through the memory of the records' loads (bindings.wgsl,
// `pair_scratch` and `warm_scratch`): each scratch element must fit in the element it borrows,
// `pair_contact`'s and `pair_force`'s with ellipsoids, `pair_force`'s in a sphere scene (whose
// `warm_scratch` is the placeholder `pair_contact`, never touched).
const _: () = assert!(size_of::<PairState>() <= size_of::<PairContact>());
const _: () = assert!(size_of::<PairWarm>() <= size_of::<PairForce>());
const _: () = assert!(size_of::<PairState>() <= size_of::<PairForce>());

/// What the buffer sizes depend on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Sizes {
    pub particles: u64,
    pub cells: u64,
    pub neighbour_capacity: u64,
    /// Pair records per particle: the pool holds `particles x pair_records`, one record per
    /// owned candidate pair ([`crate::gpu::default_pair_records`]).
    pub pair_records: u64,
    /// Wall contact slots in the pool (the whole scene's), handed out at each build to the
    /// particles near a wall ([`crate::gpu::wall_pool`]).
    pub wall_slots: u64,
    pub events_capacity: u64,
    /// Whether pairs carry deepest-point warm starts and their contact records (a scene with
    /// ellipsoids; a sphere scene has neither: `shaders/geometry_sphere.wgsl`).
    pub warm_starts: bool,
    /// Distinct bodies in the scene's table ([`crate::gpu::bodies`]).
    pub body_types: u64,
}

impl Sizes {
    /// Pair records (state and force) in the pool, one per owned candidate pair. A build that
    /// needs more stops the run (pair_search.wgsl, `list_alloc`).
    pub fn records(&self) -> u64 {
        self.particles.max(1) * self.pair_records.max(1)
    }

    pub fn scan_blocks(&self) -> u64 {
        (self.cells + 1).div_ceil(SCAN_BLOCK as u64)
    }

    /// Every storage buffer the engine binds: (name as in bindings.wgsl, bytes). Zero-sized
    /// arrays get one element so that every binding is valid.
    pub fn storage_buffers(&self) -> Vec<(&'static str, u64)> {
        let n = self.particles.max(1);
        let slots = n * self.neighbour_capacity.max(1);
        let wall_slots = self.wall_slots.max(1);
        vec![
            (
                "bodies",
                self.body_types.clamp(1, n) * size_of::<Body>() as u64,
            ),
            ("particles", n * size_of::<Particle>() as u64),
            ("cell_rank", n * 8),
            ("cell_counts", (self.cells + 1) * 4),
            ("cell_start", (self.cells + 1) * 4),
            ("block_sums", self.scan_blocks() * 4),
            ("sorted_ids", n * 4),
            ("neighbours", slots * 4),
            ("neighbour_count", n * 4),
            ("pair_force", self.records() * size_of::<PairForce>() as u64),
            ("own_load", n * size_of::<OwnLoad>() as u64),
            (
                "pair_contact",
                if self.warm_starts {
                    self.records() * size_of::<PairContact>() as u64
                } else {
                    // The placeholder, also bound as `warm_scratch`: one of either record.
                    size_of::<PairWarm>().max(size_of::<PairContact>()) as u64
                },
            ),
            ("wall_force", wall_slots * size_of::<WallForce>() as u64),
            ("status", size_of::<Status>() as u64),
            (
                "discharge",
                size_of::<DischargeLog>() as u64
                    + size_of::<DischargeEvent>() as u64 * self.events_capacity.max(1),
            ),
            ("build_anchor", n * 16),
            (
                "build_orientation",
                // Read and written for bodies that are not spheres only (pair_search.wgsl).
                if self.warm_starts { n * 16 } else { 16 },
            ),
            ("rebuild_dispatch", super::list_rebuild::DISPATCH_BYTES),
            ("pair_state", self.records() * size_of::<PairState>() as u64),
            (
                "warm_state",
                if self.warm_starts {
                    self.records() * size_of::<PairWarm>() as u64
                } else {
                    size_of::<PairWarm>() as u64
                },
            ),
            ("record_range", n * 16),
            ("previous_range", n * 16),
            (
                "wall_prev / wall_cur",
                wall_slots * size_of::<WallState>() as u64,
            ),
        ]
    }

    /// The first buffer that exceeds the device's limits, as (name, bytes, limit name, limit):
    /// the binding limit as [`binding_limit`] caps it.
    pub fn first_excess(
        &self,
        limits: &wgpu::Limits,
    ) -> Option<(&'static str, u64, &'static str, u64)> {
        let (binding, binding_name) = binding_limit(limits);
        let buffer = limits.max_buffer_size;
        for (name, bytes) in self.storage_buffers() {
            if bytes > binding {
                return Some((name, bytes, binding_name, binding));
            }
            if bytes > buffer {
                return Some((name, bytes, "max_buffer_size", buffer));
            }
        }
        if self.scan_blocks() > limits.max_compute_workgroups_per_dimension as u64 {
            return Some((
                "block_sums (scan workgroups)",
                self.scan_blocks(),
                "max_compute_workgroups_per_dimension",
                limits.max_compute_workgroups_per_dimension as u64,
            ));
        }
        None
    }

    /// Fails, before any allocation, when a buffer would exceed the limits; the error names the
    /// buffer, the limit and the largest particle count that fits (with cells growing as the
    /// CPU grid does, at most 4 per particle, and the same capacities).
    pub fn check(&self, limits: &wgpu::Limits) -> Result<()> {
        let Some((name, bytes, limit_name, limit)) = self.first_excess(limits) else {
            return Ok(());
        };
        let excess_at = |n: u64| {
            Sizes {
                particles: n,
                cells: self.cells.min(4 * n).max(64),
                events_capacity: 2 * n,
                body_types: self.body_types.min(n),
                // The wall pool in proportion to the particles.
                wall_slots: (self.wall_slots as u128 * n as u128 / self.particles.max(1) as u128)
                    .max(1) as u64,
                ..*self
            }
            .first_excess(limits)
        };
        let fits = |n: u64| excess_at(n).is_none();
        let (mut lo, mut hi) = (0u64, self.particles);
        while hi - lo > 1 {
            let mid = lo + (hi - lo) / 2;
            if fits(mid) {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        // The buffer that sets the largest count: the first past a limit one particle beyond it
        // (not always the first past a limit at this scene's count).
        let limiting = excess_at(lo + 1).map_or(name, |(b, ..)| b);
        Err(Error::GpuTooLarge {
            message: format!(
                "the scene does not fit the GPU: buffer `{name}` needs {bytes} B but the adapter's \
                 {limit_name} is {limit}; with neighbour_capacity {}, {} pair records per particle \
                 and {} wall slots the largest particle count that fits is {lo}, set by buffer \
                 `{limiting}` (this scene has {}; the wall slots taken in proportion)",
                self.neighbour_capacity, self.pair_records, self.wall_slots, self.particles
            ),
            largest_particles: lo,
        })
    }
}

/// The largest storage binding the engine may use, and its name for error messages: the
/// adapter's `max_storage_buffer_binding_size`, but never above `u32::MAX` bytes. Naga's
/// bounds checks compute sizes and indices in u32, so a binding past 4 GiB (Metal reports
/// its `maxBufferLength`, often more) would have its far elements clamped onto others,
/// silently corrupting them instead of failing.
pub fn binding_limit(limits: &wgpu::Limits) -> (u64, &'static str) {
    let device = limits.max_storage_buffer_binding_size;
    let cap = u64::from(u32::MAX);
    if device > cap {
        (
            cap,
            "max_storage_buffer_binding_size (capped at u32::MAX: shader bounds checks are 32-bit)",
        )
    } else {
        (device, "max_storage_buffer_binding_size")
    }
}

pub fn storage(device: &wgpu::Device, label: &str, bytes: u64) -> wgpu::Buffer {
    device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: bytes.max(16).next_multiple_of(16),
        usage: wgpu::BufferUsages::STORAGE
            | wgpu::BufferUsages::COPY_DST
            | wgpu::BufferUsages::COPY_SRC,
        mapped_at_creation: false,
    })
}

/// A storage buffer that dispatches also read their workgroup counts from.
pub fn indirect(device: &wgpu::Device, label: &str, bytes: u64) -> wgpu::Buffer {
    device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: bytes.max(16).next_multiple_of(16),
        usage: wgpu::BufferUsages::STORAGE
            | wgpu::BufferUsages::INDIRECT
            | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    })
}

pub fn uniform(device: &wgpu::Device, label: &str, bytes: u64) -> wgpu::Buffer {
    device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: bytes.max(16).next_multiple_of(16),
        usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    })
}

pub fn staging(device: &wgpu::Device, label: &str, bytes: u64) -> wgpu::Buffer {
    device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: bytes.max(16).next_multiple_of(16),
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    })
}

/// Maps `staging` (after the copies into it were submitted), returns its first `bytes`.
pub fn map_read(
    context: &GpuContext,
    staging: &wgpu::Buffer,
    bytes: u64,
    last_good: Option<u64>,
) -> Result<Vec<u8>> {
    let slice = staging.slice(..bytes.next_multiple_of(4).max(4));
    slice.map_async(wgpu::MapMode::Read, |_| {});
    context.wait(last_good)?;
    let data = slice
        .get_mapped_range()
        .map_err(|e| Error::Gpu(format!("reading back from the GPU failed: {e}")))?
        .to_vec();
    staging.unmap();
    Ok(data[..bytes as usize].to_vec())
}

/// Copies `bytes` of `buffer` from `offset` into a fresh staging buffer and reads them.
pub fn read_back(
    context: &GpuContext,
    buffer: &wgpu::Buffer,
    offset: u64,
    bytes: u64,
    last_good: Option<u64>,
) -> Result<Vec<u8>> {
    let size = bytes.next_multiple_of(4).max(4);
    let stage = staging(&context.device, "read back", size);
    let mut encoder = context
        .device
        .create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("read back"),
        });
    encoder.copy_buffer_to_buffer(buffer, offset, &stage, 0, size);
    context.queue.submit([encoder.finish()]);
    map_read(context, &stage, bytes, last_good)
}

/// Reads `count` elements of type `T`.
pub fn read_pod<T: bytemuck::Pod>(
    context: &GpuContext,
    buffer: &wgpu::Buffer,
    count: usize,
    last_good: Option<u64>,
) -> Result<Vec<T>> {
    let bytes = (count * size_of::<T>()) as u64;
    if bytes == 0 {
        return Ok(Vec::new());
    }
    let data = read_back(context, buffer, 0, bytes, last_good)?;
    Ok(bytemuck::pod_collect_to_vec(&data))
}
