//! Error against run time: sweep the knobs that trade accuracy for
//! speed and measure each setting against the finest f64 run.
//!
//! Knobs: the time step as a fraction of the Rayleigh time, the particle length in that
//! Rayleigh time (`time.dt_radius`: smallest curvature radius, smallest semi-axis or
//! volume-equivalent radius), the deepest-point Newton
//! tolerance and iteration cap, the overlap definition (a model choice rather than a
//! numerical one, reported for scale), and the engine: the f32 GPU kernels (on whatever
//! adapter this machine has, lavapipe included) against the f64 CPU reference at the
//! production dt. Metrics, all for the scene's particle shape and
//! materials:
//! - `force`: per-particle contact forces on a fixed dense packing (a BCC bed of the
//!   scene's particles with random tilts of up to 8 degrees, so overlaps vary), solved
//!   once and then moved as in one step so that the warm-started Newton does the
//!   work, RMS difference over RMS force;
//! - `trajectory`: that packing released under gravity for a fixed time, RMS
//!   position difference over the equivalent diameter (grows with dt and, for
//!   chaotic packings, with time);
//! - `energy`: relative kinetic energy change of an elastic (e = 1, frictionless)
//!   head-on collision of two particles at 1 m/s (exact answer: 0);
//! - `discharge` (with `--discharge`): the scene's discharge rate W, with its standard
//!   error, against the run at the finest time step among the settings swept (not
//!   [`Setting::REFERENCE`]: a hopper at 0.025 t_R costs eight production runs, and W's
//!   statistical error, a few percent, is far above its time-step error there), the
//!   packing fraction of the settled bed, and the run's cost in particle-steps. Each
//!   run's folder is reused when it holds
//!   a finished run of the same scene, and resumed from its checkpoint when it holds
//!   an interrupted one, so a long `--discharge` sweep can be stopped and restarted.
//!
//! Each setting reports its wall time; the SVG plot marks the Pareto front.

use crate::config::scene::SceneConfig;
use crate::contact::geometry::SolverSettings;
use crate::contact::material::{rayleigh_time, RayleighRadius};
use crate::contact::OverlapDefinition;
use crate::cpu::CpuEngine;
use crate::engine::Engine;
use crate::error::{Error, Result};
use crate::gpu::GpuContext;
use crate::scene::Scene;
use serde::Serialize;
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

mod hopper;
mod metrics;

use metrics::{elastic_collision_error, forces, packing, rms, AnyEngine};

/// Which engine (and so which arithmetic) a setting runs on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Precision {
    /// The CPU reference engine in f64.
    CpuF64,
    /// The WGSL kernels in f32 with their own Newton tolerance ([`GpuOptions`]); the
    /// setting's tolerance and cap do not apply.
    GpuF32,
}

impl Precision {
    pub fn name(self) -> &'static str {
        match self {
            Precision::CpuF64 => "cpu_f64",
            Precision::GpuF32 => "gpu_f32",
        }
    }
}

/// One setting of the knobs.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Setting {
    pub dt_fraction: f64,
    pub dt_radius: RayleighRadius,
    pub newton_tolerance: f64,
    pub max_newton_iterations: u32,
    pub overlap: OverlapDefinition,
    pub engine: Precision,
}

impl Setting {
    pub const REFERENCE: Setting = Setting {
        dt_fraction: 0.025,
        dt_radius: RayleighRadius::Curvature,
        newton_tolerance: 1e-12,
        max_newton_iterations: 30,
        overlap: OverlapDefinition::Projected,
        engine: Precision::CpuF64,
    };
    /// Which knob this setting moves away from the defaults, for labels.
    pub fn label(&self) -> String {
        if self.engine == Precision::GpuF32 {
            return format!(
                "dt={} t_R({}), f32 gpu, {}",
                self.dt_fraction,
                self.dt_radius.name(),
                self.overlap.name()
            );
        }
        format!(
            "dt={} t_R({}), tol={:e}, cap={}, {}",
            self.dt_fraction,
            self.dt_radius.name(),
            self.newton_tolerance,
            self.max_newton_iterations,
            self.overlap.name()
        )
    }
    /// The time step for `scene`'s particle and material.
    fn dt(&self, scene: &Scene) -> f64 {
        self.dt_fraction
            * rayleigh_time(
                self.dt_radius.of(&scene.shape),
                scene.config.density,
                &scene.particle_material,
            )
    }
    fn solver(&self) -> SolverSettings {
        SolverSettings {
            tolerance: self.newton_tolerance,
            max_newton_iterations: self.max_newton_iterations,
            ..SolverSettings::REFERENCE
        }
    }
}

/// The production default: 0.2 t_R of the default radius, 1e-12, 30, projected, f64.
pub const BASE: Setting = Setting {
    dt_fraction: 0.2,
    dt_radius: RayleighRadius::DEFAULT,
    ..Setting::REFERENCE
};

/// Every knob [`settings`] can move, in its order.
pub const KNOBS: [&str; 6] = [
    "dt_fraction",
    "dt_radius",
    "newton_tolerance",
    "max_newton_iterations",
    "overlap",
    "engine",
];

/// The sweep: one knob at a time from [`BASE`]; with `gpu`, also the f32 GPU engine at
/// that default. The `dt_radius` knob takes each radius at 0.2 and 0.3 t_R (0.2 only
/// with `quick`); settings beyond the scene's limits (the Hertz contact time binds
/// first for the larger radii) are reported as refused.
pub fn settings(quick: bool, gpu: bool) -> Vec<(String, Setting)> {
    let base = BASE;
    let mut out = Vec::new();
    let dts: &[f64] = if quick {
        &[0.05, 0.2, 0.4]
    } else {
        &[0.05, 0.1, 0.2, 0.3, 0.4]
    };
    for &dt in dts {
        out.push((
            "dt_fraction".to_string(),
            Setting {
                dt_fraction: dt,
                ..base
            },
        ));
    }
    let fractions: &[f64] = if quick { &[0.2] } else { &[0.2, 0.3] };
    for radius in [
        RayleighRadius::Curvature,
        RayleighRadius::SemiAxis,
        RayleighRadius::Equivalent,
    ] {
        for &dt in fractions {
            if radius == base.dt_radius && dt == base.dt_fraction {
                continue;
            }
            out.push((
                "dt_radius".to_string(),
                Setting {
                    dt_fraction: dt,
                    dt_radius: radius,
                    ..base
                },
            ));
        }
    }
    let tols: &[f64] = if quick {
        &[1e-4, 1e-8]
    } else {
        &[1e-3, 1e-4, 1e-6, 1e-8, 1e-10]
    };
    for &tol in tols {
        out.push((
            "newton_tolerance".to_string(),
            Setting {
                newton_tolerance: tol,
                ..base
            },
        ));
    }
    let caps: &[u32] = if quick { &[2] } else { &[1, 2, 3, 5] };
    for &cap in caps {
        out.push((
            "max_newton_iterations".to_string(),
            Setting {
                max_newton_iterations: cap,
                ..base
            },
        ));
    }
    out.push((
        "overlap".to_string(),
        Setting {
            overlap: OverlapDefinition::DeepestDistance,
            ..base
        },
    ));
    if gpu {
        out.push((
            "engine".to_string(),
            Setting {
                engine: Precision::GpuF32,
                ..base
            },
        ));
    }
    out
}

/// Result of one setting.
#[derive(Clone, Debug, Serialize)]
pub struct AccuracyRow {
    pub knob: String,
    pub setting: Setting,
    pub label: String,
    pub force_error: f64,
    pub trajectory_error: f64,
    pub energy_error: f64,
    pub discharge_rate: Option<f64>,
    pub discharge_rate_error: Option<f64>,
    pub discharge_relative_error: Option<f64>,
    /// The hopper run's discharge status, or `refused` (with `--discharge`).
    pub discharge_status: Option<String>,
    /// The settled bed's packing fraction (with `--discharge`).
    pub packing_fraction: Option<f64>,
    /// The hopper run's particle-steps, fill and discharge (with `--discharge`): its
    /// cost, free of this machine's timing noise.
    pub particle_steps: Option<u64>,
    /// The time step of the setting for this scene (s).
    pub dt: f64,
    /// Wall time of the trajectory run (s), the cost the knob trades.
    pub wall_seconds: f64,
    pub newton_iterations_per_solve: f64,
}

/// What `ellipdem accuracy` runs.
#[derive(Clone, Debug, Default)]
pub struct AccuracyOptions {
    /// Fewer settings.
    pub quick: bool,
    /// Also run the scene's hopper per setting (one full run each, resumable).
    pub discharge: bool,
    /// Only these knobs ([`KNOBS`]); empty: all.
    pub knobs: Vec<String>,
}

/// Runs the sweep for `config`. `gpu`: the adapter for the f32 setting (none: the sweep
/// is f64 only).
pub fn run_accuracy(
    config: SceneConfig,
    options: &AccuracyOptions,
    gpu: Option<Arc<GpuContext>>,
    out: &Path,
) -> Result<Vec<AccuracyRow>> {
    for k in &options.knobs {
        if !KNOBS.contains(&k.as_str()) {
            return Err(Error::config(
                "--knob",
                format!("\"{k}\""),
                format!("one of \"{}\"", KNOBS.join("\", \"")),
            ));
        }
    }
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let gpu = gpu.as_ref();
    let scene = Scene::from_config(config.clone())?;
    // 40 Rayleigh times of the curvature radius, whichever radius the default uses, so
    // that rows stay comparable across versions.
    let trajectory_time = 1600.0 * Setting::REFERENCE.dt(&scene);
    let reference_setup = packing(&scene, &Setting::REFERENCE);
    let reference_forces = forces(&reference_setup, &Setting::REFERENCE, None)?;
    let force_scale = rms(reference_forces.iter().map(|f| f.length())).max(1e-300);
    let reference_positions = {
        let mut e = CpuEngine::new(&reference_setup)?;
        e.advance((trajectory_time / reference_setup.dt).round() as u64)?;
        e.state().position.clone()
    };
    let d_v = scene.shape.equivalent_diameter();
    let mut rows = Vec::new();
    let mut selected: Vec<(String, Setting)> = settings(options.quick, gpu.is_some())
        .into_iter()
        .filter(|(k, _)| options.knobs.is_empty() || options.knobs.contains(k))
        .collect();
    // The production default is every comparison's base: its row is always there.
    if !selected.iter().any(|(_, s)| *s == BASE) {
        selected.insert(0, ("base".to_string(), BASE));
    }
    let finest = selected
        .iter()
        .map(|(_, s)| *s)
        .filter(|s| s.engine == Precision::CpuF64)
        .min_by(|a, b| a.dt(&scene).total_cmp(&b.dt(&scene)))
        .unwrap_or(BASE);
    let reference_hopper = if options.discharge {
        Some(hopper::outcome(&config, &finest, out)?)
    } else {
        None
    };
    for (knob, setting) in selected {
        let setup = packing(&scene, &setting);
        let f = forces(&setup, &setting, gpu)?;
        let force_error = rms(f
            .iter()
            .zip(&reference_forces)
            .map(|(a, b)| (*a - *b).length()))
            / force_scale;
        let mut any = AnyEngine::new(&setup, &setting, gpu)?;
        let e = any.engine();
        let clock = Instant::now();
        e.advance((trajectory_time / setup.dt).round() as u64)?;
        let positions = e.snapshot()?.position;
        let wall = clock.elapsed().as_secs_f64();
        let stats = e.solver_stats();
        let trajectory_error = rms(positions
            .iter()
            .zip(&reference_positions)
            .map(|(a, b)| (*a - *b).length()))
            / d_v;
        let energy_error = elastic_collision_error(&scene, &setting, gpu)?;
        let hopper = match &reference_hopper {
            Some(reference) => {
                let h = if setting == finest {
                    reference.clone()
                } else {
                    hopper::outcome(&config, &setting, out)?
                };
                let relative = match (h.rate, reference.rate, reference.status.as_str()) {
                    (Some(w), Some(w_ref), "steady") => Some((w - w_ref) / w_ref),
                    _ => None,
                };
                Some((h, relative))
            }
            None => None,
        };
        rows.push(AccuracyRow {
            label: setting.label(),
            knob,
            setting,
            force_error,
            trajectory_error,
            energy_error,
            discharge_rate: hopper.as_ref().and_then(|h| h.0.rate),
            discharge_rate_error: hopper.as_ref().and_then(|h| h.0.rate_error),
            discharge_relative_error: hopper.as_ref().and_then(|h| h.1),
            discharge_status: hopper.as_ref().map(|h| h.0.status.clone()),
            packing_fraction: hopper.as_ref().and_then(|h| h.0.packing_fraction),
            particle_steps: hopper.as_ref().and_then(|h| h.0.particle_steps),
            dt: setup.dt,
            wall_seconds: wall,
            newton_iterations_per_solve: stats.mean_iterations(),
        });
    }
    write_csv(&rows, &out.join("accuracy.csv"))?;
    crate::plot::accuracy_plot(&rows, &out.join("accuracy.svg"))?;
    Ok(rows)
}

fn write_csv(rows: &[AccuracyRow], path: &Path) -> Result<()> {
    let mut out = String::from(
        "knob,dt_fraction,newton_tolerance,max_newton_iterations,overlap,force_error,trajectory_error,\
         energy_error,discharge_rate,discharge_rate_error,discharge_relative_error,wall_seconds,newton_iterations_per_solve,engine,\
         dt_radius,dt,packing_fraction,particle_steps,discharge_status\n",
    );
    let opt = |x: Option<f64>| x.map(|v| v.to_string()).unwrap_or_default();
    for r in rows {
        out.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
            r.knob,
            r.setting.dt_fraction,
            r.setting.newton_tolerance,
            r.setting.max_newton_iterations,
            r.setting.overlap.name(),
            r.force_error,
            r.trajectory_error,
            r.energy_error,
            opt(r.discharge_rate),
            opt(r.discharge_rate_error),
            opt(r.discharge_relative_error),
            r.wall_seconds,
            r.newton_iterations_per_solve,
            r.setting.engine.name(),
            r.setting.dt_radius.name(),
            r.dt,
            opt(r.packing_fraction),
            r.particle_steps.map(|n| n.to_string()).unwrap_or_default(),
            r.discharge_status.clone().unwrap_or_default()
        ));
    }
    std::fs::write(path, out).map_err(|e| Error::io(path, e))
}
