//! `ellipdem run --resume` refuses what would mix or lose runs: an unknown checkpoint
//! version, a scene edited after the checkpoint, malformed host arrays, and a
//! `discharge.csv` that was emptied, cut or replaced; and resuming a finished run
//! changes nothing. Each case failed (or panicked, or appended silently) before the
//! checks existed.

use ellipdem::config::scene;
use ellipdem::run::{resume, run, Backend, RunOptions, DISCHARGE_CSV, SUMMARY_JSON};
use serde_json::Value;
use std::path::{Path, PathBuf};

/// 150 AR 1.5 spheroids, checkpoints every 0.02 s: a stopped run in a few seconds.
const SCENE: &str = r#"{
  "name": "resume_safety",
  "hopper": { "diameter": 0.04, "orifice_diameter": 0.02 },
  "particles": { "count": 150, "shape": { "kind": "spheroid", "aspect_ratio": 1.5, "equivalent_diameter": 0.005 } },
  "material": { "youngs_modulus": 2e6, "rolling_friction": 2e-5 },
  "fill": { "seed": 11 },
  "discharge": { "mode": "steady", "duration": 0.1, "measure_from": 0.02 },
  "output": { "every": 0.005, "snapshot_every": 0, "checkpoint_every": 0.02 }
}"#;

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ellipdem-resume-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn options(dir: &Path, stop_after: Option<f64>) -> RunOptions {
    RunOptions {
        backend: Backend::Cpu,
        out_dir: Some(dir.to_path_buf()),
        quiet: true,
        stop_after,
    }
}

/// A run stopped 0.04 s into the discharge (the source of every case below).
fn stopped_run() -> PathBuf {
    let d = dir("stopped");
    let first = run(
        scene::parse(SCENE, "s", &[]).unwrap(),
        &options(&d, Some(0.04)),
    )
    .unwrap();
    assert!(!first.finished);
    d
}

fn copy_of(src: &Path, name: &str) -> PathBuf {
    let d = dir(name);
    for entry in std::fs::read_dir(src).unwrap() {
        let entry = entry.unwrap();
        std::fs::copy(entry.path(), d.join(entry.file_name())).unwrap();
    }
    d
}

fn edit_checkpoint(d: &Path, edit: impl FnOnce(&mut Value)) {
    let path = d.join("checkpoint.json");
    let mut cp: Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    edit(&mut cp);
    std::fs::write(&path, cp.to_string()).unwrap();
}

fn resume_error(d: &Path) -> String {
    match resume(d, &options(d, None)) {
        Ok(_) => panic!("resume of {} succeeded", d.display()),
        Err(e) => e.to_string(),
    }
}

#[test]
fn resume_refuses_what_would_mix_or_lose_runs() {
    let stopped = stopped_run();

    let d = copy_of(&stopped, "version");
    edit_checkpoint(&d, |cp| cp["version"] = 7.into());
    let e = resume_error(&d);
    assert!(e.contains("checkpoint version 7"), "{e}");

    // The particle size edited in the checkpoint's scene: dt would change under the
    // rows already written.
    let d = copy_of(&stopped, "scene");
    edit_checkpoint(&d, |cp| {
        cp["scene"]["particles"]["shape"]["equivalent_diameter"] = 0.0025.into()
    });
    let e = resume_error(&d);
    assert!(e.contains("edited after it was written"), "{e}");

    // A hand-edited, short height_band (this panicked).
    let d = copy_of(&stopped, "bands");
    edit_checkpoint(&d, |cp| {
        cp["host"]["height_band"] = Value::Array(vec![0.into(); 3])
    });
    let e = resume_error(&d);
    assert!(e.contains("height_band has 3 entries"), "{e}");

    let csv = std::fs::read_to_string(stopped.join(DISCHARGE_CSV)).unwrap();
    let header_end = csv.find('\n').unwrap() + 1;
    for (name, text) in [
        ("emptied", String::new()),
        ("cut", csv[..header_end + 5].to_string()),
        ("replaced", csv.replacen("0.000", "0.001", 1)),
    ] {
        let d = copy_of(&stopped, name);
        std::fs::write(d.join(DISCHARGE_CSV), &text).unwrap();
        let e = resume_error(&d);
        assert!(e.contains("does not match the checkpoint"), "{name}: {e}");
        // Refused, and left as it was.
        assert_eq!(
            std::fs::read_to_string(d.join(DISCHARGE_CSV)).unwrap(),
            text
        );
    }

    // Rows written after the checkpoint (a kill between checkpoints) are dropped and
    // written again: the resumed file equals the uninterrupted run's.
    let d = copy_of(&stopped, "extra_rows");
    let mut longer = csv.clone();
    longer.push_str("9,9,9,9\n9,9");
    std::fs::write(d.join(DISCHARGE_CSV), longer).unwrap();
    let resumed = resume(&d, &options(&d, None)).unwrap();
    assert!(resumed.finished);
    let straight = dir("straight");
    run(
        scene::parse(SCENE, "s", &[]).unwrap(),
        &options(&straight, None),
    )
    .unwrap();
    assert_eq!(
        std::fs::read_to_string(d.join(DISCHARGE_CSV)).unwrap(),
        std::fs::read_to_string(straight.join(DISCHARGE_CSV)).unwrap()
    );

    // A finished run resumed is a no-op: nothing appended, nothing rewritten.
    let files = |d: &Path| {
        [DISCHARGE_CSV, SUMMARY_JSON, "checkpoint.json"].map(|f| std::fs::read(d.join(f)).unwrap())
    };
    let before = files(&straight);
    for _ in 0..2 {
        let again = resume(&straight, &options(&straight, None)).unwrap();
        assert!(again.finished);
        assert!(again.rate.rate.is_some());
    }
    assert!(
        files(&straight) == before,
        "a finished run changed on resume"
    );
}

/// SIGTERM mid-discharge: the run finishes its interval, writes a checkpoint, says how
/// to resume and exits with status 130 (it died at once, with no message); resumed, it
/// gives bitwise the uninterrupted run's `discharge.csv` and final state.
#[cfg(unix)]
#[test]
fn a_signal_stops_the_run_with_a_checkpoint_to_resume_from() {
    let longer = ["--set", "discharge.duration=0.4"];
    let straight = dir("signal-straight");
    let mut sets = vec!["discharge.duration=0.4".to_string()];
    run(
        scene::parse(SCENE, "s", &sets).unwrap(),
        &options(&straight, None),
    )
    .unwrap();
    sets.clear();
    let d = dir("signalled");
    let scene_file = d.join("scene.json");
    std::fs::write(&scene_file, SCENE).unwrap();
    let bin = env!("CARGO_BIN_EXE_ellipdem");
    let child = std::process::Command::new(bin)
        .args([
            "run",
            scene_file.to_str().unwrap(),
            "--backend",
            "cpu",
            "--quiet",
        ])
        .args(longer)
        .args(["--out", d.to_str().unwrap()])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let csv = d.join(DISCHARGE_CSV);
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(120);
    while std::fs::read_to_string(&csv).map_or(0, |t| t.lines().count()) < 10
        && std::time::Instant::now() < deadline
    {
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    let killed = std::process::Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "{stderr}");
    assert!(stderr.contains("--resume"), "{stderr}");
    assert!(!d.join(SUMMARY_JSON).exists(), "finished before the signal");
    let resumed = resume(&d, &options(&d, None)).unwrap();
    assert!(resumed.finished);
    assert_eq!(
        std::fs::read_to_string(&csv).unwrap(),
        std::fs::read_to_string(straight.join(DISCHARGE_CSV)).unwrap()
    );
    let state = |d: &Path| {
        let cp: Value =
            serde_json::from_str(&std::fs::read_to_string(d.join("checkpoint.json")).unwrap())
                .unwrap();
        cp["engine"].clone()
    };
    assert_eq!(state(&straight), state(&d));
}
