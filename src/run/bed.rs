//! Fill once, discharge many: `ellipdem fill` settles a scene's bed and writes it as a
//! dump (`io::bed`), and `ellipdem run --bed` discharges from such a bed, or from one
//! another code settled (docs/ENGINES.md, "Beds from other codes").

use super::{
    choose_engine, drive, fill_phase, fresh_host, output_dir, prepare_output_dir, Reporter,
    RunOptions, RunSummary,
};
use crate::analysis::bed::{scene_bed_properties, BedProperties};
use crate::config::scene::SceneConfig;
use crate::error::{Error, Result};
use crate::io::bed::{read_dump, write_dump, BedParticle};
use crate::scene::fill::{park_all, FillProgress};
use crate::scene::Scene;
use crate::shape::Ellipsoid;
use glam::DVec3;
use serde_json::json;
use std::path::{Path, PathBuf};

/// The bed `ellipdem fill` writes in its output folder.
pub const BED_FILE: &str = "bed.dump";
/// What `ellipdem fill` measured of its bed, beside it.
pub const FILL_JSON: &str = "fill.json";

/// Where a bed settled: the dump's path, what the bed measures and its particle count.
#[derive(Clone, Debug)]
pub struct FilledBed {
    pub path: PathBuf,
    pub bed: BedProperties,
    pub particles: usize,
}

/// Fills the scene's hopper (the run's fill, orifice closed, until settled) and writes
/// the settled particles (those in play, in id order, at their positions and
/// orientations) to `BED_FILE` in the output folder, with `FILL_JSON` beside it.
pub fn fill_bed(config: SceneConfig, opts: &RunOptions) -> Result<FilledBed> {
    let out = output_dir(&config, opts);
    prepare_output_dir(&out)?;
    let scene = Scene::from_config(config)?;
    let (mut engine, why) = choose_engine(opts.backend, &scene)?;
    let mut reporter = Reporter::new(opts.quiet);
    reporter.say(&why);
    park_all(engine.as_mut())?;
    let mut host = fresh_host(&scene);
    // A bed folder is not a run to resume: no periodic checkpoints (an interrupt
    // still leaves one, which `run --resume` would take on as a whole run).
    host.next_checkpoint_step = u64::MAX;
    fill_phase(
        engine.as_mut(),
        &scene,
        &mut host,
        &mut reporter,
        &mut [],
        &out,
    )?;
    let snap = engine.snapshot()?;
    let radius = scene.shape.bounding_radius();
    let particles: Vec<BedParticle> = (0..snap.position.len())
        .filter(|&i| snap.active[i])
        .map(|i| BedParticle {
            position: snap.position[i],
            radius,
            semi_axes: scene.shape.semi_axes,
            orientation: snap.orientation[i],
        })
        .collect();
    let bed = scene_bed_properties(&snap, &scene);
    let r = scene.hopper_radius;
    let bounds = [
        DVec3::new(-r, -r, scene.sink_height),
        DVec3::new(r, r, scene.wall_height),
    ];
    let path = out.join(BED_FILE);
    write_dump(&path, engine.step_count(), bounds, &particles)?;
    let report = json!({
        "scene": scene.config.source,
        "bed_file": BED_FILE,
        "particles": particles.len(),
        "fill_time": engine.time(),
        "fill_steps": host.fill_steps,
        "dt": scene.dt,
        "fill_wall_seconds": host.fill_wall_seconds,
        "backend": engine.describe(),
        "bed": bed,
    });
    let fill_json = out.join(FILL_JSON);
    let text = serde_json::to_string_pretty(&report).map_err(|e| Error::Input {
        context: fill_json.display().to_string(),
        message: e.to_string(),
    })?;
    std::fs::write(&fill_json, text).map_err(|e| Error::io(&fill_json, e))?;
    reporter.say(&format!(
        "filled: {} particles in {:.3} s simulated ({:.1} s wall), bed height {:.4} m, packing fraction {:.4}; \
         bed written to {}",
        particles.len(),
        engine.time(),
        host.fill_wall_seconds,
        bed.surface_height,
        bed.packing_fraction,
        path.display()
    ));
    Ok(FilledBed {
        path,
        bed,
        particles: particles.len(),
    })
}

/// Runs a scene's discharge from a settled bed (see [`crate::io::bed`]): written by
/// `ellipdem fill`, or by another code. Its particles are placed at rest where the bed
/// has them, in its orientations; the bed sets `particles.count`, and the run goes
/// straight to opening the orifice. `bed_path` may be the dump or the folder `fill`
/// wrote it in.
pub fn run_from_bed(
    mut config: SceneConfig,
    bed_path: &Path,
    opts: &RunOptions,
) -> Result<RunSummary> {
    let bed_path = if bed_path.is_dir() {
        bed_path.join(BED_FILE)
    } else {
        bed_path.to_path_buf()
    };
    let bed_path = bed_path.as_path();
    let bed = read_dump(bed_path)?;
    if bed.is_empty() {
        return Err(Error::Input {
            context: format!("bed {}", bed_path.display()),
            message: "holds no particles".into(),
        });
    }
    config.amount = crate::config::scene::Amount::Count(bed.len());
    // The echo (and checkpoints, which rebuild the scene from it) say the same.
    if let Some(particles) = config
        .source
        .get_mut("particles")
        .and_then(|v| v.as_object_mut())
    {
        particles.remove("fill_height");
        particles.insert("count".into(), bed.len().into());
    }
    let out = output_dir(&config, opts);
    prepare_output_dir(&out)?;
    let scene = Scene::from_config(config)?;
    check_bed(&scene, &bed, bed_path)?;
    let (mut engine, why) = choose_engine(opts.backend, &scene)?;
    if !opts.quiet {
        eprintln!("{why}");
        eprintln!(
            "bed: {} particles from {}, placed at rest",
            bed.len(),
            bed_path.display()
        );
    }
    park_all(engine.as_mut())?;
    for (i, p) in bed.iter().enumerate() {
        engine.place(i as u32, p.position, p.orientation)?;
    }
    let mut host = fresh_host(&scene);
    host.fill = FillProgress {
        inserted: bed.len(),
        settling: false,
        done: true,
        batches: 0,
        kinetic_energy_per_particle: 0.0,
    };
    drive(engine.as_mut(), &scene, host, &out, opts, None, &mut [])
}

/// A bed must hold particles of the scene's shape, inside the hopper: a particle may
/// press into a wall by at most 10% of its smallest semi-axis (a settled bed's own
/// overlaps).
fn check_bed(scene: &Scene, bed: &[BedParticle], path: &Path) -> Result<()> {
    let a = scene.shape.semi_axes;
    let context = || format!("bed {}", path.display());
    let slack = 0.1 * a.min_element();
    for (i, p) in bed.iter().enumerate() {
        let mismatch = (p.semi_axes - a).abs().max_element() > 1e-6 * a.max_element();
        let horizontal = p.position.truncate();
        let outward = if horizontal.length() > 0.0 {
            (horizontal / horizontal.length()).extend(0.0)
        } else {
            DVec3::X
        };
        let extent = |u: DVec3| scene.shape.support_extent(p.orientation.inverse() * u);
        let radial = horizontal.length() + extent(outward) - scene.hopper_radius;
        let height = extent(DVec3::Z);
        let below = -(p.position.z - height);
        let above = p.position.z + height - scene.wall_height;
        let problem = if mismatch {
            Some(
                match (
                    Ellipsoid::new(p.semi_axes).is_sphere(),
                    scene.shape.is_sphere(),
                ) {
                    (true, true) => format!(
                        "radius {} m differs from the scene's particle radius {} m",
                        p.semi_axes.x, a.x
                    ),
                    (true, false) => format!(
                    "is a sphere of radius {} m, but the scene's particles.shape has semi-axes \
                     {a} m (a dump without shapex shapey shapez columns holds spheres)",
                    p.semi_axes.x
                ),
                    _ => format!(
                        "has semi-axes {} m, but the scene's particles.shape has {a} m",
                        p.semi_axes
                    ),
                },
            )
        } else if radial > slack {
            Some(format!(
                "lies {radial:.3e} m outside the cylinder of radius {} m",
                scene.hopper_radius
            ))
        } else if below > slack {
            Some(format!("lies {below:.3e} m below the plate"))
        } else if above > 0.0 {
            Some(format!(
                "reaches {above:.3e} m above hopper.wall_height = {} m",
                scene.wall_height
            ))
        } else {
            None
        };
        if let Some(problem) = problem {
            return Err(Error::Input {
                context: context(),
                message: format!("particle {i} (at {}) {problem}", p.position),
            });
        }
    }
    Ok(())
}
