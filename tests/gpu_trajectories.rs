//! Whole runs of the GPU engine against the CPU reference: trajectories of a small ellipsoid
//! hopper, discharge and recycling, and bitwise determinism of repeated GPU runs.

mod common;
mod gpu_support;

use ellipdem::cpu::CpuEngine;
use ellipdem::engine::{Engine, Snapshot};
use ellipdem::gpu::{GpuEngine, GpuOptions};
use glam::{DQuat, DVec3};
use gpu_support::*;

fn max_position_gap(a: &Snapshot, b: &Snapshot) -> f64 {
    a.position
        .iter()
        .zip(&b.position)
        .map(|(x, y)| (*x - *y).length())
        .fold(0.0, f64::max)
}

fn max_velocity_gap(a: &Snapshot, b: &Snapshot) -> f64 {
    a.velocity
        .iter()
        .zip(&b.velocity)
        .map(|(x, y)| (*x - *y).length())
        .fold(0.0, f64::max)
}

/// 400 steps of 151 spheroids (3 mm, AR 0.5-2, 1 m/s random velocities, gravity) colliding with
/// each other, the side wall and the plate of a 4 cm hopper. The dynamics are chaotic: any
/// rounding grows, first ballistically (a velocity error that grows linearly by per-step rounding
/// integrates to a position error growing as n^2), then exponentially through collisions of
/// convex bodies. So the bound is not a fixed number but the growth of the same dynamics from the
/// same kind of error: a reference f64 run whose velocities and angular momenta are rounded to
/// f32 after every step (what the GPU stores) is run alongside, and at every 50 steps n
///   max_i |x_gpu - x_cpu| <= 8 E(n) + 1e-12 m,  E(n) = max over m <= n of max_i |x_ref - x_cpu|,
/// and the same for velocities: E is the reference's growth envelope (the largest gap, carried
/// by whichever particle collided last, fluctuates from one checkpoint to the next).
/// The factor 8 covers the GPU's further f32 rounding (forces, rotations: up to 8 eps of the
/// particle size in overlaps) at the same growth rate; measured ratios are about 2. A sign or
/// index error in any kernel gives errors of order one after a single collision.
#[test]
fn trajectories_of_a_small_hopper_grow_like_f32_rounding() {
    let Some(ctx) = context() else { return };
    let setup = small_hopper(3, 151, 0.02, 0.006, 1e7, 1.0);
    let mut cpu = CpuEngine::new(&setup).unwrap();
    let mut gpu = GpuEngine::new(&setup, ctx, GpuOptions::default()).unwrap();
    let mut reference = CpuEngine::new(&setup).unwrap();
    let (mut pair_contacts, mut wall_contacts) = (0, 0);
    let (mut envelope, mut velocity_envelope) = (0.0f64, 0.0f64);
    for block in 1..=8 {
        for _ in 0..50 {
            cpu.advance(1).unwrap();
            reference.advance(1).unwrap();
            let mut state = reference.state().clone();
            for v in state.velocity.iter_mut().chain(state.momentum.iter_mut()) {
                *v = v.as_vec3().as_dvec3();
            }
            reference.restore(state).unwrap();
            pair_contacts += cpu.solver_stats().pair_contacts;
            wall_contacts += cpu.solver_stats().wall_contacts;
        }
        gpu.advance(50).unwrap();
        let (a, b, r) = (
            cpu.snapshot().unwrap(),
            gpu.snapshot().unwrap(),
            reference.snapshot().unwrap(),
        );
        let (gap, ref_gap) = (max_position_gap(&a, &b), max_position_gap(&a, &r));
        let (vgap, ref_vgap) = (max_velocity_gap(&a, &b), max_velocity_gap(&a, &r));
        envelope = envelope.max(ref_gap);
        velocity_envelope = velocity_envelope.max(ref_vgap);
        eprintln!(
            "step {}: position gap {gap:.3e} m (f32-rounded reference {ref_gap:.3e}), velocity gap {vgap:.3e} m/s ({ref_vgap:.3e})",
            block * 50
        );
        assert!(
            gap <= 8.0 * envelope + 1e-12,
            "step {}: positions {gap:e} vs reference envelope {envelope:e}",
            block * 50
        );
        assert!(
            vgap <= 8.0 * velocity_envelope + 1e-9,
            "step {}: velocities {vgap:e} vs reference envelope {velocity_envelope:e}",
            block * 50
        );
        assert_eq!(a.active, b.active);
    }
    eprintln!("contact-steps seen: {pair_contacts} pair, {wall_contacts} wall");
    // Warm starts are carried by partner id: the GPU solves the same pairs (bounding spheres
    // overlap in both or neither, to f32 rounding), converges always, and cold-starts no more
    // often than the CPU (plus the few pairs whose warm start f32 Newton rejects).
    let (c, g) = (cpu.solver_stats(), gpu.solver_stats());
    eprintln!("solver: cpu {c:?}\n        gpu {g:?}");
    assert!(
        c.solves > 1000 && g.solves.abs_diff(c.solves) <= c.solves / 100,
        "solves {} vs {}",
        g.solves,
        c.solves
    );
    assert_eq!(g.not_converged, 0);
    assert!(
        g.cold_starts <= c.cold_starts + g.solves / 1000,
        "cold starts {} vs {}",
        g.cold_starts,
        c.cold_starts
    );
    assert!(
        g.mean_iterations() <= c.mean_iterations() + 1.0,
        "{} vs {} iterations",
        g.mean_iterations(),
        c.mean_iterations()
    );
    assert!(
        pair_contacts > 500 && wall_contacts > 100,
        "{pair_contacts} pair, {wall_contacts} wall contact-steps"
    );
}

/// Where the submits end changes nothing: the same 300 steps in submits of 256 + 44, of 7
/// steps each, and paced to 1 ms (lengths that follow the measured time, so that they differ
/// from run to run) give the same bits. Pacing by time is safe only because of this.
#[test]
fn submit_lengths_change_no_bit() {
    let Some(ctx) = context() else { return };
    let setup = small_hopper(7, 151, 0.02, 0.006, 1e7, 1.0);
    let run = |steps_per_submit, submit_target| {
        let options = GpuOptions {
            steps_per_submit,
            submit_target,
            ..Default::default()
        };
        let mut e = GpuEngine::new(&setup, ctx.clone(), options).unwrap();
        e.advance(300).unwrap();
        (
            e.snapshot().unwrap(),
            e.pair_loads().unwrap(),
            e.solver_stats(),
        )
    };
    let long = run(256, None);
    assert!(!long.1.is_empty(), "the run must have contacts");
    let short = run(7, None);
    let paced = run(256, Some(std::time::Duration::from_millis(1)));
    for (what, other) in [("7-step submits", &short), ("paced submits", &paced)] {
        assert_eq!(long.0, other.0, "snapshots, {what}");
        assert_eq!(long.1, other.1, "pair loads, {what}");
        assert_eq!(long.2, other.2, "solver statistics, {what}");
    }
}

/// Two GPU runs of the same scene are bitwise identical (positions, velocities, orientations,
/// angular velocities, contact loads, solver statistics), although the scatter into cells runs
/// with atomics in whatever order: the per-cell sort and the gathered sums fix every order.
#[test]
fn two_gpu_runs_are_bitwise_identical() {
    let Some(ctx) = context() else { return };
    let setup = small_hopper(5, 151, 0.02, 0.006, 1e7, 1.0);
    let run = || {
        let mut e = GpuEngine::new(
            &setup,
            ctx.clone(),
            GpuOptions {
                steps_per_submit: 64,
                ..Default::default()
            },
        )
        .unwrap();
        e.advance(300).unwrap();
        (
            e.snapshot().unwrap(),
            e.pair_loads().unwrap(),
            e.wall_loads().unwrap(),
            e.solver_stats(),
        )
    };
    let first = run();
    let second = run();
    assert!(!first.1.is_empty(), "the run must have contacts");
    assert_eq!(first.0, second.0, "snapshots");
    assert_eq!(first.1, second.1, "pair loads");
    assert_eq!(first.2, second.2, "wall loads");
    assert_eq!(first.3, second.3, "solver statistics");
}

/// Discharge and recycling: particles falling through the open orifice of a small hopper pass
/// the sink plane, are parked and reported with the step, as on the CPU; placed back above the
/// bed they are in play again with fresh histories and fall again.
#[test]
fn discharge_events_and_recycling_match_the_cpu() {
    let Some(ctx) = context() else { return };
    // 51 spheroids over a wide orifice (1.5 cm radius in a 2 cm hopper): most drop straight out.
    let mut setup = small_hopper(7, 51, 0.02, 0.015, 1e6, 0.0);
    setup.sink_height = Some(-0.001);
    // Room for the recycling spots (up to 0.07 m): above the box they would be parked as
    // escaped.
    setup.domain_max.z = 0.08;
    let mut cpu = CpuEngine::new(&setup).unwrap();
    let mut gpu = GpuEngine::new(&setup, ctx, GpuOptions::default()).unwrap();
    let steps = (0.035 / setup.dt) as u64;
    cpu.advance(steps).unwrap();
    gpu.advance(steps).unwrap();
    let (c, g) = (
        cpu.take_discharged().unwrap(),
        gpu.take_discharged().unwrap(),
    );
    assert!(c.len() > 5, "particles must discharge: {}", c.len());
    // The same particles, at nearly the same steps: after thousands of steps with collisions the
    // trajectories have separated as in trajectories_of_a_small_hopper_grow_like_f32_rounding
    // (micrometres here, a step or two of a falling particle's travel); 1% of the step count.
    let mut c_ids: Vec<u32> = c.iter().map(|d| d.particle).collect();
    let mut g_ids: Vec<u32> = g.iter().map(|d| d.particle).collect();
    c_ids.sort();
    g_ids.sort();
    assert_eq!(c_ids, g_ids, "discharged particles");
    for a in &c {
        let b = g.iter().find(|b| b.particle == a.particle).unwrap();
        assert!(
            a.step.abs_diff(b.step) <= 2 + a.step / 100,
            "particle {}: step {} vs {}",
            a.particle,
            a.step,
            b.step
        );
    }
    assert!(
        g.windows(2)
            .all(|w| (w[0].step, w[0].particle) < (w[1].step, w[1].particle)),
        "events in (step, particle) order"
    );
    assert!(
        gpu.take_discharged().unwrap().is_empty(),
        "events are taken once"
    );
    let snapshot = gpu.snapshot().unwrap();
    for d in &g {
        assert!(!snapshot.active[d.particle as usize]);
    }
    // Recycle them to the top, spread out, at rest.
    let spot = |k: usize| {
        DVec3::new(
            -0.012 + 0.006 * (k % 5) as f64,
            -0.012 + 0.006 * ((k / 5) % 5) as f64,
            0.06 + 0.006 * (k / 25) as f64,
        )
    };
    for (k, d) in g.iter().enumerate() {
        gpu.place(d.particle, spot(k), DQuat::IDENTITY).unwrap();
        cpu.place(d.particle, spot(k), DQuat::IDENTITY).unwrap();
    }
    let after = gpu.snapshot().unwrap();
    for d in &g {
        assert!(after.active[d.particle as usize]);
        assert_eq!(after.velocity[d.particle as usize], DVec3::ZERO);
    }
    gpu.advance(200).unwrap();
    cpu.advance(200).unwrap();
    let (a, b) = (cpu.snapshot().unwrap(), gpu.snapshot().unwrap());
    let fall = 0.5 * 9.81 * (200.0 * setup.dt).powi(2);
    for (k, d) in g.iter().enumerate() {
        let i = d.particle as usize;
        assert!(
            (b.position[i].z - (spot(k).z - fall)).abs() < 1e-3 * fall,
            "recycled particle {i} falls freely: {}",
            b.position[i].z
        );
        assert!(
            (a.position[i] - b.position[i]).length() < 1e-3 * fall,
            "recycled particle {i}: cpu {} gpu {}",
            a.position[i],
            b.position[i]
        );
    }
}
