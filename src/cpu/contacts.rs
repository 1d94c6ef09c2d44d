//! The contact stage of the CPU engine: the candidate pairs evaluated in parallel by
//! groups of owner slots, each slot summing its own pairs (by the partner's ascending
//! id) as it goes and leaving each partner its load; the particle–wall candidates each
//! into their own record; then one gather per particle (`cpu::gather`) that adds, in a
//! fixed order, the loads its lower-id partners left it (by ascending id) and its walls
//! (in scene order). So results are bitwise the same for any thread count and any memory order,
//! and the pair's `j` receives exactly `-f` (action equals reaction bitwise).

use super::bodies::{world_inverse_inertia, Body, Motion, Particles};
use super::neighbours::{
    NeighbourLists, OwnLoad, PairState, PartnerLoad, StoredWarm, WallEntry, WallRecord,
};
use super::prefetch::prefetch_element;
use crate::contact::geometry::{SolverSettings, WarmPoint};
use crate::contact::law::{contact_force, BodyMotion, ContactForce, PairParams};
use crate::contact::walls::{cylinder_contact, for_each_plate_contact, plane_contact};
use crate::contact::{
    placed_pair_contact, sphere_pair, BodyMatrices, ContactGeometry, OverlapDefinition,
    PlacedEllipsoid, SolveOrder,
};
use crate::engine::{PairLoad, SolverStats, Wall, WallHistory, WallLoad, WallSpec};
use crate::shape::Pose;
use glam::{DMat3, DQuat, DVec3};
use rayon::prelude::*;

/// Owner slots per chunk of parallel pair work (about 100 to 500 candidate pairs); each
/// chunk reports into its own [`ChunkReport`]. Chunking never changes a result (each
/// candidate writes only its own records, each slot's own sum stays in one chunk, and
/// reports are merged order-free or by id).
pub const SLOT_CHUNK: usize = 32;

/// Particle–wall candidates per chunk: fewer than pairs, and each may need a Newton
/// solve (cylinder) or a rim search, so smaller chunks keep both threads busy.
pub const WALL_CHUNK: usize = 32;

/// Candidates between a partner's prefetch and its pair (about one owner slot).
pub const PREFETCH_AHEAD: usize = 4;

/// What one chunk of candidates tallies: integer statistics (order-free sums), the
/// first overlap beyond the model's range, and the loads for observers.
#[derive(Clone, Debug, Default)]
pub struct ChunkReport {
    pub stats: SolverStats,
    /// Candidate index and geometry of the first contact whose overlap is out of range.
    pub excess: Option<(usize, ContactGeometry)>,
    pub pair_loads: Vec<PairLoad>,
    pub wall_loads: Vec<WallLoad>,
}

impl ChunkReport {
    fn reset(&mut self) {
        self.stats = SolverStats::default();
        self.excess = None;
        self.pair_loads.clear();
        self.wall_loads.clear();
    }

    fn record_solve(&mut self, g: &ContactGeometry) {
        if g.iterations == 0 {
            return;
        }
        let s = &mut self.stats;
        s.solves += 1;
        s.total_iterations += g.iterations as u64;
        s.max_iterations = s.max_iterations.max(g.iterations);
        if !g.converged {
            s.not_converged += 1;
        }
        if g.cold_start {
            s.cold_starts += 1;
        }
    }
}

/// Everything a contact evaluation reads besides the candidate itself.
pub struct ContactContext<'a> {
    pub particles: &'a Particles,
    pub motions: &'a [Motion],
    /// Some pair type has rolling friction: the contact law reads the bodies' world
    /// inverse inertia (computed here, [`world_inverse_inertia`]).
    pub rolling: bool,
    /// Centre and bounding radius by slot (the same numbers as the particles').
    pub bounds: &'a [[f64; 4]],
    /// Rotation and shape matrix by slot; empty when every particle is a sphere.
    pub matrices: &'a [BodyMatrices],
    pub params: &'a PairParams,
    pub walls: &'a [WallSpec],
    pub overlap: OverlapDefinition,
    pub solver: &'a SolverSettings,
    /// Time over which tangential displacement accrues (0 when first priming forces).
    pub history_dt: f64,
    pub dt: f64,
    /// Overlap limit as a fraction of the smaller minimum semi-axis.
    pub max_overlap_fraction: f64,
    /// Keep each contact's load for observers.
    pub record_loads: bool,
    /// Every particle is a sphere.
    pub spheres_only: bool,
}

impl ContactContext<'_> {
    /// The contact law's view of slot `k`.
    fn body(&self, k: usize) -> BodyMotion {
        let b = self.bounds[k];
        let kind = self.particles.kind(k);
        let inverse_inertia = if self.rolling {
            // Only a body that is not isotropic asks for its rotation, and such a body
            // makes the scene keep matrices; a non-finite inertia (which no validated
            // scene has) gets NaN, which the kick then reports as a non-finite state.
            let rotation = || self.matrices.get(k).map_or(DMat3::NAN, |m| m.rotation);
            world_inverse_inertia(kind.inverse_inertia, rotation)
        } else {
            DMat3::ZERO
        };
        let inverse_mass = kind.inverse_mass;
        self.motions[k].with(DVec3::new(b[0], b[1], b[2]), inverse_mass, inverse_inertia)
    }

    /// One candidate pair: geometry and law, its history updated in `state` and
    /// `touching`; the
    /// forces when it touches. `SPHERES` is `spheres_only`, a constant so that the
    /// sphere scenes' loop holds only the closed form (no Newton, no warm start, and
    /// its geometry kept in registers rather than merged with the ellipsoid branch's
    /// through memory).
    fn pair<const SPHERES: bool>(
        &self,
        owner: &Owner,
        b: usize,
        (state, touching): (&mut PairState, &mut bool),
        warm: Option<&mut StoredWarm>,
        report: &mut ChunkReport,
        index: usize,
    ) -> Option<ContactForce> {
        let a = owner.slot;
        let p = self.particles;
        // The bounding-sphere test `pair_contact` starts with, on the stored radii (the
        // same numbers): most candidates of a skinned list stop here.
        let (ba, bb) = (owner.bounds, self.bounds[b]);
        let reach = ba[3] + bb[3];
        let separation = DVec3::new(bb[0], bb[1], bb[2]) - DVec3::new(ba[0], ba[1], ba[2]);
        let apart = separation.length_squared() >= reach * reach;
        if apart || !(owner.active && p.active[b]) {
            if let Some(w) = warm {
                *w = StoredWarm::NONE;
            }
            if *touching {
                *touching = false;
                state.tangential = DVec3::ZERO;
            }
            return None;
        }
        let (geometry, next_warm) = if SPHERES {
            // Sphere pairs take the closed form directly: the bounding radius is the
            // radius, and orientation plays no part (what `pair_contact` does for them).
            let pose = |b: [f64; 4]| Pose::new(DVec3::new(b[0], b[1], b[2]), DQuat::IDENTITY);
            (sphere_pair(ba[3], &pose(ba), bb[3], &pose(bb)), None)
        } else {
            let placed = |k: usize, b: [f64; 4]| PlacedEllipsoid {
                shape: p.shape(k),
                center: DVec3::new(b[0], b[1], b[2]),
                matrices: &self.matrices[k],
            };
            // A pair that touched at the last step most likely still does, so both of its
            // solves are needed: side by side they take less time (the same bits).
            let order = if *touching {
                SolveOrder::Lockstep
            } else {
                SolveOrder::Sequential
            };
            placed_pair_contact(
                &placed(a, ba),
                &placed(b, bb),
                warm.as_ref().and_then(|w| w.get()),
                self.overlap,
                self.solver,
                order,
            )
        };
        if let Some(w) = warm {
            *w = StoredWarm::of(next_warm);
        }
        report.record_solve(&geometry);
        if !geometry.in_contact {
            *touching = false;
            state.tangential = DVec3::ZERO;
            return None;
        }
        let (f, history) = contact_force(
            &geometry,
            self.params,
            &owner.body,
            &self.body(b),
            state.tangential,
            self.history_dt,
            self.dt,
        );
        *touching = true;
        state.tangential = history;
        report.stats.pair_contacts += 1;
        let scale = p.kind(a).min_semi_axis.min(p.kind(b).min_semi_axis);
        if report.excess.is_none() && geometry.overlap > self.max_overlap_fraction * scale {
            report.excess = Some((index, geometry));
        }
        if self.record_loads {
            report.pair_loads.push(PairLoad {
                i: p.id[a],
                j: p.id[b],
                point: geometry.point,
                force_on_i: f.force_on_i,
                normal: geometry.normal,
                overlap: geometry.overlap,
            });
        }
        Some(f)
    }

    /// The pairs of one slot (`view`: its range of the lists, starting at candidate
    /// `first`), in sequence: the slot's own sum, and each partner's load.
    fn slot_pairs<const SPHERES: bool>(
        &self,
        slot: usize,
        first: usize,
        view: SlotPairs,
        ahead: &[u32],
        report: &mut ChunkReport,
    ) -> OwnLoad {
        let mut own = OwnLoad::default();
        let mut warm = view.warm;
        // Every pair of the slot has it as `i` (`NeighbourLists::partner`).
        let owner = Owner {
            slot,
            bounds: self.bounds[slot],
            active: self.particles.active[slot],
            body: self.body(slot),
        };
        let states = view.pairs.iter_mut().zip(view.touching.iter_mut());
        let candidates = view.partner.iter().zip(states).zip(view.partner_loads);
        for (q, ((&j, (s, touching)), load)) in candidates.enumerate() {
            if let Some(&later) = ahead.get(q) {
                self.prefetch_partner::<SPHERES>(later as usize);
            }
            let was_touching = *touching;
            // Sphere lists keep no warm starts: known at compile time.
            let w = if SPHERES {
                None
            } else {
                warm.as_mut().map(|w| &mut w[q])
            };
            match self.pair::<SPHERES>(&owner, j as usize, (s, touching), w, report, first + q) {
                Some(f) => {
                    own.force += f.force_on_i;
                    own.torque += f.torque_on_i;
                    *load = PartnerLoad {
                        force_on_i: f.force_on_i,
                        torque_on_j: f.torque_on_j,
                    };
                }
                None if was_touching => *load = PartnerLoad::IDLE,
                None => {}
            }
        }
        own
    }

    /// Asks the cache for what a pair reads of its partner `j` (bounds, motion, kind),
    /// [`PREFETCH_AHEAD`] candidates before the pair needs it: the partners are spread
    /// over the slots around the owner (docs/ENGINES.md, "Memory order"), and their
    /// reads were the pair loop's longest waits. A hint only: no result depends on it.
    /// Ellipsoids add the partner's body matrices, the first reads of the centre-line
    /// test.
    #[inline(always)]
    fn prefetch_partner<const SPHERES: bool>(&self, j: usize) {
        prefetch_element(self.bounds, j);
        prefetch_element(self.motions, j);
        prefetch_element(&self.particles.kinds.of_slot, j);
        if !SPHERES {
            prefetch_element(self.matrices, j);
        }
    }

    /// One particle near one wall: its contacts with it, matched to their histories.
    fn wall(&self, record: &mut WallRecord, report: &mut ChunkReport, index: usize) {
        let k = record.slot as usize;
        let p = self.particles;
        let spec = &self.walls[record.wall as usize];
        let capacity = record.entries.capacity();
        let mut old = [None; crate::contact::walls::MAX_PLATE_CONTACTS];
        for (slot, e) in old.iter_mut().zip(record.entries.drain(..)) {
            *slot = Some(e.history);
        }
        if !p.active[k] {
            return;
        }
        let old = &old[..];
        let shape = p.shape(k);
        let pose = p.pose(k);
        let mut visit = |geometry: ContactGeometry, warm: Option<WarmPoint>, newton: bool| {
            // The rim is solved by bracketed root finding, not Newton: kept out of the
            // Newton statistics.
            if newton {
                report.record_solve(&geometry);
            }
            let mut entry = WallEntry {
                history: WallHistory {
                    wall: record.wall,
                    point: geometry.point,
                    tangential: DVec3::ZERO,
                    warm,
                },
                load: WallEntry::IDLE,
            };
            if geometry.in_contact {
                // Nearest previous contact with this wall within the particle size.
                let previous = old
                    .iter()
                    .flatten()
                    .filter(|h| (h.point - geometry.point).length() < p.bounding_radius[k])
                    .min_by(|a, b| {
                        (a.point - geometry.point)
                            .length()
                            .total_cmp(&(b.point - geometry.point).length())
                    });
                let (f, tangential) = contact_force(
                    &geometry,
                    &spec.params,
                    &self.body(k),
                    &BodyMotion::WALL,
                    previous.map_or(DVec3::ZERO, |h| h.tangential),
                    self.history_dt,
                    self.dt,
                );
                entry.history.tangential = tangential;
                entry.load = (f.force_on_i, f.torque_on_i);
                report.stats.wall_contacts += 1;
                if report.excess.is_none()
                    && geometry.overlap > self.max_overlap_fraction * p.kind(k).min_semi_axis
                {
                    report.excess = Some((index, geometry));
                }
                if self.record_loads {
                    report.wall_loads.push(WallLoad {
                        wall: record.wall,
                        particle: p.id[k],
                        point: geometry.point,
                        force: -f.force_on_i,
                        normal: geometry.normal,
                    });
                }
            }
            if geometry.in_contact || warm.is_some() {
                if record.entries.len() == capacity {
                    // More contacts with one wall than its geometry allows
                    // (`Wall::max_contacts`): keep them rather than drop a force.
                    record.entries.reserve(1);
                }
                record.entries.push(entry);
            }
        };
        match &spec.wall {
            Wall::Plane(plane) => visit(plane_contact(shape, &pose, plane), None, false),
            Wall::Cylinder(cyl) => {
                let warm = old.first().copied().flatten().and_then(|h| h.warm);
                let (g, w) = cylinder_contact(shape, &pose, cyl, warm, self.overlap, self.solver);
                visit(g, w, true)
            }
            Wall::Plate(plate) => {
                for_each_plate_contact(shape, &pose, plate, |c| visit(c.geometry, None, false))
            }
        }
    }
}

/// What every pair of one slot reads of the slot itself, read once for all of them.
struct Owner {
    slot: usize,
    bounds: [f64; 4],
    active: bool,
    /// The contact law's view of the slot (`ContactContext::body`).
    body: BodyMotion,
}

/// A run of slots' share of the pair arrays (their pairs are contiguous).
struct SlotPairs<'a> {
    partner: &'a [u32],
    pairs: &'a mut [PairState],
    touching: &'a mut [bool],
    partner_loads: &'a mut [PartnerLoad],
    /// `None` when the lists keep no warm starts (spheres only).
    warm: Option<&'a mut [StoredWarm]>,
}

impl<'a> SlotPairs<'a> {
    /// The first `mid` pairs, and the rest.
    fn split_at(self, mid: usize) -> (SlotPairs<'a>, SlotPairs<'a>) {
        let (e0, e1) = self.partner.split_at(mid);
        let (p0, p1) = self.pairs.split_at_mut(mid);
        let (t0, t1) = self.touching.split_at_mut(mid);
        let (l0, l1) = self.partner_loads.split_at_mut(mid);
        let (w0, w1) = match self.warm {
            Some(w) => {
                let (w0, w1) = w.split_at_mut(mid);
                (Some(w0), Some(w1))
            }
            None => (None, None),
        };
        let view = |partner, pairs, touching, partner_loads, warm| SlotPairs {
            partner,
            pairs,
            touching,
            partner_loads,
            warm,
        };
        (view(e0, p0, t0, l0, w0), view(e1, p1, t1, l1, w1))
    }
}

/// Evaluates every candidate pair, [`SLOT_CHUNK`] owner slots to a chunk, chunks in
/// parallel (split in halves without allocating). Each slot's own-pair sum goes into
/// its body's force and torque (`bodies`, in slot order), where the gather goes on
/// from it: no per-slot array in between.
pub fn evaluate_pairs(
    ctx: &ContactContext,
    lists: &mut NeighbourLists,
    bodies: &mut [Body],
    reports: &mut Vec<ChunkReport>,
) {
    let n = bodies.len();
    reports.resize_with(n.div_ceil(SLOT_CHUNK), ChunkReport::default);
    let NeighbourLists {
        partner,
        pair_start,
        pairs,
        touching,
        partner_loads,
        warm,
        ..
    } = lists;
    let view = SlotPairs {
        partner,
        pairs,
        touching,
        partner_loads,
        warm: (!warm.is_empty()).then_some(&mut warm[..]),
    };
    if ctx.spheres_only {
        evaluate_slots::<true>(ctx, pair_start, 0, view, bodies, reports);
    } else {
        evaluate_slots::<false>(ctx, pair_start, 0, view, bodies, reports);
    }
}

/// Slots `first_slot..first_slot + bodies.len()`, whose pairs are `view`, one chunk per
/// report: a single chunk in sequence, more by halves in parallel.
fn evaluate_slots<const SPHERES: bool>(
    ctx: &ContactContext,
    pair_start: &[u32],
    first_slot: usize,
    view: SlotPairs,
    bodies: &mut [Body],
    reports: &mut [ChunkReport],
) {
    if let [report] = reports {
        report.reset();
        let SlotPairs {
            partner,
            pairs,
            touching,
            partner_loads,
            mut warm,
        } = view;
        let base = pair_start[first_slot] as usize;
        for (k, body) in (first_slot..).zip(bodies.iter_mut()) {
            // Slot k's pairs, as offsets into this chunk's share of the lists.
            let mine = pair_start[k] as usize - base..pair_start[k + 1] as usize - base;
            let view = SlotPairs {
                partner: &partner[mine.clone()],
                pairs: &mut pairs[mine.clone()],
                touching: &mut touching[mine.clone()],
                partner_loads: &mut partner_loads[mine.clone()],
                warm: warm.as_deref_mut().map(|w| &mut w[mine.clone()]),
            };
            let ahead = partner.get(mine.start + PREFETCH_AHEAD..).unwrap_or(&[]);
            let own = ctx.slot_pairs::<SPHERES>(k, base + mine.start, view, ahead, report);
            body.force = own.force;
            body.torque = own.torque;
        }
        return;
    }
    if reports.is_empty() {
        return;
    }
    let half = reports.len() / 2;
    let mid_slot = first_slot + half * SLOT_CHUNK;
    let (r0, r1) = reports.split_at_mut(half);
    let (o0, o1) = bodies.split_at_mut(half * SLOT_CHUNK);
    let (v0, v1) = view.split_at((pair_start[mid_slot] - pair_start[first_slot]) as usize);
    rayon::join(
        || evaluate_slots::<SPHERES>(ctx, pair_start, first_slot, v0, o0, r0),
        || evaluate_slots::<SPHERES>(ctx, pair_start, mid_slot, v1, o1, r1),
    );
}

/// Evaluates every particle–wall candidate, in parallel chunks.
pub fn evaluate_walls(
    ctx: &ContactContext,
    lists: &mut NeighbourLists,
    reports: &mut Vec<ChunkReport>,
) {
    reports.resize_with(lists.walls.len().div_ceil(WALL_CHUNK), ChunkReport::default);
    lists
        .walls
        .par_chunks_mut(WALL_CHUNK)
        .zip(reports.par_iter_mut())
        .enumerate()
        .for_each(|(c, (records, report))| {
            report.reset();
            for (k, r) in records.iter_mut().enumerate() {
                ctx.wall(r, report, c * WALL_CHUNK + k);
            }
        });
}
