//! Writers: discharge time series (CSV), ParaView snapshots (VTU + PVD), checkpoints;
//! and the reader of settled beds from other codes.

pub mod bed;
pub mod checkpoint;
pub mod csv;
pub mod vtk;
