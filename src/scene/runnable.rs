//! Scenes whose every field is in range but that cannot run: caught when the scene is
//! built, so that `ellipdem check` refuses them too, each error naming the field that
//! causes it rather than the symptom the run would show later (a fill that times out,
//! a loop that never ends).

use super::Scene;
use crate::config::scene::TimeStep;
use crate::error::{Error, Result};

/// Most time steps a run may need, `(fill.max_time + discharge.duration) / dt`: 1e9
/// steps of even 1e3 particles is over a day at 1e7 particle-steps/s.
pub const MAX_STEPS: f64 = 1e9;

/// Densest random packing of ellipsoids (Donev et al., Science 303, 990, 2004: about
/// 0.74 near aspect ratio 1.5; spheres 0.64): no settled bed is lower than at this.
pub const DENSEST_RANDOM_PACKING: f64 = 0.74;

pub fn check_runnable(scene: &Scene) -> Result<()> {
    check_step_count(scene)?;
    check_gravity(scene)?;
    check_wall_height(scene)
}

fn check_step_count(scene: &Scene) -> Result<()> {
    let c = &scene.config;
    let horizon = c.fill_max_time + c.discharge_duration;
    let steps = horizon / scene.dt;
    if steps <= MAX_STEPS {
        return Ok(());
    }
    let (field, value) = match c.dt {
        TimeStep::Auto => (
            "time.dt_fraction",
            format!("{} (dt = {:.3e} s)", c.dt_fraction, scene.dt),
        ),
        TimeStep::Fixed(_) => ("time.dt", format!("{:.3e} s", scene.dt)),
    };
    Err(Error::config(
        field,
        value,
        format!(
            "a time step of at least {:.3e} s: the run may need (fill.max_time + \
             discharge.duration) / dt = {steps:.3e} steps, more than {MAX_STEPS:e}; dt \"auto\" \
             (0.2 of the Rayleigh time) is {:.3e} s",
            horizon / MAX_STEPS,
            0.2 * scene.rayleigh_time
        ),
    ))
}

/// The fill pours particles in from the top and waits for the bed to settle, which
/// takes at least the free fall from the top of the wall.
fn check_gravity(scene: &Scene) -> Result<()> {
    let c = &scene.config;
    let fall = (2.0 * scene.wall_height / c.gravity).sqrt();
    if fall < c.fill_max_time {
        return Ok(());
    }
    Err(Error::config(
        "time.gravity",
        format!("{} m/s^2", c.gravity),
        format!(
            "an acceleration (along -z) that lets the fill pour and settle within fill.max_time = \
             {} s: a fall from the top of the wall ({:.3} m) takes {fall:.3e} s at this gravity; \
             at least {:.3e} m/s^2 (9.81 on Earth)",
            c.fill_max_time,
            scene.wall_height,
            2.0 * scene.wall_height / (c.fill_max_time * c.fill_max_time)
        ),
    ))
}

/// Every particle must fit below the top of the wall: the last ones are inserted just
/// above the bed, which is never lower than at the densest random packing.
fn check_wall_height(scene: &Scene) -> Result<()> {
    let area = std::f64::consts::PI * scene.hopper_radius * scene.hopper_radius;
    let lowest_bed = scene.capacity as f64 * scene.shape.volume() / (DENSEST_RANDOM_PACKING * area);
    let needed = lowest_bed + 2.0 * scene.shape.bounding_radius();
    if scene.wall_height >= needed {
        return Ok(());
    }
    Err(Error::config(
        "hopper.wall_height",
        format!("{} m", scene.wall_height),
        format!(
            "a wall at least {needed:.4} m high: {} particles settle to a bed at least {lowest_bed:.4} m \
             high even at the densest random packing ({DENSEST_RANDOM_PACKING}), and the last \
             ones are inserted above it (or leave hopper.wall_height out for a wall that fits)",
            scene.capacity
        ),
    ))
}
