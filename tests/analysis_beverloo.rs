//! Real-run checks of the discharge law (docs/VALIDATION.md §7), through the sweep
//! machinery and the Beverloo fit exactly as `ellipdem sweep` and `ellipdem fit` run
//! them. Each needs several full hopper runs, minutes on two cores, so they are
//! ignored by default; run them with
//!
//! ```sh
//! cargo test --release --test analysis_beverloo -- --ignored --nocapture
//! ```
//!
//! Soft spheres (E = 1e6 Pa, d = 4 mm) keep the time step large; docs/VALIDATION.md §7 asks
//! that any reduced-E speed-up be shown not to change W, which these small scenes do
//! not attempt (they test the analysis chain and the law's form, not the stiffness).

use ellipdem::analysis::beverloo::{fit_over_fills, fit_sweep, points_from_csv, rows_from_csv};
use ellipdem::run::Backend;
use ellipdem::sweep::{self, SweepOptions};
use serde_json::{json, Value};
use std::path::PathBuf;

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ellipdem-{name}"));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Runs (or resumes: finished points are kept between invocations, so a second run
/// of the test only refits) a sweep of `base` over `grid`, returning sweep.csv's text.
fn run_sweep(name: &str, base: &str, grid: Value) -> String {
    let d = dir(name);
    let base_path = d.join("base.json");
    std::fs::write(&base_path, base).unwrap();
    let text =
        json!({"sweep": {"base": base_path, "out": d.join("out"), "grid": grid}}).to_string();
    run_parsed(name, &sweep::parse(&text, name).unwrap())
}

/// Runs (or resumes) a parsed sweep on the CPU engine, returning sweep.csv's text.
fn run_parsed(name: &str, s: &sweep::Sweep) -> String {
    let report = sweep::run_sweep(
        s,
        &SweepOptions {
            backend: Backend::Cpu,
            quiet: true,
            collect_only: false,
        },
    )
    .unwrap();
    assert!(report.failed.is_empty(), "{:?}", report.failed);
    eprintln!(
        "{name}: {} points run, {} reused, {}",
        report.ran,
        report.skipped,
        report.csv.display()
    );
    std::fs::read_to_string(&report.csv).unwrap()
}

/// Spheres d = 4 mm in a 48 mm hopper (12 d), bed 1.2 D (about 1900 particles),
/// steady discharge with a 1 s window.
const SPHERES: &str = r#"{
  "name": "beverloo_spheres",
  "hopper": { "diameter": 0.048, "orifice_diameter": 0.02 },
  "particles": { "fill_height": 0.058, "shape": { "kind": "sphere", "diameter": 0.004 } },
  "material": { "youngs_modulus": 1e6, "poisson_ratio": 0.3, "sliding_friction": 0.4, "rolling_friction": 2e-5 },
  "fill": { "seed": 5, "max_time": 6.0 },
  "discharge": { "mode": "steady", "duration": 1.3, "measure_from": 0.3 },
  "output": { "every": 0.01, "snapshot_every": 0, "checkpoint_every": 0.5 }
}"#;

/// A sphere sweep over D0/d = 4 to 5.9 fits the 5/2 law with C in 0.5–0.7 and k in
/// 1.0–2.9 (docs/VALIDATION.md §7; Nedderman's sphere ranges are 0.55–0.65 and 1.3–2.9).
/// Four runs, about 10–20 minutes on two cores. The hopper is narrower than the
/// Beverloo validity limit D > 2.5 D0 for the larger orifices (D/D0 = 2–3), the
/// price of a test this size.
#[test]
#[ignore]
fn sphere_sweep_fits_the_five_halves_law() {
    let csv = run_sweep(
        "beverloo-spheres",
        SPHERES,
        json!({"hopper.orifice_diameter": [0.016, 0.0185, 0.021, 0.0235]}),
    );
    let (points, excluded) = points_from_csv(&csv, "sweep.csv").unwrap();
    assert!(excluded.is_empty(), "runs not steady: {excluded:?}");
    let fit = fit_sweep(&points, excluded);
    let f = fit.per_aspect_ratio.first().expect("a fit for AR 1");
    eprintln!(
        "spheres: C = {:.4} +- {:.4}, k = {:.3} +- {:.3} (95%), corr {:.3}, chi2/dof {:?}; residuals {:?}",
        f.c,
        f.c_ci95,
        f.k,
        f.k_ci95,
        f.correlation,
        f.reduced_chi2,
        f.residuals.iter().map(|r| (r.orifice_diameter, r.rate, r.rate_error, r.normalized)).collect::<Vec<_>>()
    );
    assert_eq!(f.points, 4);
    assert!(f.c > 0.5 && f.c < 0.7, "C = {}", f.c);
    assert!(f.k > 1.0 && f.k < 2.9, "k = {}", f.k);
}

/// Spheres at Beverloo scale (docs/VALIDATION.md §7): `configs/sweeps/spheres_beverloo.json`,
/// the source paper's hopper with 10 mm spheres (D = 30 d, bed 1.2 D, 29 000 spheres),
/// orifices 5, 7.5 and 10 d, three fills each, as `ellipdem sweep` runs it (into
/// `sweeps/spheres_beverloo`, so points already there are reused and a first run takes
/// about 80 minutes on two cores). With k held at 1.5, C must lie within Beverloo,
/// Leniger & van de Velde's (1961) 0.58 +- 0.05 for spheres, with a 95% interval
/// narrower than that band (three merged points leave the one-parameter fit 2 degrees
/// of freedom, t = 4.3; the free fit's C, which trades off against k, is only
/// reported).
///
/// It fails at present, and is kept as the open finding it records: the sweep gives
/// C = 0.521 +- 0.014 at k = 1.5 (docs/RESULTS.md, "Spheres at Beverloo scale"), below
/// the band's edge at 0.53; the interval reaches 0.535. The deficit belongs to the
/// material, not the engine: LIGGGHTS discharges the same bed at the same rate
/// (docs/VALIDATION.md §7), and rolling friction accounts for 2.2 of the 10%.
#[test]
#[ignore = "about 80 minutes of runs; fails at present: C(k = 1.5) = 0.521 +- 0.014 is below Beverloo's 0.58 +- 0.05 (docs/RESULTS.md)"]
fn sphere_constants_at_beverloo_scale() {
    let s = sweep::load(std::path::Path::new("configs/sweeps/spheres_beverloo.json")).unwrap();
    let csv = run_parsed("spheres-beverloo", &s);
    let rows = rows_from_csv(&csv, "sweep.csv").unwrap();
    assert!(
        rows.excluded.is_empty(),
        "runs not steady: {:?}",
        rows.excluded
    );
    // As `ellipdem fit` does: one point per orifice, the mean over its fills with the
    // larger of the over-fill and within-run errors.
    let fitted = fit_over_fills(&rows.points, &rows.unsteady, rows.excluded);
    let (groups, fit) = (fitted.groups, fitted.fit);
    assert!(groups.iter().all(|g| g.steady == 3), "{groups:?}");
    assert_eq!(groups.iter().filter(|g| g.merged.is_some()).count(), 3);
    let f = fit.per_aspect_ratio.first().expect("a fit for AR 1");
    let fixed = f.c_at_reference_k.as_ref().expect("C at k = 1.5");
    eprintln!(
        "spheres at D = 30 d: C = {:.4} +- {:.4}, k = {:.3} +- {:.3} (95%), corr {:.3}; \
         at k = 1.5: C = {:.4} +- {:.4}, chi2/dof {:?}",
        f.c, f.c_ci95, f.k, f.k_ci95, f.correlation, fixed.c, fixed.c_ci95, fixed.reduced_chi2
    );
    assert!((fixed.c - 0.58).abs() <= 0.05, "C at k = 1.5: {}", fixed.c);
    assert!(fixed.c_ci95 < 0.05, "C at k = 1.5: +- {}", fixed.c_ci95);
}

/// Spheres d = 4 mm in a 40 mm hopper with a 20 mm orifice (5 d), steady discharge.
const FILL: &str = r#"{
  "name": "fill_height",
  "hopper": { "diameter": 0.04, "orifice_diameter": 0.02 },
  "particles": { "count": 1150, "shape": { "kind": "sphere", "diameter": 0.004 } },
  "material": { "youngs_modulus": 1e6, "poisson_ratio": 0.3, "sliding_friction": 0.4, "rolling_friction": 2e-5 },
  "fill": { "seed": 8, "max_time": 8.0 },
  "discharge": { "mode": "steady", "duration": 1.3, "measure_from": 0.3 },
  "output": { "every": 0.01, "snapshot_every": 0, "checkpoint_every": 0.5 }
}"#;

/// Doubling the fill height above 1.2 D (D = 40 mm; 1150 and 2300 particles, beds of
/// about 50 and 100 mm: particle counts rather than `fill_height`, which gave the
/// same 893-particle, 42 mm bed for 48 and 55 mm requested) changes W by
/// less than the combined error: |W1 - W2| < 2 sqrt(e1^2 + e2^2), the two-sided 95%
/// bound of the difference of two independent estimates (a one-sigma bound would
/// fail a third of the time for an exactly height-independent W). Two runs, about
/// 5–10 minutes on two cores.
#[test]
#[ignore]
fn doubling_the_fill_height_keeps_the_rate() {
    let csv = run_sweep(
        "fill-height",
        FILL,
        json!({"particles.count": [1150, 2300]}),
    );
    let table = sweep::parse_csv(&csv, "sweep.csv").unwrap();
    let col = |n: &str| table.header.iter().position(|h| h == n).unwrap();
    let rows: Vec<(f64, f64, f64, String)> = table
        .rows
        .iter()
        .map(|r| {
            (
                r[col("bed_height")].parse().unwrap(),
                r[col("rate")].parse().unwrap_or(f64::NAN),
                r[col("rate_error")].parse().unwrap_or(f64::NAN),
                r[col("status")].clone(),
            )
        })
        .collect();
    eprintln!("fill height: (bed height, W, error, status) = {rows:?}");
    for r in &rows {
        assert_eq!(r.3, "steady", "{rows:?}");
        assert!(r.0 >= 1.2 * 0.04, "bed {} m below 1.2 D", r.0);
    }
    assert!(
        rows[1].0 > 1.9 * rows[0].0,
        "bed heights {} and {} m",
        rows[0].0,
        rows[1].0
    );
    let (w1, e1, w2, e2) = (rows[0].1, rows[0].2, rows[1].1, rows[1].2);
    let combined = (e1 * e1 + e2 * e2).sqrt();
    eprintln!(
        "|dW| = {:.5} kg/s = {:.2}% of W, combined error {:.5} kg/s ({:.2} sigma)",
        (w1 - w2).abs(),
        100.0 * (w1 - w2).abs() / w1,
        combined,
        (w1 - w2).abs() / combined
    );
    assert!((w1 - w2).abs() < 2.0 * combined);
}
