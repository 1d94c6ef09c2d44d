//! The hopper scene (docs/PHYSICS.md §5) built from a validated config: geometry, walls,
//! materials mixed into pair parameters, the time step, and the engine setup.
//!
//! Frame: hopper axis along z through the origin, flat bottom plate at z = 0 with the
//! orifice centred on the axis, gravity along -z. Walls: index [`CYLINDER_WALL`] the
//! side wall, [`PLATE_WALL`] the bottom plate (orifice closed during the fill).

pub mod fill;
pub mod runnable;

use crate::config::scene::{Amount, Damping, MaterialConfig, SceneConfig, TimeStep};
use crate::contact::geometry::SolverSettings;
use crate::contact::law::PairParams;
use crate::contact::material::{
    damping_for_restitution, effective_modulus, hertz_contact_time, particle_pair_params,
    rayleigh_time, wall_pair_params, Material,
};
use crate::contact::walls::{Cylinder, Plate};
use crate::engine::{EngineSetup, ParticleInit, Wall, WallSpec};
use crate::error::{Error, Result};
use crate::shape::Ellipsoid;
use glam::{DQuat, DVec3};

pub const CYLINDER_WALL: usize = 0;
pub const PLATE_WALL: usize = 1;

/// Packing fraction used only to size things before the bed exists (capacity, zone
/// heights); the measured value is reported after the fill.
pub const PACKING_ESTIMATE: f64 = 0.6;

/// Largest time step accepted, as a fraction of the Rayleigh time. EDEM's "normal
/// range" tops out at 0.4 t_R for low coordination (docs/VALIDATION.md §4); above 0.5 t_R
/// explicit integration of dense packings is no longer trustworthy.
pub const MAX_DT_FRACTION: f64 = 0.5;

/// Fewest time steps per Hertz contact at the largest expected impact speed (EDEM
/// asks for at least 6, preferably 10; docs/VALIDATION.md §4).
pub const MIN_STEPS_PER_CONTACT: f64 = 8.0;

#[derive(Clone, Debug)]
pub struct Scene {
    pub config: SceneConfig,
    pub shape: Ellipsoid,
    pub particle_mass: f64,
    pub particle_material: Material,
    pub wall_material: Material,
    pub particle_params: PairParams,
    pub wall_params: PairParams,
    pub hopper_radius: f64,
    pub orifice_radius: f64,
    /// Top of the region particles are inserted into (m).
    pub wall_height: f64,
    /// Discharged particles are counted when their centre passes below this (m, < 0).
    pub sink_height: f64,
    pub dt: f64,
    pub rayleigh_time: f64,
    /// Hertz contact time of a particle pair at `impact_speed`.
    pub hertz_time: f64,
    /// Largest expected impact speed: free fall from the top of the insertion zone.
    pub impact_speed: f64,
    /// Particles the engine holds (the target count, or an estimate for a fill height).
    pub capacity: usize,
}

fn resolve_material(m: &MaterialConfig, path: &str) -> Result<Material> {
    let normal_damping = match m.damping {
        Damping::NormalDamping(c) => c,
        Damping::Restitution(e) => damping_for_restitution(e)
            .map_err(|why| Error::config(format!("{path}.restitution"), e, why))?,
    };
    Ok(Material {
        youngs_modulus: m.youngs_modulus,
        poisson_ratio: m.poisson_ratio,
        sliding_friction: m.sliding_friction,
        rolling_friction: m.rolling_friction,
        normal_damping,
        tangential_damping: m.tangential_damping,
    })
}

impl Scene {
    pub fn from_config(config: SceneConfig) -> Result<Self> {
        let shape = config.shape.ellipsoid();
        let particle_mass = shape.mass(config.density);
        let particle_material = resolve_material(&config.material, "material")?;
        let wall_material = resolve_material(&config.wall_material, "wall_material")?;
        let hopper_radius = 0.5 * config.hopper_diameter;
        let orifice_radius = 0.5 * config.orifice_diameter;
        let area = std::f64::consts::PI * hopper_radius * hopper_radius;
        let d_v = shape.equivalent_diameter();
        let capacity = match config.amount {
            Amount::Count(n) => n,
            // Enough for the densest random packings (0.7) plus a margin.
            Amount::FillHeight(h) => ((h * area * 0.75) / shape.volume()).ceil() as usize + 16,
        };
        let bed_height = capacity as f64 * shape.volume() / (PACKING_ESTIMATE * area);
        let wall_height = config
            .wall_height
            .unwrap_or(bed_height + fill::insertion_zone_height(&shape, hopper_radius) + 4.0 * d_v);
        let sink_height = -config
            .sink_depth
            .unwrap_or(2.0 * d_v)
            .max(2.0 * shape.bounding_radius());

        let rayleigh = rayleigh_time(
            config.dt_radius.of(&shape),
            config.density,
            &particle_material,
        );
        let impact_speed = (2.0 * config.gravity * wall_height).sqrt().max(0.5);
        let e_star = effective_modulus(&particle_material, &particle_material)
            .max(effective_modulus(&particle_material, &wall_material));
        // Stiffest likely contact: tip on tip (smallest radius of curvature), pair mass.
        let hertz = hertz_contact_time(
            0.5 * particle_mass,
            0.5 * shape.min_radius_of_curvature(),
            e_star,
            impact_speed,
        );
        let dt_limit = (MAX_DT_FRACTION * rayleigh).min(hertz / MIN_STEPS_PER_CONTACT);
        let suggested = (0.2 * rayleigh).min(hertz / MIN_STEPS_PER_CONTACT);
        let dt = match config.dt {
            TimeStep::Auto => config.dt_fraction * rayleigh,
            TimeStep::Fixed(dt) => dt,
        };
        if dt > dt_limit {
            let (field, value) = match config.dt {
                TimeStep::Auto => (
                    "time.dt_fraction",
                    format!("{} (dt = {dt:.3e} s)", config.dt_fraction),
                ),
                TimeStep::Fixed(_) => ("time.dt", format!("{dt:.3e} s")),
            };
            return Err(Error::config(
                field,
                value,
                format!(
                    "a time step at most {dt_limit:.3e} s: {MAX_DT_FRACTION} x Rayleigh time {rayleigh:.3e} s and \
                     1/{MIN_STEPS_PER_CONTACT} of the Hertz contact time {hertz:.3e} s at {impact_speed:.2} m/s; \
                     suggested dt = {suggested:.3e} s"
                ),
            ));
        }
        let scene = Self {
            particle_params: particle_pair_params(&particle_material),
            wall_params: wall_pair_params(&particle_material, &wall_material),
            config,
            shape,
            particle_mass,
            particle_material,
            wall_material,
            hopper_radius,
            orifice_radius,
            wall_height,
            sink_height,
            dt,
            rayleigh_time: rayleigh,
            hertz_time: hertz,
            impact_speed,
            capacity,
        };
        runnable::check_runnable(&scene)?;
        Ok(scene)
    }

    /// The walls: the side cylinder and the bottom plate, orifice open or closed.
    pub fn walls(&self, orifice_open: bool) -> Vec<WallSpec> {
        vec![
            WallSpec {
                wall: Wall::Cylinder(Cylinder {
                    axis_point: DVec3::ZERO,
                    axis: DVec3::Z,
                    radius: self.hopper_radius,
                }),
                params: self.wall_params,
            },
            WallSpec {
                wall: self.plate(orifice_open),
                params: self.wall_params,
            },
        ]
    }

    pub fn plate(&self, orifice_open: bool) -> Wall {
        Wall::Plate(Plate {
            center: DVec3::ZERO,
            normal: DVec3::Z,
            orifice_radius: if orifice_open {
                self.orifice_radius
            } else {
                0.0
            },
        })
    }

    pub fn solver_settings(&self) -> SolverSettings {
        SolverSettings {
            tolerance: self.config.newton_tolerance,
            max_newton_iterations: self.config.max_newton_iterations,
            ..SolverSettings::REFERENCE
        }
    }

    /// The engine setup: `capacity` particles, parked on a lattice below the sink
    /// (the fill removes them all before the first step and places them as it pours),
    /// orifice closed.
    pub fn engine_setup(&self) -> EngineSetup {
        let spacing = 2.2 * self.shape.bounding_radius();
        let per_row = (self.capacity as f64).cbrt().ceil().max(1.0) as usize;
        let particles = (0..self.capacity)
            .map(|k| {
                let (ix, iy, iz) = (
                    k % per_row,
                    (k / per_row) % per_row,
                    k / (per_row * per_row),
                );
                ParticleInit {
                    shape: self.shape,
                    density: self.config.density,
                    position: DVec3::new(ix as f64, iy as f64, -(iz as f64)) * spacing
                        + DVec3::new(0.0, 0.0, self.sink_height - 4.0 * spacing),
                    orientation: DQuat::IDENTITY,
                    velocity: DVec3::ZERO,
                    angular_velocity: DVec3::ZERO,
                }
            })
            .collect();
        let reach = self.shape.bounding_radius();
        EngineSetup {
            particles,
            walls: self.walls(false),
            particle_params: self.particle_params,
            gravity: DVec3::new(0.0, 0.0, -self.config.gravity),
            dt: self.dt,
            overlap: self.config.overlap,
            solver: self.solver_settings(),
            domain_min: DVec3::new(
                -self.hopper_radius,
                -self.hopper_radius,
                self.sink_height - reach,
            ),
            domain_max: DVec3::new(
                self.hopper_radius,
                self.hopper_radius,
                self.wall_height + reach,
            ),
            sink_height: Some(self.sink_height),
        }
    }

    /// Beverloo validity (docs/PHYSICS.md §5): `D > 2.5 D0` and `D > D0 + 30 d_v`.
    pub fn beverloo_valid(&self) -> bool {
        let d = self.config.hopper_diameter;
        let d0 = self.config.orifice_diameter;
        d > 2.5 * d0 && d > d0 + 30.0 * self.shape.equivalent_diameter()
    }
}
