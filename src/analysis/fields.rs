//! Time-averaged axisymmetric (r, z) fields of the discharge (docs/PHYSICS.md §5 "Flow
//! pattern"): solid fraction, velocity, speed, granular temperature,
//! coordination number, orientation order and initial-height band statistics, and
//! from them the flow zones ([`super::zones`]).
//!
//! # Grid
//! Annular bins `r in [i dr, (i+1) dr)`, `z in [j dz, (j+1) dz)` over the hopper,
//! `dr = R / round(R / bin)` (so the rings tile the cylinder exactly), `dz = dr`,
//! `bin` = half the volume-equivalent diameter by default, up to `z_top` = settled
//! free surface + 3 d_v (room for the recycled particles landing on the bed), fixed
//! when the bed has settled.
//!
//! # Coarse-graining (why mass is conserved)
//! Each particle is represented by a fixed set of `n = 180` body-frame points:
//! mirrored Halton points of the unit ball ([`unit_ball_points`]), scaled by the
//! semi-axes (an affine map keeps the points uniform in the ellipsoid) and rotated to
//! the particle's orientation. Each point carries `V_p / n` of the particle's volume (and `m_p / n`
//! of its mass) into the bin it falls in. A particle counts when its *centre* lies in
//! `0 <= z < z_top`; its points outside the grid (overlapping the wall or the plate
//! by a few microns, or poking above `z_top`) are clamped into the edge bins. So the
//! sum of `phi_b V_b` over the bins is exactly the volume of the particles counted,
//! to round-off, at every sample and therefore in the time average: that is the
//! mass-conservation property `tests/analysis_fields.rs` checks (relative 1e-12,
//! the round-off of summing ~1e5 terms). The spatial accuracy of the distribution is
//! checked separately (a cubic lattice gives `pi/6` in interior bins).
//!
//! # Fields (all mass-weighted over the points of each bin and over time)
//! - `solid_fraction`: time mean of the solid volume in the bin over its volume.
//! - `velocity_r`, `velocity_z`, `velocity_theta` (m/s): mean velocity components,
//!   radial and azimuthal taken at each *point's* position (the translational
//!   velocity of the particle's centre; rotation carries no net momentum).
//! - `speed` (m/s): the mean of `|v|` (fluctuations included); `flow_speed` (m/s):
//!   `|<v>|` in the (r, z) plane, the magnitude of the mean flow.
//! - `granular_temperature` (m^2/s^2): `<|v|^2> - |<v>|^2`.
//! - `coordination`: mean number of particle–particle contacts (from `pair_loads`) of
//!   the particles in the bin, point-weighted; wall contacts are *not* included (so
//!   the bulk value is comparable across bins), they are the separate
//!   `wall_coordination` (from `wall_loads`, cylinder and plate).
//! - Orientation (non-spherical particles; the symmetry axis is body z,
//!   `a = orientation * Z`, the spheroid's polar axis): second moments of `a` in the
//!   local (r, theta, z) frame are accumulated, and at the end
//!   `p2_flow = (3 <cos^2 theta> - 1) / 2` with theta the angle between `a` and the
//!   *time-averaged* local flow direction `n = (u_r, u_z) / |u|`, exactly, since
//!   `<cos^2 theta> = n^T <a a^T> n` is linear in the moments (1: axes along the
//!   streamlines, 0: isotropic, -1/2: across them); `p2_vertical` uses `n = z`
//!   (meaningful in the stagnant zone, where there is no flow direction).
//! - Bands: the settled bed is cut into 10 initial-height bands (as the VTU
//!   `height_band`, `run::HEIGHT_BANDS`); a particle that is recycled (seen below
//!   the plate and then above it, or jumping up by more than `max(3 d_v, 0.3 H)`
//!   between two observations) loses its band. Per bin: `band_mean`, `band_std`
//!   (square root of the time mean of the *instantaneous* within-bin variance of the
//!   band index, so bands merely passing through a bin do not count as mixing) and
//!   `labelled_fraction` (share of the solid volume that still carries a band).
//!
//! # Time window
//! Samples are taken from `discharge.measure_from` to the end of the discharge, one
//! per `sample_every` (0.02 s) of discharge time; in `empty` mode sampling
//! stops when the free surface falls below `max(D, 2 D0)`, as the rate window does.
//! `solid_fraction_settled` is the settled bed before the orifice opens.

use super::bed::surface_height;
use super::zones::{flow_zones, ZoneSettings, Zones};
use super::{finite_or_null, in_measuring_window, Observation, Observer, Stage};
use crate::engine::Snapshot;
use crate::error::{Error, Result};
use crate::scene::{Scene, PACKING_ESTIMATE};
use crate::shape::Ellipsoid;
use glam::{DMat3, DVec3};
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};
use std::f64::consts::PI;
use std::path::Path;

/// Number of initial-height bands (the same as the VTU `height_band`).
pub const BANDS: i32 = crate::run::HEIGHT_BANDS;

/// The (r, z) grid.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Grid {
    pub n_r: usize,
    pub n_z: usize,
    pub dr: f64,
    pub dz: f64,
}

impl Grid {
    /// Rings of about `bin` tiling radius `radius`, square bins, up to at least `top`.
    pub fn new(radius: f64, bin: f64, top: f64) -> Self {
        let n_r = ((radius / bin).round() as usize).max(1);
        let dr = radius / n_r as f64;
        let n_z = ((top / dr).ceil() as usize).max(1);
        Self {
            n_r,
            n_z,
            dr,
            dz: dr,
        }
    }
    pub fn len(&self) -> usize {
        self.n_r * self.n_z
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    pub fn index(&self, ir: usize, iz: usize) -> usize {
        iz * self.n_r + ir
    }
    pub fn radius(&self) -> f64 {
        self.n_r as f64 * self.dr
    }
    pub fn top(&self) -> f64 {
        self.n_z as f64 * self.dz
    }
    pub fn r_center(&self, ir: usize) -> f64 {
        (ir as f64 + 0.5) * self.dr
    }
    pub fn z_center(&self, iz: usize) -> f64 {
        (iz as f64 + 0.5) * self.dz
    }
    /// Volume of ring `ir`, one row high (m^3): `pi dr^2 (2 ir + 1) dz`.
    pub fn bin_volume(&self, ir: usize) -> f64 {
        PI * self.dr * self.dr * (2 * ir + 1) as f64 * self.dz
    }
    /// Bin of a point, clamped into the grid.
    pub fn clamped(&self, r: f64, z: f64) -> usize {
        let ir = ((r / self.dr).floor().max(0.0) as usize).min(self.n_r - 1);
        let iz = ((z / self.dz).floor().max(0.0) as usize).min(self.n_z - 1);
        self.index(ir, iz)
    }
}

/// Number of body-frame sample points per particle.
pub const POINTS_PER_PARTICLE: usize = 180;

/// Radical inverse of `i` in `base` (van der Corput), for the Halton sequence.
fn radical_inverse(mut i: u64, base: u64) -> f64 {
    let (mut f, mut r) = (1.0, 0.0);
    while i > 0 {
        f /= base as f64;
        r += f * (i % base) as f64;
        i /= base;
    }
    r
}

/// Body-frame sample points of the unit ball: Halton points (bases 2, 3, 5) of the
/// cube `[-1, 1]^3` that fall inside the ball, each with its mirror image `-p`.
/// Low-discrepancy, so a bin edge cuts the set in proportion to the volume it cuts
/// (a lattice puts whole planes of points on one side of an edge that passes
/// through the particle's centre, as it does for every particle resting on the
/// plate when the bin height is a radius); mirrored, so the centroid is exactly the
/// centre and a plane through the centre splits the set in half.
pub fn unit_ball_points() -> Vec<DVec3> {
    let mut pts = Vec::with_capacity(POINTS_PER_PARTICLE);
    let mut i = 1;
    while pts.len() < POINTS_PER_PARTICLE {
        let p = DVec3::new(
            radical_inverse(i, 2),
            radical_inverse(i, 3),
            radical_inverse(i, 5),
        ) * 2.0
            - DVec3::ONE;
        i += 1;
        if p.length_squared() < 1.0 {
            pts.push(p);
            pts.push(-p);
        }
    }
    pts
}

/// Time sums per bin (volumes in m^3, volume-weighted velocities in m^4/s, ...).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Accumulator {
    pub samples: u64,
    pub volume: Vec<f64>,
    pub vr: Vec<f64>,
    pub vz: Vec<f64>,
    pub vt: Vec<f64>,
    pub speed: Vec<f64>,
    pub speed2: Vec<f64>,
    pub coordination: Vec<f64>,
    /// Volume of points whose particle had coordination data.
    pub coordination_volume: Vec<f64>,
    pub wall_coordination: Vec<f64>,
    pub arr: Vec<f64>,
    pub azz: Vec<f64>,
    pub arz: Vec<f64>,
    /// Labelled volume, labelled volume x band, labelled volume x instantaneous variance.
    pub band_volume: Vec<f64>,
    pub band_sum: Vec<f64>,
    pub band_var: Vec<f64>,
    /// Volume of the particles counted, summed over samples (m^3).
    pub particle_volume: f64,
    pub first_time: Option<f64>,
    pub last_time: Option<f64>,
}

impl Accumulator {
    pub fn new(bins: usize) -> Self {
        let z = vec![0.0; bins];
        Self {
            samples: 0,
            volume: z.clone(),
            vr: z.clone(),
            vz: z.clone(),
            vt: z.clone(),
            speed: z.clone(),
            speed2: z.clone(),
            coordination: z.clone(),
            coordination_volume: z.clone(),
            wall_coordination: z.clone(),
            arr: z.clone(),
            azz: z.clone(),
            arz: z.clone(),
            band_volume: z.clone(),
            band_sum: z.clone(),
            band_var: z,
            particle_volume: 0.0,
            first_time: None,
            last_time: None,
        }
    }
}

/// Per-particle extras of one sample.
pub struct SampleExtras<'a> {
    /// Particle–particle contacts per particle, if read back.
    pub contacts: Option<&'a [u32]>,
    pub wall_contacts: Option<&'a [u32]>,
    /// Band per particle (-1: none), if tracked.
    pub bands: Option<&'a [i32]>,
    pub orientation: bool,
}

/// Adds one snapshot to `acc`.
pub fn accumulate(
    acc: &mut Accumulator,
    grid: &Grid,
    shape: &Ellipsoid,
    points: &[DVec3],
    snapshot: &Snapshot,
    extras: &SampleExtras,
    time: f64,
) {
    let n_pts = points.len() as f64;
    let w = shape.volume() / n_pts;
    let body: Vec<DVec3> = points.iter().map(|p| *p * shape.semi_axes).collect();
    // Instantaneous band sums for the within-bin variance of this sample.
    let mut bw = vec![0.0; grid.len()];
    let mut bs = vec![0.0; grid.len()];
    let mut bq = vec![0.0; grid.len()];
    let top = grid.top();
    for i in 0..snapshot.position.len() {
        if !snapshot.active[i] {
            continue;
        }
        let c = snapshot.position[i];
        if !(c.z >= 0.0 && c.z < top) {
            continue;
        }
        acc.particle_volume += shape.volume();
        let v = snapshot.velocity[i];
        let speed = v.length();
        let rot = DMat3::from_quat(snapshot.orientation[i]);
        let axis = rot * DVec3::Z;
        let coordination = extras.contacts.map(|c| c[i] as f64);
        let wall = extras.wall_contacts.map(|c| c[i] as f64).unwrap_or(0.0);
        let band = extras.bands.map(|b| b[i]).filter(|&b| b >= 0);
        for b in &body {
            let p = rot * *b + c;
            let r = (p.x * p.x + p.y * p.y).sqrt();
            let (er, et) = if r > 1e-12 {
                let er = DVec3::new(p.x / r, p.y / r, 0.0);
                (er, DVec3::new(-er.y, er.x, 0.0))
            } else {
                (DVec3::X, DVec3::Y)
            };
            let k = grid.clamped(r, p.z);
            acc.volume[k] += w;
            acc.vr[k] += w * v.dot(er);
            acc.vz[k] += w * v.z;
            acc.vt[k] += w * v.dot(et);
            acc.speed[k] += w * speed;
            acc.speed2[k] += w * speed * speed;
            if let Some(z) = coordination {
                acc.coordination[k] += w * z;
                acc.coordination_volume[k] += w;
            }
            acc.wall_coordination[k] += w * wall;
            if extras.orientation {
                let (a_r, a_z) = (axis.dot(er), axis.z);
                acc.arr[k] += w * a_r * a_r;
                acc.azz[k] += w * a_z * a_z;
                acc.arz[k] += w * a_r * a_z;
            }
            if let Some(b) = band {
                let b = b as f64;
                bw[k] += w;
                bs[k] += w * b;
                bq[k] += w * b * b;
            }
        }
    }
    for k in 0..grid.len() {
        if bw[k] > 0.0 {
            let mean = bs[k] / bw[k];
            let var = (bq[k] / bw[k] - mean * mean).max(0.0);
            acc.band_volume[k] += bw[k];
            acc.band_sum[k] += bs[k];
            acc.band_var[k] += bw[k] * var;
        }
    }
    acc.samples += 1;
    acc.first_time.get_or_insert(time);
    acc.last_time = Some(time);
}

/// Time-averaged fields, one value per bin (`NaN` where undefined: no mass, no
/// orientation for spheres, no labelled particles).
#[derive(Clone, Debug, PartialEq)]
pub struct Fields {
    pub grid: Grid,
    pub samples: u64,
    pub solid_fraction: Vec<f64>,
    pub solid_fraction_settled: Vec<f64>,
    pub velocity_r: Vec<f64>,
    pub velocity_z: Vec<f64>,
    pub velocity_theta: Vec<f64>,
    pub speed: Vec<f64>,
    pub flow_speed: Vec<f64>,
    pub granular_temperature: Vec<f64>,
    pub coordination: Vec<f64>,
    pub wall_coordination: Vec<f64>,
    pub p2_flow: Vec<f64>,
    pub p2_vertical: Vec<f64>,
    pub band_mean: Vec<f64>,
    pub band_std: Vec<f64>,
    pub labelled_fraction: Vec<f64>,
    /// Mean volume of the particles counted per sample (m^3).
    pub particle_volume: f64,
}

impl Fields {
    pub fn from_accumulator(grid: Grid, acc: &Accumulator, settled: Option<&Accumulator>) -> Self {
        let n = grid.len();
        let samples = acc.samples.max(1) as f64;
        let nan = f64::NAN;
        let ratio = |a: f64, b: f64| if b > 0.0 { a / b } else { nan };
        let mut f = Fields {
            grid,
            samples: acc.samples,
            solid_fraction: vec![nan; n],
            solid_fraction_settled: vec![nan; n],
            velocity_r: vec![nan; n],
            velocity_z: vec![nan; n],
            velocity_theta: vec![nan; n],
            speed: vec![nan; n],
            flow_speed: vec![nan; n],
            granular_temperature: vec![nan; n],
            coordination: vec![nan; n],
            wall_coordination: vec![nan; n],
            p2_flow: vec![nan; n],
            p2_vertical: vec![nan; n],
            band_mean: vec![nan; n],
            band_std: vec![nan; n],
            labelled_fraction: vec![nan; n],
            particle_volume: acc.particle_volume / samples,
        };
        let has_orientation = acc.azz.iter().any(|&x| x > 0.0);
        for iz in 0..grid.n_z {
            for ir in 0..grid.n_r {
                let k = grid.index(ir, iz);
                let vb = grid.bin_volume(ir);
                if acc.samples > 0 {
                    f.solid_fraction[k] = acc.volume[k] / (samples * vb);
                }
                if let Some(s) = settled.filter(|s| s.samples > 0) {
                    f.solid_fraction_settled[k] = s.volume[k] / (s.samples as f64 * vb);
                }
                let v = acc.volume[k];
                if !(v > 0.0) {
                    continue;
                }
                let (ur, uz) = (acc.vr[k] / v, acc.vz[k] / v);
                f.velocity_r[k] = ur;
                f.velocity_z[k] = uz;
                f.velocity_theta[k] = acc.vt[k] / v;
                f.speed[k] = acc.speed[k] / v;
                let flow = (ur * ur + uz * uz).sqrt();
                f.flow_speed[k] = flow;
                let mean2 = ur * ur + uz * uz + f.velocity_theta[k].powi(2);
                f.granular_temperature[k] = (acc.speed2[k] / v - mean2).max(0.0);
                f.coordination[k] = ratio(acc.coordination[k], acc.coordination_volume[k]);
                f.wall_coordination[k] = acc.wall_coordination[k] / v;
                if has_orientation {
                    let (arr, azz, arz) = (acc.arr[k] / v, acc.azz[k] / v, acc.arz[k] / v);
                    f.p2_vertical[k] = 1.5 * azz - 0.5;
                    if flow > 0.0 {
                        let (nr, nz) = (ur / flow, uz / flow);
                        let cos2 = nr * nr * arr + 2.0 * nr * nz * arz + nz * nz * azz;
                        f.p2_flow[k] = 1.5 * cos2 - 0.5;
                    }
                }
                if acc.band_volume[k] > 0.0 {
                    let bv = acc.band_volume[k];
                    f.band_mean[k] = acc.band_sum[k] / bv;
                    f.band_std[k] = (acc.band_var[k] / bv).max(0.0).sqrt();
                }
                f.labelled_fraction[k] = acc.band_volume[k] / v;
            }
        }
        f
    }

    /// `sum_b phi_b V_b` (m^3): the solid volume the field holds.
    pub fn integrated_volume(&self) -> f64 {
        let g = &self.grid;
        (0..g.n_z)
            .flat_map(|iz| (0..g.n_r).map(move |ir| (ir, iz)))
            .map(|(ir, iz)| {
                let phi = self.solid_fraction[g.index(ir, iz)];
                if phi.is_finite() {
                    phi * g.bin_volume(ir)
                } else {
                    0.0
                }
            })
            .sum()
    }
}

/// Parameters of the field observer.
#[derive(Clone, Debug, PartialEq)]
pub struct FieldParams {
    pub hopper_radius: f64,
    pub orifice_radius: f64,
    pub shape: Ellipsoid,
    /// Start of the averaging window after the orifice opens (s).
    pub measure_from: f64,
    /// Least discharge time between two samples (s).
    pub sample_every: f64,
    /// Empty mode: stop sampling when the free surface falls below this (m).
    pub empty_floor: Option<f64>,
    /// Nominal bin size (m).
    pub bin_size: f64,
    pub zones: ZoneSettings,
}

impl FieldParams {
    pub fn from_scene(scene: &Scene) -> Self {
        let d_v = scene.shape.equivalent_diameter();
        Self {
            hopper_radius: scene.hopper_radius,
            orifice_radius: scene.orifice_radius,
            shape: scene.shape,
            measure_from: scene.config.measure_from,
            // The flow decorrelates over about d_v / v (~0.02 s at hopper speeds), and
            // a sample costs ~6 us per particle (180 points each): one per 0.02 s.
            sample_every: 0.02,
            empty_floor: super::empty_mode_floor(scene),
            bin_size: 0.5 * d_v,
            zones: ZoneSettings::default(),
        }
    }
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
struct FieldState {
    grid: Option<Grid>,
    surface: f64,
    window: Option<Accumulator>,
    settled: Option<Accumulator>,
    /// Index `round((t - measure_from) / sample_every)` of the last sample: one sample
    /// per index, so a host interval a hair shorter than `sample_every` does not make
    /// every other interval skip.
    last_sample: Option<i64>,
    window_closed: bool,
    band: Vec<i32>,
    previous_z: Vec<Option<f64>>,
}

/// The field and flow-zone observer (`analysis.flow_fields` in `summary.json`;
/// writes `fields.csv`, `velocity_map.svg`, `solid_fraction_map.svg`).
pub struct FlowFields {
    pub params: FieldParams,
    points: Vec<DVec3>,
    state: FieldState,
}

impl FlowFields {
    pub fn new(params: FieldParams) -> Self {
        Self {
            params,
            points: unit_ball_points(),
            state: FieldState::default(),
        }
    }

    pub fn grid(&self) -> Option<Grid> {
        self.state.grid
    }

    /// The time-averaged fields so far (`None` before the bed settled).
    pub fn fields(&self) -> Option<Fields> {
        let grid = self.state.grid?;
        let empty = Accumulator::new(grid.len());
        Some(Fields::from_accumulator(
            grid,
            self.state.window.as_ref().unwrap_or(&empty),
            self.state.settled.as_ref(),
        ))
    }

    pub fn zones(&self) -> Option<Zones> {
        let f = self.fields()?;
        Some(flow_zones(
            &f,
            &self.params.zones,
            self.params.orifice_radius,
            self.params.shape.equivalent_diameter(),
            self.state.surface,
        ))
    }

    fn orientation(&self) -> bool {
        !self.params.shape.is_sphere()
    }

    fn settle(&mut self, o: &Observation) {
        let s = o.snapshot;
        let d_v = self.params.shape.equivalent_diameter();
        let surface = surface_height(
            s,
            &self.params.shape,
            self.params.hopper_radius,
            PACKING_ESTIMATE,
        );
        let grid = Grid::new(
            self.params.hopper_radius,
            self.params.bin_size,
            surface + 3.0 * d_v,
        );
        self.state.surface = surface;
        self.state.band = (0..s.position.len())
            .map(|i| {
                if s.active[i] && surface > 0.0 {
                    ((s.position[i].z / surface * BANDS as f64).floor() as i32).clamp(0, BANDS - 1)
                } else {
                    -1
                }
            })
            .collect();
        self.state.previous_z = (0..s.position.len())
            .map(|i| s.active[i].then_some(s.position[i].z))
            .collect();
        let mut settled = Accumulator::new(grid.len());
        let (contacts, walls) = contact_counts(o);
        let extras = SampleExtras {
            contacts: contacts.as_deref(),
            wall_contacts: walls.as_deref(),
            bands: Some(&self.state.band),
            orientation: self.orientation(),
        };
        accumulate(
            &mut settled,
            &grid,
            &self.params.shape,
            &self.points,
            s,
            &extras,
            0.0,
        );
        self.state.settled = Some(settled);
        self.state.window = Some(Accumulator::new(grid.len()));
        self.state.grid = Some(grid);
    }

    /// Drops the bands of recycled particles (steady mode).
    fn track_recycling(&mut self, s: &Snapshot) {
        let d_v = self.params.shape.equivalent_diameter();
        let jump = (3.0 * d_v).max(0.3 * self.state.surface);
        let n = s.position.len();
        self.state.band.resize(n, -1);
        self.state.previous_z.resize(n, None);
        for i in 0..n {
            if !s.active[i] {
                self.state.previous_z[i] = None;
                self.state.band[i] = -1;
                continue;
            }
            let z = s.position[i].z;
            if let Some(prev) = self.state.previous_z[i] {
                if (prev < 0.0 && z >= 0.0) || z - prev > jump {
                    self.state.band[i] = -1;
                }
            } else {
                self.state.band[i] = -1;
            }
            self.state.previous_z[i] = Some(z);
        }
    }
}

/// Contacts per particle from the read-back loads.
pub fn contact_counts(o: &Observation) -> (Option<Vec<u32>>, Option<Vec<u32>>) {
    let n = o.snapshot.position.len();
    let pairs = o.pair_loads.map(|loads| {
        let mut c = vec![0u32; n];
        for l in loads {
            c[l.i as usize] += 1;
            c[l.j as usize] += 1;
        }
        c
    });
    let walls = o.wall_loads.map(|loads| {
        let mut c = vec![0u32; n];
        for l in loads {
            c[l.particle as usize] += 1;
        }
        c
    });
    (pairs, walls)
}

fn csv_number(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.6e}")
    } else {
        String::new()
    }
}

pub const FIELDS_CSV: &str = "fields.csv";

/// Writes `fields.csv`: one row per bin (units in the module docs).
pub fn write_fields_csv(path: &Path, f: &Fields, zones: &Zones) -> Result<()> {
    let g = &f.grid;
    let mut text = String::from(
        "ir,iz,r,z,r_min,r_max,z_min,z_max,bin_volume,solid_fraction,solid_fraction_settled,velocity_r,velocity_z,\
         velocity_theta,speed,flow_speed,granular_temperature,coordination,wall_coordination,p2_flow,p2_vertical,\
         band_mean,band_std,labelled_fraction,stagnant,mixed\n",
    );
    for iz in 0..g.n_z {
        for ir in 0..g.n_r {
            let k = g.index(ir, iz);
            let cols = [
                ir.to_string(),
                iz.to_string(),
                csv_number(g.r_center(ir)),
                csv_number(g.z_center(iz)),
                csv_number(ir as f64 * g.dr),
                csv_number((ir + 1) as f64 * g.dr),
                csv_number(iz as f64 * g.dz),
                csv_number((iz + 1) as f64 * g.dz),
                csv_number(g.bin_volume(ir)),
                csv_number(f.solid_fraction[k]),
                csv_number(f.solid_fraction_settled[k]),
                csv_number(f.velocity_r[k]),
                csv_number(f.velocity_z[k]),
                csv_number(f.velocity_theta[k]),
                csv_number(f.speed[k]),
                csv_number(f.flow_speed[k]),
                csv_number(f.granular_temperature[k]),
                csv_number(f.coordination[k]),
                csv_number(f.wall_coordination[k]),
                csv_number(f.p2_flow[k]),
                csv_number(f.p2_vertical[k]),
                csv_number(f.band_mean[k]),
                csv_number(f.band_std[k]),
                csv_number(f.labelled_fraction[k]),
                u8::from(zones.stagnant[k]).to_string(),
                u8::from(zones.mixed[k]).to_string(),
            ];
            text.push_str(&cols.join(","));
            text.push('\n');
        }
    }
    std::fs::write(path, text).map_err(|e| Error::io(path, e))
}

/// Volume-weighted mean of `values` over the bins where `mask` holds.
fn weighted_mean(f: &Fields, values: &[f64], mask: impl Fn(usize) -> bool) -> f64 {
    let g = &f.grid;
    let (mut s, mut w) = (0.0, 0.0);
    for iz in 0..g.n_z {
        for ir in 0..g.n_r {
            let k = g.index(ir, iz);
            let m = f.solid_fraction[k] * g.bin_volume(ir);
            if mask(k) && values[k].is_finite() && m > 0.0 {
                s += m * values[k];
                w += m;
            }
        }
    }
    if w > 0.0 {
        s / w
    } else {
        f64::NAN
    }
}

impl Observer for FlowFields {
    fn name(&self) -> &'static str {
        "flow_fields"
    }

    fn needs_wall_loads(&self) -> bool {
        true
    }

    fn needs_pair_loads(&self) -> bool {
        true
    }

    fn save(&self) -> Value {
        serde_json::to_value(&self.state).unwrap_or(Value::Null)
    }

    fn load(&mut self, state: &Value) -> Result<()> {
        self.state = super::restore_state(self.name(), state)?;
        Ok(())
    }

    fn observe(&mut self, o: &Observation) {
        match o.stage {
            Stage::Fill => {}
            Stage::Settled => self.settle(o),
            Stage::Discharge => {
                let Some(grid) = self.state.grid else { return };
                self.track_recycling(o.snapshot);
                let Some(t) = in_measuring_window(
                    o,
                    self.params.measure_from,
                    self.params.empty_floor,
                    &self.params.shape,
                    self.params.hopper_radius,
                    &mut self.state.window_closed,
                ) else {
                    return;
                };
                let index = if self.params.sample_every > 0.0 {
                    ((t - self.params.measure_from) / self.params.sample_every).round() as i64
                } else {
                    self.state.last_sample.map_or(0, |k| k + 1)
                };
                if self.state.last_sample.is_some_and(|last| index <= last) {
                    return;
                }
                self.state.last_sample = Some(index);
                let (contacts, walls) = contact_counts(o);
                let orientation = self.orientation();
                let extras = SampleExtras {
                    contacts: contacts.as_deref(),
                    wall_contacts: walls.as_deref(),
                    bands: Some(&self.state.band),
                    orientation,
                };
                let acc = self
                    .state
                    .window
                    .get_or_insert_with(|| Accumulator::new(grid.len()));
                accumulate(
                    acc,
                    &grid,
                    &self.params.shape,
                    &self.points,
                    o.snapshot,
                    &extras,
                    t,
                );
            }
        }
    }

    fn finish(&mut self, out_dir: &Path) -> Result<Value> {
        let (Some(fields), Some(zones)) = (self.fields(), self.zones()) else {
            return Ok(json!({"samples": 0, "note": "the bed never settled: no fields"}));
        };
        let g = fields.grid;
        write_fields_csv(&out_dir.join(FIELDS_CSV), &fields, &zones)?;
        let mut files = vec![FIELDS_CSV.to_string()];
        if fields.samples > 0 {
            files.extend(crate::plot::field_maps(
                out_dir,
                &fields,
                &zones,
                self.params.orifice_radius,
            )?);
        }
        let bulk = |k: usize| fields.solid_fraction[k] > self.params.zones.dense_fraction;
        let flowing = |k: usize| bulk(k) && !zones.stagnant[k];
        let window = self.state.window.as_ref();
        Ok(json!({
            "grid": {"n_r": g.n_r, "n_z": g.n_z, "dr": g.dr, "dz": g.dz, "z_top": g.top(), "unit": "m"},
            "samples": fields.samples,
            "window": [window.and_then(|w| w.first_time), window.and_then(|w| w.last_time)],
            "sample_every": self.params.sample_every,
            "points_per_particle": self.points.len(),
            "settled_surface_height": self.state.surface,
            "particle_volume_in_grid": finite_or_null(fields.particle_volume),
            "integrated_solid_volume": finite_or_null(fields.integrated_volume()),
            "mean_coordination_dense": finite_or_null(weighted_mean(&fields, &fields.coordination, bulk)),
            "mean_p2_flow_flowing": finite_or_null(weighted_mean(&fields, &fields.p2_flow, flowing)),
            "mean_p2_vertical_stagnant": finite_or_null(weighted_mean(&fields, &fields.p2_vertical, |k| zones.stagnant[k])),
            "coordination_definition": "particle-particle contacts per particle (pair_loads); wall contacts separate",
            "orientation_definition": "P2 = (3 cos^2 - 1)/2 of the body-z axis against the time-averaged local flow direction (p2_flow) and the vertical (p2_vertical)",
            "stagnant_zone": zones.stagnant_json(),
            "mixed_region": zones.mixed_json(),
            "files": files,
        }))
    }
}
