//! Scenes whose fields are each in range but that cannot run, and a scene too large
//! for the machine: each is refused up front, naming the field that causes it, where
//! before the run hung (dt = 1e-12 printed nothing for hours), timed out blaming
//! `fill.max_time` (a wall below the bed, no gravity) or aborted inside an allocation
//! (`particles.count` = 5e7).

use ellipdem::config::scene::{self, DEFAULT_SCENE};
use ellipdem::run::{choose_engine, Backend};
use ellipdem::scene::Scene;
use std::process::Command;

fn scene_error(sets: &[&str]) -> String {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    let config = scene::parse(DEFAULT_SCENE, "default", &sets).unwrap();
    match Scene::from_config(config) {
        Ok(_) => panic!("{sets:?} was accepted"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn unrunnable_scenes_are_refused_naming_the_cause() {
    let cases: &[(&[&str], &str, &str)] = &[
        (
            &["time.gravity=0"],
            "`time.gravity` = 0",
            "within fill.max_time",
        ),
        (
            &["time.gravity=0.001"],
            "`time.gravity`",
            "at least 3.200e-2",
        ),
        (
            &["hopper.wall_height=0.02"],
            "`hopper.wall_height`",
            "at least 0.05",
        ),
        (&["time.dt=1e-12"], "`time.dt`", "more than 1e9"),
        (
            &["time.dt_fraction=1e-9"],
            "`time.dt_fraction`",
            "more than 1e9",
        ),
    ];
    for (sets, field, allowed) in cases {
        let e = scene_error(sets);
        assert!(e.contains(field) && e.contains(allowed), "{sets:?}: {e}");
    }
    // The default scene and its neighbours stay runnable.
    for sets in [&[][..], &["time.gravity=1"], &["hopper.wall_height=0.07"]] {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        Scene::from_config(scene::parse(DEFAULT_SCENE, "default", &sets).unwrap()).unwrap();
    }
}

/// `ellipdem check` refuses the same scenes with exit status 2 (it printed their
/// parameters and exited 0).
#[test]
fn check_refuses_unrunnable_scenes() {
    for set in ["time.gravity=0", "hopper.wall_height=0.02", "time.dt=1e-12"] {
        let out = Command::new(env!("CARGO_BIN_EXE_ellipdem"))
            .args(["check", "--set", set])
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{set}: {stderr}");
        assert!(stderr.starts_with("error: invalid `"), "{set}: {stderr}");
    }
}

/// The error of building an engine on `backend` for 5e7 particles in a 3 m hopper.
fn too_large_scene_error(backend: Backend) -> String {
    let sets = [
        "particles.count=50000000".to_string(),
        "hopper.diameter=3".to_string(),
    ];
    let scene = Scene::from_config(scene::parse(DEFAULT_SCENE, "default", &sets).unwrap()).unwrap();
    match choose_engine(backend, &scene) {
        Ok(_) => panic!("5e7 particles were accepted on {backend:?}"),
        Err(e) => e.to_string(),
    }
}

/// 5e7 particles in a 3 m hopper: about 150 GB for the CPU engine, refused before any
/// allocation with the estimate and the limit (on machines that report their memory).
#[test]
fn a_scene_too_large_for_memory_is_refused_before_allocating() {
    if ellipdem::cpu::footprint::available_bytes().is_none_or(|b| b > 1e11) {
        return;
    }
    let e = too_large_scene_error(Backend::Cpu);
    assert!(
        e.contains("`particles.count` = 50000000") && e.contains("GB of memory is available"),
        "{e}"
    );
}

/// The same scene on the GPU backend is refused before any allocation too: by the adapter's
/// binding limits (lavapipe: 128 MiB per binding), or by the estimate of its device and host
/// memory (gpu::footprint), whichever it meets first; never inside an allocation.
#[test]
fn a_scene_too_large_for_the_gpu_is_refused_before_allocating() {
    if ellipdem::gpu::GpuContext::shared().is_err() {
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "CI=true but no GPU adapter"
        );
        return;
    }
    let e = too_large_scene_error(Backend::Gpu);
    assert!(
        e.contains("largest particle count that fits")
            || (e.contains("`particles.count` = 50000000") && e.contains("GB")),
        "{e}"
    );
}

/// With a fill height the particle count is a capacity, and `check` says so.
#[test]
fn check_calls_a_capacity_a_capacity() {
    let out = Command::new(env!("CARGO_BIN_EXE_ellipdem"))
        .args([
            "check",
            "--set",
            "particles.fill_height=0.05",
            "--set",
            "particles.count=null",
        ])
        .output()
        .unwrap();
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(
        report["particles"]
            .as_str()
            .is_some_and(|s| s.starts_with("up to ")),
        "{report}"
    );
    let out = Command::new(env!("CARGO_BIN_EXE_ellipdem"))
        .arg("check")
        .output()
        .unwrap();
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["particles"], 900);
}

/// A bandwidth that is not a positive finite number is refused naming the option, before any
/// benchmark runs.
#[test]
fn bench_refuses_a_meaningless_bandwidth() {
    for value in ["0", "-3e12", "inf", "NaN"] {
        let out = Command::new(env!("CARGO_BIN_EXE_ellipdem"))
            .args(["bench", "--quick", &format!("--bandwidth={value}")])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{value}: {err}");
        assert!(
            err.contains("--bandwidth") && err.contains("above 0"),
            "{value}: {err}"
        );
    }
}
