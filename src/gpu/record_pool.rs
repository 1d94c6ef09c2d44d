//! How many candidates a build keeps, on average, for a particle in a dense random packing: the
//! estimate the default pair-record pool ([`super::default_pair_records`]) and the list
//! capacity ([`super::default_neighbour_capacity`]) are sized from.
//!
//! A build keeps a pair whose bounding spheres come within the skin, except a pair with an
//! ellipsoid that stays separated along its centre line until the next build
//! (`shaders/pair_search.wgsl`, docs/ENGINES.md "Orientation margin"). Along a direction `u` from
//! a particle's centre, a partner's centre is kept when it lies within
//! `rho(u) = h_i(u) + h_j(u) + m` (the two support extents and the margin), and within the
//! bounding-sphere reach `R = r_i + r_j + skin`. The kept region is star-shaped with volume
//! `(4 pi / 3) E_u[min(rho, R)^3]`, so a packing of solid fraction 0.7 puts
//! `0.7 E[min(rho, R)^3] / (a1 a2 a3)` centres in it, as `0.7 R^3 / (a1 a2 a3)` in the bounding
//! sphere. With random orientations, `u` seen from each body's frame is an independent uniform
//! direction; the mean is taken over a fixed lattice of body-frame directions for both.
//!
//! An aligned packing keeps fewer (the bench's AR 2 lattice bed: 39% of its bounding-sphere
//! candidates, against 54% in a discharging hopper filled at random), so the random packing is
//! the one the pool's mean must hold; the pool then adds half again for what the estimate
//! leaves out. At the default skin this gives 9 records per sphere, 12 at AR 0.5, 14 at AR 2 and
//! 22 at AR 3 (`tests/gpu_errors.rs` holds dense beds under 80% of the pool).

use crate::shape::Ellipsoid;
use glam::DVec3;

/// Solid fraction of the dense packing the estimates assume.
const DENSE_SOLID_FRACTION: f64 = 0.7;

/// Body-frame directions the mean is taken over, a Fibonacci lattice on the unit sphere.
const DIRECTIONS: usize = 128;

/// Distance (as a multiple of the skin) below which a pair is always kept: the build's test
/// (`x = skin / |s| < 0.5`).
const ALWAYS_KEPT_SKINS: f64 = 2.0;

fn fibonacci_directions() -> Vec<DVec3> {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..DIRECTIONS)
        .map(|k| {
            let z = 1.0 - (2.0 * k as f64 + 1.0) / DIRECTIONS as f64;
            let r = (1.0 - z * z).sqrt();
            let phi = golden * k as f64;
            DVec3::new(r * phi.cos(), r * phi.sin(), z)
        })
        .collect()
}

/// Distinct shapes evaluated at most: the count of a shape is at most its bounding-sphere
/// count, so past this many (in decreasing bounding-sphere count) the next one's bounding count
/// bounds the rest.
const MAX_EVALUATED_SHAPES: usize = 64;

/// What the dense-packing estimates take from a scene: the largest body (bounding radius),
/// which they take as every particle's partner, and the smallest volume, which sets the number
/// density.
struct DensePacking {
    partner: Ellipsoid,
    v_min: f64,
    skin: f64,
}

impl DensePacking {
    fn of(shapes: &[Ellipsoid], skin: f64) -> Option<Self> {
        let partner = shapes
            .iter()
            .copied()
            .max_by(|a, b| a.bounding_radius().total_cmp(&b.bounding_radius()))?;
        let v_min = shapes
            .iter()
            .map(|s| s.semi_axes.element_product())
            .fold(f64::INFINITY, f64::min);
        Some(Self {
            partner,
            v_min,
            skin,
        })
    }

    /// The bounding-sphere reach of a particle of `shape` and its partner, with the skin.
    fn reach(&self, shape: &Ellipsoid) -> f64 {
        shape.bounding_radius() + self.partner.bounding_radius() + self.skin
    }

    /// The bounding spheres within reach: `0.7 reach^3 / (a1 a2 a3)_min`.
    fn bounding_candidates(&self, shape: &Ellipsoid) -> f64 {
        DENSE_SOLID_FRACTION * self.reach(shape).powi(3) / self.v_min
    }

    /// Those a build keeps: the star-shaped region's mean cube over pairs of body-frame
    /// directions (the module's header); all of them for two spheres.
    fn kept_candidates(&self, shape: &Ellipsoid, directions: &[DVec3]) -> f64 {
        let (partner, skin, reach) = (&self.partner, self.skin, self.reach(shape));
        if shape.is_sphere() && partner.is_sphere() {
            return self.bounding_candidates(shape);
        }
        let excess = shape.departure() + partner.departure();
        let mut sum = 0.0;
        for &vi in directions {
            let hi = shape.support_extent(vi);
            for &vj in directions {
                let extents = hi + partner.support_extent(vj);
                let x = skin / extents;
                let rho = if extents > ALWAYS_KEPT_SKINS * skin {
                    extents + skin + excess * x / (1.0 - x * x).sqrt()
                } else {
                    reach
                };
                sum += rho.min(reach).powi(3);
            }
        }
        let mean = sum / (directions.len() * directions.len()) as f64;
        DENSE_SOLID_FRACTION * mean / self.v_min
    }
}

/// The candidates a build keeps for a particle of the largest such count among `shapes` in a
/// dense random packing ([`DensePacking`]). Spheres (every pair of them is kept): the
/// bounding-sphere count itself. Linear in the number of particles: distinct shapes are taken
/// by their semi-axes' bits, visited in decreasing bounding-sphere count and left once that
/// count falls below the best kept count (it bounds a shape's kept count from above), or
/// after [`MAX_EVALUATED_SHAPES`] of them, when the next one's bounding count stands for the
/// rest (an upper bound, so the pool only grows).
pub fn dense_kept_candidates(shapes: &[Ellipsoid], skin: f64) -> f64 {
    let mut distinct: Vec<Ellipsoid> = shapes
        .iter()
        .map(|s| (s.semi_axes.to_array().map(f64::to_bits), *s))
        .collect::<std::collections::BTreeMap<_, _>>()
        .into_values()
        .collect();
    let Some(packing) = DensePacking::of(&distinct, skin) else {
        return 0.0;
    };
    let bounding = |s: &Ellipsoid| packing.bounding_candidates(s);
    distinct.sort_by(|a, b| bounding(b).total_cmp(&bounding(a)));
    let directions = fibonacci_directions();
    let mut best = 0.0f64;
    for (k, s) in distinct.iter().enumerate() {
        if bounding(s) <= best {
            break;
        }
        if k == MAX_EVALUATED_SHAPES {
            return bounding(s);
        }
        best = best.max(packing.kept_candidates(s, &directions));
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Spheres are all kept. A prolate AR 2 body keeps about what the GPU engine's builds keep
    /// in a discharging AR 2 hopper filled at random, 5.5 of 10.3 records per particle (54%,
    /// benches/RESULTS.md), and more than the aligned bench bed's 39%. The lattice's mean of a
    /// direction's cosine squared is a third, as for uniform directions.
    #[test]
    fn the_estimate_keeps_spheres_and_prunes_elongated_bodies() {
        let d = 0.004;
        let skin = 0.2 * d;
        let sphere = Ellipsoid::sphere(0.5 * d);
        let reach = 2.0 * sphere.bounding_radius() + skin;
        let all = 0.7 * reach.powi(3) / sphere.semi_axes.element_product();
        assert!((dense_kept_candidates(&[sphere], skin) / all - 1.0).abs() < 1e-12);
        let prolate = Ellipsoid::spheroid(d, 2.0);
        let r = prolate.bounding_radius();
        let bounding = 0.7 * (2.0 * r + skin).powi(3) / prolate.semi_axes.element_product();
        let kept = dense_kept_candidates(&[prolate; 3], skin) / bounding;
        assert!(kept > 0.45 && kept < 0.65, "{kept}");
        let mean_z2: f64 = fibonacci_directions()
            .iter()
            .map(|v| v.z * v.z)
            .sum::<f64>()
            / DIRECTIONS as f64;
        assert!((mean_z2 - 1.0 / 3.0).abs() < 1e-3, "{mean_z2}");
    }

    /// The list capacity is twice the kept count: spheres get their bounding-sphere count twice
    /// over (20 at the default skin, as before the lists had an orientation margin), elongated
    /// bodies far less than theirs.
    #[test]
    fn the_list_capacity_is_twice_the_kept_count() {
        let d = 0.004;
        let skin = 0.2 * d;
        let capacity = |s: Ellipsoid| crate::gpu::default_neighbour_capacity(&[s], skin);
        assert_eq!(capacity(Ellipsoid::sphere(0.5 * d)), 20);
        for ar in [0.5, 2.0, 3.0, 5.0] {
            let s = Ellipsoid::spheroid(d, ar);
            let kept = dense_kept_candidates(&[s], skin);
            let bounding =
                0.7 * (2.0 * s.bounding_radius() + skin).powi(3) / s.semi_axes.element_product();
            eprintln!(
                "AR {ar}: capacity {}, kept {kept:.2}, bounding {bounding:.2}",
                capacity(s)
            );
            assert_eq!(capacity(s), (2.0 * kept).ceil() as u32);
            assert!(kept < bounding, "AR {ar}: {kept} of {bounding}");
        }
    }

    /// A million distinct shapes (a size distribution) are estimated from a few of them, and
    /// the answer stays between the largest shape's own kept count and the bounding-sphere
    /// count of the largest.
    #[test]
    fn many_distinct_shapes_give_a_bounded_estimate() {
        let skin = 0.2 * 0.004;
        let shapes: Vec<Ellipsoid> = (0..1_000_000)
            .map(|k| Ellipsoid::spheroid(0.004 * (1.0 + 1e-6 * k as f64), 2.0))
            .collect();
        let kept = dense_kept_candidates(&shapes, skin);
        let largest = shapes[shapes.len() - 1];
        let v_min = shapes[0].semi_axes.element_product();
        let own = DensePacking {
            partner: largest,
            v_min,
            skin,
        }
        .kept_candidates(&largest, &fibonacci_directions());
        let bounding = 0.7 * (2.0 * largest.bounding_radius() + skin).powi(3) / v_min;
        assert!(
            kept >= own && kept <= bounding,
            "{own} <= {kept} <= {bounding}"
        );
    }
}
