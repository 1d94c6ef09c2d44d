//! Particle storage of the CPU engine, in memory ("slot") order.
//!
//! Slots are reordered by grid cell at every neighbour-list build (see
//! [`super::neighbours`]), so particles that touch sit near each other in memory; the
//! id of each slot and the slot of each id are kept, and everything the engine reports
//! is keyed by id. Per-particle arithmetic is the same whatever the slot, so the order
//! never changes a result (docs/ENGINES.md, "CPU engine").

use crate::contact::law::BodyMotion;
use crate::shape::{Ellipsoid, Pose};
use glam::{DMat3, DQuat, DVec3};

use super::integrate::{
    angular_velocity, isotropic_world_rotation, split_free_rotation, torque_in_momentum_frame,
};
use crate::engine::is_isotropic;

/// The dynamic state of one particle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Body {
    pub position: DVec3,
    pub velocity: DVec3,
    pub orientation: DQuat,
    /// Angular momentum: body frame (`pi = I omega_body`) for an anisotropic body,
    /// world frame (`L = I omega`) for an isotropic one (docs/PHYSICS.md §4).
    pub momentum: DVec3,
    /// Contact force and torque (world) of the last evaluation.
    pub force: DVec3,
    pub torque: DVec3,
}

/// What the particles of one kind share: shape and mass properties. Most scenes have
/// one kind, so a slot keeps only its kind's index (4 bytes instead of 96), and the
/// loops read these numbers from a table that stays in cache.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Kind {
    pub shape: Ellipsoid,
    pub min_semi_axis: f64,
    pub mass: f64,
    /// Principal moments (body frame).
    pub inertia: DVec3,
    /// `1/m` and the principal `1/I`: the integration multiplies by them (a step
    /// would otherwise take about 17 divisions per particle).
    pub inverse_mass: f64,
    pub inverse_inertia: DVec3,
}

impl Kind {
    pub fn new(shape: Ellipsoid, mass: f64, inertia: DVec3) -> Self {
        Self {
            shape,
            min_semi_axis: shape.semi_axes.min_element(),
            mass,
            inertia,
            inverse_mass: 1.0 / mass,
            inverse_inertia: DVec3::ONE / inertia,
        }
    }

    /// How far the shape departs from a sphere, `a_max - a_min`: what a rotation by
    /// `theta` can change a support extent by, at most `(a_max - a_min) theta`
    /// (docs/ENGINES.md, "Orientation margin").
    #[inline]
    pub fn departure(&self) -> f64 {
        self.shape.departure()
    }

    /// The bits that make two kinds the same (shape, mass and moments; the rest is
    /// derived from them).
    fn key(&self) -> [u64; 7] {
        let (a, i) = (self.shape.semi_axes, self.inertia);
        [a.x, a.y, a.z, self.mass, i.x, i.y, i.z].map(f64::to_bits)
    }
}

/// The kinds of the slots: a table of the distinct ones and each slot's index into it.
#[derive(Clone, Debug, Default)]
pub struct Kinds {
    /// Index into `table` of each slot.
    pub of_slot: Vec<u32>,
    pub table: Vec<Kind>,
}

impl Kinds {
    /// Shape and mass properties of slot `k`.
    #[inline]
    pub fn get(&self, k: usize) -> &Kind {
        &self.table[self.of_slot[k] as usize]
    }
}

/// The distinct kinds of `kinds` in order of first appearance, and each entry's
/// index among them.
pub fn distinct_kinds(kinds: impl IntoIterator<Item = Kind>) -> Kinds {
    let mut table = Vec::new();
    let mut index = std::collections::HashMap::new();
    let of_slot = kinds
        .into_iter()
        .map(|k| {
            *index.entry(k.key()).or_insert_with(|| {
                table.push(k);
                table.len() as u32 - 1
            })
        })
        .collect();
    Kinds { of_slot, table }
}

/// Every particle, in slot order.
#[derive(Clone, Debug, Default)]
pub struct Particles {
    /// Particle id of each slot.
    pub id: Vec<u32>,
    /// Slot of each particle id.
    pub slot: Vec<u32>,
    pub kinds: Kinds,
    /// Bounding radius of each slot: the broad phase reads it slot by slot.
    pub bounding_radius: Vec<f64>,
    pub body: Vec<Body>,
    pub active: Vec<bool>,
    /// Placed since the last list build: starts with no contact history.
    pub fresh: Vec<bool>,
    /// Position at the last list build (for the skin criterion).
    pub built_at: Vec<DVec3>,
    /// Orientation at the last list build, for the rotation part of the skin criterion
    /// (docs/ENGINES.md, "Orientation margin"); empty when every particle is a sphere.
    pub built_orientation: Vec<DQuat>,
}

impl Particles {
    pub fn len(&self) -> usize {
        self.id.len()
    }

    pub fn is_empty(&self) -> bool {
        self.id.is_empty()
    }

    /// Shape and mass properties of slot `k`.
    #[inline]
    pub fn kind(&self, k: usize) -> &Kind {
        self.kinds.get(k)
    }

    pub fn shape(&self, k: usize) -> &Ellipsoid {
        &self.kind(k).shape
    }

    pub fn pose(&self, k: usize) -> Pose {
        Pose::new(self.body[k].position, self.body[k].orientation)
    }

    /// Reorders the slots: new slot `k` holds what slot `order[k]` held.
    pub fn permute(&mut self, order: &[u32]) {
        fn apply<T: Copy>(v: &mut Vec<T>, order: &[u32]) {
            *v = order.iter().map(|&k| v[k as usize]).collect();
        }
        apply(&mut self.id, order);
        apply(&mut self.kinds.of_slot, order);
        apply(&mut self.bounding_radius, order);
        apply(&mut self.body, order);
        apply(&mut self.active, order);
        apply(&mut self.fresh, order);
        apply(&mut self.built_at, order);
        if !self.built_orientation.is_empty() {
            apply(&mut self.built_orientation, order);
        }
        for (k, &id) in self.id.iter().enumerate() {
            self.slot[id as usize] = k as u32;
        }
    }

    /// World angular velocity of slot `k`.
    pub fn angular_velocity(&self, k: usize) -> DVec3 {
        let b = &self.body[k];
        angular_velocity(b.orientation, b.momentum, self.kind(k).inverse_inertia)
    }
}

/// The velocities of a body that the contact law reads, without its centre (kept in
/// the engine's compact bounds), inverse mass (its kind's) or world inverse inertia
/// (computed where rolling friction needs it, [`world_inverse_inertia`]): 96 bytes
/// instead of `BodyMotion`'s 200 for the pair loop.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Motion {
    pub velocity: DVec3,
    pub angular_velocity: DVec3,
    pub mid_velocity: DVec3,
    pub mid_angular_velocity: DVec3,
}

impl Motion {
    pub fn of(m: &BodyMotion) -> Self {
        Self {
            velocity: m.velocity,
            angular_velocity: m.angular_velocity,
            mid_velocity: m.mid_velocity,
            mid_angular_velocity: m.mid_angular_velocity,
        }
    }

    /// The full `BodyMotion` again, with its centre, inverse mass and world inverse
    /// inertia.
    pub fn with(&self, center: DVec3, inverse_mass: f64, inverse_inertia: DMat3) -> BodyMotion {
        BodyMotion {
            center,
            velocity: self.velocity,
            angular_velocity: self.angular_velocity,
            mid_velocity: self.mid_velocity,
            mid_angular_velocity: self.mid_angular_velocity,
            inverse_mass,
            inverse_inertia,
        }
    }
}

/// What both half kicks need.
#[derive(Clone, Copy, Debug)]
pub struct Kick {
    pub dt: f64,
    pub gravity: DVec3,
}

impl Kick {
    /// Velocity Verlet's first half kick with last step's forces, the drift, and the
    /// free rotation (docs/PHYSICS.md §4, `integrate`). The arithmetic is the reference's, term
    /// for term.
    pub fn first_half_and_drift(&self, b: &mut Body, inverse_mass: f64, inverse_inertia: DVec3) {
        let half = 0.5 * self.dt;
        b.velocity += half * (b.force * inverse_mass + self.gravity);
        b.position += self.dt * b.velocity;
        if is_isotropic(inverse_inertia) {
            b.momentum += half * b.torque;
            b.orientation =
                isotropic_world_rotation(b.orientation, b.momentum, inverse_inertia.x, self.dt);
        } else {
            b.momentum += half * (b.orientation.inverse() * b.torque);
            let (q, pi) = split_free_rotation(b.orientation, b.momentum, inverse_inertia, self.dt);
            b.orientation = q;
            b.momentum = pi;
        }
    }

    /// The second half kick with the new forces; false when the state is no longer
    /// finite.
    pub fn second_half(&self, b: &mut Body, inverse_mass: f64, inverse_inertia: DVec3) -> bool {
        let half = 0.5 * self.dt;
        b.velocity += half * (b.force * inverse_mass + self.gravity);
        b.momentum += half * torque_in_momentum_frame(b.orientation, b.torque, inverse_inertia);
        b.position.is_finite() && b.velocity.is_finite() && b.momentum.is_finite()
    }

    /// Velocities for the contact law at the end of the drift: predicted to the end of
    /// the step (`v + dt/2 a_old`, `pi + dt/2 R^T tau_old`) and the mid-step values
    /// themselves (see `BodyMotion` for which term uses which). `with_inertia`: the
    /// world inverse inertia, which only the rolling torque reads.
    pub fn predicted_motion(
        &self,
        b: &Body,
        inverse_mass: f64,
        inverse_inertia: DVec3,
        with_inertia: bool,
    ) -> BodyMotion {
        let half = 0.5 * self.dt;
        let v = b.velocity + half * (b.force * inverse_mass + self.gravity);
        let pi =
            b.momentum + half * torque_in_momentum_frame(b.orientation, b.torque, inverse_inertia);
        body_motion(b, v, pi, inverse_mass, inverse_inertia, with_inertia)
    }
}

/// The world inverse inertia `R I^-1 R^T` from the principal `1/I` and the body's
/// rotation matrix (asked for only when the body is not isotropic). The contact stage
/// computes it where rolling friction needs it, from the rotation the body matrices
/// already hold (the same `DMat3::from_quat` of the same orientation, so the same
/// bits), rather than keeping 72 bytes per particle.
#[inline]
pub fn world_inverse_inertia(principal: DVec3, rotation: impl FnOnce() -> DMat3) -> DMat3 {
    let d = principal;
    if d.x == d.y && d.y == d.z {
        // Isotropic: R I^-1 R^T is I^-1 itself, exactly.
        DMat3::from_diagonal(d)
    } else {
        let r = rotation();
        r * DMat3::from_diagonal(d) * r.transpose()
    }
}

/// The contact law's view of a body moving with `velocity` and angular momentum
/// `momentum` (in the body's momentum frame, see [`Body`]).
pub fn body_motion(
    b: &Body,
    velocity: DVec3,
    momentum: DVec3,
    inverse_mass: f64,
    principal_inverse_inertia: DVec3,
    with_inertia: bool,
) -> BodyMotion {
    let omega = |pi: DVec3| angular_velocity(b.orientation, pi, principal_inverse_inertia);
    let inverse_inertia = if with_inertia {
        world_inverse_inertia(principal_inverse_inertia, || {
            DMat3::from_quat(b.orientation)
        })
    } else {
        DMat3::ZERO
    };
    BodyMotion {
        center: b.position,
        velocity,
        angular_velocity: omega(momentum),
        mid_velocity: b.velocity,
        mid_angular_velocity: omega(b.momentum),
        inverse_mass,
        inverse_inertia,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Particles with the same shape and mass properties share one kind, in order of
    /// first appearance; any difference, even in the last bit of a moment, makes a new one.
    #[test]
    fn equal_particles_share_a_kind() {
        let sphere = Kind::new(Ellipsoid::sphere(0.0025), 1e-4, DVec3::splat(2.5e-10));
        let prolate = Kind::new(
            Ellipsoid::spheroid(0.005, 2.0),
            3e-4,
            DVec3::new(1.0, 1.0, 2.0),
        );
        let mut nudged = sphere;
        nudged.inertia.z = f64::from_bits(nudged.inertia.z.to_bits() + 1);
        let Kinds { of_slot, table } = distinct_kinds([sphere, prolate, sphere, nudged, prolate]);
        assert_eq!(of_slot, vec![0, 1, 0, 2, 1]);
        assert_eq!(table, vec![sphere, prolate, nudged]);
        assert_eq!(table[1].inverse_mass, 1.0 / 3e-4);
        assert_eq!(
            table[1].min_semi_axis,
            prolate.shape.semi_axes.min_element()
        );
    }
}
