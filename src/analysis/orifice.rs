//! Profiles across the orifice (docs/PHYSICS.md §5, "Orifice profiles"): the
//! time-averaged downward velocity v(r), solid fraction phi(r), mass flux density
//! j(r) and orientation P2(r) of the particles whose centres lie in a slab one
//! equivalent diameter thick, centred on the orifice plane z = 0, binned in annuli of
//! equal area out to the orifice radius R0.
//!
//! - Per sample and annulus of area A and slab thickness h: phi = N V_p / (A h), and
//!   j = rho_p V_p sum(-v_z) / (A h), the slab average of the mass flux through the
//!   planes it spans. v = j / (rho_p phi) is the mass-weighted (Favre) mean velocity,
//!   so that the orifice's mass flow is exactly `sum_annuli A rho_p phi v`.
//! - The mass flow `W_profile = sum A <j>` is compared with the rate W the discharge
//!   counter measured, each with its block-averaged error (the same estimator as W's).
//! - Janda et al. (PRL 108, 248001, 2012) found self-similar profiles
//!   `v(r) = v0 (1 - (r/R0)^2)^alpha` and `phi(r) = phi0 (1 - (r/R0)^2)^beta`; both are
//!   fitted as straight lines of `ln v` (`ln phi`) against `ln(1 - (r/R0)^2)`, each bin
//!   weighted by its relative error.
//! - P2 = (3 cos^2 theta - 1)/2 of the body symmetry axis (body z) against the
//!   vertical: 1 for long axes along the flow, -1/2 across it, 0 for random.

use super::discharge::block_standard_error;
use super::fitting::linear_fit;
use super::{finite_or_null, in_measuring_window, restore_state, Observation, Observer, Stage};
use crate::error::{Error, Result};
use crate::scene::Scene;
use glam::DVec3;
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};
use std::path::Path;

pub const ORIFICE_CSV: &str = "orifice.csv";
/// Annuli of equal area across the orifice.
pub const ORIFICE_BINS: usize = 8;

#[derive(Clone, Debug)]
pub struct OrificeParams {
    pub orifice_radius: f64,
    pub hopper_radius: f64,
    pub shape: crate::shape::Ellipsoid,
    pub density: f64,
    /// Slab thickness (m): one equivalent diameter.
    pub slab: f64,
    pub measure_from: f64,
    /// Empty mode: stop sampling when the free surface falls below this (m).
    pub empty_floor: Option<f64>,
}

impl OrificeParams {
    pub fn from_scene(scene: &Scene) -> Self {
        Self {
            orifice_radius: scene.orifice_radius,
            hopper_radius: scene.hopper_radius,
            shape: scene.shape,
            density: scene.config.density,
            slab: scene.shape.equivalent_diameter(),
            measure_from: scene.config.measure_from,
            empty_floor: super::empty_mode_floor(scene),
        }
    }

    /// Outer radius of annulus `b` (equal areas: `R0 sqrt((b+1)/n)`).
    fn outer_radius(&self, b: usize) -> f64 {
        self.orifice_radius * ((b + 1) as f64 / ORIFICE_BINS as f64).sqrt()
    }

    fn annulus_volume(&self) -> f64 {
        std::f64::consts::PI * self.orifice_radius.powi(2) / ORIFICE_BINS as f64 * self.slab
    }
}

/// One sample: per annulus, the particle count, the sum of downward speeds and of P2.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
struct Sample {
    count: Vec<u32>,
    down_speed: Vec<f64>,
    p2: Vec<f64>,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
struct OrificeState {
    samples: Vec<Sample>,
    window_closed: bool,
}

pub struct OrificeProfiles {
    params: OrificeParams,
    state: OrificeState,
}

/// The time-averaged profiles.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Profiles {
    pub samples: usize,
    pub inner_radius: Vec<f64>,
    pub outer_radius: Vec<f64>,
    /// Radius that halves the annulus' area (m).
    pub mid_radius: Vec<f64>,
    pub solid_fraction: Vec<f64>,
    pub solid_fraction_error: Vec<f64>,
    /// Mass-weighted mean downward velocity (m/s).
    pub velocity: Vec<f64>,
    pub velocity_error: Vec<f64>,
    /// Mass flux density (kg/m^2/s).
    pub mass_flux: Vec<f64>,
    pub p2_vertical: Vec<f64>,
    /// Particle-samples in each annulus.
    pub particle_samples: Vec<u64>,
    /// `sum A <j>` (kg/s) and its block-averaged error.
    pub mass_flow: f64,
    pub mass_flow_error: Option<f64>,
    pub mean_p2_vertical: Option<f64>,
}

/// A Janda fit `y = y0 (1 - (r/R0)^2)^exponent`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct SelfSimilarFit {
    pub amplitude: f64,
    pub amplitude_error: f64,
    pub exponent: f64,
    pub exponent_error: f64,
    pub reduced_chi2: Option<f64>,
}

/// Fits `y0 (1 - x^2)^e` to `(x = r/R0, y, sigma)` with x < 1, y > 0.
pub fn fit_self_similar(points: &[(f64, f64, f64)]) -> Option<SelfSimilarFit> {
    let use_: Vec<&(f64, f64, f64)> = points
        .iter()
        .filter(|p| p.0 < 1.0 && p.1 > 0.0 && p.2 > 0.0 && p.2.is_finite())
        .collect();
    if use_.len() < 3 {
        return None;
    }
    let rows: Vec<Vec<f64>> = use_
        .iter()
        .map(|p| vec![1.0, (1.0 - p.0 * p.0).ln()])
        .collect();
    let y: Vec<f64> = use_.iter().map(|p| p.1.ln()).collect();
    let sigma: Vec<f64> = use_.iter().map(|p| p.2 / p.1).collect();
    let fit = linear_fit(&rows, &y, &sigma)?;
    let se = fit.standard_errors();
    let amplitude = fit.params[0].exp();
    Some(SelfSimilarFit {
        amplitude,
        amplitude_error: amplitude * se[0],
        exponent: fit.params[1],
        exponent_error: se[1],
        reduced_chi2: fit.reduced_chi2().is_finite().then(|| fit.reduced_chi2()),
    })
}

/// The profiles' mass flow against the counter's `W` over the same window: their
/// difference over the combined error (the two are measured from the same particles,
/// so this is a consistency check of the profiles, not an independent measurement).
pub fn rate_check(
    mass_flow: f64,
    mass_flow_error: Option<f64>,
    rate: f64,
    rate_error: f64,
) -> Value {
    let combined = mass_flow_error.map(|e| (e * e + rate_error * rate_error).sqrt());
    json!({
        "rate": rate,
        "rate_error": rate_error,
        "mass_flow": mass_flow,
        "mass_flow_error": mass_flow_error,
        "ratio": mass_flow / rate,
        "z": combined.filter(|c| *c > 0.0).map(|c| (mass_flow - rate) / c),
    })
}

impl OrificeProfiles {
    pub fn new(params: OrificeParams) -> Self {
        Self {
            params,
            state: OrificeState::default(),
        }
    }

    fn sample(&self, o: &Observation) -> Sample {
        let s = o.snapshot;
        let p = &self.params;
        let mut sample = Sample {
            count: vec![0; ORIFICE_BINS],
            down_speed: vec![0.0; ORIFICE_BINS],
            p2: vec![0.0; ORIFICE_BINS],
        };
        let r0_sq = p.orifice_radius * p.orifice_radius;
        for i in 0..s.position.len() {
            let x = s.position[i];
            if !s.active[i] || x.z.abs() > 0.5 * p.slab {
                continue;
            }
            let r_sq = x.x * x.x + x.y * x.y;
            if r_sq >= r0_sq {
                continue;
            }
            // Equal areas: the annulus index is linear in r^2.
            let b = ((r_sq / r0_sq * ORIFICE_BINS as f64) as usize).min(ORIFICE_BINS - 1);
            let axis = s.orientation[i] * DVec3::Z;
            sample.count[b] += 1;
            sample.down_speed[b] -= s.velocity[i].z;
            // A sphere's body axis is arbitrary: no orientation for spheres.
            if !p.shape.is_sphere() {
                sample.p2[b] += 1.5 * axis.z * axis.z - 0.5;
            }
        }
        sample
    }

    /// The profiles of the samples so far (`None` before the first).
    pub fn profiles(&self) -> Option<Profiles> {
        let samples = &self.state.samples;
        if samples.is_empty() {
            return None;
        }
        let p = &self.params;
        let v_p = p.shape.volume();
        let cell = p.annulus_volume();
        let n = samples.len() as f64;
        let series = |f: &dyn Fn(&Sample) -> f64| -> Vec<f64> {
            samples.iter().map(|s| f(s) / cell).collect()
        };
        let mut out = Profiles {
            samples: samples.len(),
            inner_radius: Vec::new(),
            outer_radius: Vec::new(),
            mid_radius: Vec::new(),
            solid_fraction: Vec::new(),
            solid_fraction_error: Vec::new(),
            velocity: Vec::new(),
            velocity_error: Vec::new(),
            mass_flux: Vec::new(),
            p2_vertical: Vec::new(),
            particle_samples: Vec::new(),
            mass_flow: 0.0,
            mass_flow_error: None,
            mean_p2_vertical: None,
        };
        let area = std::f64::consts::PI * p.orifice_radius.powi(2) / ORIFICE_BINS as f64;
        for b in 0..ORIFICE_BINS {
            let phi = series(&|s: &Sample| s.count[b] as f64 * v_p);
            let flux = series(&|s: &Sample| s.down_speed[b] * v_p * p.density);
            let phi_mean = phi.iter().sum::<f64>() / n;
            let flux_mean = flux.iter().sum::<f64>() / n;
            let phi_err = block_standard_error(&phi).map_or(f64::NAN, |e| e.0);
            let flux_err = block_standard_error(&flux).map_or(f64::NAN, |e| e.0);
            let velocity = flux_mean / (p.density * phi_mean);
            // First order in the two relative errors (their correlation ignored).
            let velocity_error = velocity.abs()
                * ((flux_err / flux_mean).powi(2) + (phi_err / phi_mean).powi(2)).sqrt();
            let count: u64 = samples.iter().map(|s| s.count[b] as u64).sum();
            let p2: f64 = samples.iter().map(|s| s.p2[b]).sum();
            let inner = if b == 0 { 0.0 } else { p.outer_radius(b - 1) };
            out.inner_radius.push(inner);
            out.outer_radius.push(p.outer_radius(b));
            out.mid_radius
                .push(((inner * inner + p.outer_radius(b).powi(2)) / 2.0).sqrt());
            out.solid_fraction.push(phi_mean);
            out.solid_fraction_error.push(phi_err);
            out.velocity.push(velocity);
            out.velocity_error.push(velocity_error);
            out.mass_flux.push(flux_mean);
            let oriented = count > 0 && !p.shape.is_sphere();
            out.p2_vertical.push(if oriented {
                p2 / count as f64
            } else {
                f64::NAN
            });
            out.particle_samples.push(count);
            out.mass_flow += area * flux_mean;
        }
        let flow: Vec<f64> = samples
            .iter()
            .map(|s| s.down_speed.iter().sum::<f64>() * v_p * p.density / p.slab)
            .collect();
        out.mass_flow_error = block_standard_error(&flow).map(|e| e.0);
        let count: u64 = out.particle_samples.iter().sum();
        let p2: f64 = samples.iter().flat_map(|s| s.p2.iter()).sum();
        out.mean_p2_vertical = (count > 0 && !p.shape.is_sphere()).then(|| p2 / count as f64);
        Some(out)
    }
}

fn write_csv(path: &Path, p: &Profiles) -> Result<()> {
    let mut text = String::from(
        "inner_radius,outer_radius,mid_radius,solid_fraction,solid_fraction_error,velocity,\
         velocity_error,mass_flux,p2_vertical,particle_samples\n",
    );
    for b in 0..p.mid_radius.len() {
        text.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{}\n",
            p.inner_radius[b],
            p.outer_radius[b],
            p.mid_radius[b],
            p.solid_fraction[b],
            p.solid_fraction_error[b],
            p.velocity[b],
            p.velocity_error[b],
            p.mass_flux[b],
            p.p2_vertical[b],
            p.particle_samples[b]
        ));
    }
    std::fs::write(path, text).map_err(|e| Error::io(path, e))
}

impl Observer for OrificeProfiles {
    fn name(&self) -> &'static str {
        "orifice"
    }

    fn save(&self) -> Value {
        serde_json::to_value(&self.state).unwrap_or(Value::Null)
    }

    fn load(&mut self, state: &Value) -> Result<()> {
        self.state = restore_state(self.name(), state)?;
        Ok(())
    }

    fn observe(&mut self, o: &Observation) {
        if o.stage != Stage::Discharge {
            return;
        }
        let open = in_measuring_window(
            o,
            self.params.measure_from,
            self.params.empty_floor,
            &self.params.shape,
            self.params.hopper_radius,
            &mut self.state.window_closed,
        );
        if open.is_none() {
            return;
        }
        let sample = self.sample(o);
        self.state.samples.push(sample);
    }

    fn finish(&mut self, out_dir: &Path) -> Result<Value> {
        let Some(p) = self.profiles() else {
            return Ok(json!({"samples": 0, "note": "no sample in the measuring window"}));
        };
        write_csv(&out_dir.join(ORIFICE_CSV), &p)?;
        let r0 = self.params.orifice_radius;
        let fit = |y: &[f64], e: &[f64]| {
            let pts: Vec<(f64, f64, f64)> = (0..y.len())
                .map(|b| (p.mid_radius[b] / r0, y[b], e[b]))
                .collect();
            fit_self_similar(&pts)
        };
        let velocity_fit = fit(&p.velocity, &p.velocity_error);
        let solid_fraction_fit = fit(&p.solid_fraction, &p.solid_fraction_error);
        let mut files = vec![ORIFICE_CSV.to_string()];
        files.push(crate::plot::orifice_profiles(
            out_dir,
            &p,
            r0,
            velocity_fit.as_ref(),
            solid_fraction_fit.as_ref(),
        )?);
        Ok(json!({
            "files": files,
            "definition": "particles with centres in a slab of one d_v centred on the orifice plane, in 8 annuli of equal area out to R0; \
                           velocity = mass-weighted mean downward speed; mass_flow = sum of annulus area x mean mass flux density",
            "slab_thickness": self.params.slab,
            "samples": p.samples,
            "mass_flow": p.mass_flow,
            "mass_flow_error": p.mass_flow_error,
            "mean_p2_vertical": p.mean_p2_vertical.map(finite_or_null),
            "velocity_fit": velocity_fit,
            "solid_fraction_fit": solid_fraction_fit,
            "fit_model": "y = y0 (1 - (r/R0)^2)^exponent (Janda et al. 2012), weighted least squares of ln y",
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::Snapshot;
    use glam::DQuat;

    fn params(shape: crate::shape::Ellipsoid) -> OrificeParams {
        OrificeParams {
            orifice_radius: 0.01,
            hopper_radius: 0.03,
            shape,
            density: 2500.0,
            slab: 0.004,
            measure_from: 0.0,
            empty_floor: None,
        }
    }

    /// Particle centres on a cubic lattice of spacing `a` through the slab and beyond,
    /// moving down at `speed(r)`, body axes tilted by `tilt` from the vertical.
    fn lattice(a: f64, speed: &dyn Fn(f64) -> f64, tilt: f64) -> Snapshot {
        let mut s = Snapshot::default();
        let n = (0.012 / a) as i64;
        for i in -n..=n {
            for j in -n..=n {
                for k in -n / 2..=n / 2 {
                    let x = DVec3::new(
                        i as f64 * a + 0.3 * a,
                        j as f64 * a + 0.1 * a,
                        k as f64 * a + 0.01 * a,
                    );
                    let r = (x.x * x.x + x.y * x.y).sqrt();
                    s.position.push(x);
                    s.velocity.push(DVec3::new(0.0, 0.0, -speed(r)));
                    s.orientation.push(DQuat::from_rotation_x(tilt));
                    s.angular_velocity.push(DVec3::ZERO);
                    s.active.push(true);
                }
            }
        }
        s
    }

    fn observe(o: &mut OrificeProfiles, s: &Snapshot, t: f64) {
        o.observe(&Observation {
            stage: Stage::Discharge,
            time: t,
            discharge_time: Some(t),
            snapshot: s,
            wall_loads: None,
            pair_loads: None,
        });
    }

    /// A plug flow of speed 0.5 m/s: every annulus moves at exactly 0.5 m/s, the mass
    /// flow is rho_p V_p sum(-v_z) / h over the centres in the slab and orifice
    /// (counted here independently), phi is the lattice's n V_p within its counting
    /// noise (5%), and body axes tilted 60 degrees give P2 = (3 cos^2 60 - 1)/2.
    #[test]
    fn plug_flow_profiles_and_mass_flow() {
        let shape = crate::shape::Ellipsoid::spheroid(0.004, 2.0);
        let mut o = OrificeProfiles::new(params(shape));
        let a = 0.00025;
        let s = lattice(a, &|_| 0.5, 60f64.to_radians());
        for k in 0..8 {
            observe(&mut o, &s, 0.1 * k as f64);
        }
        let p = o.profiles().unwrap();
        assert_eq!(p.samples, 8);
        for v in &p.velocity {
            assert!((v - 0.5).abs() < 1e-12, "{v}");
        }
        let inside = (0..s.position.len())
            .filter(|&i| {
                let x = s.position[i];
                x.z.abs() <= 0.002 && x.x * x.x + x.y * x.y < 1e-4
            })
            .count();
        let expected = 2500.0 * shape.volume() * inside as f64 * 0.5 / 0.004;
        assert!(
            (p.mass_flow - expected).abs() < 1e-12 * expected,
            "{} {expected}",
            p.mass_flow
        );
        // Lattice density n = 1/a^3.
        let phi = shape.volume() / (a * a * a);
        for f in &p.solid_fraction {
            assert!((f / phi - 1.0).abs() < 0.05, "{f} vs {phi}");
        }
        let c = 60f64.to_radians().cos();
        let p2 = 1.5 * c * c - 0.5;
        assert!((p.mean_p2_vertical.unwrap() - p2).abs() < 1e-12);
        // Identical samples: no scatter, so no error beyond rounding.
        assert!(p.mass_flow_error.unwrap() < 1e-9 * p.mass_flow);
    }

    /// The self-similar fit recovers exact data, and the observer's profile of a
    /// Janda-shaped velocity field recovers its exponent within the bins' averaging.
    #[test]
    fn self_similar_fits() {
        let exact: Vec<(f64, f64, f64)> = (0..8)
            .map(|k| {
                let x = (k as f64 + 0.5) / 8.0;
                (x, 2.0 * (1.0 - x * x).powf(0.6), 0.01)
            })
            .collect();
        let f = fit_self_similar(&exact).unwrap();
        assert!(
            (f.amplitude - 2.0).abs() < 1e-10 && (f.exponent - 0.6).abs() < 1e-10,
            "{f:?}"
        );
        let mut o = OrificeProfiles::new(params(crate::shape::Ellipsoid::sphere(0.002)));
        let s = lattice(
            0.0002,
            &|r: f64| 0.8 * (1.0 - (r / 0.01).powi(2)).max(0.0).powf(0.5),
            0.0,
        );
        observe(&mut o, &s, 0.1);
        let p = o.profiles().unwrap();
        assert!(p.mean_p2_vertical.is_none(), "spheres have no orientation");
        let pts: Vec<(f64, f64, f64)> = (0..ORIFICE_BINS)
            .map(|b| (p.mid_radius[b] / 0.01, p.velocity[b], 0.01 * p.velocity[b]))
            .collect();
        let f = fit_self_similar(&pts).unwrap();
        assert!(
            (f.exponent - 0.5).abs() < 0.1 && (f.amplitude - 0.8).abs() < 0.05,
            "{f:?}"
        );
    }

    /// Saved and restored between samples, the observer gives the same profiles.
    #[test]
    fn checkpoint_round_trip() {
        let shape = crate::shape::Ellipsoid::spheroid(0.004, 0.5);
        let snapshot = |k: usize| lattice(0.0005, &|r| 0.3 + 10.0 * r + 0.01 * k as f64, 0.3);
        let mut a = OrificeProfiles::new(params(shape));
        for k in 0..5 {
            observe(&mut a, &snapshot(k), 0.1 * k as f64);
        }
        let mut b = OrificeProfiles::new(params(shape));
        b.load(&a.save()).unwrap();
        for k in 5..10 {
            observe(&mut a, &snapshot(k), 0.1 * k as f64);
            observe(&mut b, &snapshot(k), 0.1 * k as f64);
        }
        let (pa, pb) = (a.profiles().unwrap(), b.profiles().unwrap());
        assert!(pa.mass_flow_error.is_some());
        assert_eq!(format!("{pa:?}"), format!("{pb:?}"));
    }
}
