//! ellipdem: a discrete element method engine for ellipsoidal particles in hoppers,
//! with an f64 CPU reference engine and WGSL GPU kernels implementing one model
//! (docs/PHYSICS.md), validated as docs/VALIDATION.md lists.
//!
//! Data flows one way: [`config`] -> scene -> [`engine::EngineSetup`] -> engine
//! ([`cpu`] or `gpu`) -> observers -> writers.

// `!(x > 0.0)` is deliberate throughout: it is true for NaN, so invalid input and
// failed solves are rejected, which `x <= 0.0` would let through.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod accuracy;
pub mod analysis;
pub mod bench;
pub mod cli;
pub mod config;
pub mod contact;
pub mod cpu;
pub mod engine;
pub mod error;
pub mod gpu;
pub mod io;
pub mod linalg;
pub mod plot;
pub mod run;
pub mod scene;
pub mod shape;
pub mod sweep;

pub use error::{Error, Result};
