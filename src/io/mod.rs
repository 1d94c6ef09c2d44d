//! Writers: discharge time series (CSV), ParaView snapshots (VTU + PVD), checkpoints.

pub mod checkpoint;
pub mod csv;
pub mod vtk;
