//! Motion (docs/PHYSICS.md §4): velocity Verlet for translation and, for rotation, the
//! symplectic splitting of Dullweber, Leimkuhler & McLachlan (J. Chem. Phys. 107,
//! 5840, 1997): half kicks of the body-frame angular momentum by the torque, and the
//! free rigid-body flow split into exact rotations about the principal axes,
//! `R1(h/2) R2(h/2) R3(h) R2(h/2) R1(h/2)`. Each sub-rotation keeps the world angular
//! momentum exactly and the composition is time-reversible and second order, so
//! energy errors stay bounded (no drift) and the quaternion stays unit up to
//! rounding; it is renormalised anyway. Mirrored by `shaders/integrate.wgsl`.
//!
//! An isotropic body (a sphere: three equal moments) keeps its angular momentum in
//! the world frame instead (docs/PHYSICS.md §4): its orientation enters no equation of
//! its motion, so the half kicks add the world torque as it is and the angular
//! velocity is `L / I`, with none of the four rotations by the orientation that the
//! body frame costs a step; the free flow is the same exact turn, applied on the
//! world side. The GPU engine keeps the body frame for every body (the same flow,
//! other rounding) and converts at its state's boundaries.

use crate::engine::is_isotropic;
use glam::{DQuat, DVec3};

/// Half angles below this take [`half_angle_sin_cos`]'s series: `|x| <= 1/16` keeps
/// the first omitted terms (`x^13/13!`, `x^14/14!`) below `2^-80` relative, far under
/// one unit in the last place. A step turns a particle by `omega dt / 2`, about 1e-3
/// in a hopper, so the library call is the rare exception.
const SERIES_HALF_ANGLE: f64 = 0.0625;

// Taylor coefficients `(-1)^k / (2k+1)!` and `(-1)^k / (2k)!`, rounded once: the series
// then costs multiplications and additions only.
const S3: f64 = -1.0 / 6.0;
const S5: f64 = 1.0 / 120.0;
const S7: f64 = -1.0 / 5040.0;
const S9: f64 = 1.0 / 362_880.0;
const S11: f64 = -1.0 / 39_916_800.0;
const C2: f64 = -0.5;
const C4: f64 = 1.0 / 24.0;
const C6: f64 = -1.0 / 720.0;
const C8: f64 = 1.0 / 40_320.0;
const C10: f64 = -1.0 / 3_628_800.0;
const C12: f64 = 1.0 / 479_001_600.0;

/// `(sin x - x) / x^3` as its Taylor series in `x2 = x^2` (Horner form).
#[inline]
fn sine_tail(x2: f64) -> f64 {
    S3 + x2 * (S5 + x2 * (S7 + x2 * (S9 + x2 * S11)))
}

/// `cos x` as its Taylor series in `x2 = x^2` (Horner form).
#[inline]
fn cosine_series(x2: f64) -> f64 {
    1.0 + x2 * (C2 + x2 * (C4 + x2 * (C6 + x2 * (C8 + x2 * (C10 + x2 * C12)))))
}

/// `(sin x, cos x)`: the Taylor series (Horner form) for `|x| <= 1/16`, the library
/// otherwise. Within two units in the last place of the library's values (tested
/// below) at a fraction of its cost: rotations are most of the integration stage of
/// an ellipsoid scene (docs/ENGINES.md, "Arithmetic of the hot loops").
#[inline]
pub fn half_angle_sin_cos(x: f64) -> (f64, f64) {
    if x.abs() > SERIES_HALF_ANGLE {
        return x.sin_cos();
    }
    let x2 = x * x;
    (x + x * x2 * sine_tail(x2), cosine_series(x2))
}

/// `(sin x / x, cos x)` from `x^2`: the same series as [`half_angle_sin_cos`] with the
/// sine's one power of `x` taken out. Both are even in `x`, so a rotation by the vector
/// `v` (angle `|v|`) needs neither `|v|` nor a division by it: no square root. Beyond
/// the series' range (`x^2 > 1/256`) the library, from `x = sqrt(x^2)`.
#[inline]
pub fn sinc_cos_of_square(x2: f64) -> (f64, f64) {
    if x2 > SERIES_HALF_ANGLE * SERIES_HALF_ANGLE {
        let x = x2.sqrt();
        let (sin, cos) = x.sin_cos();
        return (sin / x, cos);
    }
    (1.0 + x2 * sine_tail(x2), cosine_series(x2))
}

/// Exact flow of `H_k = pi_k^2 / (2 I_k)` for time `h`: the body turns about its axis
/// `k` by `theta = h pi_k / I_k`, and the body-frame momentum turns back by `-theta`.
/// The momentum's `sin theta` and `cos theta` come from the quaternion's half angle by
/// the double-angle identities, so one rotation costs one sine and cosine, not two.
/// The quaternion turn is `(sin(theta/2) e_k, cos(theta/2))`, so `q * turn` is written
/// out with its zero terms dropped: 8 multiplications instead of the general 16.
fn rotate_about_body_axis<const AXIS: usize>(
    orientation: DQuat,
    momentum: DVec3,
    inverse_inertia: DVec3,
    h: f64,
) -> (DQuat, DVec3) {
    let (k, a, b) = (AXIS, (AXIS + 1) % 3, (AXIS + 2) % 3);
    let theta = h * momentum[k] * inverse_inertia[k];
    let (s2, c2) = half_angle_sin_cos(0.5 * theta);
    let (s, c) = (2.0 * s2 * c2, 1.0 - 2.0 * s2 * s2);
    let mut m = momentum;
    // pi' = Rot_k(-theta) pi.
    m[a] = c * momentum[a] + s * momentum[b];
    m[b] = -s * momentum[a] + c * momentum[b];
    // q * turn = (w s2 e_k + c2 v + s2 v x e_k, c2 w - s2 v_k), (v x e_k)_a = v_b,
    // (v x e_k)_b = -v_a.
    let (v, w) = (orientation.xyz(), orientation.w);
    let mut turned = DVec3::ZERO;
    turned[k] = c2 * v[k] + w * s2;
    turned[a] = c2 * v[a] + s2 * v[b];
    turned[b] = c2 * v[b] - s2 * v[a];
    let q = DQuat::from_xyzw(turned.x, turned.y, turned.z, c2 * w - s2 * v[k]);
    (q, m)
}

/// Free rigid-body rotation over `dt` by the symmetric splitting above; for an
/// isotropic body (a sphere: all three moments equal) the exact flow instead, both in
/// the body frame. This is the twin of `shaders/integrate.wgsl`, which keeps every
/// body's momentum in the body frame; the CPU engine itself calls
/// [`split_free_rotation`] or, for an isotropic body, [`isotropic_world_rotation`].
/// `inverse_inertia`: the principal `1/I`.
pub fn free_rotation(
    orientation: DQuat,
    momentum: DVec3,
    inverse_inertia: DVec3,
    dt: f64,
) -> (DQuat, DVec3) {
    let d = inverse_inertia;
    if d.x == d.y && d.y == d.z {
        return isotropic_rotation(orientation, momentum, d.x, dt);
    }
    split_free_rotation(orientation, momentum, d, dt)
}

/// The symmetric splitting `R1(h/2) R2(h/2) R3(h) R2(h/2) R1(h/2)` for any body.
pub fn split_free_rotation(
    orientation: DQuat,
    momentum: DVec3,
    inverse_inertia: DVec3,
    dt: f64,
) -> (DQuat, DVec3) {
    let d = inverse_inertia;
    let (q, m) = rotate_about_body_axis::<0>(orientation, momentum, d, 0.5 * dt);
    let (q, m) = rotate_about_body_axis::<1>(q, m, d, 0.5 * dt);
    let (q, m) = rotate_about_body_axis::<2>(q, m, d, dt);
    let (q, m) = rotate_about_body_axis::<1>(q, m, d, 0.5 * dt);
    let (q, m) = rotate_about_body_axis::<0>(q, m, d, 0.5 * dt);
    (renormalise(q), m)
}

/// Exact free flow of an isotropic body: `omega = pi / I` is constant, so the body
/// turns about `pi` by `theta = dt |pi| / I` and `pi` (on the rotation axis) is
/// unchanged. One sin/cos instead of the splitting's ten, and no splitting error.
fn isotropic_rotation(
    orientation: DQuat,
    momentum: DVec3,
    inverse_inertia: f64,
    dt: f64,
) -> (DQuat, DVec3) {
    // The turn is exp(v) for v = pi dt/(2I), half the rotation vector: its vector part
    // sin|v| v/|v| = sinc|v| v, its scalar part cos|v|, both functions of |v|^2.
    let half_turn = momentum * (0.5 * dt * inverse_inertia);
    let angle_squared = half_turn.length_squared();
    if angle_squared == 0.0 {
        return (orientation, momentum);
    }
    let (sinc, c) = sinc_cos_of_square(angle_squared);
    let axis = half_turn * sinc;
    let turn = DQuat::from_xyzw(axis.x, axis.y, axis.z, c);
    (renormalise(orientation * turn), momentum)
}

/// Exact free flow of an isotropic body from its world angular momentum `L`: `omega =
/// L / I` is constant in the world, so the orientation turns by `exp(omega dt / 2)`
/// on the world side, `q' = turn q` (the body-frame form's `q turn_body` is the same
/// rotation, its axis `q^-1 L` seen from the body), and `L` is unchanged.
pub fn isotropic_world_rotation(
    orientation: DQuat,
    world_momentum: DVec3,
    inverse_inertia: f64,
    dt: f64,
) -> DQuat {
    let half_turn = world_momentum * (0.5 * dt * inverse_inertia);
    let angle_squared = half_turn.length_squared();
    if angle_squared == 0.0 {
        return orientation;
    }
    let (sinc, c) = sinc_cos_of_square(angle_squared);
    let axis = half_turn * sinc;
    renormalise(DQuat::from_xyzw(axis.x, axis.y, axis.z, c) * orientation)
}

/// Largest `| |q|^2 - 1 |` that [`renormalise`] corrects by its Newton step; beyond it
/// (never after a step from a unit quaternion) the exact `q / |q|`.
const NEAR_UNIT: f64 = 1e-6;

/// `q / |q|` for a quaternion that a rotation left unit up to rounding: one Newton
/// step for `1/sqrt(x)` at `x = 1`, `q (3 - |q|^2) / 2`, whose error
/// `(3/8)(|q|^2 - 1)^2` is below 1e-30 when `|q|^2 - 1` is a few ulp. No square
/// root and no division, which a step's rotation would otherwise end on.
#[inline]
pub fn renormalise(q: DQuat) -> DQuat {
    let norm_squared = q.length_squared();
    if (norm_squared - 1.0).abs() < NEAR_UNIT {
        q * (1.5 - 0.5 * norm_squared)
    } else {
        q.normalize()
    }
}

/// World angular velocity from the angular momentum as a body stores it: `R (I^-1 pi)`
/// from the body-frame `pi`, or `L / I` from an isotropic body's world-frame `L`.
/// `inverse_inertia`: the principal `1/I`.
#[inline]
pub fn angular_velocity(orientation: DQuat, momentum: DVec3, inverse_inertia: DVec3) -> DVec3 {
    if is_isotropic(inverse_inertia) {
        momentum * inverse_inertia
    } else {
        orientation * (momentum * inverse_inertia)
    }
}

/// A world torque in the frame a body keeps its angular momentum in: the body frame
/// (`R^T tau`), or the world itself for an isotropic body.
#[inline]
pub fn torque_in_momentum_frame(
    orientation: DQuat,
    torque: DVec3,
    inverse_inertia: DVec3,
) -> DVec3 {
    if is_isotropic(inverse_inertia) {
        torque
    } else {
        orientation.inverse() * torque
    }
}

/// The stored angular momentum of a body turning at the world angular velocity
/// `omega`: `I R^T omega` in the body frame, or `I omega` for an isotropic body.
/// `inertia`: the principal moments (isotropy is judged on their reciprocals, as the
/// engine stores them, so that every step agrees on the frame).
pub fn momentum_of(orientation: DQuat, omega: DVec3, inertia: DVec3) -> DVec3 {
    if is_isotropic(DVec3::ONE / inertia) {
        omega * inertia
    } else {
        (orientation.inverse() * omega) * inertia
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The isotropic shortcut is the splitting's limit: both agree to the splitting's
    /// O(dt^3) per step, and the shortcut keeps the world momentum exactly.
    #[test]
    fn isotropic_rotation_matches_the_splitting() {
        let inverse_inertia = DVec3::splat(0.5);
        let q0 = DQuat::from_rotation_y(0.7);
        let m0 = DVec3::new(0.3, -1.1, 0.8);
        let (mut q, mut m) = (q0, m0);
        let (mut qs, mut ms) = (q0, m0);
        let l0 = q0 * m0;
        let dt = 1e-3;
        for _ in 0..1000 {
            (q, m) = free_rotation(q, m, inverse_inertia, dt);
            (qs, ms) = split_free_rotation(qs, ms, inverse_inertia, dt);
        }
        assert!((q * m - l0).length() < 1e-13);
        // After 1000 steps the two differ by at most ~1000 x (|omega| dt)^3.
        assert!(q.dot(qs).abs() > 1.0 - 1e-12, "{q} vs {qs}");
        // (|omega| dt)^3 = 4e-10 per step, 1000 steps.
        assert!((ms - m).length() < 1e-6 * m0.length());
        // The exact flow turned by |omega| t about pi.
        let angle = m0.length() / 2.0 * dt * 1000.0;
        let expected = q0 * DQuat::from_axis_angle(m0.normalize(), angle);
        assert!(q.dot(expected).abs() > 1.0 - 1e-14);
    }

    /// The world-frame turn of an isotropic body is the body-frame one: after 1000
    /// steps the orientations agree to rounding, and `q pi` stays the world `L`.
    #[test]
    fn isotropic_world_rotation_is_the_body_frame_flow() {
        let inverse_inertia = 0.5;
        let q0 = DQuat::from_rotation_y(0.7) * DQuat::from_rotation_x(-0.4);
        let l = DVec3::new(0.3, -1.1, 0.8);
        let m0 = q0.inverse() * l;
        let (mut q, mut m) = (q0, m0);
        let mut qw = q0;
        for _ in 0..1000 {
            (q, m) = free_rotation(q, m, DVec3::splat(inverse_inertia), 1e-3);
            qw = isotropic_world_rotation(qw, l, inverse_inertia, 1e-3);
        }
        assert!(q.dot(qw).abs() > 1.0 - 1e-14, "{q} vs {qw}");
        assert!((q * m - l).length() < 1e-13);
        assert!((qw.length() - 1.0).abs() < 1e-14);
        assert_eq!(
            angular_velocity(qw, l, DVec3::splat(inverse_inertia)),
            l * inverse_inertia
        );
        let inertia = DVec3::splat(2.0);
        assert_eq!(momentum_of(qw, l * 0.5, inertia), l);
    }

    /// The series against the library over its whole range and across the switch:
    /// within 2 ulp of the value (the library itself is within 1 ulp of exact), and
    /// the library's own values beyond `1/16`.
    #[test]
    fn half_angle_series_matches_the_library() {
        let ulp = |v: f64| f64::EPSILON * v.abs().max(f64::MIN_POSITIVE);
        for k in -20_000..=20_000 {
            let x = SERIES_HALF_ANGLE * k as f64 / 20_000.0;
            let (s, c) = half_angle_sin_cos(x);
            let (s0, c0) = x.sin_cos();
            assert!((s - s0).abs() <= 2.0 * ulp(s0), "sin {x}: {s} vs {s0}");
            assert!((c - c0).abs() <= 2.0 * ulp(c0), "cos {x}: {c} vs {c0}");
        }
        for x in [1e-300, 1e-12, -3e-5, 0.0625 + 1e-12, 0.5, -2.0, 40.0] {
            let (s, c) = half_angle_sin_cos(x);
            let (s0, c0) = x.sin_cos();
            assert!((s - s0).abs() <= 2.0 * ulp(s0) && (c - c0).abs() <= 2.0 * ulp(c0));
        }
        assert_eq!(half_angle_sin_cos(0.0), (0.0, 1.0));
    }

    /// The sinc series against the library's `sin x / x`, from `x^2`: within 2 ulp
    /// over the series' range (the cosine is the sine-cosine series' own), the
    /// library's quotient beyond it, and 1 at 0.
    #[test]
    fn sinc_of_the_square_matches_the_library() {
        let ulp = |v: f64| f64::EPSILON * v.abs().max(f64::MIN_POSITIVE);
        for k in 1..=20_000 {
            let x = SERIES_HALF_ANGLE * k as f64 / 20_000.0;
            let (sinc, c) = sinc_cos_of_square(x * x);
            let expected = x.sin() / x;
            assert!(
                (sinc - expected).abs() <= 2.0 * ulp(expected),
                "sinc {x}: {sinc}"
            );
            assert!((c - x.cos()).abs() <= 2.0 * ulp(c), "cos {x}: {c}");
        }
        for x in [0.0625 + 1e-9, 0.5, 2.0, 40.0] {
            let (sinc, c) = sinc_cos_of_square(x * x);
            let root = (x * x).sqrt();
            assert_eq!((sinc, c), (root.sin() / root, root.cos()));
        }
        assert_eq!(sinc_cos_of_square(0.0), (1.0, 1.0));
    }

    /// The Newton renormalisation against the exact one: quaternions a rotation
    /// leaves off unit by rounding come back within 2 ulp of unit length and of
    /// `q / |q|`; far from unit the exact division is taken.
    #[test]
    fn renormalise_matches_the_exact_normalisation() {
        let mut q = DQuat::from_euler(glam::EulerRot::XYZ, 0.3, -1.2, 2.2);
        let turn = DQuat::from_axis_angle(glam::DVec3::new(0.2, 0.9, -0.4).normalize(), 1e-3);
        for k in 0..10_000 {
            let off = q * turn * (1.0 + (k % 7) as f64 * 3e-16);
            let (fast, exact) = (renormalise(off), off.normalize());
            assert!((fast.length() - 1.0).abs() <= 2.0 * f64::EPSILON, "k={k}");
            let gap = (fast - exact).to_array().map(f64::abs);
            assert!(
                gap.iter().all(|&g| g <= 2.0 * f64::EPSILON),
                "k={k}: {gap:?}"
            );
            q = fast;
        }
        let far = DQuat::from_xyzw(0.0, 0.0, 2.0, 0.0);
        assert_eq!(renormalise(far), far.normalize());
    }

    /// The product with the zero terms dropped is the general product: the dropped
    /// terms are signed zeros, which change no nonzero sum, so the values are equal
    /// (`==`, under which `-0 == +0`).
    #[test]
    fn sparse_turn_is_the_general_product() {
        let inverse_inertia = DVec3::ONE / DVec3::new(1.0, 2.0, 3.5);
        let mut q = DQuat::from_euler(glam::EulerRot::XYZ, 0.3, -1.2, 2.2);
        let m = DVec3::new(0.7, -0.4, 1.3);
        for h in [1e-4, 3e-3, 0.2, 1.5] {
            let general = |axis: usize, q: DQuat| {
                let (s2, c2) = half_angle_sin_cos(0.5 * h * m[axis] * inverse_inertia[axis]);
                let mut v = DVec3::ZERO;
                v[axis] = s2;
                q * DQuat::from_xyzw(v.x, v.y, v.z, c2)
            };
            assert_eq!(
                rotate_about_body_axis::<0>(q, m, inverse_inertia, h).0,
                general(0, q)
            );
            assert_eq!(
                rotate_about_body_axis::<1>(q, m, inverse_inertia, h).0,
                general(1, q)
            );
            assert_eq!(
                rotate_about_body_axis::<2>(q, m, inverse_inertia, h).0,
                general(2, q)
            );
            q = general(2, general(0, q));
        }
    }

    #[test]
    fn free_rotation_keeps_world_momentum_and_norm() {
        let inertia = DVec3::new(1.0, 2.0, 3.0);
        let mut q = DQuat::from_rotation_x(0.3);
        let mut m = DVec3::new(0.4, 1.0, -0.7) * inertia;
        let inverse_inertia = DVec3::ONE / inertia;
        let l0 = q * m;
        for _ in 0..10_000 {
            (q, m) = free_rotation(q, m, inverse_inertia, 1e-2);
        }
        assert!(((q * m) - l0).length() < 1e-12);
        assert!((q.length() - 1.0).abs() < 1e-14);
    }
}
