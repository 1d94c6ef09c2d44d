//! Filling the hopper (docs/PHYSICS.md §5): batches of particles placed by random sequential
//! addition (exact ellipsoid overlap test, random orientations) in a zone above
//! everything already in the hopper, poured under gravity with the orifice closed,
//! then settled until the kinetic energy per particle falls below a threshold.
//!
//! The fill is a resumable state machine ([`FillProgress`]): the run loop calls
//! [`fill_step`] repeatedly and may checkpoint between calls.

use super::{Scene, PACKING_ESTIMATE};
use crate::analysis::bed::{kinetic_energy, surface_height};
use crate::config::scene::Amount;
use crate::contact::geometry::SolverSettings;
use crate::contact::{pair_contact, OverlapDefinition};
use crate::engine::{Engine, Snapshot};
use crate::error::{Error, Result};
use crate::shape::{Ellipsoid, Pose};
use glam::{DQuat, DVec3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// Height of one insertion batch: the hopper diameter (a batch then holds several
/// particle layers) but at least six bounding radii.
pub fn insertion_zone_height(shape: &Ellipsoid, hopper_radius: f64) -> f64 {
    (2.0 * hopper_radius).max(6.0 * shape.bounding_radius())
}

/// Uniform random rotation (Shoemake 1992, "Uniform random rotations").
pub fn random_orientation(rng: &mut ChaCha8Rng) -> DQuat {
    let (u1, u2, u3): (f64, f64, f64) = (rng.random(), rng.random(), rng.random());
    let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
    let tau = std::f64::consts::TAU;
    DQuat::from_xyzw(
        a * (tau * u2).sin(),
        a * (tau * u2).cos(),
        b * (tau * u3).sin(),
        b * (tau * u3).cos(),
    )
    .normalize()
}

/// A cylindrical region for particle centres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Zone {
    /// Largest radial distance of a centre from the axis.
    pub radius: f64,
    pub bottom: f64,
    pub top: f64,
}

/// Random sequential addition: up to `count` non-overlapping poses in `zone`, also
/// clear of `existing` poses. Stops after `max_failures` consecutive rejected trials.
pub fn place_randomly(
    shape: &Ellipsoid,
    zone: &Zone,
    existing: &[Pose],
    count: usize,
    rng: &mut ChaCha8Rng,
    max_failures: usize,
) -> Vec<Pose> {
    let reach = shape.bounding_radius();
    let cell = 2.0 * reach;
    let key = |p: DVec3| {
        (
            (p.x / cell).floor() as i64,
            (p.y / cell).floor() as i64,
            (p.z / cell).floor() as i64,
        )
    };
    let mut grid: HashMap<(i64, i64, i64), Vec<Pose>> = HashMap::new();
    for p in existing {
        if p.center.z > zone.bottom - 2.0 * reach && p.center.z < zone.top + 2.0 * reach {
            grid.entry(key(p.center)).or_default().push(*p);
        }
    }
    let mut placed = Vec::new();
    let mut failures = 0;
    while placed.len() < count && failures < max_failures {
        let r = zone.radius * rng.random::<f64>().sqrt();
        let phi = std::f64::consts::TAU * rng.random::<f64>();
        let z = zone.bottom + (zone.top - zone.bottom) * rng.random::<f64>();
        let candidate = Pose::new(
            DVec3::new(r * phi.cos(), r * phi.sin(), z),
            random_orientation(rng),
        );
        let (cx, cy, cz) = key(candidate.center);
        let mut clear = true;
        'search: for dz in -1..=1 {
            for dy in -1..=1 {
                for dx in -1..=1 {
                    for other in grid.get(&(cx + dx, cy + dy, cz + dz)).into_iter().flatten() {
                        let (g, _) = pair_contact(
                            shape,
                            &candidate,
                            shape,
                            other,
                            None,
                            OverlapDefinition::Projected,
                            &SolverSettings::REFERENCE,
                        );
                        if g.in_contact {
                            clear = false;
                            break 'search;
                        }
                    }
                }
            }
        }
        if clear {
            grid.entry(key(candidate.center))
                .or_default()
                .push(candidate);
            placed.push(candidate);
            failures = 0;
        } else {
            failures += 1;
        }
    }
    placed
}

/// Where the fill stands (serialised into checkpoints).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FillProgress {
    /// Particles placed so far (ids `0..inserted` are in play).
    pub inserted: usize,
    /// All particles are in; waiting for the bed to come to rest.
    pub settling: bool,
    pub done: bool,
    pub batches: u32,
    /// Kinetic energy per particle at the last check (J).
    pub kinetic_energy_per_particle: f64,
}

/// Kinetic energy per particle below which the bed counts as settled: the config's,
/// or `1e-4 m g d_v` (the energy to lift a particle by 1e-4 of its size).
pub fn settle_threshold(scene: &Scene) -> f64 {
    scene.config.settle_kinetic_energy.unwrap_or(
        1e-4 * scene.particle_mass * scene.config.gravity * scene.shape.equivalent_diameter(),
    )
}

/// Simulated time per fill chunk between host checks (s).
pub fn fill_chunk_time(scene: &Scene) -> f64 {
    0.01f64.max(scene.dt)
}

fn poses(snapshot: &Snapshot) -> Vec<Pose> {
    (0..snapshot.position.len())
        .filter(|&i| snapshot.active[i])
        .map(|i| Pose::new(snapshot.position[i], snapshot.orientation[i]))
        .collect()
}

fn active_count(snapshot: &Snapshot) -> usize {
    snapshot.active.iter().filter(|&&a| a).count()
}

/// Parks every particle before the first step (none is in play until placed).
pub fn park_all(engine: &mut dyn Engine) -> Result<()> {
    for id in 0..engine.particle_count() {
        engine.remove(id as u32)?;
    }
    Ok(())
}

/// One fill action: insert a batch if there is room (and, for a target height, the
/// last batch has landed), then advance one chunk. Returns whether the fill is done.
pub fn fill_step(
    engine: &mut dyn Engine,
    scene: &Scene,
    rng: &mut ChaCha8Rng,
    progress: &mut FillProgress,
) -> Result<bool> {
    if progress.done {
        return Ok(true);
    }
    let threshold = settle_threshold(scene);
    let snapshot = engine.snapshot()?;
    let n_active = active_count(&snapshot);
    let ke = if n_active > 0 {
        kinetic_energy(&snapshot, &scene.shape, scene.particle_mass) / n_active as f64
    } else {
        0.0
    };
    progress.kinetic_energy_per_particle = ke;
    if progress.settling && n_active > 0 && ke < threshold {
        progress.done = true;
        return Ok(true);
    }
    if engine.time() > scene.config.fill_max_time {
        return Err(Error::config(
            "fill.max_time",
            format!("{} s", scene.config.fill_max_time),
            format!(
                "long enough to fill and settle: after {:.3} s, {} of {} particles were in and the kinetic \
                 energy per particle was {ke:.3e} J against the threshold {threshold:.3e} J \
                 (raise fill.max_time, or fill.settle_kinetic_energy)",
                engine.time(),
                progress.inserted,
                scene.capacity
            ),
        ));
    }
    if !progress.settling {
        let reach = scene.shape.bounding_radius();
        let top_of_bed = (0..snapshot.position.len())
            .filter(|&i| snapshot.active[i])
            .map(|i| snapshot.position[i].z + reach)
            .fold(0.0, f64::max);
        let zone_height = insertion_zone_height(&scene.shape, scene.hopper_radius);
        let bottom = top_of_bed + 0.1 * scene.shape.equivalent_diameter() + reach;
        let top = (bottom + zone_height).min(scene.wall_height);
        // A target height is judged on a bed at rest: while the last batch still
        // bounces its surface stands higher than it will settle.
        let landed = n_active == 0 || ke < threshold;
        let (wanted, may_insert) = match scene.config.amount {
            Amount::Count(n) => (n - progress.inserted, top - bottom >= 0.5 * zone_height),
            Amount::FillHeight(h) => {
                let surface = surface_height(
                    &snapshot,
                    &scene.shape,
                    scene.hopper_radius,
                    PACKING_ESTIMATE,
                );
                let area = std::f64::consts::PI * scene.hopper_radius.powi(2);
                let missing = ((h - surface).max(0.0) * area * PACKING_ESTIMATE
                    / scene.shape.volume())
                .ceil() as usize;
                let wanted = missing.min(scene.capacity - progress.inserted);
                (
                    if landed { wanted } else { usize::MAX },
                    landed && top - bottom >= 0.5 * zone_height,
                )
            }
        };
        if wanted == 0 {
            progress.settling = true;
        } else if may_insert {
            let zone = Zone {
                radius: scene.hopper_radius - reach - 1e-9 * scene.hopper_radius,
                bottom,
                top,
            };
            let placed = place_randomly(&scene.shape, &zone, &[], wanted, rng, 2000);
            for pose in &placed {
                engine.place(progress.inserted as u32, pose.center, pose.orientation)?;
                progress.inserted += 1;
            }
            progress.batches += 1;
            if progress.inserted == scene.capacity {
                progress.settling = true;
            }
        }
    }
    let chunk = (fill_chunk_time(scene) / scene.dt).round().max(1.0) as u64;
    crate::engine::advance_for_observers(engine, chunk)?;
    Ok(false)
}

/// Random free spots above the bed for recycled particles (steady mode): the zone
/// from `base` (the settled surface) up by one insertion height, clear of every
/// active particle. The zone grows upwards if it is full, up to the wall's top: a spot
/// above it would be outside the simulation box, where the engine parks particles as
/// escaped. Fewer spots than `count` means the hopper is too full.
pub fn recycle_spots(
    scene: &Scene,
    snapshot: &Snapshot,
    base: f64,
    count: usize,
    rng: &mut ChaCha8Rng,
) -> Vec<Pose> {
    let reach = scene.shape.bounding_radius();
    let existing = poses(snapshot);
    let mut spots = Vec::new();
    let mut bottom = base + reach;
    let height = 4.0 * scene.shape.equivalent_diameter().max(reach);
    for _ in 0..20 {
        let top = (bottom + height).min(scene.wall_height);
        if top - bottom < 2.0 * reach {
            break;
        }
        let zone = Zone {
            radius: scene.hopper_radius - reach - 1e-9 * scene.hopper_radius,
            bottom,
            top,
        };
        let mut all = existing.clone();
        all.extend(spots.iter().copied());
        spots.extend(place_randomly(
            &scene.shape,
            &zone,
            &all,
            count - spots.len(),
            rng,
            500,
        ));
        if spots.len() == count {
            break;
        }
        bottom += height;
    }
    spots
}
