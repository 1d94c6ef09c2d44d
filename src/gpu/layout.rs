//! `#[repr(C)]` Pod mirrors of `shaders/common/types.wgsl`: same names, field order and byte
//! offsets (checked against naga's reflection by `tests/layout.rs`, no GPU needed). Rules from
//! ARCHITECTURE.md: only 4-byte scalars and 16-byte vectors (`[f32; 4]` where WGSL has
//! `vec4<f32>`, with `w` given a meaning), explicit padding, enums and bools as `u32` with the
//! constants below defined on both sides. The pair and wall-slot records are packed: `[f32; 3]`
//! where WGSL has `array<f32, 3>`, 4-byte aligned, so that their arrays' stride is their size
//! (docs/ENGINES.md "GPU pair records").

use bytemuck::{Pod, Zeroable};

/// No cell: the particle is inactive (hash.wgsl).
pub const NO_CELL: u32 = u32::MAX;
/// "None" in status fields (no failing step, no overflow).
pub const NONE: u32 = u32::MAX;
pub const WALL_PLANE: u32 = 0;
pub const WALL_CYLINDER: u32 = 1;
pub const WALL_PLATE: u32 = 2;
/// A wall direction that is not a coordinate axis.
pub const AXIS_NONE: u32 = 3;
pub const STATE_VALID: u32 = 1;
pub const STATE_WARM: u32 = 2;
pub const CAUSE_NON_FINITE: u32 = 1;
pub const CAUSE_OVERLAP: u32 = 2;
pub const OVERLAP_PROJECTED: u32 = 0;
pub const OVERLAP_DEEPEST_DISTANCE: u32 = 1;
/// Kinds of `DischargeEvent`: a centre below the sink plane, and one outside the grid.
pub const EVENT_DISCHARGED: u32 = 0;
pub const EVENT_ESCAPED: u32 = 1;
pub const PROBE_PAIR: u32 = 0;
pub const PROBE_PLANE: u32 = 1;
pub const PROBE_CYLINDER: u32 = 2;
/// Walls a scene may have (the uniform array in bindings.wgsl).
pub const MAX_WALLS: u32 = 8;
/// The most contacts of a particle with one wall: a plate's, one face and two rim contacts
/// (contact::walls::MAX_PLATE_CONTACTS), the wall slots a particle near a plate takes; near a
/// plane or a cylinder it takes one (`Wall::slots`, docs/ENGINES.md "GPU wall slots").
pub const SLOTS_PER_WALL: u32 = 3;
// `Particle::wall_mask` has a bit per wall slot of the particle, and a wall's slot count fits
// the 2 bits of its field in the packed range (bindings.wgsl, wall_slot_count).
const _: () = assert!(SLOTS_PER_WALL * MAX_WALLS <= 32 && SLOTS_PER_WALL <= 3);

/// Every WGSL constant above, for the mirror check in `tests/layout.rs`.
pub const MIRRORED_CONSTANTS: &[(&str, u32)] = &[
    ("NO_CELL", NO_CELL),
    ("NONE", NONE),
    ("WALL_PLANE", WALL_PLANE),
    ("WALL_CYLINDER", WALL_CYLINDER),
    ("WALL_PLATE", WALL_PLATE),
    ("AXIS_NONE", AXIS_NONE),
    ("STATE_VALID", STATE_VALID),
    ("STATE_WARM", STATE_WARM),
    ("GENERATION_MASK", GENERATION_MASK),
    ("CAUSE_NON_FINITE", CAUSE_NON_FINITE),
    ("CAUSE_OVERLAP", CAUSE_OVERLAP),
    ("OVERLAP_PROJECTED", OVERLAP_PROJECTED),
    ("OVERLAP_DEEPEST_DISTANCE", OVERLAP_DEEPEST_DISTANCE),
    ("EVENT_DISCHARGED", EVENT_DISCHARGED),
    ("EVENT_ESCAPED", EVENT_ESCAPED),
    ("PROBE_PAIR", PROBE_PAIR),
    ("PROBE_PLANE", PROBE_PLANE),
    ("PROBE_CYLINDER", PROBE_CYLINDER),
    ("MAX_WALLS", MAX_WALLS),
    ("SLOTS_PER_WALL", SLOTS_PER_WALL),
];

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct ContactParams {
    pub effective_modulus: f32,
    pub sliding_friction: f32,
    pub rolling_friction: f32,
    pub normal_damping: f32,
    pub tangential_damping: f32,
    pub poisson_ratio: f32,
    pub _pad0: u32,
    pub _pad1: u32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct SimParams {
    pub gravity_dt: [f32; 4],
    pub grid_origin: [i32; 4],
    pub grid_origin_rem: [f32; 4],
    pub grid_dims: [u32; 4],
    pub sink_quanta: i32,
    pub sink_rem: f32,
    pub has_sink: u32,
    pub n_particles: u32,
    pub n_walls: u32,
    pub scan_blocks: u32,
    pub events_capacity: u32,
    pub _pad0: u32,
    pub particle_params: ContactParams,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct Body {
    pub semi_axes: [f32; 4],
    pub inertia_inv_mass: [f32; 4],
    pub radius_quanta: i32,
    pub radius_rem: f32,
    pub is_sphere: u32,
    pub min_semi_axis: f32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct Particle {
    pub anchor: [i32; 4],
    pub offset: [f32; 4],
    pub velocity: [f32; 4],
    pub orientation: [f32; 4],
    /// Body-frame angular momentum as `momentum + momentum_fine` (anchor::split_momentum).
    pub momentum: [f32; 4],
    pub momentum_fine: [f32; 4],
    pub force: [f32; 4],
    pub torque: [f32; 4],
    pub in_play: u32,
    pub generation: u32,
    /// Bit `s`: the particle's wall slot `s` holds a contact this step (walls.wgsl); the
    /// gather reads only those.
    pub wall_mask: u32,
    /// Its entry in the table of distinct bodies (gpu::bodies).
    pub body: u32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct PairState {
    pub partner: u32,
    /// [`pair_tag`]: the flags and the low bits of both generations.
    pub tag: u32,
    pub tangential: [f32; 3],
}

/// The low bits of a generation a pair history keeps (shaders/common/types.wgsl).
pub const GENERATION_MASK: u32 = 0x7fff;

/// A pair history's tag, as `pair_tag` in shaders/common/types.wgsl: the flags in bits 0-1,
/// the low 15 bits of the generations of i and j in bits 2-16 and 17-31.
pub fn pair_tag(flags: u32, generation_i: u32, generation_j: u32) -> u32 {
    flags | ((generation_i & GENERATION_MASK) << 2) | ((generation_j & GENERATION_MASK) << 17)
}

/// Whether `tag` was written with these generations (its flags aside).
pub fn tag_generations_match(tag: u32, generation_i: u32, generation_j: u32) -> bool {
    tag >> 2 == pair_tag(0, generation_i, generation_j) >> 2
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct PairWarm {
    /// Deepest point of i in its body frame (no multiplier: `warm_multiplier`).
    pub warm_i: [f32; 3],
    pub warm_j: [f32; 3],
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct PairForce {
    pub force_on_i: [f32; 3],
    /// Normal overlap (m), 0 when apart.
    pub overlap: f32,
    pub torque_on_j: [f32; 3],
    /// 1 in contact, 0 apart.
    pub contact: f32,
}

/// A particle's force and torque from the pairs it owns, summed in record order by
/// `pair_contacts` (the CPU pair stage's own sum); `gather_kick` goes on from it.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct OwnLoad {
    pub force: [f32; 3],
    pub torque: [f32; 3],
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct PairContact {
    pub lever_i: [f32; 3],
    pub normal: [f32; 3],
    pub reduced_radius: f32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct WallState {
    /// Cylinder warm start (body frame).
    pub warm: [f32; 3],
    pub tangential: [f32; 3],
    pub point: [f32; 3],
    pub flags: u32,
    pub generation: u32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct WallForce {
    pub force: [f32; 3],
    pub overlap: f32,
    pub torque: [f32; 3],
    pub lever: [f32; 3],
    /// 1 in contact, 0 apart.
    pub contact: f32,
    pub normal: [f32; 3],
    pub reduced_radius: f32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct Wall {
    pub kind: u32,
    pub slots: u32,
    pub aligned_axis: u32,
    pub _pad0: u32,
    pub anchor: [i32; 4],
    pub anchor_rem: [f32; 4],
    pub direction: [f32; 4],
    pub radius_quanta: i32,
    pub radius_rem: f32,
    pub radius: f32,
    pub _pad1: u32,
    pub params: ContactParams,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct ContactGeom {
    pub normal_overlap: [f32; 4],
    pub point_radius: [f32; 4],
    pub deepest_i: [f32; 4],
    pub deepest_j: [f32; 4],
    pub solve: [u32; 4],
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct Status {
    pub fail_step: u32,
    pub fail_particle: u32,
    pub fail_cause: u32,
    pub overflow_step: u32,
    pub overflow_particle: u32,
    pub overflow_needed: u32,
    pub solves_lo: u32,
    pub solves_hi: u32,
    pub iterations_lo: u32,
    pub iterations_hi: u32,
    pub max_iterations: u32,
    pub not_converged: u32,
    pub cold_starts: u32,
    pub rebuild: u32,
    pub pair_contacts: [u32; 2],
    pub wall_contacts: [u32; 2],
    pub builds: u32,
    pub records_used: u32,
    pub records_needed: u32,
    pub records_peak: u32,
    pub wall_slots_used: u32,
    pub wall_slots_needed: u32,
    pub wall_slots_peak: u32,
    pub _pad0: u32,
}

impl Status {
    /// The state before a submit: no failure, no overflow, counters at zero; `rebuild` asks
    /// the first step for a neighbour-list build (after the host moved or placed particles).
    pub fn cleared(rebuild: bool) -> Self {
        Self {
            fail_step: NONE,
            fail_particle: NONE,
            overflow_step: NONE,
            overflow_particle: NONE,
            rebuild: rebuild as u32,
            ..Self::default()
        }
    }
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct DischargeEvent {
    pub particle: u32,
    pub step_lo: u32,
    pub step_hi: u32,
    /// `EVENT_DISCHARGED` or `EVENT_ESCAPED`.
    pub kind: u32,
}

/// The header of WGSL `DischargeLog`; its `events` array follows at `size_of::<DischargeLog>()`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct DischargeLog {
    pub count: u32,
    pub _pad0: u32,
    pub _pad1: u32,
    pub _pad2: u32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct ChunkInfo {
    pub base_step_lo: u32,
    pub base_step_hi: u32,
    pub _pad0: u32,
    pub _pad1: u32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct StepInfo {
    pub step: u32,
    pub initial: u32,
    pub _pad0: u32,
    pub _pad1: u32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct Pose {
    pub anchor: [i32; 4],
    pub offset: [f32; 4],
    pub orientation: [f32; 4],
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct ProbeCase {
    pub kind: u32,
    pub _pad0: u32,
    pub _pad1: u32,
    pub _pad2: u32,
    pub body_i: Body,
    pub body_j: Body,
    pub pose_i: Pose,
    pub pose_j: Pose,
    pub wall: Wall,
}

/// Names of every struct in types.wgsl that has a mirror here (the reverse check of
/// `tests/layout.rs`: a WGSL struct missing from this list fails it).
pub const MIRRORED_STRUCTS: &[&str] = &[
    "ContactParams",
    "SimParams",
    "Body",
    "Particle",
    "PairState",
    "PairWarm",
    "PairForce",
    "OwnLoad",
    "PairContact",
    "WallState",
    "WallForce",
    "Wall",
    "ContactGeom",
    "Status",
    "DischargeEvent",
    "DischargeLog",
    "ChunkInfo",
    "StepInfo",
    "Pose",
    "ProbeCase",
];

#[cfg(test)]
mod tag_tests {
    use super::*;

    /// A tag tells the generations it was written with from the next ones (one `place` of
    /// either particle), whatever the flags, and keeps the flags in its low bits; only a jump of
    /// 2^15 places between two steps would alias (docs/ENGINES.md "GPU pair records").
    #[test]
    fn a_pair_tag_tells_the_next_generation_of_either_particle() {
        for (gi, gj) in [(0, 0), (1, 7), (GENERATION_MASK, 3), (70_000, u32::MAX)] {
            for flags in [STATE_VALID, STATE_VALID | STATE_WARM, STATE_WARM] {
                let tag = pair_tag(flags, gi, gj);
                assert_eq!(tag & 3, flags);
                assert!(tag_generations_match(tag, gi, gj));
                assert!(!tag_generations_match(tag, gi.wrapping_add(1), gj));
                assert!(!tag_generations_match(tag, gi, gj.wrapping_add(1)));
                assert!(tag_generations_match(tag, gi.wrapping_add(1 << 15), gj));
            }
        }
        assert_ne!(
            pair_tag(STATE_VALID, 0, 0),
            0,
            "a valid history is never `none`"
        );
    }
}
