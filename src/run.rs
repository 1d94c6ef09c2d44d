//! The hopper job: fill, open the orifice, discharge, count, and write
//! `discharge.csv`, `summary.json`, VTU snapshots and checkpoints. The host only
//! orchestrates: the engine (CPU or GPU) does the physics, observers read snapshots
//! and discharge events.

mod bed;
pub mod interrupt;
pub mod resume;
use crate::analysis::bed::{scene_bed_properties, surface_height, BedProperties};
use crate::analysis::discharge::{estimate_rate, DischargeCounter, FlowStatus, RateEstimate};
use crate::analysis::{standard_observers, Observation, Observer, Stage};
use crate::config::scene::{self, DischargeMode, SceneConfig};
use crate::cpu::{CpuEngine, CpuOptions};
use crate::engine::{Engine, EngineState, Snapshot};
use crate::error::{Error, Result};
use crate::gpu::{find_hardware, is_hardware, AdapterSearch, GpuContext, GpuEngine, GpuOptions};
use crate::io::checkpoint;
use crate::io::csv::{CsvFingerprint, CsvWriter};
use crate::io::vtk::{write_pvd, write_vtu};
use crate::scene::fill::{fill_step, park_all, recycle_spots, settle_threshold, FillProgress};
use crate::scene::{Scene, PACKING_ESTIMATE, PLATE_WALL};
pub use bed::{fill_bed, run_from_bed, FilledBed, BED_FILE, FILL_JSON};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

/// Which engine runs the scene.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Backend {
    /// A hardware GPU when present, otherwise the CPU engine. Deliberately not the software
    /// adapter (Mesa lavapipe): it runs the kernels on the same CPU cores several times slower
    /// than the native CPU engine (about 6x measured on 2 cores), so the default scene would
    /// take hours instead of minutes.
    Auto,
    /// The f64 CPU reference engine.
    Cpu,
    /// The GPU engine on a hardware adapter when present, else on the software adapter.
    Gpu,
}

#[derive(Clone, Debug)]
pub struct RunOptions {
    pub backend: Backend,
    /// Output folder (overrides `output.dir`).
    pub out_dir: Option<PathBuf>,
    pub quiet: bool,
    /// Stop after this much simulated discharge time (s), leaving a checkpoint to
    /// resume from (batch jobs with wall-time limits; restart tests).
    pub stop_after: Option<f64>,
}

/// Window of the sliding discharge rate written to `discharge.csv` (s).
pub const SLIDING_WINDOW: f64 = 0.1;
/// Number of initial-height bands for colouring layers.
pub const HEIGHT_BANDS: i32 = 10;

pub const DISCHARGE_CSV: &str = "discharge.csv";
pub const SUMMARY_JSON: &str = "summary.json";
const CSV_HEADER: [&str; 6] = [
    "time",
    "discharged_count",
    "discharged_mass",
    "rate_window",
    "particles_in_hopper",
    "sim_time",
];

/// Why the discharge ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// Ran for `discharge.duration`.
    Duration,
    /// Flow stopped with particles arching over the orifice.
    Jammed,
    /// Emptying stopped with the orifice clear: only the stagnant shoulders are left.
    Drained,
    /// Every particle left.
    Emptied,
}

/// Empty mode measures W only while the free surface is above `max(D, 2 D0)`: below
/// about the hopper diameter the Janssen saturation is lost and W depends on the fill
/// height (docs/PHYSICS.md §5, docs/VALIDATION.md §7).
pub fn empty_window_floor(scene: &Scene) -> f64 {
    scene
        .config
        .hopper_diameter
        .max(2.0 * scene.config.orifice_diameter)
}

/// Particles whose centre sits over the orifice within a few particle sizes of the
/// plate: an arch there is what a jam looks like.
fn particles_over_orifice(s: &Snapshot, scene: &Scene) -> usize {
    let height = 3.0 * scene.shape.bounding_radius();
    (0..s.position.len())
        .filter(|&i| {
            let p = s.position[i];
            s.active[i] && p.z > 0.0 && p.z < height && p.truncate().length() < scene.orifice_radius
        })
        .count()
}

/// Host-side state of a run (everything but the engine), checkpointed with it.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct HostState {
    pub rng: ChaCha8Rng,
    pub fill: FillProgress,
    pub bed: Option<BedProperties>,
    pub opened_at_step: Option<u64>,
    pub counter: DischargeCounter,
    pub height_band: Vec<i32>,
    pub csv_rows: usize,
    pub snapshots: Vec<(f64, String)>,
    pub next_snapshot_step: u64,
    pub next_checkpoint_step: u64,
    pub jammed: bool,
    pub stop_reason: StopReason,
    /// Empty mode: when the free surface fell below the Beverloo height limit.
    pub window_end: Option<f64>,
    pub fill_wall_seconds: f64,
    pub discharge_wall_seconds: f64,
    pub particle_steps: u64,
    pub fill_steps: u64,
    /// Particles that left the simulation box (`Engine::take_escaped`), fill and discharge.
    #[serde(default)]
    pub escaped: u64,
    /// Observer states by name, for resume.
    #[serde(default)]
    pub observers: std::collections::BTreeMap<String, Value>,
    /// What `discharge.csv` held when the checkpoint was written (absent in version 1).
    #[serde(default)]
    pub csv_written: Option<CsvFingerprint>,
    /// The run ended (its summary is written): resuming it does nothing.
    #[serde(default)]
    pub finished: bool,
}

/// The checkpoint format this build writes. Version 1 lacked the scene and CSV
/// fingerprints and the finished flag; it is still read.
pub const CHECKPOINT_VERSION: u32 = 2;

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Checkpoint {
    pub version: u32,
    /// FNV-1a of the scene as stored below (absent in version 1): a resume refuses a
    /// scene edited since, which would mix two runs in one output folder.
    #[serde(default)]
    pub scene_fnv1a: Option<u64>,
    pub scene: Value,
    pub scene_name: String,
    pub backend: String,
    pub engine: EngineState,
    pub host: HostState,
}

/// What a finished run reports (also `summary.json`).
#[derive(Clone, Debug)]
pub struct RunSummary {
    pub rate: RateEstimate,
    pub bed: BedProperties,
    pub backend: String,
    pub summary: Value,
    pub out_dir: PathBuf,
    /// False when the run stopped early at `stop_after` (no summary.json yet).
    pub finished: bool,
}

/// The GPU engine's settings for a scene: the neighbour capacity from `gpu.contact_capacity`
/// and the record pool from `gpu.pair_records` when given, else derived from the shapes and
/// skin (gpu::default_neighbour_capacity, gpu::default_pair_records), and the skin from
/// `contact.skin` when given.
pub fn gpu_options(scene: &Scene) -> GpuOptions {
    GpuOptions {
        neighbour_capacity: scene.config.contact_capacity,
        pair_records: scene.config.pair_records,
        wall_slots: scene.config.wall_slots,
        skin: scene.config.skin,
        ..GpuOptions::default()
    }
}

/// The CPU engine's settings for a scene: the skin from `contact.skin` when given.
pub fn cpu_options(scene: &Scene) -> CpuOptions {
    CpuOptions {
        skin: scene.config.skin,
        ..CpuOptions::default()
    }
}

/// Builds the engine for `backend`.
pub fn make_engine(backend: Backend, scene: &Scene) -> Result<Box<dyn Engine>> {
    Ok(choose_engine(backend, scene)?.0)
}

/// Builds the engine for `backend`, with one line saying which engine and why.
pub fn choose_engine(backend: Backend, scene: &Scene) -> Result<(Box<dyn Engine>, String)> {
    // Before anything is allocated, whenever the CPU engine may run (`auto` too, which
    // falls back to it): a scene too large for this machine's memory is an error.
    if backend != Backend::Gpu {
        let skin = scene
            .config
            .skin
            .unwrap_or_else(|| crate::cpu::default_skin_for(scene.shape.equivalent_diameter()));
        crate::cpu::footprint::check_host_memory(scene.capacity, &scene.shape, skin)?;
    }
    let setup = scene.engine_setup();
    let cpu = |why: String| -> Result<(Box<dyn Engine>, String)> {
        let engine = CpuEngine::with_options(&setup, cpu_options(scene))?;
        let why = format!(
            "{why}; {} threads, neighbour skin {:.3e} m",
            rayon::current_num_threads(),
            engine.skin()
        );
        Ok((Box::new(engine), why))
    };
    match backend {
        Backend::Cpu => cpu("cpu: the f64 reference engine, as asked (--backend cpu)".into()),
        Backend::Gpu => {
            let context = Arc::new(GpuContext::new()?);
            let why = if is_hardware(&context.info) {
                format!("gpu: {}, as asked (--backend gpu)", context.describe())
            } else {
                format!(
                    "gpu: {}, a {:?} adapter (no hardware GPU found): it runs the kernels on this \
                     machine's CPU cores, several times slower than --backend cpu",
                    context.describe(),
                    context.info.device_type
                )
            };
            let why = format!("{why}\n{}", context.report());
            let engine = GpuEngine::new(&setup, context, gpu_options(scene))?;
            Ok((Box::new(engine), why))
        }
        Backend::Auto => match find_hardware() {
            AdapterSearch::Hardware(adapter) => {
                let context = match GpuContext::from_adapter(adapter) {
                    Ok(context) => Arc::new(context),
                    // Refused (the precision self-test, Metal) or no device: the CPU engine.
                    Err(e) => return cpu(format!("auto: {e}; using the CPU engine")),
                };
                let name = context.describe();
                let report = context.report();
                match GpuEngine::new(&setup, context, gpu_options(scene)) {
                    Ok(engine) => Ok((
                        Box::new(engine),
                        format!("auto: hardware GPU {name}; using the GPU engine\n{report}"),
                    )),
                    Err(e) => cpu(format!(
                        "auto: the hardware GPU {name} cannot run this scene ({e}); using the CPU engine"
                    )),
                }
            }
            AdapterSearch::NoHardware(others) => cpu(if others.is_empty() {
                "auto: no GPU adapter at all; using the CPU engine".to_string()
            } else {
                format!(
                    "auto: no hardware GPU (only {}: software or unknown adapters, which run on the \
                     CPU cores several times slower than the CPU engine; use --backend gpu to run on \
                     them); using the CPU engine",
                    others.join(", ")
                )
            }),
        },
    }
}

/// Progress on stderr: a bar with ETA on a terminal, plain periodic lines otherwise.
struct Reporter {
    bar: Option<indicatif::ProgressBar>,
    quiet: bool,
    last_line: Instant,
}

impl Reporter {
    fn new(quiet: bool) -> Self {
        Self {
            bar: None,
            quiet,
            last_line: Instant::now(),
        }
    }

    fn terminal() -> bool {
        std::io::stderr().is_terminal()
    }

    fn line(&mut self, text: String, force: bool) {
        if self.quiet {
            return;
        }
        if let Some(bar) = &self.bar {
            bar.set_message(text);
            return;
        }
        if force || self.last_line.elapsed().as_secs_f64() > 10.0 {
            eprintln!("{text}");
            self.last_line = Instant::now();
        }
    }

    fn start_discharge(&mut self, steps: u64) {
        if self.quiet || !Self::terminal() {
            return;
        }
        let bar = indicatif::ProgressBar::new(steps);
        bar.set_style(
            indicatif::ProgressStyle::with_template("{bar:30} {percent:>3}% ETA {eta} {msg}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        self.bar = Some(bar);
    }

    fn set_position(&mut self, steps: u64) {
        if let Some(bar) = &self.bar {
            bar.set_position(steps);
        }
    }

    fn finish(&mut self) {
        if let Some(bar) = self.bar.take() {
            bar.finish_and_clear();
        }
    }

    fn say(&self, text: &str) {
        if !self.quiet {
            if let Some(bar) = &self.bar {
                bar.println(text);
            } else {
                eprintln!("{text}");
            }
        }
    }
}

/// Counts the particles that left the simulation box since the last call and says so: each is
/// mass the hopper lost without discharging it (not in W, not recycled in steady mode).
fn note_escapes(engine: &mut dyn Engine, host: &mut HostState, reporter: &Reporter) -> Result<()> {
    let escaped = engine.take_escaped()?;
    let Some(last) = escaped.last() else {
        return Ok(());
    };
    host.escaped += escaped.len() as u64;
    let ids: Vec<String> = escaped
        .iter()
        .take(8)
        .map(|e| e.particle.to_string())
        .collect();
    reporter.say(&format!(
        "warning: {} particle(s) left the simulation box (the hopper's bounding box, rounded up \
         to whole grid cells) by step {}: id {}{}; parked, not counted as discharged and not \
         recycled ({} in this run so far). Likely cause: particles thrown over the wall's top \
         (too fast an insertion), or through a wall (a time step too large for the stiffness)",
        escaped.len(),
        last.step,
        ids.join(", "),
        if escaped.len() > ids.len() {
            ", ..."
        } else {
            ""
        },
        host.escaped
    ));
    Ok(())
}

fn active_count(s: &Snapshot) -> usize {
    s.active.iter().filter(|&&a| a).count()
}

fn in_hopper(s: &Snapshot) -> usize {
    (0..s.position.len())
        .filter(|&i| s.active[i] && s.position[i].z > 0.0)
        .count()
}

fn steps_for(seconds: f64, dt: f64) -> u64 {
    (seconds / dt).round().max(1.0) as u64
}

fn output_dir(config: &SceneConfig, opts: &RunOptions) -> PathBuf {
    opts.out_dir
        .clone()
        .unwrap_or_else(|| PathBuf::from(&config.output_dir))
}

/// Runs a scene from the start.
pub fn run(config: SceneConfig, opts: &RunOptions) -> Result<RunSummary> {
    run_observed(config, opts, &mut [])
}

/// Creates the output folder of a fresh run, removing what an earlier run left there
/// that this run might not overwrite: its snapshots (`snapshot_NNNNN.vtu`,
/// `snapshots.pvd`), summary and checkpoint. Nothing else in the folder is touched.
fn prepare_output_dir(out: &Path) -> Result<()> {
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let entries = std::fs::read_dir(out).map_err(|e| Error::io(out, e))?;
    for entry in entries.flatten() {
        let name = entry.file_name();
        let name = name.to_string_lossy();
        let snapshot = name
            .strip_prefix("snapshot_")
            .and_then(|r| r.strip_suffix(".vtu"));
        let stale = snapshot.is_some_and(|n| n.len() == 5 && n.bytes().all(|b| b.is_ascii_digit()))
            || ["snapshots.pvd", SUMMARY_JSON, checkpoint::CHECKPOINT_FILE].contains(&&*name);
        if stale {
            std::fs::remove_file(entry.path()).map_err(|e| Error::io(entry.path(), e))?;
        }
    }
    Ok(())
}

/// Runs a scene from the start, showing every host interval to the standard
/// observers and to `extra`.
pub fn run_observed(
    config: SceneConfig,
    opts: &RunOptions,
    extra: &mut [&mut dyn Observer],
) -> Result<RunSummary> {
    let out = output_dir(&config, opts);
    prepare_output_dir(&out)?;
    let scene = Scene::from_config(config)?;
    let (mut engine, why) = choose_engine(opts.backend, &scene)?;
    if !opts.quiet {
        eprintln!("{why}");
    }
    park_all(engine.as_mut())?;
    let host = fresh_host(&scene);
    drive(engine.as_mut(), &scene, host, &out, opts, None, extra)
}

/// The host state of a run that has not started.
fn fresh_host(scene: &Scene) -> HostState {
    HostState {
        rng: ChaCha8Rng::seed_from_u64(scene.config.seed),
        fill: FillProgress::default(),
        bed: None,
        opened_at_step: None,
        counter: DischargeCounter::default(),
        height_band: vec![-1; scene.capacity],
        csv_rows: 0,
        snapshots: Vec::new(),
        next_snapshot_step: 0,
        next_checkpoint_step: checkpoint_steps(scene),
        jammed: false,
        stop_reason: StopReason::Duration,
        window_end: None,
        fill_wall_seconds: 0.0,
        discharge_wall_seconds: 0.0,
        particle_steps: 0,
        fill_steps: 0,
        escaped: 0,
        observers: Default::default(),
        csv_written: None,
        finished: false,
    }
}

/// Continues a run from the checkpoint in `dir`.
pub fn resume(dir: &Path, opts: &RunOptions) -> Result<RunSummary> {
    resume_observed(dir, opts, &mut [])
}

pub fn resume_observed(
    dir: &Path,
    opts: &RunOptions,
    extra: &mut [&mut dyn Observer],
) -> Result<RunSummary> {
    let cp: Checkpoint = checkpoint::load(dir)?;
    resume::check_version_and_scene(&cp, dir)?;
    let config = scene::from_value(cp.scene.clone(), &cp.scene_name)?;
    let scene = Scene::from_config(config)?;
    resume::check_host_arrays(&cp, &scene, dir)?;
    if let Some(done) = resume::finished_run(&cp, &scene, dir)? {
        if !opts.quiet {
            eprintln!(
                "ellipdem: the run in {} has finished ({:?}); nothing to resume (its results: {})",
                dir.display(),
                cp.host.stop_reason,
                dir.join(SUMMARY_JSON).display()
            );
        }
        return Ok(done);
    }
    let (mut engine, why) = choose_engine(opts.backend, &scene)?;
    if !opts.quiet {
        eprintln!("{why} (resuming a run checkpointed on {})", cp.backend);
    }
    engine.load_state(cp.engine)?;
    let csv = if cp.host.opened_at_step.is_some() {
        let (writer, note) = CsvWriter::resume(
            &dir.join(DISCHARGE_CSV),
            cp.host.csv_rows,
            cp.host.csv_written,
        )?;
        if let (Some(note), false) = (note, opts.quiet) {
            eprintln!("ellipdem: {note}");
        }
        Some(writer)
    } else {
        None
    };

    drive(engine.as_mut(), &scene, cp.host, dir, opts, csv, extra)
}

fn checkpoint_steps(scene: &Scene) -> u64 {
    if scene.config.checkpoint_every > 0.0 {
        steps_for(scene.config.checkpoint_every, scene.dt)
    } else {
        u64::MAX
    }
}

fn save_checkpoint(
    engine: &mut dyn Engine,
    scene: &Scene,
    host: &HostState,
    observers: &[&mut dyn Observer],
    out: &Path,
) -> Result<()> {
    let mut host = host.clone();
    host.observers = observers
        .iter()
        .map(|o| (o.name().to_string(), o.save()))
        .collect();
    let cp = Checkpoint {
        version: CHECKPOINT_VERSION,
        scene_fnv1a: Some(resume::scene_fingerprint(&scene.config.source)),
        scene: scene.config.source.clone(),
        scene_name: scene.config.name.clone(),
        backend: engine.describe(),
        engine: engine.save_state()?,
        host,
    };
    checkpoint::save(out, &cp)
}

/// The fill (docs/PHYSICS.md §4 and `scene::fill`): insertion batches, pouring and
/// settling with the orifice closed, until the bed has settled; observers see every
/// host interval, checkpoints are kept and an interrupt stops it with one.
fn fill_phase(
    engine: &mut dyn Engine,
    scene: &Scene,
    host: &mut HostState,
    reporter: &mut Reporter,
    observers: &mut [&mut dyn Observer],
    out: &Path,
) -> Result<()> {
    let ckpt_steps = checkpoint_steps(scene);
    let fill_clock = Instant::now();
    let fill_wall_before = host.fill_wall_seconds;
    while !host.fill.done {
        let before = engine.step_count();
        let active_before = host.fill.inserted as u64;
        fill_step(engine, scene, &mut host.rng, &mut host.fill)?;
        note_escapes(engine, host, reporter)?;
        let advanced = engine.step_count() - before;
        host.particle_steps += advanced * active_before.max(host.fill.inserted as u64);
        host.fill_steps += advanced;
        host.fill_wall_seconds = fill_wall_before + fill_clock.elapsed().as_secs_f64();
        reporter.line(
            format!(
                "fill: t = {:.3} s, {} of {} particles in, kinetic energy {:.2e} J/particle (settled below {:.2e})",
                engine.time(),
                host.fill.inserted,
                scene.capacity,
                host.fill.kinetic_energy_per_particle,
                settle_threshold(scene)
            ),
            false,
        );
        if !observers.is_empty() {
            let snap = engine.snapshot()?;
            notify(engine, observers, Stage::Fill, None, &snap)?;
        }
        if interrupt::raised() {
            save_checkpoint(engine, scene, host, observers, out)?;
            return Err(interrupt::interrupted(engine.time(), out));
        }
        if engine.step_count() >= host.next_checkpoint_step {
            save_checkpoint(engine, scene, host, observers, out)?;
            host.next_checkpoint_step = engine.step_count().saturating_add(ckpt_steps);
        }
    }
    Ok(())
}

fn drive(
    engine: &mut dyn Engine,
    scene: &Scene,
    mut host: HostState,
    out: &Path,
    opts: &RunOptions,
    mut csv: Option<CsvWriter>,
    extra: &mut [&mut dyn Observer],
) -> Result<RunSummary> {
    // The standard observers plus the caller's, with their states from the
    // checkpoint when resuming.
    let mut standard = standard_observers(scene);
    let mut list: Vec<&mut dyn Observer> = Vec::new();
    for o in standard.iter_mut() {
        list.push(o.as_mut());
    }
    for o in extra.iter_mut() {
        list.push(&mut **o);
    }
    for o in list.iter_mut() {
        if let Some(state) = host.observers.get(o.name()) {
            o.load(state)?;
        }
    }
    let observers: &mut [&mut dyn Observer] = &mut list;
    let mut reporter = Reporter::new(opts.quiet);
    let ckpt_steps = checkpoint_steps(scene);
    let dt = scene.dt;
    reporter.say(&format!(
        "ellipdem: scene `{}` on {}: up to {} particles, dt = {:.3e} s ({:.3} of the Rayleigh time), overlap {}",
        scene.config.name,
        engine.describe(),
        scene.capacity,
        dt,
        dt / scene.rayleigh_time,
        scene.config.overlap.name()
    ));

    fill_phase(engine, scene, &mut host, &mut reporter, observers, out)?;

    // Open the orifice.
    let chunk = steps_for(scene.config.output_every, dt);
    let snapshot_steps = if scene.config.snapshot_every > 0.0 {
        steps_for(scene.config.snapshot_every, dt)
    } else {
        u64::MAX
    };
    if host.opened_at_step.is_none() {
        let snap = engine.snapshot()?;
        let bed = scene_bed_properties(&snap, scene);
        for i in 0..snap.position.len() {
            if snap.active[i] {
                let band =
                    (snap.position[i].z / bed.surface_height * HEIGHT_BANDS as f64).floor() as i32;
                host.height_band[i] = band.clamp(0, HEIGHT_BANDS - 1);
            }
        }
        reporter.say(&format!(
            "filled: {} particles in {:.3} s simulated ({:.1} s wall), bed height {:.4} m, packing fraction {:.4}, \
             bulk density {:.1} kg/m^3",
            active_count(&snap),
            engine.time(),
            host.fill_wall_seconds,
            bed.surface_height,
            bed.packing_fraction,
            bed.bulk_density
        ));
        host.bed = Some(bed);
        notify(engine, observers, Stage::Settled, None, &snap)?;
        host.opened_at_step = Some(engine.step_count());
        engine.set_wall(PLATE_WALL, scene.plate(true))?;
        let mut writer = CsvWriter::create(&out.join(DISCHARGE_CSV), &CSV_HEADER)?;
        writer.row(&csv_row(
            0.0,
            &host.counter,
            in_hopper(&snap),
            engine.time(),
        ))?;
        host.csv_rows = 1;
        host.csv_written = Some(writer.written());
        csv = Some(writer);
        // Saturating: an interval of 0 (none) is u64::MAX steps.
        host.next_snapshot_step = u64::MAX;
        host.next_checkpoint_step = engine.step_count().saturating_add(ckpt_steps);
        if snapshot_steps != u64::MAX {
            write_snapshot(&snap, scene, &mut host, out, 0.0)?;
            host.next_snapshot_step = engine.step_count().saturating_add(snapshot_steps);
        }
        save_checkpoint(engine, scene, &host, observers, out)?;
    }
    let opened = host.opened_at_step.unwrap_or(0);
    let mut csv = csv.ok_or_else(|| Error::Input {
        context: "resume".into(),
        message: "discharge.csv is missing".into(),
    })?;
    let bed = host.bed.ok_or_else(|| Error::Input {
        context: "resume".into(),
        message: "the checkpoint has an open orifice but no bed measurement".into(),
    })?;
    let total_steps = steps_for(scene.config.discharge_duration, dt);
    reporter.start_discharge(total_steps);

    // Discharge.
    let clock = Instant::now();
    let wall_before = host.discharge_wall_seconds;
    loop {
        let done_steps = engine.step_count() - opened;
        if done_steps >= total_steps {
            break;
        }
        let steps = chunk.min(total_steps - done_steps);
        crate::engine::advance_for_observers(engine, steps)?;
        let events = engine.take_discharged()?;
        note_escapes(engine, &mut host, &reporter)?;
        let t = (engine.step_count() - opened) as f64 * dt;
        for e in &events {
            host.counter
                .record((e.step - opened) as f64 * dt, scene.particle_mass);
        }
        let mut snap = engine.snapshot()?;
        if scene.config.discharge_mode == DischargeMode::Steady && !events.is_empty() {
            let spots = recycle_spots(
                scene,
                &snap,
                bed.surface_height,
                events.len(),
                &mut host.rng,
            );
            if spots.len() < events.len() {
                return Err(Error::Input {
                    context: "steady discharge".into(),
                    message: format!(
                        "no free spot above the bed for {} recycled particles: the hopper is too full",
                        events.len() - spots.len()
                    ),
                });
            }
            for (e, spot) in events.iter().zip(&spots) {
                engine.place(e.particle, spot.center, spot.orientation)?;
                host.height_band[e.particle as usize] = -1;
            }
            snap = engine.snapshot()?;
        }
        notify(engine, observers, Stage::Discharge, Some(t), &snap)?;
        let active = active_count(&snap) as u64;
        host.particle_steps += steps * active;
        let remaining = in_hopper(&snap);
        csv.row(&csv_row(t, &host.counter, remaining, engine.time()))?;
        host.csv_rows += 1;
        host.csv_written = Some(csv.written());
        if engine.step_count() >= host.next_snapshot_step {
            write_snapshot(&snap, scene, &mut host, out, t)?;
            host.next_snapshot_step = engine.step_count().saturating_add(snapshot_steps);
        }
        reporter.set_position(engine.step_count() - opened);
        let wall = wall_before + clock.elapsed().as_secs_f64();
        reporter.line(
            format!(
                "discharge: t = {t:.3} of {:.3} s, {} discharged, W(last {SLIDING_WINDOW} s) = {:.4} kg/s, \
                 {:.3e} particle-steps/s",
                scene.config.discharge_duration,
                host.counter.count(),
                host.counter.sliding_rate(t, SLIDING_WINDOW),
                host.particle_steps as f64 / (host.fill_wall_seconds + wall).max(1e-9)
            ),
            false,
        );
        if scene.config.discharge_mode == DischargeMode::Empty && host.window_end.is_none() {
            let surface =
                surface_height(&snap, &scene.shape, scene.hopper_radius, PACKING_ESTIMATE);
            if surface < empty_window_floor(scene) {
                host.window_end = Some(t);
            }
        }
        let since_last = t - host.counter.last_time().unwrap_or(0.0);
        if remaining > 0 && since_last > scene.config.jam_time {
            // An arch over the orifice is a jam; a flat bottom that drained down to its
            // stagnant shoulders, with the orifice clear, is the normal end of emptying.
            let over_orifice = particles_over_orifice(&snap, scene);
            host.stop_reason = if over_orifice > 0 {
                StopReason::Jammed
            } else {
                StopReason::Drained
            };
            host.jammed = host.stop_reason == StopReason::Jammed;
            reporter.say(&format!(
                "discharge stopped: nothing left the hopper for {since_last:.3} s with {remaining} particles inside, \
                 {over_orifice} of them over the orifice ({:?})",
                host.stop_reason
            ));
            break;
        }
        if scene.config.discharge_mode == DischargeMode::Empty && remaining == 0 {
            host.stop_reason = StopReason::Emptied;
            break;
        }
        if interrupt::raised() {
            reporter.finish();
            host.discharge_wall_seconds = wall_before + clock.elapsed().as_secs_f64();
            save_checkpoint(engine, scene, &host, observers, out)?;
            return Err(interrupt::interrupted(t, out));
        }
        if engine.step_count() >= host.next_checkpoint_step {
            host.discharge_wall_seconds = wall_before + clock.elapsed().as_secs_f64();
            save_checkpoint(engine, scene, &host, observers, out)?;
            host.next_checkpoint_step = engine.step_count().saturating_add(ckpt_steps);
        }
        if opts.stop_after.is_some_and(|stop| t >= stop - 0.5 * dt) {
            reporter.finish();
            host.discharge_wall_seconds = wall_before + clock.elapsed().as_secs_f64();
            save_checkpoint(engine, scene, &host, observers, out)?;
            reporter.say(&format!(
                "stopped at t = {t:.4} s as asked; resume with --resume {}",
                out.display()
            ));
            return Ok(RunSummary {
                rate: estimate_rate(
                    &host.counter,
                    scene.config.measure_from.min(t),
                    t,
                    scene.config.output_every,
                    host.jammed,
                ),
                bed,
                backend: engine.describe(),
                summary: Value::Null,
                out_dir: out.to_path_buf(),
                finished: false,
            });
        }
    }
    reporter.finish();
    host.discharge_wall_seconds = wall_before + clock.elapsed().as_secs_f64();
    let t_end = (engine.step_count() - opened) as f64 * dt;
    let rate = final_rate(&host, scene, t_end);
    let mut summary = summary_json(engine, scene, &host, &bed, &rate, t_end);
    let mut analysis = serde_json::Map::new();
    for o in observers.iter_mut() {
        analysis.insert(o.name().to_string(), o.finish(out)?);
    }
    if let (Some(w), Some(e), Some(orifice)) =
        (rate.rate, rate.standard_error, analysis.get_mut("orifice"))
    {
        if let Some(flow) = orifice["mass_flow"].as_f64() {
            orifice["rate_check"] = crate::analysis::orifice::rate_check(
                flow,
                orifice["mass_flow_error"].as_f64(),
                w,
                e,
            );
        }
    }
    summary["analysis"] = Value::Object(analysis);
    let path = out.join(SUMMARY_JSON);
    std::fs::write(
        &path,
        serde_json::to_string_pretty(&summary).unwrap_or_default(),
    )
    .map_err(|e| Error::io(&path, e))?;
    host.finished = true;
    save_checkpoint(engine, scene, &host, observers, out)?;
    let message = match (rate.status, rate.rate, rate.standard_error) {
        (FlowStatus::Steady, Some(w), Some(err)) => format!(
            "discharge rate W = {w:.5} +- {err:.5} kg/s over [{:.3}, {:.3}] s ({} particles){}",
            rate.window_start,
            rate.window_end,
            rate.events_in_window,
            if rate.plateau_reached == Some(false) {
                "; the error's blocking curve has not reached its plateau (the flux is \
                 correlated over more than an eighth of the window): a lower bound"
            } else {
                ""
            }
        ),
        (status, w, _) => format!(
            "no steady discharge rate: {:?} ({} particles discharged{})",
            status,
            host.counter.count(),
            w.map(|w| format!(", mean flux {w:.5} kg/s"))
                .unwrap_or_default()
        ),
    };
    // The result goes to stdout, with --quiet too (--quiet silences the progress on
    // stderr, not the answer).
    println!("{message}");
    Ok(RunSummary {
        rate,
        bed,
        backend: engine.describe(),
        summary,
        out_dir: out.to_path_buf(),
        finished: true,
    })
}

/// The discharge rate of a run that ended `t_end` after the orifice opened: over the
/// measuring window, which an emptying run closes when its surface fell too low.
fn final_rate(host: &HostState, scene: &Scene, t_end: f64) -> RateEstimate {
    let window_end = host.window_end.unwrap_or(t_end).min(t_end);
    estimate_rate(
        &host.counter,
        scene.config.measure_from.min(window_end),
        window_end,
        scene.config.output_every,
        host.jammed,
    )
}

/// Shows the current state to the observers, reading back loads only if asked.
fn notify(
    engine: &mut dyn Engine,
    observers: &mut [&mut dyn Observer],
    stage: Stage,
    discharge_time: Option<f64>,
    snapshot: &Snapshot,
) -> Result<()> {
    if observers.is_empty() {
        return Ok(());
    }
    let wall_loads = if observers.iter().any(|o| o.needs_wall_loads()) {
        Some(engine.wall_loads()?)
    } else {
        None
    };
    let pair_loads = if observers.iter().any(|o| o.needs_pair_loads()) {
        Some(engine.pair_loads()?)
    } else {
        None
    };
    let observation = Observation {
        stage,
        time: engine.time(),
        discharge_time,
        snapshot,
        wall_loads: wall_loads.as_deref(),
        pair_loads: pair_loads.as_deref(),
    };
    for o in observers.iter_mut() {
        o.observe(&observation);
    }
    Ok(())
}

fn csv_row(t: f64, counter: &DischargeCounter, in_hopper: usize, sim_time: f64) -> Vec<String> {
    vec![
        format!("{t:.6}"),
        counter.count().to_string(),
        format!("{:.9e}", counter.total_mass()),
        format!("{:.9e}", counter.sliding_rate(t, SLIDING_WINDOW)),
        in_hopper.to_string(),
        format!("{sim_time:.6}"),
    ]
}

fn write_snapshot(
    snap: &Snapshot,
    scene: &Scene,
    host: &mut HostState,
    out: &Path,
    t: f64,
) -> Result<()> {
    let name = format!("snapshot_{:05}.vtu", host.snapshots.len());
    write_vtu(&out.join(&name), snap, &scene.shape, &host.height_band)?;
    host.snapshots.push((t, name));
    write_pvd(&out.join("snapshots.pvd"), &host.snapshots)
}

fn summary_json(
    engine: &mut dyn Engine,
    scene: &Scene,
    host: &HostState,
    bed: &BedProperties,
    rate: &RateEstimate,
    t_end: f64,
) -> Value {
    let stats = engine.solver_stats();
    let wall = host.fill_wall_seconds + host.discharge_wall_seconds;
    let d_v = scene.shape.equivalent_diameter();
    let d0 = scene.config.orifice_diameter;
    // Reference only: Beverloo with the textbook sphere constants C = 0.58, k = 1.5.
    let beverloo = if d0 > 1.5 * d_v {
        Some(0.58 * bed.bulk_density * scene.config.gravity.sqrt() * (d0 - 1.5 * d_v).powf(2.5))
    } else {
        None
    };
    json!({
        "scene": scene.config.source,
        "name": scene.config.name,
        "backend": engine.describe(),
        "particles": scene.capacity,
        "particles_inserted": host.fill.inserted,
        "steps": engine.step_count(),
        "fill_steps": host.fill_steps,
        "escaped_particles": host.escaped,
        "dt": scene.dt,
        "dt_over_rayleigh_time": scene.dt / scene.rayleigh_time,
        "rayleigh_time": scene.rayleigh_time,
        "overlap": scene.config.overlap.name(),
        "wall_time_seconds": wall,
        "fill_wall_time_seconds": host.fill_wall_seconds,
        "discharge_wall_time_seconds": host.discharge_wall_seconds,
        "particle_steps": host.particle_steps,
        "particle_steps_per_second": host.particle_steps as f64 / wall.max(1e-9),
        "fill_time": host.opened_at_step.map(|s| s as f64 * scene.dt),
        "bed": bed,
        "packing_fraction": bed.packing_fraction,
        "bulk_density": bed.bulk_density,
        "discharge": {
            "mode": match scene.config.discharge_mode { DischargeMode::Steady => "steady", DischargeMode::Empty => "empty" },
            "duration": t_end,
            "discharged_count": host.counter.count(),
            "discharged_mass": host.counter.total_mass(),
            "status": rate.status,
            "rate": rate.rate,
            "rate_standard_error": rate.standard_error,
            "window": [rate.window_start, rate.window_end],
            "events_in_window": rate.events_in_window,
            "first_half_rate": rate.first_half_rate,
            "second_half_rate": rate.second_half_rate,
            "block_length": rate.block_length,
            "rate_estimator": "mean flux over the window (discharged mass / window length); error: block-averaged standard error of that mean (docs/PHYSICS.md §5)",
            "blocking": rate.blocking,
            "plateau_reached": rate.plateau_reached,
            "drift": rate.drift,
            "jammed": host.jammed,
            "stop_reason": host.stop_reason,
            "window_end_reason": if host.window_end.is_some() { "free surface below max(D, 2 D0)" } else { "end of run" },
        },
        "beverloo_reference_rate": beverloo,
        "beverloo_valid_geometry": scene.beverloo_valid(),
        "newton": stats,
        "newton_mean_iterations": stats.mean_iterations(),
    })
}
