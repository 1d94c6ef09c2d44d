//! The GPU neighbour skin, host side (the twin of `shaders/list_rebuild.wgsl`): when the
//! lists are rebuilt, how far a particle may move before the next build, and the indirect
//! dispatch sizes through which the device skips the build kernels between builds
//! (docs/ENGINES.md, "GPU neighbour skin").

use super::passes::workgroups;
use super::shaders::{SCAN_BLOCK, SCAN_WORKGROUP_SIZE};

/// When the GPU engine rebuilds its neighbour lists.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ListRebuild {
    /// When some particle has moved more than [`skin_trigger`] since the last build, decided
    /// on the device.
    #[default]
    Skin,
    /// At every step, with the same skin: the reference the skin is tested against (the same
    /// lists up to entries that are not candidates, so bitwise the same trajectories).
    EveryStep,
}

/// The dispatch sizes a build needs, in the order of `rebuild_dispatch` (list_rebuild.wgsl).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DispatchSet {
    /// One thread per particle: hash_count, hash_scatter, pair_search.
    Particles = 0,
    /// One workgroup per scan block: scan_reduce, scan_apply.
    ScanBlocks = 1,
    /// One workgroup: scan_block_sums.
    One = 2,
    /// One thread per cell: cell_sort.
    Cells = 3,
    /// One scan workgroup per SCAN_WORKGROUP_SIZE particles: list_alloc.
    ParticleBlocks = 4,
}

/// Dispatch sets (WGSL `DISPATCH_SETS`).
pub const DISPATCH_SETS: u64 = 5;
/// Bytes of `rebuild_dispatch`: the full sizes, then the live ones, three u32 each.
pub const DISPATCH_BYTES: u64 = 2 * DISPATCH_SETS * 12;

impl DispatchSet {
    /// Byte offset of the live indirect arguments of this set.
    pub fn live_offset(self) -> u64 {
        (DISPATCH_SETS + self as u64) * 12
    }
}

/// The full dispatch sizes of a build, (x, y, z) per [`DispatchSet`], and zeros for the live
/// half (the first step's decision fills it).
pub fn dispatch_template(
    particles: u64,
    cells: u64,
    workgroup_size: u32,
    max_per_dimension: u32,
) -> [u32; 2 * DISPATCH_SETS as usize * 3] {
    let (px, py) = workgroups(particles, workgroup_size, max_per_dimension);
    let (cx, cy) = workgroups(cells, workgroup_size, max_per_dimension);
    let (bx, by) = workgroups(particles, SCAN_WORKGROUP_SIZE, max_per_dimension);
    let blocks = (cells + 1).div_ceil(SCAN_BLOCK as u64) as u32;
    let mut args = [0u32; 2 * DISPATCH_SETS as usize * 3];
    args[..15].copy_from_slice(&[px, py, 1, blocks, 1, 1, 1, 1, 1, cx, cy, 1, bx, by, 1]);
    args
}

/// Displacement since the last build (m) past which the next step rebuilds: half the skin,
/// less two margins. Correctness needs every pair that is a candidate now (bounding spheres
/// overlapping) to be in the lists, which holds while each particle has moved at most half
/// the skin: a pair absent at the build was at least `r_i + r_j + skin` apart. The check
/// measures the displacement from the build's anchor without its sub-quantum remainder (an
/// error below one quantum) and in f32 (relative 1e-7); 0.1% of the skin covers the rounding
/// of both distance tests (`pair_search.wgsl`, `contact_pairs.wgsl`), whose relative error
/// is ~1e-7 of distances a few skins long. At or below zero every step rebuilds.
pub fn skin_trigger(skin: f64, quantum: f64) -> f64 {
    0.5 * skin * (1.0 - 1e-3) - quantum
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn template_covers_every_build_kernel() {
        let args = dispatch_template(1000, 5000, 64, 65535);
        assert_eq!(&args[..3], &[16, 1, 1]);
        assert_eq!(&args[3..6], &[5, 1, 1]);
        assert_eq!(&args[6..9], &[1, 1, 1]);
        assert_eq!(&args[9..12], &[79, 1, 1]);
        assert_eq!(&args[12..15], &[4, 1, 1]);
        assert!(args[15..].iter().all(|&a| a == 0));
        assert_eq!(DispatchSet::Particles.live_offset(), 60);
        assert_eq!(DispatchSet::ParticleBlocks.live_offset(), 108);
        assert_eq!(DISPATCH_BYTES, 120);
    }

    #[test]
    fn trigger_is_just_under_half_the_skin() {
        let t = skin_trigger(1e-3, 2f64.powi(-30));
        assert!(t < 0.5e-3 && t > 0.499e-3, "{t}");
        assert!(skin_trigger(0.0, 1e-9) < 0.0);
    }
}
