//! The f64 CPU reference engine: the yardstick the GPU engine is checked against, and
//! the engine of every machine without a GPU (docs/ENGINES.md, "CPU engine").
//!
//! One step (velocity Verlet with the rotational splitting of [`integrate`]):
//! 1. half kick of velocity and angular momentum (body frame; world frame for a sphere)
//!    with last step's forces, drift
//!    of positions, free rotation of orientations;
//! 2. particles whose centre fell below the sink plane are parked and reported;
//! 3. the neighbour lists are rebuilt if some particle moved more than half the skin
//!    ([`neighbours`]);
//! 4. contacts at the new positions, with velocities predicted to the end of the step
//!    (`v + dt/2 a_old`), so damping and the tangential spring see second-order
//!    velocities ([`contacts`]);
//! 5. second half kick with the new forces.
//!
//! Within one `advance`, step 5 and the next step's step 1 share one parallel pass
//! ([`drift`]): the same arithmetic per body in the same order.
//!
//! Every stage runs on the current rayon pool. Each candidate writes only its own
//! record and each particle sums its contacts in a fixed order (partners by ascending
//! id, then walls), so a run is bitwise the same for any thread count and any memory
//! order, and action equals reaction bitwise.

pub mod bodies;
pub mod broadphase;
pub mod contacts;
mod drift;
pub mod footprint;
pub mod gather;
pub mod instability;
pub mod integrate;
pub mod neighbours;
mod prefetch;
mod state;

pub use instability::{overlap_error, OverlapExcess, MAX_OVERLAP_FRACTION};

use crate::contact::geometry::SolverSettings;
use crate::contact::law::PairParams;
use crate::contact::{BodyMatrices, OverlapDefinition};
use crate::engine::{
    Discharge, Engine, EngineSetup, EngineState, PairLoad, SolverStats, Wall, WallLoad, WallSpec,
};
use crate::error::{Error, Result};
use crate::shape::Ellipsoid;
use bodies::{distinct_kinds, Body, Kick, Kind, Motion, Particles};
use broadphase::GridSpec;
use contacts::{ChunkReport, ContactContext};
use drift::{finish_step, store_motions, Drift, DriftReport};
use glam::{DQuat, DVec3};
use integrate::momentum_of;
use neighbours::{NeighbourLists, Previous};
use rayon::prelude::*;

/// Wall-clock time spent per stage since the engine started (for `ellipdem bench`).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct StageTimes {
    /// Kicks, drift, rotation, predicted velocities (s).
    pub integrate: f64,
    /// Neighbour-list builds and the skin check (s).
    pub broad_phase: f64,
    /// Pair geometry and contact law (s).
    pub pairs: f64,
    /// Wall geometry and contact law (s).
    pub walls: f64,
    /// Summing each particle's contacts in canonical order and the second kick, with,
    /// within an `advance`, the next step's first kick and drift fused into the same
    /// pass (s; docs/ENGINES.md, "One pass between contact stages").
    pub gather: f64,
}

/// Default neighbour skin as a fraction of the smallest volume-equivalent diameter:
/// LIGGGHTS' usual bin skin. `ellipdem bench` reports the trade-off it makes (list
/// builds per 100 steps against candidates per particle).
pub const DEFAULT_SKIN_FRACTION: f64 = 0.2;

/// Slots per rayon task in per-particle loops.
const PARTICLE_GRAIN: usize = 128;

/// Settings of the CPU engine that change how it computes, never what.
#[derive(Clone, Debug, PartialEq)]
pub struct CpuOptions {
    /// Neighbour skin (m); `None`: [`DEFAULT_SKIN_FRACTION`] of the smallest
    /// volume-equivalent diameter.
    pub skin: Option<f64>,
    /// Reorder particles in memory by grid cell at every list build.
    pub reorder: bool,
    /// Initial memory order (slot -> id), for tests that the order changes nothing.
    pub initial_order: Option<Vec<u32>>,
    /// At every step, check that the skinned lists hold every contact candidate a fresh
    /// search finds (slow: for tests).
    pub check_lists: bool,
}

impl Default for CpuOptions {
    fn default() -> Self {
        Self {
            skin: None,
            reorder: true,
            initial_order: None,
            check_lists: false,
        }
    }
}

/// The skin a run uses: `skin` when given, else the setup's default; either must be a
/// finite length of at least 0 (both engines, `contact.skin`).
pub fn resolve_skin(setup: &EngineSetup, skin: Option<f64>) -> Result<f64> {
    let skin = skin.unwrap_or_else(|| default_skin(setup));
    if !(skin >= 0.0 && skin.is_finite()) {
        return Err(Error::Config {
            field: "contact.skin".into(),
            value: format!("{skin}"),
            allowed: "a finite length >= 0 (m)".into(),
        });
    }
    Ok(skin)
}

/// The default skin of a setup (see [`CpuOptions::skin`]).
pub fn default_skin(setup: &EngineSetup) -> f64 {
    let smallest = setup
        .particles
        .iter()
        .map(|p| p.shape.equivalent_diameter())
        .fold(f64::INFINITY, f64::min);
    if smallest.is_finite() {
        default_skin_for(smallest)
    } else {
        0.0
    }
}

/// The default skin for particles whose smallest volume-equivalent diameter is
/// `diameter`.
pub fn default_skin_for(diameter: f64) -> f64 {
    DEFAULT_SKIN_FRACTION * diameter
}

pub struct CpuEngine {
    particles: Particles,
    lists: NeighbourLists,
    motions: Vec<Motion>,
    /// Centre and bounding radius of each slot, compact for the candidates' first test.
    bounds: Vec<[f64; 4]>,
    /// Rotation and shape matrix of each slot, built once per step for the pairs'
    /// deepest-point solves; empty when every particle is a sphere.
    matrices: Vec<BodyMatrices>,
    pair_reports: Vec<ChunkReport>,
    wall_reports: Vec<ChunkReport>,
    walls: Vec<WallSpec>,
    particle_params: PairParams,
    kick: Kick,
    overlap: OverlapDefinition,
    solver: SolverSettings,
    sink_height: Option<f64>,
    grid: GridSpec,
    skin: f64,
    reorder: bool,
    check_lists: bool,
    /// Some particle is not a sphere: pairs keep deepest-point warm starts.
    keep_warm: bool,
    /// Some pair type has rolling friction: contacts compute the world inverse inertia.
    rolling: bool,
    step: u64,
    stats: SolverStats,
    discharged: Vec<Discharge>,
    /// Particles whose centre left the grid's box, parked like discharged ones.
    escaped: Vec<Discharge>,
    needs_build: bool,
    builds: u64,
    record_loads: bool,
    stage_times: StageTimes,
    /// Whether the bodies' force/torque hold the forces of the current positions. The
    /// first step computes them, so particles removed before it never interact.
    forces_ready: bool,
}

impl CpuEngine {
    pub fn new(setup: &EngineSetup) -> Result<Self> {
        Self::with_options(setup, CpuOptions::default())
    }

    pub fn with_options(setup: &EngineSetup, options: CpuOptions) -> Result<Self> {
        let n = setup.particles.len();
        let skin = resolve_skin(setup, options.skin)?;
        let (mass, inertia) = setup.mass_properties();
        let kinds = setup.particles.iter().zip(mass.iter().zip(&inertia));
        let kinds = distinct_kinds(kinds.map(|(p, (&m, &i))| Kind::new(p.shape, m, i)));
        let bounding_radius: Vec<f64> = (0..n)
            .map(|k| kinds.get(k).shape.bounding_radius())
            .collect();
        let largest = bounding_radius.iter().cloned().fold(0.0, f64::max);
        let grid = GridSpec::covering(
            setup.domain_min,
            setup.domain_max,
            (2.0 * largest + skin).max(f64::MIN_POSITIVE),
            (4 * n as u64).max(64),
        );
        let body: Vec<Body> = setup
            .particles
            .iter()
            .zip(&inertia)
            .map(|(p, i)| {
                let q = p.orientation.normalize();
                Body {
                    position: p.position,
                    velocity: p.velocity,
                    orientation: q,
                    momentum: momentum_of(q, p.angular_velocity, *i),
                    force: DVec3::ZERO,
                    torque: DVec3::ZERO,
                }
            })
            .collect();
        let all_spheres = kinds.table.iter().all(|k| k.shape.is_sphere());
        let mut particles = Particles {
            id: (0..n as u32).collect(),
            slot: (0..n as u32).collect(),
            built_at: body.iter().map(|b| b.position).collect(),
            built_orientation: if all_spheres {
                Vec::new()
            } else {
                body.iter().map(|b| b.orientation).collect()
            },
            kinds,
            bounding_radius,
            body,
            active: vec![true; n],
            fresh: vec![false; n],
        };
        if let Some(order) = &options.initial_order {
            let mut seen = vec![false; n];
            if order.len() != n || !order.iter().all(|&k| (k as usize) < n && !seen[k as usize]) {
                return Err(Error::Input {
                    context: "CpuOptions::initial_order".into(),
                    message: format!("is not a permutation of the {n} particle ids"),
                });
            }
            for &k in order {
                seen[k as usize] = true;
            }
            particles.permute(order);
        }
        let rolling = setup.particle_params.rolling_friction > 0.0
            || setup.walls.iter().any(|w| w.params.rolling_friction > 0.0);
        Ok(Self {
            keep_warm: !all_spheres,
            particles,
            lists: NeighbourLists::default(),
            motions: Vec::new(),
            bounds: Vec::new(),
            matrices: Vec::new(),
            pair_reports: Vec::new(),
            wall_reports: Vec::new(),
            walls: setup.walls.clone(),
            particle_params: setup.particle_params,
            kick: Kick {
                dt: setup.dt,
                gravity: setup.gravity,
            },
            overlap: setup.overlap,
            solver: setup.solver,
            sink_height: setup.sink_height,
            grid,
            skin,
            reorder: options.reorder,
            check_lists: options.check_lists,
            rolling,
            step: 0,
            stats: SolverStats::default(),
            discharged: Vec::new(),
            escaped: Vec::new(),
            needs_build: true,
            builds: 0,
            record_loads: true,
            stage_times: StageTimes::default(),
            forces_ready: false,
        })
    }

    /// Forces at the current positions for the first half kick (no tangential
    /// displacement accrues). The first step calls it; public so that cross-checks can
    /// compare the forces of the initial state without taking a step.
    pub fn prime_forces(&mut self) -> Result<()> {
        if !self.forces_ready {
            if self.needs_build {
                self.rebuild();
            }
            self.update_motions(false);
            self.evaluate_contacts(0.0)?;
            self.apply_forces(false)?;
            self.forces_ready = true;
        }
        Ok(())
    }

    /// Skin of the neighbour lists (m).
    pub fn skin(&self) -> f64 {
        self.skin
    }

    /// The broad phase's grid; a particle whose centre leaves its box is parked as escaped.
    pub fn grid(&self) -> &GridSpec {
        &self.grid
    }

    /// Neighbour-list builds since the engine started.
    pub fn list_builds(&self) -> u64 {
        self.builds
    }

    /// Particles in play.
    pub fn active_count(&self) -> usize {
        self.particles.active.iter().filter(|&&a| a).count()
    }

    /// Candidate pairs in the current lists.
    pub fn candidate_pairs(&self) -> usize {
        self.lists.partner.len()
    }

    /// Particle–wall candidates in the current lists.
    pub fn wall_candidates(&self) -> usize {
        self.lists.walls.len()
    }

    /// Host bytes the engine holds per particle: particle arrays, lists, histories and
    /// per-step buffers, by capacity.
    pub fn memory_per_particle(&self) -> f64 {
        use std::mem::size_of;
        let p = &self.particles;
        let l = &self.lists;
        let bytes = p.id.capacity() * 8
            + p.kinds.of_slot.capacity() * 4
            + p.kinds.table.capacity() * size_of::<Kind>()
            + p.bounding_radius.capacity() * 8
            + p.body.capacity() * size_of::<Body>()
            + p.active.capacity() * 2
            + p.built_at.capacity() * 24
            + p.built_orientation.capacity() * 32
            + self.motions.capacity() * size_of::<Motion>()
            + self.bounds.capacity() * size_of::<[f64; 4]>()
            + self.matrices.capacity() * size_of::<BodyMatrices>()
            + l.partner.capacity() * 4
            + l.pair_start.capacity() * 4
            + l.pairs.capacity() * size_of::<neighbours::PairState>()
            + l.touching.capacity()
            + l.partner_loads.capacity() * size_of::<neighbours::PartnerLoad>()
            + l.warm.capacity() * size_of::<neighbours::StoredWarm>()
            + l.incidence_start.capacity() * 4
            + l.incidence.capacity() * 4
            + l.wall_start.capacity() * 4
            + l.walls
                .iter()
                .map(|r| {
                    size_of::<neighbours::WallRecord>()
                        + r.entries.capacity() * size_of::<neighbours::WallEntry>()
                })
                .sum::<usize>();
        bytes as f64 / p.len().max(1) as f64
    }

    pub fn stage_times(&self) -> StageTimes {
        self.stage_times
    }

    /// The state by particle id (built on each call).
    pub fn state(&self) -> EngineState {
        self.engine_state()
    }

    pub fn mass(&self, i: usize) -> f64 {
        self.particles.kind(self.slot(i)).mass
    }

    pub fn inertia(&self, i: usize) -> DVec3 {
        self.particles.kind(self.slot(i)).inertia
    }

    pub fn shape(&self, i: usize) -> &Ellipsoid {
        self.particles.shape(self.slot(i))
    }

    /// Contact force (excluding gravity) on particle `i` at the last step.
    pub fn contact_force_on(&self, i: usize) -> DVec3 {
        self.particles.body[self.slot(i)].force
    }

    pub fn contact_torque_on(&self, i: usize) -> DVec3 {
        self.particles.body[self.slot(i)].torque
    }

    /// World angular velocity of particle `i`.
    pub fn angular_velocity(&self, i: usize) -> DVec3 {
        self.particles.angular_velocity(self.slot(i))
    }

    /// Overrides a particle's motion (for tests that set up impacts).
    pub fn set_motion(&mut self, i: usize, velocity: DVec3, angular_velocity: DVec3) {
        let k = self.slot(i);
        let inertia = self.particles.kind(k).inertia;
        let b = &mut self.particles.body[k];
        b.velocity = velocity;
        b.momentum = momentum_of(b.orientation, angular_velocity, inertia);
    }

    fn slot(&self, id: usize) -> usize {
        self.particles.slot[id] as usize
    }

    /// Kinetic energy (translational + rotational) of the active particles (J), summed
    /// in id order.
    pub fn kinetic_energy(&self) -> f64 {
        let p = &self.particles;
        p.slot
            .iter()
            .map(|&k| k as usize)
            .filter(|&k| p.active[k])
            .map(|k| {
                let (b, kind) = (&p.body[k], p.kind(k));
                let omega_body = b.momentum / kind.inertia;
                0.5 * kind.mass * b.velocity.length_squared() + 0.5 * b.momentum.dot(omega_body)
            })
            .sum()
    }

    /// The motions the contact law reads: with `predicted`, velocities predicted to the
    /// end of the step (a step); without, the current ones (priming the first forces).
    fn update_motions(&mut self, predicted: bool) {
        let kick = self.kick;
        let Particles {
            body,
            kinds,
            bounding_radius,
            ..
        } = &mut self.particles;
        let motion = |k: usize, b: &mut Body| {
            let of = kinds.get(k);
            let (m, i) = (of.inverse_mass, of.inverse_inertia);
            let full = if predicted {
                kick.predicted_motion(b, m, i, false)
            } else {
                bodies::body_motion(b, b.velocity, b.momentum, m, i, false)
            };
            (full, DriftReport::default())
        };
        let arrays = (&mut self.motions, &mut self.bounds);
        let shapes = self.keep_warm.then_some((&mut self.matrices, &*kinds));
        store_motions(body, arrays, shapes, bounding_radius, motion);
    }

    /// The first half kick, drift and free rotation of every active slot, and in the
    /// same pass the motions the contact stage reads at the new positions (what
    /// [`Self::update_motions`] with `predicted` computes, the same arithmetic on the same
    /// state): one sweep over the bodies instead of two. With `finish_previous`, each
    /// slot first gets the previous step's gather and second half kick
    /// ([`Self::apply_forces`]), so that consecutive steps touch each body once between
    /// their contact stages instead of twice. Reports the largest squared displacement
    /// since the last list build (for ellipsoids, with what the rotation can do to a
    /// support extent), whether some centre went below the sink, and the lowest id the
    /// second half kick left non-finite. A list build that follows reorders the slots,
    /// so it stores the motions again.
    fn drift_pass(&mut self, finish_previous: bool) -> DriftReport {
        let (kick, exits) = (self.kick, self.exits());
        let lists = &self.lists;
        let p = &mut self.particles;
        let drift = Drift {
            kick,
            exits,
            kinds: &p.kinds,
            active: &p.active,
            built_at: &p.built_at,
            built_orientation: &p.built_orientation,
        };
        let id = &p.id;
        let motion = |k: usize, b: &mut Body| {
            let failed = if finish_previous {
                let finite =
                    finish_step(lists, Some(kick), k, b, drift.active[k], drift.kinds.get(k));
                (!finite).then_some(id[k])
            } else {
                None
            };
            let (full, mut report) = drift.advance(k, b);
            report.failed = failed;
            (full, report)
        };
        let arrays = (&mut self.motions, &mut self.bounds);
        let shapes = self.keep_warm.then_some((&mut self.matrices, &p.kinds));
        store_motions(&mut p.body, arrays, shapes, &p.bounding_radius, motion)
    }

    /// Rebuilds the neighbour lists at the current positions, reordering memory by cell
    /// first and carrying every history across by id.
    fn rebuild(&mut self) {
        let old_id = self.particles.id.clone();
        let old_slot = self.particles.slot.clone();
        if self.reorder {
            let order = neighbours::cell_order(&self.particles, &self.grid);
            self.particles.permute(&order);
        }
        let old = std::mem::take(&mut self.lists);
        self.lists = neighbours::build(
            &self.particles,
            &self.grid,
            self.skin,
            &self.walls,
            self.keep_warm,
            Some(Previous {
                lists: &old,
                id: &old_id,
                slot: &old_slot,
            }),
        );
        let p = &mut self.particles;
        for (at, b) in p.built_at.iter_mut().zip(&p.body) {
            *at = b.position;
        }
        for (at, b) in p.built_orientation.iter_mut().zip(&p.body) {
            *at = b.orientation;
        }
        p.fresh.iter_mut().for_each(|f| *f = false);
        self.needs_build = false;
        self.builds += 1;
    }

    /// Contact forces at the current positions from `self.motions` into the lists;
    /// `history_dt` is the time over which tangential displacement accrues.
    fn evaluate_contacts(&mut self, history_dt: f64) -> Result<()> {
        let clock = std::time::Instant::now();
        // The pair stage writes each slot's own-pair sum into its body and reads no
        // body (its positions and velocities come from `bounds` and `motions`), so the
        // bodies are lent to it apart from the rest of the particles: each stage gets
        // its own context, and the pairs' sees the particles without their bodies.
        macro_rules! context {
            ($particles:expr) => {
                ContactContext {
                    particles: $particles,
                    motions: &self.motions,
                    rolling: self.rolling,
                    bounds: &self.bounds,
                    matrices: &self.matrices,
                    params: &self.particle_params,
                    walls: &self.walls,
                    overlap: self.overlap,
                    solver: &self.solver,
                    history_dt,
                    dt: self.kick.dt,
                    max_overlap_fraction: MAX_OVERLAP_FRACTION,
                    record_loads: self.record_loads,
                    spheres_only: !self.keep_warm,
                }
            };
        }
        let mut bodies = std::mem::take(&mut self.particles.body);
        let ctx = context!(&self.particles);
        contacts::evaluate_pairs(&ctx, &mut self.lists, &mut bodies, &mut self.pair_reports);
        self.particles.body = bodies;
        let t_pairs = clock.elapsed().as_secs_f64();
        let ctx = context!(&self.particles);
        contacts::evaluate_walls(&ctx, &mut self.lists, &mut self.wall_reports);
        self.stage_times.pairs += t_pairs;
        self.stage_times.walls += clock.elapsed().as_secs_f64() - t_pairs;
        let mut stats = self.stats;
        stats.pair_contacts = 0;
        stats.wall_contacts = 0;
        for r in self.pair_reports.iter().chain(&self.wall_reports) {
            stats.solves += r.stats.solves;
            stats.total_iterations += r.stats.total_iterations;
            stats.max_iterations = stats.max_iterations.max(r.stats.max_iterations);
            stats.not_converged += r.stats.not_converged;
            stats.cold_starts += r.stats.cold_starts;
            stats.pair_contacts += r.stats.pair_contacts;
            stats.wall_contacts += r.stats.wall_contacts;
        }
        self.check_overlaps()?;
        self.stats = stats;
        Ok(())
    }

    /// Stops the run when an overlap left the contact model's range ([`overlap_error`]):
    /// the pair with the lowest ids first, then the wall contact of the lowest id.
    fn check_overlaps(&self) -> Result<()> {
        let p = &self.particles;
        let lists = &self.lists;
        let pair = self
            .pair_reports
            .iter()
            .filter_map(|r| r.excess)
            .map(|(c, g)| (lists.owner_of(c), Some(lists.partner[c] as usize), g))
            .min_by_key(|(a, b, _)| (p.id[*a], b.map(|b| p.id[b])));
        // For a wall contact the "partner" slot is the wall index.
        let wall = || {
            self.wall_reports
                .iter()
                .filter_map(|r| r.excess)
                .map(|(c, g)| {
                    let r = &self.lists.walls[c];
                    (r.slot as usize, Some(r.wall as usize), g)
                })
                .min_by_key(|(a, w, _)| (p.id[*a], *w))
        };
        let (a, partner, geometry, is_pair) = match pair {
            Some((a, b, g)) => (a, b, g, true),
            None => match wall() {
                Some((a, w, g)) => (a, w, g, false),
                None => return Ok(()),
            },
        };
        let other = partner.unwrap_or(0);
        let (reduced_mass, approach, scale, params) = if is_pair {
            (
                1.0 / (1.0 / p.kind(a).mass + 1.0 / p.kind(other).mass),
                (self.motions[other].velocity - self.motions[a].velocity).dot(geometry.normal),
                p.kind(a).min_semi_axis.min(p.kind(other).min_semi_axis),
                self.particle_params,
            )
        } else {
            (
                p.kind(a).mass,
                -self.motions[a].velocity.dot(geometry.normal),
                p.kind(a).min_semi_axis,
                self.walls[other].params,
            )
        };
        Err(overlap_error(&OverlapExcess {
            particle: p.id[a],
            partner: is_pair.then(|| p.id[other]),
            overlap: geometry.overlap,
            scale,
            reduced_radius: geometry.reduced_radius,
            reduced_mass,
            approach,
            effective_modulus: params.effective_modulus,
            dt: self.kick.dt,
            // Forces not yet primed: the overlap was there in the initial state.
            initial: !self.forces_ready,
            step: self.step,
        }))
    }

    /// Sums each particle's contacts into its force and torque (and, with `kick`, gives
    /// it the second half kick), checking that the state stayed finite.
    fn apply_forces(&mut self, kick: bool) -> Result<()> {
        let clock = std::time::Instant::now();
        let lists = &self.lists;
        let Particles {
            body,
            kinds,
            active,
            id,
            ..
        } = &mut self.particles;
        let step_kick = kick.then_some(self.kick);
        let failed = body
            .par_iter_mut()
            .enumerate()
            .with_min_len(PARTICLE_GRAIN)
            .filter_map(|(k, b)| {
                let finite = finish_step(lists, step_kick, k, b, active[k], kinds.get(k));
                (!finite).then_some(id[k])
            })
            .min();
        self.stage_times.gather += clock.elapsed().as_secs_f64();
        match failed {
            Some(particle) => Err(self.unstable(particle)),
            None => Ok(()),
        }
    }

    /// The error of a second half kick that left `particle`'s state non-finite.
    fn unstable(&self, particle: u32) -> Error {
        let dt = self.kick.dt;
        Error::Unstable {
            step: self.step + 1,
            particle,
            cause: format!(
                "position or velocity is no longer finite: the time step dt = {dt:.3e} s is \
                 likely too large for the stiffness (use dt \"auto\" or a smaller dt_fraction)"
            ),
        }
    }

    /// One time step.
    pub fn step(&mut self) -> Result<()> {
        self.advance_steps(1)
    }

    /// `steps` time steps. Within them each step's gather and second half kick share
    /// one pass over the bodies with the next step's first half kick and drift
    /// ([`Self::drift_pass`]): the same arithmetic on each body in the same order as
    /// separate passes, so the trajectory is bitwise that of `steps` calls of
    /// [`Self::step`]. Only the last step ends on its own gather, so between calls the
    /// state is always that of a whole step.
    fn advance_steps(&mut self, steps: u64) -> Result<()> {
        if steps == 0 {
            return Ok(());
        }
        self.prime_forces()?;
        let clock = std::time::Instant::now();
        let mut drift = self.drift_pass(false);
        self.stage_times.integrate += clock.elapsed().as_secs_f64();
        for done in 1..=steps {
            self.contact_stage(drift)?;
            if done == steps {
                self.apply_forces(true)?;
            } else {
                let clock = std::time::Instant::now();
                drift = self.drift_pass(true);
                self.stage_times.gather += clock.elapsed().as_secs_f64();
                if let Some(particle) = drift.failed {
                    return Err(self.unstable(particle));
                }
            }
            self.step += 1;
        }
        Ok(())
    }

    /// What a step does between its drift and its gather: parking the particles that
    /// left, the skin test and any list build, the motions and body matrices the
    /// contacts read, and the contacts themselves.
    fn contact_stage(&mut self, drift: DriftReport) -> Result<()> {
        let clock = std::time::Instant::now();
        if drift.leaving {
            // Parked slots are inactive: no contact reads the motions just stored.
            self.park_leaving();
        }
        self.stage_times.integrate += clock.elapsed().as_secs_f64();

        let clock = std::time::Instant::now();
        let half_skin = 0.5 * self.skin;
        let rebuilt = self.needs_build || drift.farthest > half_skin * half_skin;
        if rebuilt {
            self.rebuild();
        }
        if self.check_lists {
            self.verify_lists()?;
        }
        self.stage_times.broad_phase += clock.elapsed().as_secs_f64();

        // The drift stored the motions and body matrices; a build reordered the slots
        // since, so they are stored again.
        if rebuilt {
            let clock = std::time::Instant::now();
            self.update_motions(true);
            self.stage_times.integrate += clock.elapsed().as_secs_f64();
        }

        self.evaluate_contacts(self.kick.dt)
    }

    /// The sink plane and the grid's box, as the drift and the parking test them.
    fn exits(&self) -> Exits {
        Exits {
            sink: self.sink_height,
            grid: self.grid.grid_box(),
        }
    }

    /// Parks the particles whose centre is below the sink plane (discharged) or outside the
    /// grid's box (escaped), reporting each kind in id order.
    fn park_leaving(&mut self) {
        let exits = self.exits();
        let p = &mut self.particles;
        let (first_discharged, first_escaped) = (self.discharged.len(), self.escaped.len());
        for k in 0..p.len() {
            if !p.active[k] {
                continue;
            }
            let list = match exits.of(p.body[k].position) {
                Some(Exit::Discharged) => &mut self.discharged,
                Some(Exit::Escaped) => &mut self.escaped,
                None => continue,
            };
            p.active[k] = false;
            p.body[k].force = DVec3::ZERO;
            p.body[k].torque = DVec3::ZERO;
            list.push(Discharge {
                particle: p.id[k],
                step: self.step + 1,
            });
        }
        self.discharged[first_discharged..].sort_unstable_by_key(|d| d.particle);
        self.escaped[first_escaped..].sort_unstable_by_key(|d| d.particle);
    }

    /// Every pair of active particles whose bounding spheres overlap, and every
    /// particle whose bounding sphere reaches a wall, found by a fresh search, must be
    /// a candidate of the lists.
    fn verify_lists(&self) -> Result<()> {
        let p = &self.particles;
        let positions: Vec<DVec3> = p.body.iter().map(|b| b.position).collect();
        let cells = broadphase::CellList::build(&self.grid, &positions, &p.active);
        let mut missing = None;
        cells.for_each_candidate(&self.grid, &positions, &p.bounding_radius, |a, b| {
            let (lo, hi) = if p.id[a] < p.id[b] { (a, b) } else { (b, a) };
            // A pair of ellipsoids may be left out while it is separated along its
            // centre line (docs/ENGINES.md, "Orientation margin").
            let separated = || {
                self.keep_warm
                    && crate::contact::center_line_gap(
                        p.shape(a),
                        &p.pose(a),
                        p.shape(b),
                        &p.pose(b),
                    )
                    .1 > 0.0
            };
            if missing.is_none()
                && self.lists.find_pair(lo, p.id[hi], &p.id).is_none()
                && !separated()
            {
                missing = Some(format!("pair ({}, {})", p.id[lo], p.id[hi]));
            }
        });
        for k in (0..p.len()).filter(|&k| p.active[k]) {
            for (w, spec) in self.walls.iter().enumerate() {
                let near = neighbours::near_wall(
                    &spec.wall,
                    p.body[k].position,
                    p.bounding_radius[k],
                    0.0,
                );
                let listed = self.lists.walls[self.lists.walls_of(k)]
                    .iter()
                    .any(|r| r.wall == w as u32);
                if near && !listed && missing.is_none() {
                    missing = Some(format!("particle {} at wall {w}", p.id[k]));
                }
            }
        }
        match missing {
            None => Ok(()),
            Some(what) => Err(Error::Input {
                context: "cpu neighbour lists".into(),
                message: format!(
                    "step {}: the skinned lists miss the candidate {what} that a fresh search finds",
                    self.step + 1
                ),
            }),
        }
    }
}

/// How a particle leaves the simulation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Exit {
    /// Its centre fell below the sink plane.
    Discharged,
    /// Its finite centre left the grid's box.
    Escaped,
}

/// The sink plane (if any) and the grid's box: one test for the drift's "someone leaves"
/// flag and for the parking that follows, so that the two always agree.
#[derive(Clone, Copy, Debug)]
struct Exits {
    sink: Option<f64>,
    grid: broadphase::GridBox,
}

impl Exits {
    /// How a particle at `position` leaves; the sink first (the box reaches below it).
    #[inline]
    fn of(&self, position: DVec3) -> Option<Exit> {
        if self.sink.is_some_and(|s| position.z < s) {
            Some(Exit::Discharged)
        } else if self.grid.is_outside(position) {
            Some(Exit::Escaped)
        } else {
            None
        }
    }
}

impl Engine for CpuEngine {
    fn describe(&self) -> String {
        "cpu (f64 reference)".to_string()
    }

    fn advance(&mut self, steps: u64) -> Result<()> {
        self.advance_steps(steps)
    }

    fn step_count(&self) -> u64 {
        self.step
    }

    fn dt(&self) -> f64 {
        self.kick.dt
    }

    fn particle_count(&self) -> usize {
        self.particles.len()
    }

    fn snapshot(&mut self) -> Result<crate::engine::Snapshot> {
        let p = &self.particles;
        let by_id = |f: &dyn Fn(usize) -> DVec3| -> Vec<DVec3> {
            p.slot.iter().map(|&k| f(k as usize)).collect()
        };
        Ok(crate::engine::Snapshot {
            step: self.step,
            time: self.step as f64 * self.kick.dt,
            position: by_id(&|k| p.body[k].position),
            velocity: by_id(&|k| p.body[k].velocity),
            orientation: p
                .slot
                .iter()
                .map(|&k| p.body[k as usize].orientation)
                .collect(),
            angular_velocity: by_id(&|k| p.angular_velocity(k)),
            active: p.slot.iter().map(|&k| p.active[k as usize]).collect(),
        })
    }

    fn take_discharged(&mut self) -> Result<Vec<Discharge>> {
        Ok(std::mem::take(&mut self.discharged))
    }

    fn take_escaped(&mut self) -> Result<Vec<Discharge>> {
        Ok(std::mem::take(&mut self.escaped))
    }

    fn place(&mut self, id: u32, position: DVec3, orientation: DQuat) -> Result<()> {
        let k = self.slot(id as usize);
        let p = &mut self.particles;
        p.body[k] = Body {
            position,
            velocity: DVec3::ZERO,
            orientation: orientation.normalize(),
            momentum: DVec3::ZERO,
            force: DVec3::ZERO,
            torque: DVec3::ZERO,
        };
        p.active[k] = true;
        // Fresh contact history: the next list build carries none for it.
        p.fresh[k] = true;
        self.needs_build = true;
        Ok(())
    }

    fn remove(&mut self, id: u32) -> Result<()> {
        let k = self.slot(id as usize);
        let b = &mut self.particles.body[k];
        self.particles.active[k] = false;
        b.force = DVec3::ZERO;
        b.torque = DVec3::ZERO;
        Ok(())
    }

    fn set_wall(&mut self, index: usize, wall: Wall) -> Result<()> {
        self.walls[index].wall = wall;
        self.needs_build = true;
        Ok(())
    }

    fn solver_stats(&self) -> SolverStats {
        self.stats
    }

    fn wall_loads(&mut self) -> Result<Vec<WallLoad>> {
        let mut loads: Vec<WallLoad> = self
            .wall_reports
            .iter()
            .flat_map(|r| r.wall_loads.iter().copied())
            .collect();
        loads.sort_by_key(|l| (l.particle, l.wall));
        Ok(loads)
    }

    fn pair_loads(&mut self) -> Result<Vec<PairLoad>> {
        let mut loads: Vec<PairLoad> = self
            .pair_reports
            .iter()
            .flat_map(|r| r.pair_loads.iter().copied())
            .collect();
        loads.sort_by_key(|l| (l.i, l.j));
        Ok(loads)
    }

    fn save_state(&mut self) -> Result<EngineState> {
        Ok(self.engine_state())
    }

    fn load_state(&mut self, state: EngineState) -> Result<()> {
        self.restore(state)
    }

    fn set_record_loads(&mut self, on: bool) -> bool {
        self.record_loads = on;
        true
    }
}
