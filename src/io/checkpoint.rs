//! Checkpoints as JSON (f64 values round-trip exactly with serde_json's
//! `float_roundtrip`), written to a temporary file and renamed over the old one, so a
//! kill at any moment leaves the last complete checkpoint.

use crate::error::{Error, Result};
use serde::{de::DeserializeOwned, Serialize};
use std::path::Path;

pub const CHECKPOINT_FILE: &str = "checkpoint.json";

pub fn save<T: Serialize>(dir: &Path, value: &T) -> Result<()> {
    let path = dir.join(CHECKPOINT_FILE);
    let tmp = dir.join(format!("{CHECKPOINT_FILE}.tmp"));
    let text = serde_json::to_string(value).map_err(|e| Error::io(&path, e))?;
    std::fs::write(&tmp, text).map_err(|e| Error::io(&tmp, e))?;
    std::fs::rename(&tmp, &path).map_err(|e| Error::io(&path, e))
}

pub fn load<T: DeserializeOwned>(dir: &Path) -> Result<T> {
    let path = dir.join(CHECKPOINT_FILE);
    let text = std::fs::read_to_string(&path).map_err(|e| Error::Input {
        context: format!("resume from {}", dir.display()),
        message: format!("no readable checkpoint ({}): {e}", path.display()),
    })?;
    serde_json::from_str(&text).map_err(|e| Error::Input {
        context: path.display().to_string(),
        message: format!("not a valid ellipdem checkpoint: {e}"),
    })
}
