//! The three non-hopper metrics of `ellipdem accuracy` (see the module above): contact
//! forces on a fixed packing solved with warm starts, and the elastic collision's
//! energy; and the engine behind each setting. `run_accuracy` runs the trajectory
//! metric itself, on [`packing`].

use super::{Precision, Setting};
use crate::bench::{lattice_setup, BenchScene};
use crate::contact::material::rayleigh_time;
use crate::cpu::CpuEngine;
use crate::engine::{Engine, EngineSetup, ParticleInit};
use crate::error::{Error, Result};
use crate::gpu::{GpuContext, GpuEngine, GpuOptions};
use crate::scene::Scene;
use glam::{DQuat, DVec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::Arc;

/// The engine of a setting, behind one interface for the three metrics.
pub(super) enum AnyEngine {
    Cpu(Box<CpuEngine>),
    Gpu(Box<GpuEngine>),
}

impl AnyEngine {
    pub(super) fn new(
        setup: &EngineSetup,
        setting: &Setting,
        gpu: Option<&Arc<GpuContext>>,
    ) -> Result<Self> {
        match (setting.engine, gpu) {
            (Precision::CpuF64, _) => Ok(AnyEngine::Cpu(Box::new(CpuEngine::new(setup)?))),
            (Precision::GpuF32, Some(context)) => Ok(AnyEngine::Gpu(Box::new(GpuEngine::new(
                setup,
                context.clone(),
                GpuOptions::default(),
            )?))),
            (Precision::GpuF32, None) => Err(Error::Input {
                context: "accuracy".into(),
                message: "the f32 GPU setting needs a GPU adapter and none was opened".into(),
            }),
        }
    }
    pub(super) fn engine(&mut self) -> &mut dyn Engine {
        match self {
            AnyEngine::Cpu(e) => e.as_mut(),
            AnyEngine::Gpu(e) => e.as_mut(),
        }
    }
    fn contact_forces(&mut self) -> Result<Vec<DVec3>> {
        match self {
            AnyEngine::Cpu(e) => Ok((0..e.particle_count())
                .map(|i| e.contact_force_on(i))
                .collect()),
            AnyEngine::Gpu(e) => Ok(e.contact_forces()?.0),
        }
    }
    /// Translational plus rotational kinetic energy of the active particles (J).
    fn kinetic_energy(&mut self) -> Result<f64> {
        match self {
            AnyEngine::Cpu(e) => Ok(e.kinetic_energy()),
            AnyEngine::Gpu(e) => {
                let s = e.snapshot()?;
                Ok((0..s.position.len())
                    .filter(|&i| s.active[i])
                    .map(|i| {
                        // Principal moments act on the body-frame angular velocity.
                        let omega_body = s.orientation[i].inverse() * s.angular_velocity[i];
                        0.5 * e.mass(i) * s.velocity[i].length_squared()
                            + 0.5 * omega_body.dot(e.inertia(i) * omega_body)
                    })
                    .sum())
            }
        }
    }
}

/// The fixed packing: the bench BCC bed of the scene's particle and materials, each
/// particle tilted at random by up to 8 degrees so that overlaps vary, or less for
/// long or flat particles: a tilt moves the tip or rim by `a_max sin(theta)`, which is
/// kept to a quarter of `a_min` so that no overlap leaves the contact model's range
/// (50% of `a_min`).
pub(super) fn packing(scene: &Scene, setting: &Setting) -> EngineSetup {
    let mut setup = lattice_setup(scene.shape, 300, BenchScene::Bed, &scene.particle_material);
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    let a = scene.shape.semi_axes;
    let max_tilt = (8f64.to_radians()).min((0.25 * a.min_element() / a.max_element()).asin());
    for p in &mut setup.particles {
        p.density = scene.config.density;
        let axis = DVec3::new(
            rng.random::<f64>() - 0.5,
            rng.random::<f64>() - 0.5,
            rng.random::<f64>() - 0.5,
        )
        .normalize_or(DVec3::X);
        p.orientation = DQuat::from_axis_angle(axis, rng.random::<f64>() * max_tilt);
    }
    for w in &mut setup.walls {
        w.params = scene.wall_params;
    }
    setup.particle_params = scene.particle_params;
    setup.dt = setting.dt(scene);
    setup.solver = setting.solver();
    setup.overlap = setting.overlap;
    setup
}

/// Contact forces on the packing as a running simulation sees them: the solver
/// first solves the packing (storing warm starts), then every particle moves by
/// 0.1% of its size and turns by 1e-3 rad, as in a step, and the forces there come
/// from the warm-started Newton, where the tolerance and iteration cap act. Steps of
/// 1e-30 s leave positions and tangential histories unchanged.
pub(super) fn forces(
    setup: &EngineSetup,
    setting: &Setting,
    gpu: Option<&Arc<GpuContext>>,
) -> Result<Vec<DVec3>> {
    let mut probe = setup.clone();
    probe.dt = 1e-30;
    probe.gravity = DVec3::ZERO;
    let mut any = AnyEngine::new(&probe, setting, gpu)?;
    let e = any.engine();
    e.advance(1)?;
    let mut state = e.save_state()?;
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    let size = setup.particles[0].shape.equivalent_diameter();
    let mut unit = || {
        DVec3::new(
            rng.random::<f64>() - 0.5,
            rng.random::<f64>() - 0.5,
            rng.random::<f64>() - 0.5,
        )
        .normalize_or(DVec3::X)
    };
    for k in 0..state.position.len() {
        state.position[k] += unit() * 1e-3 * size;
        state.orientation[k] =
            (DQuat::from_axis_angle(unit(), 1e-3) * state.orientation[k]).normalize();
    }
    e.load_state(state)?;
    e.advance(1)?;
    any.contact_forces()
}

pub(super) fn rms(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x * x, n + 1));
    (s / n.max(1) as f64).sqrt()
}

/// Worst relative kinetic-energy change over four elastic collisions of randomly
/// oriented pairs. The f64 CPU runs each collision until the pair has met and parted;
/// the GPU runs that many steps and 20% more (after parting, with no gravity, the
/// kinetic energy is constant, so the extra steps cannot change the answer).
pub(super) fn elastic_collision_error(
    scene: &Scene,
    setting: &Setting,
    gpu: Option<&Arc<GpuContext>>,
) -> Result<f64> {
    let shape = scene.shape;
    let mut material = scene.particle_material;
    material.normal_damping = 0.0;
    material.tangential_damping = 0.0;
    material.sliding_friction = 0.0;
    material.rolling_friction = 0.0;
    let params = crate::contact::material::particle_pair_params(&material);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut worst: f64 = 0.0;
    for _ in 0..4 {
        let q = |rng: &mut ChaCha8Rng| {
            DQuat::from_axis_angle(
                DVec3::new(
                    rng.random::<f64>() - 0.5,
                    rng.random::<f64>() - 0.5,
                    rng.random::<f64>() - 0.5,
                )
                .normalize_or(DVec3::X),
                rng.random::<f64>() * std::f64::consts::PI,
            )
        };
        let reach = shape.bounding_radius();
        let particle = |x: f64, v: f64, q: DQuat| ParticleInit {
            shape,
            density: scene.config.density,
            position: DVec3::new(x, 0.0, 0.0),
            orientation: q,
            velocity: DVec3::new(v, 0.0, 0.0),
            angular_velocity: DVec3::ZERO,
        };
        let setup = EngineSetup {
            particles: vec![
                particle(-reach, 0.5, q(&mut rng)),
                particle(reach, -0.5, q(&mut rng)),
            ],
            walls: vec![],
            particle_params: params,
            gravity: DVec3::ZERO,
            dt: setting.dt_fraction
                * rayleigh_time(
                    setting.dt_radius.of(&shape),
                    scene.config.density,
                    &material,
                ),
            overlap: setting.overlap,
            solver: setting.solver(),
            domain_min: DVec3::splat(-20.0 * reach),
            domain_max: DVec3::splat(20.0 * reach),
            sink_height: None,
        };
        let mut e = CpuEngine::new(&setup)?;
        let k0 = e.kinetic_energy();
        // Until the particles have met and parted (or a generous cap).
        let mut touched = false;
        let mut steps = 0u64;
        for _ in 0..2_000_000 {
            steps += 1;
            e.step()?;
            let contacts = e.solver_stats().pair_contacts;
            if contacts > 0 {
                touched = true;
            } else if touched {
                break;
            }
            if !touched && (e.state().position[1] - e.state().position[0]).length() > 4.0 * reach {
                break;
            }
        }
        let k1 = match setting.engine {
            Precision::CpuF64 => e.kinetic_energy(),
            Precision::GpuF32 => {
                let mut g = AnyEngine::new(&setup, setting, gpu)?;
                g.engine().advance(steps + steps / 5 + 1)?;
                g.kinetic_energy()?
            }
        };
        worst = worst.max((k1 / k0 - 1.0).abs());
    }
    Ok(worst)
}
