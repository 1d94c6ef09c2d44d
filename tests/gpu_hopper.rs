//! The hopper job on the GPU engine (run::run with Backend::Gpu; the software adapter in CI):
//! the discharge rate agrees with the CPU engine's, and a run stopped with `stop_after` resumes
//! consistently.

mod common;
mod gpu_support;

use ellipdem::analysis::discharge::FlowStatus;
use ellipdem::config::scene;
use ellipdem::run::{resume, run, Backend, RunOptions, RunSummary, DISCHARGE_CSV};
use std::path::{Path, PathBuf};

fn out_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("ellipdem-gpu-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn options(dir: &Path, backend: Backend) -> RunOptions {
    RunOptions {
        backend,
        out_dir: Some(dir.to_path_buf()),
        quiet: true,
        stop_after: None,
    }
}

fn csv_rows(dir: &Path) -> Vec<Vec<f64>> {
    std::fs::read_to_string(dir.join(DISCHARGE_CSV))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect()
}

/// The steady sphere scene of tests/hopper_cpu.rs: 700 spheres of 4 mm in a 40 mm hopper with a
/// 24 mm orifice, ~2200 particles leaving in the 1 s window from 0.5 s (the flow needs ~0.45 s
/// to develop from the settled bed). Spheres, because a spheroid version of this scene takes
/// 2 minutes on the CPU engine alone and several times that on the software adapter; the
/// sphere pipeline still runs the whole hopper job (fill, closed and open plate, rim, recycling).
const STEADY: &str = r#"{
  "name": "steady_spheres",
  "hopper": { "diameter": 0.04, "orifice_diameter": 0.024 },
  "particles": { "count": 700, "shape": { "kind": "sphere", "diameter": 0.004 } },
  "material": { "youngs_modulus": 1e6, "poisson_ratio": 0.3 },
  "fill": { "seed": 5 },
  "discharge": { "mode": "steady", "duration": 1.5, "measure_from": 0.5 },
  "output": { "every": 0.002, "snapshot_every": 0, "checkpoint_every": 0 }
}"#;

fn steady(backend: Backend, name: &str) -> RunSummary {
    let dir = out_dir(name);
    let summary = run(
        scene::parse(STEADY, "steady", &[]).unwrap(),
        &options(&dir, backend),
    )
    .unwrap();
    assert!(summary.finished);
    assert_eq!(
        summary.rate.status,
        FlowStatus::Steady,
        "{:?}",
        summary.rate
    );
    summary
}

/// GPU (f32) and CPU (f64) runs of the same scene are different realisations of the same flow:
/// f32 rounding makes the trajectories diverge within a few collisions (tests/
/// gpu_trajectories.rs), so the fills, the beds and the event sequences differ, and only the
/// statistics can agree. Each rate carries its block standard error (analysis::discharge:
/// Flyvbjerg-Petersen over the event counts, ~1.7% of W here); independent realisations of one
/// physics differ by N(0, se_cpu^2 + se_gpu^2), so the gate is 2 combined standard errors (a
/// 5% false-alarm rate for identical physics, about 5% of W for this scene). Measured: CPU
/// 0.1844 +- 0.0034, GPU 0.1862 +- 0.0031 kg/s, 0.4 combined standard errors apart. The packing
/// fractions of the settled beds are compared the same way at 0.01 (the fills are random
/// sequential additions differing in rounding; their spread is ~0.005).
#[test]
fn steady_discharge_rate_matches_the_cpu_engine() {
    if gpu_support::context().is_none() {
        return;
    }
    let cpu = steady(Backend::Cpu, "rate-cpu");
    let gpu = steady(Backend::Gpu, "rate-gpu");
    assert!(gpu.backend.starts_with("gpu"), "{}", gpu.backend);
    let (wc, wg) = (cpu.rate.rate.unwrap(), gpu.rate.rate.unwrap());
    let (ec, eg) = (
        cpu.rate.standard_error.unwrap(),
        gpu.rate.standard_error.unwrap(),
    );
    let combined = (ec * ec + eg * eg).sqrt();
    eprintln!(
        "W: cpu {wc:.5} +- {ec:.5}, gpu {wg:.5} +- {eg:.5} kg/s: {:.2} combined standard errors apart; \
         packing {:.4} vs {:.4}",
        (wg - wc).abs() / combined,
        cpu.bed.packing_fraction,
        gpu.bed.packing_fraction
    );
    assert!(
        (wg - wc).abs() <= 2.0 * combined,
        "W: cpu {wc} +- {ec}, gpu {wg} +- {eg}"
    );
    assert!(
        (gpu.bed.packing_fraction - cpu.bed.packing_fraction).abs() < 0.01,
        "{:?} vs {:?}",
        gpu.bed,
        cpu.bed
    );
    assert!(
        gpu.rate.events_in_window > 1500,
        "{} events",
        gpu.rate.events_in_window
    );
}

/// The small spheroid scene of tests/hopper_cpu.rs (rim contacts, recycling, rolling friction,
/// tangential histories, checkpoints every 0.05 s).
const RESTART: &str = r#"{
  "name": "restart",
  "hopper": { "diameter": 0.04, "orifice_diameter": 0.02 },
  "particles": { "count": 150, "shape": { "kind": "spheroid", "aspect_ratio": 1.5, "equivalent_diameter": 0.005 } },
  "material": { "youngs_modulus": 2e6, "rolling_friction": 2e-5 },
  "fill": { "seed": 11 },
  "discharge": { "mode": "steady", "duration": 0.3, "measure_from": 0.05 },
  "output": { "every": 0.005, "snapshot_every": 0, "checkpoint_every": 0.05 }
}"#;

/// A GPU run stopped at 0.12 s (`stop_after`) and resumed from its checkpoint: discharge.csv
/// continues without a gap or a repeated row (one row per output interval of whole steps, at k
/// times that interval, the last at the end of the discharge; counts never decreasing), the run finishes with the same number of
/// rows as an uninterrupted GPU run, and its discharged count is within 3 Poisson standard
/// deviations of that run's. (The GPU state also round-trips exactly, tests/gpu_checkpoint.rs, so
/// the two runs are expected to agree to the bit; the plausibility bound is what is required of a
/// GPU resume, the equality is reported.)
#[test]
fn stopped_gpu_run_resumes_consistently() {
    if gpu_support::context().is_none() {
        return;
    }
    let straight = out_dir("resume-straight");
    let whole = run(
        scene::parse(RESTART, "restart", &[]).unwrap(),
        &options(&straight, Backend::Gpu),
    )
    .unwrap();
    let pieces = out_dir("resume-pieces");
    let mut stop = options(&pieces, Backend::Gpu);
    stop.stop_after = Some(0.12);
    let first = run(scene::parse(RESTART, "restart", &[]).unwrap(), &stop).unwrap();
    assert!(!first.finished);
    let rows_at_stop = csv_rows(&pieces).len();
    let resumed = resume(&pieces, &options(&pieces, Backend::Gpu)).unwrap();
    assert!(resumed.finished && resumed.backend.starts_with("gpu"));

    let (a, b) = (csv_rows(&straight), csv_rows(&pieces));
    // The output interval in whole steps (round(0.005 s / dt) steps).
    let every = b[1][0];
    assert!((every - 0.005).abs() < 1e-4, "interval {every}");
    // Row 0 at the opening, then one per interval up to 0.3 s.
    assert_eq!(b.len(), 61, "rows of the resumed run");
    assert_eq!(a.len(), b.len(), "rows of the uninterrupted run");
    assert!(rows_at_stop > 20 && rows_at_stop < b.len());
    let last = b.len() - 1;
    // The last row is at the end of the discharge, round(0.3 s / dt) steps (a shorter interval).
    assert!((b[last][0] - 0.3).abs() < 1e-4 && b[last][0] > b[last - 1][0]);
    for (k, row) in b[..last].iter().enumerate() {
        // The CSV keeps 6 decimals: each time, and the interval taken from row 1, round by
        // 5e-7; a gap or a repeat is off by a whole interval.
        assert!(
            (row[0] - k as f64 * every).abs() <= (k + 1) as f64 * 5e-7 + 1e-12,
            "row {k} at t = {}: a gap or a repeat",
            row[0]
        );
    }
    for (k, pair) in b.windows(2).enumerate() {
        assert!(
            pair[1][1] >= pair[0][1],
            "row {}: the count went down",
            k + 1
        );
    }
    let (na, nb) = (
        whole.summary["discharge"]["discharged_count"]
            .as_u64()
            .unwrap() as f64,
        resumed.summary["discharge"]["discharged_count"]
            .as_u64()
            .unwrap() as f64,
    );
    assert_eq!(b.last().unwrap()[1], nb);
    assert!(na > 50.0, "{na} discharged");
    assert!(
        (na - nb).abs() <= 3.0 * na.sqrt(),
        "{na} vs {nb} discharged"
    );
    let identical = std::fs::read_to_string(straight.join(DISCHARGE_CSV)).unwrap()
        == std::fs::read_to_string(pieces.join(DISCHARGE_CSV)).unwrap();
    eprintln!(
        "discharged: {na} uninterrupted, {nb} stopped at {rows_at_stop} rows and resumed; \
         discharge.csv identical: {identical}"
    );
}

/// `--backend auto` takes a hardware GPU when there is one and otherwise the CPU engine, never
/// the software adapter (it would run the default scene several times slower than the CPU
/// engine), and says so. Whichever this machine has, the choice and the message must match it.
#[test]
fn auto_backend_takes_only_hardware_gpus() {
    use ellipdem::gpu::{find_hardware, AdapterSearch};
    let config = scene::parse(RESTART, "restart", &[]).unwrap();
    let scene = ellipdem::scene::Scene::from_config(config).unwrap();
    let (engine, why) = ellipdem::run::choose_engine(Backend::Auto, &scene).unwrap();
    eprintln!("{why}");
    match find_hardware() {
        AdapterSearch::Hardware(a) => {
            assert!(engine.describe().starts_with("gpu"), "{why}");
            assert!(why.contains(&a.get_info().name), "{why}");
        }
        AdapterSearch::NoHardware(others) => {
            assert!(engine.describe().starts_with("cpu"), "{why}");
            assert!(why.contains("no hardware GPU"), "{why}");
            for name in &others {
                assert!(why.contains(name.as_str()), "{why} lacks {name}");
            }
            if !others.is_empty() {
                assert!(why.contains("--backend gpu"), "{why}");
            }
        }
    }
}

/// The scene's gpu.contact_capacity reaches the GPU engine: a capacity of 4 is too small for a
/// random spheroid packing (up to ~6 candidates at insertion), and the run stops naming the key.
#[test]
fn scene_contact_capacity_reaches_the_gpu_engine() {
    if gpu_support::context().is_none() {
        return;
    }
    let dir = out_dir("capacity");
    let config = scene::parse(RESTART, "restart", &["gpu.contact_capacity=4".into()]).unwrap();
    let scene = ellipdem::scene::Scene::from_config(config.clone()).unwrap();
    assert_eq!(
        ellipdem::run::gpu_options(&scene).neighbour_capacity,
        Some(4)
    );
    let err = run(config, &options(&dir, Backend::Gpu)).unwrap_err();
    let text = err.to_string();
    assert!(
        text.contains("more than 4 candidate") && text.contains("gpu.contact_capacity"),
        "{text}"
    );
    // Absent, the engine derives it from the shapes; so it does the record pool, which
    // gpu.pair_records sets.
    let config = scene::parse(RESTART, "restart", &[]).unwrap();
    let scene = ellipdem::scene::Scene::from_config(config).unwrap();
    assert_eq!(ellipdem::run::gpu_options(&scene).neighbour_capacity, None);
    assert_eq!(ellipdem::run::gpu_options(&scene).pair_records, None);
    let config = scene::parse(RESTART, "restart", &["gpu.pair_records=3".into()]).unwrap();
    let scene = ellipdem::scene::Scene::from_config(config).unwrap();
    assert_eq!(ellipdem::run::gpu_options(&scene).pair_records, Some(3));
}
