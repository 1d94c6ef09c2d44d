//! The Rust/WGSL interface, checked without a GPU through naga's reflection: every struct of
//! `shaders/common/types.wgsl` against its `gpu::layout` mirror (size, field names, offsets,
//! both directions), the shared constants, the binding table against `bindings.wgsl` and
//! `probe.wgsl`, and the override names against `Specialization::constants`.

use ellipdem::gpu::layout::*;
use ellipdem::gpu::pipelines::{
    Access, BindingSpec, ENGINE_BINDINGS, PROBE_BINDINGS, REBUILD_BINDINGS,
};
use ellipdem::gpu::shaders::{self, ShapeVariant};
use std::collections::BTreeSet;
use wgpu::naga::{self, front::wgsl, TypeInner};

fn parse(src: &str) -> naga::Module {
    wgsl::parse_str(src).unwrap_or_else(|e| panic!("{}", e.emit_to_string(src)))
}

fn wgsl_struct(module: &naga::Module, name: &str) -> (u32, Vec<(String, u32)>) {
    let (_, ty) = module
        .types
        .iter()
        .find(|(_, t)| t.name.as_deref() == Some(name))
        .unwrap_or_else(|| panic!("WGSL lacks struct {name}"));
    let TypeInner::Struct { members, span } = &ty.inner else {
        panic!("{name} is not a struct")
    };
    (
        *span,
        members
            .iter()
            .map(|m| (m.name.clone().unwrap_or_default(), m.offset))
            .collect(),
    )
}

macro_rules! assert_mirrors {
    ($module:expr, $ty:ident { $($field:ident),+ $(,)? }) => {{
        let (span, wgsl) = wgsl_struct($module, stringify!($ty));
        let rust = [$((stringify!($field).to_string(), std::mem::offset_of!($ty, $field) as u32)),+];
        assert_eq!(span as usize, std::mem::size_of::<$ty>(), "size of {}", stringify!($ty));
        assert_eq!(wgsl, rust.to_vec(), "field names/offsets of {}", stringify!($ty));
    }};
}

#[test]
fn gpu_structs_match_wgsl() {
    let m = &parse(shaders::TYPES_WGSL);
    assert_mirrors!(
        m,
        ContactParams {
            effective_modulus,
            sliding_friction,
            rolling_friction,
            normal_damping,
            tangential_damping,
            poisson_ratio,
            _pad0,
            _pad1
        }
    );
    assert_mirrors!(
        m,
        SimParams {
            gravity_dt,
            grid_origin,
            grid_origin_rem,
            grid_dims,
            sink_quanta,
            sink_rem,
            has_sink,
            n_particles,
            n_walls,
            scan_blocks,
            events_capacity,
            _pad0,
            particle_params
        }
    );
    assert_mirrors!(
        m,
        Body {
            semi_axes,
            inertia_inv_mass,
            radius_quanta,
            radius_rem,
            is_sphere,
            min_semi_axis
        }
    );
    assert_mirrors!(
        m,
        Particle {
            anchor,
            offset,
            velocity,
            orientation,
            momentum,
            momentum_fine,
            force,
            torque,
            in_play,
            generation,
            wall_mask,
            body
        }
    );
    assert_mirrors!(
        m,
        PairState {
            partner,
            tag,
            tangential
        }
    );
    assert_mirrors!(m, PairWarm { warm_i, warm_j });
    assert_mirrors!(
        m,
        PairForce {
            force_on_i,
            overlap,
            torque_on_j,
            contact
        }
    );
    assert_mirrors!(m, OwnLoad { force, torque });
    assert_mirrors!(
        m,
        PairContact {
            lever_i,
            normal,
            reduced_radius
        }
    );
    assert_mirrors!(
        m,
        WallState {
            warm,
            tangential,
            point,
            flags,
            generation
        }
    );
    assert_mirrors!(
        m,
        WallForce {
            force,
            overlap,
            torque,
            lever,
            contact,
            normal,
            reduced_radius
        }
    );
    assert_mirrors!(
        m,
        Wall {
            kind,
            slots,
            aligned_axis,
            _pad0,
            anchor,
            anchor_rem,
            direction,
            radius_quanta,
            radius_rem,
            radius,
            _pad1,
            params
        }
    );
    assert_mirrors!(
        m,
        ContactGeom {
            normal_overlap,
            point_radius,
            deepest_i,
            deepest_j,
            solve
        }
    );
    assert_mirrors!(
        m,
        Status {
            fail_step,
            fail_particle,
            fail_cause,
            overflow_step,
            overflow_particle,
            overflow_needed,
            solves_lo,
            solves_hi,
            iterations_lo,
            iterations_hi,
            max_iterations,
            not_converged,
            cold_starts,
            rebuild,
            pair_contacts,
            wall_contacts,
            builds,
            records_used,
            records_needed,
            records_peak,
            wall_slots_used,
            wall_slots_needed,
            wall_slots_peak,
            _pad0
        }
    );
    assert_mirrors!(
        m,
        DischargeEvent {
            particle,
            step_lo,
            step_hi,
            kind
        }
    );
    assert_mirrors!(
        m,
        ChunkInfo {
            base_step_lo,
            base_step_hi,
            _pad0,
            _pad1
        }
    );
    assert_mirrors!(
        m,
        StepInfo {
            step,
            initial,
            _pad0,
            _pad1
        }
    );
    assert_mirrors!(
        m,
        Pose {
            anchor,
            offset,
            orientation
        }
    );
    assert_mirrors!(
        m,
        ProbeCase {
            kind,
            _pad0,
            _pad1,
            _pad2,
            body_i,
            body_j,
            pose_i,
            pose_j,
            wall
        }
    );
    // DischargeLog: the Rust struct is the header; the runtime-sized `events` follows it.
    let (_, log) = wgsl_struct(m, "DischargeLog");
    let header: Vec<(String, u32)> = [
        ("count", std::mem::offset_of!(DischargeLog, count)),
        ("_pad0", std::mem::offset_of!(DischargeLog, _pad0)),
        ("_pad1", std::mem::offset_of!(DischargeLog, _pad1)),
        ("_pad2", std::mem::offset_of!(DischargeLog, _pad2)),
        ("events", std::mem::size_of::<DischargeLog>()),
    ]
    .iter()
    .map(|(n, o)| (n.to_string(), *o as u32))
    .collect();
    assert_eq!(log, header);
}

/// The reverse check: a struct added to types.wgsl without a mirror fails here.
#[test]
fn every_wgsl_struct_is_mirrored() {
    let m = parse(shaders::TYPES_WGSL);
    let wgsl: BTreeSet<String> = m
        .types
        .iter()
        .filter(|(_, t)| matches!(t.inner, TypeInner::Struct { .. }))
        .filter_map(|(_, t)| t.name.clone())
        .collect();
    let rust: BTreeSet<String> = MIRRORED_STRUCTS.iter().map(|s| s.to_string()).collect();
    assert_eq!(wgsl, rust);
}

#[test]
fn shared_constants_have_equal_values() {
    let m = parse(shaders::TYPES_WGSL);
    let mut wgsl = Vec::new();
    for (_, c) in m.constants.iter() {
        let name = c.name.clone().unwrap_or_default();
        let value = match m.global_expressions[c.init] {
            naga::Expression::Literal(naga::Literal::U32(v)) => v,
            ref other => panic!("constant {name} is not a u32 literal: {other:?}"),
        };
        wgsl.push((name, value));
    }
    wgsl.sort();
    let mut rust: Vec<(String, u32)> = MIRRORED_CONSTANTS
        .iter()
        .map(|(n, v)| (n.to_string(), *v))
        .collect();
    rust.sort();
    assert_eq!(wgsl, rust);
}

fn check_bindings(src: &str, table: &[BindingSpec]) {
    let m = parse(src);
    let mut seen = BTreeSet::new();
    for (_, g) in m.global_variables.iter() {
        let Some(binding) = &g.binding else { continue };
        let name = g.name.clone().unwrap_or_default();
        let spec = table
            .iter()
            .find(|b| b.name == name)
            .unwrap_or_else(|| panic!("WGSL binding `{name}` is missing from the Rust table"));
        assert_eq!(
            (binding.group, binding.binding),
            (spec.group, spec.binding),
            "group/binding of `{name}`"
        );
        let access = match g.space {
            naga::AddressSpace::Uniform => Access::Uniform,
            naga::AddressSpace::Storage { access }
                if access.contains(naga::StorageAccess::STORE) =>
            {
                Access::ReadWrite
            }
            naga::AddressSpace::Storage { .. } => Access::ReadOnly,
            other => panic!("`{name}` in unexpected space {other:?}"),
        };
        let expected = if spec.access == Access::UniformDynamic {
            Access::Uniform
        } else {
            spec.access
        };
        assert_eq!(access, expected, "access of `{name}`");
        // A storage array of structs has the stride of its element's size rounded to the
        // element's alignment: the packed records (4-byte aligned) must take their size and no
        // more, as the Rust table sizes them (min_size: one element).
        if let TypeInner::Array { base, stride, .. } = m.types[g.ty].inner {
            let storage = matches!(g.space, naga::AddressSpace::Storage { .. });
            if storage && matches!(m.types[base].inner, TypeInner::Struct { .. }) {
                assert_eq!(stride as u64, spec.min_size, "array stride of `{name}`");
            }
        }
        seen.insert(name);
    }
    let table_names: BTreeSet<String> = table.iter().map(|b| b.name.to_string()).collect();
    assert_eq!(
        seen, table_names,
        "bindings declared in WGSL vs the Rust table"
    );
}

#[test]
fn binding_tables_match_wgsl() {
    let engine = [
        shaders::TYPES_WGSL,
        shaders::OVERRIDES_WGSL,
        shaders::BINDINGS_WGSL,
    ]
    .join("\n");
    check_bindings(&engine, ENGINE_BINDINGS);
    let decide = shaders::kernel_source(shaders::Kernel::RebuildDecide, ShapeVariant::Spheres);
    let both: Vec<BindingSpec> = ENGINE_BINDINGS
        .iter()
        .chain(REBUILD_BINDINGS)
        .copied()
        .collect();
    check_bindings(&decide, &both);
    let probe = shaders::kernel_source(shaders::Kernel::ContactProbe, ShapeVariant::Spheres);
    check_bindings(&probe, PROBE_BINDINGS);
}

/// Every override declared in WGSL gets its value from Rust, and Rust sets nothing else.
#[test]
fn override_names_match_the_specialization() {
    let m = parse(&[shaders::TYPES_WGSL, shaders::OVERRIDES_WGSL].join("\n"));
    let wgsl: BTreeSet<String> = m
        .overrides
        .iter()
        .filter_map(|(_, o)| o.name.clone())
        .collect();
    let spec = ellipdem::gpu::GpuOptions::default().specialization(
        &[ellipdem::shape::Ellipsoid::sphere(0.001)],
        ellipdem::gpu::anchor::Quantum::for_diameter(0.002),
        ellipdem::contact::OverlapDefinition::Projected,
        &ellipdem::contact::geometry::SolverSettings::REFERENCE,
    );
    let rust: BTreeSet<String> = spec
        .constants()
        .iter()
        .map(|(n, _)| n.to_string())
        .collect();
    assert_eq!(wgsl, rust);
}
