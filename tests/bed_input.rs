//! `ellipdem run --bed`: a discharge started from a bed another code settled (a
//! LIGGGHTS dump), with the dump's particles placed at rest and checked against the
//! scene.

use ellipdem::config::scene;
use ellipdem::run::{run_from_bed, Backend, RunOptions, DISCHARGE_CSV};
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
