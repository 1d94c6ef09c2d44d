//! Shared beds (`"share_beds": true` in a sweep file): every point that differs from
//! another only in its orifice, discharge or output settings discharges from the same
//! settled bed, filled once by `ellipdem fill` into `OUT/beds/` (docs/ENGINES.md,
//! "Beds from other codes"). The fill never sees the orifice (it is closed) nor the
//! discharge settings, so those points would fill the same bed anyway.

use crate::config::scene::SceneConfig;
use crate::error::{Error, Result};
use crate::io::csv::{fnv1a, FNV_OFFSET};
use crate::run::{fill_bed, RunOptions, BED_FILE, FILL_JSON};
use serde_json::Value;
use std::path::{Path, PathBuf};

/// Folder of the shared beds inside a sweep's output folder.
pub const BEDS_DIR: &str = "beds";

/// The part of a scene that decides its fill: everything but its name and
/// description, the orifice and the discharge and output settings.
pub fn fill_identity(source: &Value) -> Value {
    let mut v = source.clone();
    if let Some(m) = v.as_object_mut() {
        for key in ["name", "description", "discharge", "output"] {
            m.remove(key);
        }
        if let Some(h) = m.get_mut("hopper").and_then(Value::as_object_mut) {
            h.remove("orifice_diameter");
        }
    }
    v
}

/// The bed folder of a scene: named by the FNV-1a fingerprint of its fill identity.
pub fn bed_dir(sweep_out: &Path, config: &SceneConfig) -> PathBuf {
    let identity = fill_identity(&config.source).to_string();
    let hash = fnv1a(FNV_OFFSET, identity.as_bytes());
    sweep_out.join(BEDS_DIR).join(format!("bed_{hash:016x}"))
}

/// What [`ensure_bed`] did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum BedUse {
    /// Filled now.
    Filled,
    /// Already there; its fill had taken this many wall seconds.
    Reused(f64),
}

/// The settled bed of `config` in `dir`: reused when `dir` holds a bed whose
/// `fill.json` has the same fill identity, filled (over anything else there) otherwise.
pub fn ensure_bed(dir: &Path, config: &SceneConfig, opts: &RunOptions) -> Result<BedUse> {
    let report = std::fs::read_to_string(dir.join(FILL_JSON))
        .ok()
        .and_then(|t| serde_json::from_str::<Value>(&t).ok());
    if let Some(report) = report {
        let same = fill_identity(&report["scene"]) == fill_identity(&config.source);
        if same && dir.join(BED_FILE).is_file() {
            let seconds = report["fill_wall_seconds"].as_f64().unwrap_or(0.0);
            return Ok(BedUse::Reused(seconds));
        }
    }
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let fill_opts = RunOptions {
        out_dir: Some(dir.to_path_buf()),
        ..opts.clone()
    };
    fill_bed(config.clone(), &fill_opts)?;
    Ok(BedUse::Filled)
}
