//! Observers: they see read-back [`crate::engine::Snapshot`]s and discharge events,
//! never an engine's internals.

pub mod bed;
pub mod discharge;

use crate::engine::{PairLoad, Snapshot, WallLoad};

/// Which part of the run an observation comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    Fill,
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

/// Observers see [`Observation`]s, never the engine.
pub trait Observer {
    /// Whether this observer needs wall loads (they cost a read-back on the GPU).
    fn needs_wall_loads(&self) -> bool {
        false
    }
    fn needs_pair_loads(&self) -> bool {
        false
    }
    fn observe(&mut self, observation: &Observation);
}
