//! The hopper metric of `ellipdem accuracy --discharge`: the scene itself, run once per
//! setting, each run in its own folder under the accuracy output. A folder that holds
//! a finished run of the same scene is read back, one that holds an interrupted run
//! is resumed from its checkpoint, so the sweep (hours for AR 0.3 at the finest step)
//! survives being stopped.

use super::{Precision, Setting};
use crate::config::scene::{self, SceneConfig};
use crate::error::{Error, Result};
use crate::io::checkpoint::CHECKPOINT_FILE;
use crate::run::resume::scene_fingerprint;
use crate::run::{Backend, RunOptions, SUMMARY_JSON};
use serde_json::Value;
use std::path::{Path, PathBuf};

/// Marks a run folder whose run went unstable, with the engine's report.
const UNSTABLE_TXT: &str = "unstable.txt";

/// What one hopper run measured.
#[derive(Clone, Debug, Default)]
pub struct Outcome {
    /// The run's discharge status (`steady`, `unsteady`, `jammed`, ...), `refused` when
    /// the scene rejects the setting's time step, or `unstable` when the run stopped
    /// with an instability report (the reasons go to stderr).
    pub status: String,
    /// Discharge rate W and its standard error (kg/s).
    pub rate: Option<f64>,
    pub rate_error: Option<f64>,
    /// Packing fraction of the settled bed.
    pub packing_fraction: Option<f64>,
    /// Particle-steps of the whole run, fill and discharge.
    pub particle_steps: Option<u64>,
}

/// The scene of `config` at `setting`, as `ellipdem run --set` would build it.
fn scene_at(config: &SceneConfig, setting: &Setting) -> Result<SceneConfig> {
    let mut source = config.source.clone();
    for (k, v) in [
        ("time.dt_fraction", serde_json::json!(setting.dt_fraction)),
        (
            "time.dt_radius",
            serde_json::json!(setting.dt_radius.name()),
        ),
        ("time.dt", serde_json::json!("auto")),
        (
            "contact.newton_tolerance",
            serde_json::json!(setting.newton_tolerance),
        ),
        (
            "contact.max_newton_iterations",
            serde_json::json!(setting.max_newton_iterations),
        ),
        ("contact.overlap", serde_json::json!(setting.overlap.name())),
        ("output.snapshot_every", serde_json::json!(0)),
    ] {
        scene::apply_override(&mut source, &format!("{k}={v}"))?;
    }
    scene::from_value(source, &config.name)
}

fn run_dir(out: &Path, setting: &Setting) -> PathBuf {
    out.join(format!(
        "run_dt{}_{}_tol{:e}_cap{}_{}_{}",
        setting.dt_fraction,
        setting.dt_radius.name(),
        setting.newton_tolerance,
        setting.max_newton_iterations,
        setting.overlap.name(),
        setting.engine.name()
    ))
}

/// The JSON in `dir/file` when it exists and was written for `scene`.
fn stored_for(dir: &Path, file: &str, scene: &Value) -> Result<Option<Value>> {
    let path = dir.join(file);
    let Ok(text) = std::fs::read_to_string(&path) else {
        return Ok(None);
    };
    let v: Value = serde_json::from_str(&text).map_err(|e| Error::Input {
        context: path.display().to_string(),
        message: format!("unreadable: {e}"),
    })?;
    let stored = v.get("scene").cloned().unwrap_or(Value::Null);
    if scene_fingerprint(&stored) != scene_fingerprint(scene) {
        return Err(Error::Input {
            context: "accuracy --discharge".into(),
            message: format!(
                "{} holds a run of another scene: the scene changed since it ran; remove \
                 the folder or choose another --out",
                path.display()
            ),
        });
    }
    Ok(Some(v))
}

/// Runs (or reads back, or resumes) the hopper at `setting`.
pub fn outcome(config: &SceneConfig, setting: &Setting, out: &Path) -> Result<Outcome> {
    let c = scene_at(config, setting)?;
    // A time step beyond the scene's limits is a result of the sweep, not its failure.
    if let Err(e) = crate::scene::Scene::from_config(c.clone()) {
        eprintln!("accuracy: {} is refused: {e}", setting.label());
        return Ok(Outcome {
            status: "refused".into(),
            ..Outcome::default()
        });
    }
    let dir = run_dir(out, setting);
    // A run that went unstable is a result too (its reason stays in its folder).
    let failed = dir.join(UNSTABLE_TXT);
    if let Ok(reason) = std::fs::read_to_string(&failed) {
        eprintln!(
            "accuracy: {} went unstable before: {reason}",
            setting.label()
        );
        return Ok(Outcome {
            status: "unstable".into(),
            ..Outcome::default()
        });
    }
    let summary = match stored_for(&dir, SUMMARY_JSON, &c.source)? {
        Some(summary) => summary,
        None => {
            let opts = RunOptions {
                backend: match setting.engine {
                    Precision::CpuF64 => Backend::Cpu,
                    Precision::GpuF32 => Backend::Gpu,
                },
                out_dir: Some(dir.clone()),
                quiet: true,
                stop_after: None,
            };
            let resumable = stored_for(&dir, CHECKPOINT_FILE, &c.source)?.is_some();
            eprintln!(
                "accuracy: {} the hopper at {} in {}",
                if resumable { "resuming" } else { "running" },
                setting.label(),
                dir.display()
            );
            let result = if resumable {
                crate::run::resume(&dir, &opts)
            } else {
                crate::run::run(c, &opts)
            };
            match result {
                Ok(r) => r.summary,
                Err(e @ Error::Unstable { .. }) => {
                    eprintln!("accuracy: {} went unstable: {e}", setting.label());
                    std::fs::write(&failed, e.to_string()).map_err(|io| Error::io(&failed, io))?;
                    return Ok(Outcome {
                        status: "unstable".into(),
                        ..Outcome::default()
                    });
                }
                Err(e) => return Err(e),
            }
        }
    };
    Ok(read_outcome(&summary))
}

fn read_outcome(summary: &Value) -> Outcome {
    let number = |p: &str| summary.pointer(p).and_then(Value::as_f64);
    Outcome {
        status: summary
            .pointer("/discharge/status")
            .and_then(Value::as_str)
            .unwrap_or("unknown")
            .to_string(),
        rate: number("/discharge/rate"),
        rate_error: number("/discharge/rate_standard_error"),
        packing_fraction: number("/packing_fraction"),
        particle_steps: summary.pointer("/particle_steps").and_then(Value::as_u64),
    }
}
