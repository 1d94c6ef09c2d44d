//! Scene files (JSON): the schema, its defaults with units and reasons, and
//! validation into typed structs. Every error names the field path, the bad value
//! and the allowed range; unknown keys are errors with a did-you-mean.
//!
//! | key | unit | default | meaning |
//! |---|---|---|---|
//! | `name` | - | file stem | label in outputs |
//! | `hopper.diameter` | m | required | inner diameter `D` of the cylinder |
//! | `hopper.orifice_diameter` | m | required | central orifice `D0`, in (0, D) |
//! | `hopper.wall_height` | m | 3 x bed height | height of the cylinder wall (contact region) |
//! | `hopper.sink_depth` | m | 2 d_v | depth below the plate where discharged particles are counted |
//! | `particles.count` | - | - | number of particles (or `fill_height`) |
//! | `particles.fill_height` | m | - | fill until the settled bed reaches this height (or `count`) |
//! | `particles.shape` | - | required | `{"kind": "sphere", "diameter"}`, `{"kind": "spheroid", "aspect_ratio", "equivalent_diameter"}`, `{"kind": "ellipsoid", "semi_axes"}` |
//! | `particles.density` | kg/m^3 | 2500 | glass beads, as the paper's group uses |
//! | `material.youngs_modulus` | Pa | 1e7 | the reduced modulus of the Yu group's hopper studies (flow is insensitive to E at this stiffness; docs/VALIDATION.md §7) |
//! | `material.poisson_ratio` | - | 0.29 | as above |
//! | `material.sliding_friction` | - | 0.4 | Coulomb `mu_s` |
//! | `material.rolling_friction` | m | 5e-5 | lever arm `mu_r` (0.5% of a 10 mm particle) |
//! | `material.restitution` | - | - | coefficient of restitution, calibrated to `c_n` (docs/VALIDATION.md §2) |
//! | `material.normal_damping` | - | 0.3 | `c_n`, fraction of critical (the paper's value; e = 0.42 with clipping); give this or `restitution` |
//! | `material.tangential_damping` | - | 0.3 | `c_t` |
//! | `wall_material.*` | | as `material` | particle–wall properties (docs/PHYSICS.md §3) |
//! | `contact.overlap` | - | `projected` | or `deepest_distance` (the paper's) |
//! | `contact.newton_tolerance` | - | 1e-12 | relative step tolerance of the deepest-point Newton |
//! | `contact.max_newton_iterations` | - | 30 | Newton cap before the exact cold solve |
//! | `contact.skin` | m | 0.2 d_v | neighbour-list skin of both engines: lists are rebuilt when a particle has moved half of it (docs/ENGINES.md); it changes speed and memory, never results |
//! | `time.dt` | s | `"auto"` | time step, or `"auto"` = `dt_fraction` x Rayleigh time |
//! | `time.dt_fraction` | - | 0.2 | of the Rayleigh time (EDEM's auto step; docs/VALIDATION.md §4), in (0, 0.5] |
//! | `time.dt_radius` | - | `equivalent` | the particle length in the Rayleigh time: `equivalent` (d_v/2), `semi_axis` (a_min) or `curvature` (a_min^2/a_max, the earlier default); chosen by docs/VALIDATION.md §4 |
//! | `time.gravity` | m/s^2 | 9.81 | magnitude, along -z |
//! | `fill.seed` | - | 1 | seed of insertion positions and orientations (ChaCha8) |
//! | `fill.settle_kinetic_energy` | J | 1e-4 m g d_v | kinetic energy per particle below which the bed counts as settled |
//! | `fill.max_time` | s | 10 | simulated fill time after which the fill fails with an error |
//! | `discharge.mode` | - | `steady` | `steady` recycles discharged particles to the top, `empty` removes them |
//! | `discharge.duration` | s | 2 | simulated discharge time |
//! | `discharge.measure_from` | s | 0.5 | start of the steady window, after the orifice opens |
//! | `discharge.jam_time` | s | 0.3 | no discharge for this long (with particles left) means jammed |
//! | `output.dir` | path | `out` | output folder (`--out` overrides) |
//! | `output.every` | s | 0.01 | discharge.csv row interval (also the host's recycling interval) |
//! | `output.snapshot_every` | s | 0.1 | VTU snapshot interval (0 = none) |
//! | `output.checkpoint_every` | s | 0.1 | checkpoint interval (0 = only at the end) |
//! | `gpu.contact_capacity` | - | from the shapes | candidate partners per particle on the GPU engine; by default `gpu::default_neighbour_capacity` (with the default skin 20 for spheres, 30 at AR 0.5, 35 at AR 2, 121 at AR 5: the candidates a list build keeps in a dense random packing, twice over); set it only when a run stops with a neighbour-list overflow that names a larger value |
//! | `gpu.pair_records` | - | from the shapes | pair records per particle in the GPU engine's pool (one per owned candidate pair); by default `gpu::default_pair_records` (9 for spheres, ~24 at AR 2: 1.5 times a dense packing's mean, every list full up to 1024 particles); set it only when a run stops with a pair-record overflow that names a larger value |
//! | `gpu.wall_slots` | - | from the walls | wall contact slots in the GPU engine's pool, for the whole scene (the particles near a wall at a list build take one per plane or cylinder, three per plate); by default `gpu::wall_pool::default_wall_slots` (what a dense packing puts near each wall inside the domain, every slot up to 1024 particles); set it only when a run stops with a wall-slot overflow that names a larger value |

use super::json::{join, show};
use crate::contact::material::RayleighRadius;
use crate::contact::OverlapDefinition;
use crate::error::{Error, Result};
use serde_json::{Map, Value};

/// Particle shape as given in the scene.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ShapeConfig {
    Sphere {
        diameter: f64,
    },
    Spheroid {
        aspect_ratio: f64,
        equivalent_diameter: f64,
    },
    Ellipsoid {
        semi_axes: [f64; 3],
    },
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Amount {
    Count(usize),
    FillHeight(f64),
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Damping {
    Restitution(f64),
    NormalDamping(f64),
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MaterialConfig {
    pub youngs_modulus: f64,
    pub poisson_ratio: f64,
    pub sliding_friction: f64,
    pub rolling_friction: f64,
    pub damping: Damping,
    pub tangential_damping: f64,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TimeStep {
    Auto,
    Fixed(f64),
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DischargeMode {
    Steady,
    Empty,
}

#[derive(Clone, Debug, PartialEq)]
pub struct SceneConfig {
    pub name: String,
    pub hopper_diameter: f64,
    pub orifice_diameter: f64,
    pub wall_height: Option<f64>,
    pub sink_depth: Option<f64>,
    pub amount: Amount,
    pub shape: ShapeConfig,
    pub density: f64,
    pub material: MaterialConfig,
    pub wall_material: MaterialConfig,
    pub overlap: OverlapDefinition,
    pub newton_tolerance: f64,
    /// Both engines' neighbour skin (m); `None`: `cpu::DEFAULT_SKIN_FRACTION` of d_v.
    pub skin: Option<f64>,
    pub max_newton_iterations: u32,
    pub dt: TimeStep,
    pub dt_fraction: f64,
    pub dt_radius: RayleighRadius,
    pub gravity: f64,
    pub seed: u64,
    pub settle_kinetic_energy: Option<f64>,
    pub fill_max_time: f64,
    pub discharge_mode: DischargeMode,
    pub discharge_duration: f64,
    pub measure_from: f64,
    pub jam_time: f64,
    pub output_dir: String,
    pub output_every: f64,
    pub snapshot_every: f64,
    pub checkpoint_every: f64,
    /// `None`: derived from the shapes by the GPU engine.
    pub contact_capacity: Option<u32>,
    /// `None`: derived from the shapes by the GPU engine.
    pub pair_records: Option<u32>,
    /// `None`: derived from the walls by the GPU engine.
    pub wall_slots: Option<u64>,
    /// The JSON the config came from (after `--set` overrides), for the summary echo
    /// and checkpoints.
    pub source: Value,
}

/// The embedded default scene (`configs/default.json`).
pub const DEFAULT_SCENE: &str = include_str!("../../configs/default.json");

const TOP_KEYS: &[&str] = &[
    "name",
    "description",
    "hopper",
    "particles",
    "material",
    "wall_material",
    "contact",
    "time",
    "fill",
    "discharge",
    "output",
    "gpu",
];
const HOPPER_KEYS: &[&str] = &["diameter", "orifice_diameter", "wall_height", "sink_depth"];
const PARTICLE_KEYS: &[&str] = &["count", "fill_height", "shape", "density"];
const SHAPE_KEYS: &[&str] = &[
    "kind",
    "diameter",
    "aspect_ratio",
    "equivalent_diameter",
    "semi_axes",
];
const MATERIAL_KEYS: &[&str] = &[
    "youngs_modulus",
    "poisson_ratio",
    "sliding_friction",
    "rolling_friction",
    "restitution",
    "normal_damping",
    "tangential_damping",
];
const CONTACT_KEYS: &[&str] = &[
    "overlap",
    "newton_tolerance",
    "max_newton_iterations",
    "skin",
];
const TIME_KEYS: &[&str] = &["dt", "dt_fraction", "dt_radius", "gravity"];
const FILL_KEYS: &[&str] = &["seed", "settle_kinetic_energy", "max_time"];
const DISCHARGE_KEYS: &[&str] = &["mode", "duration", "measure_from", "jam_time"];
const OUTPUT_KEYS: &[&str] = &["dir", "every", "snapshot_every", "checkpoint_every"];
const GPU_KEYS: &[&str] = &["contact_capacity", "pair_records", "wall_slots"];

/// Levenshtein distance, for did-you-mean.
fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut cur = vec![i + 1; b.len() + 1];
        for (j, cb) in b.iter().enumerate() {
            cur[j + 1] = (prev[j] + usize::from(ca != *cb))
                .min(prev[j + 1] + 1)
                .min(cur[j] + 1);
        }
        prev = cur;
    }
    prev[b.len()]
}

fn suggestion<'k>(key: &str, allowed: &[&'k str]) -> Option<&'k str> {
    allowed
        .iter()
        .map(|k| (edit_distance(key, k), *k))
        .filter(|(d, k)| *d <= 3.max(k.len() / 3) || k.contains(key) || key.contains(k))
        .min_by_key(|(d, _)| *d)
        .map(|(_, k)| k)
}

/// An object section with unknown-key checking.
struct Section<'a> {
    path: String,
    map: &'a Map<String, Value>,
}

impl<'a> Section<'a> {
    fn new(path: &str, value: &'a Value, allowed: &[&str]) -> Result<Self> {
        let map = value
            .as_object()
            .ok_or_else(|| Error::config(path, show(value), "a JSON object"))?;
        for key in map.keys() {
            if !allowed.contains(&key.as_str()) {
                let hint = match suggestion(key, allowed) {
                    Some(s) => format!(" (did you mean `{}`?)", join(path, s)),
                    None => String::new(),
                };
                return Err(Error::config(
                    join(path, key),
                    "an unknown key",
                    format!("one of {}{hint}", allowed.join(", ")),
                ));
            }
        }
        Ok(Self {
            path: path.to_string(),
            map,
        })
    }

    fn optional(root: &'a Map<String, Value>, key: &str, allowed: &[&str]) -> Result<Option<Self>> {
        match root.get(key) {
            None | Some(Value::Null) => Ok(None),
            Some(v) => Self::new(key, v, allowed).map(Some),
        }
    }

    fn field(&self, key: &str) -> String {
        join(&self.path, key)
    }

    fn get(&self, key: &str) -> Option<&'a Value> {
        self.map.get(key).filter(|v| !v.is_null())
    }

    /// A number in a range. `lo_open`/`hi_open` make the bounds exclusive.
    fn number(&self, key: &str, default: Option<f64>, range: Range) -> Result<f64> {
        let field = self.field(key);
        let Some(v) = self.get(key) else {
            return default.ok_or_else(|| Error::config(&field, "missing", range.describe()));
        };
        let x = v
            .as_f64()
            .filter(|x| x.is_finite())
            .ok_or_else(|| Error::config(&field, show(v), range.describe()))?;
        if !range.contains(x) {
            return Err(Error::config(&field, x, range.describe()));
        }
        Ok(x)
    }

    fn integer(&self, key: &str, default: u64, lo: u64, hi: u64, unit: &str) -> Result<u64> {
        let field = self.field(key);
        let Some(v) = self.get(key) else {
            return Ok(default);
        };
        let allowed = format!("a whole number{unit} in [{lo}, {hi}]");
        let x = v
            .as_u64()
            .ok_or_else(|| Error::config(&field, show(v), &allowed))?;
        if x < lo || x > hi {
            return Err(Error::config(&field, x, allowed));
        }
        Ok(x)
    }

    fn string(&self, key: &str, default: &str, choices: &[&str]) -> Result<String> {
        let field = self.field(key);
        let Some(v) = self.get(key) else {
            return Ok(default.to_string());
        };
        let s = v.as_str().ok_or_else(|| {
            Error::config(
                &field,
                show(v),
                format!("one of \"{}\"", choices.join("\", \"")),
            )
        })?;
        if !choices.is_empty() && !choices.contains(&s) {
            return Err(Error::config(
                &field,
                format!("\"{s}\""),
                format!("one of \"{}\"", choices.join("\", \"")),
            ));
        }
        Ok(s.to_string())
    }
}

/// An interval with a unit, for validation messages like `a length (m) in (0, 0.3)`.
#[derive(Clone, Copy, Debug)]
pub struct Range {
    pub lo: f64,
    pub hi: f64,
    pub lo_open: bool,
    pub hi_open: bool,
    pub what: &'static str,
}

impl Range {
    pub const fn new(what: &'static str, lo: f64, lo_open: bool, hi: f64, hi_open: bool) -> Self {
        Self {
            lo,
            hi,
            lo_open,
            hi_open,
            what,
        }
    }
    pub const fn positive(what: &'static str) -> Self {
        Self::new(what, 0.0, true, f64::INFINITY, true)
    }
    pub fn contains(&self, x: f64) -> bool {
        let above = if self.lo_open {
            x > self.lo
        } else {
            x >= self.lo
        };
        let below = if self.hi_open {
            x < self.hi
        } else {
            x <= self.hi
        };
        above && below
    }
    pub fn describe(&self) -> String {
        let hi = if self.hi.is_infinite() {
            "inf".to_string()
        } else {
            format!("{}", self.hi)
        };
        format!(
            "{} in {}{}, {}{}",
            self.what,
            if self.lo_open { "(" } else { "[" },
            self.lo,
            hi,
            if self.hi_open { ")" } else { "]" }
        )
    }
}

fn material(
    section: Option<Section>,
    path: &str,
    base: Option<&MaterialConfig>,
) -> Result<MaterialConfig> {
    let dflt = MaterialConfig {
        youngs_modulus: 1e7,
        poisson_ratio: 0.29,
        sliding_friction: 0.4,
        rolling_friction: 5e-5,
        damping: Damping::NormalDamping(0.3),
        tangential_damping: 0.3,
    };
    let base = base.copied().unwrap_or(dflt);
    let Some(s) = section else {
        return Ok(base);
    };
    let restitution = s.get("restitution");
    let normal_damping = s.get("normal_damping");
    let damping = match (restitution, normal_damping) {
        (Some(_), Some(_)) => {
            return Err(Error::config(
                join(path, "restitution"),
                "given together with normal_damping",
                "either restitution or normal_damping, not both",
            ))
        }
        (Some(_), None) => Damping::Restitution(s.number(
            "restitution",
            None,
            Range::new(
                "a coefficient",
                crate::contact::material::MIN_CALIBRATED_RESTITUTION,
                false,
                1.0,
                false,
            ),
        )?),
        (None, Some(_)) => Damping::NormalDamping(s.number(
            "normal_damping",
            None,
            Range::new("a fraction of critical damping", 0.0, false, 10.0, false),
        )?),
        (None, None) => base.damping,
    };
    Ok(MaterialConfig {
        youngs_modulus: s.number(
            "youngs_modulus",
            Some(base.youngs_modulus),
            Range::new("a modulus (Pa)", 1e3, false, 1e13, false),
        )?,
        poisson_ratio: s.number(
            "poisson_ratio",
            Some(base.poisson_ratio),
            Range::new("a ratio", 0.0, false, 0.5, true),
        )?,
        sliding_friction: s.number(
            "sliding_friction",
            Some(base.sliding_friction),
            Range::new("a coefficient", 0.0, false, 10.0, false),
        )?,
        rolling_friction: s.number(
            "rolling_friction",
            Some(base.rolling_friction),
            Range::new("a lever arm (m)", 0.0, false, 1.0, false),
        )?,
        damping,
        tangential_damping: s.number(
            "tangential_damping",
            Some(base.tangential_damping),
            Range::new("a coefficient", 0.0, false, 10.0, false),
        )?,
    })
}

fn shape(value: &Value) -> Result<ShapeConfig> {
    let s = Section::new("particles.shape", value, SHAPE_KEYS)?;
    let kind = s.string("kind", "", &["sphere", "spheroid", "ellipsoid"])?;
    let len = Range::new("a length (m)", 1e-6, false, 1.0, false);
    let check_only = |allowed: &[&str]| -> Result<()> {
        for key in s.map.keys() {
            if key != "kind" && !allowed.contains(&key.as_str()) {
                return Err(Error::config(
                    s.field(key),
                    "not used by this shape kind",
                    format!("for kind \"{kind}\": {}", allowed.join(", ")),
                ));
            }
        }
        Ok(())
    };
    match kind.as_str() {
        "sphere" => {
            check_only(&["diameter"])?;
            Ok(ShapeConfig::Sphere {
                diameter: s.number("diameter", None, len)?,
            })
        }
        "spheroid" => {
            check_only(&["aspect_ratio", "equivalent_diameter"])?;
            Ok(ShapeConfig::Spheroid {
                aspect_ratio: s.number(
                    "aspect_ratio",
                    None,
                    Range::new("an aspect ratio (polar/equatorial)", 0.2, false, 5.0, false),
                )?,
                equivalent_diameter: s.number("equivalent_diameter", None, len)?,
            })
        }
        "ellipsoid" => {
            check_only(&["semi_axes"])?;
            let field = s.field("semi_axes");
            let v = s
                .get("semi_axes")
                .ok_or_else(|| Error::config(&field, "missing", "[a1, a2, a3] in m"))?;
            let arr = v
                .as_array()
                .filter(|a| a.len() == 3)
                .ok_or_else(|| Error::config(&field, show(v), "[a1, a2, a3]: three lengths (m)"))?;
            let mut axes = [0.0; 3];
            for (k, x) in arr.iter().enumerate() {
                let f = format!("{field}[{k}]");
                let a = x
                    .as_f64()
                    .ok_or_else(|| Error::config(&f, show(x), len.describe()))?;
                if !len.contains(a) {
                    return Err(Error::config(&f, a, len.describe()));
                }
                axes[k] = a;
            }
            let ratio = axes.iter().cloned().fold(0.0, f64::max)
                / axes.iter().cloned().fold(f64::MAX, f64::min);
            if ratio > 5.0 {
                return Err(Error::config(
                    &field,
                    format!("{axes:?} (axis ratio {ratio:.3})"),
                    "largest/smallest semi-axis ratio in [1, 5] (the solver's validated range)",
                ));
            }
            Ok(ShapeConfig::Ellipsoid { semi_axes: axes })
        }
        _ => unreachable!("string() checked the choices"),
    }
}

impl ShapeConfig {
    pub fn ellipsoid(&self) -> crate::shape::Ellipsoid {
        use crate::shape::Ellipsoid;
        match *self {
            ShapeConfig::Sphere { diameter } => Ellipsoid::sphere(0.5 * diameter),
            ShapeConfig::Spheroid {
                aspect_ratio,
                equivalent_diameter,
            } => Ellipsoid::spheroid(equivalent_diameter, aspect_ratio),
            ShapeConfig::Ellipsoid { semi_axes } => {
                Ellipsoid::new(glam::DVec3::from_array(semi_axes))
            }
        }
    }
}

/// Parses a scene from JSON text, applying `overrides` (`path=value`) first.
pub fn parse(text: &str, default_name: &str, overrides: &[String]) -> Result<SceneConfig> {
    let mut root: Value = serde_json::from_str(text).map_err(|e| Error::Input {
        context: "scene file".into(),
        message: format!("malformed JSON: {e}"),
    })?;
    for o in overrides {
        apply_override(&mut root, o)?;
    }
    from_value(root, default_name)
}

/// `--set a.b.c=value`: the value is read as JSON when it parses, else as a string.
pub fn apply_override(root: &mut Value, assignment: &str) -> Result<()> {
    let (path, raw) = assignment.split_once('=').ok_or_else(|| {
        Error::config(
            "--set",
            format!("\"{assignment}\""),
            "path=value, e.g. hopper.orifice_diameter=0.05",
        )
    })?;
    let value: Value = serde_json::from_str(raw).unwrap_or_else(|_| Value::String(raw.to_string()));
    let keys: Vec<&str> = path.split('.').collect();
    if keys.iter().any(|k| k.is_empty()) {
        return Err(Error::config(
            "--set",
            format!("\"{assignment}\""),
            "a dotted key path like time.dt",
        ));
    }
    let mut node = root;
    for (depth, key) in keys.iter().enumerate() {
        let here = keys[..depth].join(".");
        let obj = node.as_object_mut().ok_or_else(|| {
            Error::config(
                if here.is_empty() {
                    "--set".to_string()
                } else {
                    here.clone()
                },
                "not an object",
                "an object to set keys in",
            )
        })?;
        if depth + 1 == keys.len() {
            obj.insert(key.to_string(), value);
            return Ok(());
        }
        node = obj
            .entry(key.to_string())
            .or_insert_with(|| Value::Object(Map::new()));
    }
    Ok(())
}

pub fn from_value(root: Value, default_name: &str) -> Result<SceneConfig> {
    let top = Section::new("", &root, TOP_KEYS)?;
    let top_map = top.map;
    let name = top.string("name", default_name, &[])?;

    let hopper_value = top.get("hopper").ok_or_else(|| {
        Error::config(
            "hopper",
            "missing",
            "an object with diameter and orifice_diameter (m)",
        )
    })?;
    let hopper = Section::new("hopper", hopper_value, HOPPER_KEYS)?;
    let hopper_diameter = hopper.number(
        "diameter",
        None,
        Range::new("a length (m)", 1e-4, false, 100.0, false),
    )?;
    let orifice_diameter = hopper.number(
        "orifice_diameter",
        None,
        Range::new(
            "a length (m) below hopper.diameter",
            0.0,
            true,
            hopper_diameter,
            true,
        ),
    )?;
    let wall_height = match hopper.get("wall_height") {
        Some(_) => Some(hopper.number("wall_height", None, Range::positive("a length (m)"))?),
        None => None,
    };
    let sink_depth = match hopper.get("sink_depth") {
        Some(_) => Some(hopper.number("sink_depth", None, Range::positive("a length (m)"))?),
        None => None,
    };

    let particles_value = top.get("particles").ok_or_else(|| {
        Error::config(
            "particles",
            "missing",
            "an object with shape and count or fill_height",
        )
    })?;
    let particles = Section::new("particles", particles_value, PARTICLE_KEYS)?;
    let shape =
        shape(particles.get("shape").ok_or_else(|| {
            Error::config("particles.shape", "missing", "a shape object with kind")
        })?)?;
    let particle_shape = shape.ellipsoid();
    if 2.0 * particle_shape.bounding_radius() >= 0.5 * hopper_diameter {
        return Err(Error::config(
            "particles.shape",
            format!(
                "a particle {:.4} m long",
                2.0 * particle_shape.bounding_radius()
            ),
            format!(
                "particles shorter than half the hopper diameter ({} m)",
                0.5 * hopper_diameter
            ),
        ));
    }
    let width = 2.0 * particle_shape.semi_axes.min_element();
    if orifice_diameter <= width {
        return Err(Error::config(
            "hopper.orifice_diameter",
            orifice_diameter,
            format!(
                "a length above the particles' smallest width {width:.4} m: a smaller orifice can pass nothing \
                 (and a particle centred over it would bear on the whole rim at once)"
            ),
        ));
    }
    let amount = match (particles.get("count"), particles.get("fill_height")) {
        (Some(_), Some(_)) => {
            return Err(Error::config(
                "particles.count",
                "given together with fill_height",
                "either count or fill_height, not both",
            ))
        }
        (Some(_), None) => {
            Amount::Count(particles.integer("count", 0, 1, 50_000_000, "")? as usize)
        }
        (None, Some(_)) => Amount::FillHeight(particles.number(
            "fill_height",
            None,
            Range::positive("a height (m)"),
        )?),
        (None, None) => {
            return Err(Error::config(
                "particles.count",
                "missing",
                "a particle count, or particles.fill_height (m)",
            ))
        }
    };
    let density = particles.number(
        "density",
        Some(2500.0),
        Range::new("a density (kg/m^3)", 1.0, false, 1e5, false),
    )?;

    let material_section = Section::optional(top_map, "material", MATERIAL_KEYS)?;
    let material = material(material_section, "material", None)?;
    let wall_section = Section::optional(top_map, "wall_material", MATERIAL_KEYS)?;
    let wall_material = material_fn_wall(wall_section, &material)?;

    let contact = Section::optional(top_map, "contact", CONTACT_KEYS)?;
    let skin = match &contact {
        Some(c) if c.get("skin").is_some() => Some(c.number(
            "skin",
            None,
            Range::new("a length (m)", 0.0, false, 1.0, false),
        )?),
        _ => None,
    };
    let (overlap, newton_tolerance, max_newton_iterations) = match contact {
        None => (OverlapDefinition::Projected, 1e-12, 30),
        Some(c) => (
            OverlapDefinition::parse(&c.string(
                "overlap",
                "projected",
                &["projected", "deepest_distance"],
            )?)
            .unwrap_or_default(),
            c.number(
                "newton_tolerance",
                Some(1e-12),
                Range::new("a relative tolerance", 1e-15, false, 1e-2, false),
            )?,
            c.integer("max_newton_iterations", 30, 1, 1000, "")? as u32,
        ),
    };

    let time = Section::optional(top_map, "time", TIME_KEYS)?;
    let (dt, dt_fraction, dt_radius, gravity) = match time {
        None => (TimeStep::Auto, 0.2, RayleighRadius::default(), 9.81),
        Some(t) => {
            let dt = match t.get("dt") {
                None => TimeStep::Auto,
                Some(Value::String(s)) if s == "auto" => TimeStep::Auto,
                Some(v) if v.is_number() => TimeStep::Fixed(t.number(
                    "dt",
                    None,
                    Range::positive("a time step (s), or \"auto\""),
                )?),
                Some(v) => {
                    return Err(Error::config(
                        "time.dt",
                        show(v),
                        "a time step (s) > 0, or \"auto\"",
                    ))
                }
            };
            (
                dt,
                t.number(
                    "dt_fraction",
                    Some(0.2),
                    Range::new("a fraction of the Rayleigh time", 0.0, true, 0.5, false),
                )?,
                RayleighRadius::parse(&t.string(
                    "dt_radius",
                    RayleighRadius::default().name(),
                    &RayleighRadius::NAMES,
                )?)
                .unwrap_or_default(),
                t.number(
                    "gravity",
                    Some(9.81),
                    Range::new("an acceleration (m/s^2)", 0.0, false, 1e3, false),
                )?,
            )
        }
    };

    let fill = Section::optional(top_map, "fill", FILL_KEYS)?;
    let (seed, settle_kinetic_energy, fill_max_time) = match fill {
        None => (1, None, 10.0),
        Some(f) => (
            f.integer("seed", 1, 0, u64::MAX, "")?,
            match f.get("settle_kinetic_energy") {
                Some(_) => Some(f.number(
                    "settle_kinetic_energy",
                    None,
                    Range::positive("an energy per particle (J)"),
                )?),
                None => None,
            },
            f.number(
                "max_time",
                Some(10.0),
                Range::positive("a simulated time (s)"),
            )?,
        ),
    };

    let discharge = Section::optional(top_map, "discharge", DISCHARGE_KEYS)?;
    let (discharge_mode, discharge_duration, measure_from, jam_time) = match discharge {
        None => (DischargeMode::Steady, 2.0, 0.5, 0.3),
        Some(d) => {
            let mode = match d.string("mode", "steady", &["steady", "empty"])?.as_str() {
                "empty" => DischargeMode::Empty,
                _ => DischargeMode::Steady,
            };
            let duration = d.number(
                "duration",
                Some(2.0),
                Range::positive("a simulated time (s)"),
            )?;
            let measure_from = d.number(
                "measure_from",
                Some(0.5f64.min(0.25 * duration)),
                Range::new(
                    "a time (s) after the orifice opens, below discharge.duration",
                    0.0,
                    false,
                    duration,
                    true,
                ),
            )?;
            let jam_time = d.number(
                "jam_time",
                Some(0.3),
                Range::positive("a simulated time (s)"),
            )?;
            (mode, duration, measure_from, jam_time)
        }
    };

    let output = Section::optional(top_map, "output", OUTPUT_KEYS)?;
    let (output_dir, output_every, snapshot_every, checkpoint_every) = match output {
        None => ("out".to_string(), 0.01, 0.1, 0.1),
        Some(o) => (
            o.string("dir", "out", &[])?,
            o.number("every", Some(0.01), Range::positive("an interval (s)"))?,
            o.number(
                "snapshot_every",
                Some(0.1),
                Range::new(
                    "an interval (s), 0 for none",
                    0.0,
                    false,
                    f64::INFINITY,
                    true,
                ),
            )?,
            o.number(
                "checkpoint_every",
                Some(0.1),
                Range::new(
                    "an interval (s), 0 for the end only",
                    0.0,
                    false,
                    f64::INFINITY,
                    true,
                ),
            )?,
        ),
    };
    let gpu = Section::optional(top_map, "gpu", GPU_KEYS)?;
    // Absent: the GPU engine derives the capacity from the shapes (spheres need 16, AR 5
    // spheroids ~280), which one fixed default could not serve. The upper bound is the
    // derivation's own cap.
    let contact_capacity = match &gpu {
        Some(g) if g.get("contact_capacity").is_some() => {
            Some(g.integer("contact_capacity", 16, 4, 1024, " of partner slots")? as u32)
        }
        _ => None,
    };
    let pair_records = match &gpu {
        Some(g) if g.get("pair_records").is_some() => {
            Some(g.integer("pair_records", 9, 1, 1024, " of pair records")? as u32)
        }
        _ => None,
    };
    let wall_slots = match gpu {
        Some(g) if g.get("wall_slots").is_some() => {
            Some(g.integer("wall_slots", 1, 1, u32::MAX as u64, " of wall slots")?)
        }
        _ => None,
    };

    Ok(SceneConfig {
        name,
        hopper_diameter,
        orifice_diameter,
        wall_height,
        sink_depth,
        amount,
        shape,
        density,
        material,
        wall_material,
        overlap,
        newton_tolerance,
        max_newton_iterations,
        skin,
        dt,
        dt_fraction,
        dt_radius,
        gravity,
        seed,
        settle_kinetic_energy,
        fill_max_time,
        discharge_mode,
        discharge_duration,
        measure_from,
        jam_time,
        output_dir,
        output_every,
        snapshot_every,
        checkpoint_every,
        contact_capacity,
        pair_records,
        wall_slots,
        source: root,
    })
}

/// Wall material defaults to the particle material, key by key.
fn material_fn_wall(section: Option<Section>, particle: &MaterialConfig) -> Result<MaterialConfig> {
    match section {
        None => Ok(*particle),
        Some(s) => {
            let path = s.path.clone();
            material(Some(s), &path, Some(particle))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_scene_parses() {
        let c = parse(DEFAULT_SCENE, "default", &[]).unwrap();
        assert!(c.orifice_diameter < c.hopper_diameter);
    }

    #[test]
    fn did_you_mean() {
        let err = parse(
            r#"{"hopper": {"diameter": 0.1, "orifice_diamter": 0.02}}"#,
            "x",
            &[],
        )
        .unwrap_err();
        let text = err.to_string();
        assert!(
            text.contains("hopper.orifice_diamter")
                && text.contains("did you mean `hopper.orifice_diameter`"),
            "{text}"
        );
    }

    #[test]
    fn overrides_apply_and_validate() {
        let c = parse(
            DEFAULT_SCENE,
            "d",
            &[
                "hopper.orifice_diameter=0.031".into(),
                "discharge.mode=empty".into(),
            ],
        )
        .unwrap();
        assert_eq!(c.orifice_diameter, 0.031);
        assert_eq!(c.discharge_mode, DischargeMode::Empty);
        let err = parse(DEFAULT_SCENE, "d", &["hopper.orifice_diameter=5".into()]).unwrap_err();
        assert!(err.to_string().contains("hopper.orifice_diameter"), "{err}");
    }
}
