//! Steps between neighbour-list builds allocate nothing (docs/ENGINES.md, "Contact
//! records"): counted by a global allocator around steps of a settled bed and of a
//! discharging hopper, on one thread and on two.

use ellipdem::bench::{bench_material, lattice_setup, BenchScene};
use ellipdem::cpu::CpuEngine;
use ellipdem::engine::Engine;
use ellipdem::shape::Ellipsoid;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

struct Counting;

static COUNTING: AtomicBool = AtomicBool::new(false);
static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, size: usize) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.realloc(ptr, layout, size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Allocations during `steps` steps after a warm-up, and whether the lists were
/// rebuilt meanwhile.
fn allocations_in_steps(engine: &mut CpuEngine, steps: u64) -> (u64, bool) {
    engine.set_record_loads(false);
    engine.advance(5).unwrap();
    let builds = engine.list_builds();
    ALLOCATIONS.store(0, Ordering::SeqCst);
    COUNTING.store(true, Ordering::SeqCst);
    let result = engine.advance(steps);
    COUNTING.store(false, Ordering::SeqCst);
    result.unwrap();
    (
        ALLOCATIONS.load(Ordering::SeqCst),
        engine.list_builds() != builds,
    )
}

#[test]
fn steps_without_a_rebuild_do_not_allocate() {
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            for (shape, scene) in [
                (Ellipsoid::sphere(0.0025), BenchScene::Bed),
                (Ellipsoid::spheroid(0.005, 2.0), BenchScene::Bed),
                (Ellipsoid::sphere(0.0025), BenchScene::Discharge),
            ] {
                let setup = lattice_setup(shape, 2000, scene, &bench_material());
                let mut engine = CpuEngine::new(&setup).unwrap();
                let (count, rebuilt) = allocations_in_steps(&mut engine, 30);
                assert!(
                    !rebuilt,
                    "{scene:?}: the lists were rebuilt during the count"
                );
                assert_eq!(
                    count, 0,
                    "{threads} threads, {scene:?} {shape:?}: {count} allocations"
                );
            }
        });
    }
}
