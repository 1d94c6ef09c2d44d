//! `ellipdem run --bed`: a discharge started from a bed another code settled (a
//! LIGGGHTS dump), with the dump's particles placed at rest and checked against the
//! scene.

use ellipdem::config::scene;
use ellipdem::run::{fill_bed, run_from_bed, Backend, RunOptions, DISCHARGE_CSV, FILL_JSON};
use std::path::{Path, PathBuf};

fn out_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("ellipdem-bed-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

const SCENE: &str = r#"{
  "name": "bed_input",
  "hopper": { "diameter": 0.04, "orifice_diameter": 0.02, "wall_height": 0.1 },
  "particles": { "count": 1, "shape": { "kind": "sphere", "diameter": 0.004 } },
  "material": { "youngs_modulus": 1e6 },
  "discharge": { "mode": "empty", "duration": 0.15, "measure_from": 0.02 },
  "output": { "every": 0.005, "snapshot_every": 0, "checkpoint_every": 0 }
}"#;

/// A simple cubic stack of spheres (radius 2 mm, 4.2 mm apart) inside the 40 mm
/// cylinder, in LIGGGHTS' dump format with the ids shuffled.
fn write_dump(path: &Path, radius: f64, shift_x: f64) -> usize {
    let mut rows = Vec::new();
    for iz in 0..6 {
        for iy in -3i32..=3 {
            for ix in -3i32..=3 {
                let (x, y) = (ix as f64 * 0.0042, iy as f64 * 0.0042);
                if (x * x + y * y).sqrt() + 0.002 > 0.0195 {
                    continue;
                }
                let z = 0.002 + iz as f64 * 0.0042;
                rows.push((x + shift_x, y, z));
            }
        }
    }
    let n = rows.len();
    let mut text = format!(
        "ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n{n}\nITEM: BOX BOUNDS ff ff ff\n-0.02 0.02\n-0.02 0.02\n0 0.1\nITEM: ATOMS id type x y z radius\n"
    );
    for (k, (x, y, z)) in rows.iter().enumerate().rev() {
        text.push_str(&format!("{} 1 {x} {y} {z} {radius}\n", k + 1));
    }
    std::fs::write(path, text).unwrap();
    n
}

fn options(dir: &Path) -> RunOptions {
    RunOptions {
        backend: Backend::Cpu,
        out_dir: Some(dir.to_path_buf()),
        quiet: true,
        stop_after: None,
    }
}

#[test]
fn discharge_starts_from_a_liggghts_dump() {
    let dir = out_dir("ok");
    let dump = dir.join("bed.dump");
    let n = write_dump(&dump, 0.002, 0.0);
    let config = scene::parse(SCENE, "bed_input", &[]).unwrap();
    let summary = run_from_bed(config, &dump, &options(&dir)).unwrap();
    assert!(summary.finished);
    let csv = std::fs::read_to_string(dir.join(DISCHARGE_CSV)).unwrap();
    let first: Vec<&str> = csv.lines().nth(1).unwrap().split(',').collect();
    let last: Vec<&str> = csv.lines().last().unwrap().split(',').collect();
    // The bed set the count, all in the hopper at the opening, and they flow out.
    assert_eq!(first[4].parse::<usize>().unwrap(), n);
    let discharged: usize = last[1].parse().unwrap();
    assert!(discharged > n / 4, "{discharged} of {n} discharged: {csv}");
    assert_eq!(summary.summary["scene"]["particles"]["count"], n);
    assert_eq!(summary.summary["particles"], n);
}

#[test]
fn a_bed_that_does_not_fit_the_scene_is_refused_by_particle() {
    let dir = out_dir("bad");
    let dump = dir.join("bed.dump");
    write_dump(&dump, 0.0025, 0.0);
    let config = scene::parse(SCENE, "bed_input", &[]).unwrap();
    let e = run_from_bed(config, &dump, &options(&dir))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("radius 0.0025 m differs from the scene's particle radius 0.002 m"),
        "{e}"
    );
    write_dump(&dump, 0.002, 0.01);
    let config = scene::parse(SCENE, "bed_input", &[]).unwrap();
    let e = run_from_bed(config, &dump, &options(&dir))
        .unwrap_err()
        .to_string();
    assert!(e.contains("outside the cylinder of radius 0.02 m"), "{e}");
}

/// A small hopper of prolate AR 1.5 spheroids, for `ellipdem fill` and its beds.
const SPHEROIDS: &str = r#"{
  "name": "bed_spheroids",
  "hopper": { "diameter": 0.04, "orifice_diameter": 0.02, "wall_height": 0.1 },
  "particles": {
    "count": 60,
    "shape": { "kind": "spheroid", "aspect_ratio": 1.5, "equivalent_diameter": 0.005 }
  },
  "material": { "youngs_modulus": 1e6 },
  "fill": { "seed": 3, "max_time": 2.0 },
  "discharge": { "mode": "empty", "duration": 0.12, "measure_from": 0.02 },
  "output": { "every": 0.005, "snapshot_every": 0, "checkpoint_every": 0 }
}"#;

/// Fill once, discharge many: `fill_bed` runs the very fill of a whole run (the same
/// bed measurement and fill steps, bit for bit) and writes the settled spheroids with
/// the scene's semi-axes and unit quaternions; discharges through two orifices start
/// from that same bed (all its particles in the hopper at the opening), and the same
/// discharge twice gives the same `discharge.csv` bit for bit.
#[test]
fn one_filled_bed_feeds_several_discharges() {
    let dir = out_dir("fill");
    let config = scene::parse(SPHEROIDS, "bed_spheroids", &[]).unwrap();
    let filled = fill_bed(config, &options(&dir)).unwrap();
    assert_eq!(filled.particles, 60);
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join(FILL_JSON)).unwrap()).unwrap();
    let whole = out_dir("whole");
    let short = [
        "discharge.duration=0.01".to_string(),
        "discharge.measure_from=0".to_string(),
    ];
    let config = scene::parse(SPHEROIDS, "bed_spheroids", &short).unwrap();
    let run = ellipdem::run::run(config, &options(&whole)).unwrap();
    assert_eq!(run.summary["bed"], report["bed"]);
    assert_eq!(run.summary["fill_steps"], report["fill_steps"]);
    let bed = ellipdem::io::bed::read_dump(&filled.path).unwrap();
    assert_eq!(bed.len(), 60);
    let shape = ellipdem::shape::Ellipsoid::spheroid(0.005, 1.5);
    for p in &bed {
        assert_eq!(p.semi_axes, shape.semi_axes);
        assert!((p.orientation.length() - 1.0).abs() < 1e-12);
        assert!(p.position.z > 0.0 && p.position.z < 0.1);
    }
    let discharge = |name: &str, orifice: &str| {
        let run_dir = out_dir(name);
        let set = [format!("hopper.orifice_diameter={orifice}")];
        let config = scene::parse(SPHEROIDS, "bed_spheroids", &set).unwrap();
        let summary = run_from_bed(config, &dir, &options(&run_dir)).unwrap();
        assert!(summary.finished);
        std::fs::read_to_string(run_dir.join(DISCHARGE_CSV)).unwrap()
    };
    let wide = discharge("wide", "0.02");
    let narrow = discharge("narrow", "0.016");
    for csv in [&wide, &narrow] {
        let first: Vec<&str> = csv.lines().nth(1).unwrap().split(',').collect();
        assert_eq!(first[4].parse::<usize>().unwrap(), 60, "{csv}");
    }
    assert_ne!(wide, narrow);
    assert_eq!(discharge("wide_again", "0.02"), wide);
}

/// A spheroid scene refuses a bed of spheres, and a bed whose semi-axes were edited,
/// naming the particle and both shapes.
#[test]
fn a_bed_of_another_shape_is_refused() {
    let dir = out_dir("shape");
    let dump = dir.join("bed.dump");
    write_dump(&dump, 0.002, 0.0);
    let config = scene::parse(SPHEROIDS, "bed_spheroids", &[]).unwrap();
    let e = run_from_bed(config, &dump, &options(&dir))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("is a sphere of radius 0.002 m") && e.contains("shapex shapey shapez"),
        "{e}"
    );
    let shape = ellipdem::shape::Ellipsoid::spheroid(0.005, 1.5);
    let other = ellipdem::io::bed::BedParticle {
        position: glam::DVec3::new(0.0, 0.0, 0.01),
        radius: 0.004,
        semi_axes: shape.semi_axes * 1.1,
        orientation: glam::DQuat::IDENTITY,
    };
    let bounds = [glam::DVec3::splat(-0.02), glam::DVec3::splat(0.1)];
    ellipdem::io::bed::write_dump(&dump, 0, bounds, &[other]).unwrap();
    let config = scene::parse(SPHEROIDS, "bed_spheroids", &[]).unwrap();
    let e = run_from_bed(config, &dump, &options(&dir))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("particle 0") && e.contains("has semi-axes"),
        "{e}"
    );
}
