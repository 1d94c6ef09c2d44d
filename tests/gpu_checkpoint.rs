//! Checkpoints of the GPU engine (Engine::save_state / load_state): a GPU state comes back bit
//! for bit and the resumed run continues as the uninterrupted one; a CPU state loads into the GPU
//! with every history kept (to f32 rounding) and the contact law then uses them.

mod common;
mod gpu_support;

use ellipdem::bench::{bench_setup, BenchScene, BenchShape};
use ellipdem::cpu::CpuEngine;
use ellipdem::engine::{Engine, EngineSetup, EngineState, ParticleInit, Wall};
use ellipdem::gpu::{GpuEngine, GpuOptions};
use glam::{DQuat, DVec3};
use gpu_support::*;

/// The bench's BCC bed of 301 upright spheroids (bench::lattice_setup) with the cylinder drawn in
/// to 5% of the smallest semi-axis inside the outermost particles' horizontal extent, so they
/// press on it (Newton contacts with warm starts), and an orifice 0.3 mm wider than the bottom
/// ring of particles, so the ring settles onto its rim while the middle of the bed sinks through:
/// pair, side-wall and rim histories.
fn walled_bed(shape: BenchShape) -> EngineSetup {
    let mut setup = bench_setup(shape, 301, BenchScene::Bed, 7);
    let axes = setup.particles[0].shape.semi_axes;
    let bottom = setup.particles[0].position.z;
    let radial = |p: &ParticleInit| p.position.truncate().length();
    let ring = setup
        .particles
        .iter()
        .filter(|p| p.position.z < bottom + 1e-9)
        .map(radial)
        .fold(0.0, f64::max);
    let outer = setup.particles.iter().map(radial).fold(0.0, f64::max) + axes.x.max(axes.y);
    for spec in setup.walls.iter_mut() {
        match &mut spec.wall {
            Wall::Cylinder(c) => c.radius = outer - 0.05 * axes.min_element(),
            Wall::Plate(p) => p.orifice_radius = ring + 3e-4,
            Wall::Plane(_) => {}
        }
    }
    setup
}

/// A GPU state saved mid-run (with a particle just re-placed, whose stale histories the save must
/// drop) loads into a fresh engine, saves back identical, and both engines then run on to the
/// same bits: f32 values widen to f64 and narrow back exactly, positions split back into the
/// same quanta, histories are matched by partner id and wall slot, not by list position.
#[test]
fn gpu_state_round_trips_and_resumes_bit_for_bit() {
    let Some(ctx) = context() else { return };
    let setup = walled_bed(BenchShape::OblateAr05);
    let options = GpuOptions {
        steps_per_submit: 64,
        ..Default::default()
    };
    let mut a = GpuEngine::new(&setup, ctx.clone(), options).unwrap();
    a.advance(200).unwrap();
    // Particle 7 is in the bottom layer; two bounding radii above the highest centre is free.
    a.place(7, DVec3::new(0.0, 0.0, setup.domain_max.z), DQuat::IDENTITY)
        .unwrap();
    let saved = a.save_state().unwrap();
    eprintln!(
        "saved: {} pair, {} wall histories",
        saved.pair_history.iter().map(Vec::len).sum::<usize>(),
        saved.wall_history.iter().map(Vec::len).sum::<usize>()
    );
    assert!(
        saved.pair_history.iter().map(Vec::len).sum::<usize>() > 50
            && saved.wall_history.iter().map(Vec::len).sum::<usize>() > 20,
        "the state must carry histories"
    );
    assert!(
        saved.pair_history[7].is_empty()
            && saved.wall_history[7].is_empty()
            && saved.pair_history.iter().flatten().all(|h| h.partner != 7),
        "a placed particle has no history"
    );
    // Through JSON, as run.rs writes checkpoints.
    let text = serde_json::to_string(&saved).unwrap();
    let restored: EngineState = serde_json::from_str(&text).unwrap();
    let mut b = GpuEngine::new(&setup, ctx, options).unwrap();
    b.load_state(restored).unwrap();
    assert_eq!(b.save_state().unwrap(), saved, "the state round-trips");
    a.advance(150).unwrap();
    b.advance(150).unwrap();
    assert_eq!(b.step_count(), 350);
    assert_eq!(a.snapshot().unwrap(), b.snapshot().unwrap(), "snapshots");
    assert_eq!(a.pair_loads().unwrap(), b.pair_loads().unwrap());
    assert_eq!(a.wall_loads().unwrap(), b.wall_loads().unwrap());
    assert_eq!(a.solver_stats(), b.solver_stats());
}

/// A CPU state (pair and wall histories with warm starts) loads into the GPU engine; saving it
/// back gives the same state to the GPU's representation: positions to the remainder's rounding
/// (ulp of half a quantum, < 1e-13 m here), everything else to f32 rounding (6e-8 relative per
/// component, 1.2e-7 taken), wall contact points to f32 rounding of their offset from the grid
/// origin (the GPU stores them so).
/// One step later the GPU's contact forces are the CPU's within 1e-2 of the largest force: the
/// f32 bound of tests/gpu_kernels.rs, 12 eps size/delta relative, is 1e-2 at the lightest
/// overlaps that matter here (1e-6 m on 8 mm particles); measured 4e-4. Loading the same state
/// without its tangential and wall histories instead misses the tangential springs (mu = 0.4 of
/// the normal forces) and the cylinder warm starts: more than 0.1 (measured 3).
/// So the histories are carried and used.
#[test]
fn cpu_state_loads_into_the_gpu_with_its_histories() {
    let Some(ctx) = context() else { return };
    let setup = walled_bed(BenchShape::ProlateAr2);
    let mut cpu = CpuEngine::new(&setup).unwrap();
    cpu.advance(200).unwrap();
    let state = cpu.save_state().unwrap();
    let mut gpu = GpuEngine::new(&setup, ctx.clone(), GpuOptions::default()).unwrap();
    gpu.load_state(state.clone()).unwrap();
    let back = gpu.save_state().unwrap();
    let origin = gpu.grid().origin;
    let f32_close = |a: DVec3, b: DVec3| (a - b).length() <= 1.2e-7 * a.length().max(1e-30);
    assert_eq!(back.step, state.step);
    assert_eq!(back.active, state.active);
    assert_eq!(back.walls, state.walls);
    assert_eq!(back.stats, state.stats);
    for i in 0..state.position.len() {
        assert!((back.position[i] - state.position[i]).length() < 1e-13);
        assert!(
            f32_close(state.velocity[i], back.velocity[i]),
            "velocity {i}"
        );
        assert!(
            f32_close(state.momentum[i], back.momentum[i]),
            "momentum {i}"
        );
        assert!(f32_close(state.force[i], back.force[i]), "force {i}");
        let (p, q) = (&state.pair_history[i], &back.pair_history[i]);
        assert_eq!(
            p.iter().map(|h| h.partner).collect::<Vec<_>>(),
            q.iter().map(|h| h.partner).collect::<Vec<_>>(),
            "pair partners of {i}"
        );
        for (h, g) in p.iter().zip(q) {
            assert!(f32_close(h.tangential, g.tangential), "pair history {i}");
            assert_eq!(h.warm.is_some(), g.warm.is_some());
            if let (Some(w), Some(v)) = (h.warm, g.warm) {
                assert!(f32_close(w.i.body_offset, v.i.body_offset));
                assert!(f32_close(w.j.body_offset, v.j.body_offset));
            }
        }
        let (p, q) = (&state.wall_history[i], &back.wall_history[i]);
        assert_eq!(p.len(), q.len(), "wall histories of {i}");
        for (h, g) in p.iter().zip(q) {
            assert_eq!(h.wall, g.wall);
            // f32 rounding of the offset from the grid origin: 2^-24 relative per component.
            let bound = 3f64.sqrt() * 2f64.powi(-24) * (h.point - origin).length();
            assert!(
                (h.point - g.point).length() <= bound,
                "wall point {i}: {:e} (bound {bound:e})",
                (h.point - g.point).length()
            );
            assert!(f32_close(h.tangential, g.tangential), "wall history {i}");
            assert_eq!(h.warm.is_some(), g.warm.is_some());
        }
    }
    let histories = state.pair_history.iter().map(Vec::len).sum::<usize>();
    let walls = state.wall_history.iter().map(Vec::len).sum::<usize>();
    eprintln!("cpu state: {histories} pair, {walls} wall histories");
    assert!(
        histories > 50 && walls > 20,
        "{histories} pair, {walls} wall histories"
    );

    // The next step uses them.
    let force_gap = |gpu: &mut GpuEngine, cpu: &CpuEngine| {
        let (force, _) = gpu.contact_forces().unwrap();
        let n = force.len();
        let largest = (0..n)
            .map(|i| cpu.contact_force_on(i).length())
            .fold(0.0, f64::max);
        let gap = (0..n)
            .map(|i| (force[i] - cpu.contact_force_on(i)).length())
            .fold(0.0, f64::max);
        gap / largest
    };
    let mut cpu_next = CpuEngine::new(&setup).unwrap();
    cpu_next.load_state(state.clone()).unwrap();
    cpu_next.advance(1).unwrap();
    gpu.advance(1).unwrap();
    let kept = force_gap(&mut gpu, &cpu_next);
    let mut forgetful = state.clone();
    for list in forgetful.pair_history.iter_mut() {
        for h in list.iter_mut() {
            h.tangential = DVec3::ZERO;
        }
    }
    for list in forgetful.wall_history.iter_mut() {
        list.clear();
    }
    let mut gpu_forgetful = GpuEngine::new(&setup, ctx, GpuOptions::default()).unwrap();
    gpu_forgetful.load_state(forgetful).unwrap();
    gpu_forgetful.advance(1).unwrap();
    let dropped = force_gap(&mut gpu_forgetful, &cpu_next);
    eprintln!("force gap after one step: {kept:.2e} with histories, {dropped:.2e} without");
    assert!(kept < 1e-2, "{kept:e}");
    assert!(dropped > 0.1, "{dropped:e}");
}
