//! Observers: they see read-back [`crate::engine::Snapshot`]s and discharge events,
//! never an engine's internals.

pub mod bed;
pub mod discharge;
