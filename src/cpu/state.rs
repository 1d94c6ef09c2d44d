//! The CPU engine's state by particle id: what checkpoints hold (`EngineState`), built
//! from the slot-ordered storage and restored into it.

use super::bodies::Body;
use super::neighbours::{NeighbourLists, PairState, StoredWarm, WallEntry, WallRecord};
use super::CpuEngine;
use crate::engine::{EngineState, MomentumFrame, PairHistory};
use crate::error::{Error, Result};

impl CpuEngine {
    /// The complete dynamic state, keyed by id. Pair histories are listed by the lower
    /// id with partners ascending; a particle placed since the last list build has none.
    pub(super) fn engine_state(&self) -> EngineState {
        let p = &self.particles;
        let l = &self.lists;
        let n = p.len();
        let slots: Vec<usize> = p.slot.iter().map(|&k| k as usize).collect();
        let mut pair_history = vec![Vec::new(); n];
        for (a, q) in (0..n).flat_map(|a| l.pairs_of(a).map(move |q| (a, q))) {
            let (b, s) = (l.partner[q] as usize, &l.pairs[q]);
            let w = l.warm.get(q).and_then(StoredWarm::get);
            if p.fresh[a] || p.fresh[b] || !(l.touching[q] || w.is_some()) {
                continue;
            }
            pair_history[p.id[a] as usize].push(PairHistory {
                partner: p.id[b],
                tangential: s.tangential,
                warm: w,
            });
        }
        for list in &mut pair_history {
            list.sort_by_key(|h: &PairHistory| h.partner);
        }
        let wall_history = slots
            .iter()
            .map(|&k| {
                if p.fresh[k] {
                    return Vec::new();
                }
                l.walls[l.walls_of(k)]
                    .iter()
                    .flat_map(|r| r.entries.iter().map(|e| e.history))
                    .collect()
            })
            .collect();
        EngineState {
            step: self.step,
            position: slots.iter().map(|&k| p.body[k].position).collect(),
            velocity: slots.iter().map(|&k| p.body[k].velocity).collect(),
            orientation: slots.iter().map(|&k| p.body[k].orientation).collect(),
            momentum: slots.iter().map(|&k| p.body[k].momentum).collect(),
            momentum_frame: MomentumFrame::IsotropicWorld,
            force: slots.iter().map(|&k| p.body[k].force).collect(),
            torque: slots.iter().map(|&k| p.body[k].torque).collect(),
            active: slots.iter().map(|&k| p.active[k]).collect(),
            pair_history,
            wall_history,
            walls: self.walls.clone(),
            stats: self.stats,
        }
    }

    /// Restores a saved state (checkpoint) into an engine built from the same setup.
    /// The lists are rebuilt at once, carrying the saved histories.
    pub fn restore(&mut self, state: EngineState) -> Result<()> {
        let n = self.particles.len();
        state.check_sizes(n, self.walls.len())?;
        // Back to id order, then the saved histories as lists in id space.
        let by_id: Vec<u32> = self.particles.slot.clone();
        self.particles.permute(&by_id);
        let p = &self.particles;
        let inertia: Vec<glam::DVec3> = (0..n).map(|k| p.kind(k).inertia).collect();
        let state = state.in_momentum_frame(MomentumFrame::IsotropicWorld, &inertia);
        let p = &mut self.particles;
        for i in 0..n {
            p.body[i] = Body {
                position: state.position[i],
                velocity: state.velocity[i],
                orientation: state.orientation[i],
                momentum: state.momentum[i],
                force: state.force[i],
                torque: state.torque[i],
            };
            p.active[i] = state.active[i];
            p.fresh[i] = false;
        }
        let mut saved = NeighbourLists {
            pair_start: vec![0; n + 1],
            wall_start: vec![0; n + 1],
            ..Default::default()
        };
        for (i, list) in state.pair_history.iter().enumerate() {
            for h in list {
                if h.partner as usize >= n {
                    return Err(Error::Input {
                        context: "checkpoint".into(),
                        message: format!(
                            "pair history of particle {i} names partner {}, beyond the {n} particles",
                            h.partner
                        ),
                    });
                }
                saved.partner.push(h.partner);
                saved.pairs.push(PairState {
                    tangential: h.tangential,
                });
                saved.touching.push(false);
                saved.warm.push(StoredWarm::of(h.warm));
            }
            saved.pair_start[i + 1] = saved.partner.len() as u32;
        }
        for (i, list) in state.wall_history.iter().enumerate() {
            for h in list {
                if h.wall as usize >= state.walls.len() {
                    return Err(Error::Input {
                        context: "checkpoint".into(),
                        message: format!(
                            "wall history of particle {i} names wall {}, beyond the {} walls",
                            h.wall,
                            state.walls.len()
                        ),
                    });
                }
                let entry = WallEntry {
                    history: *h,
                    load: WallEntry::IDLE,
                };
                match saved.walls.last_mut() {
                    Some(r) if r.slot as usize == i && r.wall == h.wall => r.entries.push(entry),
                    _ => saved.walls.push(WallRecord {
                        slot: i as u32,
                        wall: h.wall,
                        entries: vec![entry],
                    }),
                }
            }
            saved.wall_start[i + 1] = saved.walls.len() as u32;
        }
        self.walls = state.walls;
        self.step = state.step;
        self.stats = state.stats;
        self.lists = saved;
        // Build from the saved lists: slots are ids now, as the build expects.
        self.rebuild();
        self.forces_ready = true;
        Ok(())
    }
}
