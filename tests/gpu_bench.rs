//! What `ellipdem bench` relies on for the GPU engine (never its timings): stage profiling runs
//! real steps that leave the physics untouched, the device memory count covers the buffers, and
//! the sphere paths compared by `--specialisation` compute the same contacts by the stated code.

mod common;
mod gpu_support;

use ellipdem::bench::{bench_setup, gpu_bench_row, BenchScene, BenchShape};
use ellipdem::engine::Engine;
use ellipdem::gpu::layout::{Body, PairContact, PairForce, PairState, PairWarm, Particle};
use ellipdem::gpu::{GpuEngine, GpuOptions, SpherePath};
use std::mem::size_of;

/// Profiled steps (each stage in its own timestamped pass) are the same steps: a run with a
/// profile in the middle ends bit for bit where an unprofiled one does, and the profile names
/// every stage with a time.
#[test]
fn profiling_leaves_the_physics_untouched() {
    let Some(ctx) = gpu_support::context() else {
        return;
    };
    let setup = bench_setup(BenchShape::OblateAr05, 301, BenchScene::Discharge, 7);
    let mut plain = GpuEngine::new(&setup, ctx.clone(), GpuOptions::default()).unwrap();
    let mut profiled = GpuEngine::new(&setup, ctx.clone(), GpuOptions::default()).unwrap();
    plain.advance(30).unwrap();
    profiled.advance(10).unwrap();
    let profile = profiled.profile_stages(10).unwrap();
    profiled.advance(10).unwrap();
    assert_eq!(profiled.step_count(), 30);
    assert_eq!(plain.snapshot().unwrap(), profiled.snapshot().unwrap());
    assert_eq!(plain.solver_stats(), profiled.solver_stats());
    match profile {
        Some(p) => {
            let names: Vec<&str> = p.seconds_per_step.iter().map(|(n, _)| *n).collect();
            assert_eq!(
                names,
                [
                    "integrate",
                    "hash",
                    "pair_search",
                    "pair_contacts",
                    "wall_contacts",
                    "gather"
                ]
            );
            assert!(p.seconds_per_step.iter().all(|(_, s)| *s > 0.0), "{p:?}");
        }
        None => assert!(!ctx.has_timestamps()),
    }
}

/// A bench row reports the device memory of every buffer: at least the per-particle records
/// (particle, body), the neighbour slots, the pair records (one per owned pair: half the
/// slots) with their forces, contacts, histories and warm starts, and the counts the row shows.
#[test]
fn bench_row_counts_the_device_buffers() {
    let Some(ctx) = gpu_support::context() else {
        return;
    };
    let n = 301;
    let row = gpu_bench_row(
        &ctx,
        &GpuOptions::default(),
        BenchShape::ProlateAr2,
        BenchScene::Bed,
        n,
        2,
        20,
    )
    .unwrap();
    let setup = bench_setup(BenchShape::ProlateAr2, n, BenchScene::Bed, 7);
    let shapes: Vec<_> = setup.particles.iter().map(|p| p.shape).collect();
    let skin = ellipdem::cpu::default_skin(&setup);
    let capacity = ellipdem::gpu::default_neighbour_capacity(&shapes, skin) as usize;
    let floor = size_of::<Particle>()
        + size_of::<Body>()
        + capacity * 4
        + capacity.div_ceil(2)
            * (size_of::<PairForce>()
                + size_of::<PairContact>()
                + size_of::<PairState>()
                + size_of::<PairWarm>());
    eprintln!(
        "{} B per particle (records and neighbour slots alone: {floor} B)",
        row.memory_bytes_per_particle
    );
    assert!(
        row.memory_bytes_per_particle >= floor as f64
            && row.memory_bytes_per_particle < 2.0 * floor as f64,
        "{row:?}"
    );
    assert!(row.contacts_per_particle > 5.0, "{row:?}");
    let stages = row.stages.as_object().unwrap();
    assert!(stages.contains_key("observers"));
    // The traffic model is fed with this row's lists: the pair kernel reads each owned entry's
    // partner record and body (half the list entries), and the lists hold the contacts.
    let candidates = row.candidates_per_particle.unwrap();
    assert!(candidates > row.contacts_per_particle, "{row:?}");
    let traffic = row.traffic.as_ref().unwrap();
    let pairs = traffic
        .iter()
        .find(|k| k.kernel == "pair_contacts")
        .unwrap();
    let partner = 0.5 * candidates * (size_of::<Particle>() + size_of::<Body>()) as f64;
    assert!(
        (pairs.partner_read - partner).abs() < 1e-9 * partner,
        "{pairs:?}"
    );
    for kernel in ["kick_drift", "gather_kick", "wall_contacts", "list_build"] {
        assert!(
            traffic.iter().any(|k| k.kernel == kernel),
            "{kernel}: {traffic:?}"
        );
    }
    // A walled scene: kick_drift, rebuild_decide, the pairs, the walls and gather_kick have work
    // between builds; the nine build kernels are recorded as empty indirect dispatches then.
    let d = row.dispatches.unwrap();
    assert_eq!((d.recorded, d.between_builds), (14, 5), "{d:?}");
}

/// The three sphere paths of `--specialisation` compute the same contacts: after a few steps of
/// the sphere bed, contact forces through the general pipelines equal those of the sphere
/// pipelines (the same closed forms, reached by a run-time branch instead of by assembly), and
/// through Newton (every sphere solved as an ellipsoid) they agree to the f32 geometry bound of
/// tests/gpu_kernels.rs (12 eps size/delta relative: 1e-3 at these 1e-5 m overlaps of 5 mm
/// spheres; 1e-3 of the largest force taken). Only the Newton path runs the solver.
#[test]
fn sphere_paths_agree_and_only_newton_solves() {
    let Some(ctx) = gpu_support::context() else {
        return;
    };
    let setup = bench_setup(BenchShape::Sphere, 301, BenchScene::Bed, 7);
    let run = |path: SpherePath| {
        let options = GpuOptions {
            sphere_path: path,
            ..GpuOptions::default()
        };
        let mut e = GpuEngine::new(&setup, ctx.clone(), options).unwrap();
        e.advance(20).unwrap();
        let forces = e.contact_forces().unwrap().0;
        (forces, e.solver_stats(), e.specialization().variant)
    };
    let (special, s_stats, s_variant) = run(SpherePath::Specialised);
    let (general, g_stats, g_variant) = run(SpherePath::General);
    let (newton, n_stats, _) = run(SpherePath::Newton);
    use ellipdem::gpu::shaders::ShapeVariant;
    assert_eq!(s_variant, ShapeVariant::Spheres);
    assert_eq!(g_variant, ShapeVariant::Ellipsoids);
    assert_eq!(s_stats.solves, 0);
    assert_eq!(
        g_stats.solves, 0,
        "the general path still takes the closed forms"
    );
    assert!(n_stats.solves > 1000, "{n_stats:?}");
    let largest = special.iter().map(|f| f.length()).fold(0.0, f64::max);
    let worst = |other: &[glam::DVec3]| {
        special
            .iter()
            .zip(other)
            .map(|(a, b)| (*a - *b).length())
            .fold(0.0, f64::max)
            / largest
    };
    let (wg, wn) = (worst(&general), worst(&newton));
    eprintln!("force gaps: general {wg:.2e}, newton {wn:.2e} of the largest force");
    assert!(wg < 1e-6, "{wg:e}");
    assert!(wn < 1e-3, "{wn:e}");
}
