//! The pass that ends every step's first half: the first half kick, drift and free
//! rotation of each body, and the motions the contact stage reads at the new
//! positions, in one sweep over the bodies. Within an `advance` the same sweep first
//! finishes the previous step (its gather and second half kick), so each body is read
//! and written once between two contact stages (docs/ENGINES.md, "One pass between
//! contact stages").

use super::bodies::{Body, Kick, Kind, Kinds, Motion};
use super::gather;
use super::neighbours::NeighbourLists;
use super::{Exits, PARTICLE_GRAIN};
use crate::contact::law::BodyMotion;
use crate::contact::BodyMatrices;
use crate::shape::Pose;
use glam::{DMat3, DQuat, DVec3};
use rayon::prelude::*;

/// What a drift pass finds over all slots: the largest squared travel since the last
/// list build (with the rotation term for ellipsoids), whether some centre left the
/// domain or fell below the sink, and the lowest id whose second half kick (when the
/// pass finishes the previous step) left a non-finite state.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DriftReport {
    pub farthest: f64,
    pub leaving: bool,
    pub failed: Option<u32>,
}

impl DriftReport {
    /// Both halves' findings: order-free (a maximum, an "or", a minimum), so the
    /// result never depends on how the pass was split.
    fn merge(self, other: Self) -> Self {
        Self {
            farthest: self.farthest.max(other.farthest),
            leaving: self.leaving || other.leaving,
            failed: match (self.failed, other.failed) {
                (Some(a), Some(b)) => Some(a.min(b)),
                (a, b) => a.or(b),
            },
        }
    }
}

/// What the drift of one slot reads besides its body.
pub struct Drift<'a> {
    pub kick: Kick,
    pub exits: Exits,
    pub kinds: &'a Kinds,
    pub active: &'a [bool],
    pub built_at: &'a [DVec3],
    /// Empty when every particle is a sphere.
    pub built_orientation: &'a [DQuat],
}

impl Drift<'_> {
    /// Slot `k`'s first half kick, drift and rotation (an active slot only), and the
    /// motion the contact law reads at the end of the drift.
    #[inline]
    pub fn advance(&self, k: usize, b: &mut Body) -> (BodyMotion, DriftReport) {
        let kick = self.kick;
        let of = self.kinds.get(k);
        let (inverse_mass, inverse_inertia) = (of.inverse_mass, of.inverse_inertia);
        if !self.active[k] {
            let full = kick.predicted_motion(b, inverse_mass, inverse_inertia, false);
            return (full, DriftReport::default());
        }
        kick.first_half_and_drift(b, inverse_mass, inverse_inertia);
        let full = kick.predicted_motion(b, inverse_mass, inverse_inertia, false);
        let leaving = self.exits.of(b.position).is_some();
        let travel = b.position - self.built_at[k];
        let farthest = match self.built_orientation.get(k) {
            // An ellipsoid's lists also hold while its centre's travel plus what
            // its rotation by `theta` since the build can do to a support extent,
            // `(a_max - a_min) theta`, stay below half the skin (docs/ENGINES.md,
            // "Orientation margin").
            Some(q) => {
                let half_turn = (b.orientation * q.conjugate()).xyz().length().min(1.0);
                let farthest = travel.length() + 2.0 * half_turn.asin() * of.departure();
                farthest * farthest
            }
            None => travel.length_squared(),
        };
        let report = DriftReport {
            farthest,
            leaving,
            failed: None,
        };
        (full, report)
    }
}

/// The end of a step for slot `k`: its force and torque summed from its contacts
/// ([`gather::gather`], on from the own-pair sum the pair stage left in `b`; zero for a
/// parked slot) and, with `kick`, its second half kick.
/// False when the kick left the state non-finite.
#[inline]
pub fn finish_step(
    lists: &NeighbourLists,
    kick: Option<Kick>,
    k: usize,
    b: &mut Body,
    active: bool,
    kind: &Kind,
) -> bool {
    if !active {
        b.force = DVec3::ZERO;
        b.torque = DVec3::ZERO;
        return true;
    }
    let (f, t) = gather::gather(lists, k, (b.force, b.torque));
    b.force = f;
    b.torque = t;
    kick.is_none_or(|kick| kick.second_half(b, kind.inverse_mass, kind.inverse_inertia))
}

/// For every slot in one parallel pass: `motion` (which may advance the body first)
/// gives the motion the contact law reads and what the slot reports ([`DriftReport`]).
/// The motion is split into the compact arrays the contact stage reads, with each
/// slot's centre and bounding radius, and, with `shapes` (the matrices to fill and the
/// slots' kinds; ellipsoid scenes), each slot's rotation and shape
/// matrix at the pose it ends with: the same `BodyMatrices::new` of the same pose as a
/// pass of its own would compute. Returns the reports merged over all slots.
pub fn store_motions(
    body: &mut [Body],
    arrays: (&mut Vec<Motion>, &mut Vec<[f64; 4]>),
    shapes: Option<(&mut Vec<BodyMatrices>, &Kinds)>,
    bounding_radius: &[f64],
    motion: impl Fn(usize, &mut Body) -> (BodyMotion, DriftReport) + Sync,
) -> DriftReport {
    let (motions, bounds) = arrays;
    let n = body.len();
    motions.resize(n, Motion::default());
    bounds.resize(n, [0.0; 4]);
    let store = |k: usize, b: &mut Body, m: &mut Motion, bound: &mut [f64; 4]| {
        let (full, travel) = motion(k, b);
        *m = Motion::of(&full);
        let x = full.center;
        *bound = [x.x, x.y, x.z, bounding_radius[k]];
        travel
    };
    let slots = body
        .par_iter_mut()
        .zip(motions.par_iter_mut())
        .zip(bounds.par_iter_mut())
        .enumerate()
        .with_min_len(PARTICLE_GRAIN);
    match shapes {
        Some((matrices, kinds)) => {
            let zero = BodyMatrices {
                rotation: DMat3::ZERO,
                shape_matrix: DMat3::ZERO,
            };
            matrices.resize(n, zero);
            slots
                .zip(matrices.par_iter_mut())
                .map(|((k, ((b, m), bound)), matrix)| {
                    let travel = store(k, b, m, bound);
                    let shape = &kinds.get(k).shape;
                    *matrix = BodyMatrices::new(shape, &Pose::new(b.position, b.orientation));
                    travel
                })
                .reduce(DriftReport::default, DriftReport::merge)
        }
        None => slots
            .map(|(k, ((b, m), bound))| store(k, b, m, bound))
            .reduce(DriftReport::default, DriftReport::merge),
    }
}
