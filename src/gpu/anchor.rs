//! Integer-anchored positions, the host side of `shaders/common/anchor.wgsl` (which explains the
//! error budget). A coordinate `x` (f64) becomes `k QUANTUM + r` with `k: i32` and `r: f32`;
//! the split is exact up to the f32 rounding of `r`, i.e. to `ulp(QUANTUM/2)`. Also the split
//! angular momentum of the same file: a coarse f32 vector on a power-of-two grid plus a fine one.

use crate::error::{Error, Result};
use glam::{DQuat, DVec3};

/// Positions are resolved to quanta of `2^exponent` metres.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Quantum {
    pub exponent: i32,
}

/// The quantum is about `2^-QUANTA_PER_DIAMETER_BITS` of the largest bounding diameter: fine
/// enough that the f32 remainder resolves `2^-38` of a diameter, coarse enough that a domain of
/// `2^16` diameters stays far inside the i32 range and that `precise_length` (valid to
/// `2^24` quanta) covers every candidate pair and a hopper radius of several hundred diameters.
pub const QUANTA_PER_DIAMETER_BITS: i32 = 13;

/// Anchors stay below this many quanta (headroom for the i32 arithmetic of anchor.wgsl).
pub const MAX_ANCHOR: f64 = (1u64 << 30) as f64;

impl Quantum {
    /// The quantum for a scene whose largest bounding diameter is `diameter` (m).
    pub fn for_diameter(diameter: f64) -> Self {
        let exponent =
            diameter.max(f64::MIN_POSITIVE).log2().floor() as i32 - QUANTA_PER_DIAMETER_BITS;
        Self { exponent }
    }

    /// Quantum size (m).
    pub fn size(&self) -> f64 {
        2f64.powi(self.exponent)
    }

    /// `x = k q + r` with `|r| <= q/2`.
    pub fn split(&self, x: f64) -> (i32, f32) {
        let q = self.size();
        let k = (x / q).round();
        (k as i32, (x - k * q) as f32)
    }

    pub fn split_vec(&self, v: DVec3) -> ([i32; 4], [f32; 4]) {
        let (kx, rx) = self.split(v.x);
        let (ky, ry) = self.split(v.y);
        let (kz, rz) = self.split(v.z);
        ([kx, ky, kz, 0], [rx, ry, rz, 0.0])
    }

    pub fn join(&self, k: i32, r: f32) -> f64 {
        k as f64 * self.size() + r as f64
    }

    pub fn join_vec(&self, k: [i32; 4], r: [f32; 4]) -> DVec3 {
        DVec3::new(
            self.join(k[0], r[0]),
            self.join(k[1], r[1]),
            self.join(k[2], r[2]),
        )
    }

    /// Fails with a named field when `x` lies beyond the anchored range.
    pub fn check_range(&self, field: &str, v: DVec3) -> Result<()> {
        let limit = MAX_ANCHOR * self.size();
        if !(v.abs().max_element() < limit) {
            return Err(Error::config(
                field,
                format!("{v:?} m"),
                format!(
                    "coordinates within +-{limit:.3e} m (2^30 position quanta of {:.3e} m, set by the \
                     largest particle)",
                    self.size()
                ),
            ));
        }
        Ok(())
    }
}

/// The smallest grid of a split momentum, 2^-100 (anchor.wgsl `SPLIT_MIN_GRID`).
pub const SPLIT_MIN_GRID: f32 = 7.888_609e-31;

/// The grid of a split momentum whose nearest f32 is `v`: 2^-16 of the largest component's
/// power of two (mirrors anchor.wgsl `split_grid`, bit for bit).
pub fn split_grid(v: [f32; 3]) -> f32 {
    let largest = v[0].abs().max(v[1].abs()).max(v[2].abs());
    let power = f32::from_bits(largest.to_bits() & 0x7f80_0000);
    (power * (1.0 / 65536.0)).max(SPLIT_MIN_GRID)
}

/// A body-frame angular momentum as the GPU holds it, `(coarse, fine)` with `coarse` the
/// multiple of the grid nearest to `m` (ties to even, as WGSL `round`) and `fine` the rest:
/// the form every `split_add` of anchor.wgsl leaves, so a momentum saved from the GPU
/// (`join_momentum`, exact in f64) splits back into the same two vectors. A non-finite `m`
/// stays whole in `coarse`.
pub fn split_momentum(m: DVec3) -> ([f32; 4], [f32; 4]) {
    let nearest = m.as_vec3();
    if !nearest.is_finite() {
        return (vec4(m, 0.0), [0.0; 4]);
    }
    let g = split_grid(nearest.to_array()) as f64;
    let q = m / g;
    let coarse = DVec3::new(
        q.x.round_ties_even(),
        q.y.round_ties_even(),
        q.z.round_ties_even(),
    ) * g;
    (vec4(coarse, 0.0), vec4(m - coarse, 0.0))
}

/// `coarse + fine`, exact in f64.
pub fn join_momentum(coarse: [f32; 4], fine: [f32; 4]) -> DVec3 {
    dvec3(coarse) + dvec3(fine)
}

pub fn vec4(v: DVec3, w: f32) -> [f32; 4] {
    [v.x as f32, v.y as f32, v.z as f32, w]
}

/// A warm start as the GPU stores it (a body-frame point, `PairWarm` and `WallState`) in
/// an engine state. The GPU keeps no multipliers (`contact::geometry::warm_multiplier`):
/// zero, which a CPU resuming this state reads as a cold start of that one solve.
pub fn warm_point(stored: [f32; 3]) -> crate::contact::geometry::WarmPoint {
    crate::contact::geometry::WarmPoint {
        body_offset: dvec3(stored),
        multiplier: 0.0,
    }
}

/// A packed vector of the pair and wall records (`array<f32, 3>` in WGSL).
pub fn vec3(v: DVec3) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

pub fn quat4(q: DQuat) -> [f32; 4] {
    [q.x as f32, q.y as f32, q.z as f32, q.w as f32]
}

/// The xyz of a vec4, or a packed vector.
pub fn dvec3<const N: usize>(v: [f32; N]) -> DVec3 {
    DVec3::new(v[0] as f64, v[1] as f64, v[2] as f64)
}

pub fn dquat(q: [f32; 4]) -> DQuat {
    DQuat::from_xyzw(q[0] as f64, q[1] as f64, q[2] as f64, q[3] as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The split is the one `split_add` keeps: coarse a multiple of the grid of the nearest
    /// f32, |fine| <= grid/2, the sum exact to the f32 rounding of the fine part (2^-40 of the
    /// largest component), and a momentum joined from a split splits back into the same bits.
    #[test]
    fn split_momenta_round_trip_bit_for_bit() {
        let mut x = 0.3f64;
        for k in 0..2000 {
            x = (x * 3.7 + 0.1).fract();
            let scale = 10f64.powi(k % 30 - 20);
            let m = DVec3::new(x - 0.5, (x * 7.0).fract() - 0.5, (x * 13.0).fract() - 0.5) * scale;
            let (coarse, fine) = split_momentum(m);
            let g = split_grid([
                coarse[0] + fine[0],
                coarse[1] + fine[1],
                coarse[2] + fine[2],
            ]);
            for c in 0..3 {
                assert_eq!((coarse[c] / g).fract(), 0.0, "{m:?}");
                assert!(fine[c].abs() <= 0.5 * g, "{m:?}");
            }
            let joined = join_momentum(coarse, fine);
            let largest = m.abs().max_element();
            assert!(
                (joined - m).abs().max_element() <= largest * 2f64.powi(-40),
                "{m:?}"
            );
            assert_eq!(split_momentum(joined), (coarse, fine), "{m:?}");
        }
    }

    #[test]
    fn a_non_finite_momentum_stays_whole() {
        let (coarse, fine) = split_momentum(DVec3::new(f64::NAN, 1.0, 0.0));
        assert!(coarse[0].is_nan() && coarse[1] == 1.0 && fine == [0.0; 4]);
        let (coarse, _) = split_momentum(DVec3::new(1e300, 0.0, 0.0));
        assert!(coarse[0].is_infinite());
        assert_eq!(split_momentum(DVec3::ZERO), ([0.0; 4], [0.0; 4]));
        assert_eq!(2f32.powi(-100), SPLIT_MIN_GRID);
    }

    #[test]
    fn split_is_exact_to_the_remainder_rounding() {
        let q = Quantum::for_diameter(0.002);
        assert_eq!(q.exponent, -9 - QUANTA_PER_DIAMETER_BITS);
        for x in [0.0, 0.3, -0.15, 0.123456789012345, 1e-9, 12.5] {
            let (k, r) = q.split(x);
            assert!(r.abs() as f64 <= 0.5 * q.size());
            // f32 rounding of |r| <= q/2 is at most q 2^-26.
            assert!((q.join(k, r) - x).abs() <= q.size() * 2f64.powi(-26), "{x}");
        }
    }
}
