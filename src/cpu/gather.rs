//! The gather (twin of `shaders/gather.wgsl`): each particle's force and torque summed
//! from its contacts in a fixed order, so that sums never depend on memory order or
//! thread count (docs/ENGINES.md, "Determinism").

use super::neighbours::NeighbourLists;
use super::prefetch::prefetch_element;
use glam::DVec3;

/// Incidence entries between a partner load's prefetch and its gather.
pub const GATHER_AHEAD: usize = 8;

/// Force and torque on slot `k` from its contacts: its own pairs (partners of higher
/// id, ascending, summed as they were evaluated: `own`, which the pair stage left in
/// the body), then the loads its partners of lower id left it (ascending), then walls
/// in scene order, each wall's contacts in the order the wall gave them.
pub fn gather(lists: &NeighbourLists, k: usize, own: (DVec3, DVec3)) -> (DVec3, DVec3) {
    let (mut force, mut torque) = own;
    let range = lists.incidence_start[k] as usize..lists.incidence_start[k + 1] as usize;
    // The loads are spread over the whole pair array, and waiting for them was most of
    // the gather's time: each entry asks for the load [`GATHER_AHEAD`] entries on in
    // the incidence array (the next slots' first), a hint that changes no result.
    let ahead = lists
        .incidence
        .get(range.start + GATHER_AHEAD..)
        .unwrap_or(&[]);
    // Idle pairs hold +0 and -0, which change no sum: no branch.
    for (q, &p) in lists.incidence[range].iter().enumerate() {
        if let Some(&later) = ahead.get(q) {
            prefetch_element(&lists.partner_loads, later as usize);
        }
        let load = &lists.partner_loads[p as usize];
        force -= load.force_on_i;
        torque += load.torque_on_j;
    }
    for record in &lists.walls[lists.walls_of(k)] {
        for entry in &record.entries {
            // An idle entry holds -0, which changes no sum: no branch.
            let (f, t) = entry.load;
            force += f;
            torque += t;
        }
    }
    (force, torque)
}
