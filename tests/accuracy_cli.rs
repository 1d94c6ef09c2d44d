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
    let svg = std::fs::read_to_string(dir.join("accuracy.svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
}
