//! Every shipped scene in `configs/` parses, validates and resolves a time step.

use ellipdem::config::scene;
use ellipdem::scene::Scene;

#[test]
fn every_shipped_config_is_valid() {
    let mut checked = 0;
    let mut dirs = vec![std::path::PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/configs"
    ))];
    while let Some(dir) = dirs.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                dirs.push(path);
            } else if path.extension().is_some_and(|e| e == "json") {
                let text = std::fs::read_to_string(&path).unwrap();
                if text.contains("\"sweep\"") {
                    continue; // sweep definitions, not scenes
                }
                let stem = path.file_stem().unwrap().to_string_lossy().into_owned();
                let config = scene::parse(&text, &stem, &[])
                    .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
                let s = Scene::from_config(config)
                    .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
                assert!(s.dt > 0.0 && s.capacity > 0);
                checked += 1;
            }
        }
    }
    assert!(checked >= 57, "only {checked} configs found");
}

/// The automatic step: 0.2 t_R of the volume-equivalent radius by default
/// (docs/VALIDATION.md §4), of the tip's curvature radius with `time.dt_radius =
/// "curvature"`; the two differ by the ratio of the radii, a_min^2/a_max over d_v/2 (for
/// AR 3, 3^(-1/3) / 3 = 0.231), and not at all for spheres.
#[test]
fn automatic_step_follows_the_chosen_radius() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/configs/accuracy/dt_ar3.json"
    ))
    .unwrap();
    let dt = |set: &[&str]| {
        let sets: Vec<String> = set.iter().map(|s| s.to_string()).collect();
        Scene::from_config(scene::parse(&text, "dt", &sets).unwrap())
            .unwrap()
            .dt
    };
    let default = dt(&[]);
    let curvature = dt(&["time.dt_radius=curvature"]);
    let ratio = 3f64.powf(-1.0 / 3.0) / 3.0;
    assert!(
        (curvature / default - ratio).abs() < 1e-12,
        "{curvature} {default}"
    );
    assert_eq!(dt(&["time.dt_radius=equivalent"]), default);
    let sphere = ["particles.shape={\"kind\": \"sphere\", \"diameter\": 0.006}"];
    assert_eq!(dt(&[sphere[0], "time.dt_radius=curvature"]), dt(&sphere));
}
