//! Verlet neighbour lists with a skin (docs/ENGINES.md, "Neighbour lists"): candidate
//! pairs are the pairs whose bounding spheres are closer than the skin, particle–wall
//! candidates the particles whose bounding sphere is within the skin of a wall. The
//! lists are rebuilt only when some particle has moved more than half the skin since
//! the last build (then no pair can have closed the skin: each end moved less than
//! half of it), when a particle is placed, when a wall changes, and after a restore.
//! Bounding spheres are centred on the particle centre, so rotation never changes them;
//! with ellipsoids, a pair that stays separated along its centre line until the next
//! build is left out, and rotation counts towards the half skin (docs/ENGINES.md,
//! "Orientation margin").
//!
//! Contact histories live in the lists, one record per candidate, and are carried
//! across rebuilds by particle id. Every step tests the exact bounding-sphere overlap
//! of each candidate exactly as a fresh search would, so the skin changes which pairs
//! are looked at, never a result.

use super::bodies::Particles;
use super::broadphase::{CellList, GridSpec};
use crate::contact::geometry::WarmPoint;
use crate::contact::{center_line_gap, PairWarmStart};
use crate::engine::{Wall, WallHistory, WallSpec};
use glam::DVec3;
use rayon::prelude::*;

/// Per-pair history that survives from step to step. Whether the pair touched is kept
/// apart ([`NeighbourLists::touching`]): a flag here would pad 24 bytes to 32.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PairState {
    /// Accumulated tangential displacement (m); zero when not touching.
    pub tangential: DVec3,
}

/// A pair's deepest-point warm start as the lists keep it: both points' body-frame
/// offsets and multipliers in f32, 32 bytes where an `Option<PairWarmStart>` takes 72.
/// A warm start is only where the f64 Newton solve starts (docs/PHYSICS.md §2): it
/// converges to the same tolerance from the rounded start, so the rounding (6e-8 of the
/// offset, far below one step's motion of the deepest point) changes where the solve
/// starts, and what it finds only within that tolerance (trajectories differ in their
/// last bits from an f64 start). "None" is a NaN of its own payload in `i`'s multiplier,
/// a value no conversion of a solve's multiplier produces.
#[derive(Clone, Copy, Debug)]
pub struct StoredWarm([f32; 8]);

/// The bits of [`StoredWarm::NONE`]'s `i` multiplier: a quiet NaN with payload "WM".
const NO_WARM: u32 = 0x7fc0_574d;

impl StoredWarm {
    pub const NONE: StoredWarm =
        StoredWarm([0.0, 0.0, 0.0, f32::from_bits(NO_WARM), 0.0, 0.0, 0.0, 0.0]);

    pub fn of(warm: Option<PairWarmStart>) -> Self {
        let Some(w) = warm else { return Self::NONE };
        let (a, b) = (w.i.body_offset.as_vec3(), w.j.body_offset.as_vec3());
        let mut multiplier_i = w.i.multiplier as f32;
        if multiplier_i.to_bits() == NO_WARM {
            // A solve's own NaN of this payload (never seen) starts cold either way.
            multiplier_i = f32::NAN;
        }
        Self([
            a.x,
            a.y,
            a.z,
            multiplier_i,
            b.x,
            b.y,
            b.z,
            w.j.multiplier as f32,
        ])
    }

    #[inline]
    pub fn get(&self) -> Option<PairWarmStart> {
        let v = self.0;
        let point = |k: usize| WarmPoint {
            body_offset: DVec3::new(v[k] as f64, v[k + 1] as f64, v[k + 2] as f64),
            multiplier: v[k + 3] as f64,
        };
        (v[3].to_bits() != NO_WARM).then(|| PairWarmStart {
            i: point(0),
            j: point(4),
        })
    }
}

/// What a pair's second particle `j` receives, kept for its gather: `-force_on_i` and
/// `torque_on_j`. A pair that does not touch holds [`PartnerLoad::IDLE`], whose `+0`
/// force and `-0` torque leave any sum bitwise unchanged (`x - (+0) = x` and
/// `x + (-0) = x` for every `x`, signed zeros included), so the gather needs no branch.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PartnerLoad {
    pub force_on_i: DVec3,
    pub torque_on_j: DVec3,
}

impl PartnerLoad {
    pub const IDLE: PartnerLoad = PartnerLoad {
        force_on_i: DVec3::ZERO,
        torque_on_j: DVec3::new(-0.0, -0.0, -0.0),
    };
}

/// The sum of a slot's own pairs (those where it is `i`), by the partner's ascending
/// id, accumulated while they are evaluated and left in the slot's body force and
/// torque for the gather.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct OwnLoad {
    pub force: DVec3,
    pub torque: DVec3,
}

/// One contact of a particle with a wall: its history and this step's load.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WallEntry {
    pub history: WallHistory,
    /// Force and torque on the particle; [`WallEntry::IDLE`] when not touching.
    pub load: (DVec3, DVec3),
}

impl WallEntry {
    /// The load of an entry that does not touch: `-0` force and torque, which the
    /// gather's `x + (-0)` leaves bitwise unchanged for every `x`, signed zeros
    /// included (as [`PartnerLoad::IDLE`] does for pairs), so it needs no tag.
    pub const IDLE: (DVec3, DVec3) = (DVec3::splat(-0.0), DVec3::splat(-0.0));
}

/// A particle near a wall, with the contacts it has with it.
#[derive(Clone, Debug, PartialEq)]
pub struct WallRecord {
    pub slot: u32,
    pub wall: u32,
    /// Capacity: one contact for a plane or cylinder, three for a plate (face and two
    /// rim arcs); reserved at the build so that steps do not allocate.
    pub entries: Vec<WallEntry>,
}

/// The candidate lists of one build.
#[derive(Clone, Debug, Default)]
pub struct NeighbourLists {
    /// The second slot `j` of each candidate pair `(i, j)`, `id(i) < id(j)`, grouped
    /// by `i` in slot order, each group by ascending `id(j)`: the pairs of slot `i` are
    /// `pair_start[i]..pair_start[i+1]`, so `i` itself is not stored
    /// ([`NeighbourLists::owner_of`]).
    pub partner: Vec<u32>,
    pub pair_start: Vec<u32>,
    pub pairs: Vec<PairState>,
    /// Whether each pair was in contact at the last evaluation, parallel to `pairs`.
    pub touching: Vec<bool>,
    /// What each pair's `j` receives, parallel to `pairs`.
    pub partner_loads: Vec<PartnerLoad>,
    /// Warm starts of the deepest-point solver, parallel to `pairs`; empty when every
    /// particle is a sphere (the closed form needs none).
    pub warm: Vec<StoredWarm>,
    /// For each slot, the pairs in which it is `j`, by ascending `id(i)`. A slot's force
    /// is its own-pair sum, then these, then its walls: each part in ascending partner
    /// id, so a sum never depends on memory order or thread count.
    pub incidence_start: Vec<u32>,
    pub incidence: Vec<u32>,
    /// Wall candidates ordered by slot, then wall: slot `k`'s are
    /// `wall_start[k]..wall_start[k+1]`.
    pub walls: Vec<WallRecord>,
    pub wall_start: Vec<u32>,
}

/// Whether a particle whose bounding sphere (`center`, `reach`) might touch `wall`
/// before it moves by `skin`: conservative versions of the walls' own bounding tests
/// (`contact::walls`), widened by the skin.
pub fn near_wall(wall: &Wall, center: DVec3, reach: f64, skin: f64) -> bool {
    match wall {
        Wall::Plane(p) => (center - p.point).dot(p.normal) < reach + skin,
        Wall::Cylinder(c) => {
            let v = center - c.axis_point;
            let radial = v - c.axis * v.dot(c.axis);
            radial.length() + reach + skin > c.radius
        }
        Wall::Plate(p) => (center - p.center).dot(p.normal).abs() < reach + skin,
    }
}

/// Slots per chunk of parallel work in list building.
const BUILD_CHUNK: usize = 256;

/// Relative slack on the orientation margin, far above the rounding of the gap (a few
/// units in the last place of `|s|`), so that the step's own centre-line test, computed
/// from the body matrices rather than the quaternions, agrees.
const MARGIN_SLACK: f64 = 1e-9;

/// How far from 1 an orientation's `|q|^2` may be for the margin to apply: far inside
/// [`MARGIN_SLACK`]. A restored f32 orientation is about 1e-7 off until the first drift
/// renormalises it, and its pairs are kept until then.
const UNIT_ORIENTATION: f64 = 1e-12;

/// The centre-line gap above which a pair of ellipsoids stays separated along its
/// centre line until the next build, while each particle's centre travel plus
/// `(a_max - a_min)` times its rotation angle stays below `skin/2` (docs/ENGINES.md,
/// "Orientation margin"): `m = skin + (e_i + e_j) asin(skin/|s|)`, with `e = a_max - a_min`
/// each body's departure from a sphere and `|s|` the centre distance at the build. The
/// first term is what the bodies' travel and rotation can take from the gap, the
/// second what turning the centre line can. `None` when `skin >= |s|` (no bound: such a
/// pair is always kept).
pub fn orientation_margin(skin: f64, excess_i: f64, excess_j: f64, distance: f64) -> Option<f64> {
    let x = skin / distance;
    if !(x < 1.0) {
        return None;
    }
    Some(skin + (excess_i + excess_j) * x.asin() + MARGIN_SLACK * distance)
}

/// What a pair carries from the previous build by id: its history, whether it touched
/// and its warm start.
type Carried = (PairState, bool, Option<PairWarmStart>);

/// The history a pair `(a, b)` (slots) carries from the previous build by id: none for
/// a first build or a particle placed since.
fn carried(particles: &Particles, previous: Option<&Previous>, a: usize, b: usize) -> Carried {
    let none = (PairState::default(), false, None);
    let Some(prev) = previous else { return none };
    if particles.fresh[a] || particles.fresh[b] {
        return none;
    }
    let (ida, idb) = (particles.id[a], particles.id[b]);
    let old_owner = prev.slot[ida as usize] as usize;
    match prev.lists.find_pair(old_owner, idb, prev.id) {
        Some(p) => (
            prev.lists.pairs[p],
            prev.lists.touching[p],
            prev.lists.warm.get(p).and_then(StoredWarm::get),
        ),
        None => none,
    }
}

/// Whether a pair of bounding-sphere candidates, at least one an ellipsoid, can be left
/// out of the lists: it stays separated along its centre line until the next build, so
/// every step would find it so and give it no force, and it carries no history. Each
/// step then treats it exactly as if it were listed (a separated pair keeps only the
/// warm start it has, and it has none), so leaving it out changes no result.
fn separated_beyond_margin(
    particles: &Particles,
    skin: f64,
    previous: Option<&Previous>,
    a: usize,
    b: usize,
) -> bool {
    let (shape_a, shape_b) = (particles.shape(a), particles.shape(b));
    if shape_a.is_sphere() && shape_b.is_sphere() {
        return false;
    }
    let unit =
        |k: usize| (particles.body[k].orientation.length_squared() - 1.0).abs() <= UNIT_ORIENTATION;
    if !(unit(a) && unit(b)) {
        return false;
    }
    let (distance, gap) = center_line_gap(shape_a, &particles.pose(a), shape_b, &particles.pose(b));
    let excess = |k: usize| particles.kind(k).departure();
    let Some(margin) = orientation_margin(skin, excess(a), excess(b), distance) else {
        return false;
    };
    if !(gap > margin) {
        return false;
    }
    let (state, touching, warm) = carried(particles, previous, a, b);
    state == PairState::default() && !touching && warm.is_none()
}

impl NeighbourLists {
    /// Pairs of slot `k` (as owner).
    /// (Empty before the first build.)
    pub fn pairs_of(&self, k: usize) -> std::ops::Range<usize> {
        match self.pair_start.get(k..k + 2) {
            Some(r) => r[0] as usize..r[1] as usize,
            None => 0..0,
        }
    }

    /// Wall candidates of slot `k` (empty before the first build).
    pub fn walls_of(&self, k: usize) -> std::ops::Range<usize> {
        match self.wall_start.get(k..k + 2) {
            Some(r) => r[0] as usize..r[1] as usize,
            None => 0..0,
        }
    }

    /// The stored state of pair `(id_i, id_j)`, `id_i < id_j`, if it is a candidate.
    pub fn find_pair(&self, particles_slot_of_i: usize, id_j: u32, id: &[u32]) -> Option<usize> {
        self.pairs_of(particles_slot_of_i)
            .find(|&p| id[self.partner[p] as usize] == id_j)
    }

    /// The slot `i` that owns pair `p`: the slot whose range holds it.
    pub fn owner_of(&self, p: usize) -> usize {
        self.pair_start
            .partition_point(|&start| start as usize <= p)
            - 1
    }
}

/// The previous lists with the ids they were built with, to carry histories from.
pub struct Previous<'a> {
    pub lists: &'a NeighbourLists,
    /// Slot -> id and id -> slot of the previous build.
    pub id: &'a [u32],
    pub slot: &'a [u32],
}

/// Interleaves the bits of three cell coordinates (Morton / Z-order): cells close in
/// space get close keys in all three directions, not only along x.
fn morton(c: [u32; 3]) -> u64 {
    fn spread(v: u32) -> u64 {
        let mut x = (v as u64) & 0x1f_ffff;
        x = (x | x << 32) & 0x1f00000000ffff;
        x = (x | x << 16) & 0x1f0000ff0000ff;
        x = (x | x << 8) & 0x100f00f00f00f00f;
        x = (x | x << 4) & 0x10c30c30c30c30c3;
        (x | x << 2) & 0x1249249249249249
    }
    spread(c[0]) | spread(c[1]) << 1 | spread(c[2]) << 2
}

/// New memory order: active particles along the Morton curve of their grid cells
/// (stable within a cell), then inactive ones.
pub fn cell_order(particles: &Particles, grid: &GridSpec) -> Vec<u32> {
    let n = particles.len();
    let mut keyed: Vec<(u64, u32)> = (0..n)
        .map(|k| {
            let key = if particles.active[k] {
                morton(grid.cell_coords(particles.body[k].position))
            } else {
                u64::MAX
            };
            (key, k as u32)
        })
        .collect();
    keyed.sort_unstable();
    keyed.into_iter().map(|(_, k)| k).collect()
}

/// Builds the lists for the particles as they are now (`skin` wide), carrying contact
/// histories from `previous` by particle id (none for fresh particles). `keep_warm`
/// (some particle is not a sphere) keeps deepest-point warm starts and leaves out the
/// pairs [`separated_beyond_margin`].
pub fn build(
    particles: &Particles,
    grid: &GridSpec,
    skin: f64,
    walls: &[WallSpec],
    keep_warm: bool,
    previous: Option<Previous>,
) -> NeighbourLists {
    let previous = previous.as_ref();
    let n = particles.len();
    // Cell list over slots: the active slots of each cell, ascending.
    let positions: Vec<DVec3> = particles.body.iter().map(|b| b.position).collect();
    let cells = CellList::build(grid, &positions, &particles.active);
    let (cell_start, in_cell) = (&cells.cell_start, &cells.sorted);

    // Candidate pairs, owned by the lower id, found chunk by chunk in parallel.
    let slots: Vec<usize> = (0..n).collect();
    let found: Vec<Vec<[u32; 2]>> = slots
        .par_chunks(BUILD_CHUNK)
        .map(|chunk| {
            let mut out = Vec::new();
            for &a in chunk {
                if !particles.active[a] {
                    continue;
                }
                let pa = particles.body[a].position;
                let ida = particles.id[a];
                let ra = particles.bounding_radius[a] + skin;
                let c = grid.cell_coords(pa);
                for cell in grid.neighbour_cells(c) {
                    let range = cell_start[cell] as usize..cell_start[cell + 1] as usize;
                    for &b in &in_cell[range] {
                        let b = b as usize;
                        if particles.id[b] <= ida {
                            continue;
                        }
                        let reach = ra + particles.bounding_radius[b];
                        if (particles.body[b].position - pa).length_squared() >= reach * reach
                            || (keep_warm
                                && separated_beyond_margin(particles, skin, previous, a, b))
                        {
                            continue;
                        }
                        out.push([a as u32, b as u32]);
                    }
                }
            }
            out
        })
        .collect();
    let mut ends: Vec<[u32; 2]> = found.concat();
    let mut pair_start = vec![0u32; n + 1];
    for e in &ends {
        pair_start[e[0] as usize + 1] += 1;
    }
    for k in 0..n {
        pair_start[k + 1] += pair_start[k];
    }
    // Each slot's own pairs by the partner's id: the second half of its force sum,
    // read in sequence.
    for k in 0..n {
        let range = pair_start[k] as usize..pair_start[k + 1] as usize;
        ends[range].sort_unstable_by_key(|e| particles.id[e[1] as usize]);
    }

    // Histories carried over by id.
    let carried: Vec<Carried> = ends
        .par_iter()
        .map(|&[a, b]| carried(particles, previous, a as usize, b as usize))
        .collect();
    let pairs = carried.iter().map(|c| c.0).collect();
    let touching = carried.iter().map(|c| c.1).collect();
    let warm = if keep_warm {
        carried.iter().map(|c| StoredWarm::of(c.2)).collect()
    } else {
        Vec::new()
    };

    // Incidence: the pairs in which each slot is the second particle, by the first
    // particle's id (all below the slot's own id): the first half of its force sum.
    let mut incidence_start = vec![0u32; n + 1];
    for e in &ends {
        incidence_start[e[1] as usize + 1] += 1;
    }
    for k in 0..n {
        incidence_start[k + 1] += incidence_start[k];
    }
    let mut fill = incidence_start.clone();
    let mut incidence = vec![0u32; ends.len()];
    for (p, e) in ends.iter().enumerate() {
        incidence[fill[e[1] as usize] as usize] = p as u32;
        fill[e[1] as usize] += 1;
    }
    for k in 0..n {
        let range = incidence_start[k] as usize..incidence_start[k + 1] as usize;
        incidence[range].sort_unstable_by_key(|&p| particles.id[ends[p as usize][0] as usize]);
    }

    // Wall candidates, with their histories carried over.
    let mut wall_records = Vec::new();
    let mut wall_start = vec![0u32; n + 1];
    for k in 0..n {
        if particles.active[k] {
            let center = particles.body[k].position;
            for (w, spec) in walls.iter().enumerate() {
                if !near_wall(&spec.wall, center, particles.bounding_radius[k], skin) {
                    continue;
                }
                let mut entries = Vec::with_capacity(spec.wall.max_contacts());
                if let Some(prev) = previous {
                    if !particles.fresh[k] {
                        let old = prev.slot[particles.id[k] as usize] as usize;
                        if let Some(r) = prev.lists.walls[prev.lists.walls_of(old)]
                            .iter()
                            .find(|r| r.wall == w as u32)
                        {
                            entries.extend_from_slice(&r.entries);
                        }
                    }
                }
                wall_records.push(WallRecord {
                    slot: k as u32,
                    wall: w as u32,
                    entries,
                });
            }
        }
        wall_start[k + 1] = wall_records.len() as u32;
    }

    NeighbourLists {
        partner_loads: vec![PartnerLoad::IDLE; ends.len()],
        partner: ends.iter().map(|e| e[1]).collect(),
        pair_start,
        pairs,
        touching,
        warm,
        incidence_start,
        incidence,
        walls: wall_records,
        wall_start,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A pair's owner is the slot whose range holds it, empty ranges skipped.
    #[test]
    fn owner_of_finds_the_range_holding_a_pair() {
        let lists = NeighbourLists {
            pair_start: vec![0, 2, 2, 5, 5],
            ..Default::default()
        };
        let owners: Vec<usize> = (0..5).map(|p| lists.owner_of(p)).collect();
        assert_eq!(owners, vec![0, 0, 2, 2, 2]);
    }

    /// A stored warm start gives back what was stored rounded to f32, `None` included,
    /// whatever the multipliers hold (a solve's own NaN reads as a NaN, which starts
    /// cold like none); only the marker reads as none.
    #[test]
    fn stored_warm_starts_round_trip() {
        let point = |x: f64, m: f64| WarmPoint {
            body_offset: DVec3::new(x, -x, 0.5 * x),
            multiplier: m,
        };
        let rounded = |v: f64| v as f32 as f64;
        for m in [0.0, -0.0, 1.234_567_89e-3, f64::NAN, f64::INFINITY, -2.0] {
            let warm = PairWarmStart {
                i: point(1.234_567_891e-3, m),
                j: point(-2e-3, 0.25),
            };
            let back = StoredWarm::of(Some(warm)).get().expect("stored warm start");
            assert!(back.i.multiplier.is_nan() == m.is_nan());
            if !m.is_nan() {
                assert_eq!(back.i.multiplier.to_bits(), rounded(m).to_bits());
            }
            assert_eq!(back.i.body_offset, warm.i.body_offset.as_vec3().as_dvec3());
            let gap = (back.i.body_offset - warm.i.body_offset).length();
            assert!(gap <= 1e-7 * warm.i.body_offset.length());
            assert_eq!(back.j.multiplier, 0.25);
        }
        assert!(StoredWarm::of(None).get().is_none());
        assert!(StoredWarm::NONE.get().is_none());
    }

    /// The record sizes docs/ENGINES.md quotes.
    #[test]
    fn record_sizes_are_as_documented() {
        use std::mem::size_of;
        assert_eq!(size_of::<PairState>(), 24);
        assert_eq!(size_of::<PartnerLoad>(), 48);
        assert_eq!(size_of::<StoredWarm>(), 32);
        assert_eq!(size_of::<WallEntry>(), 144);
        assert_eq!(size_of::<WallRecord>(), 32);
        assert_eq!(size_of::<super::super::bodies::Body>(), 152);
        assert_eq!(size_of::<crate::contact::law::BodyMotion>(), 200);
    }
}
