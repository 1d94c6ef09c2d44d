//! Recording of time steps: every kernel of a step as dispatches in one compute pass, many steps
//! per pass and one submit (GPU-NOTES.md: per-dispatch costs, no read-back inside a run).
//!
//! Per step: kick_drift → rebuild_decide → [hash_count → scan (3) → hash_scatter → cell_sort →
//! pair_search → list_alloc → list_link] → pair_contacts → wall_contacts (only with walls) → gather_kick, grouped into
//! [`Stage`]s. The bracketed build kernels are dispatched indirectly with the sizes that
//! rebuild_decide wrote: zero workgroups between builds (list_rebuild.wgsl). Every kernel runs one
//! thread per particle (per cell for cell_sort, per block for the scan). For profiling, each stage
//! of a step can get its own pass with timestamps at its boundaries.

use super::list_rebuild::DispatchSet;
use super::pipelines::{EnginePipelines, GROUP_REBUILD};
use super::shaders::Kernel;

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

/// One dispatch of `pipeline` over `(x, y)` workgroups with `bind` as group 0, in a pass and
/// a submit of its own (the probes' single kernels; the engine records steps instead).
pub fn submit_one_dispatch(
    context: &super::GpuContext,
    label: &str,
    pipeline: &wgpu::ComputePipeline,
    bind: &wgpu::BindGroup,
    (x, y): (u32, u32),
) {
    let mut encoder = context
        .device
        .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some(label) });
    {
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some(label),
            timestamp_writes: None,
        });
        pass.set_pipeline(pipeline);
        pass.set_bind_group(0, bind, &[]);
        pass.dispatch_workgroups(x, y, 1);
    }
    context.queue.submit([encoder.finish()]);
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

/// Dispatches one step records.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct Dispatches {
    /// Recorded per step: every kernel of [`StepShape::record_stage`].
    pub recorded: u32,
    /// Those with work in a step without a list build: the build's nine kernels are indirect
    /// dispatches that `rebuild_decide` sizes to zero workgroups then.
    pub between_builds: u32,
}

impl StepShape {
    /// What [`Self::record_stage`] records per step: kick_drift and rebuild_decide, the six
    /// hash kernels and three list kernels (indirect), the pair contacts, the wall contacts
    /// (scenes with walls) and gather_kick.
    pub fn dispatches(&self) -> Dispatches {
        let walls = self.has_walls as u32;
        let build = 6 + 3;
        let work = 2 + 1 + walls + 1;
        Dispatches {
            recorded: work + build,
            between_builds: work,
        }
    }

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

    /// A build kernel, with the sizes rebuild_decide left in `rebuild.dispatch`.
    fn dispatch_build(
        pass: &mut wgpu::ComputePass<'_>,
        pipelines: &EnginePipelines,
        rebuild: &Rebuild<'_>,
        kernel: Kernel,
        set: DispatchSet,
    ) {
        pass.set_pipeline(pipelines.get(kernel));
        pass.dispatch_workgroups_indirect(rebuild.dispatch, set.live_offset());
    }

    /// Records one step into `pass`. The bind group of group 0 must be set; `step_offset` is the
    /// dynamic offset of this step's StepInfo.
    pub fn record(
        &self,
        pass: &mut wgpu::ComputePass<'_>,
        pipelines: &EnginePipelines,
        history: &wgpu::BindGroup,
        step_group: &wgpu::BindGroup,
        step_offset: u32,
        rebuild: &Rebuild<'_>,
    ) {
        pass.set_bind_group(1, history, &[]);
        pass.set_bind_group(2, step_group, &[step_offset]);
        for stage in Stage::ALL {
            self.record_stage(pass, pipelines, stage, rebuild);
        }
    }

    /// Records the kernels of one stage of a step (bind groups 0-2 set).
    pub fn record_stage(
        &self,
        pass: &mut wgpu::ComputePass<'_>,
        pipelines: &EnginePipelines,
        stage: Stage,
        rebuild: &Rebuild<'_>,
    ) {
        let n = self.particles;
        match stage {
            Stage::Integrate => {
                self.dispatch(pass, pipelines, Kernel::KickDrift, n);
                pass.set_bind_group(GROUP_REBUILD, rebuild.group, &[]);
                pass.set_pipeline(pipelines.get(Kernel::RebuildDecide));
                pass.dispatch_workgroups(1, 1, 1);
            }
            Stage::Hash => {
                let build = |pass: &mut wgpu::ComputePass<'_>, kernel, set| {
                    Self::dispatch_build(pass, pipelines, rebuild, kernel, set)
                };
                build(pass, Kernel::HashCount, DispatchSet::Particles);
                build(pass, Kernel::ScanReduce, DispatchSet::ScanBlocks);
                build(pass, Kernel::ScanBlockSums, DispatchSet::One);
                build(pass, Kernel::ScanApply, DispatchSet::ScanBlocks);
                build(pass, Kernel::HashScatter, DispatchSet::Particles);
                build(pass, Kernel::CellSort, DispatchSet::Cells);
            }
            Stage::PairSearch => {
                Self::dispatch_build(
                    pass,
                    pipelines,
                    rebuild,
                    Kernel::PairSearch,
                    DispatchSet::Particles,
                );
                Self::dispatch_build(
                    pass,
                    pipelines,
                    rebuild,
                    Kernel::ListAlloc,
                    DispatchSet::ParticleBlocks,
                );
                Self::dispatch_build(
                    pass,
                    pipelines,
                    rebuild,
                    Kernel::ListLink,
                    DispatchSet::Particles,
                );
            }
            Stage::PairContacts => self.dispatch(pass, pipelines, Kernel::PairContacts, n),
            Stage::WallContacts => {
                if self.has_walls {
                    self.dispatch(pass, pipelines, Kernel::WallContacts, n);
                }
            }
            Stage::Gather => self.dispatch(pass, pipelines, Kernel::GatherKick, n),
        }
    }
}

/// What the build kernels' indirect dispatch needs: the decision's bind group (group 3) and
/// the buffer of dispatch sizes it writes.
pub struct Rebuild<'a> {
    pub group: &'a wgpu::BindGroup,
    pub dispatch: &'a wgpu::Buffer,
}

/// The stages of a step, in order: what `ellipdem bench` times separately.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Stage {
    /// First half kick, drift, free rotation, sink, skin check, the law's velocities
    /// (kick_drift), and the rebuild decision.
    Integrate,
    /// At builds: cell of each particle, prefix scan, scatter, per-cell sort.
    Hash,
    /// At builds: candidate partners from the neighbour cells, their records' ranges, and
    /// each entry's record.
    PairSearch,
    /// Pair geometry and contact law.
    PairContacts,
    /// Particle-wall geometry and contact law.
    WallContacts,
    /// Force and torque sums, second half kick (gather_kick).
    Gather,
}

impl Stage {
    pub const ALL: [Stage; 6] = [
        Stage::Integrate,
        Stage::Hash,
        Stage::PairSearch,
        Stage::PairContacts,
        Stage::WallContacts,
        Stage::Gather,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Stage::Integrate => "integrate",
            Stage::Hash => "hash",
            Stage::PairSearch => "pair_search",
            Stage::PairContacts => "pair_contacts",
            Stage::WallContacts => "wall_contacts",
            Stage::Gather => "gather",
        }
    }
}
