//! What every engine (CPU reference, GPU) takes and gives. Data flows one way:
//! config -> scene -> [`EngineSetup`] -> engine -> [`Snapshot`]s and events ->
//! observers. Observers never reach into an engine's internals.

use crate::contact::geometry::SolverSettings;
use crate::contact::geometry::WarmPoint;
use crate::contact::law::PairParams;
use crate::contact::walls::{Cylinder, Plane, Plate};
use crate::contact::{OverlapDefinition, PairWarmStart};
use crate::error::Result;
use crate::shape::Ellipsoid;
use glam::{DQuat, DVec3};

/// A wall of the scene.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Wall {
    Plane(Plane),
    Cylinder(Cylinder),
    Plate(Plate),
}

impl Wall {
    /// The most contacts one particle can have with this wall at once: a plate's face and
    /// two rim arcs (`contact::walls::MAX_PLATE_CONTACTS`), one for a plane or a cylinder.
    /// Both engines size a particle's wall records by it.
    pub fn max_contacts(&self) -> usize {
        match self {
            Wall::Plate(_) => crate::contact::walls::MAX_PLATE_CONTACTS,
            _ => 1,
        }
    }
}

/// A wall with its particle–wall contact parameters.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct WallSpec {
    pub wall: Wall,
    pub params: PairParams,
}

/// Initial state of one particle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ParticleInit {
    pub shape: Ellipsoid,
    /// kg/m^3
    pub density: f64,
    pub position: DVec3,
    pub orientation: DQuat,
    pub velocity: DVec3,
    /// World frame, rad/s.
    pub angular_velocity: DVec3,
}

/// Everything an engine needs to run a scene.
#[derive(Clone, Debug, PartialEq)]
pub struct EngineSetup {
    pub particles: Vec<ParticleInit>,
    pub walls: Vec<WallSpec>,
    pub particle_params: PairParams,
    /// m/s^2
    pub gravity: DVec3,
    /// s
    pub dt: f64,
    pub overlap: OverlapDefinition,
    pub solver: SolverSettings,
    /// Box the broad-phase grid covers, rounded up to whole cells: a particle whose centre
    /// leaves it is parked and reported by [`Engine::take_escaped`].
    pub domain_min: DVec3,
    pub domain_max: DVec3,
    /// Particles whose centre falls below this height have discharged: they leave the
    /// simulation (parked) and are reported by [`Engine::take_discharged`].
    pub sink_height: Option<f64>,
}

impl EngineSetup {
    /// Mass (kg) and principal moments of inertia (kg m^2, body frame) of every particle,
    /// the one computation both engines start from (so their rigid bodies are identical).
    pub fn mass_properties(&self) -> (Vec<f64>, Vec<DVec3>) {
        self.particles
            .iter()
            .map(|p| {
                let mass = p.shape.mass(p.density);
                (mass, p.shape.principal_inertia(mass))
            })
            .unzip()
    }
}

/// Read-back state for observers and writers.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Snapshot {
    pub step: u64,
    pub time: f64,
    pub position: Vec<DVec3>,
    pub velocity: Vec<DVec3>,
    pub orientation: Vec<DQuat>,
    pub angular_velocity: Vec<DVec3>,
    pub active: Vec<bool>,
}

/// A particle whose centre passed the sink plane (or, from `take_escaped`, left the grid),
/// and the step at which it did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Discharge {
    pub particle: u32,
    pub step: u64,
}

/// A contact force on a wall, for stress probes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WallLoad {
    pub wall: u32,
    pub particle: u32,
    pub point: DVec3,
    /// Force the particle exerts on the wall (N).
    pub force: DVec3,
    /// Unit normal from the particle into the wall.
    pub normal: DVec3,
}

/// A particle–particle contact, for coordination numbers and stress fields.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PairLoad {
    pub i: u32,
    pub j: u32,
    pub point: DVec3,
    pub force_on_i: DVec3,
    pub normal: DVec3,
    pub overlap: f64,
}

/// Deepest-point solver statistics since the engine started.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SolverStats {
    /// Ellipsoid contact solves (pairs count once: two deepest points, or one when the
    /// first lies outside the other body).
    pub solves: u64,
    pub total_iterations: u64,
    pub max_iterations: u32,
    /// Solves that missed the tolerance within the iteration caps.
    pub not_converged: u64,
    /// Solves that needed the exact cold start (no warm start or warm start failed).
    pub cold_starts: u64,
    /// Contacts in the last evaluated step.
    pub pair_contacts: u64,
    pub wall_contacts: u64,
}

impl SolverStats {
    pub fn mean_iterations(&self) -> f64 {
        if self.solves == 0 {
            0.0
        } else {
            self.total_iterations as f64 / self.solves as f64
        }
    }
}

/// History of a particle pair, kept by the lower id.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PairHistory {
    pub partner: u32,
    /// Accumulated tangential displacement (m), in the current tangent plane.
    pub tangential: DVec3,
    pub warm: Option<PairWarmStart>,
}

/// History of a particle–wall contact.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct WallHistory {
    pub wall: u32,
    /// Contact point (world) when last seen: plate contacts (face or rim) are matched
    /// to their history by it, so history survives the face-to-rim handover.
    pub point: DVec3,
    pub tangential: DVec3,
    pub warm: Option<WarmPoint>,
}

/// An engine's complete dynamic state, engine-agnostic: what a checkpoint holds.
/// Restoring it into an engine built from the same setup continues the run (bitwise
/// on the CPU engine).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EngineState {
    pub step: u64,
    pub position: Vec<DVec3>,
    pub velocity: Vec<DVec3>,
    pub orientation: Vec<DQuat>,
    /// Angular momentum: body frame (`pi = I omega_body`), except that with
    /// [`MomentumFrame::IsotropicWorld`] an isotropic particle's (a sphere's) is in the
    /// world frame (`L = I omega`), as the CPU engine keeps it (docs/PHYSICS.md §4).
    pub momentum: Vec<DVec3>,
    /// The frame of `momentum`; checkpoints from before it are all body frame.
    #[serde(default)]
    pub momentum_frame: MomentumFrame,
    /// Contact force and torque (world) of the last evaluation, for the next half kick.
    pub force: Vec<DVec3>,
    pub torque: Vec<DVec3>,
    pub active: Vec<bool>,
    pub pair_history: Vec<Vec<PairHistory>>,
    pub wall_history: Vec<Vec<WallHistory>>,
    pub walls: Vec<WallSpec>,
    pub stats: SolverStats,
}

/// Whether a body with these principal inverse moments is isotropic (a sphere), so that
/// the CPU engine keeps its angular momentum in the world frame (docs/PHYSICS.md §4).
/// Judged on the reciprocals, as the engine stores them, so that the set-up, every step
/// and a state's conversion agree on the frame.
#[inline]
pub fn is_isotropic(inverse_inertia: DVec3) -> bool {
    let d = inverse_inertia;
    d.x == d.y && d.y == d.z
}

/// Which frame an [`EngineState`]'s angular momenta are in.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum MomentumFrame {
    /// Every particle's in its body frame (the GPU engine's storage).
    #[default]
    Body,
    /// An isotropic particle's in the world frame, the others' in their body frame
    /// (the CPU engine's storage).
    IsotropicWorld,
}

impl EngineState {
    /// The same state with its angular momenta in `frame`: an isotropic particle's
    /// turns between `pi` and `L = q pi` (the others' are body frame either way).
    /// `inertia`: each particle's principal moments, by id (isotropic when their
    /// reciprocals are equal, the CPU engine's criterion).
    pub fn in_momentum_frame(mut self, frame: MomentumFrame, inertia: &[DVec3]) -> Self {
        if self.momentum_frame == frame {
            return self;
        }
        let turns = self.momentum.iter_mut().zip(&self.orientation).zip(inertia);
        for ((m, q), _) in turns.filter(|(_, i)| is_isotropic(DVec3::ONE / **i)) {
            *m = match frame {
                MomentumFrame::Body => q.inverse() * *m,
                MomentumFrame::IsotropicWorld => *q * *m,
            };
        }
        self.momentum_frame = frame;
        self
    }

    /// Refuses a state whose per-particle arrays or wall list do not match an engine of
    /// `particles` particles and `walls` walls (a checkpoint of another scene).
    pub fn check_sizes(&self, particles: usize, walls: usize) -> Result<()> {
        let lengths = [
            ("position", self.position.len()),
            ("velocity", self.velocity.len()),
            ("orientation", self.orientation.len()),
            ("momentum", self.momentum.len()),
            ("force", self.force.len()),
            ("torque", self.torque.len()),
            ("active", self.active.len()),
            ("pair_history", self.pair_history.len()),
            ("wall_history", self.wall_history.len()),
        ];
        if let Some((name, len)) = lengths.iter().find(|(_, len)| *len != particles) {
            return Err(crate::error::Error::Input {
                context: "checkpoint".into(),
                message: format!("{name} holds {len} particles, the scene has {particles}"),
            });
        }
        if self.walls.len() != walls {
            return Err(crate::error::Error::Input {
                context: "checkpoint".into(),
                message: format!("holds {} walls, the scene has {walls}", self.walls.len()),
            });
        }
        Ok(())
    }
}

/// A DEM engine. Both backends implement the same model (docs/PHYSICS.md).
///
/// Forces are first evaluated by the first step, so particles removed with
/// [`Engine::remove`] before any step (the fill parks those not yet inserted) never
/// interact, wherever their initial positions are.
pub trait Engine {
    /// Backend and adapter, for reports ("cpu", or "gpu: <adapter> (<backend>)").
    fn describe(&self) -> String;
    /// Runs `steps` time steps.
    fn advance(&mut self, steps: u64) -> Result<()>;
    fn step_count(&self) -> u64;
    fn dt(&self) -> f64;
    fn time(&self) -> f64 {
        self.step_count() as f64 * self.dt()
    }
    fn particle_count(&self) -> usize;
    /// Current state of every particle.
    fn snapshot(&mut self) -> Result<Snapshot>;
    /// Particles that passed the sink plane since the last call.
    fn take_discharged(&mut self) -> Result<Vec<Discharge>>;
    /// Particles whose centre left the broad phase's grid (the domain box rounded up to whole
    /// cells) since the last call: parked like discharged ones, but not discharged (thrown over
    /// a wall's top, or through a wall), in step and id order.
    fn take_escaped(&mut self) -> Result<Vec<Discharge>>;
    /// Puts particle `id` back in play at a new place, at rest, with fresh contact history.
    fn place(&mut self, id: u32, position: DVec3, orientation: DQuat) -> Result<()>;
    /// Takes particle `id` out of the simulation.
    fn remove(&mut self, id: u32) -> Result<()>;
    /// Replaces wall `index` (opening the orifice, say).
    fn set_wall(&mut self, index: usize, wall: Wall) -> Result<()>;
    fn solver_stats(&self) -> SolverStats;
    /// Contact forces on walls at the last step.
    fn wall_loads(&mut self) -> Result<Vec<WallLoad>>;
    /// Particle contacts at the last step.
    fn pair_loads(&mut self) -> Result<Vec<PairLoad>>;
    /// The complete dynamic state, for checkpoints.
    fn save_state(&mut self) -> Result<EngineState>;
    /// Restores a state saved from an engine built from the same setup.
    fn load_state(&mut self, state: EngineState) -> Result<()>;
    /// Whether the following steps keep the contact loads [`Engine::wall_loads`] and
    /// [`Engine::pair_loads`] return. Returns false where the engine cannot leave them
    /// out (the loads are then always there).
    fn set_record_loads(&mut self, _on: bool) -> bool {
        false
    }
}

/// Advances `steps` steps keeping contact loads only at the last, the only step an
/// observer reads them from. The same trajectory as `engine.advance(steps)`.
pub fn advance_for_observers(engine: &mut dyn Engine, steps: u64) -> Result<()> {
    if steps > 1 && engine.set_record_loads(false) {
        let result = engine.advance(steps - 1);
        engine.set_record_loads(true);
        result?;
        return engine.advance(1);
    }
    engine.advance(steps)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An isotropic particle's momentum turns between the frames by its orientation
    /// (`L = q pi`) and back within rounding; an anisotropic one's is left alone, and a
    /// state already in the frame asked for comes back unchanged.
    #[test]
    fn momentum_frames_convert_isotropic_particles_only() {
        let q = DQuat::from_rotation_z(0.8) * DQuat::from_rotation_x(-0.3);
        let pi = DVec3::new(0.2, -0.7, 0.4);
        let state = EngineState {
            step: 3,
            position: vec![DVec3::ZERO; 2],
            velocity: vec![DVec3::ZERO; 2],
            orientation: vec![q, q],
            momentum: vec![pi, pi],
            momentum_frame: MomentumFrame::Body,
            force: vec![DVec3::ZERO; 2],
            torque: vec![DVec3::ZERO; 2],
            active: vec![true; 2],
            pair_history: vec![Vec::new(); 2],
            wall_history: vec![Vec::new(); 2],
            walls: Vec::new(),
            stats: SolverStats::default(),
        };
        let inertia = [DVec3::splat(2.0), DVec3::new(1.0, 2.0, 2.0)];
        let world = state
            .clone()
            .in_momentum_frame(MomentumFrame::IsotropicWorld, &inertia);
        assert_eq!(world.momentum_frame, MomentumFrame::IsotropicWorld);
        assert!((world.momentum[0] - q * pi).length() < 1e-16);
        assert_eq!(world.momentum[1], pi);
        assert_eq!(
            world
                .clone()
                .in_momentum_frame(MomentumFrame::IsotropicWorld, &inertia),
            world
        );
        let back = world.in_momentum_frame(MomentumFrame::Body, &inertia);
        assert!((back.momentum[0] - pi).length() < 1e-15);
        assert_eq!(back.momentum[1], pi);
    }
}
