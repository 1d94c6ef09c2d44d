//! Headless benchmarks: a ladder of N for spheres, oblate AR 0.5 and
//! prolate AR 2, in a dense bed and in a discharging hopper, on each backend.
//! Speed is reported as particle-steps per second with N, contacts per particle,
//! Newton iterations per contact and the adapter; never asserted in tests.
//!
//! The beds are built, not poured (pouring 1e6 particles would take hours on a CPU):
//! a body-centred cubic lattice of touching spheres, stretched affinely to the
//! spheroid's semi-axes (an affine map keeps tangency, so aligned spheroids touch
//! their eight neighbours) just touching, inside the hopper cylinder; gravity then
//! loads the contacts. BCC is mechanically stable under gravity and its coordination
//! (8) and packing fraction (0.68) are those of dense random beds of spheroids. The
//! discharging hopper is the same bed with the orifice open.

use crate::contact::material::{particle_pair_params, rayleigh_time, wall_pair_params, Material};
use crate::contact::walls::{Cylinder, Plate};
use crate::contact::OverlapDefinition;
use crate::cpu::CpuEngine;
use crate::engine::{Engine, EngineSetup, ParticleInit, Wall, WallSpec};
use crate::error::{Error, Result};
use crate::gpu::{GpuContext, GpuEngine, GpuOptions, SpherePath};
use crate::shape::Ellipsoid;
use glam::{DQuat, DVec3};
use serde::Serialize;
use std::sync::Arc;
use std::time::Instant;

#[derive(Clone, Copy, Debug, PartialEq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum BenchShape {
    Sphere,
    #[value(name = "oblate")]
    OblateAr05,
    #[value(name = "prolate")]
    ProlateAr2,
}

impl BenchShape {
    pub const ALL: [BenchShape; 3] = [
        BenchShape::Sphere,
        BenchShape::OblateAr05,
        BenchShape::ProlateAr2,
    ];
    pub fn aspect_ratio(self) -> f64 {
        match self {
            BenchShape::Sphere => 1.0,
            BenchShape::OblateAr05 => 0.5,
            BenchShape::ProlateAr2 => 2.0,
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            BenchShape::Sphere => "sphere",
            BenchShape::OblateAr05 => "oblate AR 0.5",
            BenchShape::ProlateAr2 => "prolate AR 2",
        }
    }
    pub fn ellipsoid(self) -> Ellipsoid {
        match self {
            BenchShape::Sphere => Ellipsoid::sphere(0.005),
            s => Ellipsoid::spheroid(0.01, s.aspect_ratio()),
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum BenchScene {
    /// Dense bed at rest in a closed hopper.
    Bed,
    /// The same bed with the orifice open (discharged particles leave at the sink).
    Discharge,
}

/// The material of the bench beds: the paper's reduced stiffness.
pub fn bench_material() -> Material {
    Material {
        youngs_modulus: 1e7,
        poisson_ratio: 0.29,
        sliding_friction: 0.4,
        rolling_friction: 5e-5,
        normal_damping: 0.3,
        tangential_damping: 0.3,
    }
}

/// A hopper holding about `n` particles of `shape` on the lattice described above.
pub fn bench_setup(shape: BenchShape, n: usize, scene: BenchScene, seed: u64) -> EngineSetup {
    let _ = seed;
    lattice_setup(shape.ellipsoid(), n, scene, &bench_material())
}

/// The lattice bed of `n` particles of any shape and material (see the module docs).
pub fn lattice_setup(e: Ellipsoid, n: usize, scene: BenchScene, m: &Material) -> EngineSetup {
    let a = e.semi_axes;
    // BCC of unit spheres: cube edge 4/sqrt(3), neighbours along the body diagonals;
    // stretched by the semi-axes and shrunk by 1e-6 so that neighbours just touch and
    // gravity, not stored elastic energy, sets the overlaps.
    let stretch = a * (4.0 / 3f64.sqrt()) * (1.0 - 1e-6);
    let cell_volume = stretch.x * stretch.y * stretch.z / 2.0;
    // Bed height = hopper diameter: n cells in a cylinder of volume pi D^3 / 4.
    let diameter = (4.0 * n as f64 * cell_volume / std::f64::consts::PI)
        .cbrt()
        .max(8.0 * a.max_element());
    let radius = 0.5 * diameter;
    let reach = e.bounding_radius();
    let mut particles = Vec::with_capacity(n);
    let nx = (diameter / stretch.x).ceil() as i64 + 2;
    let ny = (diameter / stretch.y).ceil() as i64 + 2;
    'fill: for iz in 0.. {
        for half in [0.0, 0.5] {
            for iy in -ny / 2..=ny / 2 {
                for ix in -nx / 2..=nx / 2 {
                    if particles.len() == n {
                        break 'fill;
                    }
                    let lattice = DVec3::new(ix as f64 + half, iy as f64 + half, iz as f64 + half);
                    let c = lattice * stretch + DVec3::Z * a.z;
                    if c.truncate().length() + reach > radius {
                        continue;
                    }
                    particles.push(ParticleInit {
                        shape: e,
                        density: 2500.0,
                        position: c,
                        orientation: DQuat::IDENTITY,
                        velocity: DVec3::ZERO,
                        angular_velocity: DVec3::ZERO,
                    });
                }
            }
        }
    }
    let m = *m;
    let height = particles.iter().map(|p| p.position.z).fold(0.0, f64::max) + reach;
    let orifice = if scene == BenchScene::Discharge {
        diameter / 3.0
    } else {
        0.0
    };
    EngineSetup {
        particles,
        walls: vec![
            WallSpec {
                wall: Wall::Cylinder(Cylinder {
                    axis_point: DVec3::ZERO,
                    axis: DVec3::Z,
                    radius,
                }),
                params: wall_pair_params(&m, &m),
            },
            WallSpec {
                wall: Wall::Plate(Plate {
                    center: DVec3::ZERO,
                    normal: DVec3::Z,
                    orifice_radius: orifice,
                }),
                params: wall_pair_params(&m, &m),
            },
        ],
        particle_params: particle_pair_params(&m),
        gravity: DVec3::new(0.0, 0.0, -9.81),
        dt: 0.2 * rayleigh_time(e.min_radius_of_curvature(), 2500.0, &m),
        overlap: OverlapDefinition::Projected,
        solver: Default::default(),
        domain_min: DVec3::new(-radius, -radius, -4.0 * reach),
        domain_max: DVec3::new(radius, radius, height + reach),
        sink_height: Some(-2.0 * reach),
    }
}

/// One benchmark measurement.
#[derive(Clone, Debug, Serialize)]
pub struct BenchRow {
    pub backend: String,
    pub shape: BenchShape,
    pub scene: BenchScene,
    pub particles: usize,
    pub steps: u64,
    /// Wall time of the timed steps, after warm-up (s).
    pub wall_seconds: f64,
    pub particle_steps_per_second: f64,
    /// Particle–particle contacts per particle (2 x pairs / N) at the end.
    pub contacts_per_particle: f64,
    pub wall_contacts_per_particle: f64,
    /// Newton (plus secular) iterations per ellipsoid contact solve in the timed steps.
    pub newton_iterations_per_solve: f64,
    /// Engine memory per particle (bytes): host RAM for the CPU engine, device
    /// buffers for the GPU engine.
    pub memory_bytes_per_particle: f64,
    /// Neighbour-list builds per 100 timed steps.
    pub list_builds_per_100_steps: f64,
    /// Candidate pairs per particle (2 x pairs / N) in the lists at the end, where the
    /// backend keeps lists across steps.
    pub candidates_per_particle: Option<f64>,
    /// Wall time by stage (s) within the timed steps, where the backend measures it.
    pub stages: serde_json::Value,
    /// GPU rows: the device memory traffic per particle-step by kernel, a model
    /// (`gpu::traffic`) fed with this row's measured lists, contacts and builds.
    pub traffic: Option<Vec<crate::gpu::traffic::KernelTraffic>>,
    /// GPU rows: dispatches per step, recorded and with work between list builds.
    pub dispatches: Option<crate::gpu::passes::Dispatches>,
}

/// Backends a bench can run on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BenchBackend {
    Cpu,
    /// The GPU engine with default options on the preferred adapter (hardware, else software).
    Gpu,
}

/// Runs one benchmark row: `warmup` steps, then `steps` timed steps.
pub fn bench_row(
    backend: BenchBackend,
    shape: BenchShape,
    scene: BenchScene,
    n: usize,
    warmup: u64,
    steps: u64,
) -> Result<BenchRow> {
    match backend {
        // One device per process (GpuContext::shared), not one per row.
        BenchBackend::Gpu => gpu_bench_row(
            &GpuContext::shared()?,
            &GpuOptions::default(),
            shape,
            scene,
            n,
            warmup,
            steps,
        ),
        BenchBackend::Cpu => {
            let setup = bench_setup(shape, n, scene, 7);
            let particles = setup.particles.len();
            let mut engine = CpuEngine::new(&setup)?;
            // Observers read loads only at output steps; a bench has none.
            engine.set_record_loads(false);
            engine.advance(warmup)?;
            let stats0 = engine.solver_stats();
            let stages0 = engine.stage_times();
            let builds0 = engine.list_builds();
            let clock = Instant::now();
            engine.advance(steps)?;
            let wall = clock.elapsed().as_secs_f64();
            let stats = engine.solver_stats();
            let stages = engine.stage_times();
            let active = engine.active_count().max(1);
            let solves = stats.solves - stats0.solves;
            Ok(BenchRow {
                backend: engine.describe(),
                shape,
                scene,
                particles,
                steps,
                wall_seconds: wall,
                particle_steps_per_second: (active as u64 * steps) as f64 / wall,
                contacts_per_particle: 2.0 * stats.pair_contacts as f64 / active as f64,
                wall_contacts_per_particle: stats.wall_contacts as f64 / active as f64,
                newton_iterations_per_solve: if solves > 0 {
                    (stats.total_iterations - stats0.total_iterations) as f64 / solves as f64
                } else {
                    0.0
                },
                memory_bytes_per_particle: engine.memory_per_particle(),
                list_builds_per_100_steps: 100.0 * (engine.list_builds() - builds0) as f64
                    / steps as f64,
                candidates_per_particle: Some(
                    2.0 * engine.candidate_pairs() as f64 / active as f64,
                ),
                stages: serde_json::json!({
                    "integrate": stages.integrate - stages0.integrate,
                    "broad_phase": stages.broad_phase - stages0.broad_phase,
                    "pair_contacts": stages.pairs - stages0.pairs,
                    "wall_contacts": stages.walls - stages0.walls,
                    "gather": stages.gather - stages0.gather,
                }),
                traffic: None,
                dispatches: None,
            })
        }
    }
}

/// Steps between the host's read-backs in a GPU bench row: a snapshot and the discharge events,
/// as the hopper job reads them every output interval (0.002 to 0.01 s there, 20 to 300 steps).
pub const GPU_OBSERVE_EVERY: u64 = 50;

/// Steps of a GPU row whose stages are timed by timestamp queries (after the warm-up, before the
/// timed steps, which run unprofiled).
pub const GPU_PROFILED_STEPS: u32 = 40;

/// One GPU benchmark row: `warmup` steps (they include the software adapter's shader JIT), a
/// profile of [`GPU_PROFILED_STEPS`] steps with each stage in its own timestamped pass, then
/// `steps` timed steps recorded as in production (one pass per submit) with a snapshot and the
/// discharge events read back every [`GPU_OBSERVE_EVERY`] steps ("observers", host clock).
/// Stage times are the profiled median per-step GPU times times the timed steps, so they and
/// `observers` can be set against `wall_seconds` (the rest is submission and synchronisation).
pub fn gpu_bench_row(
    context: &Arc<GpuContext>,
    options: &GpuOptions,
    shape: BenchShape,
    scene: BenchScene,
    n: usize,
    warmup: u64,
    steps: u64,
) -> Result<BenchRow> {
    let setup = bench_setup(shape, n, scene, 7);
    let particles = setup.particles.len();
    let mut engine = GpuEngine::new(&setup, context.clone(), *options)?;
    let m = measure_gpu(&mut engine, warmup, steps)?;
    let builds = m.builds;
    let entries: u64 = engine.neighbour_counts()?.iter().map(|&c| c as u64).sum();
    let candidates = entries as f64 / m.active as f64;
    let spec = *engine.specialization();
    let inputs = crate::gpu::traffic::TrafficInputs {
        list_entries: candidates,
        pair_contacts: 2.0 * m.pair_contacts as f64 / m.active as f64,
        wall_contacts: m.wall_contacts as f64 / m.active as f64,
        builds_per_step: builds as f64 / steps.max(1) as f64,
        particles_per_cell: m.active as f64 / engine.grid().cell_count() as f64,
        walls: setup.walls.len() as u32,
        wall_slots: engine.wall_slots_peak() as f64 / m.active as f64,
        near_walls: engine.particles_near_walls()? as f64 / m.active as f64,
        has_cylinder: spec.has_cylinder,
        warm_starts: spec.variant == crate::gpu::shaders::ShapeVariant::Ellipsoids,
    };
    Ok(BenchRow {
        backend: engine.describe(),
        shape,
        scene,
        particles,
        steps,
        wall_seconds: m.wall_seconds,
        particle_steps_per_second: (m.active as u64 * steps) as f64 / m.wall_seconds,
        contacts_per_particle: 2.0 * m.pair_contacts as f64 / m.active as f64,
        wall_contacts_per_particle: m.wall_contacts as f64 / m.active as f64,
        newton_iterations_per_solve: m.iterations_per_solve,
        memory_bytes_per_particle: engine.device_bytes() as f64 / particles as f64,
        list_builds_per_100_steps: 100.0 * builds as f64 / steps as f64,
        candidates_per_particle: Some(candidates),
        stages: m.stages,
        traffic: Some(crate::gpu::traffic::step_traffic(&inputs)),
        dispatches: Some(engine.dispatches_per_step()),
    })
}

/// What [`measure_gpu`] measures.
struct GpuMeasurement {
    wall_seconds: f64,
    /// Particles in play at the end.
    active: usize,
    pair_contacts: u64,
    wall_contacts: u64,
    iterations_per_solve: f64,
    stages: serde_json::Value,
    /// Neighbour-list builds in the timed steps.
    builds: u64,
}

/// Warm-up, stage profile and timed steps of a GPU engine (see [`gpu_bench_row`]).
fn measure_gpu(engine: &mut GpuEngine, warmup: u64, steps: u64) -> Result<GpuMeasurement> {
    engine.advance(warmup.max(1))?;
    let profile = engine.profile_stages(GPU_PROFILED_STEPS)?;
    engine.take_discharged()?;
    let stats0 = engine.solver_stats();
    let builds0 = engine.list_builds();
    let mut observers = 0.0;
    let clock = Instant::now();
    let mut done = 0;
    while done < steps {
        let chunk = GPU_OBSERVE_EVERY.min(steps - done);
        engine.advance(chunk)?;
        done += chunk;
        let observe = Instant::now();
        engine.snapshot()?;
        engine.take_discharged()?;
        observers += observe.elapsed().as_secs_f64();
    }
    let wall_seconds = clock.elapsed().as_secs_f64();
    let stats = engine.solver_stats();
    let builds = engine.list_builds() - builds0;
    let active = engine
        .snapshot()?
        .active
        .iter()
        .filter(|&&a| a)
        .count()
        .max(1);
    let solves = stats.solves - stats0.solves;
    let mut stages = serde_json::Map::new();
    match &profile {
        Some(p) => {
            for (name, seconds) in &p.seconds_per_step {
                stages.insert(name.to_string(), serde_json::json!(seconds * steps as f64));
            }
        }
        None => {
            stages.insert(
                "kernels".into(),
                serde_json::json!("not split: the adapter has no timestamp queries"),
            );
        }
    }
    stages.insert("observers".into(), serde_json::json!(observers));
    Ok(GpuMeasurement {
        wall_seconds,
        active,
        pair_contacts: stats.pair_contacts,
        wall_contacts: stats.wall_contacts,
        iterations_per_solve: if solves > 0 {
            (stats.total_iterations - stats0.total_iterations) as f64 / solves as f64
        } else {
            0.0
        },
        stages: serde_json::Value::Object(stages),
        builds,
    })
}

/// The GPU engine on the state of a hopper run's checkpoint (`ellipdem bench --checkpoint DIR`):
/// the scene and engine state from `DIR/checkpoint.json`, measured as [`gpu_bench_row`] does.
/// The host's recycling is not run, so in a steady discharge the particles that leave during the
/// measurement stay parked (a few per hundred steps). Returns the measurement as JSON: scene,
/// adapter, particles in play, steps, wall time, particle-steps/s, contacts per particle, device
/// memory per particle and the stages (s within the timed steps).
pub fn checkpoint_profile(
    context: &Arc<GpuContext>,
    dir: &std::path::Path,
    warmup: u64,
    steps: u64,
) -> Result<serde_json::Value> {
    let cp: crate::run::Checkpoint = crate::io::checkpoint::load(dir)?;
    let config = crate::config::scene::from_value(cp.scene.clone(), &cp.scene_name)?;
    let scene = crate::scene::Scene::from_config(config)?;
    let mut engine = GpuEngine::new(
        &scene.engine_setup(),
        context.clone(),
        crate::run::gpu_options(&scene),
    )?;
    engine.load_state(cp.engine)?;
    let checkpoint_step = engine.step_count();
    let m = measure_gpu(&mut engine, warmup, steps)?;
    Ok(serde_json::json!({
        "scene": scene.config.name,
        "checkpoint_step": checkpoint_step,
        "backend": engine.describe(),
        "particles_in_play": m.active,
        "steps": steps,
        "wall_seconds": m.wall_seconds,
        "seconds_per_step": m.wall_seconds / steps as f64,
        "particle_steps_per_second": (m.active as u64 * steps) as f64 / m.wall_seconds,
        "contacts_per_particle": 2.0 * m.pair_contacts as f64 / m.active as f64,
        "wall_contacts_per_particle": m.wall_contacts as f64 / m.active as f64,
        "newton_iterations_per_solve": m.iterations_per_solve,
        "memory_bytes_per_particle": engine.device_bytes() as f64 / engine.particle_count() as f64,
        "pair_records_peak_per_particle": engine.pair_records_peak() as f64 / engine.particle_count() as f64,
        "pair_record_pool_per_particle": engine.sizes().pair_records,
        "wall_slots_peak_per_particle": engine.wall_slots_peak() as f64 / engine.particle_count() as f64,
        "wall_slot_pool_per_particle": engine.sizes().wall_slots as f64 / engine.particle_count() as f64,
        "stages": m.stages,
    }))
}

/// What the sphere specialisation buys: the same sphere bed through the three
/// [`SpherePath`]s, in one run on one adapter.
#[derive(Clone, Debug, Serialize)]
pub struct SpecialisationGain {
    pub rows: Vec<(SpherePath, BenchRow)>,
    /// Wall time per step of the general pipelines over the sphere pipelines' (> 1: the
    /// specialisation is faster).
    pub general_over_specialised: f64,
    /// The same with spheres solved by Newton like any ellipsoid.
    pub newton_over_specialised: f64,
}

/// Runs the sphere bed of `n` particles through each sphere path, `repeats` times alternately
/// (the median of each, so a slow moment of a shared machine does not favour one path).
pub fn specialisation_gain(
    context: &Arc<GpuContext>,
    scene: BenchScene,
    n: usize,
    steps: u64,
    repeats: usize,
) -> Result<SpecialisationGain> {
    let paths = [
        SpherePath::Specialised,
        SpherePath::General,
        SpherePath::Newton,
    ];
    let mut runs: Vec<Vec<BenchRow>> = vec![Vec::new(); paths.len()];
    for _ in 0..repeats.max(1) {
        for (k, path) in paths.iter().enumerate() {
            let options = GpuOptions {
                sphere_path: *path,
                ..GpuOptions::default()
            };
            runs[k].push(gpu_bench_row(
                context,
                &options,
                BenchShape::Sphere,
                scene,
                n,
                5,
                steps,
            )?);
        }
    }
    let rows: Vec<(SpherePath, BenchRow)> = paths
        .iter()
        .zip(runs)
        .map(|(path, mut rs)| {
            rs.sort_by(|a, b| a.wall_seconds.total_cmp(&b.wall_seconds));
            (*path, rs.swap_remove(rs.len() / 2))
        })
        .collect();
    let time = |k: usize| rows[k].1.wall_seconds / rows[k].1.steps as f64;
    Ok(SpecialisationGain {
        general_over_specialised: time(1) / time(0),
        newton_over_specialised: time(2) / time(0),
        rows,
    })
}

/// Steps per row: enough for a stable figure (about 2e6 particle-steps), at least 20.
pub fn steps_for(n: usize, quick: bool) -> u64 {
    let budget = if quick { 3e5 } else { 2e6 };
    ((budget / n as f64).round() as u64).clamp(20, 500)
}

/// The ladder: every shape, both scenes, N = 1e3, 1e4 (quick) and 1e5, 1e6 (full,
/// where `max_particles` allows).
pub fn ladder(quick: bool, max_particles: usize) -> Vec<(BenchShape, BenchScene, usize)> {
    let ns: &[usize] = if quick {
        &[1_000, 10_000]
    } else {
        &[1_000, 10_000, 100_000, 1_000_000]
    };
    let mut rows = Vec::new();
    for &n in ns.iter().filter(|&&n| n <= max_particles) {
        for shape in BenchShape::ALL {
            for scene in [BenchScene::Bed, BenchScene::Discharge] {
                rows.push((shape, scene, n));
            }
        }
    }
    rows
}

/// A text table of rows.
pub fn table(rows: &[BenchRow]) -> String {
    let mut out = format!(
        "{:<28} {:<14} {:<9} {:>8} {:>6} {:>9} {:>12} {:>7} {:>7} {:>8} {:>7} {:>7}\n",
        "backend",
        "shape",
        "scene",
        "N",
        "steps",
        "wall s",
        "p-steps/s",
        "c/p",
        "it/sol",
        "B/part",
        "cand/p",
        "bld/100"
    );
    for r in rows {
        out.push_str(&format!(
            "{:<28} {:<14} {:<9} {:>8} {:>6} {:>9.3} {:>12.4e} {:>7.2} {:>7.2} {:>8.0} {:>7} {:>7.1}\n",
            truncate(&r.backend, 28),
            r.shape.name(),
            r.scene.name(),
            r.particles,
            r.steps,
            r.wall_seconds,
            r.particle_steps_per_second,
            r.contacts_per_particle,
            r.newton_iterations_per_solve,
            r.memory_bytes_per_particle,
            r.candidates_per_particle
                .map_or("-".to_string(), |c| format!("{c:.2}")),
            r.list_builds_per_100_steps
        ));
    }
    out
}

/// The traffic model of the rows that carry one (GPU rows), labelled by shape, scene and N,
/// with the bound at `bandwidth` (bytes/s) if given; `None` without GPU rows.
pub fn traffic_table(rows: &[BenchRow], bandwidth: Option<f64>) -> Option<String> {
    let traffic: Vec<_> = rows
        .iter()
        .filter_map(|r| {
            let mut label = format!("{} {} N = {}", r.shape.name(), r.scene.name(), r.particles);
            if let Some(d) = r.dispatches {
                label.push_str(&format!(
                    " ({} dispatches per step, {} with work between list builds)",
                    d.recorded, d.between_builds
                ));
            }
            r.traffic.clone().map(|t| (label, t))
        })
        .collect();
    (!traffic.is_empty()).then(|| crate::gpu::traffic::table(&traffic, bandwidth))
}

/// Each row's time by stage, as a share of its wall time (stages as the backend reports them).
pub fn stage_table(rows: &[BenchRow]) -> String {
    let mut out = String::from("time by stage (share of wall time):\n");
    for r in rows {
        let Some(stages) = r.stages.as_object() else {
            continue;
        };
        let parts: Vec<String> = stages
            .iter()
            .filter_map(|(name, v)| {
                v.as_f64()
                    .map(|s| format!("{name} {:.1}%", 100.0 * s / r.wall_seconds))
            })
            .collect();
        out.push_str(&format!(
            "{:<28} {:<14} {:<9} {:>8}: {}\n",
            truncate(&r.backend, 28),
            r.shape.name(),
            r.scene.name(),
            r.particles,
            parts.join(", ")
        ));
    }
    out
}

/// The backend column: `cpu (f64 reference)`, or `gpu: ` and the adapter's name without
/// its parenthesised details (printed in full above the table), cut to `n` characters.
fn truncate(s: &str, n: usize) -> String {
    let short = match s.strip_prefix("gpu: ") {
        Some(adapter) => format!("gpu: {}", adapter.split(" (").next().unwrap_or(adapter)),
        None => s.to_string(),
    };
    short.chars().take(n).collect()
}

impl BenchScene {
    pub fn name(self) -> &'static str {
        match self {
            BenchScene::Bed => "bed",
            BenchScene::Discharge => "discharge",
        }
    }
}

/// CSV of rows (stages flattened).
pub fn csv(rows: &[BenchRow]) -> String {
    let mut out = String::from(
        "backend,shape,scene,particles,steps,wall_seconds,particle_steps_per_second,contacts_per_particle,\
         wall_contacts_per_particle,newton_iterations_per_solve,memory_bytes_per_particle,\
         candidates_per_particle,list_builds_per_100_steps,stages\n",
    );
    for r in rows {
        out.push_str(&format!(
            "\"{}\",{},{:?},{},{},{},{},{},{},{},{},{},{},\"{}\"\n",
            r.backend.replace('"', "'"),
            r.shape.name(),
            r.scene,
            r.particles,
            r.steps,
            r.wall_seconds,
            r.particle_steps_per_second,
            r.contacts_per_particle,
            r.wall_contacts_per_particle,
            r.newton_iterations_per_solve,
            r.memory_bytes_per_particle,
            r.candidates_per_particle
                .map_or(String::new(), |c| c.to_string()),
            r.list_builds_per_100_steps,
            r.stages.to_string().replace('"', "'")
        ));
    }
    out
}

/// Writes JSON (and CSV beside it) if asked.
pub fn write(rows: &[BenchRow], json_path: Option<&std::path::Path>) -> Result<()> {
    if let Some(path) = json_path {
        let text = serde_json::to_string_pretty(rows).map_err(|e| Error::io(path, e))?;
        std::fs::write(path, text).map_err(|e| Error::io(path, e))?;
        let csv_path = path.with_extension("csv");
        std::fs::write(&csv_path, csv(rows)).map_err(|e| Error::io(&csv_path, e))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The lattice bed really is dense: close to eight particle contacts per particle
    /// (fewer at the walls and free surface), for every bench shape.
    #[test]
    fn bench_bed_is_dense() {
        for shape in BenchShape::ALL {
            let row = bench_row(BenchBackend::Cpu, shape, BenchScene::Bed, 400, 2, 3).unwrap();
            assert!(
                row.contacts_per_particle > 5.0 && row.contacts_per_particle <= 8.0,
                "{shape:?}: {row:?}"
            );
        }
    }
}
