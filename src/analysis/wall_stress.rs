//! Wall stress (docs/PHYSICS.md §5; docs/VALIDATION.md §6): time-averaged normal and shear
//! stress on the side wall against height and on the bottom plate against radius,
//! from the engines' read-back wall contact forces, and Janssen's law fitted to the
//! side-wall profile.
//!
//! # Stresses (Pa), from the force `F` each contact exerts on the wall
//! - Bins one `d_v` wide (rows and rings: every wall contact is a point force, and a
//!   band thinner than a particle holds too few of them to average).
//! - Side wall (wall 0, the cylinder), binned by the contact point's height `z` in
//!   rows of `dz`, divided by the band area `2 pi R dz`: normal `sigma_h = F . e_r`
//!   (outward, compressive positive), shear `tau_w = -F_z` (positive when the wall
//!   carries part of the bed's weight, the Janssen sense), hoop shear `F . e_theta`
//!   (zero on average by symmetry: a check).
//! - Bottom (wall 1, the plate with its orifice rim), binned by the contact point's
//!   radius in rings of `dr`, divided by the ring's plate area `pi (r2^2 - max(r1,
//!   R0)^2)` (rings inside the orifice, or straddling its edge with less than a
//!   quarter of plate, get no value; their forces still count in the plate total):
//!   normal `-F_z`, radial shear `F . e_r`.
//! - Vertical stress from the force balance of the column above height `z` (static
//!   beds only): `sigma_v(z) = (weight of the particles centred above z - wall
//!   shear force above z) / (pi R^2)`. It needs no stress tensor and is exact in
//!   equilibrium up to the cut through the particles at `z`.
//!
//! # Janssen (docs/VALIDATION.md §6)
//! `sigma_v(d) = rho_b g D / (4 mu_w K) (1 - exp(-4 mu_w K d / D))`, `sigma_h = K
//! sigma_v`, `tau_w = mu_w sigma_h`, with `d` the depth below the free surface.
//! Fitted rows: more than one `d_v` below the surface (the rough surface makes depth
//! ill-defined there) and more than one `d_v` above the plate (the corner's layering
//! and the base contact perturb it). On a static (or quasi-statically sliding) bed
//! the fitted profile is the force-balance `sigma_v(d) = rho_b g lambda (1 -
//! exp(-d / lambda))` with the measured column density (one parameter, unweighted
//! least squares, Levenberg–Marquardt): smooth, being a running integral, so its R^2
//! measures the Janssen form rather than the contact noise of single rows; on a
//! flowing bed, where the balance does not hold, it is `sigma_h = A (1 - exp(-d /
//! lambda))` (two parameters). Either way `mu_w K = D / (4 lambda)`, and from the same rows:
//! - `K = sum sigma_h / sum sigma_v` (static beds) and the Janssen wall friction
//!   `mu_w = (mu_w K) / K`;
//! - `mu_w_mobilised = sum tau_w / sum sigma_h`: the wall friction actually
//!   mobilised; by Coulomb's law at each contact it cannot exceed the input
//!   particle–wall friction, and equals it only when every wall contact slides
//!   along z;
//! - `rho_b` is the column's mean bulk density (bed mass over `pi R^2 H`: the slice
//!   weight in Janssen's balance includes the looser wall layers); the sigma_v fit
//!   with a free amplitude `A` checks it (`A / (rho_b g lambda)` = 1 for Janssen);
//! - `sigma_h` and `tau_w` fitted on their own as checks (`tau_w = (rho_b g D /
//!   4)(1 - exp(-d / lambda_t))` needs no K).
//!
//! Wall friction must be mobilised for Janssen to hold: a freshly poured bed is not
//! in the limiting state (docs/VALIDATION.md §6: reverse-Janssen overshoots depend on the
//! pour). [`janssen_test`] fills a bed, then lowers the base plate slowly so the
//! whole bed slides down along the wall, and fits the profile measured during the
//! slide. The observer's fit of the *settled* bed (before the orifice opens) is
//! reported too, as the poured state, with no mobilisation.

use super::bed::{scene_bed_properties, surface_height, BedProperties};
use super::fields::Grid;
use super::fitting::levenberg_marquardt;
use super::{in_measuring_window, Observation, Observer, Stage};
use crate::config::scene::SceneConfig;
use crate::contact::walls::Plate;
use crate::engine::{Snapshot, Wall, WallLoad};
use crate::error::{Error, Result};
use crate::scene::{Scene, CYLINDER_WALL, PACKING_ESTIMATE, PLATE_WALL};
use glam::DVec3;
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};
use std::f64::consts::PI;
use std::path::Path;

/// Force sums over samples (N), per side-wall row and bottom ring.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StressAccumulator {
    pub grid: Option<Grid>,
    pub samples: u64,
    /// Orifice radius while sampling (m; 0: closed plate).
    pub orifice_radius: f64,
    pub side_normal: Vec<f64>,
    pub side_shear: Vec<f64>,
    pub side_hoop: Vec<f64>,
    pub side_contacts: Vec<f64>,
    pub bottom_normal: Vec<f64>,
    pub bottom_shear: Vec<f64>,
    pub bottom_contacts: Vec<f64>,
    /// Sum over samples of the force-balance vertical stress at each row centre (Pa).
    pub vertical: Vec<f64>,
    pub plate_force: f64,
    pub wall_force: f64,
    pub weight: f64,
    pub first_time: Option<f64>,
    pub last_time: Option<f64>,
}

impl StressAccumulator {
    pub fn new(grid: Grid, orifice_radius: f64) -> Self {
        Self {
            grid: Some(grid),
            orifice_radius,
            side_normal: vec![0.0; grid.n_z],
            side_shear: vec![0.0; grid.n_z],
            side_hoop: vec![0.0; grid.n_z],
            side_contacts: vec![0.0; grid.n_z],
            bottom_normal: vec![0.0; grid.n_r],
            bottom_shear: vec![0.0; grid.n_r],
            bottom_contacts: vec![0.0; grid.n_r],
            vertical: vec![0.0; grid.n_z],
            ..Default::default()
        }
    }

    /// Adds one sample: the wall loads and the particles (for the weight above each
    /// height). `particle_weight` = m g (N); `plate_z` the plate height (m).
    pub fn add(
        &mut self,
        snapshot: &Snapshot,
        loads: &[WallLoad],
        particle_weight: f64,
        plate_z: f64,
        time: f64,
    ) {
        let Some(g) = self.grid else { return };
        // Half-row histograms (index 2 iz + 1 starts at the row centre), plus overflow.
        let halves = 2 * g.n_z + 1;
        let half = |z: f64| ((2.0 * z / g.dz).floor().max(0.0) as usize).min(halves - 1);
        let mut weight_hist = vec![0.0; halves];
        let mut shear_hist = vec![0.0; halves];
        let mut weight = 0.0;
        for i in 0..snapshot.position.len() {
            let z = snapshot.position[i].z;
            if snapshot.active[i] && z > plate_z {
                weight += particle_weight;
                weight_hist[half(z)] += particle_weight;
            }
        }
        for l in loads {
            let p = l.point;
            let r = (p.x * p.x + p.y * p.y).sqrt();
            let er = if r > 1e-12 {
                DVec3::new(p.x / r, p.y / r, 0.0)
            } else {
                DVec3::X
            };
            let et = DVec3::new(-er.y, er.x, 0.0);
            if l.wall as usize == CYLINDER_WALL {
                self.wall_force += -l.force.z;
                if p.z >= 0.0 {
                    shear_hist[half(p.z)] += -l.force.z;
                }
                let iz = (p.z / g.dz).floor();
                if iz >= 0.0 && (iz as usize) < g.n_z {
                    let iz = iz as usize;
                    self.side_normal[iz] += l.force.dot(er);
                    self.side_shear[iz] += -l.force.z;
                    self.side_hoop[iz] += l.force.dot(et);
                    self.side_contacts[iz] += 1.0;
                }
            } else if l.wall as usize == PLATE_WALL {
                self.plate_force += -l.force.z;
                let ir = ((r / g.dr).floor() as usize).min(g.n_r - 1);
                self.bottom_normal[ir] += -l.force.z;
                self.bottom_shear[ir] += l.force.dot(er);
                self.bottom_contacts[ir] += 1.0;
            }
        }
        // Column balance above each row centre: suffix sums from half-row 2 iz + 1 up.
        let area = PI * g.radius() * g.radius();
        let (mut w_above, mut s_above) = (0.0, 0.0);
        let mut iz_next = g.n_z;
        for h in (0..halves).rev() {
            w_above += weight_hist[h];
            s_above += shear_hist[h];
            if h % 2 == 1 && (h - 1) / 2 < iz_next {
                let iz = (h - 1) / 2;
                self.vertical[iz] += (w_above - s_above) / area;
                iz_next = iz;
            }
        }
        self.weight += weight;
        self.samples += 1;
        self.first_time.get_or_insert(time);
        self.last_time = Some(time);
    }

    pub fn profile(&self) -> Option<StressProfile> {
        let g = self.grid?;
        if self.samples == 0 {
            return None;
        }
        let n = self.samples as f64;
        let side_area = 2.0 * PI * g.radius() * g.dz;
        let heights: Vec<f64> = (0..g.n_z).map(|iz| g.z_center(iz)).collect();
        let radii: Vec<f64> = (0..g.n_r).map(|ir| g.r_center(ir)).collect();
        let ring_area: Vec<f64> = (0..g.n_r)
            .map(|ir| {
                let (r1, r2) = (ir as f64 * g.dr, (ir + 1) as f64 * g.dr);
                let inner = r1.max(self.orifice_radius);
                let plate = PI * (r2 * r2 - inner * inner);
                // The ring straddling the orifice edge: when less than a quarter of it is
                // plate, the rim's line load over that sliver is no stress value.
                if r2 > inner && plate >= 0.25 * PI * (r2 * r2 - r1 * r1) {
                    plate
                } else {
                    0.0
                }
            })
            .collect();
        let per_area = |sum: &[f64], area: &[f64]| -> Vec<f64> {
            sum.iter()
                .zip(area)
                .map(|(s, a)| if *a > 0.0 { s / (n * a) } else { f64::NAN })
                .collect()
        };
        let side = vec![side_area; g.n_z];
        Some(StressProfile {
            samples: self.samples,
            heights,
            side_normal: per_area(&self.side_normal, &side),
            side_shear: per_area(&self.side_shear, &side),
            side_hoop: per_area(&self.side_hoop, &side),
            side_contacts: self.side_contacts.iter().map(|c| c / n).collect(),
            vertical: self.vertical.iter().map(|v| v / n).collect(),
            radii,
            bottom_area: ring_area.clone(),
            bottom_normal: per_area(&self.bottom_normal, &ring_area),
            bottom_shear: per_area(&self.bottom_shear, &ring_area),
            bottom_contacts: self.bottom_contacts.iter().map(|c| c / n).collect(),
            plate_force: self.plate_force / n,
            wall_force: self.wall_force / n,
            weight: self.weight / n,
            hopper_radius: g.radius(),
        })
    }
}

/// Time-averaged wall stresses (Pa) and forces (N).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StressProfile {
    pub samples: u64,
    /// Row centres (m).
    pub heights: Vec<f64>,
    pub side_normal: Vec<f64>,
    pub side_shear: Vec<f64>,
    pub side_hoop: Vec<f64>,
    pub side_contacts: Vec<f64>,
    /// Force-balance vertical stress at the row centres (static beds).
    pub vertical: Vec<f64>,
    /// Ring centres (m).
    pub radii: Vec<f64>,
    pub bottom_area: Vec<f64>,
    pub bottom_normal: Vec<f64>,
    pub bottom_shear: Vec<f64>,
    pub bottom_contacts: Vec<f64>,
    /// Mean vertical force on the plate, on the side wall, and the bed weight (N).
    pub plate_force: f64,
    pub wall_force: f64,
    pub weight: f64,
    pub hopper_radius: f64,
}

/// Which profile the Janssen law was fitted to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FittedProfile {
    /// The force-balance vertical stress (static beds): smooth, being an integral.
    SigmaV,
    /// The side-wall normal stress (flowing beds, where the balance does not hold).
    SigmaH,
}

/// Janssen's law fitted to a side-wall profile (module docs).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct JanssenFit {
    pub fitted: FittedProfile,
    /// Depth range of the fitted rows (m) and their number.
    pub depth_range: [f64; 2],
    pub points: usize,
    /// Saturation stress of the fitted profile (Pa) and the saturation length
    /// `lambda = D / (4 mu_w K)` (m).
    pub amplitude: f64,
    pub saturation_length: f64,
    pub mu_w_k: f64,
    /// R^2 of the fitted profile.
    pub r_squared: f64,
    /// The sigma_v fit with a free saturation stress `A` (two parameters) instead of
    /// Janssen's `rho_b g lambda`: its `mu_w K` and R^2.
    pub sigma_v_free_mu_w_k: Option<f64>,
    pub sigma_v_free_r_squared: Option<f64>,
    /// The side-wall normal stress fitted on its own, `sigma_h = A_h (1 - exp(-d /
    /// lambda_h))`: `mu_w K = D / (4 lambda_h)` and its R^2 (noisier: each row holds
    /// few wall contacts).
    pub sigma_h_mu_w_k: Option<f64>,
    pub sigma_h_r_squared: Option<f64>,
    pub sigma_h_amplitude: Option<f64>,
    /// The shear profile fitted as `tau_w = (rho_b g D / 4)(1 - exp(-d / lambda_t))`.
    pub shear_mu_w_k: Option<f64>,
    pub shear_r_squared: Option<f64>,
    /// `sum tau_w / sum sigma_h` over the fitted rows.
    pub mu_w_mobilised: f64,
    /// `K = sum sigma_h / sum sigma_v` over the fitted rows (force balance; static
    /// beds), and the Janssen wall friction `mu_w = mu_w K / K`.
    pub k: Option<f64>,
    pub mu_w_janssen: Option<f64>,
    /// `K = mu_w K / mu_w_mobilised`.
    pub k_mobilised: f64,
    /// `A / (rho_b g lambda)` of the free-amplitude sigma_v fit: Janssen predicts 1 (the
    /// saturation stress is the weight of a column one saturation length deep), a
    /// check against the measured column density; for the sigma_h fit it is an
    /// estimate of K.
    pub amplitude_over_rho_g_lambda: f64,
    pub column_density: f64,
    pub surface: f64,
    pub hopper_diameter: f64,
    pub input_wall_friction: f64,
}

impl JanssenFit {
    /// Fitted `sigma_h` at height `z` (Pa): the fitted curve itself, or `K sigma_v`.
    pub fn sigma_h(&self, z: f64) -> f64 {
        let d = (self.surface - z).max(0.0);
        let shape = 1.0 - (-d / self.saturation_length).exp();
        match self.fitted {
            FittedProfile::SigmaH => self.amplitude * shape,
            FittedProfile::SigmaV => self.k.unwrap_or(f64::NAN) * self.amplitude * shape,
        }
    }

    /// Fitted `sigma_v` at height `z` (Pa), for the sigma_v fit.
    pub fn sigma_v(&self, z: f64) -> Option<f64> {
        let d = (self.surface - z).max(0.0);
        (self.fitted == FittedProfile::SigmaV)
            .then(|| self.amplitude * (1.0 - (-d / self.saturation_length).exp()))
    }
}

fn r_squared(y: &[f64], f: &[f64]) -> f64 {
    let n = y.len() as f64;
    let mean = y.iter().sum::<f64>() / n;
    let ss_tot: f64 = y.iter().map(|v| (v - mean).powi(2)).sum();
    let ss_res: f64 = y.iter().zip(f).map(|(a, b)| (a - b).powi(2)).sum();
    1.0 - ss_res / ss_tot
}

/// Least-squares `y = A (1 - exp(-d / lambda))` (unweighted), from `lambda = D`.
fn fit_saturating(depth: &[f64], y: &[f64], diameter: f64) -> Option<(f64, f64, f64)> {
    let scale = y.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    if !(scale > 0.0) {
        return None;
    }
    let fit = levenberg_marquardt(
        &[1.2 * scale, diameter],
        |p| {
            let (a, l) = (p[0], p[1]);
            if !(a > 0.0 && l > 0.0) {
                return None;
            }
            Some(
                depth
                    .iter()
                    .zip(y)
                    .map(|(&d, &y)| {
                        let e = (-d / l).exp();
                        let f = a * (1.0 - e);
                        let (da, dl) = (1.0 - e, -a * e * d / (l * l));
                        ((y - f) / scale, vec![-da / scale, -dl / scale])
                    })
                    .collect(),
            )
        },
        200,
    )?;
    let (a, l) = (fit.params[0], fit.params[1]);
    let pred: Vec<f64> = depth.iter().map(|d| a * (1.0 - (-d / l).exp())).collect();
    Some((a, l, r_squared(y, &pred)))
}

/// Least-squares one-parameter fit `y = model(lambda, d)` (model returns the value
/// and its derivative in lambda), from `lambda = D`; returns `(lambda, R^2)`.
fn fit_length(
    depth: &[f64],
    y: &[f64],
    diameter: f64,
    model: impl Fn(f64, f64) -> (f64, f64),
) -> Option<(f64, f64)> {
    let scale = y.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-300);
    let fit = levenberg_marquardt(
        &[diameter],
        |p| {
            let l = p[0];
            if !(l > 0.0) {
                return None;
            }
            Some(
                depth
                    .iter()
                    .zip(y)
                    .map(|(&d, &y)| {
                        let (f, df) = model(l, d);
                        ((y - f) / scale, vec![-df / scale])
                    })
                    .collect(),
            )
        },
        200,
    )?;
    let l = fit.params[0];
    let pred: Vec<f64> = depth.iter().map(|&d| model(l, d).0).collect();
    Some((l, r_squared(y, &pred)))
}

/// Fits Janssen to `profile` (module docs). `static_bed`: the bed is at rest or
/// sliding quasi-statically, so the force-balance `sigma_v` holds and is the
/// fitted profile; otherwise `sigma_h` is fitted. `None` with fewer than four
/// usable rows or no convergence.
pub fn fit_janssen(
    profile: &StressProfile,
    surface: f64,
    column_density: f64,
    gravity: f64,
    d_v: f64,
    input_wall_friction: f64,
    static_bed: bool,
) -> Option<JanssenFit> {
    let diameter = 2.0 * profile.hopper_radius;
    let rows: Vec<usize> = (0..profile.heights.len())
        .filter(|&i| {
            let z = profile.heights[i];
            let d = surface - z;
            d >= d_v && z >= d_v && profile.side_normal[i].is_finite()
        })
        .collect();
    if rows.len() < 4 {
        return None;
    }
    let depth: Vec<f64> = rows.iter().map(|&i| surface - profile.heights[i]).collect();
    let sh: Vec<f64> = rows.iter().map(|&i| profile.side_normal[i]).collect();
    let sv: Vec<f64> = rows.iter().map(|&i| profile.vertical[i]).collect();
    let tau: Vec<f64> = rows.iter().map(|&i| profile.side_shear[i]).collect();
    let h_fit = fit_saturating(&depth, &sh, diameter);
    let rho_g = column_density * gravity;
    // Janssen's sigma_v with the measured column density: sigma_v = rho_b g lambda
    // (1 - exp(-d / lambda)), one parameter.
    let janssen_v = |l: f64, d: f64| {
        let e = (-d / l).exp();
        (rho_g * l * (1.0 - e), rho_g * (1.0 - e) - rho_g * e * d / l)
    };
    let v_free = if static_bed {
        fit_saturating(&depth, &sv, diameter)
    } else {
        None
    };
    let (fitted, a, lambda, r2) = if static_bed {
        let (l, r2) = fit_length(&depth, &sv, diameter, janssen_v)?;
        (FittedProfile::SigmaV, rho_g * l, l, r2)
    } else {
        let (a, l, r2) = h_fit?;
        (FittedProfile::SigmaH, a, l, r2)
    };
    let mu_w_k = diameter / (4.0 * lambda);
    // Shear alone: tau = (rho_b g D / 4)(1 - exp(-d / lambda)), one parameter.
    let tau_sat = rho_g * diameter / 4.0;
    let shear_fit = fit_length(&depth, &tau, diameter, |l, d| {
        let e = (-d / l).exp();
        (tau_sat * (1.0 - e), -tau_sat * e * d / (l * l))
    });
    let (shear_mu_w_k, shear_r_squared) = match shear_fit {
        Some((l, r2)) => (Some(diameter / (4.0 * l)), Some(r2)),
        None => (None, None),
    };
    let mu_w_mobilised = tau.iter().sum::<f64>() / sh.iter().sum::<f64>();
    let sv_sum: f64 = sv.iter().sum();
    let k = (static_bed && sv_sum > 0.0).then(|| sh.iter().sum::<f64>() / sv_sum);
    let amplitude_over_rho_g_lambda = match (fitted, v_free) {
        (FittedProfile::SigmaV, Some((a, l, _))) => a / (rho_g * l),
        (FittedProfile::SigmaV, None) => f64::NAN,
        (FittedProfile::SigmaH, _) => a / (rho_g * lambda),
    };
    Some(JanssenFit {
        fitted,
        depth_range: [
            depth.iter().cloned().fold(f64::INFINITY, f64::min),
            depth.iter().cloned().fold(0.0, f64::max),
        ],
        points: rows.len(),
        amplitude: a,
        saturation_length: lambda,
        mu_w_k,
        r_squared: r2,
        sigma_v_free_mu_w_k: v_free.map(|f| diameter / (4.0 * f.1)),
        sigma_v_free_r_squared: v_free.map(|f| f.2),
        sigma_h_mu_w_k: h_fit.map(|f| diameter / (4.0 * f.1)),
        sigma_h_r_squared: h_fit.map(|f| f.2),
        sigma_h_amplitude: h_fit.map(|f| f.0),
        shear_mu_w_k,
        shear_r_squared,
        mu_w_mobilised,
        k,
        mu_w_janssen: k.map(|k| mu_w_k / k),
        k_mobilised: mu_w_k / mu_w_mobilised,
        amplitude_over_rho_g_lambda,
        column_density,
        surface,
        hopper_diameter: diameter,
        input_wall_friction,
    })
}

/// Mean bulk density of the bed column: its mass over `pi R^2 H` (kg/m^3).
pub fn column_density(
    snapshot: &Snapshot,
    particle_mass: f64,
    hopper_radius: f64,
    surface: f64,
) -> f64 {
    let n = (0..snapshot.position.len())
        .filter(|&i| snapshot.active[i] && snapshot.position[i].z > -hopper_radius)
        .count() as f64;
    n * particle_mass / (PI * hopper_radius * hopper_radius * surface)
}

pub const WALL_STRESS_CSV: &str = "wall_stress.csv";

fn cell(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.6e}")
    } else {
        String::new()
    }
}

/// Writes the profiles as CSV: `profile, wall (side|bottom), position (z or r, m),
/// normal_stress, shear_stress, hoop_stress (Pa), vertical_stress_balance (Pa, side
/// rows), contacts_per_sample, area (m^2)`.
pub fn write_profiles_csv(path: &Path, profiles: &[(&str, &StressProfile)]) -> Result<()> {
    let mut text = String::from(
        "profile,wall,position,normal_stress,shear_stress,hoop_stress,vertical_stress_balance,contacts_per_sample,area\n",
    );
    for (name, p) in profiles {
        let side_area =
            2.0 * PI * p.hopper_radius * (p.heights.get(1).copied().unwrap_or(0.0) - p.heights[0]);
        for i in 0..p.heights.len() {
            text.push_str(&format!(
                "{name},side,{},{},{},{},{},{},{}\n",
                cell(p.heights[i]),
                cell(p.side_normal[i]),
                cell(p.side_shear[i]),
                cell(p.side_hoop[i]),
                cell(p.vertical[i]),
                cell(p.side_contacts[i]),
                cell(side_area)
            ));
        }
        for i in 0..p.radii.len() {
            text.push_str(&format!(
                "{name},bottom,{},{},{},,,{},{}\n",
                cell(p.radii[i]),
                cell(p.bottom_normal[i]),
                cell(p.bottom_shear[i]),
                cell(p.bottom_contacts[i]),
                cell(p.bottom_area[i])
            ));
        }
    }
    std::fs::write(path, text).map_err(|e| Error::io(path, e))
}

/// Parameters of the wall-stress observer.
#[derive(Clone, Debug, PartialEq)]
pub struct StressParams {
    pub hopper_radius: f64,
    pub orifice_radius: f64,
    pub d_v: f64,
    pub particle_mass: f64,
    pub gravity: f64,
    pub measure_from: f64,
    pub sample_every: f64,
    pub empty_floor: Option<f64>,
    pub bin_size: f64,
    pub wall_friction: f64,
    pub shape: crate::shape::Ellipsoid,
}

impl StressParams {
    pub fn from_scene(scene: &Scene) -> Self {
        let d_v = scene.shape.equivalent_diameter();
        Self {
            hopper_radius: scene.hopper_radius,
            orifice_radius: scene.orifice_radius,
            d_v,
            particle_mass: scene.particle_mass,
            gravity: scene.config.gravity,
            measure_from: scene.config.measure_from,
            sample_every: 0.01,
            empty_floor: super::empty_mode_floor(scene),
            bin_size: d_v,
            wall_friction: scene.wall_material.sliding_friction,
            shape: scene.shape,
        }
    }
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
struct StressState {
    settled: Option<StressAccumulator>,
    window: Option<StressAccumulator>,
    surface: f64,
    column_density: f64,
    /// Index `round((t - measure_from) / sample_every)` of the last sample: one sample
    /// per index, so a host interval a hair shorter than `sample_every` does not make
    /// every other interval skip.
    last_sample: Option<i64>,
    window_closed: bool,
}

/// The wall-stress observer (`analysis.wall_stress`; writes `wall_stress.csv` and
/// `wall_stress.svg`).
pub struct WallStress {
    pub params: StressParams,
    state: StressState,
}

impl WallStress {
    pub fn new(params: StressParams) -> Self {
        Self {
            params,
            state: StressState::default(),
        }
    }

    pub fn settled_profile(&self) -> Option<StressProfile> {
        self.state.settled.as_ref()?.profile()
    }

    pub fn window_profile(&self) -> Option<StressProfile> {
        self.state.window.as_ref()?.profile()
    }

    fn fit(&self, p: &StressProfile, static_bed: bool) -> Option<JanssenFit> {
        fit_janssen(
            p,
            self.state.surface,
            self.state.column_density,
            self.params.gravity,
            self.params.d_v,
            self.params.wall_friction,
            static_bed,
        )
    }
}

fn profile_summary(p: &StressProfile, fit: Option<&JanssenFit>) -> Value {
    // Mean over the rows that wall contacts reach (the bed's height on the wall), so a
    // tall empty wall above the bed does not dilute it: the one number per run for
    // comparing shapes (docs/RESULTS.md).
    let touched: Vec<f64> = p
        .side_normal
        .iter()
        .zip(&p.side_contacts)
        .filter(|(s, c)| s.is_finite() && **c > 0.0)
        .map(|(s, _)| *s)
        .collect();
    let mean_side_normal = if touched.is_empty() {
        Value::Null
    } else {
        json!(touched.iter().sum::<f64>() / touched.len() as f64)
    };
    json!({
        "mean_side_normal_stress": mean_side_normal,
        "side_wall_weight_share": if p.weight > 0.0 { json!(p.wall_force / p.weight) } else { Value::Null },
        "samples": p.samples,
        "plate_force": p.plate_force,
        "side_wall_vertical_force": p.wall_force,
        "weight": p.weight,
        "plate_force_over_weight": if p.weight > 0.0 { json!(p.plate_force / p.weight) } else { Value::Null },
        "max_side_normal_stress": p.side_normal.iter().cloned().filter(|x| x.is_finite()).fold(0.0, f64::max),
        "janssen": fit,
    })
}

impl Observer for WallStress {
    fn name(&self) -> &'static str {
        "wall_stress"
    }

    fn needs_wall_loads(&self) -> bool {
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
        let Some(loads) = o.wall_loads else { return };
        let weight = self.params.particle_mass * self.params.gravity;
        match o.stage {
            Stage::Fill => {}
            Stage::Settled => {
                let s = o.snapshot;
                let surface = surface_height(
                    s,
                    &self.params.shape,
                    self.params.hopper_radius,
                    PACKING_ESTIMATE,
                );
                let grid = Grid::new(
                    self.params.hopper_radius,
                    self.params.bin_size,
                    surface + 3.0 * self.params.d_v,
                );
                self.state.surface = surface;
                self.state.column_density = column_density(
                    s,
                    self.params.particle_mass,
                    self.params.hopper_radius,
                    surface,
                );
                let mut acc = StressAccumulator::new(grid, 0.0);
                acc.add(s, loads, weight, 0.0, 0.0);
                self.state.settled = Some(acc);
                self.state.window = Some(StressAccumulator::new(grid, self.params.orifice_radius));
            }
            Stage::Discharge => {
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
                if let Some(acc) = self.state.window.as_mut() {
                    acc.add(o.snapshot, loads, weight, 0.0, t);
                }
            }
        }
    }

    fn finish(&mut self, out_dir: &Path) -> Result<Value> {
        let settled = self.settled_profile();
        let window = self.window_profile();
        let settled_fit = settled.as_ref().and_then(|p| self.fit(p, true));
        let window_fit = window.as_ref().and_then(|p| self.fit(p, false));
        let mut profiles: Vec<(&str, &StressProfile)> = Vec::new();
        if let Some(p) = &settled {
            profiles.push(("settled", p));
        }
        if let Some(p) = &window {
            profiles.push(("discharge", p));
        }
        let mut files = Vec::new();
        if !profiles.is_empty() {
            write_profiles_csv(&out_dir.join(WALL_STRESS_CSV), &profiles)?;
            files.push(WALL_STRESS_CSV.to_string());
            let curves: Vec<(&str, &StressProfile, Option<&JanssenFit>)> = profiles
                .iter()
                .map(|(name, p)| {
                    let fit = if *name == "settled" {
                        settled_fit.as_ref()
                    } else {
                        window_fit.as_ref()
                    };
                    (*name, *p, fit)
                })
                .collect();
            files.push(crate::plot::wall_stress(
                &out_dir.join("wall_stress.svg"),
                &curves,
            )?);
        }
        Ok(json!({
            "units": "Pa (stresses), N (forces), m",
            "sign_convention": "normal stress compressive positive; side-wall shear positive when the wall carries bed weight",
            "surface": self.state.surface,
            "column_density": self.state.column_density,
            "input_wall_friction": self.params.wall_friction,
            "settled": settled.as_ref().map(|p| profile_summary(p, settled_fit.as_ref())),
            "discharge": window.as_ref().map(|p| profile_summary(p, window_fit.as_ref())),
            "janssen_settled": settled_fit,
            "note": "the settled bed is as poured: wall friction is not mobilised; analysis::wall_stress::janssen_test lowers the base to mobilise it",
            "files": files,
        }))
    }
}

/// How [`janssen_test`] mobilises the wall friction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JanssenProcedure {
    /// Speed the base plate is lowered at (m/s).
    pub drop_speed: f64,
    /// Total distance it is lowered (m).
    pub drop_distance: f64,
    /// Fraction of the drop (its end) over which the stresses are averaged.
    pub measure_fraction: f64,
    /// Steps between samples.
    pub sample_steps: u64,
}

impl JanssenProcedure {
    /// 0.02 m/s (about 0.1 sqrt(g d) for millimetre grains: quasi-static) over a
    /// third of a particle diameter (many times the tangential spring's slip
    /// distance, so every wall contact slides), averaged over the second half.
    pub fn for_scene(scene: &Scene) -> Self {
        Self {
            drop_speed: 0.02,
            drop_distance: scene.shape.equivalent_diameter() / 3.0,
            measure_fraction: 0.5,
            sample_steps: 10,
        }
    }
}

/// What [`janssen_test`] measured.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct JanssenReport {
    pub bed: BedProperties,
    pub surface: f64,
    pub column_density: f64,
    pub profile: StressProfile,
    pub fit: Option<JanssenFit>,
    /// The settled bed before the drop (as poured).
    pub poured_profile: StressProfile,
    pub poured_fit: Option<JanssenFit>,
    pub fill_time: f64,
    pub particles: usize,
}

/// Fills the scene's hopper (orifice closed), lowers the base plate slowly to
/// mobilise the wall friction and fits Janssen to the side-wall stress measured
/// during the slide (module docs). Writes `janssen.csv`, `janssen.svg` and
/// `janssen.json` into `out_dir` when given.
pub fn janssen_test(
    config: SceneConfig,
    backend: crate::run::Backend,
    procedure: Option<JanssenProcedure>,
    out_dir: Option<&Path>,
) -> Result<JanssenReport> {
    use rand::SeedableRng;
    let scene = Scene::from_config(config)?;
    let procedure = procedure.unwrap_or_else(|| JanssenProcedure::for_scene(&scene));
    let mut engine = crate::run::make_engine(backend, &scene)?;
    crate::scene::fill::park_all(engine.as_mut())?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(scene.config.seed);
    let mut progress = crate::scene::fill::FillProgress::default();
    while !crate::scene::fill::fill_step(engine.as_mut(), &scene, &mut rng, &mut progress)? {}
    let fill_time = engine.time();
    let snap = engine.snapshot()?;
    let bed = scene_bed_properties(&snap, &scene);
    let d_v = scene.shape.equivalent_diameter();
    let surface0 = bed.surface_height;
    let grid = Grid::new(scene.hopper_radius, d_v, surface0 + 3.0 * d_v);
    let weight = scene.particle_mass * scene.config.gravity;
    let mut poured = StressAccumulator::new(grid, 0.0);
    poured.add(&snap, &engine.wall_loads()?, weight, 0.0, engine.time());
    let rho_col = column_density(&snap, scene.particle_mass, scene.hopper_radius, surface0);
    let dt = scene.dt;
    let total = ((procedure.drop_distance / procedure.drop_speed) / dt)
        .ceil()
        .max(1.0) as u64;
    let measure_from = ((1.0 - procedure.measure_fraction) * total as f64).floor() as u64;
    let mut acc = StressAccumulator::new(grid, 0.0);
    let mut plate_z = 0.0;
    for step in 1..=total {
        plate_z = -procedure.drop_speed * step as f64 * dt;
        engine.set_wall(
            PLATE_WALL,
            Wall::Plate(Plate {
                center: DVec3::new(0.0, 0.0, plate_z),
                normal: DVec3::Z,
                orifice_radius: 0.0,
            }),
        )?;
        engine.advance(1)?;
        if step > measure_from
            && (step - measure_from).is_multiple_of(procedure.sample_steps.max(1))
        {
            let s = engine.snapshot()?;
            acc.add(&s, &engine.wall_loads()?, weight, plate_z, engine.time());
        }
    }
    let last = engine.snapshot()?;
    // Depth below the surface during the slide: the surface moved down with the bed.
    let surface = surface_height(&last, &scene.shape, scene.hopper_radius, PACKING_ESTIMATE);
    let profile = acc.profile().ok_or_else(|| Error::Input {
        context: "janssen_test".into(),
        message: "no samples during the base drop: raise drop_distance or lower sample_steps"
            .into(),
    })?;
    let poured_profile = poured.profile().unwrap_or_else(|| profile.clone());
    let mu = scene.wall_material.sliding_friction;
    let g = scene.config.gravity;
    let fit = fit_janssen(&profile, surface, rho_col, g, d_v, mu, true);
    let poured_fit = fit_janssen(&poured_profile, surface0, rho_col, g, d_v, mu, true);
    let report = JanssenReport {
        bed,
        surface,
        column_density: rho_col,
        profile,
        fit,
        poured_profile,
        poured_fit,
        fill_time,
        particles: progress.inserted,
    };
    if let Some(dir) = out_dir {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        write_profiles_csv(
            &dir.join("janssen.csv"),
            &[
                ("sliding", &report.profile),
                ("poured", &report.poured_profile),
            ],
        )?;
        crate::plot::wall_stress(
            &dir.join("janssen.svg"),
            &[
                ("sliding", &report.profile, report.fit.as_ref()),
                ("poured", &report.poured_profile, report.poured_fit.as_ref()),
            ],
        )?;
        let path = dir.join("janssen.json");
        let text = serde_json::to_string_pretty(&json!({
            "procedure": {"drop_speed": procedure.drop_speed, "drop_distance": procedure.drop_distance,
                          "measure_fraction": procedure.measure_fraction, "sample_steps": procedure.sample_steps,
                          "final_plate_z": plate_z},
            "report": report,
        }))
        .unwrap_or_default();
        std::fs::write(&path, text).map_err(|e| Error::io(&path, e))?;
    }
    Ok(report)
}
