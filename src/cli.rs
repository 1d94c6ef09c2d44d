//! Command line: argument parsing and dispatch only; no physics here.

use crate::config::contact_cases::{self, CaseKind, ContactCase};
use crate::contact::geometry::SolverSettings;
use crate::contact::walls::{cylinder_contact, plane_contact};
use crate::contact::{pair_contact, ContactGeometry, OverlapDefinition};
use crate::error::{Error, Result};
use crate::gpu::probe::contact_geometries;
use crate::gpu::{list_adapters, GpuContext, GpuOptions};
use clap::{Parser, Subcommand, ValueEnum};
use serde_json::{json, Value};
use std::path::PathBuf;
use std::sync::Arc;

#[derive(Parser, Debug)]
#[command(
    name = "ellipdem",
    version,
    about = "DEM of ellipsoids flowing out of hoppers, on the GPU and an f64 CPU reference"
)]
pub struct Cli {
    /// Worker threads of the CPU engine (default: one per core). Results are bitwise
    /// the same for any count.
    #[arg(long, global = true, value_name = "N")]
    pub threads: Option<usize>,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum OverlapArg {
    Projected,
    #[value(name = "deepest_distance")]
    DeepestDistance,
}

impl From<OverlapArg> for OverlapDefinition {
    fn from(o: OverlapArg) -> Self {
        match o {
            OverlapArg::Projected => OverlapDefinition::Projected,
            OverlapArg::DeepestDistance => OverlapDefinition::DeepestDistance,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ContactBackend {
    /// The f64 CPU reference.
    Cpu,
    /// The WGSL contact kernel (f32): a hardware adapter if present, else the software adapter.
    Gpu,
}

/// Whether `accuracy` adds the f32 GPU row.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum GpuRow {
    Auto,
    On,
    Off,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum BackendArg {
    Auto,
    Cpu,
    Gpu,
}

impl From<BackendArg> for crate::run::Backend {
    fn from(b: BackendArg) -> Self {
        match b {
            BackendArg::Auto => crate::run::Backend::Auto,
            BackendArg::Cpu => crate::run::Backend::Cpu,
            BackendArg::Gpu => crate::run::Backend::Gpu,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum BenchBackendArg {
    Cpu,
    Gpu,
    All,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Fill a hopper, discharge it and measure the discharge rate. Without SCENE, runs
    /// the embedded default scene (configs/default.json).
    #[command(
        after_help = "Example: ellipdem run configs/default.json --out out --set particles.count=500"
    )]
    Run {
        scene: Option<PathBuf>,
        #[arg(long, value_enum, default_value = "auto")]
        backend: BackendArg,
        /// Output folder (default: the scene's output.dir).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Override any scene key, e.g. --set hopper.orifice_diameter=0.05 (repeatable).
        #[arg(long = "set", value_name = "PATH=VALUE")]
        set: Vec<String>,
        /// Skip the fill: place the particles of this settled bed at rest and open the
        /// orifice at once. A LIGGGHTS/LAMMPS dump (`ITEM: ATOMS ... x y z radius`, and
        /// `shapex shapey shapez quatw quati quatj quatk` for ellipsoids), or the folder
        /// `ellipdem fill` wrote; its atoms set particles.count. Example: --bed
        /// benches/peer/bed.dump
        #[arg(long, value_name = "FILE", conflicts_with = "resume")]
        bed: Option<PathBuf>,
        /// Continue the run whose checkpoint is in DIR (scene and outputs from there).
        #[arg(long, value_name = "DIR", conflicts_with_all = ["scene", "set", "out"])]
        resume: Option<PathBuf>,
        /// No progress output.
        #[arg(long)]
        quiet: bool,
        /// Stop after this much simulated discharge time (s), leaving a checkpoint
        /// (for batch jobs with wall-time limits); continue with --resume.
        #[arg(long, value_name = "SECONDS")]
        stop_after: Option<f64>,
    },
    /// Fill a hopper and settle its bed, orifice closed, as `run` does, then write the
    /// bed (OUT/bed.dump, OUT/fill.json) for any number of `run --bed OUT` discharges.
    #[command(
        after_help = "Example: ellipdem fill configs/default.json --out bed && ellipdem run configs/default.json --bed bed --set hopper.orifice_diameter=0.025"
    )]
    Fill {
        scene: Option<PathBuf>,
        #[arg(long, value_enum, default_value = "auto")]
        backend: BackendArg,
        /// Output folder of the bed (default: the scene's output.dir).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Override any scene key (repeatable), as for `run`.
        #[arg(long = "set", value_name = "PATH=VALUE")]
        set: Vec<String>,
        /// No progress output.
        #[arg(long)]
        quiet: bool,
    },
    /// Headless benchmark ladder: N = 1e3..1e6 for spheres, oblate AR 0.5 and prolate
    /// AR 2, dense bed and discharging hopper; prints a table, writes JSON and CSV.
    #[command(
        after_help = "Example: ellipdem bench --quick --shape sphere,prolate --json bench.json"
    )]
    Bench {
        /// N = 1e3 and 1e4 only, fewer steps.
        #[arg(long)]
        quick: bool,
        /// cpu, gpu (the preferred adapter: hardware, else the software one) or all.
        #[arg(long, value_enum, default_value = "cpu")]
        backend: BenchBackendArg,
        /// Write rows as JSON here (and CSV beside it).
        #[arg(long, value_name = "FILE")]
        json: Option<PathBuf>,
        /// Skip ladder rungs above this N (memory).
        #[arg(long, default_value_t = 1_000_000)]
        max_particles: usize,
        /// Only these shapes (default: all three).
        #[arg(long, value_enum, value_delimiter = ',')]
        shape: Vec<crate::bench::BenchShape>,
        /// Only these N (default: the ladder's, 1e3 and 1e4 with --quick, up to 1e6 without).
        #[arg(long, value_delimiter = ',', value_name = "N")]
        particles: Vec<usize>,
        /// Instead of the ladder: what the GPU's sphere specialisation gains, the same sphere
        /// bed (N = 1e4, 1e3 with --quick) through the sphere pipelines, the general ellipsoid
        /// pipelines, and those with spheres solved by Newton; prints the time ratios.
        #[arg(long)]
        specialisation: bool,
        /// Instead of the ladder: the GPU engine on the hopper state in DIR/checkpoint.json (a
        /// run's output folder), time per step and by stage.
        #[arg(long, value_name = "DIR", conflicts_with = "specialisation")]
        checkpoint: Option<PathBuf>,
        /// A GPU's memory bandwidth (bytes/s, e.g. 3.35e12 for an H100): GPU rows also print
        /// the particle-steps/s that the traffic model's bytes per particle-step allow at it.
        #[arg(long, value_name = "BYTES_PER_S")]
        bandwidth: Option<f64>,
    },
    /// Error against run time: sweep dt, Newton tolerance and cap, overlap definition;
    /// errors of contact forces, trajectories, elastic-collision energy (and W with
    /// --discharge) against the finest f64 run; writes accuracy.csv and accuracy.svg.
    #[command(after_help = "Example: ellipdem accuracy configs/default.json --out accuracy")]
    Accuracy {
        scene: Option<PathBuf>,
        #[arg(long, default_value = "out/accuracy")]
        out: PathBuf,
        /// Fewer settings.
        #[arg(long)]
        quick: bool,
        /// Also run the scene's discharge for every setting (one full run each; finished
        /// runs in --out are reused, interrupted ones resumed).
        #[arg(long)]
        discharge: bool,
        /// Only this knob (repeatable): dt_fraction, dt_radius, newton_tolerance,
        /// max_newton_iterations, overlap or engine. Default: all.
        #[arg(long = "knob", value_name = "KNOB")]
        knobs: Vec<String>,
        /// The f32 GPU row: `auto` adds it when any adapter opens (lavapipe included),
        /// `on` requires one, `off` leaves it out.
        #[arg(long, value_enum, default_value = "auto")]
        gpu: GpuRow,
        #[arg(long = "set", value_name = "PATH=VALUE")]
        set: Vec<String>,
    },
    /// Janssen test: fill the scene's hopper, lower the base slowly to mobilise the
    /// wall friction, fit Janssen to the wall stress; writes janssen.{csv,svg,json}.
    #[command(after_help = "Example: ellipdem janssen configs/default.json --out janssen")]
    Janssen {
        scene: Option<PathBuf>,
        #[arg(long, default_value = "out/janssen")]
        out: PathBuf,
        #[arg(long, value_enum, default_value = "cpu")]
        backend: BackendArg,
        #[arg(long = "set", value_name = "PATH=VALUE")]
        set: Vec<String>,
    },
    /// Validate a scene without running it; prints the resolved scene (time step,
    /// Rayleigh time, particle count, Beverloo validity) as JSON.
    #[command(
        after_help = "Example: ellipdem check configs/default.json --set time.dt_fraction=0.1"
    )]
    Check {
        scene: Option<PathBuf>,
        #[arg(long = "set", value_name = "PATH=VALUE")]
        set: Vec<String>,
    },
    /// Run a parameter sweep (a grid over any scene keys, one independent run per point;
    /// finished points are skipped, interrupted ones resumed) and collect every
    /// summary.json into <out>/sweep.csv. The sweep file format is documented in
    /// src/sweep.rs and the README.
    #[command(after_help = "Example: ellipdem sweep configs/sweeps/spheres_2core.json")]
    Sweep {
        file: PathBuf,
        /// Print one `ellipdem run ...` command per unfinished point (for a scheduler,
        /// e.g. one line per Slurm array task) instead of running them.
        #[arg(long)]
        emit_commands: bool,
        /// Run nothing: only collect sweep.csv from what is on disk.
        #[arg(long, conflicts_with = "emit_commands")]
        collect_only: bool,
        #[arg(long, value_enum, default_value = "auto")]
        backend: BackendArg,
        #[arg(long)]
        quiet: bool,
    },
    /// Fit Beverloo's law per aspect ratio to a sweep.csv (C and k with 95% intervals,
    /// measured bulk densities), then C(AR) and k(AR); writes fit.json, beverloo.svg
    /// and c_k.svg. Several CSVs (e.g. sweeps with other fill seeds) are fitted together.
    #[command(after_help = "Example: ellipdem fit out/sweep/sweep.csv --out fit")]
    Fit {
        #[arg(required = true)]
        csv: Vec<PathBuf>,
        /// Output folder (default: the folder of the first CSV).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Contact geometry of the cases in FILE.json, as JSON on stdout (for cross-checks
    /// against outside references).
    #[command(
        after_help = "Example: ellipdem contact cases.json --overlap projected (case format: src/config/contact_cases.rs)"
    )]
    Contact {
        file: PathBuf,
        /// Normal overlap definition (docs/PHYSICS.md §2).
        #[arg(long, value_enum, default_value = "projected")]
        overlap: OverlapArg,
        #[arg(long, value_enum, default_value = "cpu")]
        backend: ContactBackend,
    },
    /// Lists the GPU adapters (name, backend, device type, key limits); the first is the one
    /// `--backend gpu` takes. `WGPU_BACKEND` restricts the backends searched.
    #[command(after_help = "Example: WGPU_BACKEND=vulkan ellipdem adapters")]
    Adapters,
}

/// Gives the process an `XDG_RUNTIME_DIR` where it has none (headless machines, CI,
/// containers): probing GPU adapters loads Mesa's window-system code, which prints
/// "error: XDG_RUNTIME_DIR is invalid or not set in the environment." twice without
/// one, a line that reads like an error of ours. The directory is private to the user
/// (`<temp>/ellipdem-runtime-<uid>`, mode 0700) and left in place for the next run. Call
/// it before any thread starts: it sets an environment variable.
pub fn provide_runtime_dir() {
    #[cfg(unix)]
    {
        use std::os::unix::fs::{DirBuilderExt, MetadataExt};
        let usable = std::env::var_os("XDG_RUNTIME_DIR")
            .is_some_and(|d| !d.is_empty() && std::path::Path::new(&d).is_dir());
        if usable {
            return;
        }
        let Ok(uid) = std::fs::metadata("/proc/self").map(|m| m.uid()) else {
            return;
        };
        let dir = std::env::temp_dir().join(format!("ellipdem-runtime-{uid}"));
        let made = std::fs::DirBuilder::new().mode(0o700).create(&dir);
        let ours = std::fs::metadata(&dir)
            .is_ok_and(|m| m.is_dir() && m.uid() == uid && m.mode() & 0o077 == 0);
        if (made.is_ok() || dir.is_dir()) && ours {
            std::env::set_var("XDG_RUNTIME_DIR", &dir);
        }
    }
}

/// Stack of each worker thread: the command runs on one (below), so it gets what a
/// main thread gets on Linux.
const WORKER_STACK_BYTES: usize = 8 << 20;

pub fn run(cli: Cli) -> Result<()> {
    if let Some(threads) = cli.threads {
        if !(1..=1024).contains(&threads) {
            return Err(Error::Config {
                field: "--threads".into(),
                value: threads.to_string(),
                allowed: "1 to 1024".into(),
            });
        }
    }
    let built = rayon::ThreadPoolBuilder::new()
        .num_threads(cli.threads.unwrap_or(0))
        .stack_size(WORKER_STACK_BYTES)
        .build_global();
    // Without `--threads`, a pool that already exists (a second call in one process)
    // serves as it is.
    if let (Err(e), Some(_)) = (built, cli.threads) {
        return Err(Error::Input {
            context: "--threads".into(),
            message: e.to_string(),
        });
    }
    // The whole command runs on a worker of the pool: the engines' parallel stages
    // (several per time step) then start from inside it, instead of each being handed
    // over from this thread and waited for through a lock, which cost a small run more
    // in thread wake-ups than in work (docs/ENGINES.md, "Threads").
    let command = cli.command;
    rayon::scope(move |_| run_command(command))
}

fn run_command(command: Command) -> Result<()> {
    match command {
        Command::Run {
            scene,
            backend,
            out,
            set,
            resume,
            quiet,
            stop_after,
            bed,
        } => {
            let opts = crate::run::RunOptions {
                backend: backend.into(),
                out_dir: out,
                quiet,
                stop_after,
            };
            crate::run::interrupt::install();
            if let Some(dir) = resume {
                crate::run::resume(&dir, &opts)?;
                return Ok(());
            }
            let config = load_scene(scene.as_deref(), &set)?;
            match bed {
                Some(bed) => crate::run::run_from_bed(config, &bed, &opts)?,
                None => crate::run::run(config, &opts)?,
            };
            Ok(())
        }
        Command::Fill {
            scene,
            backend,
            out,
            set,
            quiet,
        } => {
            let opts = crate::run::RunOptions {
                backend: backend.into(),
                out_dir: out,
                quiet,
                stop_after: None,
            };
            crate::run::interrupt::install();
            let config = load_scene(scene.as_deref(), &set)?;
            let filled = crate::run::fill_bed(config, &opts)?;
            if quiet {
                println!(
                    "{} particles settled: {}",
                    filled.particles,
                    filled.path.display()
                );
            }
            Ok(())
        }
        Command::Bench {
            quick,
            backend,
            json,
            max_particles,
            shape: shapes,
            particles,
            specialisation,
            checkpoint,
            bandwidth,
        } => {
            if let Some(bw) = bandwidth {
                if !(bw.is_finite() && bw > 0.0) {
                    return Err(Error::config(
                        "--bandwidth",
                        bw,
                        "a finite memory bandwidth above 0 bytes/s (an H100: 3.35e12)",
                    ));
                }
            }
            use crate::bench::{
                gpu_bench_row, ladder, specialisation_gain, stage_table, steps_for, table, write,
                BenchBackend, BenchScene,
            };
            let mut context: Option<Arc<GpuContext>> = None;
            let mut gpu = || -> Result<Arc<GpuContext>> {
                if context.is_none() {
                    let c = Arc::new(GpuContext::new()?);
                    eprintln!("{}", c.report());
                    context = Some(c);
                }
                Ok(context.clone().expect("set above"))
            };
            if let Some(dir) = checkpoint {
                let steps = if quick { 100 } else { 500 };
                let result = crate::bench::checkpoint_profile(&gpu()?, &dir, 20, steps)?;
                let per_step = result["seconds_per_step"].as_f64().unwrap_or(0.0);
                println!(
                    "{} ({} particles in play): {:.1} us per step, {:.4e} particle-steps/s",
                    result["scene"].as_str().unwrap_or(""),
                    result["particles_in_play"],
                    per_step * 1e6,
                    result["particle_steps_per_second"].as_f64().unwrap_or(0.0)
                );
                println!(
                    "  device memory {:.0} B per particle; pair records: at most {:.2} per \
                     particle used, of a pool of {}; wall slots: at most {:.3} per particle \
                     used, of a pool of {:.3}",
                    result["memory_bytes_per_particle"].as_f64().unwrap_or(0.0),
                    result["pair_records_peak_per_particle"]
                        .as_f64()
                        .unwrap_or(0.0),
                    result["pair_record_pool_per_particle"],
                    result["wall_slots_peak_per_particle"]
                        .as_f64()
                        .unwrap_or(0.0),
                    result["wall_slot_pool_per_particle"]
                        .as_f64()
                        .unwrap_or(0.0),
                );
                if let Some(stages) = result["stages"].as_object() {
                    for (name, v) in stages {
                        if let Some(t) = v.as_f64() {
                            println!("  {name:<14} {:8.1} us per step", t / steps as f64 * 1e6);
                        }
                    }
                }
                if let Some(path) = json.as_deref() {
                    let text =
                        serde_json::to_string_pretty(&result).map_err(|e| Error::io(path, e))?;
                    std::fs::write(path, text).map_err(|e| Error::io(path, e))?;
                }
                return Ok(());
            }
            if specialisation {
                let n = if quick { 1_000 } else { 10_000 };
                let gain =
                    specialisation_gain(&gpu()?, BenchScene::Bed, n, steps_for(n, quick), 3)?;
                let rows: Vec<_> = gain.rows.iter().map(|(_, r)| r.clone()).collect();
                println!("{}", table(&rows));
                for (path, row) in &gain.rows {
                    println!(
                        "{path:?}: {:.4e} particle-steps/s",
                        row.particle_steps_per_second
                    );
                }
                println!(
                    "sphere specialisation: the general pipelines take {:.3}x the time per step, \
                     with spheres through Newton {:.3}x",
                    gain.general_over_specialised, gain.newton_over_specialised
                );
                if let Some(path) = json.as_deref() {
                    let text =
                        serde_json::to_string_pretty(&gain).map_err(|e| Error::io(path, e))?;
                    std::fs::write(path, text).map_err(|e| Error::io(path, e))?;
                }
                return Ok(());
            }
            let backends: &[BenchBackend] = match backend {
                BenchBackendArg::Cpu => &[BenchBackend::Cpu],
                BenchBackendArg::Gpu => &[BenchBackend::Gpu],
                BenchBackendArg::All => &[BenchBackend::Cpu, BenchBackend::Gpu],
            };
            let mut rows = Vec::new();
            let mut too_large = Vec::new();
            let rungs = ladder(quick, max_particles)
                .into_iter()
                .filter(|(s, _, n)| {
                    (shapes.is_empty() || shapes.contains(s))
                        && (particles.is_empty() || particles.contains(n))
                });
            let extra: Vec<_> = particles
                .iter()
                .filter(|n| !ladder(quick, max_particles).iter().any(|r| r.2 == **n))
                .flat_map(|&n| {
                    crate::bench::BenchShape::ALL
                        .into_iter()
                        .filter(|s| shapes.is_empty() || shapes.contains(s))
                        .flat_map(move |s| {
                            [BenchScene::Bed, BenchScene::Discharge].map(|scene| (s, scene, n))
                        })
                })
                .collect();
            for (shape, scene, n) in rungs.chain(extra) {
                let steps = steps_for(n, quick);
                for &b in backends {
                    let row = match b {
                        BenchBackend::Cpu => {
                            crate::bench::bench_row(BenchBackend::Cpu, shape, scene, n, 5, steps)?
                        }
                        BenchBackend::Gpu => match gpu_bench_row(
                            &gpu()?,
                            &GpuOptions::default(),
                            shape,
                            scene,
                            n,
                            5,
                            steps,
                        ) {
                            Ok(row) => row,
                            // "Up to the largest N that fits": a rung beyond the adapter's
                            // limits is reported and skipped, the ladder goes on.
                            // The line names the binding that stops it, as the error does.
                            Err(Error::GpuTooLarge { message, .. }) => {
                                let line = format!(
                                    "gpu: {} {} N = {n} skipped: {message}",
                                    shape.name(),
                                    scene.name()
                                );
                                eprintln!("{line}");
                                too_large.push(line);
                                continue;
                            }
                            Err(e) => return Err(e),
                        },
                    };
                    eprint!(
                        "{}",
                        table(std::slice::from_ref(&row))
                            .lines()
                            .nth(1)
                            .map(|l| format!("{l}\n"))
                            .unwrap_or_default()
                    );
                    rows.push(row);
                }
            }
            println!("{}", table(&rows));
            println!("{}", stage_table(&rows));
            if let Some(traffic) = crate::bench::traffic_table(&rows, bandwidth) {
                println!("{traffic}");
            }
            for line in &too_large {
                println!("{line}");
            }
            write(&rows, json.as_deref())?;
            Ok(())
        }
        Command::Accuracy {
            scene,
            out,
            quick,
            discharge,
            knobs,
            gpu,
            set,
        } => {
            let config = load_scene(scene.as_deref(), &set)?;
            let context = match gpu {
                GpuRow::Off => None,
                GpuRow::On => Some(crate::gpu::GpuContext::shared()?),
                GpuRow::Auto => match crate::gpu::GpuContext::shared() {
                    Ok(c) => Some(c),
                    Err(e) => {
                        eprintln!("no GPU adapter, so no f32 row: {e}");
                        None
                    }
                },
            };
            if let Some(c) = &context {
                eprintln!("f32 row on {}", c.describe());
            }
            let options = crate::accuracy::AccuracyOptions {
                quick,
                discharge,
                knobs,
            };
            let rows = crate::accuracy::run_accuracy(config, &options, context, &out)?;
            println!(
                "{:<24} {:<44} {:>11} {:>11} {:>11} {:>11} {:>9} {:>7}",
                "knob", "setting", "force", "trajectory", "energy", "W rel.", "wall s", "it/sol"
            );
            for r in &rows {
                println!(
                    "{:<24} {:<44} {:>11.3e} {:>11.3e} {:>11.3e} {:>11} {:>9.3} {:>7.2}",
                    r.knob,
                    r.label,
                    r.force_error,
                    r.trajectory_error,
                    r.energy_error,
                    r.discharge_relative_error
                        .map(|x| format!("{x:.3e}"))
                        .unwrap_or_else(|| "-".into()),
                    r.wall_seconds,
                    r.newton_iterations_per_solve
                );
            }
            eprintln!("wrote {}", out.join("accuracy.csv").display());
            Ok(())
        }
        Command::Janssen {
            scene,
            out,
            backend,
            set,
        } => {
            let config = load_scene(scene.as_deref(), &set)?;
            std::fs::create_dir_all(&out).map_err(|e| Error::io(&out, e))?;
            let report = crate::analysis::wall_stress::janssen_test(
                config,
                backend.into(),
                None,
                Some(&out),
            )?;
            match &report.fit {
                Some(f) => println!(
                    "Janssen fit: mu_w K = {:.4}, R^2 = {:.4}; wall friction: input {:.3}, mobilised (tau/sigma) {:.3}, \
                     Janssen {}; bulk density {:.1} kg/m^3",
                    f.mu_w_k,
                    f.r_squared,
                    f.input_wall_friction,
                    f.mu_w_mobilised,
                    f.mu_w_janssen.map(|m| format!("{m:.3}")).unwrap_or_else(|| "-".into()),
                    report.bed.bulk_density
                ),
                None => println!("no Janssen fit: too few stress rows (see {})", out.display()),
            }
            Ok(())
        }
        Command::Check { scene, set } => {
            let config = load_scene(scene.as_deref(), &set)?;
            let s = crate::scene::Scene::from_config(config)?;
            // A fill height gives a capacity: the fill stops once the bed reaches the
            // height, usually with fewer particles.
            let particles = match s.config.amount {
                crate::config::scene::Amount::Count(n) => json!(n),
                crate::config::scene::Amount::FillHeight(_) => {
                    json!(format!("up to {}", s.capacity))
                }
            };
            let report = json!({
                "name": s.config.name,
                "particles": particles,
                "shape_semi_axes": s.shape.semi_axes.to_array(),
                "particle_mass": s.particle_mass,
                "dt": s.dt,
                "rayleigh_time": s.rayleigh_time,
                "hertz_time": s.hertz_time,
                "impact_speed": s.impact_speed,
                "normal_damping": s.particle_material.normal_damping,
                "wall_normal_damping": s.wall_material.normal_damping,
                "wall_height": s.wall_height,
                "sink_height": s.sink_height,
                "beverloo_valid_geometry": s.beverloo_valid(),
            });
            println!(
                "{}",
                serde_json::to_string_pretty(&report).unwrap_or_default()
            );
            Ok(())
        }
        Command::Sweep {
            file,
            emit_commands,
            collect_only,
            backend,
            quiet,
        } => {
            crate::run::interrupt::install();
            let sweep = crate::sweep::load(&file)?;
            if emit_commands {
                let exe = std::env::args().next().unwrap_or_else(|| "ellipdem".into());
                // Written for pipes (`| head`, a scheduler's reader): a reader that
                // closes early ends the listing quietly instead of panicking in println!.
                use std::io::Write;
                let mut stdout = std::io::stdout().lock();
                for line in crate::sweep::emit_commands(&sweep, &exe, backend.into())? {
                    match writeln!(stdout, "{line}") {
                        Ok(()) => {}
                        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => return Ok(()),
                        Err(e) => return Err(Error::io(std::path::Path::new("<stdout>"), e)),
                    }
                }
                return Ok(());
            }
            let report = crate::sweep::run_sweep(
                &sweep,
                &crate::sweep::SweepOptions {
                    backend: backend.into(),
                    quiet,
                    collect_only,
                },
            )?;
            println!(
                "sweep: {} points, {} run, {} already finished or skipped; wrote {}",
                sweep.points.len(),
                report.ran,
                report.skipped,
                report.csv.display()
            );
            if sweep.share_beds {
                println!(
                    "sweep: {} shared bed(s) filled, {} point(s) discharged from a bed already there, \
                     saving {:.1} s of fill",
                    report.beds_filled, report.beds_reused, report.fill_seconds_saved
                );
            }
            if !report.failed.is_empty() {
                return Err(Error::Input {
                    context: "sweep".into(),
                    message: format!(
                        "{} point(s) failed (see error.txt in their folders): {}",
                        report.failed.len(),
                        report.failed.join("; ")
                    ),
                });
            }
            Ok(())
        }
        Command::Fit { csv: csvs, out } => {
            let mut fills = Vec::new();
            let mut unsteady = Vec::new();
            let mut excluded = Vec::new();
            for path in &csvs {
                let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
                let rows =
                    crate::analysis::beverloo::rows_from_csv(&text, &path.display().to_string())?;
                fills.extend(rows.points);
                unsteady.extend(rows.unsteady);
                // Line numbers are per file: name the file once several are read.
                excluded.extend(rows.excluded.into_iter().map(|e| {
                    if csvs.len() > 1 {
                        format!("{}: {e}", path.display())
                    } else {
                        e
                    }
                }));
            }
            let csv = csvs[0].clone();
            let crate::analysis::beverloo::FillsFit {
                groups,
                points,
                fit,
            } = crate::analysis::beverloo::fit_over_fills(&fills, &unsteady, excluded);
            let dir = out.unwrap_or_else(|| {
                csv.parent()
                    .map(|p| p.to_path_buf())
                    .unwrap_or_else(|| PathBuf::from("."))
            });
            std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
            let path = dir.join("fit.json");
            let mut json = fit.to_json();
            json["fills"] = serde_json::json!(groups);
            json["fills_model"] = serde_json::json!(
                "per (AR, D0): mean W over steady fills; error max(over-fill standard error, \
                 within-run error); jamming probability = jammed / (steady + jammed) with a 95% \
                 Wilson interval; W is conditional on not jamming"
            );
            std::fs::write(
                &path,
                serde_json::to_string_pretty(&json).unwrap_or_default(),
            )
            .map_err(|e| Error::io(&path, e))?;
            if !points.is_empty() {
                crate::plot::beverloo(&dir.join("beverloo.svg"), &fit, &points)?;
            }
            if !fit.per_aspect_ratio.is_empty() {
                crate::plot::c_and_k(&dir.join("c_k.svg"), &fit)?;
            }
            for f in &fit.per_aspect_ratio {
                println!(
                    "AR {}: C = {:.4} +- {:.4}, k = {:.3} +- {:.3} (95%), {} points, chi2/dof = {}",
                    f.aspect_ratio,
                    f.c,
                    f.c_ci95,
                    f.k,
                    f.k_ci95,
                    f.points,
                    f.reduced_chi2
                        .map(|r| format!("{r:.2}"))
                        .unwrap_or_else(|| "n/a".into())
                );
                if let Some(r) = &f.c_at_reference_k {
                    println!(
                        "  at fixed k = {}: C = {:.4} +- {:.4} (95%), corr(C, k) of the free fit {:.3}",
                        r.k, r.c, r.c_ci95, f.correlation
                    );
                }
            }
            if let Some(s) = &fit.shared_k {
                println!(
                    "one shared k = {:.3} +- {:.3} (95%), chi2/dof = {}; C per AR: {}",
                    s.k,
                    s.k_ci95,
                    s.reduced_chi2
                        .map(|r| format!("{r:.2}"))
                        .unwrap_or_else(|| "n/a".into()),
                    s.per_aspect_ratio
                        .iter()
                        .map(|c| format!("AR {} {:.3} +- {:.3}", c.aspect_ratio, c.c, c.c_ci95))
                        .collect::<Vec<_>>()
                        .join(", ")
                );
                if let (Some(d), Some(n)) = (s.delta_chi2, s.delta_dof) {
                    println!(
                        "  against a free k per AR: delta chi2 = {d:.2} for {n} fewer parameters"
                    );
                }
            }
            for g in groups.iter().filter(|g| g.fills > 1) {
                let w = match (g.mean_rate, g.over_fill_standard_error, g.t_interval) {
                    (Some(m), Some(e), Some((lo, hi))) => format!(
                        "W = {m:.5} +- {e:.5} kg/s over fills (95% t: {lo:.5} to {hi:.5}), \
                         scatter / within-run error = {:.2}",
                        g.scatter_ratio.unwrap_or(f64::NAN)
                    ),
                    (Some(m), _, _) => format!("W = {m:.5} kg/s (one steady fill)"),
                    _ => "no steady fill".to_string(),
                };
                println!(
                    "AR {} D0 {}: {} fills ({} steady, {} jammed, {} other): {w}; jamming \
                     probability {}",
                    g.aspect_ratio,
                    g.orifice_diameter,
                    g.fills,
                    g.steady,
                    g.jammed,
                    g.other,
                    match (g.jamming_probability, g.jamming_interval) {
                        (Some(p), Some((a, b))) => format!("{p:.2} (95%: {a:.2} to {b:.2})"),
                        _ => "n/a".into(),
                    }
                );
            }
            for e in fit.not_fitted.iter().chain(&fit.excluded) {
                eprintln!("fit: {e}");
            }
            println!("wrote {}", path.display());
            Ok(())
        }
        Command::Contact {
            file,
            overlap,
            backend,
        } => {
            let text = std::fs::read_to_string(&file).map_err(|e| Error::io(&file, e))?;
            let cases = contact_cases::parse(&text)?;
            let settings = SolverSettings::REFERENCE;
            let geometries: Vec<ContactGeometry> = match backend {
                ContactBackend::Cpu => cases
                    .iter()
                    .map(|c| evaluate_case(c, overlap.into(), &settings))
                    .collect(),
                ContactBackend::Gpu => {
                    let context = GpuContext::new()?;
                    eprintln!("{}", context.report());
                    contact_geometries(
                        &context,
                        &cases,
                        overlap.into(),
                        &settings,
                        &GpuOptions::default(),
                    )?
                }
            };
            // Within the parser's range every solve converges; one that did not is an
            // error naming its case, never "contact": false with "converged": false.
            if let Some((k, c)) = cases
                .iter()
                .enumerate()
                .zip(&geometries)
                .find_map(|(c, g)| (!g.converged).then_some(c))
            {
                return Err(Error::Input {
                    context: format!("cases[{k}] (id {})", c.id),
                    message: format!(
                        "the deepest-point solve did not converge in {} iterations",
                        geometries[k].iterations
                    ),
                });
            }
            let results: Vec<Value> = cases
                .iter()
                .zip(&geometries)
                .map(|(c, g)| case_result(c, g))
                .collect();
            println!(
                "{}",
                serde_json::to_string_pretty(&json!({ "results": results })).unwrap_or_default()
            );
            Ok(())
        }
        Command::Adapters => {
            let adapters = list_adapters();
            if adapters.is_empty() {
                println!("no GPU adapters found");
            }
            for a in adapters {
                println!(
                    "{}{} ({}, {}, driver {} {})\n    max_storage_buffer_binding_size {} B, \
                     max_buffer_size {} B, max_storage_buffers_per_shader_stage {}, \
                     max_compute_workgroups_per_dimension {}, max_compute_invocations_per_workgroup {}",
                    if a.preferred { "* " } else { "  " },
                    a.name,
                    a.backend,
                    a.device_type,
                    a.driver,
                    a.driver_info,
                    a.max_storage_buffer_binding_size,
                    a.max_buffer_size,
                    a.max_storage_buffers_per_shader_stage,
                    a.max_compute_workgroups_per_dimension,
                    a.max_compute_invocations_per_workgroup
                );
            }
            Ok(())
        }
    }
}

/// The scene file (or the embedded default) with `--set` overrides applied.
fn load_scene(
    path: Option<&std::path::Path>,
    set: &[String],
) -> Result<crate::config::scene::SceneConfig> {
    let (text, name) = match path {
        Some(path) => (
            std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?,
            path.file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default(),
        ),
        None => (
            crate::config::scene::DEFAULT_SCENE.to_string(),
            "default".to_string(),
        ),
    };
    crate::config::scene::parse(&text, &name, set)
}

/// Contact geometry of one case on the CPU reference.
pub fn evaluate_case(
    case: &ContactCase,
    overlap: OverlapDefinition,
    settings: &SolverSettings,
) -> ContactGeometry {
    let i = &case.body_i;
    match &case.kind {
        CaseKind::Pair(j) => {
            pair_contact(
                &i.shape, &i.pose, &j.shape, &j.pose, None, overlap, settings,
            )
            .0
        }
        CaseKind::Plane(plane) => plane_contact(&i.shape, &i.pose, plane),
        CaseKind::Cylinder(cyl) => {
            cylinder_contact(&i.shape, &i.pose, cyl, None, overlap, settings).0
        }
    }
}

fn case_result(case: &ContactCase, g: &ContactGeometry) -> Value {
    let v = |d: glam::DVec3| json!([d.x, d.y, d.z]);
    if g.in_contact {
        json!({
            "id": case.id, "contact": true, "delta": g.overlap, "normal": v(g.normal),
            "contact_point": v(g.point), "ci": v(g.deepest_i), "cj": v(g.deepest_j),
            "r_star": g.reduced_radius, "iterations": g.iterations, "converged": g.converged,
        })
    } else {
        json!({
            "id": case.id, "contact": false, "delta": 0.0, "normal": null, "contact_point": null,
            "ci": null, "cj": null, "r_star": null, "iterations": g.iterations, "converged": g.converged,
        })
    }
}
