//! The GPU engine: the whole time step in WGSL (wgpu 30), mirroring the f64 CPU reference
//! ([`crate::cpu`]) kernel for kernel, in f32 with integer-anchored positions.
//!
//! - [`layout`]: Pod mirrors of `shaders/common/types.wgsl`.
//! - [`shaders`]: WGSL sources, module assembly, scene specialisation.
//! - [`pipelines`]: the binding table, explicit layouts, pipelines.
//! - [`anchor`]: positions as integer quanta plus an f32 remainder (the precision scheme).

pub mod anchor;
pub mod layout;
pub mod pipelines;
pub mod shaders;
