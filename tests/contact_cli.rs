//! `ellipdem contact FILE.json`: output format, and clear errors on bad input
//! (naming the case and the field, non-zero exit, no panic).

use serde_json::Value;
use std::process::Command;

fn run(input: &str, extra: &[&str]) -> (i32, String, String) {
    let dir = std::env::temp_dir().join(format!(
        "ellipdem-contact-{}-{}",
        std::process::id(),
        input.len()
    ));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(format!(
        "{:x}.json",
        input
            .bytes()
            .fold(0u64, |h, b| h.wrapping_mul(31).wrapping_add(b as u64))
    ));
    std::fs::write(&path, input).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_ellipdem"))
        .arg("contact")
        .arg(&path)
        .args(extra)
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

const CASES: &str = r#"{"cases": [
  {"id": "spheres", "kind": "pair",
   "body_i": {"semi_axes": [0.005, 0.005, 0.005], "center": [0, 0, 0], "quaternion": [1, 0, 0, 0]},
   "body_j": {"semi_axes": [0.005, 0.005, 0.005], "center": [0.0099, 0, 0], "quaternion": [2, 0, 0, 0]},
   "comment": "unknown fields are ignored"},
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

#[test]
fn reports_each_case() {
    let (code, out, err) = run(CASES, &[]);
    assert_eq!(code, 0, "{err}");
    let v: Value = serde_json::from_str(&out).unwrap();
    let r = v["results"].as_array().unwrap();
    assert_eq!(r.len(), 4);
    assert_eq!(r[0]["id"], "spheres");
    assert_eq!(r[0]["contact"], true);
    assert!((r[0]["delta"].as_f64().unwrap() - 1e-4).abs() < 1e-15);
    assert!((r[0]["r_star"].as_f64().unwrap() - 0.0025).abs() < 1e-15);
    assert_eq!(r[0]["normal"][0], 1.0);
    assert_eq!(r[1]["id"], 7);
    assert!((r[1]["delta"].as_f64().unwrap() - 1e-4).abs() < 1e-15);
    // normal from the particle into the wall
    assert_eq!(r[1]["normal"][2], -1.0);
    assert!((r[2]["delta"].as_f64().unwrap() - 5e-4).abs() < 1e-12);
    assert!((r[2]["normal"][0].as_f64().unwrap() - 1.0).abs() < 1e-12);
    assert_eq!(r[2]["converged"], true);
    assert_eq!(r[3]["contact"], false);
    assert_eq!(r[3]["delta"], 0.0);
}

#[test]
fn deepest_distance_overlap_flag() {
    let (code, out, _) = run(CASES, &["--overlap", "deepest_distance"]);
    assert_eq!(code, 0);
    let v: Value = serde_json::from_str(&out).unwrap();
    assert!((v["results"][0]["delta"].as_f64().unwrap() - 1e-4).abs() < 1e-15);
}

#[test]
fn bad_input_names_case_and_field() {
    let body = |axes: &str, q: &str| {
        format!(r#"{{"semi_axes": {axes}, "center": [0,0,0], "quaternion": {q}}}"#)
    };
    let pair = |bi: String| {
        format!(
            r#"{{"cases": [{{"id": 1, "kind": "pair", "body_i": {bi}, "body_j": {}}}]}}"#,
            body("[1,1,1]", "[1,0,0,0]")
        )
    };
    for (input, field) in [
        (pair(body("[0.001, 0, 0.001]", "[1,0,0,0]")), "cases[0].body_i.semi_axes[1]"),
        (pair(body("[0.001, -1, 0.001]", "[1,0,0,0]")), "cases[0].body_i.semi_axes[1]"),
        (pair(body("[0.001, 0.001]", "[1,0,0,0]")), "cases[0].body_i.semi_axes"),
        (pair(body("[0.001, 0.001, 0.001]", "[0,0,0,0]")), "cases[0].body_i.quaternion"),
        (pair(body("[0.001, \"a\", 0.001]", "[1,0,0,0]")), "cases[0].body_i.semi_axes[1]"),
        (r#"{"cases": [{"kind": "pair"}]}"#.to_string(), "cases[0].body_i"),
        (r#"{"cases": [{"kind": "torus", "body_i": {"semi_axes": [1,1,1], "center": [0,0,0], "quaternion": [1,0,0,0]}}]}"#.to_string(), "cases[0].kind"),
        (r#"{"cases": {}}"#.to_string(), "cases"),
        (r#"{"cases": [ {"kind": "pair", "#.to_string(), "malformed JSON"),
        (r#"{"cases": [{"kind": "cylinder", "body_i": {"semi_axes": [1,1,1], "center": [5,0,0], "quaternion": [1,0,0,0]}, "cylinder": {"axis_point": [0,0,0], "axis_direction": [0,0,1], "radius": 1}}]}"#.to_string(), "cases[0].body_i.center"),
        (r#"{"cases": [{"kind": "plane", "body_i": {"semi_axes": [1,1,1], "center": [0,0,1], "quaternion": [1,0,0,0]}, "plane": {"point": [0,0,0], "normal": [0,0,0]}}]}"#.to_string(), "cases[0].plane.normal"),
        (r#"{"cases": [{"kind": "pair", "body_i": {"semi_axes": [1,1,1], "center": [0,0,NaN], "quaternion": [1,0,0,0]}}]}"#.to_string(), "malformed JSON"),
    ] {
        let (code, out, err) = run(&input, &[]);
        assert_eq!(code, 2, "input {input}: stdout {out} stderr {err}");
        assert!(err.contains(field), "input {input}: expected `{field}` in: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
}

/// Hostile cases that were answered wrongly without an error (or, on the GPU, failed
/// with a shader validation error): each is refused naming its case and field, on
/// either backend, before anything is built.
#[test]
fn out_of_range_cases_are_refused_on_both_backends() {
    let case = |i: &str, j: &str| {
        format!(r#"{{"cases": [{{"id": "x", "kind": "pair", "body_i": {i}, "body_j": {j}}}]}}"#)
    };
    let body = |axes: &str, center: &str, q: &str| {
        format!(r#"{{"semi_axes": {axes}, "center": {center}, "quaternion": {q}}}"#)
    };
    let unit = "[1, 0, 0, 0]";
    let sphere = |r: f64, x: f64| body(&format!("[{r}, {r}, {r}]"), &format!("[{x}, 0, 0]"), unit);
    let cases = [
        (
            case(
                &body("[0.003, 0.002, 0.001]", "[0, 0, 0]", "[1e200, 1e200, 0, 0]"),
                &sphere(0.002, 0.004),
            ),
            "cases[0].body_i.quaternion",
        ),
        (
            case(&sphere(0.005, 0.0), &sphere(0.005, 0.0)),
            "cases[0].body_j.center",
        ),
        (
            case(&sphere(0.01, 0.0), &sphere(0.001, 0.002)),
            "cases[0].body_j.center",
        ),
        (
            case(
                &body("[1e300, 1e300, 1e300]", "[0, 0, 0]", unit),
                &sphere(0.002, 0.004),
            ),
            "cases[0].body_i.semi_axes[0]",
        ),
        (
            case(
                &body("[0.01, 1e-4, 1e-4]", "[0, 0, 0]", unit),
                &sphere(0.002, 0.014),
            ),
            "cases[0].body_i.semi_axes",
        ),
    ];
    for (input, field) in &cases {
        for backend in ["cpu", "gpu"] {
            let (code, out, err) = run(input, &["--backend", backend]);
            assert_eq!(code, 2, "{backend} {field}: {out} {err}");
            assert!(
                err.contains(&format!("`{field}`")),
                "{backend} {field}: {err}"
            );
            assert!(err.contains("(case id \"x\")"), "{backend} {field}: {err}");
            assert!(out.is_empty(), "{backend} {field}: {out}");
        }
    }
}
