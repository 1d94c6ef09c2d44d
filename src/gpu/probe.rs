//! Contact geometry of independent cases through the WGSL kernels (`shaders/probe.wgsl` calls
//! the same `pair_geometry`, `plane_geometry` and `cylinder_geometry` as the engine): for
//! `ellipdem contact FILE.json --backend gpu` and the geometry cross-checks.
//!
//! Each case is posed as the engine would pose it: positions split into anchors and remainders,
//! geometry solved relative to the centre of body i in f32, and the results moved back to world
//! coordinates in f64 by adding that centre.

use super::anchor::{dvec3, quat4, Quantum};
use super::device::GpuContext;
use super::layout::*;
use super::pipelines::{bind_group_layout, compute_pipeline, PROBE_BINDINGS};
use super::shaders::{Kernel, Specialization};
use super::{body_record, wall_record, GpuOptions};
use crate::config::contact_cases::{CaseKind, ContactCase};
use crate::contact::geometry::SolverSettings;
use crate::contact::law::PairParams;
use crate::contact::{ContactGeometry, OverlapDefinition};
use crate::engine::{Wall as SceneWall, WallSpec};
use crate::error::Result;
use crate::shape::Pose;
use glam::DVec3;

fn pose_record(quantum: &Quantum, pose: &Pose) -> super::layout::Pose {
    let (anchor, offset) = quantum.split_vec(pose.center);
    super::layout::Pose {
        anchor,
        offset,
        orientation: quat4(pose.orientation.normalize()),
    }
}

const NO_PARAMS: PairParams = PairParams {
    effective_modulus: 0.0,
    sliding_friction: 0.0,
    rolling_friction: 0.0,
    normal_damping: 0.0,
    tangential_damping: 0.0,
    poisson_ratio: 0.0,
};

/// Geometry of every case on the GPU, in the CPU's types (world coordinates, f64).
pub fn contact_geometries(
    context: &GpuContext,
    cases: &[ContactCase],
    overlap: OverlapDefinition,
    settings: &SolverSettings,
    options: &GpuOptions,
) -> Result<Vec<ContactGeometry>> {
    if cases.is_empty() {
        return Ok(Vec::new());
    }
    let mut shapes = Vec::new();
    for c in cases {
        shapes.push(c.body_i.shape);
        if let CaseKind::Pair(j) = &c.kind {
            shapes.push(j.shape);
        }
    }
    let largest = shapes
        .iter()
        .map(|s| s.bounding_radius())
        .fold(0.0, f64::max);
    let quantum = Quantum::for_diameter(2.0 * largest);
    for c in cases {
        quantum.check_range("body_i.center", c.body_i.pose.center)?;
    }
    let records: Vec<ProbeCase> = cases
        .iter()
        .map(|c| {
            let body_i = body_record(&quantum, &c.body_i.shape, 1.0);
            let pose_i = pose_record(&quantum, &c.body_i.pose);
            let mut record = ProbeCase {
                body_i,
                body_j: body_i,
                pose_i,
                pose_j: pose_i,
                ..ProbeCase::default()
            };
            let wall = |w: SceneWall| {
                wall_record(
                    &quantum,
                    &WallSpec {
                        wall: w,
                        params: NO_PARAMS,
                    },
                )
            };
            match &c.kind {
                CaseKind::Pair(j) => {
                    record.kind = PROBE_PAIR;
                    record.body_j = body_record(&quantum, &j.shape, 1.0);
                    record.pose_j = pose_record(&quantum, &j.pose);
                }
                CaseKind::Plane(p) => {
                    record.kind = PROBE_PLANE;
                    record.wall = wall(SceneWall::Plane(*p));
                }
                CaseKind::Cylinder(cyl) => {
                    record.kind = PROBE_CYLINDER;
                    record.wall = wall(SceneWall::Cylinder(*cyl));
                }
            }
            record
        })
        .collect();
    // The probe has plane and cylinder cases; plates are engine-only (their rim search runs
    // through the engine's wall kernel, tests/gpu_kernels.rs).
    let specialization = Specialization {
        has_plane: true,
        has_cylinder: true,
        ..options.specialization(&shapes, quantum, overlap, settings)
    };
    let device = &context.device;
    let group = bind_group_layout(device, PROBE_BINDINGS, 0, "probe");
    let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some("probe"),
        bind_group_layouts: &[Some(&group)],
        immediate_size: 0,
    });
    let pipeline = compute_pipeline(device, &layout, Kernel::ContactProbe, &specialization)?;
    let input = super::buffers::storage(
        device,
        "probe cases",
        std::mem::size_of_val(records.as_slice()) as u64,
    );
    context
        .queue
        .write_buffer(&input, 0, bytemuck::cast_slice(&records));
    let output_bytes = (records.len() * std::mem::size_of::<ContactGeom>()) as u64;
    let output = super::buffers::storage(device, "probe results", output_bytes);
    let bind = device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("probe"),
        layout: &group,
        entries: &[
            wgpu::BindGroupEntry {
                binding: super::pipelines::binding::PROBE_CASES,
                resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                    buffer: &input,
                    offset: 0,
                    size: wgpu::BufferSize::new(std::mem::size_of_val(records.as_slice()) as u64),
                }),
            },
            wgpu::BindGroupEntry {
                binding: super::pipelines::binding::PROBE_RESULTS,
                resource: output.as_entire_binding(),
            },
        ],
    });
    let groups = super::passes::workgroups(
        records.len() as u64,
        options.workgroup_size,
        context.limits.max_compute_workgroups_per_dimension,
    );
    super::passes::submit_one_dispatch(context, "probe", &pipeline, &bind, groups);
    let results: Vec<ContactGeom> =
        super::buffers::read_pod(context, &output, records.len(), None)?;
    Ok(cases
        .iter()
        .zip(&results)
        .map(|(c, g)| geometry_in_world(c.body_i.pose.center, g))
        .collect())
}

/// A GPU result (relative to the centre of i, f32) in the CPU's type (world, f64).
pub fn geometry_in_world(center: DVec3, g: &ContactGeom) -> ContactGeometry {
    let in_contact = g.solve[3] != 0;
    if !in_contact {
        return ContactGeometry::none(g.solve[0], g.solve[1] != 0);
    }
    ContactGeometry {
        in_contact,
        normal: dvec3(g.normal_overlap),
        overlap: g.normal_overlap[3] as f64,
        point: center + dvec3(g.point_radius),
        deepest_i: center + dvec3(g.deepest_i),
        deepest_j: center + dvec3(g.deepest_j),
        reduced_radius: g.point_radius[3] as f64,
        iterations: g.solve[0],
        converged: g.solve[1] != 0,
        cold_start: g.solve[2] != 0,
    }
}
