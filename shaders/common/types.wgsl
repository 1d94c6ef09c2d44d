// Structs shared with Rust. Mirrors src/gpu/layout.rs: every struct here has a #[repr(C)]
// bytemuck::Pod twin there with the same name, field order and byte offsets, checked by
// tests/layout.rs through naga's reflection. Rules (ARCHITECTURE.md): only 4-byte scalars and
// 16-byte vectors, no vec3 in buffers (vec4 with a stated `w`), explicit padding, enums and
// bools as u32 with the same constants on both sides. The per-pair and per-wall-slot records,
// the bulk of the device memory, are packed instead: their vectors are `array<f32, 3>` (4-byte
// aligned, Rust `[f32; 3]`), so PairState, PairForce, PairContact and WallForce have 4-byte
// alignment and their arrays a stride of their size, with no padding (docs/ENGINES.md "GPU pair
// records"); vec3_of / packed3 convert, bit for bit.

// --- enum and flag constants (mirrored by gpu::layout consts, checked by tests/layout.rs) ---
const NO_CELL: u32 = 0xffffffffu;
const NONE: u32 = 0xffffffffu;
const WALL_PLANE: u32 = 0u;
const WALL_CYLINDER: u32 = 1u;
const WALL_PLATE: u32 = 2u;
// Wall direction along a coordinate axis (0, 1, 2) or not (3): aligned walls get the precise
// integer-anchored distance (anchor.wgsl), tilted ones plain f32.
const AXIS_NONE: u32 = 3u;
const STATE_VALID: u32 = 1u;
const STATE_WARM: u32 = 2u;
const CAUSE_NON_FINITE: u32 = 1u;
const CAUSE_OVERLAP: u32 = 2u;
const OVERLAP_PROJECTED: u32 = 0u;
const OVERLAP_DEEPEST_DISTANCE: u32 = 1u;
const EVENT_DISCHARGED: u32 = 0u;
const EVENT_ESCAPED: u32 = 1u;
const PROBE_PAIR: u32 = 0u;
const PROBE_PLANE: u32 = 1u;
const PROBE_CYLINDER: u32 = 2u;
const MAX_WALLS: u32 = 8u;
// The most contacts of a particle with one wall (a plate: face and two rim contacts): a plate's
// contact slots in the wall pool; planes and cylinders take one (pair_search.wgsl, near_walls).
const SLOTS_PER_WALL: u32 = 3u;

// Contact-law parameters of one pair type. Mirrors contact::law::PairParams.
struct ContactParams {
    effective_modulus: f32,   // E* (Pa)
    sliding_friction: f32,    // mu_s
    rolling_friction: f32,    // mu_r (m)
    normal_damping: f32,      // c_n, fraction of critical
    tangential_damping: f32,  // c_t
    poisson_ratio: f32,       // nu of the particle, for delta_t,max
    _pad0: u32,
    _pad1: u32,
}

// Scene constants that are data, not code shape (uniform).
struct SimParams {
    gravity_dt: vec4<f32>,       // xyz gravity (m/s^2); w time step dt (s)
    grid_origin: vec4<i32>,      // xyz grid origin in position quanta; w unused
    grid_origin_rem: vec4<f32>,  // xyz remainder of the grid origin (m); w 1/cell_size (1/m)
    grid_dims: vec4<u32>,        // xyz cells per axis; w total cells
    sink_quanta: i32,            // sink plane height z in quanta
    sink_rem: f32,               // remainder (m)
    has_sink: u32,
    n_particles: u32,
    n_walls: u32,
    scan_blocks: u32,            // blocks of SCAN_WORKGROUP_SIZE*4 cell counts
    events_capacity: u32,        // capacity of the discharge event list
    _pad0: u32,
    particle_params: ContactParams,
}

// Static data of a body, in a table of the scene's distinct bodies (Particle::body indexes it).
struct Body {
    semi_axes: vec4<f32>,         // xyz semi-axes a1, a2, a3 (m); w bounding radius (m)
    inertia_inv_mass: vec4<f32>,  // xyz principal moments of inertia (kg m^2); w 1/m (1/kg)
    radius_quanta: i32,           // sphere radius = radius_quanta * QUANTUM + radius_rem, split
    radius_rem: f32,              //   exactly from the f64 radius (anchor.wgsl)
    is_sphere: u32,               // 1 when the three semi-axes are exactly equal
    min_semi_axis: f32,           // (m), for the overlap sanity limit
}

// Dynamic per-particle state. Position = anchor * QUANTUM + offset (anchor.wgsl).
struct Particle {
    anchor: vec4<i32>,       // xyz position in quanta; w unused
    offset: vec4<f32>,       // xyz remainder (m), |offset| <= QUANTUM/2 after each drift; w unused
    velocity: vec4<f32>,     // xyz (m/s); w unused
    orientation: vec4<f32>,  // unit quaternion xyzw, body to world
    momentum: vec4<f32>,     // xyz coarse part of the body-frame angular momentum I omega_body
                             // (kg m^2/s, anchor.wgsl SplitVec); w unused
    momentum_fine: vec4<f32>, // xyz its fine part; w unused
    force: vec4<f32>,        // xyz contact force of the last evaluation (N); w unused
    torque: vec4<f32>,       // xyz contact torque (N m), world; w unused
    in_play: u32,             // 0: parked or removed (no contacts, no motion)
    generation: u32,         // bumped by place(): histories carry only between equal generations
    wall_mask: u32,          // bit s: the particle's wall slot s (from record_range.z) holds a contact
                             //   (walls.wgsl), read by gather.wgsl
    body: u32,               // its entry in `bodies`, the table of the scene's distinct bodies
}

// A packed vector of a pair or wall record and back: plain copies, no arithmetic.
fn packed3(v: vec3<f32>) -> array<f32, 3> {
    return array<f32, 3>(v.x, v.y, v.z);
}

fn vec3_of(a: array<f32, 3>) -> vec3<f32> {
    return vec3<f32>(a[0], a[1], a[2]);
}

// Contact history of an owned pair (i < j), in i's range of pair records (record_range[i]: first
// record, count), in the order of i's list: partner ids ascending. Packed: 20 B.
struct PairState {
    partner: u32,
    tag: u32,                    // pair_tag: STATE_VALID | STATE_WARM and both generations
    tangential: array<f32, 3>,   // accumulated tangential displacement (m), world
}

// The low bits of a generation a pair history keeps (mirrors gpu::layout::GENERATION_MASK).
const GENERATION_MASK: u32 = 0x7fffu;

// A history's tag: its flags in bits 0-1 and the low 15 bits of both particles' generations in
// bits 2-16 (i) and 17-31 (j). A history is read only at the step after it was written (or carried
// by that step's build), and a particle's generation grows by one per place(): the low bits then
// tell a stale history exactly as the whole counters would, unless 32768 places fall between two
// steps (docs/ENGINES.md "GPU pair records"). 0 is "no history".
fn pair_tag(flags: u32, generation_i: u32, generation_j: u32) -> u32 {
    return flags | ((generation_i & GENERATION_MASK) << 2u) | ((generation_j & GENERATION_MASK) << 17u);
}

// Whether a tag was written with these generations (its flags aside).
fn tag_generations_match(tag: u32, generation_i: u32, generation_j: u32) -> bool {
    return (tag >> 2u) == (pair_tag(0u, generation_i, generation_j) >> 2u);
}

// Warm starts of an owned pair's two deepest points, at the pair's record (scenes with
// ellipsoids only: sphere scenes bind a placeholder and never touch it).
// Packed: 24 B. No multipliers: Newton starts from warm_multiplier (deepest_point.wgsl).
struct PairWarm {
    warm_i: array<f32, 3>,   // deepest point of i in its body frame (m)
    warm_j: array<f32, 3>,   // same for j
}

// Force of an owned pair, at the pair's record: what the partner j receives, exactly -force_on_i
// and torque_on_j (gather_kick). The owner's own side is summed into its OwnLoad instead. Packed:
// 32 B.
struct PairForce {
    force_on_i: array<f32, 3>,   // (N)
    overlap: f32,                // normal overlap (m), 0 when apart
    torque_on_j: array<f32, 3>,  // (N m)
    contact: f32,                // 1 in contact, 0 apart
}

// A particle's force and torque from the pairs it owns, summed by pair_contacts in the order of
// its records (partner ids ascending), as the CPU's pair stage sums a slot's own pairs; gather_kick
// goes on from it. Packed: 24 B.
struct OwnLoad {
    force: array<f32, 3>,        // (N)
    torque: array<f32, 3>,       // (N m)
}

// Where an owned pair touches, at the pair's record, for observers and error reports; written
// only in contact (PairForce says whether it is). Packed: 28 B.
struct PairContact {
    lever_i: array<f32, 3>,      // contact point relative to the centre of i (m)
    normal: array<f32, 3>,       // unit normal from i into j
    reduced_radius: f32,         // R* (m)
}

// Contact history of one particle-wall contact slot of the wall pool (record_range.zw). Packed:
// 44 B.
struct WallState {
    warm: array<f32, 3>,         // cylinder warm start, body frame (m)
    tangential: array<f32, 3>,   // tangential displacement (m)
    point: array<f32, 3>,        // contact point relative to the grid origin (m), to match plate
                                 //   contacts across face/rim handovers and wall changes
    flags: u32,                  // STATE_VALID | STATE_WARM
    generation: u32,
}

// Force of one particle-wall contact slot of the wall pool. Packed: 60 B.
struct WallForce {
    force: array<f32, 3>,    // force on the particle (N)
    overlap: f32,            // normal overlap (m)
    torque: array<f32, 3>,   // (N m)
    lever: array<f32, 3>,    // contact point relative to the centre (m)
    contact: f32,            // 1 in contact, 0 apart
    normal: array<f32, 3>,   // unit normal from the particle into the wall
    reduced_radius: f32,     // R* (m), for error reports
}

// A wall (uniform array). Mirrors engine::Wall with its contact parameters.
struct Wall {
    kind: u32,                // WALL_PLANE, WALL_CYLINDER, WALL_PLATE
    slots: u32,               // contact slots a particle near it takes: SLOTS_PER_WALL for a plate, else 1
    aligned_axis: u32,        // 0, 1, 2 when `direction` is +-e_k exactly; AXIS_NONE otherwise
    _pad0: u32,
    anchor: vec4<i32>,        // reference point in quanta: plane point, axis point, plate centre
    anchor_rem: vec4<f32>,    // xyz remainder (m); w unused
    direction: vec4<f32>,     // xyz plane normal (out of the wall), cylinder axis, plate normal (up)
    radius_quanta: i32,       // cylinder radius or orifice radius, split like positions
    radius_rem: f32,
    radius: f32,              // the same radius as f32 (m)
    _pad1: u32,
    params: ContactParams,
}

// Contact geometry (contact::ContactGeometry), relative to the centre of i.
struct ContactGeom {
    normal_overlap: vec4<f32>,  // xyz unit normal i -> j (into the wall); w normal overlap (m)
    point_radius: vec4<f32>,    // xyz contact point (m); w reduced radius R* (m)
    deepest_i: vec4<f32>,       // xyz deepest point of i (m); w unused
    deepest_j: vec4<f32>,       // xyz deepest point of j or the wall point (m); w unused
    solve: vec4<u32>,           // x iterations; y converged; z cold start; w in contact
}

// First failure, overflow and solver counters of one submit (atomics on the GPU side).
struct Status {
    fail_step: atomic<u32>,          // first local step with an instability (NONE: none)
    fail_particle: atomic<u32>,      // smallest failing particle at that step
    fail_cause: atomic<u32>,         // CAUSE_* bits seen at that step
    overflow_step: atomic<u32>,      // first local step whose neighbour list overflowed
    overflow_particle: atomic<u32>,  // smallest overflowing particle at that step
    overflow_needed: atomic<u32>,    // largest candidate count seen in the submit
    solves_lo: atomic<u32>,          // deepest-point solves, 64-bit as lo/hi
    solves_hi: atomic<u32>,
    iterations_lo: atomic<u32>,      // their iterations, 64-bit
    iterations_hi: atomic<u32>,
    max_iterations: atomic<u32>,
    not_converged: atomic<u32>,
    cold_starts: atomic<u32>,
    rebuild: atomic<u32>,            // 1: some particle moved past the skin trigger this step, or
                                     //   the host asks for a build (list_rebuild.wgsl)
    pair_contacts: array<atomic<u32>, 2>,  // contacts per step, by step parity
    wall_contacts: array<atomic<u32>, 2>,
    builds: atomic<u32>,             // neighbour-list builds in the submit
    records_used: atomic<u32>,       // pair records allocated at the last build (pair_search.wgsl)
    records_needed: atomic<u32>,     // records a build needed when it outgrew the pool (0: never)
    records_peak: atomic<u32>,       // the most records a build of the submit allocated
    wall_slots_used: atomic<u32>,    // wall contact slots allocated at the last build (pair_search.wgsl)
    wall_slots_needed: atomic<u32>,  // slots a build needed when it outgrew the wall pool (0: never)
    wall_slots_peak: atomic<u32>,    // the most wall slots a build of the submit allocated
    _pad0: u32,
}

// A particle that passed the sink plane (EVENT_DISCHARGED) or left the grid (EVENT_ESCAPED).
struct DischargeEvent {
    particle: u32,
    step_lo: u32,   // absolute step count after the step in which it discharged, 64-bit
    step_hi: u32,
    kind: u32,
}

// Per-submit and per-step values (uniforms; StepInfo with a dynamic offset per step).
struct ChunkInfo {
    base_step_lo: u32,  // absolute step count before the submit, 64-bit
    base_step_hi: u32,
    _pad0: u32,
    _pad1: u32,
}

struct StepInfo {
    step: u32,     // step index within the submit
    initial: u32,  // 1: the evaluation at t = 0 (no kick, no drift, no history growth)
    _pad0: u32,
    _pad1: u32,
}

// Where a body is, for the contact probe (same representation as Particle).
struct Pose {
    anchor: vec4<i32>,
    offset: vec4<f32>,
    orientation: vec4<f32>,
}

// One case of `ellipdem contact --backend gpu`.
struct ProbeCase {
    kind: u32,   // PROBE_PAIR, PROBE_PLANE, PROBE_CYLINDER
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
    body_i: Body,
    body_j: Body,
    pose_i: Pose,
    pose_j: Pose,
    wall: Wall,
}

// Discharge events appended by kick_drift; `count` may exceed the capacity (then the host
// reports the loss). Rust mirrors the header as DischargeLog and the entries as DischargeEvent.
struct DischargeLog {
    count: atomic<u32>,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
    events: array<DischargeEvent>,
}
