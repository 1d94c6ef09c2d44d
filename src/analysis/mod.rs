//! Observers: they see read-back [`crate::engine::Snapshot`]s and discharge events,
//! never an engine's internals.

pub mod bed;
pub mod beverloo;
pub mod discharge;
pub mod fields;
pub mod fitting;
pub mod orifice;
pub mod replicates;
pub mod wall_stress;
pub mod zones;

use crate::engine::{PairLoad, Snapshot, WallLoad};

/// Which part of the run an observation comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    Fill,
    /// Once, when the bed has settled and before the orifice opens.
    Settled,
    Discharge,
}

/// What an observer is shown after each host interval: read-back state only.
pub struct Observation<'a> {
    pub stage: Stage,
    /// Simulated time since the start of the run (s).
    pub time: f64,
    /// Time since the orifice opened (s); `None` during the fill.
    pub discharge_time: Option<f64>,
    pub snapshot: &'a Snapshot,
    /// Contact forces on walls, read back only when some observer asks for them.
    pub wall_loads: Option<&'a [WallLoad]>,
    /// Particle contacts, read back only when some observer asks for them.
    pub pair_loads: Option<&'a [PairLoad]>,
}

/// Observers see [`Observation`]s, never the engine. Their state is checkpointed
/// with the run (`save`/`load`), and `finish` writes their outputs and returns what
/// goes into `summary.json` under `analysis.<name>`.
pub trait Observer {
    /// Key in `summary.json` and in checkpoints.
    fn name(&self) -> &'static str;
    /// Accumulated state, for checkpoints.
    fn save(&self) -> serde_json::Value {
        serde_json::Value::Null
    }
    /// Restores what `save` returned.
    fn load(&mut self, _state: &serde_json::Value) -> crate::error::Result<()> {
        Ok(())
    }
    /// Writes output files into `out_dir`; returns the summary entry.
    fn finish(&mut self, _out_dir: &std::path::Path) -> crate::error::Result<serde_json::Value> {
        Ok(serde_json::Value::Null)
    }
    /// Whether this observer needs wall loads (they cost a read-back on the GPU).
    fn needs_wall_loads(&self) -> bool {
        false
    }
    fn needs_pair_loads(&self) -> bool {
        false
    }
    fn observe(&mut self, observation: &Observation);
}

/// The free-surface height below which an `empty` run's measuring window closes
/// (`crate::run::empty_window_floor`), or `None` for a steady run, whose window stays
/// open to the end.
pub(crate) fn empty_mode_floor(scene: &crate::scene::Scene) -> Option<f64> {
    (scene.config.discharge_mode == crate::config::scene::DischargeMode::Empty)
        .then(|| crate::run::empty_window_floor(scene))
}

/// The measuring-window gate of the time-averaging observers: `Some(t)`, the time
/// since the orifice opened, when `o` falls in the window (from `measure_from`, until
/// an empty run's free surface falls below `empty_floor`, which closes the window for
/// good through `closed`), `None` otherwise.
pub(crate) fn in_measuring_window(
    o: &Observation,
    measure_from: f64,
    empty_floor: Option<f64>,
    shape: &crate::shape::Ellipsoid,
    hopper_radius: f64,
    closed: &mut bool,
) -> Option<f64> {
    let t = o.discharge_time.unwrap_or(0.0);
    if *closed || t < measure_from - 1e-9 {
        return None;
    }
    if let Some(floor) = empty_floor {
        let surface = bed::surface_height(
            o.snapshot,
            shape,
            hopper_radius,
            crate::scene::PACKING_ESTIMATE,
        );
        if surface < floor {
            *closed = true;
            return None;
        }
    }
    Some(t)
}

/// A number for `summary.json`: `null` where it is not finite (JSON has no NaN).
pub(crate) fn finite_or_null(x: f64) -> serde_json::Value {
    if x.is_finite() {
        serde_json::json!(x)
    } else {
        serde_json::Value::Null
    }
}

/// An observer's checkpointed state back from what its `save` wrote (serde), with an
/// error naming the observer when the checkpoint does not match.
pub(crate) fn restore_state<T: serde::de::DeserializeOwned>(
    observer: &str,
    state: &serde_json::Value,
) -> crate::error::Result<T> {
    serde_json::from_value(state.clone()).map_err(|e| crate::error::Error::Input {
        context: format!("checkpoint observer {observer}"),
        message: e.to_string(),
    })
}

/// The observers every hopper run carries: the time-averaged (r, z) fields with the
/// flow zones (`flow_fields`), the wall stress with its Janssen fit (`wall_stress`)
/// and the profiles across the orifice (`orifice`).
pub fn standard_observers(scene: &crate::scene::Scene) -> Vec<Box<dyn Observer>> {
    vec![
        Box::new(fields::FlowFields::new(fields::FieldParams::from_scene(
            scene,
        ))),
        Box::new(wall_stress::WallStress::new(
            wall_stress::StressParams::from_scene(scene),
        )),
        Box::new(orifice::OrificeProfiles::new(
            orifice::OrificeParams::from_scene(scene),
        )),
    ]
}
