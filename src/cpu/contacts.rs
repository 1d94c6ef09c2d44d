//! The contact stage of the CPU engine: every candidate pair and particle–wall
//! candidate evaluated in parallel into its own record, then one gather per particle
//! that sums its contacts in a fixed order (partners by ascending id, then walls in
//! scene order), so results are bitwise the same for any thread count and any memory
//! order, and the pair's `j` receives exactly `-f` (action equals reaction bitwise).

use super::bodies::{Motion, Particles};
use super::neighbours::{NeighbourLists, PairState, WallEntry, WallRecord};
use crate::contact::geometry::{SolverSettings, WarmPoint};
use crate::contact::law::{contact_force, BodyMotion, PairParams};
use crate::contact::walls::{cylinder_contact, for_each_plate_contact, plane_contact};
use crate::contact::{pair_contact, ContactGeometry, OverlapDefinition, PairWarmStart};
use crate::engine::{PairLoad, SolverStats, Wall, WallHistory, WallLoad, WallSpec};
use crate::shape::Pose;
use glam::{DMat3, DVec3};
use rayon::prelude::*;

/// Candidate pairs per chunk of parallel work; each chunk reports into its own
/// [`ChunkReport`]. Chunking never changes a result (each candidate writes only its
/// own record; reports are merged order-free or by id).
pub const CHUNK: usize = 256;

/// Particle–wall candidates per chunk: fewer than pairs, and each may need a Newton
/// solve (cylinder) or a rim search, so smaller chunks keep both threads busy.
pub const WALL_CHUNK: usize = 32;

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
    /// World inverse inertia by slot; empty without rolling friction (nothing reads it).
    pub inverse_inertia: &'a [DMat3],
    /// Centre and bounding radius by slot (the same numbers as the particles').
    pub bounds: &'a [[f64; 4]],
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
        let inverse_inertia = self.inverse_inertia.get(k).copied().unwrap_or(DMat3::ZERO);
        self.motions[k].with(DVec3::new(b[0], b[1], b[2]), inverse_inertia)
    }

    /// One candidate pair: geometry and law, written into its own state.
    fn pair(
        &self,
        ends: [u32; 2],
        state: &mut PairState,
        warm: Option<&mut Option<PairWarmStart>>,
        report: &mut ChunkReport,
        index: usize,
    ) {
        let (a, b) = (ends[0] as usize, ends[1] as usize);
        let p = self.particles;
        // The bounding-sphere test `pair_contact` starts with, on the stored radii (the
        // same numbers): most candidates of a skinned list stop here.
        let (ba, bb) = (self.bounds[a], self.bounds[b]);
        let reach = ba[3] + bb[3];
        let separation = DVec3::new(bb[0], bb[1], bb[2]) - DVec3::new(ba[0], ba[1], ba[2]);
        let apart = separation.length_squared() >= reach * reach;
        if apart || !(p.active[a] && p.active[b]) {
            if let Some(w) = warm {
                *w = None;
            }
            if state.touching {
                state.touching = false;
                state.tangential = DVec3::ZERO;
            }
            return;
        }
        let old_warm = warm.as_ref().and_then(|w| **w);
        // Sphere pairs need only the centres (the closed form ignores orientation).
        let pose = |k: usize, b: [f64; 4]| {
            let center = DVec3::new(b[0], b[1], b[2]);
            if self.spheres_only {
                Pose::new(center, glam::DQuat::IDENTITY)
            } else {
                Pose::new(center, p.body[k].orientation)
            }
        };
        let (geometry, next_warm) = pair_contact(
            &p.shape[a],
            &pose(a, ba),
            &p.shape[b],
            &pose(b, bb),
            old_warm,
            self.overlap,
            self.solver,
        );
        if let Some(w) = warm {
            *w = next_warm;
        }
        report.record_solve(&geometry);
        if !geometry.in_contact {
            state.touching = false;
            state.tangential = DVec3::ZERO;
            return;
        }
        let (f, history) = contact_force(
            &geometry,
            self.params,
            &self.body(a),
            &self.body(b),
            state.tangential,
            self.history_dt,
            self.dt,
        );
        state.touching = true;
        state.tangential = history;
        state.force_on_i = f.force_on_i;
        state.torque_on_i = f.torque_on_i;
        state.torque_on_j = f.torque_on_j;
        report.stats.pair_contacts += 1;
        let scale = p.min_semi_axis[a].min(p.min_semi_axis[b]);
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
        let shape = &p.shape[k];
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
                load: None,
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
                entry.load = Some((f.force_on_i, f.torque_on_i, geometry.normal));
                report.stats.wall_contacts += 1;
                if report.excess.is_none()
                    && geometry.overlap > self.max_overlap_fraction * p.min_semi_axis[k]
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
                    // (`wall_capacity`): keep them rather than drop a force.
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

/// Evaluates every candidate pair, in parallel chunks.
pub fn evaluate_pairs(
    ctx: &ContactContext,
    lists: &mut NeighbourLists,
    reports: &mut Vec<ChunkReport>,
) {
    reports.resize_with(lists.ends.len().div_ceil(CHUNK), ChunkReport::default);
    let NeighbourLists {
        ends, pairs, warm, ..
    } = lists;
    if warm.is_empty() {
        (ends.par_chunks(CHUNK), pairs.par_chunks_mut(CHUNK))
            .into_par_iter()
            .zip(reports.par_iter_mut())
            .enumerate()
            .for_each(|(c, ((ends, states), report))| {
                report.reset();
                for (k, (e, s)) in ends.iter().zip(states).enumerate() {
                    ctx.pair(*e, s, None, report, c * CHUNK + k);
                }
            });
    } else {
        (
            ends.par_chunks(CHUNK),
            pairs.par_chunks_mut(CHUNK),
            warm.par_chunks_mut(CHUNK),
        )
            .into_par_iter()
            .zip(reports.par_iter_mut())
            .enumerate()
            .for_each(|(c, ((ends, states, warm), report))| {
                report.reset();
                for (k, ((e, s), w)) in ends.iter().zip(states).zip(warm).enumerate() {
                    ctx.pair(*e, s, Some(w), report, c * CHUNK + k);
                }
            });
    }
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

/// Force and torque on slot `k` from its contacts: pairs by the partner's ascending id,
/// then walls in scene order, each wall's contacts in the order the wall gave them.
pub fn gather(lists: &NeighbourLists, k: usize) -> (DVec3, DVec3) {
    let mut force = DVec3::ZERO;
    let mut torque = DVec3::ZERO;
    let range = lists.incidence_start[k] as usize..lists.incidence_start[k + 1] as usize;
    // Partners of lower id (pairs they own), ascending...
    for &p in &lists.incidence[range] {
        let s = &lists.pairs[p as usize];
        if s.touching {
            force -= s.force_on_i;
            torque += s.torque_on_j;
        }
    }
    // ...then partners of higher id (pairs k owns), ascending, in sequence.
    for s in &lists.pairs[lists.pairs_of(k)] {
        if s.touching {
            force += s.force_on_i;
            torque += s.torque_on_i;
        }
    }
    for record in &lists.walls[lists.walls_of(k)] {
        for entry in &record.entries {
            if let Some((f, t, _)) = entry.load {
                force += f;
                torque += t;
            }
        }
    }
    (force, torque)
}
