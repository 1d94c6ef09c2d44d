//! Flow zones from the time-averaged fields (docs/PHYSICS.md §5 "Flow pattern"): the
//! stagnant zone at the bottom corner with its angle, and the mixed region near the
//! side wall.
//!
//! # Stagnant zone
//! 1. Orifice speed `v_o`: the solid-mass-weighted mean of the mean-flow speed
//!    `|<v>|` over the bins above the orifice (`r < D0/2`) whose centres lie within
//!    one `d_v` of the plate.
//! 2. A bin is a stagnant candidate when it is dense (`solid_fraction >=
//!    dense_fraction`, 0.3: inside the bed, not the dilute recycling zone above it)
//!    and `|<v>| < stagnant_fraction * v_o` (1%).
//! 3. The stagnant zone is the 4-connected set of candidates grown from the
//!    *corner neighbourhood* ([`corner_seeds`]): the bottom corner bin (wall column,
//!    bottom row), its neighbour along the wall (wall column, second row), its
//!    neighbour along the base (bottom row, next column in), and any further bin
//!    whose centre lies within one `d_v` of the corner (`r = R`, `z = 0`). Every bin
//!    of that neighbourhood that is itself a candidate seeds the zone; the others do
//!    not. Isolated slow bins elsewhere do not count. Area (m^2, in the r–z half
//!    plane) and volume (m^3, revolved). The rule is stated in docs/PHYSICS.md §5
//!    "Flow pattern".
//!
//!    Why a neighbourhood and not the corner bin alone: the wall and the plate each
//!    loosen the first particle layer, about one `d_v` thick, and in the corner both
//!    act, so the corner bin is only partly filled. At the default bin (`d_v / 2`)
//!    its solid fraction sits at the dense cut: in the D = 20 `d_v` shape sweep it
//!    was 0.287–0.298 in 9 of the 18 non-sphere runs, and the former rule, seeded
//!    from the corner bin alone, found no zone although the slow dense region beside
//!    it was as large as in the other fills (docs/RESULTS.md "Flow pattern"). The
//!    neighbourhood is the layer within one `d_v` of the corner, where that loss of
//!    packing acts. At `bin = d_v / 2` it is exactly the corner bin and its two
//!    neighbours (centres 0.35 and 0.79 `d_v` from the corner; the diagonal bin is at
//!    1.06 `d_v`); coarser grids keep the two neighbours, finer grids take the whole
//!    layer. The thresholds are unchanged, and a seed must itself be dense and slow,
//!    so this cannot make a zone where there is no slow dense bed at the corner.
//! 4. Boundary: in every column whose bottom bin is stagnant, the height where the
//!    speed crosses the threshold above the contiguous stagnant bins, interpolated
//!    linearly in `ln |<v>|` between the bin centres on either side (the speed decays
//!    roughly exponentially into the shoulder, so this is sub-bin accurate). A
//!    column stagnant up to the top of the dense bed has no crossing and is flagged.
//!    The inner radius, where the zone meets the plate, is interpolated the same way
//!    along the bottom row. A column whose foot is a seed bin below the dense cut
//!    (the loosened corner bin of step 3) is measured from the first bin above it
//!    that is dense, so the wall column still gives its boundary point, the wall
//!    height and the secant angle of step 5 when the corner bin itself is too loose
//!    to count.
//! 5. Angle at the bottom corner (the inclination of the stagnant boundary to the
//!    plate, an internal angle of repose): `atan` of the slope of the least-squares
//!    line `h(r)` through the boundary points of the columns with a crossing, the wall
//!    column left out when three or more points remain (its layering against the wall
//!    distorts it). Also the secant angle `atan(h_wall / (R - r_in))` from the inner
//!    radius to the boundary height at the wall.
//!
//! # Mixed region
//! A bin is mixed when it is dense, at least 20% of its solid volume still carries
//! an initial-height band, and the within-bin band standard deviation exceeds 0.5
//! band. Two *adjacent* bands meeting in a bin give at most 0.5 (a 50/50 two-point
//! distribution one band apart), so above 0.5 particles from non-adjacent bands share
//! the bin: layers have interpenetrated by more than a band height (bed height / 10).
//! The mixed region near the side wall is the 4-connected set of mixed bins that
//! touches the wall column; reported with its area, volume, height range at the wall
//! and mean width from the wall (over the rows where the wall bin is mixed), beside
//! the totals over the whole hopper.

use super::fields::{Fields, Grid};
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ZoneSettings {
    /// Stagnant when `|<v>|` is below this fraction of the orifice speed.
    pub stagnant_fraction: f64,
    /// Bins below this solid fraction are outside the bed.
    pub dense_fraction: f64,
    /// Mixed when the within-bin band standard deviation exceeds this (bands).
    pub mixed_band_std: f64,
    /// ... and at least this share of the bin's solid volume is labelled.
    pub mixed_min_labelled: f64,
}

impl Default for ZoneSettings {
    fn default() -> Self {
        Self {
            stagnant_fraction: 0.01,
            dense_fraction: 0.3,
            mixed_band_std: 0.5,
            mixed_min_labelled: 0.2,
        }
    }
}

/// Zones and their scalars.
#[derive(Clone, Debug, PartialEq)]
pub struct Zones {
    pub settings: ZoneSettings,
    /// Mean-flow speed over the orifice (m/s); NaN without flow.
    pub orifice_speed: f64,
    pub threshold_speed: f64,
    pub stagnant: Vec<bool>,
    pub mixed: Vec<bool>,
    pub mixed_near_wall: Vec<bool>,
    /// Stagnant boundary `(r, h)` per column with a crossing (m).
    pub boundary: Vec<(f64, f64)>,
    /// Columns stagnant up to the top of the dense bed (their `r`).
    pub boundary_at_surface: Vec<f64>,
    pub inner_radius: Option<f64>,
    pub wall_height: Option<f64>,
    pub angle_deg: Option<f64>,
    pub angle_fit_points: usize,
    pub angle_secant_deg: Option<f64>,
    pub stagnant_area: f64,
    pub stagnant_volume: f64,
    pub bed_volume: f64,
    pub mixed_area: f64,
    pub mixed_volume: f64,
    pub mixed_wall_area: f64,
    pub mixed_wall_volume: f64,
    pub mixed_wall_heights: Option<(f64, f64)>,
    pub mixed_wall_mean_width: Option<f64>,
}

fn flood(grid: &Grid, candidate: &[bool], seeds: &[usize]) -> Vec<bool> {
    let mut set = vec![false; grid.len()];
    let mut stack: Vec<usize> = seeds.iter().copied().filter(|&k| candidate[k]).collect();
    while let Some(k) = stack.pop() {
        if set[k] {
            continue;
        }
        set[k] = true;
        let (ir, iz) = (k % grid.n_r, k / grid.n_r);
        let mut push = |ir: usize, iz: usize| {
            let j = grid.index(ir, iz);
            if candidate[j] && !set[j] {
                stack.push(j);
            }
        };
        if ir > 0 {
            push(ir - 1, iz);
        }
        if ir + 1 < grid.n_r {
            push(ir + 1, iz);
        }
        if iz > 0 {
            push(ir, iz - 1);
        }
        if iz + 1 < grid.n_z {
            push(ir, iz + 1);
        }
    }
    set
}

/// The seed bins of the stagnant zone (module docs, step 3): the bottom corner bin,
/// its neighbours along the wall and along the base, and every bin whose centre lies
/// within `d_v` of the corner `(r = R, z = 0)`.
pub fn corner_seeds(grid: &Grid, d_v: f64) -> Vec<usize> {
    let (wall, radius) = (grid.n_r - 1, grid.radius());
    let mut seeds = vec![grid.index(wall, 0)];
    if grid.n_z > 1 {
        seeds.push(grid.index(wall, 1));
    }
    if grid.n_r > 1 {
        seeds.push(grid.index(wall - 1, 0));
    }
    for iz in 0..grid.n_z {
        if grid.z_center(iz) > d_v {
            break;
        }
        for ir in (0..grid.n_r).rev() {
            let (x, z) = (radius - grid.r_center(ir), grid.z_center(iz));
            if x > d_v {
                break;
            }
            let k = grid.index(ir, iz);
            if x.hypot(z) <= d_v && !seeds.contains(&k) {
                seeds.push(k);
            }
        }
    }
    seeds
}

/// Position between two bin centres `x1 < x2` where `ln v` crosses `ln threshold`.
fn log_crossing(x1: f64, v1: f64, x2: f64, v2: f64, threshold: f64) -> f64 {
    let tiny = 1e-300;
    let (a, b, t) = (v1.max(tiny).ln(), v2.max(tiny).ln(), threshold.ln());
    if (b - a).abs() < 1e-12 {
        return 0.5 * (x1 + x2);
    }
    x1 + ((t - a) / (b - a)).clamp(0.0, 1.0) * (x2 - x1)
}

/// Module docs, step 1: the solid-mass-weighted mean flow speed over the orifice
/// (`r < orifice_radius`) in the bins within `d_v` of the plate (at least the bottom
/// row); NaN when no bin there holds solid.
fn orifice_speed(f: &Fields, orifice_radius: f64, d_v: f64) -> f64 {
    let g = f.grid;
    let mass = |ir: usize, iz: usize| {
        let phi = f.solid_fraction[g.index(ir, iz)];
        if phi.is_finite() {
            phi * g.bin_volume(ir)
        } else {
            0.0
        }
    };
    let (mut s, mut w) = (0.0, 0.0);
    for iz in 0..g.n_z {
        if g.z_center(iz) > d_v.max(0.5 * g.dz) {
            break;
        }
        for ir in 0..g.n_r {
            let k = g.index(ir, iz);
            if g.r_center(ir) < orifice_radius && f.flow_speed[k].is_finite() {
                s += mass(ir, iz) * f.flow_speed[k];
                w += mass(ir, iz);
            }
        }
    }
    if w > 0.0 {
        s / w
    } else {
        f64::NAN
    }
}

/// Module docs, step 4: the boundary point `(r, h)` of every column standing on the
/// plate (or on a loosened seed bin) whose stagnant bins end below dense bed, and the
/// radii of the columns stagnant up to the top of the dense bed.
fn column_boundaries(
    f: &Fields,
    dense: &[bool],
    stagnant: &[bool],
    seeds: &[usize],
    threshold: f64,
) -> (Vec<(f64, f64)>, Vec<f64>) {
    let g = f.grid;
    let mut boundary = Vec::new();
    let mut at_surface = Vec::new();
    for ir in 0..g.n_r {
        // A column stands on the plate, or on the loosened corner: seed bins below the
        // dense cut at its foot are skipped (step 4).
        let mut bottom = 0;
        while bottom + 1 < g.n_z
            && !dense[g.index(ir, bottom)]
            && seeds.contains(&g.index(ir, bottom))
        {
            bottom += 1;
        }
        if !stagnant[g.index(ir, bottom)] {
            continue;
        }
        let mut top = bottom;
        while top + 1 < g.n_z && stagnant[g.index(ir, top + 1)] {
            top += 1;
        }
        let above = top + 1;
        if above < g.n_z && dense[g.index(ir, above)] {
            let (k1, k2) = (g.index(ir, top), g.index(ir, above));
            let h = log_crossing(
                g.z_center(top),
                f.flow_speed[k1],
                g.z_center(above),
                f.flow_speed[k2],
                threshold,
            );
            boundary.push((g.r_center(ir), h));
        } else {
            at_surface.push(g.r_center(ir));
        }
    }
    (boundary, at_surface)
}

/// Computes the zones of `f` (the orifice radius and `d_v` in m; `surface` the
/// settled free-surface height, for the bed volume).
pub fn flow_zones(
    f: &Fields,
    settings: &ZoneSettings,
    orifice_radius: f64,
    d_v: f64,
    surface: f64,
) -> Zones {
    let g = f.grid;
    let n = g.len();
    let dense: Vec<bool> = (0..n)
        .map(|k| f.solid_fraction[k].is_finite() && f.solid_fraction[k] >= settings.dense_fraction)
        .collect();
    let orifice_speed = orifice_speed(f, orifice_radius, d_v);
    let threshold = settings.stagnant_fraction * orifice_speed;
    let candidate: Vec<bool> = (0..n)
        .map(|k| dense[k] && f.flow_speed[k].is_finite() && f.flow_speed[k] < threshold)
        .collect();
    let seeds = corner_seeds(&g, d_v);
    let stagnant = if orifice_speed > 0.0 {
        flood(&g, &candidate, &seeds)
    } else {
        vec![false; n]
    };
    let area_of = |set: &[bool]| (0..n).filter(|&k| set[k]).count() as f64 * g.dr * g.dz;
    // `fold(0.0, ..)`: an empty f64 `sum()` is -0.0.
    let volume_of = |set: &[bool]| -> f64 {
        (0..n)
            .filter(|&k| set[k])
            .fold(0.0, |v, k| v + g.bin_volume(k % g.n_r))
    };

    let (boundary, at_surface) = column_boundaries(f, &dense, &stagnant, &seeds, threshold);
    // Inner radius along the bottom row.
    let inner_radius = (0..g.n_r).find(|&ir| stagnant[g.index(ir, 0)]).map(|i0| {
        if i0 == 0 {
            0.0
        } else {
            let (k1, k2) = (g.index(i0 - 1, 0), g.index(i0, 0));
            // Speed falls outwards: cross from the flowing bin to the stagnant one.
            log_crossing(
                g.r_center(i0 - 1),
                f.flow_speed[k1],
                g.r_center(i0),
                f.flow_speed[k2],
                threshold,
            )
        }
    });
    let wall_column = g.r_center(g.n_r - 1);
    let wall_height = boundary.iter().find(|p| p.0 == wall_column).map(|p| p.1);
    let mut fit_points: Vec<(f64, f64)> = boundary.clone();
    if fit_points.len() >= 4 {
        fit_points.retain(|p| p.0 != wall_column);
    }
    let angle_deg = (fit_points.len() >= 2)
        .then(|| {
            let m = fit_points.len() as f64;
            let mx = fit_points.iter().map(|p| p.0).sum::<f64>() / m;
            let my = fit_points.iter().map(|p| p.1).sum::<f64>() / m;
            let sxx: f64 = fit_points.iter().map(|p| (p.0 - mx).powi(2)).sum();
            let sxy: f64 = fit_points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
            (sxx > 0.0).then(|| (sxy / sxx).atan().to_degrees())
        })
        .flatten();
    let radius = g.radius();
    let angle_secant_deg = match (inner_radius, wall_height) {
        (Some(r0), Some(h)) if radius - r0 > 0.0 => Some((h / (radius - r0)).atan().to_degrees()),
        _ => None,
    };

    // Mixed region.
    let mixed: Vec<bool> = (0..n)
        .map(|k| {
            dense[k]
                && f.labelled_fraction[k] >= settings.mixed_min_labelled
                && f.band_std[k].is_finite()
                && f.band_std[k] > settings.mixed_band_std
        })
        .collect();
    let wall_seeds: Vec<usize> = (0..g.n_z).map(|iz| g.index(g.n_r - 1, iz)).collect();
    let near_wall = flood(&g, &mixed, &wall_seeds);
    let wall_rows: Vec<usize> = (0..g.n_z)
        .filter(|&iz| near_wall[g.index(g.n_r - 1, iz)])
        .collect();
    let mixed_wall_heights = match (wall_rows.first(), wall_rows.last()) {
        (Some(&a), Some(&b)) => Some((a as f64 * g.dz, (b + 1) as f64 * g.dz)),
        _ => None,
    };
    let mixed_wall_mean_width = (!wall_rows.is_empty()).then(|| {
        let total: usize = wall_rows
            .iter()
            .map(|&iz| {
                (0..g.n_r)
                    .rev()
                    .take_while(|&ir| near_wall[g.index(ir, iz)])
                    .count()
            })
            .sum();
        total as f64 * g.dr / wall_rows.len() as f64
    });
    Zones {
        settings: *settings,
        orifice_speed,
        threshold_speed: threshold,
        stagnant_area: area_of(&stagnant),
        stagnant_volume: volume_of(&stagnant),
        bed_volume: std::f64::consts::PI * radius * radius * surface,
        mixed_area: area_of(&mixed),
        mixed_volume: volume_of(&mixed),
        mixed_wall_area: area_of(&near_wall),
        mixed_wall_volume: volume_of(&near_wall),
        stagnant,
        mixed,
        mixed_near_wall: near_wall,
        boundary,
        boundary_at_surface: at_surface,
        inner_radius,
        wall_height,
        angle_deg,
        angle_fit_points: fit_points.len(),
        angle_secant_deg,
        mixed_wall_heights,
        mixed_wall_mean_width,
    }
}

fn num(x: f64) -> Value {
    if x.is_finite() {
        json!(x)
    } else {
        Value::Null
    }
}

impl Zones {
    pub fn stagnant_json(&self) -> Value {
        json!({
            "criterion": format!(
                "dense bins (solid fraction >= {}) with |<v>| < {} x the orifice speed, connected to the bottom corner \
                 (grown from every such bin among the corner bin, its neighbours along the wall and the base, \
                 and the bins within one d_v of the corner)",
                self.settings.dense_fraction, self.settings.stagnant_fraction
            ),
            "orifice_speed": num(self.orifice_speed),
            "threshold_speed": num(self.threshold_speed),
            "area": self.stagnant_area,
            "volume": self.stagnant_volume,
            "volume_fraction_of_bed": num(self.stagnant_volume / self.bed_volume),
            "inner_radius": self.inner_radius,
            "wall_height": self.wall_height,
            "angle_deg": self.angle_deg,
            "angle_fit_points": self.angle_fit_points,
            "angle_secant_deg": self.angle_secant_deg,
            "boundary": self.boundary.iter().map(|p| [p.0, p.1]).collect::<Vec<_>>(),
            "columns_stagnant_to_surface": self.boundary_at_surface,
            "units": "m, m^2 (r-z half plane), m^3, m/s, degrees from the plate",
        })
    }

    pub fn mixed_json(&self) -> Value {
        json!({
            "criterion": format!(
                "dense bins with >= {} of their solid volume labelled and within-bin initial-band std > {} band \
                 (10 bands over the settled bed height; two adjacent bands give at most 0.5)",
                self.settings.mixed_min_labelled, self.settings.mixed_band_std
            ),
            "area": self.mixed_area,
            "volume": self.mixed_volume,
            "near_wall_area": self.mixed_wall_area,
            "near_wall_volume": self.mixed_wall_volume,
            "near_wall_height_range": self.mixed_wall_heights.map(|h| [h.0, h.1]),
            "near_wall_mean_width": self.mixed_wall_mean_width,
            "units": "m, m^2 (r-z half plane), m^3",
        })
    }
}
