//! Settled-bed observables: free-surface height, packing fraction and bulk density
//! away from the walls and the free surface (docs/PHYSICS.md §5 "Fill").

use crate::engine::Snapshot;
use crate::shape::{Ellipsoid, Pose};
use glam::DVec3;

#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BedProperties {
    /// Height of the free surface above the plate (m).
    pub surface_height: f64,
    /// Solid volume fraction in the measuring region (-).
    pub packing_fraction: f64,
    /// `packing_fraction * particle density` (kg/m^3).
    pub bulk_density: f64,
    /// Measuring region: radius and height range (m).
    pub region_radius: f64,
    pub region_bottom: f64,
    pub region_top: f64,
    /// Lattice points sampled in the region.
    pub samples: u64,
    pub particles_in_bed: usize,
}

/// Kinetic energy (translation + rotation) of each active particle, summed (J).
pub fn kinetic_energy(snapshot: &Snapshot, shape: &Ellipsoid, mass: f64) -> f64 {
    let inertia = shape.principal_inertia(mass);
    (0..snapshot.position.len())
        .filter(|&i| snapshot.active[i])
        .map(|i| {
            let w_body = snapshot.orientation[i].inverse() * snapshot.angular_velocity[i];
            0.5 * mass * snapshot.velocity[i].length_squared()
                + 0.5 * (inertia * w_body * w_body).element_sum()
        })
        .sum()
}

/// Height of the free surface: the mean centre height of the topmost layer (the
/// particles that fill one equivalent diameter of the cross-section at packing
/// `packing_estimate`) plus the equivalent radius.
pub fn surface_height(
    snapshot: &Snapshot,
    shape: &Ellipsoid,
    hopper_radius: f64,
    packing_estimate: f64,
) -> f64 {
    let mut heights: Vec<f64> = (0..snapshot.position.len())
        .filter(|&i| snapshot.active[i] && snapshot.position[i].z > 0.0)
        .map(|i| snapshot.position[i].z)
        .collect();
    if heights.is_empty() {
        return 0.0;
    }
    heights.sort_by(f64::total_cmp);
    let d_v = shape.equivalent_diameter();
    let layer_volume =
        std::f64::consts::PI * hopper_radius * hopper_radius * d_v * packing_estimate;
    let layer = ((layer_volume / shape.volume()).round() as usize).clamp(1, heights.len());
    let top = &heights[heights.len() - layer..];
    top.iter().sum::<f64>() / top.len() as f64 + 0.5 * d_v
}

/// [`bed_properties`] of a scene's bed: its shape, density, hopper radius and the
/// packing estimate every run measures with.
pub fn scene_bed_properties(snapshot: &Snapshot, scene: &crate::scene::Scene) -> BedProperties {
    bed_properties(
        snapshot,
        &scene.shape,
        scene.config.density,
        scene.hopper_radius,
        crate::scene::PACKING_ESTIMATE,
    )
}

/// Packing fraction by sampling points in the region `r < R - 2 d_v`,
/// `2 d_v < z < surface - 2 d_v` (shrunk to one diameter for shallow beds) and testing
/// each against the particles near it. One point per cubic cell of a third of the
/// smallest semi-axis, jittered inside its cell by a fixed hash (stratified sampling):
/// a plain lattice aliases with ordered packings, the jitter cannot, and the
/// statistical error `sqrt(phi (1 - phi) / samples)` stays below 1e-3 for beds of a
/// few hundred particles.
pub fn bed_properties(
    snapshot: &Snapshot,
    shape: &Ellipsoid,
    density: f64,
    hopper_radius: f64,
    packing_estimate: f64,
) -> BedProperties {
    let d_v = shape.equivalent_diameter();
    let surface = surface_height(snapshot, shape, hopper_radius, packing_estimate);
    let mut margin = 2.0 * d_v;
    if surface - 2.0 * margin < 2.0 * d_v || hopper_radius - margin < d_v {
        margin = d_v;
    }
    let (radius, bottom, top) = (hopper_radius - margin, margin, surface - margin);
    let reach = shape.bounding_radius();
    let members: Vec<usize> = (0..snapshot.position.len())
        .filter(|&i| snapshot.active[i] && snapshot.position[i].z > 0.0)
        .collect();
    let in_bed = members.len();
    let cells = BedCells::new(&snapshot.position, members, 2.0 * reach);
    let spacing = shape.semi_axes.min_element() / 3.0;
    let (mut inside, mut samples) = (0u64, 0u64);
    if radius > 0.0 && top > bottom {
        let n_xy = (2.0 * radius / spacing).ceil() as i64;
        let n_z = ((top - bottom) / spacing).ceil() as i64;
        for iz in 0..n_z {
            let z = bottom + (iz as f64 + 0.5) * spacing;
            for iy in 0..n_xy {
                let y = -radius + (iy as f64 + 0.5) * spacing;
                for ix in 0..n_xy {
                    let x = -radius + (ix as f64 + 0.5) * spacing;
                    if x * x + y * y > radius * radius {
                        continue;
                    }
                    samples += 1;
                    let p =
                        DVec3::new(x, y, z) + (jitter(ix, iy, iz) - DVec3::splat(0.5)) * spacing;
                    let hit = cells.any_near(p, |i| {
                        let pose = Pose::new(snapshot.position[i], snapshot.orientation[i]);
                        (p - pose.center).length_squared() < reach * reach
                            && shape.shape_function(&pose, p) < 0.0
                    });
                    inside += u64::from(hit);
                }
            }
        }
    }
    let packing_fraction = if samples > 0 {
        inside as f64 / samples as f64
    } else {
        0.0
    };
    BedProperties {
        surface_height: surface,
        packing_fraction,
        bulk_density: packing_fraction * density,
        region_radius: radius,
        region_bottom: bottom,
        region_top: top,
        samples,
        particles_in_bed: in_bed,
    }
}

/// The bed's particles binned on a dense grid of cubic cells (a counting sort over
/// the box of the occupied cells): a sample point looks only at the 27 cells around
/// it, without hashing.
struct BedCells {
    origin: [i64; 3],
    dims: [i64; 3],
    cell: f64,
    /// Cell `c`'s particles are `sorted[start[c]..start[c + 1]]`.
    start: Vec<usize>,
    sorted: Vec<usize>,
}

impl BedCells {
    fn new(position: &[DVec3], members: Vec<usize>, cell: f64) -> Self {
        let key = |p: DVec3| (p / cell).floor().as_i64vec3().to_array();
        let (mut lo, mut hi) = ([i64::MAX; 3], [i64::MIN; 3]);
        for &i in &members {
            let k = key(position[i]);
            for a in 0..3 {
                lo[a] = lo[a].min(k[a]);
                hi[a] = hi[a].max(k[a]);
            }
        }
        if members.is_empty() {
            (lo, hi) = ([0; 3], [-1; 3]);
        }
        let dims = [hi[0] - lo[0] + 1, hi[1] - lo[1] + 1, hi[2] - lo[2] + 1];
        let mut cells = BedCells {
            origin: lo,
            dims,
            cell,
            start: vec![0; (dims[0] * dims[1] * dims[2]).max(0) as usize + 1],
            sorted: Vec::new(),
        };
        let index: Vec<usize> = members
            .iter()
            .map(|&i| cells.index(key(position[i])).unwrap_or(0))
            .collect();
        for &c in &index {
            cells.start[c + 1] += 1;
        }
        for c in 1..cells.start.len() {
            cells.start[c] += cells.start[c - 1];
        }
        let mut fill = cells.start.clone();
        cells.sorted = vec![0; members.len()];
        for (&i, &c) in members.iter().zip(&index) {
            cells.sorted[fill[c]] = i;
            fill[c] += 1;
        }
        cells
    }

    /// Dense index of cell `k`, `None` outside the box.
    fn index(&self, k: [i64; 3]) -> Option<usize> {
        let r = [0, 1, 2].map(|a| k[a] - self.origin[a]);
        let inside = (0..3).all(|a| (0..self.dims[a]).contains(&r[a]));
        inside.then(|| (r[0] + self.dims[0] * (r[1] + self.dims[1] * r[2])) as usize)
    }

    /// Whether `test` holds for any particle in the 27 cells around `p`.
    fn any_near(&self, p: DVec3, mut test: impl FnMut(usize) -> bool) -> bool {
        let c = (p / self.cell).floor().as_i64vec3().to_array();
        for dz in -1..=1 {
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let Some(k) = self.index([c[0] + dx, c[1] + dy, c[2] + dz]) else {
                        continue;
                    };
                    if self.sorted[self.start[k]..self.start[k + 1]]
                        .iter()
                        .any(|&i| test(i))
                    {
                        return true;
                    }
                }
            }
        }
        false
    }
}

/// Deterministic offsets in [0, 1)^3 for a lattice cell (SplitMix64 of its index).
fn jitter(ix: i64, iy: i64, iz: i64) -> DVec3 {
    let mut z = (ix as u64).wrapping_mul(0x9E3779B97F4A7C15)
        ^ (iy as u64).wrapping_mul(0xC2B2AE3D27D4EB4F)
        ^ (iz as u64).wrapping_mul(0x165667B19E3779F9);
    let mut next = || {
        z = z.wrapping_add(0x9E3779B97F4A7C15);
        let mut x = z;
        x = (x ^ (x >> 30)).wrapping_mul(0xBF58476D1CE4E5B9);
        x = (x ^ (x >> 27)).wrapping_mul(0x94D049BB133111EB);
        ((x ^ (x >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    };
    DVec3::new(next(), next(), next())
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DQuat;

    /// A simple cubic lattice of touching spheres has packing fraction pi/6.
    #[test]
    fn simple_cubic_lattice_packing_fraction() {
        let r = 0.005;
        let mut s = Snapshot::default();
        let n = 24;
        for iz in 0..n {
            for iy in 0..n {
                for ix in 0..n {
                    let p = DVec3::new(
                        -0.12 + (ix as f64 + 0.5) * 2.0 * r,
                        -0.12 + (iy as f64 + 0.5) * 2.0 * r,
                        (iz as f64 + 0.5) * 2.0 * r,
                    );
                    s.position.push(p);
                    s.orientation.push(DQuat::IDENTITY);
                    s.velocity.push(DVec3::ZERO);
                    s.angular_velocity.push(DVec3::ZERO);
                    s.active.push(p.truncate().length() < 0.11);
                }
            }
        }
        let b = bed_properties(&s, &Ellipsoid::sphere(r), 2500.0, 0.11, 0.6);
        assert!(
            (b.packing_fraction / (std::f64::consts::PI / 6.0) - 1.0).abs() < 0.01,
            "{b:?}"
        );
        assert!(
            (b.surface_height - 0.24).abs() < 0.006,
            "{}",
            b.surface_height
        );
    }
}
