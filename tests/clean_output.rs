//! What a user sees: no spurious backend noise on headless machines, no stale files
//! from an earlier run in the output folder, the answer on stdout with `--quiet`, and
//! an example in every subcommand's help.

use std::path::PathBuf;
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_ellipdem"))
}

fn out_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ellipdem-clean-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// 50 particles, 0.02 s of discharge: a whole run in a few seconds.
const TINY: [&str; 6] = [
    "--set",
    "particles.count=50",
    "--set",
    "discharge.duration=0.02",
    "--set",
    "discharge.measure_from=0.01",
];

/// Without XDG_RUNTIME_DIR, probing the adapters made Mesa print "error:
/// XDG_RUNTIME_DIR is invalid or not set in the environment." twice on every `auto`
/// run, as if it were ellipdem's error.
#[test]
fn adapter_probe_prints_no_runtime_dir_error() {
    let out = bin()
        .arg("adapters")
        .env_remove("XDG_RUNTIME_DIR")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("XDG_RUNTIME_DIR"), "{stderr}");
}

/// A fresh run into a used folder removes the earlier run's snapshots, summary and
/// checkpoint (it left them beside its new snapshots.pvd), and touches nothing else;
/// with --quiet the rate line still reaches stdout.
#[test]
fn a_fresh_run_clears_its_stale_files_and_answers_on_stdout() {
    let d = out_dir("stale");
    for f in ["snapshot_00007.vtu", "summary.json", "notes.txt"] {
        std::fs::write(d.join(f), "old").unwrap();
    }
    let out = bin()
        .args([
            "run",
            "--backend",
            "cpu",
            "--quiet",
            "--out",
            d.to_str().unwrap(),
        ])
        .args(TINY)
        .args(["--set", "output.snapshot_every=0"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(!d.join("snapshot_00007.vtu").exists());
    assert_ne!(
        std::fs::read_to_string(d.join("summary.json")).unwrap(),
        "old"
    );
    assert_eq!(std::fs::read_to_string(d.join("notes.txt")).unwrap(), "old");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("discharge rate W =") || stdout.contains("no steady discharge rate"),
        "stdout: {stdout}"
    );
}

#[test]
fn every_subcommand_help_has_an_example() {
    for sub in [
        "run", "bench", "accuracy", "janssen", "check", "sweep", "fit", "contact", "adapters",
    ] {
        let out = bin().args([sub, "--help"]).output().unwrap();
        let help = String::from_utf8_lossy(&out.stdout);
        assert!(help.contains("Example: "), "{sub}: {help}");
    }
}
