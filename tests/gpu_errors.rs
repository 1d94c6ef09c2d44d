//! Errors of the GPU backend: scenes too large for the adapter's limits fail before the run,
//! naming the limit and the largest particle count that fits; an overflowing neighbour list and
//! an unstable time step stop the run with the step, the particle and the remedy; a lost device
//! is a clear error that points to the last checkpoint.

mod common;
mod gpu_support;

use ellipdem::engine::Engine;
use ellipdem::error::Error;
use ellipdem::gpu::buffers::Sizes;
use ellipdem::gpu::{GpuContext, GpuEngine, GpuOptions};
use gpu_support::*;

/// Bytes of one pair record's load (`PairForce`), the buffer the size checks below push past
/// the limits.
const PAIR_LOAD_BYTES: u64 = size_of::<ellipdem::gpu::layout::PairForce>() as u64;

/// No GPU needed: an adapter that offers bindings past 4 GiB (Metal reports its
/// `maxBufferLength`) is held to `u32::MAX` bytes per binding, since the shaders' bounds
/// checks are 32-bit; the error says so and the largest count fits under the cap.
#[test]
fn bindings_are_capped_at_four_gib_whatever_the_adapter_reports() {
    let limits = wgpu::Limits {
        max_storage_buffer_binding_size: 16 << 30,
        max_buffer_size: 32 << 30,
        ..wgpu::Limits::default()
    };
    let sizes = |particles: u64| Sizes {
        particles,
        cells: 4 * particles,
        neighbour_capacity: 20,
        pair_records: 10,
        wall_slots: 5 * particles,
        events_capacity: 2 * particles,
        warm_starts: false,
        body_types: 1,
    };
    // 10 records of 32 B per particle in the largest buffer (the wall loads take 5 x 60 B):
    // 14e6 particles need 4.5 GB.
    let load = PAIR_LOAD_BYTES;
    assert_eq!(load, 32);
    let err = sizes(14_000_000).check(&limits).unwrap_err();
    let text = err.to_string();
    eprintln!("{text}");
    assert!(
        text.contains("capped at u32::MAX") && text.contains("4294967295"),
        "{text}"
    );
    let Error::GpuTooLarge {
        largest_particles, ..
    } = err
    else {
        panic!("{err:?}")
    };
    assert_eq!(largest_particles, u64::from(u32::MAX) / (10 * load));
    assert!(sizes(largest_particles).check(&limits).is_ok());
    // Under the cap nothing changes: the adapter's own figure is the limit.
    assert_eq!(
        ellipdem::gpu::buffers::binding_limit(&wgpu::Limits::default()).1,
        "max_storage_buffer_binding_size"
    );
}

/// No GPU needed: the size check against given limits.
#[test]
fn limits_check_names_the_limit_and_the_largest_count_that_fits() {
    let limits = wgpu::Limits {
        max_storage_buffer_binding_size: 1 << 20,
        ..wgpu::Limits::default()
    };
    let sizes = Sizes {
        particles: 100_001,
        cells: 400_004,
        neighbour_capacity: 20,
        pair_records: 10,
        wall_slots: 500_005,
        events_capacity: 200_002,
        warm_starts: true,
        body_types: 1,
    };
    let err = sizes.check(&limits).unwrap_err();
    let text = err.to_string();
    eprintln!("{text}");
    assert!(
        text.contains("max_storage_buffer_binding_size") && text.contains("1048576"),
        "{text}"
    );
    let largest: u64 = text
        .split("largest particle count that fits is ")
        .nth(1)
        .and_then(|t| t.split_whitespace().next())
        .and_then(|n| n.trim_end_matches(',').parse().ok())
        .unwrap_or_else(|| panic!("{text}"));
    // The largest buffer per particle: the pair loads, 10 records x 32 B (the warm starts take as
    // much, and come later in the list; the wall loads 5 x 60 B); the message names it.
    let load = PAIR_LOAD_BYTES;
    assert_eq!(largest, (1u64 << 20) / (10 * load));
    assert!(text.contains("set by buffer `pair_force`"), "{text}");
    // The same number reaches callers as data (the bench ladder skips such rungs).
    assert!(
        matches!(err, Error::GpuTooLarge { largest_particles, .. } if largest_particles == largest),
        "{err:?}"
    );
    let fits = |n: u64| {
        Sizes {
            particles: n,
            cells: 4 * n,
            events_capacity: 2 * n,
            wall_slots: 5 * n,
            ..sizes
        }
        .check(&limits)
        .is_ok()
    };
    assert!(fits(largest) && !fits(largest + 1));
}

#[test]
fn a_scene_too_large_for_the_adapter_fails_before_the_run() {
    let Some(ctx) = context() else { return };
    let (setup, _) = dense_packing(1, [3, 3, 3], 0.2, 1e8);
    let binding = ctx.limits.max_storage_buffer_binding_size;
    // A capacity that makes the pair-force buffer (32 B per record, one record per two list
    // slots) exceed the binding limit.
    let load = PAIR_LOAD_BYTES;
    let capacity = (2 * (binding / load / 27 + 1)) as u32;
    let err = GpuEngine::new(
        &setup,
        ctx.clone(),
        GpuOptions {
            neighbour_capacity: Some(capacity),
            ..Default::default()
        },
    )
    .err()
    .expect("must not fit");
    let text = err.to_string();
    eprintln!("{text}");
    assert!(
        text.contains("max_storage_buffer_binding_size")
            && text.contains("largest particle count that fits"),
        "{text}"
    );
}

/// The memory estimate made before allocating (gpu::footprint::device_bytes) is what the
/// engine then allocates, to the byte, for spheres and ellipsoids, with and without walls.
#[test]
fn device_memory_estimate_is_what_the_engine_allocates() {
    let Some(ctx) = context() else { return };
    let alignment = ctx.limits.min_uniform_buffer_offset_alignment as u64;
    for (setup, walls) in [
        (dense_packing(3, [3, 3, 3], 0.2, 1e8).0, false),
        (small_hopper(4, 60, 0.02, 0.006, 1e7, 0.0), true),
    ] {
        let options = GpuOptions::default();
        let engine = GpuEngine::new(&setup, ctx.clone(), options).unwrap();
        let sizes = engine.sizes();
        assert_eq!(sizes.particles, setup.particles.len() as u64);
        // Small scenes get a wall slot for every particle and contact a wall can have.
        assert_eq!(
            sizes.wall_slots,
            ellipdem::gpu::wall_pool::full_wall_slots(&setup).max(1)
        );
        assert_eq!(
            sizes.warm_starts,
            setup.particles.iter().any(|p| !p.shape.is_sphere())
        );
        let stride = (std::mem::size_of::<ellipdem::gpu::layout::StepInfo>() as u64)
            .next_multiple_of(alignment);
        let estimate =
            ellipdem::gpu::footprint::device_bytes(sizes, options.steps_per_submit as u64, stride);
        assert_eq!(estimate, engine.device_bytes(), "walls: {walls}");
    }
}

/// The dense packing of the overflow tests run with `options` until it fails: the engine and
/// the error's text (a GPU error).
fn dense_packing_error(
    ctx: std::sync::Arc<GpuContext>,
    options: GpuOptions,
) -> (GpuEngine, usize, String) {
    let (setup, _) = dense_packing(2, [5, 5, 3], 0.2, 1e8);
    let mut gpu = GpuEngine::new(&setup, ctx, options).unwrap();
    let err = gpu.advance(400).unwrap_err();
    let text = err.to_string();
    eprintln!("{text}");
    assert!(matches!(err, Error::Gpu(_)), "{text}");
    (gpu, setup.particles.len(), text)
}

#[test]
fn neighbour_list_overflow_names_the_capacity() {
    let Some(ctx) = context() else { return };
    // The packing compresses into ~6 candidates per particle; a capacity of 2 overflows.
    let options = GpuOptions {
        neighbour_capacity: Some(2),
        ..Default::default()
    };
    let (_, _, text) = dense_packing_error(ctx, options);
    assert!(
        text.contains("overflow")
            && text.contains("more than 2 candidate")
            && text.contains("neighbour_capacity"),
        "{text}"
    );
}

/// `small_hopper` with its plate raised by 1 mm and its cylinder narrowed by 2 mm, so that the
/// lattice's bottom layer and outer ring start near the walls (their bands, with the default
/// skin, reach 3 mm from the walls) without touching them.
fn walls_closed_in(mut setup: ellipdem::engine::EngineSetup) -> ellipdem::engine::EngineSetup {
    use ellipdem::engine::Wall;
    for spec in &mut setup.walls {
        match &mut spec.wall {
            Wall::Cylinder(c) => c.radius -= 0.002,
            Wall::Plate(p) => p.center.z += 0.001,
            Wall::Plane(_) => {}
        }
    }
    setup
}

/// A list build that needs more wall slots than the pool holds stops the run at that step with
/// the count it needed and the key to raise; the engine then refuses read-backs of the wall
/// loads instead of reading past the pool.
#[test]
fn wall_slot_overflow_names_the_pool_and_the_count() {
    let Some(ctx) = context() else { return };
    let setup = walls_closed_in(small_hopper(4, 60, 0.02, 0.006, 1e7, 0.0));
    let options = GpuOptions {
        wall_slots: Some(1),
        ..Default::default()
    };
    let mut gpu = GpuEngine::new(&setup, ctx, options).unwrap();
    let err = gpu.advance(10).unwrap_err();
    let text = err.to_string();
    eprintln!("{text}");
    assert!(
        matches!(err, Error::Gpu(_))
            && text.contains("wall slot overflow at step 0")
            && text.contains("the pool holds 1 ")
            && text.contains("gpu.wall_slots"),
        "{text}"
    );
    assert!(pool_needed(&text) >= 2, "{text}");
    assert!(gpu.wall_loads().is_err());
}

/// The default wall pool (gpu::wall_pool::default_wall_slots) of a hopper larger than the
/// full-pool threshold, against what its builds use while it settles.
#[test]
fn the_default_wall_pool_holds_a_hopper_with_margin() {
    let Some(ctx) = context() else { return };
    let mut setup = walls_closed_in(small_hopper(5, 3000, 0.03, 0.01, 1e7, 0.0));
    setup.sink_height = Some(-0.01);
    let mut gpu = GpuEngine::new(&setup, ctx, GpuOptions::default()).unwrap();
    gpu.advance(200).unwrap();
    let pool = gpu.sizes().wall_slots;
    let full = ellipdem::gpu::wall_pool::full_wall_slots(&setup);
    let peak = gpu.wall_slots_peak() as u64;
    eprintln!(
        "{} particles: {peak} wall slots used at most, pool {pool}, every slot {full}",
        setup.particles.len()
    );
    assert!(
        pool < full / 2,
        "the pool must cost less than half of every slot"
    );
    assert!(
        peak > 0 && 2 * peak <= pool,
        "the pool must hold twice the use"
    );
}

/// A list build that needs more pair records than the pool holds stops the run at that step with
/// the count it needed and the key to raise; the engine then refuses read-backs of the records
/// instead of reading past them.
#[test]
fn pair_record_overflow_names_the_pool_and_the_count() {
    let Some(ctx) = context() else { return };
    let options = GpuOptions {
        pair_records: Some(1),
        ..Default::default()
    };
    let (mut gpu, n, text) = dense_packing_error(ctx, options);
    // The first build that outgrows the pool: the loose start may fit (its builds leave out the
    // pairs separated beyond the orientation margin), the compressing packing does not.
    let step: u64 = text
        .split("pair record overflow at step ")
        .nth(1)
        .and_then(|t| t.split(':').next())
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| panic!("no overflow step in: {text}"));
    assert!(step < 400, "{text}");
    assert!(
        text.contains(&format!("the pool holds {n} (1 per particle"))
            && text.contains("gpu.pair_records"),
        "{text}"
    );
    assert!(pool_needed(&text) >= 2, "{text}");
    assert!(gpu.pair_loads().is_err());
}

/// 2197 prolate AR 2 spheroids, randomly oriented on a cubic lattice of their bounding
/// spheres and thrown at its centre, so that they pack densely with random orientations: the
/// packing whose mean the record pool is sized for (gpu::record_pool).
fn random_prolate_packing() -> ellipdem::engine::EngineSetup {
    use ellipdem::engine::ParticleInit;
    use glam::DVec3;
    let mut rng = common::Rng(11);
    let m = rough_material(1e8);
    let shape = ellipdem::shape::Ellipsoid::spheroid(0.004, 2.0);
    let spacing = 2.0 * shape.bounding_radius() * 1.001;
    let side = 13;
    let centre = DVec3::splat((side - 1) as f64 * 0.5 * spacing);
    let rayleigh =
        ellipdem::contact::material::rayleigh_time(shape.min_radius_of_curvature(), 2500.0, &m);
    let dt = 0.2 * rayleigh;
    // The lattice would close onto its centre in 1000 steps; contacts stop it well before.
    let closing = 1000.0 * dt;
    let mut particles = Vec::new();
    for k in 0..side * side * side {
        let position = DVec3::new(
            (k % side) as f64,
            ((k / side) % side) as f64,
            (k / (side * side)) as f64,
        ) * spacing;
        particles.push(ParticleInit {
            shape,
            density: 2500.0,
            position,
            orientation: rng.rotation(),
            velocity: (centre - position) / closing + rng.unit_vector() * 0.2,
            angular_velocity: rng.unit_vector() * 20.0,
        });
    }
    setup(particles, &m, vec![], DVec3::ZERO, dt)
}

/// The default pool (gpu::default_pair_records) and list capacity
/// (gpu::default_neighbour_capacity) against what dense beds use: the bench's lattice beds of
/// 2000 spheres, oblate AR 0.5 and prolate AR 2 spheroids, and a packing of randomly oriented
/// prolate spheroids thrown together (above the small-scene size, so the pool is the mean
/// bound, below every list full). Each uses at most 80% of the pool, and no list, at any of
/// the checks along the way, holds more than 80% of the capacity.
#[test]
fn the_default_pools_hold_dense_beds_with_margin() {
    let Some(ctx) = context() else { return };
    use ellipdem::bench::{bench_setup, BenchScene, BenchShape};
    let shapes = [
        BenchShape::Sphere,
        BenchShape::OblateAr05,
        BenchShape::ProlateAr2,
    ];
    let beds = shapes.map(|shape| {
        (
            shape.name(),
            bench_setup(shape, 2000, BenchScene::Bed, 7),
            5,
        )
    });
    let random = ("random prolate AR 2", random_prolate_packing(), 800u64);
    for (name, setup, steps) in beds.into_iter().chain([random]) {
        let mut gpu = GpuEngine::new(&setup, ctx.clone(), GpuOptions::default()).unwrap();
        let mut longest = 0u64;
        let mut done = 0;
        while done < steps {
            let chunk = (steps - done).min(100);
            gpu.advance(chunk).unwrap();
            done += chunk;
            let counts = gpu.neighbour_counts().unwrap();
            longest = longest.max(u64::from(counts.into_iter().max().unwrap()));
        }
        let sizes = *gpu.sizes();
        let peak = gpu.pair_records_peak() as u64;
        eprintln!(
            "{}: {peak} records used of {} ({} per particle, every list full {}); longest list \
             {longest} of {}",
            name,
            sizes.records(),
            sizes.pair_records,
            sizes.neighbour_capacity.div_ceil(2),
            sizes.neighbour_capacity
        );
        assert!(sizes.pair_records < sizes.neighbour_capacity.div_ceil(2));
        assert!(peak > 0 && 5 * peak <= 4 * sizes.records(), "{name}");
        assert!(
            longest > 0 && 5 * longest <= 4 * sizes.neighbour_capacity,
            "{name}: {longest} of {}",
            sizes.neighbour_capacity
        );
    }
}

/// As the CPU reference (tests/cpu_engine.rs): a time step far above the critical one stops the
/// run with the step, the particle and the cause instead of producing NaN.
#[test]
fn oversized_time_step_stops_with_a_named_cause() {
    let Some(ctx) = context() else { return };
    let (setup, _) = dense_packing(3, [5, 5, 3], 20.0, 1e8);
    let mut gpu = GpuEngine::new(&setup, ctx, GpuOptions::default()).unwrap();
    let err = gpu.advance(2000).unwrap_err();
    match &err {
        Error::Unstable { cause, .. } => assert!(cause.contains("time step"), "{err}"),
        other => panic!("expected Unstable, got {other}"),
    }
}

#[test]
fn a_lost_device_points_to_the_last_checkpoint() {
    if context().is_none() {
        return;
    }
    // A device of its own: destroying the shared one would break the other tests.
    let ctx = std::sync::Arc::new(GpuContext::new().unwrap());
    let (setup, _) = dense_packing(4, [3, 3, 3], 0.2, 1e8);
    let mut gpu = GpuEngine::new(&setup, ctx.clone(), GpuOptions::default()).unwrap();
    gpu.advance(5).unwrap();
    gpu.snapshot().unwrap();
    ctx.device.destroy();
    let err = gpu.advance(5).unwrap_err();
    let text = err.to_string();
    eprintln!("{text}");
    assert!(
        text.contains("lost") && text.contains("checkpoint") && text.contains("step 5"),
        "{text}"
    );
}

/// The count a pool overflow's message asks for ("... to at least N ...").
fn pool_needed(text: &str) -> u64 {
    text.split("to at least ")
        .nth(1)
        .and_then(|t| t.split_whitespace().next())
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| panic!("no needed count in: {text}"))
}
