//! The f64 CPU reference engine: readable and obviously right, the yardstick the
//! GPU engine is checked against.
//!
//! One step (velocity Verlet with the rotational splitting of [`integrate`]):
//! 1. half kick of velocity and body angular momentum with last step's forces, drift
//!    of positions, free rotation of orientations;
//! 2. particles whose centre fell below the sink plane are parked and reported;
//! 3. contacts at the new positions, with velocities predicted to the end of the step
//!    (`v + dt/2 a_old`), so damping and the tangential spring see second-order
//!    velocities;
//! 4. second half kick with the new forces.
//!
//! Pairs are visited in the broad phase's canonical order and each pair's force is
//! added to `i` and subtracted from `j`, so action equals reaction bitwise and a run
//! is bitwise repeatable.

pub mod broadphase;
pub mod integrate;

use crate::contact::geometry::{SolverSettings, WarmPoint};
use crate::contact::law::{contact_force, BodyMotion, PairParams};
use crate::contact::material::{hertz_contact_time, hertz_max_overlap};
use crate::contact::walls::{cylinder_contact, plane_contact, plate_contacts};
use crate::contact::{pair_contact, ContactGeometry, OverlapDefinition};
use crate::engine::{
    Discharge, Engine, EngineSetup, EngineState, PairHistory, PairLoad, SolverStats, Wall,
    WallHistory, WallLoad,
};
use crate::error::{Error, Result};
use crate::shape::{Ellipsoid, Pose};
use broadphase::{CellList, GridSpec};
use glam::{DMat3, DQuat, DVec3};
use integrate::{angular_velocity, free_rotation};

/// Result of one candidate pair, before it is applied.
struct PairOutcome {
    geometry: ContactGeometry,
    warm: Option<crate::contact::PairWarmStart>,
    law: Option<(crate::contact::law::ContactForce, DVec3)>,
}

/// Result of one particle–wall contact, before it is applied.
struct WallOutcome {
    wall: usize,
    /// Solved by the Newton deepest-point solver (counts in the statistics).
    newton: bool,
    geometry: ContactGeometry,
    warm: Option<WarmPoint>,
    law: Option<(crate::contact::law::ContactForce, DVec3)>,
}

/// Wall-clock time spent per stage since the engine started (for `ellipdem bench`).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct StageTimes {
    /// Kicks, drift, rotation, predicted velocities (s).
    pub integrate: f64,
    /// Cell sort and candidate pairs (s).
    pub broad_phase: f64,
    /// Pair geometry and contact law (s).
    pub pairs: f64,
    /// Wall geometry and contact law (s).
    pub walls: f64,
    /// Accumulating forces and histories in canonical order (s).
    pub gather: f64,
}

/// Work below which threads cost more than they save.
const PARALLEL_MIN_ITEMS: usize = 256;

/// `items.map(f)` on all cores, results in input order. Each result depends only on
/// its item, so the output is identical to the serial map.
fn parallel_map<T: Sync, R: Send>(items: &[T], f: impl Fn(&T) -> R + Sync + Send) -> Vec<R> {
    use rayon::prelude::*;
    if items.len() < PARALLEL_MIN_ITEMS {
        return items.iter().map(f).collect();
    }
    items.par_iter().with_min_len(64).map(f).collect()
}

/// The CPU engine's state is the engine-agnostic checkpoint state itself.
pub type CpuState = EngineState;

pub struct CpuEngine {
    shapes: Vec<Ellipsoid>,
    bounding_radius: Vec<f64>,
    min_semi_axis: Vec<f64>,
    mass: Vec<f64>,
    inertia: Vec<DVec3>,
    particle_params: PairParams,
    gravity: DVec3,
    dt: f64,
    overlap: OverlapDefinition,
    solver: SolverSettings,
    sink_height: Option<f64>,
    grid: GridSpec,
    state: CpuState,
    discharged: Vec<Discharge>,
    wall_loads: Vec<WallLoad>,
    pair_loads: Vec<PairLoad>,
    stage_times: StageTimes,
    /// Whether `state.force`/`torque` hold the forces of the current positions. The
    /// first step computes them, so particles removed before it never interact.
    forces_ready: bool,
}

/// Overlaps beyond this fraction of the smaller minimum semi-axis mean the run has
/// left the regime the contact model (and the deepest-point solver's uniqueness
/// argument) holds in.
pub const MAX_OVERLAP_FRACTION: f64 = 0.5;

/// A contact whose overlap left the model's range, as an engine saw it: what
/// [`overlap_error`] needs to name the cause (both engines report through it).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OverlapExcess {
    /// The lower id of a pair, or the particle touching a wall.
    pub particle: u32,
    /// The other particle, `None` for a wall.
    pub partner: Option<u32>,
    /// Normal overlap (m).
    pub overlap: f64,
    /// The smaller minimum semi-axis of the two bodies (m).
    pub scale: f64,
    /// `R*` of the contact (m).
    pub reduced_radius: f64,
    /// `m_ij` (kg), the particle's mass for a wall.
    pub reduced_mass: f64,
    /// Relative velocity along the normal (m/s), negative while approaching.
    pub approach: f64,
    /// `E*` of the pair type (Pa).
    pub effective_modulus: f64,
    pub dt: f64,
    /// Found at the priming evaluation, before any step.
    pub initial: bool,
    /// Steps completed before the failing one.
    pub step: u64,
}

/// The error for an overlap beyond [`MAX_OVERLAP_FRACTION`] of the smallest semi-axis,
/// saying why: the initial state overlapped, the time step does not resolve the contact
/// (fewer than ten steps per Hertz contact time at the impact speed; with the dt to
/// use), or the material is too soft for the impact (Hertz itself predicts an overlap
/// beyond the range; with the stiffness needed).
pub fn overlap_error(x: &OverlapExcess) -> Error {
    let overlap = x.overlap;
    let scale = x.scale;
    let limit = MAX_OVERLAP_FRACTION * scale;
    // Speed of an elastic impact that would store the current Hertz energy
    // (8/15) E* sqrt(R*) delta^(5/2) on top of the remaining approach speed.
    let stored = 8.0 / 15.0 * x.effective_modulus * x.reduced_radius.sqrt() * overlap.powf(2.5);
    let speed = (x.approach.min(0.0).powi(2) + 2.0 * stored / x.reduced_mass)
        .sqrt()
        .max(1e-12);
    let contact_time =
        hertz_contact_time(x.reduced_mass, x.reduced_radius, x.effective_modulus, speed);
    let hertz_overlap =
        hertz_max_overlap(x.reduced_mass, x.reduced_radius, x.effective_modulus, speed);
    let partner = x
        .partner
        .map_or("a wall".to_string(), |j| format!("particle {j}"));
    let dt = x.dt;
    let cause = if x.initial {
        format!(
            "the initial state overlaps {partner} by {overlap:.3e} m, more than {:.0}% of the smallest \
             semi-axis ({scale:.3e} m), beyond the contact model's range: start from positions with \
             smaller overlaps (a denser insertion than the model allows)",
            MAX_OVERLAP_FRACTION * 100.0
        )
    } else if contact_time < 10.0 * dt {
        format!(
            "overlap {overlap:.3e} m with {partner} exceeds {:.0}% of the smallest semi-axis ({scale:.3e} m): \
             the time step dt = {dt:.3e} s resolves the {speed:.3} m/s contact (Hertz time {contact_time:.3e} s) \
             in only {:.1} steps; use dt <= {:.3e} s (dt \"auto\" or a smaller time.dt_fraction)",
            MAX_OVERLAP_FRACTION * 100.0,
            contact_time / dt,
            contact_time / 20.0
        )
    } else {
        // delta_max scales as E*^(-2/5): the stiffness that keeps it in range.
        let needed = x.effective_modulus * (hertz_overlap / limit).powf(2.5);
        format!(
            "overlap {overlap:.3e} m with {partner} exceeds {:.0}% of the smallest semi-axis ({scale:.3e} m): \
             a {speed:.3} m/s impact at E* = {:.3e} Pa reaches a Hertz overlap of {hertz_overlap:.3e} m, so the \
             material is too soft for this speed (the time step resolves the contact in {:.0} steps); raise \
             youngs_modulus so that E* >= {needed:.3e} Pa, or lower the impact speed",
            MAX_OVERLAP_FRACTION * 100.0,
            x.effective_modulus,
            contact_time / dt
        )
    };
    // The step being computed (1-based), or 0 for the initial state: the same numbering
    // as the non-finite check.
    Error::Unstable {
        step: if x.initial { 0 } else { x.step + 1 },
        particle: x.particle,
        cause,
    }
}

impl CpuEngine {
    pub fn new(setup: &EngineSetup) -> Result<Self> {
        let n = setup.particles.len();
        let shapes: Vec<Ellipsoid> = setup.particles.iter().map(|p| p.shape).collect();
        let (mass, inertia) = setup.mass_properties();
        let bounding_radius: Vec<f64> = shapes.iter().map(|s| s.bounding_radius()).collect();
        let largest = bounding_radius.iter().cloned().fold(0.0, f64::max);
        let grid = GridSpec::covering(
            setup.domain_min,
            setup.domain_max,
            (2.0 * largest).max(f64::MIN_POSITIVE),
            (4 * n as u64).max(64),
        );
        let orientation: Vec<DQuat> = setup
            .particles
            .iter()
            .map(|p| p.orientation.normalize())
            .collect();
        let momentum = setup
            .particles
            .iter()
            .zip(&orientation)
            .zip(&inertia)
            .map(|((p, q), i)| (q.inverse() * p.angular_velocity) * *i)
            .collect();
        Ok(Self {
            min_semi_axis: shapes.iter().map(|s| s.semi_axes.min_element()).collect(),
            shapes,
            bounding_radius,
            mass,
            inertia,
            particle_params: setup.particle_params,
            gravity: setup.gravity,
            dt: setup.dt,
            overlap: setup.overlap,
            solver: setup.solver,
            sink_height: setup.sink_height,
            grid,
            state: CpuState {
                step: 0,
                position: setup.particles.iter().map(|p| p.position).collect(),
                velocity: setup.particles.iter().map(|p| p.velocity).collect(),
                orientation,
                momentum,
                force: vec![DVec3::ZERO; n],
                torque: vec![DVec3::ZERO; n],
                active: vec![true; n],
                pair_history: vec![Vec::new(); n],
                wall_history: vec![Vec::new(); n],
                walls: setup.walls.clone(),
                stats: SolverStats::default(),
            },
            discharged: Vec::new(),
            wall_loads: Vec::new(),
            pair_loads: Vec::new(),
            forces_ready: false,
            stage_times: StageTimes::default(),
        })
    }

    /// Forces at the current positions for the first half kick (no tangential
    /// displacement accrues). The first step calls it; public so that cross-checks can
    /// compare the forces of the initial state without taking a step.
    pub fn prime_forces(&mut self) -> Result<()> {
        if !self.forces_ready {
            let motions = self.current_motions();
            self.evaluate_contacts(&motions, 0.0)?;
            self.forces_ready = true;
        }
        Ok(())
    }

    /// Restores a saved state (checkpoint) into an engine built from the same setup.
    pub fn restore(&mut self, state: CpuState) -> Result<()> {
        if state.position.len() != self.shapes.len() {
            return Err(Error::Input {
                context: "checkpoint".into(),
                message: format!(
                    "holds {} particles, the scene has {}",
                    state.position.len(),
                    self.shapes.len()
                ),
            });
        }
        self.state = state;
        self.forces_ready = true;
        Ok(())
    }

    pub fn stage_times(&self) -> StageTimes {
        self.stage_times
    }

    pub fn state(&self) -> &CpuState {
        &self.state
    }

    pub fn mass(&self, i: usize) -> f64 {
        self.mass[i]
    }

    pub fn inertia(&self, i: usize) -> DVec3 {
        self.inertia[i]
    }

    pub fn shape(&self, i: usize) -> &Ellipsoid {
        &self.shapes[i]
    }

    /// Contact force (excluding gravity) on particle `i` at the last step.
    pub fn contact_force_on(&self, i: usize) -> DVec3 {
        self.state.force[i]
    }

    pub fn contact_torque_on(&self, i: usize) -> DVec3 {
        self.state.torque[i]
    }

    /// World angular velocity of particle `i`.
    pub fn angular_velocity(&self, i: usize) -> DVec3 {
        angular_velocity(
            self.state.orientation[i],
            self.state.momentum[i],
            self.inertia[i],
        )
    }

    /// Overrides a particle's motion (for tests that set up impacts).
    pub fn set_motion(&mut self, i: usize, velocity: DVec3, angular_velocity: DVec3) {
        self.state.velocity[i] = velocity;
        let q = self.state.orientation[i];
        self.state.momentum[i] = (q.inverse() * angular_velocity) * self.inertia[i];
    }

    fn inverse_inertia_world(&self, i: usize) -> DMat3 {
        let r = DMat3::from_quat(self.state.orientation[i]);
        r * DMat3::from_diagonal(DVec3::ONE / self.inertia[i]) * r.transpose()
    }

    fn motion(&self, i: usize, velocity: DVec3, momentum: DVec3) -> BodyMotion {
        let s = &self.state;
        let omega = |pi: DVec3| angular_velocity(s.orientation[i], pi, self.inertia[i]);
        BodyMotion {
            center: s.position[i],
            velocity,
            angular_velocity: omega(momentum),
            mid_velocity: s.velocity[i],
            mid_angular_velocity: omega(s.momentum[i]),
            inverse_mass: 1.0 / self.mass[i],
            inverse_inertia: self.inverse_inertia_world(i),
        }
    }

    fn current_motions(&self) -> Vec<BodyMotion> {
        (0..self.shapes.len())
            .map(|i| self.motion(i, self.state.velocity[i], self.state.momentum[i]))
            .collect()
    }

    /// Velocities for the contact law at the end of the drift: predicted to the end
    /// of the step from the half-step values and the previous forces
    /// (`v + dt/2 a_old`, `pi + dt/2 R^T tau_old`), and the half-step values themselves
    /// (see `BodyMotion` for which term uses which).
    fn predicted_motions(&self) -> Vec<BodyMotion> {
        let half = 0.5 * self.dt;
        (0..self.shapes.len())
            .map(|i| {
                let s = &self.state;
                let v = s.velocity[i] + half * (s.force[i] / self.mass[i] + self.gravity);
                let pi = s.momentum[i] + half * (s.orientation[i].inverse() * s.torque[i]);
                self.motion(i, v, pi)
            })
            .collect()
    }

    fn pose(&self, i: usize) -> Pose {
        Pose::new(self.state.position[i], self.state.orientation[i])
    }

    fn record_solve(stats: &mut SolverStats, g: &ContactGeometry) {
        if g.iterations == 0 {
            return;
        }
        stats.solves += 1;
        stats.total_iterations += g.iterations as u64;
        stats.max_iterations = stats.max_iterations.max(g.iterations);
        if !g.converged {
            stats.not_converged += 1;
        }
        if g.cold_start {
            stats.cold_starts += 1;
        }
    }

    /// Stops the run when an overlap leaves the contact model's range ([`overlap_error`]).
    fn check_overlap(
        &self,
        i: usize,
        j: Option<usize>,
        geometry: &ContactGeometry,
        params: &PairParams,
        motions: &[BodyMotion],
    ) -> Result<()> {
        let scale = j.map_or(self.min_semi_axis[i], |j| {
            self.min_semi_axis[i].min(self.min_semi_axis[j])
        });
        if geometry.overlap <= MAX_OVERLAP_FRACTION * scale {
            return Ok(());
        }
        let (reduced_mass, approach) = match j {
            Some(j) => (
                1.0 / (1.0 / self.mass[i] + 1.0 / self.mass[j]),
                (motions[j].velocity - motions[i].velocity).dot(geometry.normal),
            ),
            None => (self.mass[i], -motions[i].velocity.dot(geometry.normal)),
        };
        Err(overlap_error(&OverlapExcess {
            particle: i as u32,
            partner: j.map(|j| j as u32),
            overlap: geometry.overlap,
            scale,
            reduced_radius: geometry.reduced_radius,
            reduced_mass,
            approach,
            effective_modulus: params.effective_modulus,
            dt: self.dt,
            // Forces not yet primed: the overlap was there in the initial state.
            initial: !self.forces_ready,
            step: self.state.step,
        }))
    }

    /// Geometry and law of one candidate pair: a pure function of the state, so pairs
    /// can be evaluated on several threads and applied in canonical order.
    fn pair_outcome(
        &self,
        i: usize,
        j: usize,
        motions: &[BodyMotion],
        history_dt: f64,
    ) -> PairOutcome {
        let old = self.state.pair_history[i]
            .iter()
            .find(|h| h.partner == j as u32)
            .copied();
        let (geometry, warm) = pair_contact(
            &self.shapes[i],
            &self.pose(i),
            &self.shapes[j],
            &self.pose(j),
            old.and_then(|h| h.warm),
            self.overlap,
            &self.solver,
        );
        let law = geometry.in_contact.then(|| {
            contact_force(
                &geometry,
                &self.particle_params,
                &motions[i],
                &motions[j],
                old.map_or(DVec3::ZERO, |h| h.tangential),
                history_dt,
                self.dt,
            )
        });
        PairOutcome {
            geometry,
            warm,
            law,
        }
    }

    /// Contacts of particle `i` with every wall.
    fn wall_outcomes(&self, i: usize, motions: &[BodyMotion], history_dt: f64) -> Vec<WallOutcome> {
        let pose = self.pose(i);
        let mut outcomes = Vec::new();
        for (w, spec) in self.state.walls.iter().enumerate() {
            let old: Vec<&WallHistory> = self.state.wall_history[i]
                .iter()
                .filter(|h| h.wall == w as u32)
                .collect();
            let mut found: Vec<(ContactGeometry, Option<WarmPoint>)> = Vec::new();
            match &spec.wall {
                Wall::Plane(plane) => {
                    found.push((plane_contact(&self.shapes[i], &pose, plane), None))
                }
                Wall::Cylinder(cyl) => found.push(cylinder_contact(
                    &self.shapes[i],
                    &pose,
                    cyl,
                    old.first().and_then(|h| h.warm),
                    self.overlap,
                    &self.solver,
                )),
                Wall::Plate(plate) => {
                    for c in plate_contacts(&self.shapes[i], &pose, plate) {
                        found.push((c.geometry, None));
                    }
                }
            }
            for (geometry, warm) in found {
                let law = geometry.in_contact.then(|| {
                    // Nearest previous contact with this wall within the particle size.
                    let previous = old
                        .iter()
                        .filter(|h| (h.point - geometry.point).length() < self.bounding_radius[i])
                        .min_by(|a, b| {
                            (a.point - geometry.point)
                                .length()
                                .total_cmp(&(b.point - geometry.point).length())
                        });
                    contact_force(
                        &geometry,
                        &spec.params,
                        &motions[i],
                        &BodyMotion::WALL,
                        previous.map_or(DVec3::ZERO, |h| h.tangential),
                        history_dt,
                        self.dt,
                    )
                });
                outcomes.push(WallOutcome {
                    wall: w,
                    newton: matches!(spec.wall, Wall::Cylinder(_)),
                    geometry,
                    warm,
                    law,
                });
            }
        }
        outcomes
    }

    /// Contact forces and torques at the current positions, from `motions`;
    /// `history_dt` is the time over which tangential displacement accrues.
    fn evaluate_contacts(&mut self, motions: &[BodyMotion], history_dt: f64) -> Result<()> {
        let n = self.shapes.len();
        let mut force = vec![DVec3::ZERO; n];
        let mut torque = vec![DVec3::ZERO; n];
        let mut stats = self.state.stats;
        stats.pair_contacts = 0;
        stats.wall_contacts = 0;
        self.pair_loads.clear();
        self.wall_loads.clear();

        let clock = std::time::Instant::now();
        let cells = CellList::build(&self.grid, &self.state.position, &self.state.active);
        let mut candidates = Vec::new();
        cells.for_each_candidate(
            &self.grid,
            &self.state.position,
            &self.bounding_radius,
            |i, j| candidates.push((i, j)),
        );
        let t_broad = clock.elapsed().as_secs_f64();
        let pair_outcomes = parallel_map(&candidates, |&(i, j)| {
            self.pair_outcome(i, j, motions, history_dt)
        });
        let t_pairs = clock.elapsed().as_secs_f64();
        let active: Vec<usize> = (0..n).filter(|&i| self.state.active[i]).collect();
        let wall_outcomes = parallel_map(&active, |&i| self.wall_outcomes(i, motions, history_dt));
        let t_walls = clock.elapsed().as_secs_f64();
        self.stage_times.broad_phase += t_broad;
        self.stage_times.pairs += t_pairs - t_broad;
        self.stage_times.walls += t_walls - t_pairs;

        // Apply in canonical order: +f on i, the same -f on j.
        let mut pair_history: Vec<Vec<PairHistory>> = vec![Vec::new(); n];
        for (&(i, j), outcome) in candidates.iter().zip(&pair_outcomes) {
            let geometry = &outcome.geometry;
            Self::record_solve(&mut stats, geometry);
            let mut tangential = DVec3::ZERO;
            if let Some((f, history)) = &outcome.law {
                self.check_overlap(i, Some(j), geometry, &self.particle_params, motions)?;
                tangential = *history;
                force[i] += f.force_on_i;
                force[j] -= f.force_on_i;
                torque[i] += f.torque_on_i;
                torque[j] += f.torque_on_j;
                stats.pair_contacts += 1;
                self.pair_loads.push(PairLoad {
                    i: i as u32,
                    j: j as u32,
                    point: geometry.point,
                    force_on_i: f.force_on_i,
                    normal: geometry.normal,
                    overlap: geometry.overlap,
                });
            }
            if geometry.in_contact || outcome.warm.is_some() {
                pair_history[i].push(PairHistory {
                    partner: j as u32,
                    tangential,
                    warm: outcome.warm,
                });
            }
        }
        let mut wall_history: Vec<Vec<WallHistory>> = vec![Vec::new(); n];
        for (&i, outcomes) in active.iter().zip(&wall_outcomes) {
            for outcome in outcomes {
                let geometry = &outcome.geometry;
                // The rim is solved by bracketed root finding, not Newton: keep it out
                // of the Newton statistics.
                if outcome.newton {
                    Self::record_solve(&mut stats, geometry);
                }
                let mut history = WallHistory {
                    wall: outcome.wall as u32,
                    point: geometry.point,
                    tangential: DVec3::ZERO,
                    warm: outcome.warm,
                };
                if let Some((f, tangential)) = &outcome.law {
                    self.check_overlap(
                        i,
                        None,
                        geometry,
                        &self.state.walls[outcome.wall].params,
                        motions,
                    )?;
                    history.tangential = *tangential;
                    force[i] += f.force_on_i;
                    torque[i] += f.torque_on_i;
                    stats.wall_contacts += 1;
                    self.wall_loads.push(WallLoad {
                        wall: outcome.wall as u32,
                        particle: i as u32,
                        point: geometry.point,
                        force: -f.force_on_i,
                        normal: geometry.normal,
                    });
                }
                if geometry.in_contact || outcome.warm.is_some() {
                    wall_history[i].push(history);
                }
            }
        }
        self.stage_times.gather += clock.elapsed().as_secs_f64() - t_walls;
        self.state.force = force;
        self.state.torque = torque;
        self.state.pair_history = pair_history;
        self.state.wall_history = wall_history;
        self.state.stats = stats;
        Ok(())
    }

    /// One time step.
    pub fn step(&mut self) -> Result<()> {
        self.prime_forces()?;
        let clock = std::time::Instant::now();
        let dt = self.dt;
        let half = 0.5 * dt;
        let n = self.shapes.len();
        for i in 0..n {
            if !self.state.active[i] {
                continue;
            }
            let s = &mut self.state;
            s.velocity[i] += half * (s.force[i] / self.mass[i] + self.gravity);
            s.position[i] += dt * s.velocity[i];
            s.momentum[i] += half * (s.orientation[i].inverse() * s.torque[i]);
            let (q, pi) = free_rotation(s.orientation[i], s.momentum[i], self.inertia[i], dt);
            s.orientation[i] = q;
            s.momentum[i] = pi;
        }
        if let Some(sink) = self.sink_height {
            for i in 0..n {
                if self.state.active[i] && self.state.position[i].z < sink {
                    self.state.active[i] = false;
                    self.state.force[i] = DVec3::ZERO;
                    self.state.torque[i] = DVec3::ZERO;
                    self.discharged.push(Discharge {
                        particle: i as u32,
                        step: self.state.step + 1,
                    });
                }
            }
        }
        let motions = self.predicted_motions();
        self.stage_times.integrate += clock.elapsed().as_secs_f64();
        self.evaluate_contacts(&motions, dt)?;
        let clock = std::time::Instant::now();
        for i in 0..n {
            if !self.state.active[i] {
                continue;
            }
            let s = &mut self.state;
            s.velocity[i] += half * (s.force[i] / self.mass[i] + self.gravity);
            s.momentum[i] += half * (s.orientation[i].inverse() * s.torque[i]);
            if !(s.position[i].is_finite()
                && s.velocity[i].is_finite()
                && s.momentum[i].is_finite())
            {
                return Err(Error::Unstable {
                    step: s.step + 1,
                    particle: i as u32,
                    cause: format!(
                        "position or velocity is no longer finite: the time step dt = {dt:.3e} s is \
                         likely too large for the stiffness (use dt \"auto\" or a smaller dt_fraction)"
                    ),
                });
            }
        }
        self.stage_times.integrate += clock.elapsed().as_secs_f64();
        self.state.step += 1;
        Ok(())
    }

    /// Kinetic energy (translational + rotational) of the active particles (J).
    pub fn kinetic_energy(&self) -> f64 {
        (0..self.shapes.len())
            .filter(|&i| self.state.active[i])
            .map(|i| {
                let s = &self.state;
                let omega_body = s.momentum[i] / self.inertia[i];
                0.5 * self.mass[i] * s.velocity[i].length_squared()
                    + 0.5 * s.momentum[i].dot(omega_body)
            })
            .sum()
    }
}

impl Engine for CpuEngine {
    fn describe(&self) -> String {
        "cpu (f64 reference)".to_string()
    }

    fn advance(&mut self, steps: u64) -> Result<()> {
        for _ in 0..steps {
            self.step()?;
        }
        Ok(())
    }

    fn step_count(&self) -> u64 {
        self.state.step
    }

    fn dt(&self) -> f64 {
        self.dt
    }

    fn particle_count(&self) -> usize {
        self.shapes.len()
    }

    fn snapshot(&mut self) -> Result<crate::engine::Snapshot> {
        let s = &self.state;
        Ok(crate::engine::Snapshot {
            step: s.step,
            time: s.step as f64 * self.dt,
            position: s.position.clone(),
            velocity: s.velocity.clone(),
            orientation: s.orientation.clone(),
            angular_velocity: (0..self.shapes.len())
                .map(|i| self.angular_velocity(i))
                .collect(),
            active: s.active.clone(),
        })
    }

    fn take_discharged(&mut self) -> Result<Vec<Discharge>> {
        Ok(std::mem::take(&mut self.discharged))
    }

    fn place(&mut self, id: u32, position: DVec3, orientation: DQuat) -> Result<()> {
        let i = id as usize;
        let s = &mut self.state;
        s.position[i] = position;
        s.orientation[i] = orientation.normalize();
        s.velocity[i] = DVec3::ZERO;
        s.momentum[i] = DVec3::ZERO;
        s.force[i] = DVec3::ZERO;
        s.torque[i] = DVec3::ZERO;
        s.active[i] = true;
        s.wall_history[i].clear();
        for list in s.pair_history.iter_mut() {
            list.retain(|h| h.partner != id);
        }
        s.pair_history[i].clear();
        Ok(())
    }

    fn remove(&mut self, id: u32) -> Result<()> {
        let i = id as usize;
        self.state.active[i] = false;
        self.state.force[i] = DVec3::ZERO;
        self.state.torque[i] = DVec3::ZERO;
        Ok(())
    }

    fn set_wall(&mut self, index: usize, wall: Wall) -> Result<()> {
        self.state.walls[index].wall = wall;
        Ok(())
    }

    fn solver_stats(&self) -> SolverStats {
        self.state.stats
    }

    fn wall_loads(&mut self) -> Result<Vec<WallLoad>> {
        Ok(self.wall_loads.clone())
    }

    fn pair_loads(&mut self) -> Result<Vec<PairLoad>> {
        Ok(self.pair_loads.clone())
    }

    fn save_state(&mut self) -> Result<EngineState> {
        Ok(self.state.clone())
    }

    fn load_state(&mut self, state: EngineState) -> Result<()> {
        self.restore(state)
    }
}
