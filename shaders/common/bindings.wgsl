// Resource bindings of the engine kernels. Mirrors gpu::pipelines::ENGINE_BINDINGS (and the
// `binding` index constants): that one table builds the explicit bind-group layouts, and
// tests/layout.rs checks every name, group, binding and access here against it. Every engine kernel
// includes this file, so all share one pipeline layout.

@group(0) @binding(0) var<uniform> params: SimParams;
@group(0) @binding(1) var<uniform> walls: array<Wall, MAX_WALLS>;
@group(0) @binding(2) var<uniform> chunk: ChunkInfo;
// The scene's distinct bodies, indexed by Particle::body (gpu::bodies).
@group(0) @binding(3) var<storage, read> bodies: array<Body>;
@group(0) @binding(4) var<storage, read_write> particles: array<Particle>;
// Each body's orientation at the last build (pair_search.wgsl), for the rotation part of the skin
// trigger (integrate.wgsl); written and read only for bodies that are not spheres, so a sphere
// scene binds a placeholder.
@group(0) @binding(5) var<storage, read_write> build_orientation: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read_write> cell_rank: array<vec2<u32>>;
@group(0) @binding(7) var<storage, read_write> cell_counts: array<atomic<u32>>;
@group(0) @binding(8) var<storage, read_write> cell_start: array<u32>;
@group(0) @binding(9) var<storage, read_write> block_sums: array<u32>;
@group(0) @binding(10) var<storage, read_write> sorted_ids: array<u32>;
// Each particle's candidate partners, NEIGHBOUR_CAPACITY slots, sorted by id; after a build's
// list_link the head (the partners below it) holds their pair records instead (pair_search.wgsl).
@group(0) @binding(11) var<storage, read_write> neighbours: array<u32>;
@group(0) @binding(12) var<storage, read_write> neighbour_count: array<u32>;
@group(0) @binding(13) var<storage, read_write> pair_force: array<PairForce>;
@group(0) @binding(14) var<storage, read_write> wall_force: array<WallForce>;
@group(0) @binding(15) var<storage, read_write> status: Status;
@group(0) @binding(16) var<storage, read_write> discharge: DischargeLog;
// Anchor (quanta) of each particle at the last neighbour-list build; w 1 when it was in play.
@group(0) @binding(17) var<storage, read_write> build_anchor: array<vec4<i32>>;
// Each particle's range of pair records (x first record, y count: its owned partners, the tail of
// its sorted list) and of wall contact slots (z first slot, w the slots of each wall, 2 bits per
// wall: wall_slot_count): this step's, for pair_state, pair_force, wall_cur and wall_force, and
// the previous step's, for the build's carry of pair histories and for wall_prev (kick_drift
// copies one into the other). Ranges change only at builds.
@group(0) @binding(18) var<storage, read_write> record_range: array<vec4<u32>>;
@group(0) @binding(19) var<storage, read_write> previous_range: array<vec4<u32>>;
@group(0) @binding(20) var<storage, read_write> pair_contact: array<PairContact>;
// Each particle's force and torque from its owned pairs this step (pair_contacts), which
// gather_kick adds its partners' loads to.
@group(0) @binding(21) var<storage, read_write> own_load: array<OwnLoad>;

// Histories. A pair's history and warm start stay in its record, updated in place by
// pair_contacts between builds. A build moves them to the new records through scratch copies
// (hash_count copies each particle's records out, list_link carries them in by partner), and the
// scratch is the memory of pair_contact and pair_force, which hold nothing live during a build:
// the previous step's loads were gathered, and observers read them before the next step. With
// ellipsoids, pair_scratch is pair_contact's buffer (28 B against PairState's 20) and
// warm_scratch pair_force's (32 B against PairWarm's 24). A sphere scene keeps no contact records
// and no warm starts (geometry_sphere.wgsl), so there pair_scratch is pair_force's buffer and
// warm_scratch the placeholder pair_contact. gpu::buffers asserts the sizes.
// Wall histories are ping-ponged: step s reads what step s - 1 wrote.
@group(1) @binding(0) var<storage, read_write> pair_scratch: array<PairState>;
@group(1) @binding(1) var<storage, read_write> pair_state: array<PairState>;
@group(1) @binding(2) var<storage, read_write> wall_cur: array<WallState>;
@group(1) @binding(3) var<storage, read> wall_prev: array<WallState>;
@group(1) @binding(4) var<storage, read_write> warm_scratch: array<PairWarm>;
@group(1) @binding(5) var<storage, read_write> warm_state: array<PairWarm>;

@group(2) @binding(0) var<uniform> step_info: StepInfo;

// The wall contact slots of wall w in a particle's range (record_range.w): SLOTS_PER_WALL or 1
// when the particle was near it at the build, 0 otherwise (pair_search.wgsl, near_walls).
fn wall_slot_count(packed: u32, w: u32) -> u32 {
    return (packed >> (2u * w)) & 3u;
}

// The slots of the walls below w: where wall w's slots start in the range (w = MAX_WALLS: all).
fn wall_slot_offset(packed: u32, w: u32) -> u32 {
    var sum = 0u;
    for (var v = 0u; v < w; v++) {
        sum += wall_slot_count(packed, v);
    }
    return sum;
}

// A position in cells from the grid origin, anchored (mirrors cpu::broadphase::GridSpec, whose
// cell_coords and is_outside start from the same relative coordinate).
fn grid_relative(anchor: vec3<i32>, offset: vec3<f32>) -> vec3<f32> {
    return (vec3<f32>(anchor - params.grid_origin.xyz) * QUANTUM + (offset - params.grid_origin_rem.xyz))
        * params.grid_origin_rem.w;
}

// Whether an earlier step of this submit failed (instability or neighbour-list overflow): every
// kernel then returns at once, so that the buffers keep the failing step's contacts and velocities
// for the host's report (GpuEngine::overlap_cause) instead of running on from a broken state.
fn halted() -> bool {
    return min(atomicLoad(&status.fail_step), atomicLoad(&status.overflow_step)) < step_info.step;
}

// halted(), read by one thread per workgroup: the others take its copy through
// workgroupUniformLoad (a barrier), so a kernel does one pair of atomic loads per workgroup, not
// per thread (on hardware GPUs every thread loading the same atomic word serialises them). A
// barrier: call it in uniform control flow, before any return.
var<workgroup> workgroup_halted_flag: u32;

fn workgroup_halted(local_index: u32) -> bool {
    if local_index == 0u {
        workgroup_halted_flag = select(0u, 1u, halted());
    }
    return workgroupUniformLoad(&workgroup_halted_flag) != 0u;
}

// Records an instability: the first failing step wins; at that step the smallest particle and
// every cause are kept (atomicMin returns the previous value, so later steps see it smaller).
fn record_failure(step: u32, particle: u32, cause: u32) {
    let first = atomicMin(&status.fail_step, step);
    if first >= step {
        atomicMin(&status.fail_particle, particle);
        atomicOr(&status.fail_cause, cause);
    }
}

// Solver counters of one thread's contacts, flushed to the status buffer once per thread: one
// set of atomics per particle instead of per solve keeps the global counters from serialising
// the contact kernels on hardware GPUs. Integer sums, so totals do not depend on order.
struct SolveTally {
    solves: u32,
    iterations: u32,
    max_iterations: u32,
    not_converged: u32,
    cold_starts: u32,
    contacts: u32,
}

// mirrors cpu::CpuEngine::record_solve (into the thread's tally).
fn record_solve(tally: ptr<function, SolveTally>, g: ContactGeom) {
    let iterations = g.solve.x;
    if iterations == 0u {
        return;
    }
    (*tally).solves += 1u;
    (*tally).iterations += iterations;
    (*tally).max_iterations = max((*tally).max_iterations, iterations);
    (*tally).not_converged += select(0u, 1u, g.solve.y == 0u);
    (*tally).cold_starts += select(0u, 1u, g.solve.z != 0u);
}

// A workgroup's tallies, summed in workgroup memory (zeroed at the start of each workgroup:
// the pipelines ask for zero_initialize_workgroup_memory) before one thread adds them to the
// status counters, so the contact kernels do one set of global atomics per workgroup, not per
// thread. Slots: contacts, solves, iterations, max iterations, not converged, cold starts. A
// workgroup's iterations stay far below 2^32 (64 threads x their contacts x the iteration cap).
var<workgroup> workgroup_tally: array<atomic<u32>, 6>;

// flush_tally for a whole workgroup. A barrier: every thread calls it, in uniform control flow.
fn flush_workgroup_tally(tally: SolveTally, walls: bool, local_index: u32) {
    if tally.contacts != 0u {
        atomicAdd(&workgroup_tally[0], tally.contacts);
    }
    if tally.solves != 0u {
        atomicAdd(&workgroup_tally[1], tally.solves);
        atomicAdd(&workgroup_tally[2], tally.iterations);
        atomicMax(&workgroup_tally[3], tally.max_iterations);
        atomicAdd(&workgroup_tally[4], tally.not_converged);
        atomicAdd(&workgroup_tally[5], tally.cold_starts);
    }
    workgroupBarrier();
    if local_index == 0u {
        let total = SolveTally(
            atomicLoad(&workgroup_tally[1]),
            atomicLoad(&workgroup_tally[2]),
            atomicLoad(&workgroup_tally[3]),
            atomicLoad(&workgroup_tally[4]),
            atomicLoad(&workgroup_tally[5]),
            atomicLoad(&workgroup_tally[0]),
        );
        flush_tally(total, walls);
    }
}

// Adds a thread's tally to the status counters (64-bit solve and iteration totals as lo/hi),
// its contacts to this step's pair (`walls` false) or wall contact count.
fn flush_tally(tally: SolveTally, walls: bool) {
    if tally.contacts != 0u {
        if walls {
            atomicAdd(&status.wall_contacts[step_info.step & 1u], tally.contacts);
        } else {
            atomicAdd(&status.pair_contacts[step_info.step & 1u], tally.contacts);
        }
    }
    if tally.solves == 0u {
        return;
    }
    let solves = atomicAdd(&status.solves_lo, tally.solves);
    if solves > 0xffffffffu - tally.solves {
        atomicAdd(&status.solves_hi, 1u);
    }
    let total = atomicAdd(&status.iterations_lo, tally.iterations);
    if total > 0xffffffffu - tally.iterations {
        atomicAdd(&status.iterations_hi, 1u);
    }
    atomicMax(&status.max_iterations, tally.max_iterations);
    if tally.not_converged != 0u {
        atomicAdd(&status.not_converged, tally.not_converged);
    }
    if tally.cold_starts != 0u {
        atomicAdd(&status.cold_starts, tally.cold_starts);
    }
}
