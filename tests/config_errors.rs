//! Scene validation: every documented error names the field, the value
//! and the allowed range, exits non-zero and never panics; generated malformed scenes
//! (wrong types, negative sizes, NaN, orifice wider than the hopper, dt above the
//! stability limit) all fail cleanly.

use ellipdem::config::scene::{self, DEFAULT_SCENE};
use ellipdem::scene::Scene;
use serde_json::Value;
use std::process::Command;

fn check(args: &[&str]) -> (i32, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_ellipdem"))
        .arg("check")
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn documented_errors_name_field_value_and_range() {
    let cases: &[(&str, &str, &str)] = &[
        ("hopper.diameter=-0.1", "hopper.diameter", "-0.1"),
        (
            "hopper.orifice_diameter=0.07",
            "hopper.orifice_diameter",
            "below hopper.diameter",
        ),
        (
            "hopper.orifice_diameter=0",
            "hopper.orifice_diameter",
            "(0,",
        ),
        ("particles.count=0", "particles.count", "[1,"),
        ("particles.count=12.5", "particles.count", "whole number"),
        ("particles.fill_height=0.1", "particles.count", "not both"),
        ("particles.density=NaN", "particles.density", "\"NaN\""),
        ("particles.density=-5", "particles.density", "[1, 100000]"),
        (
            "particles.shape.aspect_ratio=6",
            "particles.shape.aspect_ratio",
            "[0.2, 5]",
        ),
        (
            "particles.shape.kind=cube",
            "particles.shape.kind",
            "\"sphere\"",
        ),
        (
            "particles.shape.diameter=0.01",
            "particles.shape.diameter",
            "not used by this shape kind",
        ),
        (
            "particles.shape.equivalent_diameter=0.04",
            "particles.shape",
            "shorter than half the hopper",
        ),
        (
            "material.poisson_ratio=0.5",
            "material.poisson_ratio",
            "[0, 0.5)",
        ),
        (
            "material.youngs_modulus=\"soft\"",
            "material.youngs_modulus",
            "\"soft\"",
        ),
        (
            "material.restitution=0.5",
            "material.restitution",
            "not both",
        ),
        (
            "wall_material.sliding_friction=-1",
            "wall_material.sliding_friction",
            "[0, 10]",
        ),
        ("time.dt=0.01", "time.dt", "suggested dt"),
        ("time.dt=soon", "time.dt", "\"auto\""),
        ("time.dt_fraction=0.9", "time.dt_fraction", "(0, 0.5]"),
        (
            "time.dt_radius=\"tip\"",
            "time.dt_radius",
            "\"curvature\", \"semi_axis\", \"equivalent\"",
        ),
        (
            "discharge.mode=drain",
            "discharge.mode",
            "\"steady\", \"empty\"",
        ),
        (
            "discharge.measure_from=5",
            "discharge.measure_from",
            "below discharge.duration",
        ),
        ("output.every=0", "output.every", "(0, inf)"),
        ("contact.overlap=exact", "contact.overlap", "\"projected\""),
        (
            "gpu.contact_capacity=2",
            "gpu.contact_capacity",
            "[4, 1024]",
        ),
        ("gpu.pair_records=0", "gpu.pair_records", "[1, 1024]"),
        (
            "hopper.orifice_diamter=0.02",
            "hopper.orifice_diamter",
            "did you mean `hopper.orifice_diameter`",
        ),
        ("fill.sead=3", "fill.sead", "did you mean `fill.seed`"),
        ("hopper=3", "hopper", "a JSON object"),
        ("noequals", "--set", "path=value"),
    ];
    for (set, field, allowed) in cases {
        let (code, err) = check(&["--set", set]);
        assert_eq!(code, 2, "--set {set}: {err}");
        assert!(
            err.contains(&format!("`{field}`")),
            "--set {set}: expected field `{field}` in: {err}"
        );
        assert!(
            err.contains(allowed),
            "--set {set}: expected `{allowed}` in: {err}"
        );
        assert!(!err.contains("panicked"), "{err}");
    }
    // Restitution outside the calibrated range, given alone.
    let (code, err) = check(&[
        "--set",
        "material.normal_damping=null",
        "--set",
        "material.restitution=0.01",
    ]);
    assert_eq!(code, 2);
    assert!(
        err.contains("`material.restitution`") && err.contains("[0.05, 1]"),
        "{err}"
    );
}

#[test]
fn malformed_files_fail_cleanly() {
    let dir = std::env::temp_dir().join(format!("ellipdem-cfg-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for (name, text, expect) in [
        ("truncated", "{\"hopper\": {", "malformed JSON"),
        ("array", "[1, 2]", "a JSON object"),
        ("nohopper", "{\"particles\": {\"count\": 3}}", "`hopper`"),
        ("nan", "{\"hopper\": {\"diameter\": NaN}}", "malformed JSON"),
    ] {
        let path = dir.join(format!("{name}.json"));
        std::fs::write(&path, text).unwrap();
        let (code, err) = check(&[path.to_str().unwrap()]);
        assert_eq!(code, 2, "{name}: {err}");
        assert!(err.contains(expect), "{name}: expected `{expect}` in {err}");
    }
    let (code, err) = check(&["/nonexistent/scene.json"]);
    assert_ne!(code, 0);
    assert!(err.contains("/nonexistent/scene.json"), "{err}");
}

/// Every numeric leaf of the default scene replaced by wrong types and bad numbers:
/// wrong types always fail naming the leaf; numbers either pass or fail naming a
/// field; nothing panics.
#[test]
fn generated_malformed_scenes() {
    let root: Value = serde_json::from_str(DEFAULT_SCENE).unwrap();
    let mut leaves = Vec::new();
    fn walk(v: &Value, path: String, out: &mut Vec<String>) {
        match v {
            Value::Object(m) => {
                for (k, x) in m {
                    walk(
                        x,
                        if path.is_empty() {
                            k.clone()
                        } else {
                            format!("{path}.{k}")
                        },
                        out,
                    )
                }
            }
            Value::Number(_) => out.push(path),
            _ => {}
        }
    }
    walk(&root, String::new(), &mut leaves);
    assert!(leaves.len() > 15, "{leaves:?}");
    let mut checked = 0;
    for leaf in &leaves {
        for bad in [
            "\"text\"",
            "[1]",
            "{\"a\": 1}",
            "true",
            "-1",
            "0",
            "1e300",
            "-1e-300",
        ] {
            let set = format!("{leaf}={bad}");
            let outcome = std::panic::catch_unwind(|| {
                scene::parse(DEFAULT_SCENE, "default", std::slice::from_ref(&set))
                    .and_then(Scene::from_config)
            });
            let result = outcome.unwrap_or_else(|_| panic!("--set {set} panicked"));
            let wrong_type = bad.starts_with('"')
                || bad.starts_with('[')
                || bad.starts_with('{')
                || bad == "true";
            match result {
                Err(e) => {
                    let text = e.to_string();
                    assert!(text.starts_with("invalid `"), "--set {set}: {text}");
                    if wrong_type {
                        assert!(text.contains(&format!("`{leaf}`")), "--set {set}: {text}");
                    }
                }
                Ok(_) => assert!(!wrong_type, "--set {set} was accepted"),
            }
            checked += 1;
        }
    }
    assert!(checked > 100);
}
