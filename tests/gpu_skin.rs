//! The GPU neighbour skin changes speed and memory, never results (docs/ENGINES.md, "GPU
//! neighbour skin"): lists kept between builds, decided on the device, give bitwise the
//! trajectories of lists rebuilt at every step, for any skin, through a discharging hopper
//! whose particles are recycled to the top.

mod common;
mod gpu_support;

use ellipdem::engine::{Engine, EngineSetup};
use ellipdem::gpu::{GpuEngine, GpuOptions, ListRebuild};
use glam::{DQuat, DVec3};
use gpu_support::*;

/// Runs `setup` for `chunks` chunks of `steps`, recycling every discharged particle to a fixed
/// spot above the bed after each chunk (as the hopper job does), and returns every chunk's
/// snapshot, pair loads, wall loads and discharge events, and the engine's list builds. On the
/// way the host changes the scene between steps as a run does: after chunk 1 it removes two
/// particles (parked, as the fill parks them), after chunk 2 it widens the side wall and after
/// chunk 4 the orifice (walls replaced between steps; widening makes no overlap jump).
fn discharge_with_recycling(
    setup: &EngineSetup,
    options: GpuOptions,
    chunks: usize,
    steps: u64,
) -> (Vec<String>, u64, u32, u32) {
    let Some(ctx) = context() else {
        return (Vec::new(), 0, 0, 0);
    };
    let mut engine = GpuEngine::new(setup, ctx, options).unwrap();
    let spot = |k: usize| {
        DVec3::new(
            -0.012 + 0.006 * (k % 5) as f64,
            -0.012 + 0.006 * ((k / 5) % 5) as f64,
            0.05 + 0.006 * (k / 25) as f64,
        )
    };
    let mut record = Vec::new();
    let mut placed = 0;
    let plate = |orifice_radius| {
        ellipdem::engine::Wall::Plate(ellipdem::contact::walls::Plate {
            center: DVec3::ZERO,
            normal: DVec3::Z,
            orifice_radius,
        })
    };
    for chunk in 0..chunks {
        match chunk {
            2 => {
                engine.remove(5).unwrap();
                engine.remove(17).unwrap();
            }
            3 => engine
                .set_wall(
                    0,
                    ellipdem::engine::Wall::Cylinder(ellipdem::contact::walls::Cylinder {
                        axis_point: DVec3::ZERO,
                        axis: DVec3::Z,
                        radius: 0.021,
                    }),
                )
                .unwrap(),
            5 => engine.set_wall(1, plate(0.016)).unwrap(),
            _ => {}
        }
        engine.advance(steps).unwrap();
        let events = engine.take_discharged().unwrap();
        for e in &events {
            // Each recycled particle gets a spot of its own, higher as more are recycled.
            engine
                .place(e.particle, spot(placed), DQuat::IDENTITY)
                .unwrap();
            placed += 1;
        }
        record.push(format!(
            "{:?}\n{:?}\n{:?}\n{:?}",
            engine.snapshot().unwrap(),
            engine.pair_loads().unwrap(),
            engine.wall_loads().unwrap(),
            events
        ));
    }
    (
        record,
        engine.list_builds(),
        engine.pair_records_peak(),
        engine.wall_slots_peak(),
    )
}

fn skin_matches_every_step_builds(setup: &EngineSetup, what: &str) {
    if context().is_none() {
        return;
    }
    let (chunks, steps) = (6, 100);
    let d = setup.particles[0].shape.equivalent_diameter();
    let with = |skin: f64, list_rebuild| GpuOptions {
        skin: Some(skin * d),
        list_rebuild,
        steps_per_submit: 64,
        ..Default::default()
    };
    let (reference, reference_builds, ..) =
        discharge_with_recycling(setup, with(0.2, ListRebuild::EveryStep), chunks, steps);
    // The priming evaluation builds too.
    assert_eq!(reference_builds, chunks as u64 * steps + 1, "{what}");
    let recycled = reference.iter().any(|r| !r.ends_with("[]"));
    assert!(recycled, "{what}: particles must discharge and be recycled");
    for skin in [0.05, 0.2, 0.6] {
        let (skinned, builds, ..) =
            discharge_with_recycling(setup, with(skin, ListRebuild::Skin), chunks, steps);
        eprintln!(
            "{what}: skin {skin} d_v, {builds} list builds in {} steps",
            chunks as u64 * steps
        );
        assert!(
            builds < chunks as u64 * steps / 3,
            "{what}, skin {skin} d_v: the skin must save builds ({builds})"
        );
        for (k, (a, b)) in reference.iter().zip(&skinned).enumerate() {
            assert!(
                a == b,
                "{what}, skin {skin} d_v: chunk {k} differs from lists rebuilt every step"
            );
        }
    }
}

/// Spheroids (AR 0.5-2: the deepest-point Newton with warm starts carried in the histories),
/// falling through a wide orifice of a small hopper, 600 steps.
#[test]
fn skinned_lists_give_the_trajectories_of_every_step_builds_for_spheroids() {
    let mut setup = small_hopper(7, 51, 0.02, 0.015, 1e6, 0.5);
    setup.sink_height = Some(-0.001);
    skin_matches_every_step_builds(&setup, "spheroids");
}

/// The same hopper with spheres (the sphere pipelines).
#[test]
fn skinned_lists_give_the_trajectories_of_every_step_builds_for_spheres() {
    let mut setup = small_hopper(7, 51, 0.02, 0.015, 1e6, 0.5);
    setup.sink_height = Some(-0.001);
    for p in &mut setup.particles {
        p.shape = ellipdem::shape::Ellipsoid::sphere(0.5 * p.shape.equivalent_diameter());
    }
    skin_matches_every_step_builds(&setup, "spheres");
}

/// The pair-record pool's size changes no bit: the spheroid hopper above with every list's
/// records (the default for a small scene) and with a pool just large enough for the most
/// records any build of the run used gives the same chunks.
#[test]
fn a_record_pool_just_large_enough_changes_no_bit() {
    if context().is_none() {
        return;
    }
    let mut setup = small_hopper(7, 51, 0.02, 0.015, 1e6, 0.5);
    setup.sink_height = Some(-0.001);
    let n = setup.particles.len() as u32;
    let options = GpuOptions {
        steps_per_submit: 64,
        ..Default::default()
    };
    let (reference, _, peak, _) = discharge_with_recycling(&setup, options, 6, 100);
    let tight = peak.div_ceil(n);
    let full = ellipdem::gpu::default_neighbour_capacity(
        &setup.particles.iter().map(|p| p.shape).collect::<Vec<_>>(),
        ellipdem::cpu::default_skin(&setup),
    )
    .div_ceil(2);
    eprintln!("peak {peak} pair records for {n} particles: pool of {tight} per particle (every list full: {full})");
    assert!(peak > 0 && tight < full, "the tight pool must be smaller");
    let tight_options = GpuOptions {
        pair_records: Some(tight),
        ..options
    };
    let (tight_run, _, tight_peak, _) = discharge_with_recycling(&setup, tight_options, 6, 100);
    assert_eq!(tight_peak, peak);
    for (k, (a, b)) in reference.iter().zip(&tight_run).enumerate() {
        assert!(
            a == b,
            "chunk {k} differs with a pool of {tight} records per particle"
        );
    }
}

/// The wall pool's size changes no bit (docs/ENGINES.md, "GPU wall slots"): the spheroid hopper
/// above with a slot for every particle at every wall (the default for a small scene) and with
/// a pool just large enough for the most slots any build of the run used gives the same chunks.
#[test]
fn a_wall_pool_just_large_enough_changes_no_bit() {
    if context().is_none() {
        return;
    }
    let mut setup = small_hopper(7, 51, 0.02, 0.015, 1e6, 0.5);
    setup.sink_height = Some(-0.001);
    let options = GpuOptions {
        steps_per_submit: 64,
        ..Default::default()
    };
    let (reference, _, _, peak) = discharge_with_recycling(&setup, options, 6, 100);
    let full = ellipdem::gpu::wall_pool::full_wall_slots(&setup);
    eprintln!(
        "peak {peak} wall slots for {} particles (every slot: {full})",
        setup.particles.len()
    );
    assert!(
        peak > 0 && (peak as u64) < full,
        "the tight pool must be smaller"
    );
    let tight_options = GpuOptions {
        wall_slots: Some(peak as u64),
        ..options
    };
    let (tight_run, _, _, tight_peak) = discharge_with_recycling(&setup, tight_options, 6, 100);
    assert_eq!(tight_peak, peak);
    for (k, (a, b)) in reference.iter().zip(&tight_run).enumerate() {
        assert!(a == b, "chunk {k} differs with a pool of {peak} wall slots");
    }
}
