//! `ellipdem adapters` and `ellipdem contact FILE.json --backend gpu`: the same cases and JSON
//! format as the CPU backend, through the WGSL contact kernel.

mod common;
mod gpu_support;

use serde_json::Value;
use std::process::Command;

const CASES: &str = r#"{"cases": [
  {"id": "spheres", "kind": "pair",
   "body_i": {"semi_axes": [0.005, 0.005, 0.005], "center": [0, 0, 0], "quaternion": [1, 0, 0, 0]},
   "body_j": {"semi_axes": [0.005, 0.005, 0.005], "center": [0.0099, 0, 0], "quaternion": [2, 0, 0, 0]}},
  {"id": "ellipsoids", "kind": "pair",
   "body_i": {"semi_axes": [0.003, 0.002, 0.001], "center": [0.1, 0.05, 0.2], "quaternion": [0.9, 0.1, 0.3, -0.2]},
   "body_j": {"semi_axes": [0.002, 0.002, 0.004], "center": [0.1045, 0.051, 0.2005], "quaternion": [0.5, -0.4, 0.1, 0.7]}},
  {"id": 7, "kind": "plane",
   "body_i": {"semi_axes": [0.003, 0.002, 0.001], "center": [0, 0, 0.0009], "quaternion": [1, 0, 0, 0]},
   "plane": {"point": [0, 0, 0], "normal": [0, 0, 2]}},
  {"id": "wall", "kind": "cylinder",
   "body_i": {"semi_axes": [0.004, 0.002, 0.002], "center": [0.1465, 0, 0.2], "quaternion": [1, 0, 0, 0]},
   "cylinder": {"axis_point": [0, 0, 0], "axis_direction": [0, 0, 1], "radius": 0.15}},
  {"id": "apart", "kind": "pair",
   "body_i": {"semi_axes": [0.005, 0.004, 0.003], "center": [0, 0, 0], "quaternion": [1, 0, 0, 0]},
   "body_j": {"semi_axes": [0.005, 0.004, 0.003], "center": [0.02, 0, 0], "quaternion": [1, 0, 0, 0]}}
]}"#;

fn run(args: &[&str], input: Option<&str>) -> (i32, String, String) {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_ellipdem"));
    cmd.args(args);
    if let Some(text) = input {
        let path =
            std::env::temp_dir().join(format!("ellipdem-gpu-cli-{}.json", std::process::id()));
        std::fs::write(&path, text).unwrap();
        cmd.arg(&path);
    }
    let out = cmd.output().unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn adapters_are_listed_with_their_limits() {
    let Some(ctx) = gpu_support::context() else {
        return;
    };
    let (code, out, err) = run(&["adapters"], None);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains(&ctx.info.name), "{out}");
    assert!(out.contains("max_storage_buffer_binding_size"), "{out}");
    assert!(
        out.lines().next().unwrap().starts_with("* "),
        "the preferred adapter comes first: {out}"
    );
}

/// Every field of every case agrees with the CPU backend within the f32 tolerances of
/// tests/gpu_kernels.rs (8 eps x size for lengths and points, 8 eps ar^2 for the normal and R*),
/// and the output has the same shape (ids, contact flags, nulls when apart).
#[test]
fn contact_cases_through_the_gpu_kernel_match_the_cpu_backend() {
    if gpu_support::context().is_none() {
        return;
    }
    let args = |backend: &'static str| vec!["contact", "--backend", backend];
    let (code, gpu_out, err) = run(&args("gpu"), Some(CASES));
    assert_eq!(code, 0, "{err}");
    assert!(
        err.contains("GPU adapter:") && err.contains("max_storage_buffer_binding_size"),
        "adapter report on stderr: {err}"
    );
    let (_, cpu_out, _) = run(&args("cpu"), Some(CASES));
    let gpu: Value = serde_json::from_str(&gpu_out).unwrap();
    let cpu: Value = serde_json::from_str(&cpu_out).unwrap();
    let (g, c) = (
        gpu["results"].as_array().unwrap(),
        cpu["results"].as_array().unwrap(),
    );
    assert_eq!(g.len(), c.len());
    let eps = f32::EPSILON as f64;
    // Largest semi-axis 5 mm, aspect ratio up to 4.
    let (size, ar) = (0.005, 4.0);
    for (a, b) in g.iter().zip(c) {
        assert_eq!(a["id"], b["id"]);
        assert_eq!(a["contact"], b["contact"], "{}", a["id"]);
        assert_eq!(a["converged"], true);
        if b["contact"] == false {
            assert!(a["normal"].is_null() && a["delta"] == 0.0);
            continue;
        }
        let num = |v: &Value| v.as_f64().unwrap();
        assert!(
            (num(&a["delta"]) - num(&b["delta"])).abs() <= 8.0 * eps * size,
            "{}: delta",
            a["id"]
        );
        assert!(
            (num(&a["r_star"]) / num(&b["r_star"]) - 1.0).abs() <= 8.0 * eps * ar * ar,
            "{}: r_star",
            a["id"]
        );
        for key in ["contact_point", "ci", "cj"] {
            for k in 0..3 {
                assert!(
                    (num(&a[key][k]) - num(&b[key][k])).abs() <= 8.0 * eps * size,
                    "{}: {key}",
                    a["id"]
                );
            }
        }
        for k in 0..3 {
            assert!(
                (num(&a["normal"][k]) - num(&b["normal"][k])).abs() <= 8.0 * eps * ar * ar,
                "{}: normal",
                a["id"]
            );
        }
    }
}
