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
