//! A planning step allocates nothing once the planner's buffers have their size (a counting
//! global allocator, so this is its own test binary). Toy dynamics, value and actor that allocate
//! nothing themselves, so every allocation counted would be the planner's. Only this thread's
//! allocations are counted (the test harness allocates on its own threads meanwhile).

mod plan_common;

use loop_envs::NeverTerminal;
use loop_rl::config::{PlannerConfig, PlannerKind};
use loop_rl::plan::Planner;
use plan_common::{GainActor, Linear, Quadratic};
use rand::SeedableRng;
use rand_pcg::Pcg64;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;
thread_local! {
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
}
fn count() {
    let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
}
fn allocs() -> usize {
    ALLOCS.with(|c| c.get())
}
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(p, l, n) }
    }
}
#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn planning_allocates_nothing_when_warm() {
    for (kind, shared) in [
        (PlannerKind::Arc, false),
        (PlannerKind::Arc, true),
        (PlannerKind::Cem, false),
        (PlannerKind::Mppi, true),
    ] {
        let cfg = PlannerConfig {
            kind,
            ..PlannerConfig::default()
        };
        let mut planner = Planner::new(&cfg, 0.99, 2, &[-1.0, -1.0], &[1.0, 1.0]).unwrap();
        let mut dynamics = Linear::new(2, 5, 0.1, 1.0);
        dynamics.shared = shared;
        let mut value = Quadratic {
            target: vec![0.0, 0.0],
            scale: 1.0,
        };
        let mut actor = GainActor(1.0);
        let mut rng = Pcg64::seed_from_u64(0);
        let obs = [0.5f32, -0.3];
        planner.reserve(5);
        let mut counts = Vec::with_capacity(4);
        for explore in [true, false, true, true] {
            let before = allocs();
            planner
                .act(
                    &obs,
                    explore,
                    &mut dynamics,
                    &mut value,
                    &mut actor,
                    &NeverTerminal,
                    &mut rng,
                )
                .unwrap();
            counts.push(allocs() - before);
        }
        assert_eq!(
            counts,
            [0, 0, 0, 0],
            "{kind:?} (shared first step: {shared}): allocations per planning step"
        );
    }
}
