//! The hopper job end to end on the CPU engine: fill, discharge, rate,
//! containment, mass conservation, jamming, restart equivalence, kill and resume.

use ellipdem::analysis::discharge::FlowStatus;
use ellipdem::analysis::{Observation, Observer, Stage};
use ellipdem::config::scene;
use ellipdem::run::{resume, run, run_observed, Backend, Checkpoint, RunOptions, DISCHARGE_CSV};
use ellipdem::shape::Ellipsoid;
use std::path::{Path, PathBuf};

fn out_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("ellipdem-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn options(dir: &Path) -> RunOptions {
    RunOptions {
        backend: Backend::Cpu,
        out_dir: Some(dir.to_path_buf()),
        quiet: true,
        stop_after: None,
    }
}

/// Spheres d = 4 mm in a 40 mm hopper with a 24 mm orifice: about 2200 particles/s
/// leave once the flow has developed (it takes ~0.45 s to reach its steady rate from
/// the settled bed), so the 1.0 s window from 0.5 s holds ~2200 events and each half's
/// rate carries ~3% (Poisson) noise: 10% between the halves is a 2.3-sigma gate.
const STEADY: &str = r#"{
  "name": "steady_spheres",
  "hopper": { "diameter": 0.04, "orifice_diameter": 0.024 },
  "particles": { "count": 700, "shape": { "kind": "sphere", "diameter": 0.004 } },
  "material": { "youngs_modulus": 1e6, "poisson_ratio": 0.3 },
  "fill": { "seed": 5 },
    "discharge": { "mode": "steady", "duration": 1.5, "measure_from": 0.5 },
  "output": { "every": 0.002, "snapshot_every": 0, "checkpoint_every": 0 }
}"#;

/// Checks containment at every host interval (~20 steps). A particle that crossed a
/// wall stays on the far side (the wall pushes it further out), so an escape between
/// two checks is still caught at the next. Below the plate nothing constrains the
/// particles, so the plate is checked where they cross its plane: a centre may pass
/// z = 0 only inside the orifice (a centre crossing beyond the rim by more than 20%
/// of a radius would mean the rim sat inside the particle by most of a radius).
struct Containment {
    hopper_radius: f64,
    orifice_radius: f64,
    radius: f64,
    checks: usize,
    crossings: usize,
    max_present: usize,
    previous_z: Vec<f64>,
}

impl Observer for Containment {
    fn name(&self) -> &'static str {
        "containment"
    }

    fn observe(&mut self, o: &Observation) {
        let s = o.snapshot;
        self.previous_z.resize(s.position.len(), f64::INFINITY);
        let mut present = 0;
        for i in 0..s.position.len() {
            if !s.active[i] {
                self.previous_z[i] = f64::INFINITY;
                continue;
            }
            present += 1;
            let p = s.position[i];
            let r = p.truncate().length();
            // Overlaps stay far below 20% of the radius at these loads.
            assert!(
                r <= self.hopper_radius - 0.8 * self.radius,
                "particle {i} outside the cylinder: r = {r}"
            );
            if o.stage == Stage::Fill {
                assert!(
                    p.z >= 0.8 * self.radius,
                    "particle {i} through the closed plate: z = {}",
                    p.z
                );
            } else if p.z < 0.0 && self.previous_z[i] >= 0.0 && self.previous_z[i].is_finite() {
                self.crossings += 1;
                assert!(
                    r <= self.orifice_radius + 0.2 * self.radius,
                    "particle {i} passed the plate outside the orifice: r = {r}, z = {}",
                    p.z
                );
            }
            self.previous_z[i] = p.z;
        }
        self.max_present = self.max_present.max(present);
        self.checks += 1;
    }
}

#[test]
fn steady_hopper_conserves_mass_stays_contained_and_flows_steadily() {
    let dir = out_dir("steady");
    let config = scene::parse(STEADY, "steady", &[]).unwrap();
    let mut containment = Containment {
        hopper_radius: 0.02,
        orifice_radius: 0.012,
        radius: 0.002,
        checks: 0,
        crossings: 0,
        max_present: 0,
        previous_z: Vec::new(),
    };
    let result = run_observed(config, &options(&dir), &mut [&mut containment]).unwrap();
    assert!(containment.checks > 500);
    assert!(
        containment.crossings > 1000,
        "{} plate crossings",
        containment.crossings
    );
    // Steady mode: every discharged particle is recycled, so the particles present
    // after each interval are exactly the 700 inserted (discharged + present = total).
    let csv = std::fs::read_to_string(dir.join(DISCHARGE_CSV)).unwrap();
    let rows: Vec<Vec<f64>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect();
    let summary = &result.summary;
    let discharged = summary["discharge"]["discharged_count"].as_u64().unwrap();
    assert_eq!(rows.last().unwrap()[1] as u64, discharged);
    assert_eq!(containment.max_present, 700);
    let mass = summary["discharge"]["discharged_mass"].as_f64().unwrap();
    let particle_mass = 2500.0 * std::f64::consts::PI / 6.0 * 0.004f64.powi(3);
    assert!((mass - discharged as f64 * particle_mass).abs() < 1e-12);
    for pair in rows.windows(2) {
        assert!(
            pair[1][0] > pair[0][0] && pair[1][1] >= pair[0][1],
            "CSV rows out of order"
        );
    }
    let rate = result.rate;
    assert_eq!(rate.status, FlowStatus::Steady, "{rate:?}");
    let w = rate.rate.unwrap();
    assert!(w > 0.0);
    let (a, b) = (
        rate.first_half_rate.unwrap(),
        rate.second_half_rate.unwrap(),
    );
    assert!(
        (a - b).abs() / w < 0.10,
        "halves {a} and {b} differ by more than 10% of W = {w}"
    );
    assert!(rate.standard_error.unwrap() < 0.1 * w);
    // The orifice profiles carry the same mass flow as the discharge counter (mass
    // conservation through the orifice plane): within 3 combined standard errors, and
    // the velocity profile falls towards the rim (Janda et al. 2012: exponent > 0).
    let orifice = &summary["analysis"]["orifice"];
    let z = orifice["rate_check"]["z"].as_f64().unwrap();
    assert!(z.abs() < 3.0, "{orifice}");
    assert!(
        orifice["velocity_fit"]["exponent"].as_f64().unwrap() > 0.0,
        "{orifice}"
    );
    assert!(dir.join("orifice.csv").exists() && dir.join("orifice.svg").exists());
    assert!(
        result.bed.packing_fraction > 0.55 && result.bed.packing_fraction < 0.66,
        "{:?}",
        result.bed
    );
}

/// Emptying mode: discharged + present = total on every row; the flat bottom keeps
/// its stagnant shoulders, so the run stops with particles left, and the stop reason
/// says what the final state shows: drained with the orifice clear, or jammed with
/// particles lodged over it. Which of the two a run ends in is chance at this orifice
/// (4 d_v): across fill seeds 1-6 and two builds whose `R*` differed in the seventh
/// digit, 2 of 12 runs ended jammed, and with a 1 s jam time the lodged particles stayed.
#[test]
fn emptying_hopper_counts_every_particle() {
    let dir = out_dir("empty");
    let config = scene::parse(
        r#"{
      "hopper": { "diameter": 0.04, "orifice_diameter": 0.02 },
      "particles": { "count": 200, "shape": { "kind": "spheroid", "aspect_ratio": 1.5, "equivalent_diameter": 0.005 } },
      "material": { "youngs_modulus": 2e6 },
      "discharge": { "mode": "empty", "duration": 3.0, "measure_from": 0.05 },
      "output": { "every": 0.005, "snapshot_every": 0, "checkpoint_every": 0 }
    }"#,
        "empty",
        &[],
    )
    .unwrap();
    let result = run(config, &options(&dir)).unwrap();
    let csv = std::fs::read_to_string(dir.join(DISCHARGE_CSV)).unwrap();
    let rows: Vec<Vec<f64>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect();
    // Particles between the plate and the sink are neither discharged nor in the
    // hopper; once the flow has stopped none are left in between.
    for v in &rows {
        assert!(v[1] as u64 + v[4] as u64 <= 200, "{v:?}");
    }
    let last = rows.last().unwrap();
    assert_eq!(last[1] as u64 + last[4] as u64, 200, "{last:?}");
    assert!(last[4] > 0.0, "the shoulders stay: {last:?}");
    let d = &result.summary["discharge"];
    assert!(d["discharged_count"].as_u64().unwrap() > 100, "{d}");
    // The final state (the run's last checkpoint): active particles whose centre is
    // over the 10 mm orifice radius within three bounding radii of the plate.
    let checkpoint: Checkpoint =
        serde_json::from_str(&std::fs::read_to_string(dir.join("checkpoint.json")).unwrap())
            .unwrap();
    let engine = &checkpoint.engine;
    let height = 3.0 * Ellipsoid::spheroid(0.005, 1.5).bounding_radius();
    let lodged = (engine.position.iter().zip(&engine.active))
        .filter(|(p, &active)| active && p.z > 0.0 && p.z < height && p.truncate().length() < 0.01)
        .count();
    if lodged == 0 {
        assert_eq!(d["stop_reason"], "drained", "{d}");
        assert_ne!(result.rate.status, FlowStatus::Jammed);
    } else {
        assert_eq!(d["stop_reason"], "jammed", "{lodged} lodged: {d}");
    }
}

#[test]
fn orifice_below_three_diameters_is_reported_jammed() {
    let dir = out_dir("jam");
    let config = scene::parse(
        r#"{
      "hopper": { "diameter": 0.04, "orifice_diameter": 0.0125 },
      "particles": { "count": 300, "shape": { "kind": "sphere", "diameter": 0.005 } },
      "material": { "youngs_modulus": 2e6, "poisson_ratio": 0.3, "sliding_friction": 0.5 },
      "fill": { "seed": 2 },
      "discharge": { "mode": "steady", "duration": 1.5, "measure_from": 0.2, "jam_time": 0.15 },
      "output": { "every": 0.01, "snapshot_every": 0, "checkpoint_every": 0 }
    }"#,
        "jam",
        &[],
    )
    .unwrap();
    let result = run(config, &options(&dir)).unwrap();
    assert_eq!(result.rate.status, FlowStatus::Jammed, "{:?}", result.rate);
    assert!(result.rate.rate.is_none());
    assert_eq!(result.summary["discharge"]["status"], "jammed");
    assert!(result.summary["discharge"]["rate"].is_null());
}

/// Small spheroid scene with rim contacts, recycling and tangential history.
const RESTART: &str = r#"{
  "name": "restart",
  "hopper": { "diameter": 0.04, "orifice_diameter": 0.02 },
  "particles": { "count": 150, "shape": { "kind": "spheroid", "aspect_ratio": 1.5, "equivalent_diameter": 0.005 } },
  "material": { "youngs_modulus": 2e6, "rolling_friction": 2e-5 },
  "fill": { "seed": 11 },
  "discharge": { "mode": "steady", "duration": 0.3, "measure_from": 0.05 },
  "output": { "every": 0.005, "snapshot_every": 0.1, "checkpoint_every": 0.05 }
}"#;

fn engine_state(dir: &Path) -> serde_json::Value {
    let cp: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("checkpoint.json")).unwrap())
            .unwrap();
    serde_json::json!({ "engine": cp["engine"], "rng": cp["host"]["rng"], "counter": cp["host"]["counter"] })
}

#[test]
fn resumed_run_is_bitwise_identical() {
    let straight = out_dir("straight");
    run(
        scene::parse(RESTART, "restart", &[]).unwrap(),
        &options(&straight),
    )
    .unwrap();
    let pieces = out_dir("pieces");
    let mut opts = options(&pieces);
    opts.stop_after = Some(0.12);
    let first = run(scene::parse(RESTART, "restart", &[]).unwrap(), &opts).unwrap();
    assert!(!first.finished);
    let resumed = resume(&pieces, &options(&pieces)).unwrap();
    assert!(resumed.finished);
    assert_eq!(engine_state(&straight), engine_state(&pieces));
    assert_eq!(
        std::fs::read_to_string(straight.join(DISCHARGE_CSV)).unwrap(),
        std::fs::read_to_string(pieces.join(DISCHARGE_CSV)).unwrap()
    );
}

/// Kill the process mid-discharge with SIGKILL, resume from whatever checkpoint is
/// there: the files are consistent and the result equals the uninterrupted run.
#[test]
fn kill_and_resume_leaves_consistent_files() {
    let straight = out_dir("kill-straight");
    run(
        scene::parse(RESTART, "restart", &[]).unwrap(),
        &options(&straight),
    )
    .unwrap();
    let dir = out_dir("killed");
    let scene_file = dir.join("scene.json");
    std::fs::write(&scene_file, RESTART).unwrap();
    let bin = env!("CARGO_BIN_EXE_ellipdem");
    let mut child = std::process::Command::new(bin)
        .args([
            "run",
            scene_file.to_str().unwrap(),
            "--backend",
            "cpu",
            "--quiet",
            "--out",
            dir.to_str().unwrap(),
        ])
        .spawn()
        .unwrap();
    // Wait until the discharge has written rows past a checkpoint, then kill.
    let csv = dir.join(DISCHARGE_CSV);
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(120);
    loop {
        let rows = std::fs::read_to_string(&csv)
            .map(|t| t.lines().count())
            .unwrap_or(0);
        if rows > 25 || std::time::Instant::now() > deadline {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child.kill().unwrap();
    let _ = child.wait();
    assert!(
        !dir.join("summary.json").exists(),
        "the run finished before the kill; make it longer"
    );
    // Every complete row parses; the last line may be cut only if the kill landed
    // mid-write, and resume drops rows after the checkpoint anyway.
    let status = std::process::Command::new(bin)
        .args([
            "run",
            "--resume",
            dir.to_str().unwrap(),
            "--backend",
            "cpu",
            "--quiet",
        ])
        .status()
        .unwrap();
    assert!(status.success());
    let text = std::fs::read_to_string(&csv).unwrap();
    for line in text.lines().skip(1) {
        assert_eq!(
            line.split(',').filter(|f| f.parse::<f64>().is_ok()).count(),
            6,
            "bad row {line}"
        );
    }
    assert_eq!(
        text,
        std::fs::read_to_string(straight.join(DISCHARGE_CSV)).unwrap()
    );
    assert_eq!(engine_state(&straight), engine_state(&dir));
}
