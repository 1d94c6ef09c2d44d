//! A model of the device memory traffic of one step, per particle: the bytes each kernel reads
//! and writes, counted from the records it touches (`shaders/*.wgsl`) at the sizes of their
//! `gpu::layout` twins, with the touch counts a run measured (list entries, contacts, builds).
//! It is a model, not a measurement: every touch of a record counts its bytes once, with no
//! cache between kernels, and reads of a partner's records (its particle and body in the pair
//! kernel, its pair loads in the gather) are counted apart, since they are served by
//! caches when storage follows the cells and by memory when the ids are mixed. A bandwidth
//! turns the sum into a bound on particle-steps per second (`ellipdem bench --bandwidth`).

use super::layout::{
    Body, OwnLoad, PairContact, PairForce, PairState, PairWarm, Particle, WallForce, WallState,
    SLOTS_PER_WALL,
};
use std::mem::size_of;

/// What a run measured, per particle in play and step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrafficInputs {
    /// List entries (candidates within the skin, each pair on both lists).
    pub list_entries: f64,
    /// Pair contacts (2 x pairs in contact / N).
    pub pair_contacts: f64,
    pub wall_contacts: f64,
    /// Neighbour-list builds per step.
    pub builds_per_step: f64,
    /// Particles per grid cell (N / cells): a build's search reads 27 cells of them.
    pub particles_per_cell: f64,
    pub walls: u32,
    /// Wall contact slots per particle (what the builds handed out: the particles near a wall).
    pub wall_slots: f64,
    /// Share of the particles near some wall at the last build (those with wall slots): the
    /// others' wall kernel reads only their range.
    pub near_walls: f64,
    /// Whether the scene has a cylinder (its kernel reads one warm start per particle).
    pub has_cylinder: bool,
    /// Ellipsoid scenes keep deepest-point warm starts with the pair histories, a contact
    /// record (point and normal) per pair in contact and each body's orientation at the last
    /// build; a sphere scene none of these.
    pub warm_starts: bool,
}

/// One kernel's bytes per particle-step.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct KernelTraffic {
    pub kernel: &'static str,
    /// Reads of the particle's own records and of buffers it owns.
    pub read: f64,
    /// Reads of partners' records (cache hits when storage follows the cells).
    pub partner_read: f64,
    pub write: f64,
}

impl KernelTraffic {
    pub fn total(&self) -> f64 {
        self.read + self.partner_read + self.write
    }
}

/// The model's kernels for a step of a run with `inputs`; list builds weighted by their rate.
pub fn step_traffic(inputs: &TrafficInputs) -> Vec<KernelTraffic> {
    let b = |bytes: usize| bytes as f64;
    let (particle, body) = (b(size_of::<Particle>()), b(size_of::<Body>()));
    let (state, force) = (b(size_of::<PairState>()), b(size_of::<PairForce>()));
    let (warm, contact) = (b(size_of::<PairWarm>()), b(size_of::<PairContact>()));
    let own_load = b(size_of::<OwnLoad>());
    let (wall_state, wall_force) = (b(size_of::<WallState>()), b(size_of::<WallForce>()));
    let c = inputs.list_entries;
    let owned = 0.5 * c;
    let pairs = 0.5 * inputs.pair_contacts;
    let warm_bytes = if inputs.warm_starts { warm } else { 0.0 };
    let contact_bytes = if inputs.warm_starts { contact } else { 0.0 };
    let slots = inputs.wall_slots;
    let mut kernels = vec![
        // The record, body, build anchor (and with ellipsoids the build orientation) and
        // ranges (pair records and wall slots) in; the record and the ranges' copy out (the
        // law's velocities are computed from the record where a contact needs them:
        // contact_force.wgsl, body_motion).
        KernelTraffic {
            kernel: "kick_drift",
            read: particle + body + 16.0 + 16.0 + if inputs.warm_starts { 16.0 } else { 0.0 },
            partner_read: 0.0,
            write: particle + 16.0,
        },
        // Per owned entry: the partner id and its history (in place); per contact the warm
        // start (both bodies' velocities come from the records read already), per entry apart
        // its load's contact flag. Out: per contact its load, history, contact point
        // (ellipsoid scenes) and new warm start (an entry apart writes only where it was not
        // apart the step before: a pair's first step apart, neglected here); the particle's
        // own load.
        KernelTraffic {
            kernel: "pair_contacts",
            read: 16.0
                + 4.0
                + particle
                + body
                + owned * (4.0 + state)
                + pairs * warm_bytes
                + (owned - pairs).max(0.0) * 4.0,
            partner_read: owned * (particle + body),
            write: pairs * (force + state + contact_bytes + warm_bytes) + own_load,
        },
        // Its count, ranges and own load (its owned pairs, summed by pair_contacts); per
        // partner below it the record link in its list and the partner's record's load; the
        // wall loads of the slots its mask marks.
        KernelTraffic {
            kernel: "gather_kick",
            read: particle
                + body
                + 4.0
                + 16.0
                + own_load
                + (c - owned) * 4.0
                + inputs.wall_contacts * wall_force,
            partner_read: (c - owned) * force,
            write: particle,
        },
    ];
    if inputs.walls > 0 {
        // The range; for a particle near a wall its record, body and previous range, and per
        // slot the cylinder's warm start (at most one a particle); per contact the previous
        // states it matches against. Out: the mask, the flags of every slot, a state and a
        // force per contact.
        kernels.push(KernelTraffic {
            kernel: "wall_contacts",
            read: 16.0
                + inputs.near_walls * (particle + body + 16.0)
                + if inputs.has_cylinder {
                    slots.min(1.0) * wall_state
                } else {
                    0.0
                }
                + inputs.wall_contacts * SLOTS_PER_WALL as f64 * wall_state,
            partner_read: 0.0,
            write: 4.0 + slots * 8.0 + inputs.wall_contacts * (wall_state + wall_force),
        });
    }
    // A build, per particle: hash (record in, cell and rank out, one count), scatter and
    // per-cell sort of the ids, the search of 27 cells (their ranges, ids and the candidates'
    // records), the list, its sort, and the record links (a binary search of the partner's
    // list for each entry it does not own, stored over that entry's id); the history carry:
    // each owned record's history (and a contact's warm start) out to the scratch and back
    // into its new record, with the previous range.
    let carry = 2.0 * (owned * state + pairs * warm_bytes);
    let examined = 27.0 * inputs.particles_per_cell;
    let search = 8.0 * (examined + 27.0);
    let build = KernelTraffic {
        kernel: "list_build",
        read: particle
            + 8.0
            + 12.0
            + 8.0
            + body
            + search
            + 8.0
            + c * 4.0
            + owned * (4.0 * c.max(2.0).log2() + 8.0)
            + 16.0
            + carry,
        partner_read: examined * (particle + body),
        write: 8.0 + 4.0 + 4.0 + 4.0 + c * 8.0 + 4.0 + 8.0 + 16.0 + 8.0 + (c - owned) * 4.0 + carry,
    };
    let rate = inputs.builds_per_step;
    kernels.push(KernelTraffic {
        kernel: build.kernel,
        read: rate * build.read,
        partner_read: rate * build.partner_read,
        write: rate * build.write,
    });
    kernels
}

/// The sums of a step's kernels: (own reads and writes, partner reads).
pub fn sums(kernels: &[KernelTraffic]) -> (f64, f64) {
    kernels.iter().fold((0.0, 0.0), |(own, partner), k| {
        (own + k.read + k.write, partner + k.partner_read)
    })
}

/// Particle-steps per second that `bandwidth` (bytes/s) allows for `bytes` per particle-step.
pub fn bandwidth_bound(bandwidth: f64, bytes: f64) -> f64 {
    bandwidth / bytes.max(f64::MIN_POSITIVE)
}

/// One line per row (`label`, its kernels): the bytes per particle-step of each kernel, own and
/// partner sums, and with `bandwidth` (bytes/s) the bound both sums imply, labelled a model.
pub fn table(rows: &[(String, Vec<KernelTraffic>)], bandwidth: Option<f64>) -> String {
    let mut out = String::from(
        "device memory traffic per particle-step (a model, gpu::traffic: every record a kernel \
         touches, no cache between kernels; partner reads apart):\n",
    );
    for (label, kernels) in rows {
        let parts: Vec<String> = kernels
            .iter()
            .map(|k| format!("{} {:.0}", k.kernel, k.total()))
            .collect();
        let (own, partner) = sums(kernels);
        out.push_str(&format!(
            "{label}: {}; own {own:.0} B + partners {partner:.0} B = {:.0} B",
            parts.join(", "),
            own + partner
        ));
        if let Some(bw) = bandwidth {
            out.push_str(&format!(
                "; at {bw:.3e} B/s at most {:.3e} particle-steps/s with partners cached, \
                 {:.3e} without",
                bandwidth_bound(bw, own),
                bandwidth_bound(bw, own + partner)
            ));
        }
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sphere_hopper() -> TrafficInputs {
        TrafficInputs {
            list_entries: 13.0,
            pair_contacts: 6.4,
            wall_contacts: 0.1,
            builds_per_step: 0.01,
            particles_per_cell: 0.25,
            walls: 2,
            wall_slots: 0.25,
            near_walls: 0.2,
            has_cylinder: true,
            warm_starts: false,
        }
    }

    /// The sphere hopper's sums by hand from the record sizes: 144 B particle, 48 B body,
    /// 20 B history, 32 B load, 28 B contact point (the packed records), 24 B own load,
    /// 44 B wall state, 60 B wall force, 16 B ranges.
    #[test]
    fn the_model_counts_the_records_each_kernel_touches() {
        assert_eq!([size_of::<Particle>(), size_of::<Body>()], [144, 48]);
        assert_eq!(
            [
                size_of::<PairState>(),
                size_of::<PairForce>(),
                size_of::<PairContact>()
            ],
            [20, 32, 28]
        );
        assert_eq!(size_of::<OwnLoad>(), 24);
        assert_eq!([size_of::<WallState>(), size_of::<WallForce>()], [44, 60]);
        let k = step_traffic(&sphere_hopper());
        let kick = &k[0];
        assert_eq!((kick.read, kick.write), (144.0 + 48.0 + 32.0, 144.0 + 16.0));
        let pairs = &k[1];
        // 6.5 owned entries, 3.2 pairs in contact (whose velocities come from the records).
        assert!((pairs.read - (212.0 + 6.5 * 24.0 + 3.3 * 4.0)).abs() < 1e-9);
        assert!((pairs.partner_read - 6.5 * 192.0).abs() < 1e-9);
        // The load and the history (a sphere scene keeps no contact points), the own load.
        assert!((pairs.write - (3.2 * 52.0 + 24.0)).abs() < 1e-9);
        let gather = &k[2];
        // Count, ranges and own load, a link per partner below (6.5), the wall loads; the
        // partners' loads.
        assert!((gather.read - (212.0 + 24.0 + 6.5 * 4.0 + 0.1 * 60.0)).abs() < 1e-9);
        assert!((gather.partner_read - 6.5 * 32.0).abs() < 1e-9);
        let walls = &k[3];
        // 0.25 slots per particle, 20% of particles near a wall: the range, their records and
        // previous ranges, one warm start, and per contact the three previous states in; the
        // mask and the slots' flags out.
        assert!((walls.read - (16.0 + 0.2 * 208.0 + 0.25 * 44.0 + 0.1 * 132.0)).abs() < 1e-9);
        assert!((walls.write - (4.0 + 0.25 * 8.0 + 0.1 * 104.0)).abs() < 1e-9);
        let (own, partner) = sums(&k);
        let unbuilt = 384.0 + (pairs.read + pairs.write) + 412.0 + (walls.read + walls.write);
        assert!(
            (own - unbuilt - k[4].read - k[4].write).abs() < 1e-9,
            "{own}"
        );
        // One build per 100 steps, with its history carry: a few percent of a kilobyte.
        assert!(
            k[4].read + k[4].write < 0.02 * 1000.0,
            "builds are rare: {:?}",
            k[4]
        );
        assert!((partner - (6.5 * 192.0 + 6.5 * 32.0 + 0.01 * 6.75 * 192.0)).abs() < 1e-9);
        // Without walls the wall kernel is gone; warm starts and contact points add to
        // ellipsoid scenes.
        let bare = TrafficInputs {
            walls: 0,
            has_cylinder: false,
            ..sphere_hopper()
        };
        assert!(step_traffic(&bare)
            .iter()
            .all(|k| k.kernel != "wall_contacts"));
        let warm = TrafficInputs {
            warm_starts: true,
            ..sphere_hopper()
        };
        assert!(sums(&step_traffic(&warm)).0 > own);
        // ... and with them each contact's point and warm start out.
        assert!((step_traffic(&warm)[1].write - (3.2 * (80.0 + 24.0) + 24.0)).abs() < 1e-9);
        assert_eq!(bandwidth_bound(3.35e12, 3350.0), 1e9);
    }
}
