//! Every pipeline module as the engine assembles it parses and validates with naga, and then
//! specialises with the engine's override constants, with no GPU (vello-style). The sphere
//! variant is checked to contain no deepest-point Newton code at all.

use ellipdem::contact::geometry::SolverSettings;
use ellipdem::contact::OverlapDefinition;
use ellipdem::gpu::anchor::Quantum;
use ellipdem::gpu::shaders::{kernel_source, Kernel, ShapeVariant, Specialization};
use ellipdem::gpu::GpuOptions;
use ellipdem::shape::Ellipsoid;
use wgpu::naga;

const VARIANTS: [ShapeVariant; 2] = [ShapeVariant::Spheres, ShapeVariant::Ellipsoids];

fn kernels() -> impl Iterator<Item = Kernel> {
    Kernel::ENGINE.into_iter().chain([Kernel::ContactProbe])
}

/// The engine's specialisation of a scene with every feature: rolling friction and all wall kinds.
fn specialization(variant: ShapeVariant) -> Specialization {
    let shape = match variant {
        ShapeVariant::Spheres => Ellipsoid::sphere(0.001),
        ShapeVariant::Ellipsoids => Ellipsoid::spheroid(0.002, 2.0),
    };
    let base = GpuOptions::default().specialization(
        &[shape],
        Quantum::for_diameter(0.002),
        OverlapDefinition::Projected,
        &SolverSettings::REFERENCE,
    );
    assert_eq!(base.variant, variant);
    Specialization {
        neighbour_capacity: 24,
        has_rolling: true,
        has_plane: true,
        has_cylinder: true,
        has_plate: true,
        ..base
    }
}

fn module(kernel: Kernel, variant: ShapeVariant) -> naga::Module {
    let src = kernel_source(kernel, variant);
    naga::front::wgsl::parse_str(&src)
        .unwrap_or_else(|e| panic!("{kernel:?} {variant:?}: {}", e.emit_to_string(&src)))
}

#[test]
fn every_pipeline_parses_validates_and_specialises() {
    for variant in VARIANTS {
        let constants: naga::back::PipelineConstants = specialization(variant)
            .constants()
            .into_iter()
            .map(|(k, v)| (k.to_string(), v))
            .collect();
        for kernel in kernels() {
            let src = kernel_source(kernel, variant);
            let m = module(kernel, variant);
            let info = naga::valid::Validator::new(
                naga::valid::ValidationFlags::all(),
                naga::valid::Capabilities::empty(),
            )
            .validate(&m)
            .unwrap_or_else(|e| panic!("{kernel:?} {variant:?}: {}", e.emit_to_string(&src)));
            assert!(
                m.entry_points
                    .iter()
                    .any(|e| e.name == kernel.entry_point()),
                "{kernel:?} lacks entry point {}",
                kernel.entry_point()
            );
            naga::back::pipeline_constants::process_overrides(
                &m,
                &info,
                Some((naga::ShaderStage::Compute, kernel.entry_point())),
                &constants,
            )
            .unwrap_or_else(|e| panic!("{kernel:?} {variant:?}: overrides: {e}"));
        }
    }
}

/// The deepest-point solver's functions (deepest_point.wgsl) and the sampled rim search built on
/// the nearest-point iteration (rim.wgsl).
const NEWTON_FUNCTIONS: [&str; 6] = [
    "deepest_point",
    "newton_lagrange",
    "cold_deepest_point",
    "minimize_quadratic_on_unit_sphere",
    "nearest_surface_point",
    "sampled_rim_contacts",
];

fn function_names(m: &naga::Module) -> Vec<String> {
    m.functions
        .iter()
        .filter_map(|(_, f)| f.name.clone())
        .collect()
}

/// docs/PHYSICS.md §2: a sphere-only scene never runs the Newton solver. Its pipelines are assembled
/// without it, so no function of the solver, hence no call to one, exists in their modules;
/// the ellipsoid variant has them (so this test would notice a change of assembly).
#[test]
fn sphere_pipelines_have_no_newton_path() {
    for kernel in [
        Kernel::PairContacts,
        Kernel::WallContacts,
        Kernel::ContactProbe,
    ] {
        let spheres = function_names(&module(kernel, ShapeVariant::Spheres));
        let ellipsoids = function_names(&module(kernel, ShapeVariant::Ellipsoids));
        for f in NEWTON_FUNCTIONS {
            assert!(
                !spheres.iter().any(|n| n == f),
                "{kernel:?} sphere variant contains `{f}`"
            );
            assert!(
                ellipsoids.iter().any(|n| n == f),
                "{kernel:?} ellipsoid variant lacks `{f}`"
            );
        }
        let src = kernel_source(kernel, ShapeVariant::Spheres);
        for f in NEWTON_FUNCTIONS {
            assert!(
                !src.contains(&format!("{f}(")),
                "{kernel:?} sphere source mentions `{f}`"
            );
        }
    }
}

/// Bindings that view one buffer under two names (shaders/common/bindings.wgsl: a build carries
/// the pair histories through the memory of the loads). No entry point may use both names of a
/// pair, so that no kernel reads memory through one name that it writes through the other, and
/// no compiler that takes distinct bindings as distinct memory can be misled.
/// With ellipsoids the histories borrow the contact records and the warm starts the loads; a
/// sphere scene has neither contact records nor warm starts, so its histories borrow the loads
/// and `warm_scratch` is the placeholder `pair_contact` (gpu::GpuEngine::bind).
fn aliased_bindings(variant: ShapeVariant) -> [(&'static str, &'static str); 2] {
    match variant {
        ShapeVariant::Ellipsoids => [
            ("pair_contact", "pair_scratch"),
            ("pair_force", "warm_scratch"),
        ],
        ShapeVariant::Spheres => [
            ("pair_force", "pair_scratch"),
            ("pair_contact", "warm_scratch"),
        ],
    }
}

#[test]
fn no_kernel_uses_both_names_of_an_aliased_buffer() {
    for variant in VARIANTS {
        let mut seen = [[false; 2]; 2];
        for kernel in kernels() {
            let m = module(kernel, variant);
            let info = naga::valid::Validator::new(
                naga::valid::ValidationFlags::all(),
                naga::valid::Capabilities::empty(),
            )
            .validate(&m)
            .unwrap();
            for (index, entry) in m.entry_points.iter().enumerate() {
                let uses = info.get_entry_point(index);
                let used = |name: &str| {
                    m.global_variables.iter().any(|(handle, var)| {
                        var.name.as_deref() == Some(name) && !uses[handle].is_empty()
                    })
                };
                for (k, (a, b)) in aliased_bindings(variant).iter().enumerate() {
                    let (ua, ub) = (used(a), used(b));
                    assert!(
                        !(ua && ub),
                        "{kernel:?} {variant:?}: `{}` uses both `{a}` and `{b}`",
                        entry.name
                    );
                    seen[k][0] |= ua;
                    seen[k][1] |= ub;
                }
            }
        }
        // Each name is used somewhere, so the test looks at the real bindings.
        assert_eq!(
            seen,
            [[true; 2]; 2],
            "{variant:?}: {:?}",
            aliased_bindings(variant)
        );
    }
}
