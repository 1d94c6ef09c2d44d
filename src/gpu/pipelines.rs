//! Explicit bind-group layouts built from one binding table (the twin of
//! `shaders/common/bindings.wgsl`, checked by `tests/layout.rs`), and the compute pipelines of a
//! scene's specialisation.

use super::layout::*;
use super::shaders::{kernel_source, Kernel, Specialization};
use crate::error::{Error, Result};
use std::collections::HashMap;
use std::mem::size_of;
use std::num::NonZeroU64;

/// How a binding is declared (must match the WGSL address space and access).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Access {
    Uniform,
    /// A uniform bound with a dynamic offset per step.
    UniformDynamic,
    ReadOnly,
    ReadWrite,
}

/// One resource binding: group, index, WGSL name, access, smallest valid size.
#[derive(Clone, Copy, Debug)]
pub struct BindingSpec {
    pub group: u32,
    pub binding: u32,
    pub name: &'static str,
    pub access: Access,
    pub min_size: u64,
}

/// Bind group of the scene's state, grid, lists and outputs.
pub const GROUP_STATE: u32 = 0;
/// Bind group of the contact histories: the pair records' in place with their build scratch,
/// the wall slots' ping-ponged.
pub const GROUP_HISTORY: u32 = 1;
/// Bind group of the per-step uniform (dynamic offset).
pub const GROUP_STEP: u32 = 2;
/// Bind group of the build kernels' indirect dispatch sizes, bound only for `rebuild_decide`
/// (shaders/list_rebuild.wgsl): no other dispatch may bind as storage what it reads as
/// indirect arguments.
pub const GROUP_REBUILD: u32 = 3;

/// Binding indices (the WGSL `@binding` of each name).
pub mod binding {
    pub const PARAMS: u32 = 0;
    pub const WALLS: u32 = 1;
    pub const CHUNK: u32 = 2;
    pub const BODIES: u32 = 3;
    pub const PARTICLES: u32 = 4;
    pub const BUILD_ORIENTATION: u32 = 5;
    pub const CELL_RANK: u32 = 6;
    pub const CELL_COUNTS: u32 = 7;
    pub const CELL_START: u32 = 8;
    pub const BLOCK_SUMS: u32 = 9;
    pub const SORTED_IDS: u32 = 10;
    pub const NEIGHBOURS: u32 = 11;
    pub const NEIGHBOUR_COUNT: u32 = 12;
    pub const PAIR_FORCE: u32 = 13;
    pub const WALL_FORCE: u32 = 14;
    pub const STATUS: u32 = 15;
    pub const DISCHARGE: u32 = 16;
    pub const BUILD_ANCHOR: u32 = 17;
    pub const RECORD_RANGE: u32 = 18;
    pub const PREVIOUS_RANGE: u32 = 19;
    pub const PAIR_CONTACT: u32 = 20;
    pub const OWN_LOAD: u32 = 21;
    pub const REBUILD_DISPATCH: u32 = 0;
    pub const PAIR_SCRATCH: u32 = 0;
    pub const PAIR_STATE: u32 = 1;
    pub const WALL_CUR: u32 = 2;
    pub const WALL_PREV: u32 = 3;
    pub const WARM_SCRATCH: u32 = 4;
    pub const WARM_STATE: u32 = 5;
    pub const STEP_INFO: u32 = 0;
    pub const PROBE_CASES: u32 = 0;
    pub const PROBE_RESULTS: u32 = 1;
}

const fn spec(
    group: u32,
    binding: u32,
    name: &'static str,
    access: Access,
    min_size: usize,
) -> BindingSpec {
    BindingSpec {
        group,
        binding,
        name,
        access,
        min_size: min_size as u64,
    }
}

/// Every binding of the engine kernels.
pub const ENGINE_BINDINGS: &[BindingSpec] = &[
    spec(
        GROUP_STATE,
        binding::PARAMS,
        "params",
        Access::Uniform,
        size_of::<SimParams>(),
    ),
    spec(
        GROUP_STATE,
        binding::WALLS,
        "walls",
        Access::Uniform,
        size_of::<Wall>() * MAX_WALLS as usize,
    ),
    spec(
        GROUP_STATE,
        binding::CHUNK,
        "chunk",
        Access::Uniform,
        size_of::<ChunkInfo>(),
    ),
    spec(
        GROUP_STATE,
        binding::BODIES,
        "bodies",
        Access::ReadOnly,
        size_of::<Body>(),
    ),
    spec(
        GROUP_STATE,
        binding::PARTICLES,
        "particles",
        Access::ReadWrite,
        size_of::<Particle>(),
    ),
    spec(
        GROUP_STATE,
        binding::BUILD_ORIENTATION,
        "build_orientation",
        Access::ReadWrite,
        16,
    ),
    spec(
        GROUP_STATE,
        binding::CELL_RANK,
        "cell_rank",
        Access::ReadWrite,
        8,
    ),
    spec(
        GROUP_STATE,
        binding::CELL_COUNTS,
        "cell_counts",
        Access::ReadWrite,
        4,
    ),
    spec(
        GROUP_STATE,
        binding::CELL_START,
        "cell_start",
        Access::ReadWrite,
        4,
    ),
    spec(
        GROUP_STATE,
        binding::BLOCK_SUMS,
        "block_sums",
        Access::ReadWrite,
        4,
    ),
    spec(
        GROUP_STATE,
        binding::SORTED_IDS,
        "sorted_ids",
        Access::ReadWrite,
        4,
    ),
    spec(
        GROUP_STATE,
        binding::NEIGHBOURS,
        "neighbours",
        Access::ReadWrite,
        4,
    ),
    spec(
        GROUP_STATE,
        binding::NEIGHBOUR_COUNT,
        "neighbour_count",
        Access::ReadWrite,
        4,
    ),
    spec(
        GROUP_STATE,
        binding::PAIR_FORCE,
        "pair_force",
        Access::ReadWrite,
        size_of::<PairForce>(),
    ),
    spec(
        GROUP_STATE,
        binding::WALL_FORCE,
        "wall_force",
        Access::ReadWrite,
        size_of::<WallForce>(),
    ),
    spec(
        GROUP_STATE,
        binding::STATUS,
        "status",
        Access::ReadWrite,
        size_of::<Status>(),
    ),
    spec(
        GROUP_STATE,
        binding::DISCHARGE,
        "discharge",
        Access::ReadWrite,
        size_of::<DischargeLog>() + size_of::<DischargeEvent>(),
    ),
    spec(
        GROUP_STATE,
        binding::BUILD_ANCHOR,
        "build_anchor",
        Access::ReadWrite,
        16,
    ),
    spec(
        GROUP_STATE,
        binding::RECORD_RANGE,
        "record_range",
        Access::ReadWrite,
        16,
    ),
    spec(
        GROUP_STATE,
        binding::PREVIOUS_RANGE,
        "previous_range",
        Access::ReadWrite,
        16,
    ),
    spec(
        GROUP_STATE,
        binding::PAIR_CONTACT,
        "pair_contact",
        Access::ReadWrite,
        size_of::<PairContact>(),
    ),
    spec(
        GROUP_STATE,
        binding::OWN_LOAD,
        "own_load",
        Access::ReadWrite,
        size_of::<OwnLoad>(),
    ),
    spec(
        GROUP_HISTORY,
        binding::PAIR_SCRATCH,
        "pair_scratch",
        Access::ReadWrite,
        size_of::<PairState>(),
    ),
    spec(
        GROUP_HISTORY,
        binding::PAIR_STATE,
        "pair_state",
        Access::ReadWrite,
        size_of::<PairState>(),
    ),
    spec(
        GROUP_HISTORY,
        binding::WALL_CUR,
        "wall_cur",
        Access::ReadWrite,
        size_of::<WallState>(),
    ),
    spec(
        GROUP_HISTORY,
        binding::WALL_PREV,
        "wall_prev",
        Access::ReadOnly,
        size_of::<WallState>(),
    ),
    spec(
        GROUP_HISTORY,
        binding::WARM_SCRATCH,
        "warm_scratch",
        Access::ReadWrite,
        size_of::<PairWarm>(),
    ),
    spec(
        GROUP_HISTORY,
        binding::WARM_STATE,
        "warm_state",
        Access::ReadWrite,
        size_of::<PairWarm>(),
    ),
    spec(
        GROUP_STEP,
        binding::STEP_INFO,
        "step_info",
        Access::UniformDynamic,
        size_of::<StepInfo>(),
    ),
];

/// The binding of `rebuild_decide` beside the engine's (`shaders/list_rebuild.wgsl`).
pub const REBUILD_BINDINGS: &[BindingSpec] = &[spec(
    GROUP_REBUILD,
    binding::REBUILD_DISPATCH,
    "rebuild_dispatch",
    Access::ReadWrite,
    super::list_rebuild::DISPATCH_BYTES as usize,
)];

/// The bindings of the contact probe (`shaders/probe.wgsl`).
pub const PROBE_BINDINGS: &[BindingSpec] = &[
    spec(
        0,
        binding::PROBE_CASES,
        "probe_cases",
        Access::ReadOnly,
        size_of::<ProbeCase>(),
    ),
    spec(
        0,
        binding::PROBE_RESULTS,
        "probe_results",
        Access::ReadWrite,
        size_of::<ContactGeom>(),
    ),
];

/// Storage buffers the engine binds per shader stage (a device must offer at least this many).
pub fn storage_bindings() -> u32 {
    ENGINE_BINDINGS
        .iter()
        .chain(REBUILD_BINDINGS)
        .filter(|b| matches!(b.access, Access::ReadOnly | Access::ReadWrite))
        .count() as u32
}

fn layout_entry(b: &BindingSpec) -> wgpu::BindGroupLayoutEntry {
    let ty = match b.access {
        Access::Uniform | Access::UniformDynamic => wgpu::BufferBindingType::Uniform,
        Access::ReadOnly => wgpu::BufferBindingType::Storage { read_only: true },
        Access::ReadWrite => wgpu::BufferBindingType::Storage { read_only: false },
    };
    wgpu::BindGroupLayoutEntry {
        binding: b.binding,
        visibility: wgpu::ShaderStages::COMPUTE,
        ty: wgpu::BindingType::Buffer {
            ty,
            has_dynamic_offset: b.access == Access::UniformDynamic,
            min_binding_size: NonZeroU64::new(b.min_size),
        },
        count: None,
    }
}

pub fn bind_group_layout(
    device: &wgpu::Device,
    table: &[BindingSpec],
    group: u32,
    label: &str,
) -> wgpu::BindGroupLayout {
    let entries: Vec<_> = table
        .iter()
        .filter(|b| b.group == group)
        .map(layout_entry)
        .collect();
    device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some(label),
        entries: &entries,
    })
}

/// Compiles `kernel` for `spec` against `layout`, with wgpu's validation errors returned.
pub fn compute_pipeline(
    device: &wgpu::Device,
    layout: &wgpu::PipelineLayout,
    kernel: Kernel,
    specialization: &Specialization,
) -> Result<wgpu::ComputePipeline> {
    compile_compute(
        device,
        kernel.entry_point(),
        kernel_source(kernel, specialization.variant),
        Some(layout),
        &specialization.constants(),
    )
}

/// Compiles the WGSL `source`'s entry point `entry` into a pipeline (`layout` `None`: derived
/// from the shader), with its override constants. Validation errors (naga, wgpu) and
/// internal ones (the driver's own compiler failing) are caught here with the entry point's
/// name rather than surfacing later as uncaptured.
pub fn compile_compute(
    device: &wgpu::Device,
    entry: &str,
    source: String,
    layout: Option<&wgpu::PipelineLayout>,
    constants: &[(&str, f64)],
) -> Result<wgpu::ComputePipeline> {
    let validation = device.push_error_scope(wgpu::ErrorFilter::Validation);
    let internal = device.push_error_scope(wgpu::ErrorFilter::Internal);
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some(entry),
        source: wgpu::ShaderSource::Wgsl(source.into()),
    });
    let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some(entry),
        layout,
        module: &module,
        entry_point: Some(entry),
        compilation_options: wgpu::PipelineCompilationOptions {
            constants,
            zero_initialize_workgroup_memory: true,
        },
        cache: None,
    });
    // Scopes pop innermost first.
    let internal = pollster::block_on(internal.pop());
    let validation = pollster::block_on(validation.pop());
    if let Some(e) = validation.or(internal) {
        return Err(Error::Gpu(format!("pipeline {entry} failed to build: {e}")));
    }
    Ok(pipeline)
}

/// The engine's layouts and one pipeline per kernel.
pub struct EnginePipelines {
    pub state_layout: wgpu::BindGroupLayout,
    pub history_layout: wgpu::BindGroupLayout,
    pub step_layout: wgpu::BindGroupLayout,
    pub rebuild_layout: wgpu::BindGroupLayout,
    pub pipeline_layout: wgpu::PipelineLayout,
    pub pipelines: HashMap<Kernel, wgpu::ComputePipeline>,
    pub specialization: Specialization,
}

impl EnginePipelines {
    pub fn new(device: &wgpu::Device, specialization: Specialization) -> Result<Self> {
        let state_layout = bind_group_layout(device, ENGINE_BINDINGS, GROUP_STATE, "state");
        let history_layout = bind_group_layout(device, ENGINE_BINDINGS, GROUP_HISTORY, "history");
        let step_layout = bind_group_layout(device, ENGINE_BINDINGS, GROUP_STEP, "step");
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("engine"),
            bind_group_layouts: &[
                Some(&state_layout),
                Some(&history_layout),
                Some(&step_layout),
            ],
            immediate_size: 0,
        });
        let rebuild_layout = bind_group_layout(device, REBUILD_BINDINGS, GROUP_REBUILD, "rebuild");
        let decide_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("rebuild_decide"),
            bind_group_layouts: &[
                Some(&state_layout),
                Some(&history_layout),
                Some(&step_layout),
                Some(&rebuild_layout),
            ],
            immediate_size: 0,
        });
        let mut pipelines = HashMap::new();
        for kernel in Kernel::ENGINE {
            let layout = if kernel == Kernel::RebuildDecide {
                &decide_layout
            } else {
                &pipeline_layout
            };
            pipelines.insert(
                kernel,
                compute_pipeline(device, layout, kernel, &specialization)?,
            );
        }
        Ok(Self {
            state_layout,
            history_layout,
            step_layout,
            rebuild_layout,
            pipeline_layout,
            pipelines,
            specialization,
        })
    }

    pub fn get(&self, kernel: Kernel) -> &wgpu::ComputePipeline {
        &self.pipelines[&kernel]
    }
}
