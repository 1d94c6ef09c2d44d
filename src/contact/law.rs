//! The contact law of docs/PHYSICS.md §3 (the source paper's Table 1, signs fixed): Hertz normal
//! force, damping as a fraction of critical, Mindlin-type tangential force with
//! `delta_t,max`, Coulomb sliding, tangential damping, history kept in the tangent
//! plane, normal-offset torque and rolling friction with a length-valued coefficient.
//!
//! Stateless functions over a parameter struct (LAMMPS GRANULAR style), mirrored
//! name for name by `shaders/contact_force.wgsl`.

use super::ContactGeometry;
use glam::{DMat3, DVec3};

/// Parameters of one pair type, built from materials by `material::pair_params`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PairParams {
    /// `E*` (Pa): `E/(2(1-nu^2))` for identical materials (docs/PHYSICS.md §3).
    pub effective_modulus: f64,
    /// Coulomb coefficient `mu_s`.
    pub sliding_friction: f64,
    /// Rolling coefficient `mu_r` (m): a lever arm.
    pub rolling_friction: f64,
    /// `c_n`: normal damping as a fraction of critical.
    pub normal_damping: f64,
    /// `c_t`: tangential damping coefficient.
    pub tangential_damping: f64,
    /// Poisson ratio of the particle, for `delta_t,max`.
    pub poisson_ratio: f64,
}

/// What the law needs to know of a body's motion. Walls have zero inverse mass and
/// inertia and zero velocity.
///
/// Two velocity sets, because explicit damping is only conditionally stable. The
/// normal damping uses the velocity predicted to the end of the step (`v + dt/2 a_old`):
/// second-order accurate, so the calibrated restitution comes back within 0.003 at
/// dt = t_c/50 (docs/VALIDATION.md §2). But for `v' = -gamma v` that predictor rings once
/// `gamma dt > 2/3` and diverges above 4/3, while the mid-step velocity (after the first
/// half kick) rings only above 1 and diverges above 2. Tangential modes couple to
/// rotation (a sphere's effective tangential mass is 2/7 m) and add up over a
/// particle's several contacts, which at dt = 0.2 t_R puts them near those limits: a
/// settled bed kept ringing with predicted velocities. So the tangential displacement
/// increment (which then also matches the positional drift `v_mid dt` exactly), the
/// tangential damping and the rolling friction use the mid-step velocities.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BodyMotion {
    pub center: DVec3,
    /// Velocity predicted to the end of the step (normal damping).
    pub velocity: DVec3,
    pub angular_velocity: DVec3,
    /// Mid-step velocity (tangential displacement, tangential damping, rolling).
    pub mid_velocity: DVec3,
    pub mid_angular_velocity: DVec3,
    pub inverse_mass: f64,
    /// World-frame inverse inertia tensor `R I^-1 R^T`.
    pub inverse_inertia: DMat3,
}

impl BodyMotion {
    pub const WALL: BodyMotion = BodyMotion {
        center: DVec3::ZERO,
        velocity: DVec3::ZERO,
        angular_velocity: DVec3::ZERO,
        mid_velocity: DVec3::ZERO,
        mid_angular_velocity: DVec3::ZERO,
        inverse_mass: 0.0,
        inverse_inertia: DMat3::ZERO,
    };

    /// A body whose predicted and mid-step velocities coincide.
    pub fn steady(
        center: DVec3,
        velocity: DVec3,
        angular_velocity: DVec3,
        inverse_mass: f64,
        inverse_inertia: DMat3,
    ) -> Self {
        Self {
            center,
            velocity,
            angular_velocity,
            mid_velocity: velocity,
            mid_angular_velocity: angular_velocity,
            inverse_mass,
            inverse_inertia,
        }
    }
}

/// Forces and torques of one contact. `j` receives `-force_on_i` exactly.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct ContactForce {
    pub force_on_i: DVec3,
    pub torque_on_i: DVec3,
    pub torque_on_j: DVec3,
    /// Normal part of the force on `i` (elastic + damping, clipped), for stress probes.
    pub normal_force_on_i: DVec3,
    /// Whether the contact slid (Coulomb branch) this step.
    pub sliding: bool,
}

/// Hertz contact radius `a = sqrt(R* delta_n)` (Hertz 1882): the elastic force and the
/// damping both scale with it, so one square root serves both.
#[inline]
pub fn hertz_contact_radius(reduced_radius: f64, normal_overlap: f64) -> f64 {
    (reduced_radius * normal_overlap).sqrt()
}

/// Hertz elastic normal force magnitude, `(4/3) E* sqrt(R*) delta_n^(3/2)` (Hertz 1882),
/// written `(4/3) E* a delta_n` with the contact radius `a` of [`hertz_contact_radius`].
#[inline]
pub fn hertz_normal_force(effective_modulus: f64, contact_radius: f64, normal_overlap: f64) -> f64 {
    4.0 / 3.0 * effective_modulus * contact_radius * normal_overlap
}

/// Normal damping coefficient `c_n sqrt(8 m_ij E* sqrt(R* delta_n))` (N s/m): `c_n` times
/// the critical damping `2 sqrt(m k_n)` of the tangent stiffness `k_n = 2 E* a`, `a` the
/// contact radius (Tsuji et al. 1992 with alpha = sqrt(6) c_n).
#[inline]
pub fn normal_damping_coefficient(
    normal_damping: f64,
    reduced_mass: f64,
    effective_modulus: f64,
    contact_radius: f64,
) -> f64 {
    normal_damping * (8.0 * reduced_mass * effective_modulus * contact_radius).sqrt()
}

/// Mindlin–Deresiewicz slip limit `delta_t,max = mu_s (2-nu)/(2(1-nu)) delta_n`.
#[inline]
pub fn tangential_slip_limit(
    sliding_friction: f64,
    poisson_ratio: f64,
    normal_overlap: f64,
) -> f64 {
    sliding_friction * (2.0 - poisson_ratio) / (2.0 * (1.0 - poisson_ratio)) * normal_overlap
}

/// Carries the tangential displacement history into the current tangent plane,
/// keeping its length (the contact rotated since last step), then adds `v_t dt`. The
/// projection is rescaled by `sqrt(|h|^2 / |p|^2)`: one root instead of two lengths.
#[inline]
pub fn rotate_tangential_history(
    history: DVec3,
    normal: DVec3,
    tangential_velocity: DVec3,
    dt: f64,
) -> DVec3 {
    let projected = history - normal * history.dot(normal);
    let projected_squared = projected.length_squared();
    let carried = if projected_squared > 0.0 {
        projected * (history.length_squared() / projected_squared).sqrt()
    } else {
        DVec3::ZERO
    };
    carried + tangential_velocity * dt
}

/// Tangential force on `i` and the updated history (docs/PHYSICS.md §3): the Walton–Braun /
/// Langston curve `mu_s |f_cn| (1 - (1 - |delta_t|/delta_t,max)^(3/2))` along the history,
/// with damping `c_t sqrt(6 mu_s m_ij |f_cn| sqrt(1 - x)/delta_t,max) v_t`, below the slip
/// limit; Coulomb sliding at `mu_s |f_cn|` with the history held at the limit beyond it.
///
/// The total (spring plus damping) never exceeds the Coulomb limit `mu_s |f_cn|`: at
/// contact onset the history is still near zero while `v_t` may be large, and the
/// damping term alone can then be hundreds of times the friction limit (a resting
/// sphere launched at 1 m/s lost 1% of its speed in one step). Friction above
/// `mu_s |f_cn|` does not exist, so the total is scaled back onto the limit, as
/// LIGGGHTS and EDEM do, and the contact counts as sliding that step.
#[inline]
pub fn mindlin_tangential_force(
    params: &PairParams,
    elastic_normal_force: f64,
    reduced_mass: f64,
    slip_limit: f64,
    history: DVec3,
    tangential_velocity: DVec3,
) -> (DVec3, DVec3, bool) {
    let mu = params.sliding_friction;
    if mu <= 0.0 || slip_limit <= 0.0 {
        return (DVec3::ZERO, DVec3::ZERO, false);
    }
    let coulomb = mu * elastic_normal_force;
    // `1/delta_t,max` depends on the overlap alone, so it is ready before the
    // displacement is: one division off the chain of dependent roots and divisions.
    let inverse_slip_limit = 1.0 / slip_limit;
    let displacement = history.length();
    if displacement >= slip_limit {
        let direction = history / displacement;
        return (direction * coulomb, direction * slip_limit, true);
    }
    let remaining = 1.0 - displacement * inverse_slip_limit;
    let root = remaining.sqrt();
    let spring = if displacement > 0.0 {
        history * (coulomb * (1.0 - remaining * root) / displacement)
    } else {
        DVec3::ZERO
    };
    let damping = params.tangential_damping
        * (6.0 * mu * reduced_mass * elastic_normal_force * root * inverse_slip_limit).sqrt();
    let total = spring + tangential_velocity * damping;
    // Compared squared: the length is needed only when the total is scaled back.
    if total.length_squared() > coulomb * coulomb {
        (total * (coulomb / total.length()), history, true)
    } else {
        (total, history, false)
    }
}

/// Contacts one particle may have at once (ellipsoid coordination stays below 14,
/// plus walls): the rolling torque's viscous branch is sized so that even this many
/// contacts together cannot reverse a particle's spin within one step.
pub const ROLLING_REGULARISATION_CONTACTS: f64 = 16.0;

/// Rolling-friction torque on `i`: `-mu_r |f_n| w_hat`, `w_hat` along `w_i - w_j`
/// (docs/PHYSICS.md §3). Near `w_rel = 0` the constant torque would flip sign every step (and the
/// flips of several contacts add up), so below the angular speed
/// `w_c = K mu_r |f_n| dt m_rot` (`K` = [`ROLLING_REGULARISATION_CONTACTS`],
/// `m_rot = w_hat.I_i^-1 w_hat + w_hat.I_j^-1 w_hat`) the torque turns viscous,
/// `-|w_rel| / (K dt m_rot) w_hat`: continuous at `w_c`, and each contact removes at
/// most `1/K` of the relative spin per step, so it stops the rotation without chatter.
#[inline]
pub fn rolling_torque(
    rolling_friction: f64,
    normal_force: f64,
    body_i: &BodyMotion,
    body_j: &BodyMotion,
    dt: f64,
) -> DVec3 {
    if rolling_friction <= 0.0 {
        return DVec3::ZERO;
    }
    let relative = body_i.mid_angular_velocity - body_j.mid_angular_velocity;
    let rate = relative.length();
    if rate == 0.0 {
        return DVec3::ZERO;
    }
    let axis = relative / rate;
    let mobility =
        axis.dot(body_i.inverse_inertia * axis) + axis.dot(body_j.inverse_inertia * axis);
    let viscous = if mobility > 0.0 {
        rate / (ROLLING_REGULARISATION_CONTACTS * dt * mobility)
    } else {
        f64::INFINITY
    };
    -axis * (rolling_friction * normal_force).min(viscous)
}

/// Full contact law for one contact. `history` is the tangential displacement from
/// the previous step; `history_dt` the time over which it accrues this evaluation
/// (the time step, or 0 when forces are first primed at t = 0); `dt` the time step,
/// which sizes the rolling torque's viscous branch either way. Returns the forces
/// and the new history.
///
/// Always inlined: at each call the two `BodyMotion`s are then assembled in
/// registers from the engine's compact records instead of being copied through the
/// stack (200 bytes each, twice per contact).
#[inline(always)]
pub fn contact_force(
    geometry: &ContactGeometry,
    params: &PairParams,
    body_i: &BodyMotion,
    body_j: &BodyMotion,
    history: DVec3,
    history_dt: f64,
    dt: f64,
) -> (ContactForce, DVec3) {
    let n = geometry.normal;
    let overlap = geometry.overlap;
    let lever_i = geometry.point - body_i.center;
    let lever_j = geometry.point - body_j.center;
    let contact_velocity = |b: &BodyMotion, lever: DVec3, mid: bool| {
        if mid {
            b.mid_velocity + b.mid_angular_velocity.cross(lever)
        } else {
            b.velocity + b.angular_velocity.cross(lever)
        }
    };
    // Velocity of j relative to i at the contact: predicted for the normal part,
    // mid-step for the tangential part (see BodyMotion).
    let relative_velocity =
        contact_velocity(body_j, lever_j, false) - contact_velocity(body_i, lever_i, false);
    let normal_speed = relative_velocity.dot(n);
    let relative_mid =
        contact_velocity(body_j, lever_j, true) - contact_velocity(body_i, lever_i, true);
    let tangential_velocity = relative_mid - n * relative_mid.dot(n);
    let reduced_mass = 1.0 / (body_i.inverse_mass + body_j.inverse_mass);

    let contact_radius = hertz_contact_radius(geometry.reduced_radius, overlap);
    let elastic = hertz_normal_force(params.effective_modulus, contact_radius, overlap);
    let damping = normal_damping_coefficient(
        params.normal_damping,
        reduced_mass,
        params.effective_modulus,
        contact_radius,
    );
    // Along n, on i: elastic pushes i back (-elastic), damping opposes approach
    // (normal_speed < 0 while approaching). Never attractive: clip at zero.
    let normal_component = (-elastic + damping * normal_speed).min(0.0);
    let normal_force = n * normal_component;

    let slip_limit = tangential_slip_limit(params.sliding_friction, params.poisson_ratio, overlap);
    let trial = rotate_tangential_history(history, n, tangential_velocity, history_dt);
    let (tangential_force, new_history, sliding) = mindlin_tangential_force(
        params,
        elastic,
        reduced_mass,
        slip_limit,
        trial,
        tangential_velocity,
    );

    let force_on_i = normal_force + tangential_force;
    let rolling = rolling_torque(
        params.rolling_friction,
        -normal_component,
        body_i,
        body_j,
        dt,
    );
    (
        ContactForce {
            force_on_i,
            torque_on_i: lever_i.cross(force_on_i) + rolling,
            torque_on_j: lever_j.cross(-force_on_i) - rolling,
            normal_force_on_i: normal_force,
            sliding,
        },
        new_history,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params(mu: f64) -> PairParams {
        PairParams {
            effective_modulus: 1e9,
            sliding_friction: mu,
            rolling_friction: 0.0,
            normal_damping: 0.0,
            tangential_damping: 0.0,
            poisson_ratio: 0.3,
        }
    }

    /// docs/VALIDATION.md §3: quasi-static shear at fixed overlap follows the Mindlin curve,
    /// reaches mu F_n at delta_t,max and stays there; initial stiffness 8 G* a.
    #[test]
    fn mindlin_curve_limit_and_initial_stiffness() {
        let p = params(0.4);
        let (r, delta) = (0.01, 1e-5);
        let fn_el = hertz_normal_force(p.effective_modulus, hertz_contact_radius(r, delta), delta);
        let limit = tangential_slip_limit(p.sliding_friction, p.poisson_ratio, delta);
        for k in 1..=20 {
            let d = limit * k as f64 / 20.0 * 0.999_999;
            let (f, _, sliding) =
                mindlin_tangential_force(&p, fn_el, 1.0, limit, DVec3::X * d, DVec3::ZERO);
            let expected = 0.4 * fn_el * (1.0 - (1.0 - d / limit).powf(1.5));
            assert!(!sliding);
            assert!((f.x - expected).abs() <= 1e-6 * expected, "k={k}");
        }
        let (f, h, sliding) =
            mindlin_tangential_force(&p, fn_el, 1.0, limit, DVec3::X * 3.0 * limit, DVec3::ZERO);
        assert!(sliding && (f.x - 0.4 * fn_el).abs() < 1e-9 * fn_el && (h.x - limit).abs() < 1e-20);
        // 8 G* a with 1/G* = 2(2-nu)/G, G = E/(2(1+nu)) and E* = E/(2(1-nu^2)).
        let nu = p.poisson_ratio;
        let young = p.effective_modulus * 2.0 * (1.0 - nu * nu);
        let shear = young / (2.0 * (1.0 + nu));
        let g_star = shear / (2.0 * (2.0 - nu));
        let a = (r * delta).sqrt();
        let tiny = limit * 1e-7;
        let (f, _, _) =
            mindlin_tangential_force(&p, fn_el, 1.0, limit, DVec3::X * tiny, DVec3::ZERO);
        assert!((f.x / tiny / (8.0 * g_star * a) - 1.0).abs() < 1e-6);
    }

    /// Loading to half the slip limit and unloading along the same path does no net work.
    #[test]
    fn mindlin_unloading_returns_the_work() {
        let p = params(0.3);
        let fn_el = 10.0;
        let limit = 1e-6;
        let steps = 20_000;
        let mut work = 0.0;
        let mut d = 0.0f64;
        let h = 0.5 * limit / steps as f64;
        for k in 0..2 * steps {
            let step = if k < steps { h } else { -h };
            let mid = d + 0.5 * step;
            let (f, _, _) =
                mindlin_tangential_force(&p, fn_el, 1.0, limit, DVec3::X * mid, DVec3::ZERO);
            work += f.x * step;
            d += step;
        }
        let loaded = 0.3 * fn_el * 0.5 * limit;
        assert!(work.abs() < 1e-9 * loaded, "net work {work}");
    }

    /// Coulomb: spring plus damping never exceed mu |f_cn|, whatever the history and
    /// tangential speed (the damping alone would at contact onset).
    #[test]
    fn total_tangential_force_respects_coulomb() {
        let mut p = params(0.3);
        p.tangential_damping = 0.5;
        let limit = 1e-6;
        for k in 0..200 {
            let x = k as f64 / 200.0;
            let speed = 10f64.powf(-3.0 + 5.0 * (k % 7) as f64 / 6.0);
            let (f, _, _) = mindlin_tangential_force(
                &p,
                2.0,
                0.01,
                limit,
                DVec3::X * (x * limit),
                DVec3::new(0.3, 1.0, 0.0) * speed,
            );
            assert!(
                f.length() <= 0.3 * 2.0 * (1.0 + 1e-12),
                "k={k}: {}",
                f.length()
            );
        }
    }

    #[test]
    fn history_is_carried_into_the_new_tangent_plane_with_its_length() {
        let n = DVec3::new(0.0, 0.1, 1.0).normalize();
        let h = rotate_tangential_history(
            DVec3::new(2.0, 0.0, 0.0) + DVec3::Y * 1.0,
            n,
            DVec3::ZERO,
            1.0,
        );
        assert!(h.dot(n).abs() < 1e-15);
        assert!((h.length() - 5f64.sqrt()).abs() < 1e-14);
    }
}
