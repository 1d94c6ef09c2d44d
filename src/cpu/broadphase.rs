//! Uniform-grid broad phase (docs/PHYSICS.md §2), linear in N: cell index per particle, a
//! counting sort that keeps particle ids ascending within each cell, and a search of
//! the 27 neighbour cells in a fixed order. `shaders/hash.wgsl` and
//! `shaders/pair_search.wgsl` produce exactly this order.

use glam::DVec3;

/// A box of cubic cells. Positions outside the box are clamped onto its boundary
/// cells: clamping never separates two particles that were in neighbouring cells, so
/// no contact is lost, only a few extra candidates are tested. The engines park a
/// particle whose centre leaves the box ([`GridSpec::is_outside`]), so clamping only
/// ever concerns inactive slots and the reach of a particle just inside.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GridSpec {
    pub origin: DVec3,
    pub cell_size: f64,
    pub dims: [u32; 3],
}

/// The box a grid covers (see [`GridSpec::grid_box`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GridBox {
    pub lo: DVec3,
    pub hi: DVec3,
}

impl GridBox {
    /// Whether a finite point lies outside (`p < lo` or `p >= hi` in some coordinate).
    /// Compared against the corners, with no division, because the CPU engine asks it of
    /// every particle at every step. NaN is never outside: a non-finite position is an
    /// instability, which the integration reports with the step and the particle.
    #[inline]
    pub fn is_outside(&self, p: DVec3) -> bool {
        (p.cmplt(self.lo).any() || p.cmpge(self.hi).any()) && p.is_finite()
    }
}

impl GridSpec {
    /// Grid over `[lo, hi]` with cells at least `min_cell` wide (the largest bounding
    /// diameter plus skin), capped at `max_cells` cells by growing the cells.
    pub fn covering(lo: DVec3, hi: DVec3, min_cell: f64, max_cells: u64) -> Self {
        let extent = (hi - lo).max(DVec3::splat(min_cell));
        let mut cell = min_cell;
        loop {
            let dims = (extent / cell).ceil().max(DVec3::ONE);
            let count = dims.x as u64 * dims.y as u64 * dims.z as u64;
            if count <= max_cells {
                return Self {
                    origin: lo,
                    cell_size: cell,
                    dims: [dims.x as u32, dims.y as u32, dims.z as u32],
                };
            }
            cell *= 1.1;
        }
    }

    pub fn cell_count(&self) -> usize {
        self.dims[0] as usize * self.dims[1] as usize * self.dims[2] as usize
    }

    /// Integer cell coordinates of a point, clamped into the grid.
    pub fn cell_coords(&self, p: DVec3) -> [u32; 3] {
        let rel = (p - self.origin) / self.cell_size;
        let clamp = |v: f64, n: u32| -> u32 {
            if v.is_nan() || v < 0.0 {
                0
            } else {
                (v as u64).min(n as u64 - 1) as u32
            }
        };
        [
            clamp(rel.x, self.dims[0]),
            clamp(rel.y, self.dims[1]),
            clamp(rel.z, self.dims[2]),
        ]
    }

    /// The grid's box, `origin` to `origin + dims cell_size`: the cells
    /// [`Self::cell_coords`] would clamp a point outside onto. A particle whose centre leaves
    /// it has left the scene: both engines park it and report it (`Engine::take_escaped`), so
    /// that no boundary cell collects particles.
    pub fn grid_box(&self) -> GridBox {
        let dims = DVec3::new(
            self.dims[0] as f64,
            self.dims[1] as f64,
            self.dims[2] as f64,
        );
        GridBox {
            lo: self.origin,
            hi: self.origin + dims * self.cell_size,
        }
    }

    /// [`GridBox::is_outside`] of [`Self::grid_box`].
    pub fn is_outside(&self, p: DVec3) -> bool {
        self.grid_box().is_outside(p)
    }

    pub fn linear_index(&self, c: [u32; 3]) -> u32 {
        c[0] + self.dims[0] * (c[1] + self.dims[1] * c[2])
    }

    pub fn cell_index(&self, p: DVec3) -> u32 {
        self.linear_index(self.cell_coords(p))
    }

    /// Linear indices of the cells around (and including) cell `c` that lie in the
    /// grid, in the canonical order `(dz, dy, dx)` from -1 to 1.
    pub fn neighbour_cells(&self, c: [u32; 3]) -> impl Iterator<Item = usize> + '_ {
        (-1i64..=1).flat_map(move |dz| {
            (-1i64..=1).flat_map(move |dy| {
                (-1i64..=1).filter_map(move |dx| {
                    let (x, y, z) = (c[0] as i64 + dx, c[1] as i64 + dy, c[2] as i64 + dz);
                    let inside = x >= 0
                        && y >= 0
                        && z >= 0
                        && x < self.dims[0] as i64
                        && y < self.dims[1] as i64
                        && z < self.dims[2] as i64;
                    inside.then(|| self.linear_index([x as u32, y as u32, z as u32]) as usize)
                })
            })
        })
    }
}

/// Particles sorted by cell: `sorted[cell_start[c]..cell_start[c+1]]` are the ids in
/// cell `c`, ascending.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CellList {
    pub cell_of: Vec<u32>,
    pub cell_start: Vec<u32>,
    pub sorted: Vec<u32>,
}

/// Marks a particle that takes no part in contacts (removed or parked).
pub const NO_CELL: u32 = u32::MAX;

impl CellList {
    /// Counting sort: counts per cell, exclusive prefix sum, scatter in id order.
    pub fn build(grid: &GridSpec, positions: &[DVec3], active: &[bool]) -> Self {
        let cells = grid.cell_count();
        let cell_of: Vec<u32> = positions
            .iter()
            .zip(active)
            .map(|(p, &a)| if a { grid.cell_index(*p) } else { NO_CELL })
            .collect();
        let mut counts = vec![0u32; cells + 1];
        for &c in &cell_of {
            if c != NO_CELL {
                counts[c as usize + 1] += 1;
            }
        }
        for c in 0..cells {
            counts[c + 1] += counts[c];
        }
        let cell_start = counts.clone();
        let mut cursor = counts;
        let mut sorted = vec![0u32; cell_start[cells] as usize];
        for (id, &c) in cell_of.iter().enumerate() {
            if c != NO_CELL {
                sorted[cursor[c as usize] as usize] = id as u32;
                cursor[c as usize] += 1;
            }
        }
        Self {
            cell_of,
            cell_start,
            sorted,
        }
    }

    /// Calls `visit(i, j)` for every pair `i < j` of active particles whose bounding
    /// spheres overlap, in the canonical order: `i` ascending, then neighbour cells
    /// `(dz, dy, dx)` from -1 to 1, then `j` ascending within a cell.
    pub fn for_each_candidate(
        &self,
        grid: &GridSpec,
        positions: &[DVec3],
        bounding_radius: &[f64],
        mut visit: impl FnMut(usize, usize),
    ) {
        for i in 0..positions.len() {
            if self.cell_of[i] == NO_CELL {
                continue;
            }
            self.for_each_neighbour_of(grid, i, positions, bounding_radius, |j| {
                if j > i {
                    visit(i, j)
                }
            });
        }
    }

    /// Every active `j != i` whose bounding sphere overlaps that of `i`, canonical order.
    pub fn for_each_neighbour_of(
        &self,
        grid: &GridSpec,
        i: usize,
        positions: &[DVec3],
        bounding_radius: &[f64],
        mut visit: impl FnMut(usize),
    ) {
        let c = grid.cell_coords(positions[i]);
        for cell in grid.neighbour_cells(c) {
            let range = self.cell_start[cell] as usize..self.cell_start[cell + 1] as usize;
            for &j in &self.sorted[range] {
                let j = j as usize;
                if j == i {
                    continue;
                }
                let reach = bounding_radius[i] + bounding_radius[j];
                if (positions[j] - positions[i]).length_squared() < reach * reach {
                    visit(j);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Against brute force: the grid finds exactly the overlapping bounding spheres,
    /// including particles clamped from outside the box.
    #[test]
    fn grid_candidates_equal_brute_force() {
        let mut s = 12345u64;
        let mut next = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as f64) / ((1u64 << 53) as f64)
        };
        let n = 501;
        let positions: Vec<DVec3> = (0..n)
            .map(|_| DVec3::new(next() * 1.2 - 0.1, next(), next() * 1.3 - 0.15))
            .collect();
        let radii: Vec<f64> = (0..n).map(|_| 0.02 + 0.03 * next()).collect();
        let active: Vec<bool> = (0..n).map(|k| k % 17 != 3).collect();
        let grid = GridSpec::covering(DVec3::ZERO, DVec3::ONE, 0.1, 1 << 20);
        let cells = CellList::build(&grid, &positions, &active);
        let mut found = Vec::new();
        cells.for_each_candidate(&grid, &positions, &radii, |i, j| found.push((i, j)));
        let mut brute = Vec::new();
        for i in 0..n {
            for j in i + 1..n {
                let r = radii[i] + radii[j];
                if active[i] && active[j] && (positions[j] - positions[i]).length_squared() < r * r
                {
                    brute.push((i, j));
                }
            }
        }
        found.sort();
        assert_eq!(found, brute);
        assert!(!brute.is_empty());
    }
}
