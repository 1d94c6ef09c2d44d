//! What `ellipdem run --resume` checks before it continues a run (docs/ENGINES.md,
//! "Checkpoints"): a checkpoint format it knows, a scene unchanged since the checkpoint
//! was written, per-particle arrays of the right length, and a run that has not
//! already finished. `discharge.csv` itself is checked against the checkpoint's
//! fingerprint when it is reopened (`io::csv::CsvWriter::resume`).

use super::{Checkpoint, RunSummary, StopReason, CHECKPOINT_VERSION, SUMMARY_JSON};
use crate::error::{Error, Result};
use crate::io::csv::{fnv1a, FNV_OFFSET};
use crate::scene::Scene;
use serde_json::Value;
use std::path::Path;

/// FNV-1a of a scene's JSON text (serde_json writes a `Value` the same way each time:
/// keys sorted, floats round-tripping exactly).
pub fn scene_fingerprint(scene: &Value) -> u64 {
    fnv1a(FNV_OFFSET, scene.to_string().as_bytes())
}

fn refuse(dir: &Path, message: String) -> Error {
    Error::Input {
        context: format!("resume from {}", dir.display()),
        message,
    }
}

/// A version this build reads, and the stored scene as it was when written.
pub fn check_version_and_scene(cp: &Checkpoint, dir: &Path) -> Result<()> {
    if !(1..=CHECKPOINT_VERSION).contains(&cp.version) {
        return Err(refuse(
            dir,
            format!(
                "checkpoint version {} is not one this ellipdem reads (1 to {CHECKPOINT_VERSION})",
                cp.version
            ),
        ));
    }
    if let Some(stored) = cp.scene_fnv1a {
        let now = scene_fingerprint(&cp.scene);
        if now != stored {
            return Err(refuse(
                dir,
                format!(
                    "the scene in the checkpoint was edited after it was written (FNV-1a \
                     {stored:016x} then, {now:016x} now): resuming would mix two runs in one \
                     folder. Start the edited scene as a new run"
                ),
            ));
        }
    }
    Ok(())
}

/// The host's per-particle arrays have one entry per particle of the scene.
pub fn check_host_arrays(cp: &Checkpoint, scene: &Scene, dir: &Path) -> Result<()> {
    let n = scene.capacity;
    let bands = cp.host.height_band.len();
    if bands != n {
        return Err(refuse(
            dir,
            format!("host.height_band has {bands} entries; the scene has {n} particles"),
        ));
    }
    Ok(())
}

/// The summary of a run that already ended, or `None` if it has more to do. Version 1
/// checkpoints have no finished flag: a jam, a drained or emptied hopper, or the full
/// duration run tell it there.
pub fn finished_run(cp: &Checkpoint, scene: &Scene, dir: &Path) -> Result<Option<RunSummary>> {
    let host = &cp.host;
    let Some(opened) = host.opened_at_step else {
        return Ok(None);
    };
    let dt = scene.dt;
    let total = super::steps_for(scene.config.discharge_duration, dt);
    let done = cp.engine.step.saturating_sub(opened);
    let ended =
        host.finished || host.jammed || host.stop_reason != StopReason::Duration || done >= total;
    if !ended {
        return Ok(None);
    }
    let Some(bed) = host.bed else {
        return Err(refuse(
            dir,
            "the checkpoint has an open orifice but no bed measurement".into(),
        ));
    };
    let path = dir.join(SUMMARY_JSON);
    let summary: Value = std::fs::read_to_string(&path)
        .ok()
        .and_then(|text| serde_json::from_str(&text).ok())
        .unwrap_or(Value::Null);
    Ok(Some(RunSummary {
        rate: super::final_rate(host, scene, done as f64 * dt),
        bed,
        backend: cp.backend.clone(),
        summary,
        out_dir: dir.to_path_buf(),
        finished: true,
    }))
}
