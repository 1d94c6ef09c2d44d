//! The GPU engine: the whole time step in WGSL (wgpu 30), mirroring the f64 CPU reference
//! ([`crate::cpu`]) kernel for kernel, in f32 with integer-anchored positions.
//!
//! - [`device`]: adapter choice (hardware, else the software adapter), real limits, listing.
//! - [`layout`]: Pod mirrors of `shaders/common/types.wgsl`.
//! - [`shaders`]: WGSL sources, module assembly, scene specialisation.
//! - [`pipelines`]: the binding table, explicit layouts, pipelines.
//! - [`buffers`]: sizes (checked against the limits), creation, read-back.
//! - [`passes`]: recording of steps.
//! - [`anchor`]: positions as integer quanta plus an f32 remainder (the precision scheme).
//! - [`probe`]: contact geometry of independent cases through the WGSL kernel.
//! - [`precision`]: the self-test every device passes before use (and the Metal refusal).
//!
//! - [`list_rebuild`]: the neighbour skin, decided on the device.
//!
//! Determinism without float atomics: lists sorted by partner id, each pair's force computed
//! once by the lower id, which sums its owned pairs in partner order; the gather goes on from
//! that sum with the partners below, ascending (the CPU's order), then the walls in wall
//! order; integer atomics
//! only for counters and the record allocation, whose order nothing depends on. Runs repeat bit
//! for bit on one adapter and the two sides of a contact receive exactly negated f32 forces.
//! No kernel has every thread touch one atomic word: the halt check is read once per workgroup
//! (`workgroup_halted`), the contact kernels' tallies are summed in workgroup memory and
//! added once per workgroup (`flush_workgroup_tally`, shaders/common/bindings.wgsl), and so is
//! the skin's rebuild vote (`kick_drift`), since same-address atomics from every thread
//! serialise on hardware GPUs.
//!
//! Storage (docs/ENGINES.md, "GPU pair records"): per particle its records (`Particle` 144 B,
//! which indexes its `Body` in the table of the scene's distinct bodies, [`bodies`]; the
//! contact law's velocities are computed from it where needed, not stored), hash and build
//! bookkeeping (about 60 B), a list of partner ids
//! (4 B per slot, `neighbour_capacity` slots; after a build the partners below a particle are
//! replaced by their pair records, pair_search.wgsl), and a pool of pair records,
//! one per owned pair, [`default_pair_records`] per particle (a dense packing's mean with
//! margin; every list full, `ceil(capacity / 2)`, for small scenes): `PairState` 20 B and
//! `PairForce` 32 (packed, no padding), and with ellipsoids `PairWarm` 24 and `PairContact` 28
//! (52 B spheres, whose contact point and normal the host derives from the centres; 104 B
//! ellipsoids; the owner's own load summed per particle, `OwnLoad` 24 B; histories in place,
//! carried at a build through the memory of the loads:
//! shaders/common/bindings.wgsl); and a pool of wall contact slots for
//! the particles near a wall ([`wall_pool`]; `WallForce` 60 B, `WallState` 44 twice, per
//! slot).

pub mod anchor;
pub mod bodies;
pub mod buffers;
pub mod device;
pub mod footprint;
pub mod layout;
pub mod list_rebuild;
pub mod pacing;
pub mod passes;
pub mod pipelines;
pub mod precision;
pub mod probe;
pub mod record_pool;
pub mod shaders;
pub mod traffic;
pub mod wall_pool;

use crate::contact::geometry::WarmPoint;
use crate::contact::OverlapDefinition;
use crate::contact::PairWarmStart;
use crate::cpu::broadphase::GridSpec;
use crate::engine::{
    Discharge, Engine, EngineSetup, EngineState, MomentumFrame, PairHistory, PairLoad, SolverStats,
    Wall as SceneWall, WallLoad, WallSpec,
};
use crate::error::{Error, Result};
use crate::shape::Ellipsoid;
use anchor::{dquat, dvec3, quat4, vec4, Quantum};
use buffers::{map_read, read_pod, Sizes};
pub use device::{
    find_hardware, is_hardware, list_adapters, AdapterSearch, AdapterSummary, GpuContext,
};
use glam::{DQuat, DVec3};
use layout::*;
pub use list_rebuild::ListRebuild;
use passes::{Rebuild, StepShape};
use pipelines::{binding, EnginePipelines};
use shaders::{ShapeVariant, Specialization};
use std::mem::{offset_of, size_of};
use std::sync::Arc;

/// Steps recorded into one command buffer; a submit holds as many command buffers as its
/// steps need (gpu::pacing sets those). 16: a submit of 256 steps is 16 command buffers, and
/// recording one costs a few microseconds against the steps' tens of microseconds each.
const STEPS_PER_COMMAND_BUFFER: u32 = 16;

/// GPU-specific settings; the physics comes from [`EngineSetup`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GpuOptions {
    /// Candidate partners (bounding spheres within the skin) per particle. `None`: from the
    /// shapes and the skin, see [`default_neighbour_capacity`]. A build that needs more stops
    /// the run with an error.
    pub neighbour_capacity: Option<u32>,
    /// Pair records per particle in the pool that each list build allocates from. `None`:
    /// [`default_pair_records`]. A build that needs more stops the run with an error.
    pub pair_records: Option<u32>,
    /// Wall contact slots in the pool that each list build hands out to the particles near a
    /// wall. `None`: [`wall_pool::default_wall_slots`]. A build that needs more stops the run.
    pub wall_slots: Option<u64>,
    /// Neighbour skin (m): the lists hold the bounding spheres within it and are rebuilt when
    /// a particle has moved about half of it (docs/ENGINES.md, "GPU neighbour skin"). `None`:
    /// the CPU engine's default, [`crate::cpu::default_skin`]. It changes speed and memory,
    /// never results.
    pub skin: Option<f64>,
    /// When the lists are rebuilt: by the skin (the default) or at every step.
    pub list_rebuild: ListRebuild,
    /// Threads per workgroup of the per-particle kernels. 64: a multiple of every vendor's
    /// SIMD width (32 NVIDIA, 64 AMD, 8 lavapipe) that keeps occupancy high for small N.
    pub workgroup_size: u32,
    /// Newton stops at |dx| <= tolerance x the bounding radius. 1e-5 (about 84 f32 eps): the
    /// rounding floor of the step is a few eps times the Hessian's condition number (up to ~25
    /// at aspect ratio 5), and quadratic convergence leaves the point at that floor after a step
    /// of this size.
    pub newton_tolerance: f32,
    /// `| |u| - 1 |` at which the secular cold start hands over to the Newton polish
    /// (the CPU's 1e-13 is ~450 f64 eps; 1e-5 is ~84 f32 eps).
    pub secular_tolerance: f32,
    /// Iteration caps; `None`: the setup's [`crate::contact::geometry::SolverSettings`] caps,
    /// the same as the CPU reference.
    pub max_newton_iterations: Option<u32>,
    pub max_secular_iterations: Option<u32>,
    /// The most steps one submit holds (the per-step uniform is sized for it). 256: enough to
    /// amortise the submit and status read-back where steps take microseconds.
    pub steps_per_submit: u32,
    /// The wall time one submit aims at: the steps of the next submit follow the last one's
    /// measured time (gpu::pacing), so that no submit nears a desktop driver's watchdog limit
    /// (Windows' TDR: 2 s) whatever N and the adapter. `None`: every submit holds
    /// `steps_per_submit` steps (the trajectory is the same bit for bit either way).
    pub submit_target: Option<std::time::Duration>,
    /// How sphere contacts are computed; anything but the default exists to measure what the
    /// specialisation gains (`ellipdem bench --specialisation`).
    pub sphere_path: SpherePath,
    /// Test only, 0 in every run: an absolute error added to each half-angle sine and cosine
    /// of the rotation, standing in for a real GPU's hardware sin/cos (about 1e-6; WGSL
    /// promises only 2^-11) on lavapipe, whose sin/cos are accurate (tests/gpu_rotation.rs).
    pub test_trig_error: f32,
}

/// The code path of sphere contacts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SpherePath {
    /// A scene of spheres only gets the sphere pipelines: closed forms, no deepest-point code.
    #[default]
    Specialised,
    /// The general ellipsoid pipelines, whose sphere contacts still take the closed forms at run
    /// time (a branch on `Body::is_sphere`): what the specialisation saves in code alone.
    General,
    /// The general pipelines with every body treated as an ellipsoid: spheres (AR = 1) solved by
    /// the deepest-point Newton like any other shape.
    Newton,
}

impl GpuOptions {
    /// What every pipeline of a scene with `shapes` shares: the shape variant, the position
    /// quantum, the overlap definition and the solver settings (caps from `solver` unless set
    /// here). Scene capacities and wall kinds start empty: one neighbour slot, no skin (a build
    /// at every step), no walls, no rolling friction.
    pub fn specialization(
        &self,
        shapes: &[Ellipsoid],
        quantum: Quantum,
        overlap: OverlapDefinition,
        solver: &crate::contact::geometry::SolverSettings,
    ) -> Specialization {
        Specialization {
            variant: if self.sphere_path == SpherePath::Specialised
                && shapes.iter().all(|s| s.is_sphere())
            {
                ShapeVariant::Spheres
            } else {
                ShapeVariant::Ellipsoids
            },
            workgroup_size: self.workgroup_size,
            quantum: quantum.size(),
            neighbour_capacity: 1,
            skin: 0.0,
            skin_trigger: 0.0,
            rebuild_every_step: true,
            has_rolling: false,
            has_plane: false,
            has_cylinder: false,
            has_plate: false,
            overlap_definition: match overlap {
                OverlapDefinition::Projected => OVERLAP_PROJECTED,
                OverlapDefinition::DeepestDistance => OVERLAP_DEEPEST_DISTANCE,
            },
            newton_tolerance: self.newton_tolerance,
            max_newton_iterations: self
                .max_newton_iterations
                .unwrap_or(solver.max_newton_iterations),
            secular_tolerance: self.secular_tolerance,
            max_secular_iterations: self
                .max_secular_iterations
                .unwrap_or(solver.max_secular_iterations),
            max_overlap_fraction: crate::cpu::MAX_OVERLAP_FRACTION,
            test_trig_error: self.test_trig_error,
        }
    }
}

/// `specialization` with the wall kinds of `walls` present (the others compile away).
fn with_walls(specialization: Specialization, walls: &[WallSpec]) -> Specialization {
    let has = |f: fn(&SceneWall) -> bool| walls.iter().any(|w| f(&w.wall));
    Specialization {
        has_plane: has(|w| matches!(w, SceneWall::Plane(_))),
        has_cylinder: has(|w| matches!(w, SceneWall::Cylinder(_))),
        has_plate: has(|w| matches!(w, SceneWall::Plate(_))),
        ..specialization
    }
}

impl Default for GpuOptions {
    fn default() -> Self {
        Self {
            neighbour_capacity: None,
            pair_records: None,
            wall_slots: None,
            skin: None,
            list_rebuild: ListRebuild::Skin,
            workgroup_size: 64,
            newton_tolerance: 1e-5,
            secular_tolerance: 1e-5,
            max_newton_iterations: None,
            max_secular_iterations: None,
            steps_per_submit: 256,
            submit_target: Some(pacing::DEFAULT_TARGET),
            sphere_path: SpherePath::Specialised,
            test_trig_error: 0.0,
        }
    }
}

/// Candidate capacity for a set of shapes and a neighbour skin: twice the candidates a build
/// keeps for a particle in a dense random packing ([`record_pool::dense_kept_candidates`]),
/// which covers a single particle's fluctuations about that mean, and at least 16 (12
/// touching equal spheres plus margin). A list holds only what the build keeps: bounding
/// spheres within reach and skin, less the pairs with an ellipsoid separated beyond the
/// orientation margin (`shaders/pair_search.wgsl`). So spheres keep every bounding sphere
/// in reach, `0.7 (r_b + r_b,max + skin)^3 / (a1 a2 a3)_min` of them, and elongated bodies
/// about half. With the default skin (0.2 d_v): 20 for spheres, 30 at aspect ratio 0.5, 35
/// at 2 and 121 at 5 (the bounding-sphere count alone gives 35, 64 and 342).
pub fn default_neighbour_capacity(shapes: &[Ellipsoid], skin: f64) -> u32 {
    ((2.0 * record_pool::dense_kept_candidates(shapes, skin)).ceil() as u32).clamp(16, 1024)
}

/// Scenes up to this many particles get a record pool for every list full: there a cluster can
/// hold every particle, so the mean says nothing.
pub const SMALL_SCENE_PARTICLES: usize = 1024;

/// Pair records per particle in the pool (docs/ENGINES.md, "GPU pair records"). Records are
/// allocated per build for the owned pairs, half the list entries, so the pool needs the mean
/// count, not every list full: the lists' capacity doubles the dense-packing estimate for the
/// fluctuations of single particles, which average out over a pool of many. The pool holds 1.5
/// times the owned pairs of the candidates a build keeps in a dense random packing
/// ([`record_pool::dense_kept_candidates`]: the bounding-sphere count for spheres, fewer for
/// ellipsoids, whose pairs separated beyond the orientation margin are left out), taken as at
/// least 12 candidates (the touching neighbours of a sphere); never more than every list full
/// (`ceil(capacity / 2)`), which small scenes get ([`SMALL_SCENE_PARTICLES`]). A build that
/// needs more stops the run and names the count (`gpu.pair_records`).
pub fn default_pair_records(shapes: &[Ellipsoid], skin: f64, capacity: u32, n: usize) -> u32 {
    let every_list_full = capacity.div_ceil(2);
    if n <= SMALL_SCENE_PARTICLES {
        return every_list_full;
    }
    let kept = record_pool::dense_kept_candidates(shapes, skin);
    let mean = (0.75 * kept.max(12.0)).ceil() as u32;
    mean.clamp(1, every_list_full)
}

/// `direction` along a coordinate axis exactly: its index, else `AXIS_NONE`.
fn aligned_axis(direction: DVec3) -> u32 {
    let d = direction.to_array();
    for k in 0..3 {
        if d[k].abs() == 1.0 && d[(k + 1) % 3] == 0.0 && d[(k + 2) % 3] == 0.0 {
            return k as u32;
        }
    }
    AXIS_NONE
}

fn contact_params(p: &crate::contact::law::PairParams) -> ContactParams {
    ContactParams {
        effective_modulus: p.effective_modulus as f32,
        sliding_friction: p.sliding_friction as f32,
        rolling_friction: p.rolling_friction as f32,
        normal_damping: p.normal_damping as f32,
        tangential_damping: p.tangential_damping as f32,
        poisson_ratio: p.poisson_ratio as f32,
        _pad0: 0,
        _pad1: 0,
    }
}

/// The GPU mirror of a scene wall, with the contact slots a particle near it takes.
pub fn wall_record(quantum: &Quantum, spec: &WallSpec) -> Wall {
    let (kind, point, direction, radius) = match &spec.wall {
        SceneWall::Plane(p) => (WALL_PLANE, p.point, p.normal, 0.0),
        SceneWall::Cylinder(c) => (WALL_CYLINDER, c.axis_point, c.axis, c.radius),
        SceneWall::Plate(p) => (WALL_PLATE, p.center, p.normal, p.orifice_radius),
    };
    let (anchor, anchor_rem) = quantum.split_vec(point);
    let (radius_quanta, radius_rem) = quantum.split(radius);
    Wall {
        kind,
        slots: wall_pool::slots_of(&spec.wall),
        aligned_axis: aligned_axis(direction),
        _pad0: 0,
        anchor,
        anchor_rem,
        direction: vec4(direction, 0.0),
        radius_quanta,
        radius_rem,
        radius: radius as f32,
        _pad1: 0,
        params: contact_params(&spec.params),
    }
}

/// The static GPU record of a particle's shape and mass.
pub fn body_record(quantum: &Quantum, shape: &Ellipsoid, mass: f64) -> Body {
    let inertia = shape.principal_inertia(mass);
    let (radius_quanta, radius_rem) = quantum.split(shape.semi_axes.x);
    Body {
        semi_axes: vec4(shape.semi_axes, shape.bounding_radius() as f32),
        inertia_inv_mass: vec4(inertia, (1.0 / mass) as f32),
        radius_quanta,
        radius_rem,
        is_sphere: shape.is_sphere() as u32,
        min_semi_axis: shape.semi_axes.min_element() as f32,
    }
}

/// Events read back in whatever order the device's atomics gave them, sorted as the CPU
/// engine reports them: by step, then particle id.
fn in_step_order(mut events: Vec<Discharge>) -> Vec<Discharge> {
    events.sort_by_key(|e| (e.step, e.particle));
    events
}

/// A record's body-frame angular momentum, its two parts joined (exact in f64).
fn momentum_of(p: &Particle) -> DVec3 {
    anchor::join_momentum(p.momentum, p.momentum_fine)
}

/// A particle's dynamic record at a pose and motion.
pub fn particle_record(
    quantum: &Quantum,
    position: DVec3,
    orientation: DQuat,
    velocity: DVec3,
    momentum: DVec3,
    generation: u32,
) -> Particle {
    let (anchor, offset) = quantum.split_vec(position);
    let (momentum, momentum_fine) = anchor::split_momentum(momentum);
    Particle {
        anchor,
        offset,
        velocity: vec4(velocity, 0.0),
        orientation: quat4(orientation),
        momentum,
        momentum_fine,
        force: [0.0; 4],
        torque: [0.0; 4],
        in_play: 1,
        generation,
        wall_mask: 0,
        body: 0,
    }
}

/// Steps one profile may cover: 12 timestamp queries per step within wgpu's 4096 per set.
pub const MAX_PROFILED_STEPS: u32 = 256;

/// The timestamp queries of a profiled run and their read-back.
struct Profiler {
    queries: wgpu::QuerySet,
    resolve: wgpu::Buffer,
    staging: wgpu::Buffer,
}

/// GPU time by stage (passes::Stage, by name): the median over `steps` profiled steps of one
/// step's time in that stage (s).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct StageProfile {
    pub steps: u32,
    pub seconds_per_step: Vec<(&'static str, f64)>,
}

fn whole(b: &wgpu::Buffer) -> wgpu::BindingResource<'_> {
    b.as_entire_binding()
}

pub struct GpuEngine {
    context: Arc<GpuContext>,
    options: GpuOptions,
    quantum: Quantum,
    n: usize,
    capacity: u32,
    /// What the buffer sizes were made from (the pair records among them).
    sizes: Sizes,
    /// The most pair records a build has used (`Status::records_peak`).
    records_peak: u32,
    /// The most wall slots a build has used (`Status::wall_slots_peak`).
    wall_slots_peak: u32,
    dt: f64,
    mass: Vec<f64>,
    inertia: Vec<DVec3>,
    /// Smallest semi-axis of each particle (m), for overlap reports.
    min_semi_axis: Vec<f64>,
    particle_params: crate::contact::law::PairParams,
    generation: Vec<u32>,
    /// Each particle's entry in the body table (`Particle::body`, gpu::bodies).
    body_of: Vec<u32>,
    scene_walls: Vec<WallSpec>,
    walls: wall_pool::WallResources,
    grid: GridSpec,
    /// Steps of the next submit (from the last one's measured time).
    pacing: pacing::SubmitPacing,
    cells: u64,
    events_capacity: u64,
    step_stride: u64,
    specialization: Specialization,
    /// Whether the next submit must start with a list build (the host placed particles or
    /// restored a state, or no list exists yet).
    force_rebuild: bool,
    /// Neighbour-list builds so far.
    builds: u64,
    pipelines: EnginePipelines,
    // Buffers of group 0 (state), by binding.
    params: wgpu::Buffer,
    wall_uniform: wgpu::Buffer,
    chunk: wgpu::Buffer,
    bodies: wgpu::Buffer,
    particles: wgpu::Buffer,
    cell_rank: wgpu::Buffer,
    cell_counts: wgpu::Buffer,
    cell_start: wgpu::Buffer,
    block_sums: wgpu::Buffer,
    sorted_ids: wgpu::Buffer,
    neighbours: wgpu::Buffer,
    neighbour_count: wgpu::Buffer,
    pair_force: wgpu::Buffer,
    /// Each particle's force and torque from the pairs it owns (shaders/contact_pairs.wgsl).
    own_load: wgpu::Buffer,
    status: wgpu::Buffer,
    discharge: wgpu::Buffer,
    build_anchor: wgpu::Buffer,
    build_orientation: wgpu::Buffer,
    record_range: wgpu::Buffer,
    previous_range: wgpu::Buffer,
    rebuild_dispatch: wgpu::Buffer,
    rebuild_group: wgpu::BindGroup,
    /// Pair histories, one per record, updated in place (a build carries them through
    /// `pair_contact`'s memory: shaders/common/bindings.wgsl).
    pair_state: wgpu::Buffer,
    /// Warm starts beside `pair_state` (a placeholder in sphere scenes), carried through
    /// `pair_force`'s memory.
    warm_state: wgpu::Buffer,
    pair_contact: wgpu::Buffer,
    status_staging: wgpu::Buffer,
    step_info: wgpu::Buffer,
    state_group: wgpu::BindGroup,
    history_groups: [wgpu::BindGroup; 2],
    step_group: wgpu::BindGroup,
    /// Wall history buffer the next step reads (`walls.state[parity]`).
    parity: usize,
    step: u64,
    stats: SolverStats,
    /// Events read from the device but not yet taken.
    pending_events: Vec<Discharge>,
    /// Escapes read back (`EVENT_ESCAPED`), not yet taken.
    pending_escapes: Vec<Discharge>,
    /// Events in the device log.
    device_events: u64,
    /// The last step whose state was read back (for the device-loss message).
    last_read: Option<u64>,
    /// Whether the particles' forces are those of the current positions. The first step
    /// computes them (the priming evaluation), so particles removed before it never interact,
    /// as on the CPU (engine::Engine).
    forces_ready: bool,
}

/// The setup's counts and the options' workgroup size against what the GPU engine can run.
fn check_setup(setup: &EngineSetup, context: &GpuContext, options: &GpuOptions) -> Result<()> {
    if setup.particles.is_empty() {
        return Err(Error::config("particles", 0, "at least one particle"));
    }
    if setup.walls.len() > MAX_WALLS as usize {
        return Err(Error::config(
            "walls",
            setup.walls.len(),
            format!("at most {MAX_WALLS} walls on the GPU engine"),
        ));
    }
    if !(options.workgroup_size >= 1
        && options.workgroup_size <= context.limits.max_compute_invocations_per_workgroup
        && options.workgroup_size <= context.limits.max_compute_workgroup_size_x)
    {
        return Err(Error::config(
            "workgroup_size",
            options.workgroup_size,
            format!(
                "1 to {} (the adapter's max_compute_invocations_per_workgroup)",
                context.limits.max_compute_invocations_per_workgroup
            ),
        ));
    }
    Ok(())
}

/// The list capacity, pair records per particle and wall slots: the options' where set, the
/// defaults for the shapes and the skin otherwise; none may be 0.
fn pool_sizes(
    setup: &EngineSetup,
    options: &GpuOptions,
    shapes: &[Ellipsoid],
    skin: f64,
) -> Result<(u32, u32, u64)> {
    let n = setup.particles.len();
    let capacity = options
        .neighbour_capacity
        .unwrap_or_else(|| default_neighbour_capacity(shapes, skin));
    if capacity == 0 {
        return Err(Error::config("neighbour_capacity", 0, "at least 1"));
    }
    let pair_records = options
        .pair_records
        .unwrap_or_else(|| default_pair_records(shapes, skin, capacity, n));
    if pair_records == 0 {
        return Err(Error::config("pair_records", 0, "at least 1"));
    }
    let wall_slots = options
        .wall_slots
        .unwrap_or_else(|| wall_pool::default_wall_slots(setup, skin));
    if wall_slots == 0 {
        return Err(Error::config("wall_slots", 0, "at least 1"));
    }
    Ok((capacity, pair_records, wall_slots))
}

/// The scene's uniform parameters: gravity and dt, the anchored grid and sink, the counts and
/// the particles' contact law.
fn sim_params(setup: &EngineSetup, quantum: &Quantum, grid: &GridSpec, sizes: &Sizes) -> SimParams {
    let (sink_quanta, sink_rem) = quantum.split(setup.sink_height.unwrap_or(0.0));
    let (origin, origin_rem) = quantum.split_vec(grid.origin);
    SimParams {
        gravity_dt: [
            setup.gravity.x as f32,
            setup.gravity.y as f32,
            setup.gravity.z as f32,
            setup.dt as f32,
        ],
        grid_origin: origin,
        grid_origin_rem: [
            origin_rem[0],
            origin_rem[1],
            origin_rem[2],
            (1.0 / grid.cell_size) as f32,
        ],
        grid_dims: [grid.dims[0], grid.dims[1], grid.dims[2], sizes.cells as u32],
        sink_quanta,
        sink_rem,
        has_sink: setup.sink_height.is_some() as u32,
        n_particles: setup.particles.len() as u32,
        n_walls: setup.walls.len() as u32,
        scan_blocks: sizes.scan_blocks() as u32,
        events_capacity: sizes.events_capacity as u32,
        _pad0: 0,
        particle_params: contact_params(&setup.particle_params),
    }
}

/// The particles' device records at the start: anchored positions, unit orientations and
/// body-frame angular momenta `I (q^-1 omega)`, each pointing at its body in the table.
fn particle_records(
    setup: &EngineSetup,
    quantum: &Quantum,
    inertia: &[DVec3],
    body_of: &[u32],
) -> Vec<Particle> {
    setup
        .particles
        .iter()
        .zip(inertia)
        .zip(body_of)
        .map(|((p, i), &body)| {
            let q = p.orientation.normalize();
            Particle {
                body,
                ..particle_record(
                    quantum,
                    p.position,
                    q,
                    p.velocity,
                    (q.inverse() * p.angular_velocity) * *i,
                    0,
                )
            }
        })
        .collect()
}

/// The per-step uniforms of a submit, `step_stride` bytes apart: steps 0 to
/// `steps_per_submit - 1`, then the priming evaluation's (`initial`).
fn step_infos(step_stride: u64, steps_per_submit: u64) -> Vec<u8> {
    let mut infos = vec![0u8; (step_stride * (steps_per_submit + 1)) as usize];
    for k in 0..=steps_per_submit {
        let info = StepInfo {
            step: if k == steps_per_submit { 0 } else { k as u32 },
            initial: (k == steps_per_submit) as u32,
            _pad0: 0,
            _pad1: 0,
        };
        let at = (k * step_stride) as usize;
        infos[at..at + size_of::<StepInfo>()].copy_from_slice(bytemuck::bytes_of(&info));
    }
    infos
}

/// What a GPU engine is built from, checked against the setup and the adapter before any
/// buffer exists: the position quantum, the grid, the pools and the buffer sizes, the body
/// table, and the pipelines' specialization.
struct ScenePlan {
    quantum: Quantum,
    grid: GridSpec,
    cells: u64,
    capacity: u32,
    events_capacity: u64,
    mass: Vec<f64>,
    inertia: Vec<DVec3>,
    min_semi_axis: Vec<f64>,
    body_table: Vec<Body>,
    body_of: Vec<u32>,
    sizes: Sizes,
    specialization: Specialization,
    /// Bytes between the per-step uniforms of a submit, and the steps a submit holds at most.
    step_stride: u64,
    steps_per_submit: u64,
    /// The device bytes of every buffer (gpu::footprint), checked against the machine.
    estimate: u64,
}

impl ScenePlan {
    fn new(setup: &EngineSetup, context: &GpuContext, options: &GpuOptions) -> Result<Self> {
        check_setup(setup, context, options)?;
        let n = setup.particles.len();
        let shapes: Vec<Ellipsoid> = setup.particles.iter().map(|p| p.shape).collect();
        let largest = shapes
            .iter()
            .map(|s| s.bounding_radius())
            .fold(0.0, f64::max);
        let quantum = Quantum::for_diameter(2.0 * largest);
        for (i, p) in setup.particles.iter().enumerate() {
            quantum.check_range(&format!("particles[{i}].position"), p.position)?;
        }
        quantum.check_range("domain_min", setup.domain_min)?;
        quantum.check_range("domain_max", setup.domain_max)?;
        let skin = crate::cpu::resolve_skin(setup, options.skin)?;
        // The same grid as the CPU reference (cpu::CpuEngine::new): cells as wide as the
        // largest reach with the skin.
        let grid = GridSpec::covering(
            setup.domain_min,
            setup.domain_max,
            (2.0 * largest + skin).max(f64::MIN_POSITIVE),
            (4 * n as u64).max(64),
        );
        let cells = grid.cell_count() as u64;
        let (capacity, pair_records, wall_slots) = pool_sizes(setup, options, &shapes, skin)?;
        let events_capacity = 2 * n as u64;
        let base = options.specialization(&shapes, quantum, setup.overlap, &setup.solver);
        let (mass, inertia) = setup.mass_properties();
        let body_records: Vec<Body> = shapes
            .iter()
            .zip(&mass)
            .map(|(s, &m)| {
                let mut body = body_record(&quantum, s, m);
                if options.sphere_path == SpherePath::Newton {
                    body.is_sphere = 0;
                }
                body
            })
            .collect();
        let (body_table, body_of) = bodies::body_table(&body_records);
        let sizes = Sizes {
            particles: n as u64,
            cells,
            neighbour_capacity: capacity as u64,
            pair_records: pair_records as u64,
            wall_slots,
            events_capacity,
            warm_starts: base.variant == ShapeVariant::Ellipsoids,
            body_types: body_table.len() as u64,
        };
        let limits = &context.limits;
        if limits.max_storage_buffers_per_shader_stage < pipelines::storage_bindings() {
            return Err(Error::Gpu(format!(
                "the adapter {} offers max_storage_buffers_per_shader_stage = {}, the engine binds {}",
                context.describe(),
                limits.max_storage_buffers_per_shader_stage,
                pipelines::storage_bindings()
            )));
        }
        sizes.check(limits)?;
        let skin_trigger = list_rebuild::skin_trigger(skin, quantum.size());
        let specialization = with_walls(
            Specialization {
                neighbour_capacity: capacity,
                skin,
                skin_trigger,
                rebuild_every_step: options.list_rebuild == ListRebuild::EveryStep
                    || skin_trigger <= 0.0,
                has_rolling: setup.particle_params.rolling_friction > 0.0
                    || setup.walls.iter().any(|w| w.params.rolling_friction > 0.0),
                ..base
            },
            &setup.walls,
        );
        let step_stride = (size_of::<StepInfo>() as u64)
            .next_multiple_of(limits.min_uniform_buffer_offset_alignment as u64);
        let steps_per_submit = options.steps_per_submit.max(1) as u64;
        // Before any allocation: the scene's memory against what the machine has
        // (docs/ENGINES.md, "GPU pair records", for what each buffer holds).
        let estimate = footprint::device_bytes(&sizes, steps_per_submit, step_stride);
        footprint::check_memory(
            n as u64,
            estimate,
            context.info.device_type == wgpu::DeviceType::Cpu,
            crate::cpu::footprint::available_bytes(),
        )?;
        Ok(Self {
            quantum,
            grid,
            cells,
            capacity,
            events_capacity,
            mass,
            inertia,
            min_semi_axis: shapes.iter().map(|s| s.semi_axes.min_element()).collect(),
            body_table,
            body_of,
            sizes,
            specialization,
            step_stride,
            steps_per_submit,
            estimate,
        })
    }
}

/// The errors the buffers' creation raised, popped from their scopes (innermost, out of
/// memory, first): a validation error (a limit the size check missed) as such, an
/// out-of-memory error with the scene's estimate (gpu::footprint).
fn buffer_creation_result(
    context: &GpuContext,
    validation: wgpu::ErrorScopeGuard,
    out_of_memory: wgpu::ErrorScopeGuard,
    particles: u64,
    estimate: u64,
) -> Result<()> {
    let out_of_memory = pollster::block_on(out_of_memory.pop());
    if let Some(e) = pollster::block_on(validation.pop()) {
        return Err(Error::Gpu(format!(
            "creating the engine's buffers on {} failed: {e}",
            context.describe()
        )));
    }
    match out_of_memory {
        Some(e) => Err(footprint::allocation_error(
            particles,
            estimate,
            &context.describe(),
            &e.to_string(),
        )),
        None => Ok(()),
    }
}

/// The bind group of the per-step uniform (group 2), one StepInfo at a dynamic offset.
fn step_bind_group(
    device: &wgpu::Device,
    pipelines: &EnginePipelines,
    step_info: &wgpu::Buffer,
) -> wgpu::BindGroup {
    device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("step"),
        layout: &pipelines.step_layout,
        entries: &[wgpu::BindGroupEntry {
            binding: binding::STEP_INFO,
            resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                buffer: step_info,
                offset: 0,
                size: wgpu::BufferSize::new(size_of::<StepInfo>() as u64),
            }),
        }],
    })
}

impl GpuEngine {
    pub fn new(setup: &EngineSetup, context: Arc<GpuContext>, options: GpuOptions) -> Result<Self> {
        let plan = ScenePlan::new(setup, &context, &options)?;
        let n = setup.particles.len();
        let pipelines = EnginePipelines::new(&context.device, plan.specialization)?;

        let device = &context.device;
        let sb = plan.sizes.storage_buffers();
        let size_of_buffer =
            |name: &str| sb.iter().find(|(b, _)| *b == name).map_or(16, |(_, s)| *s);
        let storage = |name: &'static str| buffers::storage(device, name, size_of_buffer(name));
        // Validation (a limit the size check missed) and out-of-memory errors of the buffers,
        // caught here rather than surfacing later as uncaptured errors.
        let validation = device.push_error_scope(wgpu::ErrorFilter::Validation);
        let out_of_memory = device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let params = buffers::uniform(device, "params", size_of::<SimParams>() as u64);
        let wall_uniform = buffers::uniform(
            device,
            "walls",
            (size_of::<Wall>() * MAX_WALLS as usize) as u64,
        );
        let chunk = buffers::uniform(device, "chunk", size_of::<ChunkInfo>() as u64);
        let step_info = buffers::uniform(
            device,
            "step info",
            plan.step_stride * (plan.steps_per_submit + 1),
        );
        let status_bytes = (size_of::<Status>() + size_of::<DischargeLog>()) as u64;
        let walls = wall_pool::WallResources::new(
            device,
            setup
                .walls
                .iter()
                .map(|w| wall_record(&plan.quantum, w))
                .collect(),
            &plan.sizes,
        );
        let bodies = storage("bodies");
        let particles = storage("particles");
        let cell_rank = storage("cell_rank");
        let cell_counts = storage("cell_counts");
        let cell_start = storage("cell_start");
        let block_sums = storage("block_sums");
        let sorted_ids = storage("sorted_ids");
        let neighbours = storage("neighbours");
        let neighbour_count = storage("neighbour_count");
        let pair_force = storage("pair_force");
        let own_load = storage("own_load");
        let status = storage("status");
        let discharge = storage("discharge");
        let build_anchor = storage("build_anchor");
        let build_orientation = storage("build_orientation");
        let record_range = storage("record_range");
        let previous_range = storage("previous_range");
        let rebuild_dispatch =
            buffers::indirect(device, "rebuild_dispatch", list_rebuild::DISPATCH_BYTES);
        let pair_state = storage("pair_state");
        let warm_state = storage("warm_state");
        let pair_contact = storage("pair_contact");
        let status_staging = buffers::staging(device, "status staging", status_bytes);
        buffer_creation_result(&context, validation, out_of_memory, n as u64, plan.estimate)?;

        let step_group = step_bind_group(device, &pipelines, &step_info);
        // Bind groups are placeholders until `bind` below builds them from the final buffers.
        let placeholder = step_group.clone();
        let mut engine = Self {
            context,
            options,
            quantum: plan.quantum,
            n,
            capacity: plan.capacity,
            sizes: plan.sizes,
            records_peak: 0,
            wall_slots_peak: 0,
            dt: setup.dt,
            mass: plan.mass,
            inertia: plan.inertia,
            min_semi_axis: plan.min_semi_axis,
            particle_params: setup.particle_params,
            generation: vec![0; n],
            body_of: plan.body_of,
            scene_walls: setup.walls.clone(),
            walls,
            grid: plan.grid,
            pacing: pacing::SubmitPacing::new(options.steps_per_submit, options.submit_target),
            cells: plan.cells,
            events_capacity: plan.events_capacity,
            step_stride: plan.step_stride,
            specialization: plan.specialization,
            force_rebuild: true,
            builds: 0,
            pipelines,
            params,
            wall_uniform,
            chunk,
            bodies,
            particles,
            cell_rank,
            cell_counts,
            cell_start,
            block_sums,
            sorted_ids,
            neighbours,
            neighbour_count,
            pair_force,
            own_load,
            status,
            discharge,
            build_anchor,
            build_orientation,
            record_range,
            previous_range,
            rebuild_dispatch,
            rebuild_group: placeholder.clone(),
            pair_state,
            warm_state,
            pair_contact,
            status_staging,
            step_info,
            state_group: placeholder.clone(),
            history_groups: [placeholder.clone(), placeholder],
            step_group,
            parity: 0,
            step: 0,
            stats: SolverStats::default(),
            pending_events: Vec::new(),
            pending_escapes: Vec::new(),
            device_events: 0,
            last_read: Some(0),
            forces_ready: false,
        };
        engine.upload_scene(setup, &plan.body_table, plan.steps_per_submit);
        engine.write_walls();
        engine.bind();
        Ok(engine)
    }

    /// The scene's constants, the build kernels' dispatch template, the body table, the
    /// particles' records and the per-step uniforms of a submit, written once at construction.
    fn upload_scene(&self, setup: &EngineSetup, body_table: &[Body], steps_per_submit: u64) {
        let sim = sim_params(setup, &self.quantum, &self.grid, &self.sizes);
        let queue = &self.context.queue;
        queue.write_buffer(&self.params, 0, bytemuck::bytes_of(&sim));
        queue.write_buffer(
            &self.rebuild_dispatch,
            0,
            bytemuck::cast_slice(&list_rebuild::dispatch_template(
                self.n as u64,
                self.cells,
                self.options.workgroup_size,
                self.context.limits.max_compute_workgroups_per_dimension,
            )),
        );
        queue.write_buffer(&self.bodies, 0, bytemuck::cast_slice(body_table));
        let records = particle_records(setup, &self.quantum, &self.inertia, &self.body_of);
        queue.write_buffer(&self.particles, 0, bytemuck::cast_slice(&records));
        let infos = step_infos(self.step_stride, steps_per_submit);
        queue.write_buffer(&self.step_info, 0, &infos);
    }

    /// Forces at the current positions for the first half kick; no tangential displacement
    /// accrues (cpu::CpuEngine::prime_forces). The first step calls it; public so that
    /// cross-checks can compare the forces of the initial state without taking a step.
    pub fn prime_forces(&mut self) -> Result<()> {
        if !self.forces_ready {
            self.run(1, true)?;
            self.forces_ready = true;
        }
        Ok(())
    }

    fn write_walls(&self) {
        let mut records = [Wall::default(); MAX_WALLS as usize];
        records[..self.walls.records.len()].copy_from_slice(&self.walls.records);
        self.context
            .queue
            .write_buffer(&self.wall_uniform, 0, bytemuck::cast_slice(&records));
    }

    /// (Re)builds the bind groups from the current buffers.
    fn bind(&mut self) {
        let device = &self.context.device;
        let state_entries = [
            (binding::PARAMS, whole(&self.params)),
            (binding::WALLS, whole(&self.wall_uniform)),
            (binding::CHUNK, whole(&self.chunk)),
            (binding::BODIES, whole(&self.bodies)),
            (binding::PARTICLES, whole(&self.particles)),
            (binding::CELL_RANK, whole(&self.cell_rank)),
            (binding::CELL_COUNTS, whole(&self.cell_counts)),
            (binding::CELL_START, whole(&self.cell_start)),
            (binding::BLOCK_SUMS, whole(&self.block_sums)),
            (binding::SORTED_IDS, whole(&self.sorted_ids)),
            (binding::NEIGHBOURS, whole(&self.neighbours)),
            (binding::NEIGHBOUR_COUNT, whole(&self.neighbour_count)),
            (binding::PAIR_FORCE, whole(&self.pair_force)),
            (binding::WALL_FORCE, whole(&self.walls.force)),
            (binding::STATUS, whole(&self.status)),
            (binding::DISCHARGE, whole(&self.discharge)),
            (binding::BUILD_ANCHOR, whole(&self.build_anchor)),
            (binding::BUILD_ORIENTATION, whole(&self.build_orientation)),
            (binding::RECORD_RANGE, whole(&self.record_range)),
            (binding::PREVIOUS_RANGE, whole(&self.previous_range)),
            (binding::PAIR_CONTACT, whole(&self.pair_contact)),
            (binding::OWN_LOAD, whole(&self.own_load)),
        ];
        let entries: Vec<wgpu::BindGroupEntry> = state_entries
            .into_iter()
            .map(|(binding, resource)| wgpu::BindGroupEntry { binding, resource })
            .collect();
        self.state_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("state"),
            layout: &self.pipelines.state_layout,
            entries: &entries,
        });
        self.rebuild_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("rebuild"),
            layout: &self.pipelines.rebuild_layout,
            entries: &[wgpu::BindGroupEntry {
                binding: binding::REBUILD_DISPATCH,
                resource: whole(&self.rebuild_dispatch),
            }],
        });
        // The build's scratch (shaders/common/bindings.wgsl): with ellipsoids the memory of the
        // contact records and the loads, in a sphere scene (no contact records, no warm starts)
        // the loads' for the histories and the placeholder for the warm starts never copied.
        let (pair_scratch, warm_scratch) = if self.sizes.warm_starts {
            (&self.pair_contact, &self.pair_force)
        } else {
            (&self.pair_force, &self.pair_contact)
        };
        let history = |prev: usize| {
            device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("history"),
                layout: &self.pipelines.history_layout,
                entries: &[
                    wgpu::BindGroupEntry {
                        binding: binding::PAIR_SCRATCH,
                        resource: whole(pair_scratch),
                    },
                    wgpu::BindGroupEntry {
                        binding: binding::PAIR_STATE,
                        resource: whole(&self.pair_state),
                    },
                    wgpu::BindGroupEntry {
                        binding: binding::WALL_CUR,
                        resource: whole(&self.walls.state[1 - prev]),
                    },
                    wgpu::BindGroupEntry {
                        binding: binding::WALL_PREV,
                        resource: whole(&self.walls.state[prev]),
                    },
                    wgpu::BindGroupEntry {
                        binding: binding::WARM_SCRATCH,
                        resource: whole(warm_scratch),
                    },
                    wgpu::BindGroupEntry {
                        binding: binding::WARM_STATE,
                        resource: whole(&self.warm_state),
                    },
                ],
            })
        };
        self.history_groups = [history(0), history(1)];
    }

    fn shape(&self) -> StepShape {
        StepShape {
            particles: self.n as u64,
            cells: self.cells,
            has_walls: !self.scene_walls.is_empty(),
            workgroup_size: self.options.workgroup_size,
            max_per_dimension: self.context.limits.max_compute_workgroups_per_dimension,
        }
    }

    /// Records `count` steps (or the initial evaluation) into command buffers of at most
    /// [`STEPS_PER_COMMAND_BUFFER`] steps, submits them at once, reads the status back and turns
    /// it into errors and statistics.
    fn run(&mut self, count: u32, initial: bool) -> Result<()> {
        self.run_profiled(count, initial, None)
    }

    /// `run`, optionally with every stage of every step in its own pass, timestamped at the
    /// pass boundaries into `profiler` (two queries per stage and step).
    fn run_profiled(
        &mut self,
        count: u32,
        initial: bool,
        profiler: Option<&Profiler>,
    ) -> Result<()> {
        let queue = &self.context.queue;
        queue.write_buffer(
            &self.status,
            0,
            bytemuck::bytes_of(&Status::cleared(self.force_rebuild)),
        );
        self.force_rebuild = false;
        let base = self.step;
        let chunk = ChunkInfo {
            base_step_lo: base as u32,
            base_step_hi: (base >> 32) as u32,
            _pad0: 0,
            _pad1: 0,
        };
        queue.write_buffer(&self.chunk, 0, bytemuck::bytes_of(&chunk));
        let shape = self.shape();
        let rebuild = Rebuild {
            group: &self.rebuild_group,
            dispatch: &self.rebuild_dispatch,
        };
        let device = &self.context.device;
        let new_encoder = || {
            device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("steps"),
            })
        };
        let entry = |k: u64| {
            let entry = if initial {
                self.options.steps_per_submit.max(1) as u64
            } else {
                k
            };
            (entry * self.step_stride) as u32
        };
        // Command buffers of at most STEPS_PER_COMMAND_BUFFER steps, all in one submit: a
        // driver schedules (and a watchdog times) command buffers, so none runs long even when
        // a submit does. The status copies go into the last one.
        let mut finished = Vec::new();
        let mut encoder = new_encoder();
        if let Some(profiler) = profiler {
            for k in 0..count as u64 {
                for (s, stage) in passes::Stage::ALL.into_iter().enumerate() {
                    let first = 2 * (k as u32 * passes::Stage::ALL.len() as u32 + s as u32);
                    let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                        label: Some(stage.name()),
                        timestamp_writes: Some(wgpu::ComputePassTimestampWrites {
                            query_set: &profiler.queries,
                            beginning_of_pass_write_index: Some(first),
                            end_of_pass_write_index: Some(first + 1),
                        }),
                    });
                    pass.set_bind_group(0, &self.state_group, &[]);
                    pass.set_bind_group(1, &self.history_groups[self.parity], &[]);
                    pass.set_bind_group(2, &self.step_group, &[entry(k)]);
                    shape.record_stage(&mut pass, &self.pipelines, stage, &rebuild);
                }
                self.parity = 1 - self.parity;
            }
            let used = 2 * count * passes::Stage::ALL.len() as u32;
            encoder.resolve_query_set(&profiler.queries, 0..used, &profiler.resolve, 0);
            encoder.copy_buffer_to_buffer(
                &profiler.resolve,
                0,
                &profiler.staging,
                0,
                used as u64 * 8,
            );
        } else {
            for first in (0..count as u64).step_by(STEPS_PER_COMMAND_BUFFER as usize) {
                if first > 0 {
                    finished.push(std::mem::replace(&mut encoder, new_encoder()).finish());
                }
                let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: Some("steps"),
                    timestamp_writes: None,
                });
                pass.set_bind_group(0, &self.state_group, &[]);
                let last = (first + STEPS_PER_COMMAND_BUFFER as u64).min(count as u64);
                for k in first..last {
                    shape.record(
                        &mut pass,
                        &self.pipelines,
                        &self.history_groups[self.parity],
                        &self.step_group,
                        entry(k),
                        &rebuild,
                    );
                    self.parity = 1 - self.parity;
                }
            }
        }
        let status_size = size_of::<Status>() as u64;
        encoder.copy_buffer_to_buffer(&self.status, 0, &self.status_staging, 0, status_size);
        encoder.copy_buffer_to_buffer(
            &self.discharge,
            0,
            &self.status_staging,
            status_size,
            size_of::<DischargeLog>() as u64,
        );
        finished.push(encoder.finish());
        queue.submit(finished);
        let bytes = map_read(
            &self.context,
            &self.status_staging,
            status_size + size_of::<DischargeLog>() as u64,
            self.last_read,
        )?;
        let status: Status = bytemuck::pod_read_unaligned(&bytes[..status_size as usize]);
        let log: DischargeLog = bytemuck::pod_read_unaligned(&bytes[status_size as usize..]);
        self.absorb_stats(&status, count, initial);
        self.device_events = log.count as u64;
        if self.device_events > self.events_capacity {
            return Err(Error::Gpu(format!(
                "{} discharge events overflowed the event list of {} (take_discharged was not \
                 called often enough)",
                self.device_events, self.events_capacity
            )));
        }
        self.status_error(&status, base, initial)?;
        if !initial {
            self.step += count as u64;
        }
        // Keep room for the next submit: it can add at most one event per particle.
        if self.device_events > self.events_capacity - self.n as u64 {
            self.flush_events()?;
        }
        Ok(())
    }

    fn absorb_stats(&mut self, status: &Status, count: u32, initial: bool) {
        let wide = |lo: u32, hi: u32| lo as u64 | ((hi as u64) << 32);
        let s = &mut self.stats;
        s.solves += wide(status.solves_lo, status.solves_hi);
        s.total_iterations += wide(status.iterations_lo, status.iterations_hi);
        s.max_iterations = s.max_iterations.max(status.max_iterations);
        s.not_converged += status.not_converged as u64;
        s.cold_starts += status.cold_starts as u64;
        self.builds += status.builds as u64;
        self.records_peak = self.records_peak.max(status.records_peak);
        self.wall_slots_peak = self.wall_slots_peak.max(status.wall_slots_peak);
        let last = if initial { 0 } else { (count - 1) as usize & 1 };
        s.pair_contacts = status.pair_contacts[last] as u64;
        s.wall_contacts = status.wall_contacts[last] as u64;
    }

    /// A list build at step `at` needed `needed` pair records, more than the pool holds.
    fn record_overflow(&self, at: u64, needed: u32) -> Error {
        let n = self.n.max(1) as u64;
        Error::Gpu(format!(
            "pair record overflow at step {at}: the neighbour-list build needed {needed} pair \
             records, the pool holds {} ({} per particle for {n} particles); raise \
             gpu.pair_records (GpuOptions::pair_records) to at least {} and resume from the last \
             checkpoint",
            self.sizes.records(),
            self.sizes.pair_records,
            (u64::from(needed) * 5 / 4).div_ceil(n),
        ))
    }

    /// The first failure of a submit as the CPU reference would report it. The kernels halt after
    /// a failing step (bindings.wgsl `halted`), so the buffers still hold that step's contacts.
    fn status_error(&mut self, status: &Status, base: u64, initial: bool) -> Result<()> {
        let overflow = (status.overflow_step != NONE).then_some(status.overflow_step);
        let failure = (status.fail_step != NONE).then_some(status.fail_step);
        if let Some(local) = overflow {
            if failure.is_none_or(|f| local <= f) {
                // The step being computed, 1-based (0: the priming evaluation), as for failures.
                let at = if initial { 0 } else { base + local as u64 + 1 };
                self.step = at;
                if status.overflow_needed <= self.capacity && status.records_needed > 0 {
                    return Err(self.record_overflow(at, status.records_needed));
                }
                if status.overflow_needed <= self.capacity && status.wall_slots_needed > 0 {
                    return Err(wall_pool::overflow_error(
                        at,
                        status.wall_slots_needed,
                        self.sizes.wall_slots,
                        self.n,
                    ));
                }
                return Err(Error::Gpu(format!(
                    "neighbour list overflow at step {}: particle {} has more than {} candidate \
                     partners (up to {} seen); raise the capacity to at least {} (the scene's \
                     gpu.contact_capacity, GpuOptions::neighbour_capacity)",
                    at,
                    status.overflow_particle,
                    self.capacity,
                    status.overflow_needed,
                    status
                        .overflow_needed
                        .max(self.capacity + 1)
                        .next_multiple_of(4)
                )));
            }
        }
        if let Some(local) = failure {
            // Steps completed before the failing one.
            let done = if initial { 0 } else { base + local as u64 };
            if !initial {
                // The failing step ran (the kernels halt after it).
                self.step = done + 1;
            }
            if status.fail_cause & CAUSE_OVERLAP != 0 {
                return Err(self.overlap_error(status.fail_particle, initial, done)?);
            }
            let dt = self.dt;
            return Err(Error::Unstable {
                step: if initial { 0 } else { done + 1 },
                particle: status.fail_particle,
                cause: format!(
                    "position or velocity is no longer finite: the time step dt = {dt:.3e} s is \
                     likely too large for the stiffness (use dt \"auto\" or a smaller dt_fraction)"
                ),
            });
        }
        Ok(())
    }

    /// `count` elements of `buffer` from element `first`.
    fn read_range<T: bytemuck::Pod>(
        &self,
        buffer: &wgpu::Buffer,
        first: usize,
        count: usize,
    ) -> Result<Vec<T>> {
        let size = size_of::<T>();
        let bytes = buffers::read_back(
            &self.context,
            buffer,
            (first * size) as u64,
            (count * size) as u64,
            self.last_read,
        )?;
        Ok(bytemuck::pod_collect_to_vec(&bytes))
    }

    /// The overlap failure of `particle`, named as the CPU names it (cpu::overlap_error), from
    /// what the failing step left in the buffers: the particle's owned pairs in list order, then
    /// its wall contacts in wall order (the CPU checks pairs before walls), with the velocities
    /// at the end of that step. (The law's own, predicted from the step before, are not kept:
    /// contact_force.wgsl computes them where it needs them. They differ from these by half a
    /// step's change of acceleration, far below the approach speeds such a report is about.)
    fn overlap_error(&self, particle: u32, initial: bool, done: u64) -> Result<Error> {
        let i = particle as usize;
        let k = self.capacity as usize;
        let limit = |scale: f64| crate::cpu::MAX_OVERLAP_FRACTION as f32 * scale as f32;
        // A particle's record: its centre for the geometry, its velocity for the approach.
        let record = |p: usize| -> Result<Particle> {
            Ok(self.read_range::<Particle>(&self.particles, p, 1)?[0])
        };
        let excess = |partner: Option<u32>, overlap: f32, reduced_radius: f32, scale: f64| {
            crate::cpu::OverlapExcess {
                particle,
                partner,
                overlap: overlap as f64,
                scale,
                reduced_radius: reduced_radius as f64,
                reduced_mass: 0.0,
                approach: 0.0,
                effective_modulus: 0.0,
                dt: self.dt,
                initial,
                step: done,
            }
        };
        let count = self.read_range::<u32>(&self.neighbour_count, i, 1)?[0] as usize;
        let partners: Vec<u32> = self.read_range(&self.neighbours, i * k, count)?;
        let [first, owned, ..] = self.read_range::<[u32; 4]>(&self.record_range, i, 1)?[0];
        let (first, owned) = (first as usize, (owned as usize).min(count));
        let forces: Vec<PairForce> = self.read_range(&self.pair_force, first, owned)?;
        let contacts: Vec<PairContact> = if self.sizes.warm_starts {
            self.read_range(&self.pair_contact, first, owned)?
        } else {
            Vec::new()
        };
        // The owned partners are the tail of the sorted list, in the order of the records.
        let owned_partners = partners[count - owned..].iter();
        for (t, (&j, f)) in owned_partners.zip(&forces).enumerate() {
            let scale = self.min_semi_axis[i].min(self.min_semi_axis[j as usize]);
            if j > particle && f.contact == 1.0 && f.overlap > limit(scale) {
                let (record_i, record_j) = (record(i)?, record(j as usize)?);
                let pair = (&record_i, &record_j);
                let (_, n, reduced_radius) =
                    self.touching_geometry(pair, i, j as usize, contacts.get(t));
                let approach = (dvec3(record_j.velocity) - dvec3(record_i.velocity)).dot(n);
                return Ok(crate::cpu::overlap_error(&crate::cpu::OverlapExcess {
                    reduced_mass: 1.0 / (1.0 / self.mass[i] + 1.0 / self.mass[j as usize]),
                    approach,
                    effective_modulus: self.particle_params.effective_modulus,
                    ..excess(Some(j), f.overlap, reduced_radius as f32, scale)
                }));
            }
        }
        let range = self.read_range::<[u32; 4]>(&self.record_range, i, 1)?[0];
        wall_pool::check_ranges(&[range], self.scene_walls.len(), self.sizes.wall_slots)?;
        for (w, first, slots) in wall_pool::wall_slots(range, self.scene_walls.len()) {
            let walls: Vec<WallForce> = self.read_range(&self.walls.force, first, slots)?;
            let scale = self.min_semi_axis[i];
            let over = walls
                .iter()
                .find(|f| f.contact == 1.0 && f.overlap > limit(scale));
            if let Some(f) = over {
                let wall = &self.scene_walls[w];
                return Ok(crate::cpu::overlap_error(&crate::cpu::OverlapExcess {
                    reduced_mass: self.mass[i],
                    approach: -dvec3(record(i)?.velocity).dot(dvec3(f.normal)),
                    effective_modulus: wall.params.effective_modulus,
                    ..excess(None, f.overlap, f.reduced_radius, scale)
                }));
            }
        }
        Err(Error::Gpu(format!(
            "internal: the GPU reported an overlap beyond the model's range for particle {particle} \
             at step {}, but none of its contacts in the read-back exceeds it",
            done + 1
        )))
    }

    /// Runs `steps` steps (at most [`MAX_PROFILED_STEPS`] and steps_per_submit) with every stage
    /// in its own timestamped pass and returns each stage's median time per step, or `None`
    /// when the adapter has no timestamp queries. The steps are real steps of the run;
    /// only their recording differs (one pass per stage instead of one per submit), which on
    /// software adapters adds per-pass costs outside the timed spans.
    pub fn profile_stages(&mut self, steps: u32) -> Result<Option<StageProfile>> {
        if !self.context.has_timestamps() {
            return Ok(None);
        }
        self.prime_forces()?;
        let steps = steps
            .min(MAX_PROFILED_STEPS)
            .min(self.options.steps_per_submit.max(1))
            .max(1);
        let queries = 2 * steps * passes::Stage::ALL.len() as u32;
        let device = &self.context.device;
        let profiler = Profiler {
            queries: device.create_query_set(&wgpu::QuerySetDescriptor {
                label: Some("stage timestamps"),
                ty: wgpu::QueryType::Timestamp,
                count: queries,
            }),
            resolve: device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("stage timestamps"),
                size: queries as u64 * 8,
                usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
                mapped_at_creation: false,
            }),
            staging: buffers::staging(device, "stage timestamps", queries as u64 * 8),
        };
        self.run_profiled(steps, false, Some(&profiler))?;
        let bytes = map_read(
            &self.context,
            &profiler.staging,
            queries as u64 * 8,
            self.last_read,
        )?;
        let ticks: Vec<u64> = bytemuck::pod_collect_to_vec(&bytes);
        // Nanoseconds per tick.
        let period = self.context.queue.get_timestamp_period() as f64;
        let stages = passes::Stage::ALL.len();
        // The median over the steps: on a shared machine a stage now and then waits for a core
        // (software adapters time their own worker threads), and the mean would carry that.
        let seconds_per_step = passes::Stage::ALL
            .iter()
            .enumerate()
            .map(|(s, stage)| {
                let mut spans: Vec<u64> = (0..steps as usize)
                    .map(|k| {
                        let at = 2 * (k * stages + s);
                        ticks[at + 1].saturating_sub(ticks[at])
                    })
                    .collect();
                spans.sort_unstable();
                (stage.name(), spans[spans.len() / 2] as f64 * period * 1e-9)
            })
            .collect();
        Ok(Some(StageProfile {
            steps,
            seconds_per_step,
        }))
    }

    /// Bytes of every buffer the engine holds on the device (state, lists, histories, uniforms,
    /// staging).
    pub fn device_bytes(&self) -> u64 {
        [
            &self.params,
            &self.wall_uniform,
            &self.chunk,
            &self.bodies,
            &self.particles,
            &self.cell_rank,
            &self.cell_counts,
            &self.cell_start,
            &self.block_sums,
            &self.sorted_ids,
            &self.neighbours,
            &self.neighbour_count,
            &self.pair_force,
            &self.own_load,
            &self.status,
            &self.discharge,
            &self.build_anchor,
            &self.build_orientation,
            &self.record_range,
            &self.previous_range,
            &self.rebuild_dispatch,
            &self.pair_state,
            &self.warm_state,
            &self.pair_contact,
            &self.status_staging,
            &self.step_info,
            &self.walls.force,
            &self.walls.state[0],
            &self.walls.state[1],
        ]
        .iter()
        .map(|b| b.size())
        .sum()
    }

    /// Replaces wall `index` (its geometry and contact parameters; the index is checked).
    fn set_wall_spec(&mut self, index: usize, spec: WallSpec) -> Result<()> {
        let same_kind = std::mem::discriminant(&self.scene_walls[index].wall)
            == std::mem::discriminant(&spec.wall);
        self.scene_walls[index] = spec;
        self.walls.records[index] = wall_record(&self.quantum, &self.scene_walls[index]);
        self.write_walls();
        // The wall moved or changed kind: which particles are near it, and the slots they take,
        // are the next build's to find (docs/ENGINES.md, "GPU wall slots").
        self.force_rebuild = true;
        if !same_kind {
            // Another kind: the pipelines' wall-kind specialisation changes. The histories carry
            // over the build, matched by contact point as on the CPU.
            let specialization = with_walls(self.specialization, &self.scene_walls);
            self.pipelines = EnginePipelines::new(&self.context.device, specialization)?;
            self.specialization = specialization;
            // The pipelines share the layouts' structure but not their objects: rebind.
            self.bind();
        }
        Ok(())
    }

    /// Moves the device's discharge events to the host list and empties the device log.
    fn flush_events(&mut self) -> Result<()> {
        if self.device_events == 0 {
            return Ok(());
        }
        let header = size_of::<DischargeLog>() as u64;
        let bytes = buffers::read_back(
            &self.context,
            &self.discharge,
            header,
            self.device_events * size_of::<DischargeEvent>() as u64,
            self.last_read,
        )?;
        let events: Vec<DischargeEvent> = bytemuck::pod_collect_to_vec(&bytes);
        for e in &events {
            let event = Discharge {
                particle: e.particle,
                step: e.step_lo as u64 | ((e.step_hi as u64) << 32),
            };
            match e.kind {
                EVENT_ESCAPED => self.pending_escapes.push(event),
                _ => self.pending_events.push(event),
            }
        }
        self.context.queue.write_buffer(
            &self.discharge,
            0,
            bytemuck::bytes_of(&DischargeLog::default()),
        );
        self.device_events = 0;
        Ok(())
    }

    fn read_particles(&mut self) -> Result<Vec<Particle>> {
        let records = read_pod(&self.context, &self.particles, self.n, self.last_read)?;
        self.last_read = Some(self.step);
        Ok(records)
    }

    /// Every pair record of `buffer` (one per record of the pool), as of the last step.
    fn read_records<T: bytemuck::Pod>(&self, buffer: &wgpu::Buffer) -> Result<Vec<T>> {
        read_pod(
            &self.context,
            buffer,
            self.sizes.records() as usize,
            self.last_read,
        )
    }

    fn position_of(&self, p: &Particle) -> DVec3 {
        self.quantum.join_vec(p.anchor, p.offset)
    }

    /// Where the owned pair (i, j) touches, as (contact point relative to i's centre, unit
    /// normal from i into j, reduced radius R*). With ellipsoids the pair's contact record
    /// (`stored`) holds it, from the solve. A sphere scene keeps no contact records
    /// (shaders/geometry_sphere.wgsl): its pair touches where `contact::sphere_pair` says, which
    /// takes only the two centres (read back exactly, quanta plus f32 remainder) and radii, so
    /// it is computed here in f64. The kernel computed the same in f32 for the force: the two
    /// agree to f32 rounding of the normal (tests/gpu_kernels.rs compares both with the CPU).
    fn touching_geometry(
        &self,
        (record_i, record_j): (&Particle, &Particle),
        i: usize,
        j: usize,
        stored: Option<&PairContact>,
    ) -> (DVec3, DVec3, f64) {
        if let Some(c) = stored {
            return (dvec3(c.lever_i), dvec3(c.normal), c.reduced_radius as f64);
        }
        let separation = self.position_of(record_j) - self.position_of(record_i);
        let (radius_i, radius_j) = (self.min_semi_axis[i], self.min_semi_axis[j]);
        let normal = separation.normalize_or_zero();
        // The midpoint of the deepest points c_i + r_i n and c_j - r_j n, relative to c_i.
        let lever = 0.5 * (normal * radius_i + separation - normal * radius_j);
        (lever, normal, radius_i * radius_j / (radius_i + radius_j))
    }

    pub fn context(&self) -> &Arc<GpuContext> {
        &self.context
    }

    pub fn quantum(&self) -> Quantum {
        self.quantum
    }

    /// What the engine's buffer sizes were made from.
    pub fn sizes(&self) -> &Sizes {
        &self.sizes
    }

    pub fn neighbour_capacity(&self) -> u32 {
        self.capacity
    }

    /// The dispatches one step records, and how many of them have work between list builds.
    pub fn dispatches_per_step(&self) -> passes::Dispatches {
        self.shape().dispatches()
    }

    /// The most pair records one list build has used so far, against the pool's
    /// `sizes().records()` (the headroom of [`default_pair_records`]).
    pub fn pair_records_peak(&self) -> u32 {
        self.records_peak
    }

    /// The most wall slots one list build has used so far, against the pool's
    /// `sizes().wall_slots` (the headroom of [`wall_pool::default_wall_slots`]).
    pub fn wall_slots_peak(&self) -> u32 {
        self.wall_slots_peak
    }

    /// Particles given wall slots by the last build (near some wall), read back.
    pub fn particles_near_walls(&self) -> Result<usize> {
        let ranges = self.raw_record_ranges()?;
        Ok(ranges.iter().filter(|r| r[3] != 0).count())
    }

    /// Neighbour-list builds so far (the priming evaluation's included).
    pub fn list_builds(&self) -> u64 {
        self.builds
    }

    pub fn specialization(&self) -> &Specialization {
        &self.specialization
    }

    pub fn mass(&self, i: usize) -> f64 {
        self.mass[i]
    }

    pub fn inertia(&self, i: usize) -> DVec3 {
        self.inertia[i]
    }

    pub fn grid(&self) -> &GridSpec {
        &self.grid
    }

    /// Contact forces and torques (world) of every particle at the last evaluation (N, N m).
    pub fn contact_forces(&mut self) -> Result<(Vec<DVec3>, Vec<DVec3>)> {
        let records = self.read_particles()?;
        Ok((
            records.iter().map(|p| dvec3(p.force)).collect(),
            records.iter().map(|p| dvec3(p.torque)).collect(),
        ))
    }

    /// The broad phase of the last evaluation: cell of each particle (`NO_CELL` when inactive),
    /// `cell_start` and the particle ids sorted by cell, as `cpu::broadphase::CellList`.
    pub fn cell_list(&mut self) -> Result<crate::cpu::broadphase::CellList> {
        let ranks: Vec<[u32; 2]> =
            read_pod(&self.context, &self.cell_rank, self.n, self.last_read)?;
        let cell_start: Vec<u32> = read_pod(
            &self.context,
            &self.cell_start,
            self.cells as usize + 1,
            self.last_read,
        )?;
        let total = cell_start[self.cells as usize] as usize;
        let sorted: Vec<u32> = read_pod(&self.context, &self.sorted_ids, total, self.last_read)?;
        Ok(crate::cpu::broadphase::CellList {
            cell_of: ranks.iter().map(|r| r[0]).collect(),
            cell_start,
            sorted,
        })
    }

    /// Each particle's `record_range` at the last evaluation, as the device holds it.
    fn raw_record_ranges(&self) -> Result<Vec<[u32; 4]>> {
        read_pod(&self.context, &self.record_range, self.n, self.last_read)
    }

    /// Each particle's `record_range` at the last evaluation, checked against the wall pool.
    fn wall_ranges(&self) -> Result<Vec<[u32; 4]>> {
        let ranges = self.raw_record_ranges()?;
        wall_pool::check_ranges(&ranges, self.scene_walls.len(), self.sizes.wall_slots)?;
        Ok(ranges)
    }

    /// Each particle's range of pair records at the last evaluation (its owned partners, the
    /// tail of its list, in list order).
    fn record_ranges(&self) -> Result<Vec<std::ops::Range<usize>>> {
        self.pair_ranges(&self.raw_record_ranges()?)
    }

    /// [`Self::record_ranges`] from `record_range` as read back.
    fn pair_ranges(&self, ranges: &[[u32; 4]]) -> Result<Vec<std::ops::Range<usize>>> {
        let pool = self.sizes.records() as usize;
        let ranges: Vec<_> = ranges
            .iter()
            .map(|&[first, count, ..]| first as usize..(first + count) as usize)
            .collect();
        if ranges.iter().any(|r| r.end > pool) {
            // Only a build that outgrew the pool leaves such ranges, and it stopped the run.
            return Err(Error::Gpu(format!(
                "the pair records of the last build do not fit the pool of {pool}: the run \
                 stopped at a pair-record overflow"
            )));
        }
        Ok(ranges)
    }

    /// How many candidate partners each particle's list held at the last evaluation (one
    /// word per particle read back, not the lists).
    pub fn neighbour_counts(&mut self) -> Result<Vec<u32>> {
        read_pod(&self.context, &self.neighbour_count, self.n, self.last_read)
    }

    /// Each particle's candidate partners of the last evaluation, in list order. The device
    /// keeps ids only for the pairs a particle owns (the tail of its list: the head holds the
    /// partners' record links, pair_search.wgsl), so the head is rebuilt from the owners'
    /// tails: `j < i` is in `i`'s list exactly when `i` is in `j`'s tail (the search's test is
    /// symmetric), in ascending `j` as the device sorted it.
    pub fn neighbour_lists(&mut self) -> Result<Vec<Vec<u32>>> {
        let ranges = self.raw_record_ranges()?;
        self.lists_with(&ranges)
    }

    /// [`Self::neighbour_lists`] with `record_range` as read back.
    fn lists_with(&mut self, ranges: &[[u32; 4]]) -> Result<Vec<Vec<u32>>> {
        let counts = self.neighbour_counts()?;
        let slots: Vec<u32> = read_pod(
            &self.context,
            &self.neighbours,
            self.n * self.capacity as usize,
            self.last_read,
        )?;
        let k = self.capacity as usize;
        let tails: Vec<&[u32]> = counts
            .iter()
            .zip(ranges)
            .enumerate()
            .map(|(i, (&count, range))| {
                let owned = (range[1] as usize).min(count as usize);
                &slots[i * k + count as usize - owned..i * k + count as usize]
            })
            .collect();
        let mut lists = vec![Vec::new(); self.n];
        for (j, tail) in tails.iter().enumerate() {
            for &i in tail.iter() {
                if !(i as usize > j && (i as usize) < self.n) {
                    return Err(Error::Gpu(format!(
                        "particle {j}'s list holds {i} among the pairs it owns: the lists on the \
                         device are not those of a build"
                    )));
                }
                lists[i as usize].push(j as u32);
            }
        }
        for ((list, tail), &count) in lists.iter_mut().zip(&tails).zip(&counts) {
            if count == 0 {
                // Left play since the build: the device emptied its list.
                list.clear();
            }
            list.extend_from_slice(tail);
        }
        Ok(lists)
    }
}

impl Engine for GpuEngine {
    fn describe(&self) -> String {
        format!("gpu: {}", self.context.describe())
    }

    fn advance(&mut self, steps: u64) -> Result<()> {
        if steps > 0 {
            self.prime_forces()?;
        }
        let mut remaining = steps;
        while remaining > 0 {
            let count = remaining.min(self.pacing.next_steps() as u64) as u32;
            let started = std::time::Instant::now();
            self.run(count, false)?;
            self.pacing.record(count, started.elapsed());
            remaining -= count as u64;
        }
        Ok(())
    }

    fn step_count(&self) -> u64 {
        self.step
    }

    fn dt(&self) -> f64 {
        self.dt
    }

    fn particle_count(&self) -> usize {
        self.n
    }

    fn snapshot(&mut self) -> Result<crate::engine::Snapshot> {
        let records = self.read_particles()?;
        Ok(crate::engine::Snapshot {
            step: self.step,
            time: self.step as f64 * self.dt,
            position: records.iter().map(|p| self.position_of(p)).collect(),
            velocity: records.iter().map(|p| dvec3(p.velocity)).collect(),
            orientation: records.iter().map(|p| dquat(p.orientation)).collect(),
            angular_velocity: records
                .iter()
                .zip(&self.inertia)
                .map(|(p, i)| dquat(p.orientation) * (momentum_of(p) / *i))
                .collect(),
            active: records.iter().map(|p| p.in_play != 0).collect(),
        })
    }

    fn take_discharged(&mut self) -> Result<Vec<Discharge>> {
        self.flush_events()?;
        Ok(in_step_order(std::mem::take(&mut self.pending_events)))
    }

    fn take_escaped(&mut self) -> Result<Vec<Discharge>> {
        self.flush_events()?;
        Ok(in_step_order(std::mem::take(&mut self.pending_escapes)))
    }

    fn place(&mut self, id: u32, position: DVec3, orientation: DQuat) -> Result<()> {
        let i = id as usize;
        if i >= self.n {
            return Err(Error::config(
                "particle",
                id,
                format!("an id below {}", self.n),
            ));
        }
        self.quantum.check_range("position", position)?;
        // A new generation: every history of this particle, its own and its partners', stops
        // matching (contact_pairs.wgsl, walls.wgsl), as cpu::CpuEngine::place clears them.
        self.generation[i] = self.generation[i].wrapping_add(1);
        // It moved arbitrarily far, and may come back into play: the lists are stale.
        self.force_rebuild = true;
        let record = Particle {
            body: self.body_of[i],
            ..particle_record(
                &self.quantum,
                position,
                orientation.normalize(),
                DVec3::ZERO,
                DVec3::ZERO,
                self.generation[i],
            )
        };
        self.context.queue.write_buffer(
            &self.particles,
            (i * size_of::<Particle>()) as u64,
            bytemuck::bytes_of(&record),
        );
        Ok(())
    }

    fn remove(&mut self, id: u32) -> Result<()> {
        let i = id as usize;
        if i >= self.n {
            return Err(Error::config(
                "particle",
                id,
                format!("an id below {}", self.n),
            ));
        }
        let base = (i * size_of::<Particle>()) as u64;
        let zero = [0.0f32; 8];
        let queue = &self.context.queue;
        queue.write_buffer(
            &self.particles,
            base + offset_of!(Particle, force) as u64,
            bytemuck::cast_slice(&zero),
        );
        queue.write_buffer(
            &self.particles,
            base + offset_of!(Particle, in_play) as u64,
            bytemuck::bytes_of(&0u32),
        );
        Ok(())
    }

    fn set_wall(&mut self, index: usize, wall: SceneWall) -> Result<()> {
        if index >= self.scene_walls.len() {
            return Err(Error::config(
                "wall",
                index,
                format!("an index below {}", self.scene_walls.len()),
            ));
        }
        let spec = WallSpec {
            wall,
            ..self.scene_walls[index]
        };
        self.set_wall_spec(index, spec)
    }

    fn solver_stats(&self) -> SolverStats {
        self.stats
    }

    fn wall_loads(&mut self) -> Result<Vec<WallLoad>> {
        let records = self.read_particles()?;
        let ranges = self.wall_ranges()?;
        let forces: Vec<WallForce> = read_pod(
            &self.context,
            &self.walls.force,
            self.sizes.wall_slots as usize,
            self.last_read,
        )?;
        let centres: Vec<DVec3> = records.iter().map(|p| self.position_of(p)).collect();
        Ok(wall_pool::loads(
            &ranges,
            &forces,
            &centres,
            self.scene_walls.len(),
        ))
    }

    fn pair_loads(&mut self) -> Result<Vec<PairLoad>> {
        let records = self.read_particles()?;
        // One read of the ranges serves the lists and the records.
        let raw_ranges = self.raw_record_ranges()?;
        let lists = self.lists_with(&raw_ranges)?;
        let ranges = self.pair_ranges(&raw_ranges)?;
        let forces: Vec<PairForce> = self.read_records(&self.pair_force)?;
        let contacts: Vec<PairContact> = if self.sizes.warm_starts {
            self.read_records(&self.pair_contact)?
        } else {
            Vec::new()
        };
        let mut loads = Vec::new();
        for (i, list) in lists.iter().enumerate() {
            let centre = self.position_of(&records[i]);
            let owned = &list[list.len() - ranges[i].len()..];
            for (&j, r) in owned.iter().zip(ranges[i].clone()) {
                let f = &forces[r];
                if f.contact == 1.0 {
                    let pair = (&records[i], &records[j as usize]);
                    let (lever, normal, _) =
                        self.touching_geometry(pair, i, j as usize, contacts.get(r));
                    loads.push(PairLoad {
                        i: i as u32,
                        j,
                        point: centre + lever,
                        force_on_i: dvec3(f.force_on_i),
                        normal,
                        overlap: f.overlap as f64,
                    });
                }
            }
        }
        Ok(loads)
    }

    /// The state as f64 (engine::EngineState). Positions are exact (quanta times a power of two
    /// plus an f32 remainder); velocities, orientations, momenta, forces, histories and warm
    /// starts are the device's f32 values widened. Histories are those the next step reads,
    /// with stale ones (a different generation after `place`, or flagged invalid) left out.
    fn save_state(&mut self) -> Result<EngineState> {
        let records = self.read_particles()?;
        let n = self.n;
        let ranges = self.record_ranges()?;
        let pair_states: Vec<PairState> = self.read_records(&self.pair_state)?;
        let warm_starts: Vec<PairWarm> = if self.specialization.variant == ShapeVariant::Ellipsoids
        {
            self.read_records(&self.warm_state)?
        } else {
            vec![PairWarm::default(); self.sizes.records() as usize]
        };
        let wall_states: Vec<WallState> = read_pod(
            &self.context,
            &self.walls.state[self.parity],
            self.sizes.wall_slots as usize,
            self.last_read,
        )?;
        let pair_history = (0..n)
            .map(|i| {
                pair_states[ranges[i].clone()]
                    .iter()
                    .zip(&warm_starts[ranges[i].clone()])
                    .filter(|(s, _)| {
                        let j = s.partner as usize;
                        s.tag & STATE_VALID != 0
                            && j > i
                            && j < n
                            && tag_generations_match(
                                s.tag,
                                records[i].generation,
                                records[j].generation,
                            )
                    })
                    .map(|(s, w)| PairHistory {
                        partner: s.partner,
                        tangential: dvec3(s.tangential),
                        warm: (s.tag & STATE_WARM != 0).then(|| PairWarmStart {
                            i: anchor::warm_point(w.warm_i),
                            j: anchor::warm_point(w.warm_j),
                        }),
                    })
                    .collect()
            })
            .collect();
        let generations: Vec<u32> = records.iter().map(|p| p.generation).collect();
        let wall_history = wall_pool::histories(
            &self.wall_ranges()?,
            &wall_states,
            &generations,
            self.grid.origin,
            self.scene_walls.len(),
        );
        Ok(EngineState {
            step: self.step,
            position: records.iter().map(|p| self.position_of(p)).collect(),
            velocity: records.iter().map(|p| dvec3(p.velocity)).collect(),
            orientation: records.iter().map(|p| dquat(p.orientation)).collect(),
            momentum: records.iter().map(momentum_of).collect(),
            momentum_frame: MomentumFrame::Body,
            force: records.iter().map(|p| dvec3(p.force)).collect(),
            torque: records.iter().map(|p| dvec3(p.torque)).collect(),
            active: records.iter().map(|p| p.in_play != 0).collect(),
            pair_history,
            wall_history,
            walls: self.scene_walls.clone(),
            stats: self.stats,
        })
    }

    /// Restores a state saved by either engine from the same setup. From a GPU state the
    /// device buffers come back bit for bit (f32 values widen and narrow exactly, positions
    /// split back into the same quanta); from a CPU state the f64 values round to the GPU's
    /// representation (positions to ~1e-14 m, the rest to f32). What is not carried: the
    /// generation counters (histories restart at generation 0 on both sides, which matches
    /// equally), the neighbour lists and contact forces of the last step (rebuilt by the next
    /// step; its first half kick uses the saved per-particle forces), and discharge events not
    /// yet taken.
    fn load_state(&mut self, state: EngineState) -> Result<()> {
        let n = self.n;
        state.check_sizes(n, self.scene_walls.len())?;
        let state = state.in_momentum_frame(MomentumFrame::Body, &self.inertia);
        for (w, spec) in state.walls.iter().enumerate() {
            if *spec != self.scene_walls[w] {
                self.set_wall_spec(w, *spec)?;
            }
        }
        let k = self.capacity as usize;
        let mut records = Vec::with_capacity(n);
        for i in 0..n {
            self.quantum
                .check_range(&format!("checkpoint position[{i}]"), state.position[i])?;
            let mut p = particle_record(
                &self.quantum,
                state.position[i],
                state.orientation[i],
                state.velocity[i],
                state.momentum[i],
                0,
            );
            p.force = vec4(state.force[i], 0.0);
            p.torque = vec4(state.torque[i], 0.0);
            p.in_play = state.active[i] as u32;
            p.body = self.body_of[i];
            records.push(p);
        }
        let keeps_warm = self.specialization.variant == ShapeVariant::Ellipsoids;
        let warm3 = |w: &WarmPoint| anchor::vec3(w.body_offset);
        // Records packed in id order, each particle's sorted by partner (the build's carry of
        // pair_search.wgsl expects that), at the ranges the first step's build starts from.
        let mut pair_states = Vec::new();
        let mut warm_starts = Vec::new();
        let mut ranges = vec![[0u32; 2]; n];
        for (i, list) in state.pair_history.iter().enumerate() {
            let mut list = list.clone();
            list.sort_by_key(|h| h.partner);
            if list.len() > k {
                return Err(Error::Gpu(format!(
                    "the checkpoint's particle {i} has {} pair histories, more than the GPU's \
                     neighbour capacity {k}; raise gpu.contact_capacity (GpuOptions::neighbour_capacity)",
                    list.len()
                )));
            }
            ranges[i] = [pair_states.len() as u32, list.len() as u32];
            for h in &list {
                if !(h.partner as usize > i && (h.partner as usize) < n) {
                    return Err(Error::Input {
                        context: "checkpoint".into(),
                        message: format!(
                            "particle {i} holds the history of a pair with particle {}: histories are \
                             kept by the lower id, below {n}",
                            h.partner
                        ),
                    });
                }
                let warm = h.warm.unwrap_or_default();
                // Warm starts only where the pipelines keep them (a sphere scene's
                // `warm_state` is a placeholder); generation 0 on both sides, as the restored
                // particles have.
                let flags = STATE_VALID
                    | if h.warm.is_some() && keeps_warm {
                        STATE_WARM
                    } else {
                        0
                    };
                pair_states.push(PairState {
                    partner: h.partner,
                    tag: pair_tag(flags, 0, 0),
                    tangential: anchor::vec3(h.tangential),
                });
                warm_starts.push(PairWarm {
                    warm_i: warm3(&warm.i),
                    warm_j: warm3(&warm.j),
                });
            }
        }
        if pair_states.len() as u64 > self.sizes.records() {
            return Err(Error::Gpu(format!(
                "the checkpoint holds {} pair histories, more than the GPU's {} pair records \
                 ({} per particle); raise gpu.pair_records (GpuOptions::pair_records) to at least {}",
                pair_states.len(),
                self.sizes.records(),
                self.sizes.pair_records,
                (pair_states.len() as u64).div_ceil(n.max(1) as u64)
            )));
        }
        let (wall_states, wall_layout) = wall_pool::restored(
            &state.wall_history,
            self.scene_walls.len(),
            self.sizes.wall_slots,
            self.grid.origin,
        )?;
        let ranges: Vec<[u32; 4]> = ranges
            .iter()
            .zip(&wall_layout)
            .map(|(p, w)| [p[0], p[1], w[0], w[1]])
            .collect();
        let queue = &self.context.queue;
        queue.write_buffer(&self.particles, 0, bytemuck::cast_slice(&records));
        queue.write_buffer(&self.pair_state, 0, bytemuck::cast_slice(&pair_states));
        queue.write_buffer(&self.record_range, 0, bytemuck::cast_slice(&ranges));
        // No lists until the first step's build (which the restore forces): the lists of the
        // state this engine held before belong to other records, and their heads hold links.
        queue.write_buffer(
            &self.neighbour_count,
            0,
            bytemuck::cast_slice(&vec![0u32; n.max(1)]),
        );
        if self.specialization.variant == ShapeVariant::Ellipsoids {
            queue.write_buffer(&self.warm_state, 0, bytemuck::cast_slice(&warm_starts));
        }
        queue.write_buffer(
            &self.walls.state[self.parity],
            0,
            bytemuck::cast_slice(&wall_states),
        );
        queue.write_buffer(
            &self.discharge,
            0,
            bytemuck::bytes_of(&DischargeLog::default()),
        );
        self.generation = vec![0; n];
        self.device_events = 0;
        self.pending_events.clear();
        self.pending_escapes.clear();
        self.stats = state.stats;
        self.step = state.step;
        self.forces_ready = true;
        self.force_rebuild = true;
        self.context.wait(self.last_read)?;
        self.last_read = Some(self.step);
        Ok(())
    }
}
