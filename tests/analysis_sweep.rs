//! `ellipdem sweep` and `ellipdem fit`: grid expansion, the aspect-ratio
//! mapping, resumability and `--emit-commands`, input errors that name the field,
//! sweep.csv collection, the Beverloo fit of a collected sweep with known C and k,
//! and a real two-point sweep run end to end through the binary.

use ellipdem::config::scene;
use ellipdem::sweep::{self, PointState};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::process::Command;

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("ellipdem-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

const BASE: &str = r#"{
  "name": "tiny",
  "hopper": { "diameter": 0.04, "orifice_diameter": 0.02 },
  "particles": { "count": 120, "shape": { "kind": "sphere", "diameter": 0.005 } },
  "material": { "youngs_modulus": 2e6, "poisson_ratio": 0.3 },
  "fill": { "seed": 3, "max_time": 3.0 },
  "discharge": { "mode": "steady", "duration": 0.25, "measure_from": 0.05 },
  "output": { "every": 0.01, "snapshot_every": 0, "checkpoint_every": 0.1 }
}"#;

/// `ellipdem sweep FILE --backend cpu --quiet`, to be run.
fn cpu_sweep(file: &Path) -> Command {
    let mut command = Command::new(env!("CARGO_BIN_EXE_ellipdem"));
    command.args([
        "sweep",
        file.to_str().unwrap(),
        "--backend",
        "cpu",
        "--quiet",
    ]);
    command
}

fn write_sweep(dir: &Path, grid: Value, set: Value) -> PathBuf {
    let base = dir.join("base.json");
    std::fs::write(&base, BASE).unwrap();
    let file = dir.join("sweep.json");
    let text = json!({"sweep": {"base": base, "out": dir.join("out"), "grid": grid, "set": set}});
    std::fs::write(&file, text.to_string()).unwrap();
    file
}

#[test]
fn grid_expands_with_aspect_ratio_mapped_to_shapes() {
    let dir = temp("sweep-grid");
    let file = write_sweep(
        &dir,
        json!({"particles.shape.aspect_ratio": [1, 2.0], "hopper.orifice_diameter": [0.02, 0.024]}),
        json!({"discharge.duration": 0.5}),
    );
    let s = sweep::load(&file).unwrap();
    assert_eq!(s.points.len(), 4);
    let names: Vec<&str> = s.points.iter().map(|p| p.name.as_str()).collect();
    // Keys in sorted order (hopper.* before particles.*), the last varying fastest.
    assert_eq!(
        names,
        [
            "d0-0.02_ar-1",
            "d0-0.02_ar-2.0",
            "d0-0.024_ar-1",
            "d0-0.024_ar-2.0"
        ]
    );
    let sphere = &s.points[0].config;
    assert_eq!(sphere.shape, scene::ShapeConfig::Sphere { diameter: 0.005 });
    let spheroid = &s.points[1].config;
    assert_eq!(
        spheroid.shape,
        scene::ShapeConfig::Spheroid {
            aspect_ratio: 2.0,
            equivalent_diameter: 0.005
        }
    );
    assert_eq!(s.points[2].config.orifice_diameter, 0.024);
    assert_eq!(s.points[0].config.discharge_duration, 0.5);
    assert_eq!(s.points[3].config.name, "tiny_d0-0.024_ar-2.0");
    // The overrides reproduce the point through the same parser `ellipdem run` uses.
    let again = scene::parse(BASE, "tiny", &s.points[3].overrides).unwrap();
    assert_eq!(again, s.points[3].config);
    assert!(s.points.iter().all(|p| p.state() == PointState::Pending));
}

#[test]
fn emit_commands_skips_finished_points_and_resumes_partial_ones() {
    let dir = temp("sweep-emit");
    let file = write_sweep(
        &dir,
        json!({"hopper.orifice_diameter": [0.018, 0.02, 0.022]}),
        json!({}),
    );
    let s = sweep::load(&file).unwrap();
    let lines = sweep::emit_commands(&s, "ellipdem", ellipdem::run::Backend::Cpu).unwrap();
    assert_eq!(lines.len(), 3);
    assert!(lines[0].starts_with("ellipdem run "), "{}", lines[0]);
    assert!(
        lines[0].contains("--set hopper.orifice_diameter=0.018"),
        "{}",
        lines[0]
    );
    assert!(
        lines[0].contains("--set 'name=\"tiny_d0-0.018\"'"),
        "{}",
        lines[0]
    );
    assert!(lines[0].contains(&format!("--out {}", s.points[0].dir.display())));
    // Point 0 finished (a summary of its scene), point 1 interrupted (a checkpoint).
    std::fs::create_dir_all(&s.points[0].dir).unwrap();
    std::fs::write(
        s.points[0].dir.join("summary.json"),
        json!({"scene": s.points[0].config.source}).to_string(),
    )
    .unwrap();
    std::fs::create_dir_all(&s.points[1].dir).unwrap();
    std::fs::write(
        s.points[1].dir.join("checkpoint.json"),
        json!({"scene": s.points[1].config.source}).to_string(),
    )
    .unwrap();
    let lines = sweep::emit_commands(&s, "ellipdem", ellipdem::run::Backend::Cpu).unwrap();
    assert_eq!(lines.len(), 2, "{lines:?}");
    assert!(
        lines[0].contains("--resume") && lines[0].contains("d0-0.02"),
        "{}",
        lines[0]
    );
    assert!(lines[1].contains("hopper.orifice_diameter=0.022"));
    // A folder holding another scene's run is an error, not silently reused.
    std::fs::create_dir_all(&s.points[2].dir).unwrap();
    std::fs::write(
        s.points[2].dir.join("summary.json"),
        json!({"scene": s.points[0].config.source}).to_string(),
    )
    .unwrap();
    let e = sweep::emit_commands(&s, "ellipdem", ellipdem::run::Backend::Cpu)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("different scene") && e.contains("hopper.orifice_diameter"),
        "{e}"
    );
}

#[test]
fn bad_sweep_files_name_the_field() {
    let dir = temp("sweep-errors");
    let base = dir.join("base.json");
    std::fs::write(&base, BASE).unwrap();
    let check = |body: Value, needles: &[&str]| {
        let e = sweep::parse(&json!({ "sweep": body }).to_string(), "s.json")
            .unwrap_err()
            .to_string();
        for n in needles {
            assert!(e.contains(n), "`{n}` not in: {e}");
        }
    };
    check(
        json!({"out": "x", "grid": {"fill.seed": [1]}}),
        &["sweep.base", "missing"],
    );
    check(
        json!({"base": base, "out": "x", "grid": {}}),
        &["sweep.grid"],
    );
    check(
        json!({"base": base, "out": "x", "grid": {"fill.seed": []}}),
        &["sweep.grid.fill.seed", "non-empty"],
    );
    check(
        json!({"base": base, "out": "x", "grid": {"fill.seed": [1]}, "sets": {}}),
        &["sweep.sets", "unknown"],
    );
    check(
        json!({"base": base, "out": "x", "grid": {"hopper.orifice_diameter": [0.05]}}),
        &["hopper.orifice_diameter", "0.05", "below hopper.diameter"],
    );
    check(
        json!({"base": base, "out": "x", "grid": {"particles.shape.aspect_ratio": [9.0]}}),
        &["particles.shape.aspect_ratio", "9", "0.2"],
    );
    check(
        json!({"base": base, "out": "x", "grid": {"fill.seed": [1, 1]}}),
        &["sweep.grid", "uniquely"],
    );
    check(
        json!({"base": base, "out": "x", "grid": {"output.dir": ["a b", "a_b"]}}),
        &["sweep.grid", "uniquely"],
    );
    check(
        json!({"base": base, "out": "x", "grid": {"fill.seed": [1]}, "set": {"fill.seed": 2}}),
        &["sweep.set.fill.seed", "not both"],
    );
    let e = sweep::parse("{\"sweep\": [1]}", "s.json")
        .unwrap_err()
        .to_string();
    assert!(e.contains("sweep"), "{e}");
}

/// Fake summaries with rates from Beverloo (C = 0.6, k = 1.6) and 1% errors,
/// collected into sweep.csv, then `ellipdem fit`: C and k come back, fit.json and
/// the plots are written and well formed; a jammed point is excluded by line.
#[test]
fn collected_sweep_fits_back_known_c_and_k() {
    let dir = temp("sweep-fit");
    let file = write_sweep(
        &dir,
        json!({"particles.shape.aspect_ratio": [0.5, 1, 2], "hopper.orifice_diameter": [0.016, 0.018, 0.02, 0.022, 0.024]}),
        json!({}),
    );
    let s = sweep::load(&file).unwrap();
    for (i, p) in s.points.iter().enumerate() {
        let ar = ellipdem::sweep::aspect_ratio(&p.config.shape).unwrap();
        let (c, k) = (0.6 - 0.04 * ar.ln().powi(2), 1.6 + 0.2 * ar.ln().powi(2));
        let rho = 1500.0;
        let d0 = p.config.orifice_diameter;
        let w = c * rho * 9.81f64.sqrt() * (d0 - k * 0.005).powf(2.5);
        let status = if i == 0 { "jammed" } else { "steady" };
        std::fs::create_dir_all(&p.dir).unwrap();
        let summary = json!({
            "scene": p.config.source, "particles_inserted": 120, "bulk_density": rho, "packing_fraction": 0.6,
            "bed": {"surface_height": 0.03}, "backend": "cpu", "wall_time_seconds": 1.0,
            "discharge": {"status": status, "rate": if i == 0 { Value::Null } else { json!(w) },
                          "rate_standard_error": if i == 0 { Value::Null } else { json!(0.01 * w) },
                          "stop_reason": "duration", "discharged_count": 100, "events_in_window": 90, "window": [0.1, 1.0]},
        });
        std::fs::write(p.dir.join("summary.json"), summary.to_string()).unwrap();
    }
    let bin = env!("CARGO_BIN_EXE_ellipdem");
    let out = Command::new(bin)
        .args(["sweep", file.to_str().unwrap(), "--collect-only", "--quiet"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let csv_path = s.out.join("sweep.csv");
    let csv = std::fs::read_to_string(&csv_path).unwrap();
    assert_eq!(csv.lines().count(), 16);
    assert!(csv.lines().next().unwrap().starts_with(
        "point,hopper.orifice_diameter,particles.shape.aspect_ratio,aspect_ratio,orifice_diameter"
    ));
    let out = Command::new(bin)
        .args(["fit", csv_path.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("line 2: status `jammed`"));
    let fit: Value =
        serde_json::from_str(&std::fs::read_to_string(s.out.join("fit.json")).unwrap()).unwrap();
    let per = fit["per_aspect_ratio"].as_array().unwrap();
    assert_eq!(per.len(), 3);
    for f in per {
        let ar = f["aspect_ratio"].as_f64().unwrap();
        let c = f["c"].as_f64().unwrap();
        let k = f["k"].as_f64().unwrap();
        assert!((c - (0.6 - 0.04 * ar.ln().powi(2))).abs() < 1e-6, "{f}");
        assert!((k - (1.6 + 0.2 * ar.ln().powi(2))).abs() < 1e-5, "{f}");
    }
    assert_eq!(per[0]["points"], 4, "the jammed point is left out");
    // ... of the fit, but not of the record: its point has a jamming probability of 1.
    let fills = fit["fills"].as_array().unwrap();
    assert_eq!(fills.len(), 15);
    let jammed: Vec<&Value> = fills.iter().filter(|g| g["jammed"] == 1).collect();
    assert_eq!(jammed.len(), 1, "{fills:?}");
    assert_eq!(jammed[0]["jamming_probability"], 1.0);
    assert!(jammed[0]["merged"].is_null() && jammed[0]["mean_rate"].is_null());
    let law = &fit["c_of_ar"];
    assert!(
        (law["coefficients"][2].as_f64().unwrap() + 0.04).abs() < 1e-5,
        "{law}"
    );
    assert!(law["extremum"]["maximum"].as_bool().unwrap());
    for svg in ["beverloo.svg", "c_k.svg"] {
        check_svg(&s.out.join(svg));
    }
    // Two CSVs are fitted together: the same rows split over two files give the same
    // fit, and excluded rows are named with their file.
    let lines: Vec<&str> = csv.lines().collect();
    let (first, second) = (dir.join("first.csv"), dir.join("second.csv"));
    std::fs::write(&first, lines[..8].join("\n") + "\n").unwrap();
    std::fs::write(
        &second,
        [&[lines[0]], &lines[8..]].concat().join("\n") + "\n",
    )
    .unwrap();
    let split_out = dir.join("split_fit");
    let out = Command::new(bin)
        .args(["fit", first.to_str().unwrap(), second.to_str().unwrap()])
        .args(["--out", split_out.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("first.csv: line 2: status `jammed`"));
    let split: Value =
        serde_json::from_str(&std::fs::read_to_string(split_out.join("fit.json")).unwrap())
            .unwrap();
    // (Residuals carry per-file line numbers, so compare the fitted numbers.)
    for (a, b) in split["per_aspect_ratio"]
        .as_array()
        .unwrap()
        .iter()
        .zip(fit["per_aspect_ratio"].as_array().unwrap())
    {
        for key in [
            "aspect_ratio",
            "points",
            "c",
            "k",
            "c_ci95",
            "k_ci95",
            "dof",
        ] {
            assert_eq!(a[key], b[key], "{key}");
        }
    }
    assert_eq!(split["shared_k"]["k"], fit["shared_k"]["k"]);
    assert_eq!(
        split["shared_k"]["per_aspect_ratio"],
        fit["shared_k"]["per_aspect_ratio"]
    );
    // Bad CSV input names the line and column.
    let bad = dir.join("bad.csv");
    std::fs::write(&bad, csv.replace("0.016,", "0.016x,")).unwrap();
    let out = Command::new(bin)
        .args(["fit", bad.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("line ") && err.contains("0.016x"), "{err}");
}

/// Minimal XML well-formedness for SVG: one root `<svg>`, tags balanced and
/// properly nested, attribute values quoted, no stray `<` or `&` in text.
pub fn check_svg(path: &Path) {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut stack: Vec<String> = Vec::new();
    let mut rest = text.trim_start();
    if rest.starts_with("<?xml") {
        rest = &rest[rest.find("?>").expect("unterminated xml declaration") + 2..];
    }
    let mut roots = 0;
    while let Some(start) = rest.find('<') {
        let between = &rest[..start];
        assert!(
            !between.contains('>'),
            "{}: stray '>' in text",
            path.display()
        );
        for (i, _) in between.match_indices('&') {
            let tail = &between[i..];
            assert!(
                ["&amp;", "&lt;", "&gt;", "&quot;", "&apos;", "&#"]
                    .iter()
                    .any(|e| tail.starts_with(e)),
                "{}: bare '&' in text",
                path.display()
            );
        }
        let end = rest[start..].find('>').expect("unterminated tag") + start;
        let tag = &rest[start + 1..end];
        rest = &rest[end + 1..];
        if tag.starts_with("!--") {
            continue;
        }
        if let Some(name) = tag.strip_prefix('/') {
            let open = stack
                .pop()
                .unwrap_or_else(|| panic!("{}: closing </{name}> without opening", path.display()));
            assert_eq!(open, name.trim(), "{}: mis-nested tags", path.display());
            continue;
        }
        let self_closing = tag.ends_with('/');
        let body = tag.trim_end_matches('/');
        let name = body.split_whitespace().next().unwrap_or("").to_string();
        assert!(!name.is_empty(), "{}: empty tag", path.display());
        // Attributes: name="value" pairs with balanced quotes.
        assert_eq!(
            body.matches('"').count() % 2,
            0,
            "{}: unbalanced quotes in <{name}>",
            path.display()
        );
        if stack.is_empty() {
            roots += 1;
            assert_eq!(name, "svg", "{}: root element is <{name}>", path.display());
        }
        if !self_closing {
            stack.push(name);
        }
    }
    assert!(stack.is_empty(), "{}: unclosed {stack:?}", path.display());
    assert_eq!(roots, 1, "{}: {roots} root elements", path.display());
    assert!(text.len() > 500, "{}: suspiciously small", path.display());
}

/// A real two-point sweep through the binary (120 spheres, 0.25 s of discharge
/// each, about 15-30 s in all on two cores): both points run, sweep.csv holds their
/// measured rates and bulk densities, each folder has the field and wall-stress
/// outputs (CSV, SVG), and running the sweep again runs nothing.
#[test]
fn real_two_point_sweep_runs_and_resumes() {
    let dir = temp("sweep-real");
    let file = write_sweep(
        &dir,
        json!({"hopper.orifice_diameter": [0.02, 0.024]}),
        json!({}),
    );
    let out = cpu_sweep(&file).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("2 run"),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    let s = sweep::load(&file).unwrap();
    let table = sweep::parse_csv(
        &std::fs::read_to_string(s.out.join("sweep.csv")).unwrap(),
        "sweep.csv",
    )
    .unwrap();
    let col = |name: &str| table.header.iter().position(|h| h == name).unwrap();
    assert_eq!(table.rows.len(), 2);
    for (row, p) in table.rows.iter().zip(&s.points) {
        let rho: f64 = row[col("bulk_density")].parse().unwrap();
        assert!(rho > 1000.0 && rho < 1800.0, "bulk density {rho}");
        assert!(
            row[col("status")] != "pending" && row[col("status")] != "failed",
            "{row:?}"
        );
        assert_eq!(row[col("aspect_ratio")], "1");
        for f in ["summary.json", "fields.csv", "wall_stress.csv"] {
            assert!(
                p.dir.join(f).exists(),
                "{} missing in {}",
                f,
                p.dir.display()
            );
        }
        for f in [
            "velocity_map.svg",
            "solid_fraction_map.svg",
            "wall_stress.svg",
        ] {
            check_svg(&p.dir.join(f));
        }
        let summary: Value =
            serde_json::from_str(&std::fs::read_to_string(p.dir.join("summary.json")).unwrap())
                .unwrap();
        let fields = &summary["analysis"]["flow_fields"];
        // A 0.2 s window sampled every 0.02 s.
        assert!(fields["samples"].as_u64().unwrap() >= 9, "{fields}");
        // Mass conservation on a real run: the field holds the particle volume counted.
        let (a, b) = (
            fields["integrated_solid_volume"].as_f64().unwrap(),
            fields["particle_volume_in_grid"].as_f64().unwrap(),
        );
        assert!((a / b - 1.0).abs() < 1e-12, "{a} vs {b}");
        assert!(
            summary["analysis"]["wall_stress"]["settled"]["weight"]
                .as_f64()
                .unwrap()
                > 0.0
        );
        // The discharge wall-stress scalars reach sweep.csv as they are in summary.json;
        // a bed pressing outward gives a positive normal stress, and the side wall carries
        // a fraction of the weight (Janssen: between 0 and 1).
        let ws = &summary["analysis"]["wall_stress"]["discharge"];
        let sigma = ws["mean_side_normal_stress"].as_f64().unwrap();
        let share = ws["side_wall_weight_share"].as_f64().unwrap();
        assert!(sigma > 0.0 && share > -0.1 && share < 1.0, "{ws}");
        assert_eq!(row[col("side_normal_stress_discharge")], sigma.to_string());
        assert_eq!(row[col("wall_weight_share_discharge")], share.to_string());
    }
    let out = cpu_sweep(&file).output().unwrap();
    assert!(out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("0 run"),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
}

/// Every shipped sweep (configs/sweeps/) parses and every point's scene validates;
/// relative paths resolve from the repository root, where cargo runs the tests.
#[test]
fn shipped_sweeps_are_valid() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/sweeps");
    let mut checked = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "json") {
            let s = sweep::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            assert!(!s.points.is_empty());
            checked += 1;
        }
    }
    assert!(checked >= 3, "{checked} sweeps");
    let s = sweep::load(&dir.join("reduced_ar_d0.json")).unwrap();
    assert_eq!(s.points.len(), 21);
    // `set.name` is the prefix of the points' scene names.
    assert_eq!(s.points[0].config.name, "reduced_d0-0.021_ar-0.3");
    assert_eq!(
        s.points[0].config.shape,
        scene::ShapeConfig::Spheroid {
            aspect_ratio: 0.3,
            equivalent_diameter: 0.006
        }
    );
}

/// The field maps and the wall-stress plot from synthetic inputs (a stagnant wedge
/// at 45 degrees; an exact Janssen profile) are written and well formed, and the map
/// carries the stagnant outline.
#[test]
fn field_and_stress_plots_from_synthetic_inputs() {
    use ellipdem::analysis::fields::{Fields, Grid};
    use ellipdem::analysis::wall_stress::{fit_janssen, StressProfile};
    use ellipdem::analysis::zones::{flow_zones, ZoneSettings};
    let dir = temp("plots");
    let grid = Grid::new(0.04, 0.0025, 0.08);
    let n = grid.len();
    let mut flow = vec![0.3; n];
    for iz in 0..grid.n_z {
        for ir in 0..grid.n_r {
            let h = grid.r_center(ir) - 0.015;
            if grid.z_center(iz) < h {
                flow[grid.index(ir, iz)] = 0.3 * ((grid.z_center(iz) - h) / 0.002).exp();
            }
        }
    }
    let nan = vec![f64::NAN; n];
    let f = Fields {
        grid,
        samples: 5,
        solid_fraction: (0..n)
            .map(|k| 0.55 + 0.05 * ((k % 7) as f64 / 7.0))
            .collect(),
        solid_fraction_settled: vec![0.6; n],
        velocity_r: vec![0.0; n],
        velocity_z: flow.iter().map(|v| -v).collect(),
        velocity_theta: vec![0.0; n],
        speed: flow.clone(),
        flow_speed: flow,
        granular_temperature: vec![0.0; n],
        coordination: vec![5.0; n],
        wall_coordination: vec![0.0; n],
        p2_flow: nan.clone(),
        p2_vertical: nan,
        band_mean: vec![4.0; n],
        band_std: vec![0.1; n],
        labelled_fraction: vec![1.0; n],
        particle_volume: 0.0,
    };
    let zones = flow_zones(&f, &ZoneSettings::default(), 0.01, 0.005, 0.08);
    assert!(zones.angle_deg.is_some());
    let files = ellipdem::plot::field_maps(&dir, &f, &zones, 0.01).unwrap();
    for name in &files {
        check_svg(&dir.join(name));
    }
    let map = std::fs::read_to_string(dir.join("velocity_map.svg")).unwrap();
    assert!(map.contains("stagnant zone boundary"), "no outline legend");
    // An exact Janssen bed: mu_w 0.4, K 0.5, rho_b 1500, D 40 mm, H 80 mm.
    let heights: Vec<f64> = (0..16).map(|i| 0.0025 + 0.005 * i as f64).collect();
    let lambda = 0.04 / (4.0 * 0.2);
    let sv: Vec<f64> = heights
        .iter()
        .map(|z| 1500.0 * 9.81 * lambda * (1.0 - (-(0.08 - z).max(0.0) / lambda).exp()))
        .collect();
    let profile = StressProfile {
        samples: 1,
        side_normal: sv.iter().map(|s| 0.5 * s).collect(),
        side_shear: sv.iter().map(|s| 0.2 * s).collect(),
        side_hoop: vec![0.0; 16],
        side_contacts: vec![3.0; 16],
        vertical: sv,
        radii: vec![0.0025, 0.0075, 0.0125, 0.0175],
        bottom_area: vec![1e-4; 4],
        bottom_normal: vec![f64::NAN, 900.0, 950.0, 800.0],
        bottom_shear: vec![f64::NAN, 5.0, 3.0, 8.0],
        bottom_contacts: vec![0.0, 2.0, 3.0, 4.0],
        plate_force: 1.0,
        wall_force: 1.0,
        weight: 2.0,
        hopper_radius: 0.02,
        heights,
    };
    let fit = fit_janssen(&profile, 0.08, 1500.0, 9.81, 0.005, 0.4, true).unwrap();
    let path = dir.join("wall_stress.svg");
    ellipdem::plot::wall_stress(&path, &[("synthetic", &profile, Some(&fit))]).unwrap();
    check_svg(&path);
    // The checker itself rejects a truncated file and mis-nested tags.
    let text = std::fs::read_to_string(&path).unwrap();
    for (i, bad) in [
        text[..text.len() / 2].to_string(),
        text.replacen("</svg>", "</g></svg>", 1),
    ]
    .iter()
    .enumerate()
    {
        let p = dir.join(format!("bad{i}.svg"));
        std::fs::write(&p, bad).unwrap();
        assert!(
            std::panic::catch_unwind(|| check_svg(&p)).is_err(),
            "bad{i}.svg passed"
        );
    }
}

/// `"share_beds": true`: three points over two orifices and two seeds need two beds;
/// the sweep fills each once (the second orifice of a seed reuses its bed), and the
/// points' discharges start from those beds (every particle of the bed in the hopper
/// at the opening). `--emit-commands` on a fresh copy fills each bed once, before the
/// points that need it, and each point discharges with `--bed`.
#[test]
fn shared_beds_fill_once_per_fill_identity() {
    let dir = temp("sweep-beds");
    let base = dir.join("base.json");
    std::fs::write(&base, BASE).unwrap();
    let file = dir.join("sweep.json");
    let grid = json!({"hopper.orifice_diameter": [0.02, 0.024], "fill.seed": [3, 4]});
    let text = json!({"sweep": {"base": base, "out": dir.join("out"), "grid": grid,
        "set": {"discharge.duration": 0.08, "discharge.measure_from": 0.02}, "share_beds": true}});
    std::fs::write(&file, text.to_string()).unwrap();
    let s = sweep::load(&file).unwrap();
    assert!(s.share_beds && s.points.len() == 4);
    let lines = sweep::emit_commands(&s, "ellipdem", ellipdem::run::Backend::Cpu).unwrap();
    let fills: Vec<&String> = lines.iter().filter(|l| l.contains(" fill ")).collect();
    assert_eq!(fills.len(), 2, "{lines:#?}");
    assert!(
        lines[0].contains(" fill ") && lines.iter().filter(|l| l.contains("--bed")).count() == 4
    );
    let report = sweep::run_sweep(
        &s,
        &sweep::SweepOptions {
            backend: ellipdem::run::Backend::Cpu,
            quiet: true,
            collect_only: false,
        },
    )
    .unwrap();
    assert!(report.failed.is_empty(), "{:?}", report.failed);
    assert_eq!(
        (report.ran, report.beds_filled, report.beds_reused),
        (4, 2, 2)
    );
    assert!(report.fill_seconds_saved > 0.0);
    for p in &s.points {
        let bed = sweep::beds::bed_dir(&s.out, &p.config);
        let filled = ellipdem::io::bed::read_dump(&bed.join(ellipdem::run::BED_FILE)).unwrap();
        let csv = std::fs::read_to_string(p.dir.join(ellipdem::run::DISCHARGE_CSV)).unwrap();
        let first: Vec<&str> = csv.lines().nth(1).unwrap().split(',').collect();
        assert_eq!(
            first[4].parse::<usize>().unwrap(),
            filled.len(),
            "{}",
            p.name
        );
    }
    let again = sweep::emit_commands(&s, "ellipdem", ellipdem::run::Backend::Cpu).unwrap();
    assert!(again.is_empty(), "{again:#?}");

    // A fill-height scene cannot share beds: the field, the point and the way out.
    let tall = BASE.replace(r#""count": 120"#, r#""fill_height": 0.03"#);
    std::fs::write(&base, tall).unwrap();
    let e = sweep::load(&file).unwrap_err().to_string();
    assert!(
        e.contains("share_beds") && e.contains("fill_height") && e.contains("particles.count"),
        "{e}"
    );
}

/// An interrupt stops the whole sweep, not just its current point: the point checkpoints
/// (it is `partial`, and the same command resumes it), no later point starts, and the
/// command fails naming the interrupt. The first point's discharge is 100 s long, so the
/// signal (sent once that point's output folder holds its first file) lands inside it.
#[test]
fn an_interrupt_stops_the_sweep_at_its_current_point() {
    let dir = temp("sweep-interrupt");
    let file = write_sweep(
        &dir,
        json!({"hopper.orifice_diameter": [0.02, 0.024]}),
        json!({"discharge.duration": 100.0}),
    );
    let s = sweep::load(&file).unwrap();
    let child = cpu_sweep(&file)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let first = &s.points[0].dir;
    let started = std::time::Instant::now();
    while !first.join("discharge.csv").exists() && !first.join("checkpoint.json").exists() {
        assert!(
            started.elapsed().as_secs() < 120,
            "the first point never started"
        );
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    let killed = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains("interrupted") && err.contains("run the same sweep command"),
        "{err}"
    );
    assert_eq!(s.points[0].state(), PointState::Partial, "{err}");
    assert!(
        !s.points[1].dir.join("checkpoint.json").exists(),
        "the second point must not start: {err}"
    );
}
