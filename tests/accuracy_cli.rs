//! `ellipdem accuracy --quick`: writes accuracy.csv and a well-formed SVG, and the
//! errors behave as the numerics say they must: the trajectory error grows with dt
//! (second-order integrator), the warm-started force error shrinks with the Newton
//! tolerance, and the finest settings sit at rounding level.

use std::process::Command;

#[test]
fn accuracy_sweep_orders_its_errors() {
    let dir = std::env::temp_dir().join(format!("ellipdem-accuracy-{}", std::process::id()));
    let out = Command::new(env!("CARGO_BIN_EXE_ellipdem"))
        .args(["accuracy", "--quick", "--out", dir.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let csv = std::fs::read_to_string(dir.join("accuracy.csv")).unwrap();
    let rows: Vec<Vec<String>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    let col = |r: &Vec<String>, k: usize| r[k].parse::<f64>().unwrap();
    let dt_rows: Vec<&Vec<String>> = rows.iter().filter(|r| r[0] == "dt_fraction").collect();
    assert!(dt_rows.len() >= 3);
    for w in dt_rows.windows(2) {
        assert!(col(w[0], 1) < col(w[1], 1));
        assert!(
            col(w[0], 6) < col(w[1], 6),
            "trajectory error must grow with dt: {csv}"
        );
    }
    let tol_rows: Vec<&Vec<String>> = rows.iter().filter(|r| r[0] == "newton_tolerance").collect();
    assert!(tol_rows.len() >= 2);
    for w in tol_rows.windows(2) {
        assert!(col(w[0], 2) > col(w[1], 2));
        assert!(
            col(w[0], 5) > col(w[1], 5),
            "force error must shrink with the tolerance: {csv}"
        );
    }
    assert!(col(tol_rows[0], 5) < 1e-3);
    // The f32 GPU row (present whenever an adapter opens; CI installs lavapipe, so there
    // it must be present). Force error: f32 positions are anchored to cells (rounding
    // ~1e-7 of the particle size) and the GPU Newton stops at 1e-5 of the bounding
    // radius, which moves overlaps of ~1e-3 d by ~1e-5 relative; 1e-4 leaves a margin
    // of 10 over that (measured 3.5e-6 on lavapipe). Trajectory: over 200 steps the dt
    // truncation of the f64 row at the same dt dominates f32 rounding, so the two
    // agree within half of that error.
    let gpu_rows: Vec<&Vec<String>> = rows.iter().filter(|r| r[0] == "engine").collect();
    if std::env::var("CI").as_deref() == Ok("true") {
        assert_eq!(
            gpu_rows.len(),
            1,
            "CI has lavapipe: the f32 row is required\n{csv}"
        );
    }
    if let Some(g) = gpu_rows.first() {
        assert_eq!(g[13], "gpu_f32");
        assert!(col(g, 5) < 1e-4, "f32 force error: {csv}");
        let f64_row = dt_rows
            .iter()
            .find(|r| col(r, 1) == col(g, 1))
            .expect("an f64 row at the GPU's dt");
        let (t_gpu, t_cpu) = (col(g, 6), col(f64_row, 6));
        assert!(
            (t_gpu - t_cpu).abs() < 0.5 * t_cpu,
            "f32 trajectory error {t_gpu} vs f64 {t_cpu}: {csv}"
        );
    }
    let svg = std::fs::read_to_string(dir.join("accuracy.svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
}
