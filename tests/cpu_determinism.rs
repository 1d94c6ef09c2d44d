//! The CPU engine's neighbour lists, memory order and threads change speed, never a
//! result (docs/ENGINES.md, "CPU engine"): bitwise-equal final states and discharge
//! events for 1, 2 and 4 threads, a shuffled initial memory order, no reordering, and
//! a zero skin (lists rebuilt at every step); a skinned run whose lists are checked
//! against a fresh search at every step; and action equals reaction bitwise.

use ellipdem::bench::{bench_material, lattice_setup, BenchScene};
use ellipdem::config::scene;
use ellipdem::cpu::{CpuEngine, CpuOptions};
use ellipdem::engine::{Discharge, Engine, EngineSetup, EngineState};
use ellipdem::run::{run, Backend, RunOptions, DISCHARGE_CSV};
use ellipdem::shape::Ellipsoid;
use glam::{DQuat, DVec3};
use std::path::{Path, PathBuf};

fn pool(threads: usize) -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
}

/// A discharging lattice hopper whose discharged particles are recycled into a column
/// above the bed every 50 steps, so ids mix, particles are placed and lists rebuilt.
fn discharge_with_recycling(
    setup: &EngineSetup,
    options: CpuOptions,
    steps: u64,
) -> (EngineState, Vec<Discharge>, u64) {
    let mut engine = CpuEngine::with_options(setup, options).unwrap();
    let top = setup
        .particles
        .iter()
        .map(|p| p.position.z)
        .fold(0.0, f64::max);
    let spacing = 2.5 * setup.particles[0].shape.bounding_radius();
    let mut events = Vec::new();
    // Each recycled particle gets a spot of its own, 2 x 2 per layer above the bed's
    // centre (well inside the cylinder).
    let mut spot = 0usize;
    for _ in 0..steps / 50 {
        engine.advance(50).unwrap();
        let out = engine.take_discharged().unwrap();
        for e in &out {
            let (ix, iy, layer) = (spot % 2, (spot / 2) % 2, spot / 4);
            let at = DVec3::new(
                (ix as f64 - 0.5) * spacing,
                (iy as f64 - 0.5) * spacing,
                top + spacing * (2.0 + layer as f64),
            );
            engine
                .place(e.particle, at, DQuat::from_rotation_x(0.3 * spot as f64))
                .unwrap();
            spot += 1;
        }
        events.extend(out);
    }
    (engine.state(), events, engine.list_builds())
}

fn reverse_order(n: usize) -> Vec<u32> {
    // A fixed scramble: odd ids descending, then even ids ascending.
    let mut order: Vec<u32> = (0..n as u32).filter(|i| i % 2 == 1).rev().collect();
    order.extend((0..n as u32).filter(|i| i % 2 == 0));
    order
}

fn check_invariance(shape: Ellipsoid, n: usize, steps: u64) {
    let mut setup = lattice_setup(shape, n, BenchScene::Discharge, &bench_material());
    // Discharged just below the plate, and the bed set moving down, so that particles
    // leave (and are recycled) within a short test.
    let reach = shape.bounding_radius();
    setup.sink_height = Some(-0.2 * reach);
    for p in &mut setup.particles {
        p.velocity = DVec3::new(0.0, 0.0, -0.3);
    }
    let reference =
        pool(2).install(|| discharge_with_recycling(&setup, CpuOptions::default(), steps));
    assert!(
        reference.1.len() >= 5,
        "the test needs discharges to recycle: {} in {steps} steps",
        reference.1.len()
    );
    assert!(reference.2 >= 2, "lists built only {} times", reference.2);
    let variants: Vec<(&str, usize, CpuOptions)> = vec![
        ("1 thread", 1, CpuOptions::default()),
        ("4 threads", 4, CpuOptions::default()),
        (
            "shuffled initial order",
            2,
            CpuOptions {
                initial_order: Some(reverse_order(setup.particles.len())),
                ..CpuOptions::default()
            },
        ),
        (
            "no reordering, shuffled",
            2,
            CpuOptions {
                reorder: false,
                initial_order: Some(reverse_order(setup.particles.len())),
                ..CpuOptions::default()
            },
        ),
        (
            "zero skin (rebuilt every step)",
            2,
            CpuOptions {
                skin: Some(0.0),
                ..CpuOptions::default()
            },
        ),
        (
            "lists checked against a fresh search every step",
            1,
            CpuOptions {
                check_lists: true,
                ..CpuOptions::default()
            },
        ),
    ];
    for (name, threads, options) in variants {
        let zero_skin = options.skin == Some(0.0);
        let (state, events, builds) =
            pool(threads).install(|| discharge_with_recycling(&setup, options, steps));
        assert_eq!(events, reference.1, "{name}: discharge events differ");
        assert!(state == reference.0, "{name}: final state differs");
        if zero_skin {
            assert!(builds > 10 * reference.2, "{name}: {builds} builds");
        }
    }
}

#[test]
fn sphere_hopper_is_bitwise_invariant_to_threads_order_and_skin() {
    check_invariance(Ellipsoid::sphere(0.0025), 500, 1500);
}

/// Prolate spheroids keep deepest-point warm starts in the lists: carried across
/// rebuilds by id, they must give the same iterations and bits.
#[test]
fn spheroid_hopper_is_bitwise_invariant_to_threads_order_and_skin() {
    check_invariance(Ellipsoid::spheroid(0.005, 2.0), 300, 1500);
}

/// Every particle's contact force is the sum of its pair forces, `+f` where it is the
/// lower id and exactly `-f` where it is the higher, in the engine's canonical order
/// (partners of higher id ascending, then partners of lower id ascending): checked bit
/// for bit against the loads the engine reports, in a wall-free, gravity-free cluster.
#[test]
fn action_equals_reaction_bitwise() {
    let mut setup = lattice_setup(
        Ellipsoid::spheroid(0.005, 2.0),
        200,
        BenchScene::Bed,
        &bench_material(),
    );
    setup.walls.clear();
    setup.gravity = DVec3::ZERO;
    setup.sink_height = None;
    // Squeeze the lattice by 1% so neighbours overlap, and give random spins.
    for (k, p) in setup.particles.iter_mut().enumerate() {
        p.position *= 0.99;
        p.orientation = DQuat::from_rotation_z(0.01 * k as f64);
    }
    let mut engine = CpuEngine::new(&setup).unwrap();
    engine.advance(20).unwrap();
    let loads = engine.pair_loads().unwrap();
    assert!(loads.len() > 200, "{} contacts", loads.len());
    let n = setup.particles.len();
    let mut terms: Vec<Vec<(u32, DVec3)>> = vec![Vec::new(); n];
    for l in &loads {
        terms[l.i as usize].push((l.j, l.force_on_i));
        terms[l.j as usize].push((l.i, -l.force_on_i));
    }
    let mut total = DVec3::ZERO;
    for (i, t) in terms.iter_mut().enumerate() {
        t.sort_by_key(|(partner, _)| ((*partner as usize) < i, *partner));
        let sum = t.iter().fold(DVec3::ZERO, |acc, (_, f)| acc + *f);
        assert_eq!(sum, engine.contact_force_on(i), "particle {i}");
        total += engine.contact_force_on(i);
    }
    let scale = loads
        .iter()
        .map(|l| l.force_on_i.length())
        .fold(0.0, f64::max);
    assert!(total.length() < 1e-12 * scale * n as f64);
}

fn out_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("ellipdem-det-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Spheroids filled, settled and discharged with recycling through the whole job.
const JOB: &str = r#"{
  "name": "determinism",
  "hopper": { "diameter": 0.03, "orifice_diameter": 0.015 },
  "particles": { "count": 250, "shape": { "kind": "spheroid", "aspect_ratio": 1.5, "equivalent_diameter": 0.003 } },
  "material": { "youngs_modulus": 2e6 },
  "fill": { "seed": 3 },
  "discharge": { "mode": "steady", "duration": 0.25, "measure_from": 0.05 },
  "output": { "every": 0.005, "snapshot_every": 0, "checkpoint_every": 0 }
}"#;

fn job(dir: &Path, threads: usize, overrides: &[String]) -> (String, serde_json::Value) {
    let config = scene::parse(JOB, "determinism", overrides).unwrap();
    let opts = RunOptions {
        backend: Backend::Cpu,
        out_dir: Some(dir.to_path_buf()),
        quiet: true,
        stop_after: None,
    };
    pool(threads).install(|| run(config, &opts)).unwrap();
    let csv = std::fs::read_to_string(dir.join(DISCHARGE_CSV)).unwrap();
    let cp: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("checkpoint.json")).unwrap())
            .unwrap();
    (csv, cp["engine"].clone())
}

/// The hopper job's `discharge.csv` and final engine state are the same bit for bit on
/// 1, 2 and 4 threads, and with a zero skin.
#[test]
fn hopper_job_is_bitwise_the_same_on_any_thread_count() {
    let (csv, state) = job(&out_dir("t2"), 2, &[]);
    assert!(csv.lines().count() > 20, "{csv}");
    for (name, threads, overrides) in [
        ("1 thread", 1, vec![]),
        ("4 threads", 4, vec![]),
        ("zero skin", 2, vec!["contact.skin=0".to_string()]),
    ] {
        let (c, s) = job(
            &out_dir(&format!("v{threads}{}", overrides.len())),
            threads,
            &overrides,
        );
        assert_eq!(c, csv, "{name}: discharge.csv differs");
        assert!(s == state, "{name}: final engine state differs");
    }
}
