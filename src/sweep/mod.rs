//! Parameter sweeps: `ellipdem sweep SWEEP.json` runs one independent
//! hopper run per grid point, skips finished points, resumes interrupted ones from
//! their checkpoints, can instead print one command per unfinished point for any
//! scheduler (`--emit-commands`), and collects every `summary.json` into `sweep.csv`.
//!
//! # Sweep file
//!
//! ```json
//! { "sweep": {
//!     "description": "optional text",
//!     "base": "configs/reduced/reduced_ar1_d0_24mm.json",
//!     "out": "sweeps/reduced",
//!     "grid": { "particles.shape.aspect_ratio": [0.5, 1, 2],
//!               "hopper.orifice_diameter": [0.021, 0.024, 0.027] },
//!     "set": { "discharge.duration": 1.5 } } }
//! ```
//!
//! - `base`: the scene every point starts from; `out`: the sweep folder. Relative
//!   paths are relative to the working directory `ellipdem` runs in (the repository
//!   root for the shipped sweeps), as for `ellipdem run`, so the emitted commands run
//!   from the same place.
//! - `grid`: scene key paths (any key `--set` accepts) with the list of values each
//!   takes; the sweep is their Cartesian product, in the sorted order of the keys.
//!   Replicates are a grid over `fill.seed`.
//! - `set`: fixed overrides applied to every point before the grid values.
//! - `particles.shape.aspect_ratio` is special: the base shape must be a sphere or a
//!   spheroid, and each point gets `{"kind": "spheroid", "aspect_ratio", "equivalent_diameter"}`
//!   with the base's volume-equivalent diameter, except AR = 1, which becomes
//!   `{"kind": "sphere", "diameter": d_v}` (the same semi-axes either way:
//!   `Ellipsoid::spheroid(d, 1)` is exactly a sphere, so both take the same path).
//!
//! Each point's overrides are the `set` entries, then the grid values, then
//! `name=<prefix>_<point>` (the prefix is `set.name` if given, else the base scene's
//! name), applied exactly as `ellipdem run BASE --set ...` does,
//! and it runs in `<out>/<point>`, the point named from its values
//! (`ar-1.5_d0-0.024`; aliases `ar` for the aspect ratio, `d0` for
//! `hopper.orifice_diameter`, `seed` for `fill.seed`, else the key's last segment).
//! A point is finished when its folder holds `summary.json`, interrupted when it holds
//! only `checkpoint.json` (resumed), failed when it holds `error.txt` (retried). A
//! folder whose run was made from a different scene (the base or `set` changed) is an
//! error rather than silently reused.
//!
//! # sweep.csv
//!
//! One row per point: `point`, the grid keys (their JSON values), then `aspect_ratio`
//! (empty for general ellipsoids), `orifice_diameter`, `hopper_diameter`,
//! `equivalent_diameter` (m), `gravity` (m/s^2), `particles`, `bed_height` (m),
//! `packing_fraction`, `bulk_density` (kg/m^3, measured), `rate` and `rate_error`
//! (kg/s), `status` (`steady`, `jammed`, `too_short`, `unsteady` from the run, or
//! `pending`, `partial`, `failed`), `stop_reason`, `discharged_count`,
//! `events_in_window`, `window_start`, `window_end` (s), `beverloo_valid_geometry`,
//! `wall_time_seconds`, `particle_steps_per_second`, `backend`,
//! `stagnant_angle_deg`, `stagnant_area` (m^2, r–z half plane), `mixed_area` (m^2),
//! `janssen_mu_w_k` (the as-poured settled bed, whose wall friction is not mobilised:
//! not a friction measurement, see `ellipdem janssen`), `side_normal_stress_discharge`
//! (Pa, the time-averaged side-wall normal stress during discharge, mean over the rows
//! the bed touches), `wall_weight_share_discharge` (vertical force on the side wall /
//! bed weight), `first_half_rate`, `second_half_rate`, `plateau_reached`,
//! `drift_relative_change`, `drift_z` (docs/PHYSICS.md §5), `dt` (s),
//! `particle_steps`, `out_dir`. Fields holding commas or quotes are quoted (RFC 4180).

use crate::config::json::show;
use crate::config::scene::{self, SceneConfig, ShapeConfig};
use crate::error::{Error, Result};
use crate::run::{Backend, RunOptions, SUMMARY_JSON};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};

pub mod beds;

pub const SWEEP_CSV: &str = "sweep.csv";
pub const ERROR_TXT: &str = "error.txt";
const ASPECT_RATIO_KEY: &str = "particles.shape.aspect_ratio";

/// A parsed sweep file.
#[derive(Clone, Debug)]
pub struct Sweep {
    pub base: PathBuf,
    pub base_text: String,
    pub base_name: String,
    pub out: PathBuf,
    pub grid: Vec<(String, Vec<Value>)>,
    pub set: Vec<(String, Value)>,
    pub points: Vec<Point>,
    /// Points that differ only in orifice, discharge or output settings discharge from
    /// one shared bed (`beds`).
    pub share_beds: bool,
}

/// One grid point.
#[derive(Clone, Debug)]
pub struct Point {
    pub name: String,
    pub values: Vec<(String, Value)>,
    /// `path=value` overrides, in order, as `ellipdem run --set` takes them.
    pub overrides: Vec<String>,
    pub dir: PathBuf,
    pub config: SceneConfig,
}

/// Where a point stands on disk.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PointState {
    Finished,
    /// A checkpoint and no summary: resume it.
    Partial,
    Failed,
    Pending,
}

fn sweep_err(field: &str, value: impl std::fmt::Display, allowed: &str) -> Error {
    Error::config(format!("sweep.{field}"), value, allowed)
}

fn alias(key: &str) -> String {
    match key {
        ASPECT_RATIO_KEY => "ar".into(),
        "hopper.orifice_diameter" => "d0".into(),
        "fill.seed" => "seed".into(),
        _ => key.rsplit('.').next().unwrap_or(key).to_string(),
    }
}

fn value_label(v: &Value) -> String {
    let raw = match v {
        Value::String(s) => s.clone(),
        other => other.to_string(),
    };
    raw.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '.' | '+' | '-') {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// The shape a point with aspect ratio `ar` gets, from the base shape.
fn shape_for_aspect_ratio(base: &Value, ar: &Value, field: &str) -> Result<Value> {
    let a = ar
        .as_f64()
        .filter(|a| a.is_finite() && *a > 0.0)
        .ok_or_else(|| Error::config(field, show(ar), "an aspect ratio (a number in [0.2, 5])"))?;
    let shape = base
        .pointer("/particles/shape")
        .cloned()
        .unwrap_or(Value::Null);
    let kind = shape.get("kind").and_then(Value::as_str).unwrap_or("");
    let d = match kind {
        "sphere" => shape.get("diameter").and_then(Value::as_f64),
        "spheroid" => shape.get("equivalent_diameter").and_then(Value::as_f64),
        _ => None,
    }
    .ok_or_else(|| {
        Error::config(
            field,
            format!("base shape {}", show(&shape)),
            "a base scene whose particles.shape is a sphere (diameter) or a spheroid (equivalent_diameter): \
             the aspect ratio keeps that volume-equivalent diameter",
        )
    })?;
    Ok(if a == 1.0 {
        json!({"kind": "sphere", "diameter": d})
    } else {
        json!({"kind": "spheroid", "aspect_ratio": a, "equivalent_diameter": d})
    })
}

/// Reads and validates a sweep file; every point's scene is validated up front.
pub fn load(path: &Path) -> Result<Sweep> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    parse(&text, &path.display().to_string())
}

pub fn parse(text: &str, source: &str) -> Result<Sweep> {
    let root: Value = serde_json::from_str(text).map_err(|e| Error::Input {
        context: format!("sweep file {source}"),
        message: format!("malformed JSON: {e}"),
    })?;
    let top = root
        .as_object()
        .filter(|m| m.len() == 1 && m.contains_key("sweep"))
        .ok_or_else(|| Error::config("sweep", show(&root), "an object {\"sweep\": {...}}"))?;
    let s = top["sweep"].as_object().ok_or_else(|| {
        Error::config(
            "sweep",
            show(&top["sweep"]),
            "an object with base, out, grid",
        )
    })?;
    const KEYS: [&str; 6] = ["description", "base", "out", "grid", "set", "share_beds"];
    for key in s.keys() {
        if !KEYS.contains(&key.as_str()) {
            return Err(sweep_err(
                key,
                "an unknown key",
                &format!("one of {}", KEYS.join(", ")),
            ));
        }
    }
    let string = |key: &str| -> Result<String> {
        match s.get(key) {
            Some(Value::String(v)) if !v.is_empty() => Ok(v.clone()),
            Some(v) => Err(sweep_err(key, show(v), "a non-empty path string")),
            None => Err(sweep_err(key, "missing", "a path string (required)")),
        }
    };
    let base = PathBuf::from(string("base")?);
    let out = PathBuf::from(string("out")?);
    let base_text = std::fs::read_to_string(&base).map_err(|e| {
        Error::config(
            "sweep.base",
            format!("\"{}\" ({e})", base.display()),
            "a readable scene file (relative paths are relative to the working directory)",
        )
    })?;
    let base_value: Value = serde_json::from_str(&base_text).map_err(|e| Error::Input {
        context: format!("sweep.base {}", base.display()),
        message: format!("malformed JSON: {e}"),
    })?;
    let base_name = base_value
        .get("name")
        .and_then(Value::as_str)
        .map(str::to_string)
        .unwrap_or_else(|| {
            base.file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "sweep".into())
        });
    let grid_map = match s.get("grid") {
        Some(Value::Object(m)) if !m.is_empty() => m.clone(),
        Some(v) => {
            return Err(sweep_err(
                "grid",
                show(v),
                "an object of key path -> non-empty list of values",
            ))
        }
        None => {
            return Err(sweep_err(
                "grid",
                "missing",
                "an object of key path -> list of values (required)",
            ))
        }
    };
    let mut grid = Vec::new();
    for (key, values) in &grid_map {
        let field = format!("grid.{key}");
        if key.split('.').any(str::is_empty) || key == "name" {
            return Err(sweep_err(
                &field,
                format!("key \"{key}\""),
                "a dotted scene key path other than name",
            ));
        }
        let list = values
            .as_array()
            .filter(|a| !a.is_empty())
            .ok_or_else(|| sweep_err(&field, show(values), "a non-empty list of values"))?;
        grid.push((key.clone(), list.clone()));
    }
    let set: Vec<(String, Value)> = match s.get("set") {
        None | Some(Value::Null) => Vec::new(),
        Some(Value::Object(m)) => {
            for key in m.keys() {
                if grid_map.contains_key(key) {
                    return Err(sweep_err(
                        &format!("set.{key}"),
                        "also a grid key",
                        "keys in either set or grid, not both",
                    ));
                }
            }
            if let Some(v) = m.get("name").filter(|v| !v.is_string()) {
                return Err(sweep_err(
                    "set.name",
                    show(v),
                    "a string: the prefix of every point's scene name",
                ));
            }
            m.iter().map(|(k, v)| (k.clone(), v.clone())).collect()
        }
        Some(v) => return Err(sweep_err("set", show(v), "an object of key path -> value")),
    };
    let share_beds = match s.get("share_beds") {
        None => false,
        Some(Value::Bool(b)) => *b,
        Some(v) => return Err(sweep_err("share_beds", show(v), "true or false")),
    };
    let mut sweep = Sweep {
        base,
        base_text,
        base_name,
        out,
        grid,
        set,
        points: Vec::new(),
        share_beds,
    };
    sweep.points = sweep.expand(&base_value)?;
    // A bed fixes the particle count (`run --bed` writes it into the point's scene), so
    // a fill-height scene would no longer match its own folder on the next pass.
    if let Some(p) = sweep
        .points
        .iter()
        .find(|p| sweep.share_beds && matches!(p.config.amount, scene::Amount::FillHeight(_)))
    {
        return Err(sweep_err(
            "share_beds",
            format!("true with particles.fill_height (point `{}`)", p.name),
            "false, or particles.count instead of particles.fill_height",
        ));
    }
    Ok(sweep)
}

fn override_string(key: &str, value: &Value) -> String {
    // Compact JSON: strings stay quoted so `--set` reads them back as the same string.
    format!("{key}={value}")
}

impl Sweep {
    fn expand(&self, base_value: &Value) -> Result<Vec<Point>> {
        let total: usize = self.grid.iter().map(|(_, v)| v.len()).product();
        let mut points: Vec<Point> = Vec::with_capacity(total);
        for index in 0..total {
            let mut rest = index;
            let mut values = Vec::new();
            // Last key varies fastest.
            let mut picks = vec![0; self.grid.len()];
            for (slot, (_, list)) in self.grid.iter().enumerate().rev() {
                picks[slot] = rest % list.len();
                rest /= list.len();
            }
            for (slot, (key, list)) in self.grid.iter().enumerate() {
                values.push((key.clone(), list[picks[slot]].clone()));
            }
            let name = values
                .iter()
                .map(|(k, v)| format!("{}-{}", alias(k), value_label(v)))
                .collect::<Vec<_>>()
                .join("_");
            let mut overrides: Vec<String> = self
                .set
                .iter()
                .filter(|(k, _)| k != "name")
                .map(|(k, v)| override_string(k, v))
                .collect();
            let mut working = base_value.clone();
            for o in &overrides {
                scene::apply_override(&mut working, o)?;
            }
            for (slot, (key, value)) in values.iter().enumerate() {
                let o = if key == ASPECT_RATIO_KEY {
                    let field = format!("sweep.grid.{key}[{}]", picks[slot]);
                    override_string(
                        "particles.shape",
                        &shape_for_aspect_ratio(&working, value, &field)?,
                    )
                } else {
                    override_string(key, value)
                };
                scene::apply_override(&mut working, &o)?;
                overrides.push(o);
            }
            let prefix = self
                .set
                .iter()
                .find(|(k, _)| k == "name")
                .and_then(|(_, v)| v.as_str())
                .unwrap_or(&self.base_name);
            overrides.push(override_string(
                "name",
                &Value::String(format!("{prefix}_{name}")),
            ));
            let config =
                scene::parse(&self.base_text, &self.base_name, &overrides).map_err(|e| {
                    Error::Input {
                        context: format!("sweep point {name}"),
                        message: e.to_string(),
                    }
                })?;
            crate::scene::Scene::from_config(config.clone()).map_err(|e| Error::Input {
                context: format!("sweep point {name}"),
                message: e.to_string(),
            })?;
            if let Some(other) = points.iter().find(|p| p.name == name) {
                return Err(Error::config(
                    "sweep.grid",
                    format!(
                        "points {:?} and {:?} both named `{name}`",
                        other.values, values
                    ),
                    "grid keys whose aliases and values name every point uniquely",
                ));
            }
            points.push(Point {
                dir: self.out.join(&name),
                name,
                values,
                overrides,
                config,
            });
        }
        Ok(points)
    }
}

/// First key path where two JSON values differ, for stale-folder errors. A key set to
/// `null` and an absent key are the same scene (`--set KEY=null` unsets a key, and a
/// run's stored scene leaves it out).
fn first_difference(a: &Value, b: &Value, path: &str) -> Option<String> {
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            let mut keys: Vec<&String> = x.keys().chain(y.keys()).collect();
            keys.sort();
            keys.dedup();
            keys.into_iter().find_map(|k| {
                let p = if path.is_empty() {
                    k.clone()
                } else {
                    format!("{path}.{k}")
                };
                match (x.get(k), y.get(k)) {
                    (Some(u), Some(v)) => first_difference(u, v, &p),
                    (Some(Value::Null), None) | (None, Some(Value::Null)) => None,
                    _ => Some(p),
                }
            })
        }
        _ if a == b => None,
        _ => Some(if path.is_empty() {
            "(root)".into()
        } else {
            path.to_string()
        }),
    }
}

impl Point {
    pub fn state(&self) -> PointState {
        if self.dir.join(SUMMARY_JSON).exists() {
            PointState::Finished
        } else if self
            .dir
            .join(crate::io::checkpoint::CHECKPOINT_FILE)
            .exists()
        {
            PointState::Partial
        } else if self.dir.join(ERROR_TXT).exists() {
            PointState::Failed
        } else {
            PointState::Pending
        }
    }

    /// Checks that a folder's run (summary or checkpoint) was made from this point's scene.
    pub fn check_folder(&self) -> Result<()> {
        let (file, pointer) = match self.state() {
            PointState::Finished => (SUMMARY_JSON, "/scene"),
            PointState::Partial => (crate::io::checkpoint::CHECKPOINT_FILE, "/scene"),
            _ => return Ok(()),
        };
        let path = self.dir.join(file);
        let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
        let v: Value = serde_json::from_str(&text).map_err(|e| Error::Input {
            context: path.display().to_string(),
            message: format!("unreadable: {e}"),
        })?;
        let scene = v.pointer(pointer).cloned().unwrap_or(Value::Null);
        if let Some(diff) = first_difference(&scene, &self.config.source, "") {
            return Err(Error::Input {
                context: format!("sweep point {}", self.name),
                message: format!(
                    "{} holds a run of a different scene (first difference at `{diff}`): the base scene or the \
                     sweep's `set` changed since it ran; remove the folder or choose another `out`",
                    path.display()
                ),
            });
        }
        Ok(())
    }

    /// The shell command that runs (or resumes) this point; with `bed`, its discharge
    /// from that bed folder.
    pub fn command(&self, exe: &str, base: &Path, backend: &str, bed: Option<&Path>) -> String {
        if self.state() == PointState::Partial {
            return format!(
                "{} run --resume {} --backend {backend} --quiet",
                shell_quote(exe),
                shell_quote(&self.dir.display().to_string())
            );
        }
        let bed = bed.map(|b| ["--bed".to_string(), shell_quote(&b.display().to_string())]);
        self.invocation(
            exe,
            "run",
            base,
            bed.into_iter().flatten(),
            &self.dir,
            backend,
        )
    }

    /// The shell command that fills this point's shared bed into `bed`.
    pub fn fill_command(&self, exe: &str, base: &Path, backend: &str, bed: &Path) -> String {
        self.invocation(exe, "fill", base, [], bed, backend)
    }

    /// `EXE VERB BASE --set ... EXTRA --out OUT --backend BACKEND --quiet`: the point's
    /// overrides, as the sweep itself applies them.
    fn invocation(
        &self,
        exe: &str,
        verb: &str,
        base: &Path,
        extra: impl IntoIterator<Item = String>,
        out: &Path,
        backend: &str,
    ) -> String {
        let mut parts = vec![
            shell_quote(exe),
            verb.to_string(),
            shell_quote(&base.display().to_string()),
        ];
        for o in &self.overrides {
            parts.push("--set".into());
            parts.push(shell_quote(o));
        }
        parts.extend(extra);
        parts.extend([
            "--out".into(),
            shell_quote(&out.display().to_string()),
            "--backend".into(),
            backend.into(),
            "--quiet".into(),
        ]);
        parts.join(" ")
    }
}

/// Single-quotes a word for POSIX shells unless it is plainly safe.
pub fn shell_quote(s: &str) -> String {
    if !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "_./=:+-,@%".contains(c))
    {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', "'\\''"))
    }
}

/// Options of `ellipdem sweep`.
#[derive(Clone, Debug)]
pub struct SweepOptions {
    pub backend: Backend,
    pub quiet: bool,
    /// Only collect `sweep.csv` from what is on disk; run nothing.
    pub collect_only: bool,
}

fn backend_name(b: Backend) -> &'static str {
    match b {
        Backend::Auto => "auto",
        Backend::Cpu => "cpu",
        Backend::Gpu => "gpu",
    }
}

/// Lines for `--emit-commands`: one per unfinished point; with shared beds, first one
/// `fill` per bed that is not on disk yet, each before the points that need it.
pub fn emit_commands(sweep: &Sweep, exe: &str, backend: Backend) -> Result<Vec<String>> {
    let mut lines = Vec::new();
    let mut filled = Vec::new();
    let backend = backend_name(backend);
    for p in &sweep.points {
        p.check_folder()?;
        if p.state() == PointState::Finished {
            continue;
        }
        let bed = (sweep.share_beds && p.state() != PointState::Partial)
            .then(|| beds::bed_dir(&sweep.out, &p.config));
        if let Some(bed) = &bed {
            if !bed.join(crate::run::BED_FILE).is_file() && !filled.contains(bed) {
                lines.push(p.fill_command(exe, &sweep.base, backend, bed));
                filled.push(bed.clone());
            }
        }
        lines.push(p.command(exe, &sweep.base, backend, bed.as_deref()));
    }
    Ok(lines)
}

/// What a sweep did.
#[derive(Clone, Debug, Default)]
pub struct SweepReport {
    pub ran: usize,
    pub skipped: usize,
    pub failed: Vec<String>,
    pub csv: PathBuf,
    /// Shared beds filled, and points that discharged from a bed already there.
    pub beds_filled: usize,
    pub beds_reused: usize,
    /// Wall seconds of fill the reused beds saved (their own fill times).
    pub fill_seconds_saved: f64,
}

/// Runs every unfinished point (in order; each is a full independent run), then
/// writes `sweep.csv`. A failing point is recorded in its `error.txt` and the sweep
/// goes on; the report lists the failures. An interrupt (SIGINT or SIGTERM) is not a
/// failure of the point: its run checkpoints, `sweep.csv` is collected, and the sweep
/// stops with the interrupt, so that the same command goes on from there.
pub fn run_sweep(sweep: &Sweep, opts: &SweepOptions) -> Result<SweepReport> {
    std::fs::create_dir_all(&sweep.out).map_err(|e| Error::io(&sweep.out, e))?;
    for p in &sweep.points {
        p.check_folder()?;
    }
    let mut report = SweepReport::default();
    for (i, p) in sweep.points.iter().enumerate() {
        let state = p.state();
        if state == PointState::Finished || opts.collect_only {
            report.skipped += 1;
            continue;
        }
        if !opts.quiet {
            eprintln!(
                "sweep: point {} of {} `{}`{}",
                i + 1,
                sweep.points.len(),
                p.name,
                if state == PointState::Partial {
                    " (resuming)"
                } else {
                    ""
                }
            );
        }
        std::fs::create_dir_all(&p.dir).map_err(|e| Error::io(&p.dir, e))?;
        let _ = std::fs::remove_file(p.dir.join(ERROR_TXT));
        let run_opts = RunOptions {
            backend: opts.backend,
            out_dir: Some(p.dir.clone()),
            quiet: opts.quiet,
            stop_after: None,
        };
        let result = if state == PointState::Partial {
            crate::run::resume(&p.dir, &run_opts)
        } else if sweep.share_beds {
            let bed = beds::bed_dir(&sweep.out, &p.config);
            beds::ensure_bed(&bed, &p.config, &run_opts).and_then(|used| {
                match used {
                    beds::BedUse::Filled => report.beds_filled += 1,
                    beds::BedUse::Reused(seconds) => {
                        report.beds_reused += 1;
                        report.fill_seconds_saved += seconds;
                    }
                }
                crate::run::run_from_bed(p.config.clone(), &bed, &run_opts)
            })
        } else {
            crate::run::run(p.config.clone(), &run_opts)
        };
        match result {
            Ok(_) => report.ran += 1,
            Err(e @ Error::Interrupted { .. }) => {
                collect(sweep)?;
                eprintln!(
                    "sweep: interrupted at point {} of {} `{}` (checkpointed); run the same \
                     sweep command to go on: finished points are skipped, this one resumes",
                    i + 1,
                    sweep.points.len(),
                    p.name
                );
                return Err(e);
            }
            Err(e) => {
                let path = p.dir.join(ERROR_TXT);
                std::fs::write(&path, format!("{e}\n")).map_err(|e| Error::io(&path, e))?;
                if !opts.quiet {
                    eprintln!("sweep: point `{}` failed: {e}", p.name);
                }
                report.failed.push(format!("{}: {e}", p.name));
            }
        }
    }
    report.csv = collect(sweep)?;
    Ok(report)
}

/// Aspect ratio of a shape: 1 for spheres, the spheroid's; `None` for general ellipsoids.
pub fn aspect_ratio(shape: &ShapeConfig) -> Option<f64> {
    match *shape {
        ShapeConfig::Sphere { .. } => Some(1.0),
        ShapeConfig::Spheroid { aspect_ratio, .. } => Some(aspect_ratio),
        ShapeConfig::Ellipsoid { .. } => None,
    }
}

fn num(v: Option<&Value>) -> String {
    match v {
        Some(Value::Number(n)) => n.to_string(),
        Some(Value::Bool(b)) => b.to_string(),
        Some(Value::String(s)) => s.clone(),
        _ => String::new(),
    }
}

/// Header of `sweep.csv` after `point` and the grid keys.
pub const CSV_COLUMNS: [&str; 35] = [
    "aspect_ratio",
    "orifice_diameter",
    "hopper_diameter",
    "equivalent_diameter",
    "gravity",
    "particles",
    "bed_height",
    "packing_fraction",
    "bulk_density",
    "rate",
    "rate_error",
    "status",
    "stop_reason",
    "discharged_count",
    "events_in_window",
    "window_start",
    "window_end",
    "beverloo_valid_geometry",
    "wall_time_seconds",
    "particle_steps_per_second",
    "backend",
    "stagnant_angle_deg",
    "stagnant_area",
    "mixed_area",
    "janssen_mu_w_k",
    "side_normal_stress_discharge",
    "wall_weight_share_discharge",
    "first_half_rate",
    "second_half_rate",
    "plateau_reached",
    "drift_relative_change",
    "drift_z",
    "dt",
    "particle_steps",
    "out_dir",
];

/// Writes `<out>/sweep.csv` from the points' summaries (pending points get a row
/// with their parameters and status).
pub fn collect(sweep: &Sweep) -> Result<PathBuf> {
    std::fs::create_dir_all(&sweep.out).map_err(|e| Error::io(&sweep.out, e))?;
    let mut header: Vec<String> = vec!["point".into()];
    header.extend(sweep.grid.iter().map(|(k, _)| k.clone()));
    header.extend(CSV_COLUMNS.iter().map(|s| s.to_string()));
    let mut rows = vec![header];
    for p in &sweep.points {
        let mut row: Vec<String> = vec![p.name.clone()];
        row.extend(p.values.iter().map(|(_, v)| match v {
            Value::String(s) => s.clone(),
            other => other.to_string(),
        }));
        let shape = p.config.shape.ellipsoid();
        let summary: Option<Value> = match p.state() {
            PointState::Finished => {
                let path = p.dir.join(SUMMARY_JSON);
                let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
                Some(serde_json::from_str(&text).map_err(|e| Error::Input {
                    context: path.display().to_string(),
                    message: format!("unreadable summary: {e}"),
                })?)
            }
            _ => None,
        };
        let s = summary.as_ref();
        let get = |ptr: &str| s.and_then(|v| v.pointer(ptr));
        let status = match p.state() {
            PointState::Finished => num(get("/discharge/status")),
            PointState::Partial => "partial".into(),
            PointState::Failed => "failed".into(),
            PointState::Pending => "pending".into(),
        };
        row.extend([
            aspect_ratio(&p.config.shape)
                .map(|a| a.to_string())
                .unwrap_or_default(),
            p.config.orifice_diameter.to_string(),
            p.config.hopper_diameter.to_string(),
            shape.equivalent_diameter().to_string(),
            p.config.gravity.to_string(),
            s.map(|_| num(get("/particles_inserted")))
                .unwrap_or_default(),
            num(get("/bed/surface_height")),
            num(get("/packing_fraction")),
            num(get("/bulk_density")),
            num(get("/discharge/rate")),
            num(get("/discharge/rate_standard_error")),
            status,
            num(get("/discharge/stop_reason")),
            num(get("/discharge/discharged_count")),
            num(get("/discharge/events_in_window")),
            num(get("/discharge/window/0")),
            num(get("/discharge/window/1")),
            num(get("/beverloo_valid_geometry")),
            num(get("/wall_time_seconds")),
            num(get("/particle_steps_per_second")),
            num(get("/backend")),
            num(get("/analysis/flow_fields/stagnant_zone/angle_deg")),
            num(get("/analysis/flow_fields/stagnant_zone/area")),
            num(get("/analysis/flow_fields/mixed_region/area")),
            num(get("/analysis/wall_stress/janssen_settled/mu_w_k")),
            num(get(
                "/analysis/wall_stress/discharge/mean_side_normal_stress",
            )),
            num(get(
                "/analysis/wall_stress/discharge/side_wall_weight_share",
            )),
            num(get("/discharge/first_half_rate")),
            num(get("/discharge/second_half_rate")),
            num(get("/discharge/plateau_reached")),
            num(get("/discharge/drift/relative_change")),
            num(get("/discharge/drift/z")),
            num(get("/dt")),
            num(get("/particle_steps")),
            p.dir.display().to_string(),
        ]);
        rows.push(row);
    }
    let path = sweep.out.join(SWEEP_CSV);
    let text: String = rows.iter().map(|r| csv_line(r)).collect();
    std::fs::write(&path, text).map_err(|e| Error::io(&path, e))?;
    Ok(path)
}

/// One CSV line, quoting fields with commas, quotes or line breaks (RFC 4180).
pub fn csv_line(fields: &[String]) -> String {
    let quoted: Vec<String> = fields
        .iter()
        .map(|f| {
            if f.contains([',', '"', '\n', '\r']) {
                format!("\"{}\"", f.replace('"', "\"\""))
            } else {
                f.clone()
            }
        })
        .collect();
    format!("{}\n", quoted.join(","))
}

/// A parsed CSV table.
#[derive(Clone, Debug, PartialEq)]
pub struct Table {
    pub header: Vec<String>,
    pub rows: Vec<Vec<String>>,
}

/// Parses CSV (RFC 4180 quoting; no line breaks inside fields). Every row must have
/// the header's column count; errors name the line.
pub fn parse_csv(text: &str, source: &str) -> Result<Table> {
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let (_, head) = lines.next().ok_or_else(|| Error::Input {
        context: source.to_string(),
        message: "empty file: expected a header line".into(),
    })?;
    let split = |line: &str, number: usize| -> Result<Vec<String>> {
        let mut out = Vec::new();
        let mut field = String::new();
        let mut chars = line.chars().peekable();
        let mut in_quotes = false;
        let mut was_quoted = false;
        while let Some(c) = chars.next() {
            match (c, in_quotes) {
                ('"', true) if chars.peek() == Some(&'"') => {
                    field.push('"');
                    chars.next();
                }
                ('"', true) => in_quotes = false,
                ('"', false) if field.is_empty() && !was_quoted => {
                    in_quotes = true;
                    was_quoted = true;
                }
                (',', false) => {
                    out.push(std::mem::take(&mut field));
                    was_quoted = false;
                }
                (c, _) => field.push(c),
            }
        }
        if in_quotes {
            return Err(Error::Input {
                context: format!("{source}: line {number}"),
                message: "unterminated quoted field".into(),
            });
        }
        out.push(field);
        Ok(out)
    };
    let header = split(head, 1)?;
    let mut rows = Vec::new();
    for (i, line) in lines {
        let row = split(line, i + 1)?;
        if row.len() != header.len() {
            return Err(Error::config(
                format!("{source}: line {}", i + 1),
                format!("{} fields", row.len()),
                format!("{} fields, as in the header", header.len()),
            ));
        }
        rows.push(row);
    }
    Ok(Table { header, rows })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_round_trip_with_quotes() {
        let fields = vec![
            "a".to_string(),
            "{\"k\": 1, \"j\": 2}".into(),
            String::new(),
            "x\"y".into(),
        ];
        let line = csv_line(&fields);
        let t = parse_csv(&format!("h1,h2,h3,h4\n{line}"), "t.csv").unwrap();
        assert_eq!(t.rows[0], fields);
        let e = parse_csv("a,b\n1,2,3\n", "t.csv").unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("3 fields"), "{e}");
    }

    /// A key unset with `null` matches a stored scene without it; any other
    /// difference, a missing key with a value included, is named by its path.
    #[test]
    fn null_and_absent_keys_are_the_same_scene() {
        let stored = serde_json::json!({"particles": {"count": 10, "shape": {"kind": "sphere"}}});
        let swept = serde_json::json!({"particles": {"count": 10, "fill_height": null,
            "shape": {"kind": "sphere"}}});
        assert_eq!(first_difference(&stored, &swept, ""), None);
        assert_eq!(first_difference(&swept, &stored, ""), None);
        let other = serde_json::json!({"particles": {"count": 10, "fill_height": 0.3,
            "shape": {"kind": "sphere"}}});
        assert_eq!(
            first_difference(&stored, &other, "").as_deref(),
            Some("particles.fill_height")
        );
        let recount = serde_json::json!({"particles": {"count": 11, "shape": {"kind": "sphere"}}});
        assert_eq!(
            first_difference(&stored, &recount, "").as_deref(),
            Some("particles.count")
        );
    }

    #[test]
    fn shell_quoting() {
        assert_eq!(
            shell_quote("hopper.orifice_diameter=0.02"),
            "hopper.orifice_diameter=0.02"
        );
        assert_eq!(shell_quote("a b"), "'a b'");
        assert_eq!(shell_quote("it's"), "'it'\\''s'");
    }
}
