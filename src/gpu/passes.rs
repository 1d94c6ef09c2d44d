//! Recording of time steps: every kernel of a step as dispatches in one compute pass, many steps
//! per pass and one submit (GPU-NOTES.md: per-dispatch costs, no read-back inside a run).
//!
//! Per step: kick_drift → hash_count → scan (3) → hash_scatter → cell_sort → pair_search →
//! pair_contacts → wall_contacts (only with walls) → gather_kick. Every kernel runs one thread
//! per particle (per cell for cell_sort, per block for the scan).

use super::pipelines::EnginePipelines;
use super::shaders::{Kernel, SCAN_BLOCK};

/// Workgroups for `threads` invocations: (x, y) with x within the per-dimension limit; the
/// kernels rebuild the linear index from `num_workgroups` (shaders/common/dispatch.wgsl).
pub fn workgroups(threads: u64, workgroup_size: u32, max_per_dimension: u32) -> (u32, u32) {
    let groups = threads.div_ceil(workgroup_size as u64);
    if groups <= max_per_dimension as u64 {
        return (groups as u32, 1);
    }
    let x = max_per_dimension as u64;
    (x as u32, groups.div_ceil(x) as u32)
}

/// Dispatch sizes of one step.
#[derive(Clone, Copy, Debug)]
pub struct StepShape {
    pub particles: u64,
    pub cells: u64,
    pub has_walls: bool,
    pub workgroup_size: u32,
    pub max_per_dimension: u32,
}

impl StepShape {
    fn dispatch(
        &self,
        pass: &mut wgpu::ComputePass<'_>,
        pipelines: &EnginePipelines,
        kernel: Kernel,
        threads: u64,
    ) {
        let (x, y) = workgroups(threads, self.workgroup_size, self.max_per_dimension);
        pass.set_pipeline(pipelines.get(kernel));
        pass.dispatch_workgroups(x, y, 1);
    }

    /// Records one step. The bind groups of groups 0 and 1 must be set; `step_offset` is the
    /// dynamic offset of this step's StepInfo.
    pub fn record(
        &self,
        pass: &mut wgpu::ComputePass<'_>,
        pipelines: &EnginePipelines,
        history: &wgpu::BindGroup,
        step_group: &wgpu::BindGroup,
        step_offset: u32,
    ) {
        pass.set_bind_group(1, history, &[]);
        pass.set_bind_group(2, step_group, &[step_offset]);
        let n = self.particles;
        self.dispatch(pass, pipelines, Kernel::KickDrift, n);
        self.dispatch(pass, pipelines, Kernel::HashCount, n);
        let blocks = (self.cells + 1).div_ceil(SCAN_BLOCK as u64) as u32;
        pass.set_pipeline(pipelines.get(Kernel::ScanReduce));
        pass.dispatch_workgroups(blocks, 1, 1);
        pass.set_pipeline(pipelines.get(Kernel::ScanBlockSums));
        pass.dispatch_workgroups(1, 1, 1);
        pass.set_pipeline(pipelines.get(Kernel::ScanApply));
        pass.dispatch_workgroups(blocks, 1, 1);
        self.dispatch(pass, pipelines, Kernel::HashScatter, n);
        self.dispatch(pass, pipelines, Kernel::CellSort, self.cells);
        self.dispatch(pass, pipelines, Kernel::PairSearch, n);
        self.dispatch(pass, pipelines, Kernel::PairContacts, n);
        if self.has_walls {
            self.dispatch(pass, pipelines, Kernel::WallContacts, n);
        }
        self.dispatch(pass, pipelines, Kernel::GatherKick, n);
    }
}
