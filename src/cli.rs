//! Command line: argument parsing and dispatch only; no physics here.

use crate::config::contact_cases::{self, CaseKind, ContactCase};
use crate::contact::geometry::SolverSettings;
use crate::contact::walls::{cylinder_contact, plane_contact};
use crate::contact::{pair_contact, ContactGeometry, OverlapDefinition};
use crate::error::{Error, Result};
use crate::gpu::probe::contact_geometries;
use crate::gpu::{list_adapters, GpuContext, GpuOptions};
use clap::{Parser, Subcommand, ValueEnum};
use serde_json::{json, Value};
use std::path::PathBuf;

#[derive(Parser, Debug)]
#[command(
    name = "ellipdem",
    version,
    about = "DEM of ellipsoids flowing out of hoppers, on the GPU and an f64 CPU reference"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum OverlapArg {
    Projected,
    #[value(name = "deepest_distance")]
    DeepestDistance,
}

impl From<OverlapArg> for OverlapDefinition {
    fn from(o: OverlapArg) -> Self {
        match o {
            OverlapArg::Projected => OverlapDefinition::Projected,
            OverlapArg::DeepestDistance => OverlapDefinition::DeepestDistance,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ContactBackend {
    /// The f64 CPU reference.
    Cpu,
    /// The WGSL contact kernel (f32): a hardware adapter if present, else the software adapter.
    Gpu,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Contact geometry of the cases in FILE.json, as JSON on stdout (for cross-checks
    /// against outside references).
    Contact {
        file: PathBuf,
        /// Normal overlap definition (SPEC §2).
        #[arg(long, value_enum, default_value = "projected")]
        overlap: OverlapArg,
        #[arg(long, value_enum, default_value = "cpu")]
        backend: ContactBackend,
    },
    /// Lists the GPU adapters (name, backend, device type, key limits); the first is the one
    /// `--backend gpu` takes. `WGPU_BACKEND` restricts the backends searched.
    Adapters,
}

pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Contact {
            file,
            overlap,
            backend,
        } => {
            let text = std::fs::read_to_string(&file).map_err(|e| Error::io(&file, e))?;
            let cases = contact_cases::parse(&text)?;
            let settings = SolverSettings::REFERENCE;
            let geometries: Vec<ContactGeometry> = match backend {
                ContactBackend::Cpu => cases
                    .iter()
                    .map(|c| evaluate_case(c, overlap.into(), &settings))
                    .collect(),
                ContactBackend::Gpu => {
                    let context = GpuContext::new()?;
                    eprintln!("{}", context.report());
                    contact_geometries(
                        &context,
                        &cases,
                        overlap.into(),
                        &settings,
                        &GpuOptions::default(),
                    )?
                }
            };
            let results: Vec<Value> = cases
                .iter()
                .zip(&geometries)
                .map(|(c, g)| case_result(c, g))
                .collect();
            println!(
                "{}",
                serde_json::to_string_pretty(&json!({ "results": results })).unwrap_or_default()
            );
            Ok(())
        }
        Command::Adapters => {
            let adapters = list_adapters();
            if adapters.is_empty() {
                println!("no GPU adapters found");
            }
            for a in adapters {
                println!(
                    "{}{} ({}, {}, driver {} {})\n    max_storage_buffer_binding_size {} B, \
                     max_buffer_size {} B, max_storage_buffers_per_shader_stage {}, \
                     max_compute_workgroups_per_dimension {}, max_compute_invocations_per_workgroup {}",
                    if a.preferred { "* " } else { "  " },
                    a.name,
                    a.backend,
                    a.device_type,
                    a.driver,
                    a.driver_info,
                    a.max_storage_buffer_binding_size,
                    a.max_buffer_size,
                    a.max_storage_buffers_per_shader_stage,
                    a.max_compute_workgroups_per_dimension,
                    a.max_compute_invocations_per_workgroup
                );
            }
            Ok(())
        }
    }
}

/// Contact geometry of one case on the CPU reference.
pub fn evaluate_case(
    case: &ContactCase,
    overlap: OverlapDefinition,
    settings: &SolverSettings,
) -> ContactGeometry {
    let i = &case.body_i;
    match &case.kind {
        CaseKind::Pair(j) => {
            pair_contact(
                &i.shape, &i.pose, &j.shape, &j.pose, None, overlap, settings,
            )
            .0
        }
        CaseKind::Plane(plane) => plane_contact(&i.shape, &i.pose, plane),
        CaseKind::Cylinder(cyl) => {
            cylinder_contact(&i.shape, &i.pose, cyl, None, overlap, settings).0
        }
    }
}

fn case_result(case: &ContactCase, g: &ContactGeometry) -> Value {
    let v = |d: glam::DVec3| json!([d.x, d.y, d.z]);
    if g.in_contact {
        json!({
            "id": case.id, "contact": true, "delta": g.overlap, "normal": v(g.normal),
            "contact_point": v(g.point), "ci": v(g.deepest_i), "cj": v(g.deepest_j),
            "r_star": g.reduced_radius, "iterations": g.iterations, "converged": g.converged,
        })
    } else {
        json!({
            "id": case.id, "contact": false, "delta": 0.0, "normal": null, "contact_point": null,
            "ci": null, "cj": null, "r_star": null, "iterations": g.iterations, "converged": g.converged,
        })
    }
}
