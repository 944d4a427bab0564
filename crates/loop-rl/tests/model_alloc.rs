//! The planner's prediction call allocates nothing of its own once its workspace is warm (a
//! counting global allocator, so this is its own test binary). Small untrained ensemble
//! (4 members, 3 elites, 2 × 64): allocation does not depend on the weights.
//!
//! The one allocation left is inside the `gemm` crate (0.19), which heap-allocates its packing
//! scratch in every matmul call (at most 2 blocks) and gives callers no way to provide it; loop-nn's
//! own inference test bounds it the same way: 2 per matmul, matmuls = layers × members × row
//! chunks (at most one chunk per thread).

#[path = "it/common/mod.rs"]
mod common;
use common::model as model_common;

use loop_rl::model::{DynamicsModel, Members};
use model_common::small_config;
use rand::SeedableRng;
use rand_pcg::Pcg64;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.realloc(p, l, n) }
    }
}
#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn step_allocates_nothing_when_warm() {
    let cfg = small_config();
    let (od, ad) = (17, 6);
    let model = DynamicsModel::new(&cfg, od, ad, &mut Pcg64::seed_from_u64(0)).unwrap();
    let k = model.num_elites();
    let rows = 400;
    let obs: Vec<f32> = (0..k * rows * od).map(|i| (i % 13) as f32 * 0.1).collect();
    let act: Vec<f32> = (0..k * rows * ad)
        .map(|i| (i % 7) as f32 * 0.1 - 0.3)
        .collect();
    let mut next = vec![0f32; obs.len()];
    let mut rew = vec![0f32; k * rows];
    let mut rng = Pcg64::seed_from_u64(1);
    let mut ws = model.workspace(rows);
    // Warm up (rayon's pool and gemm's per-thread scratch start on first use).
    for _ in 0..3 {
        model
            .step(
                &obs,
                &act,
                rows,
                &mut rng,
                &mut next,
                Some(&mut rew),
                &mut ws,
            )
            .unwrap();
    }
    let before = ALLOCS.load(Ordering::Relaxed);
    for _ in 0..10 {
        model
            .step(
                &obs,
                &act,
                rows,
                &mut rng,
                &mut next,
                Some(&mut rew),
                &mut ws,
            )
            .unwrap();
        model
            .step_mean(
                Members::Elites,
                &obs,
                &act,
                rows,
                &mut next,
                Some(&mut rew),
                &mut ws,
            )
            .unwrap();
    }
    let allocs = ALLOCS.load(Ordering::Relaxed) - before;
    let calls = 20;
    let matmuls_per_call = 3 * k * rayon::current_num_threads();
    eprintln!("{allocs} allocations in {calls} warm calls ({matmuls_per_call} matmuls per call)");
    assert!(
        allocs <= calls * 2 * matmuls_per_call,
        "the warm prediction path allocated {allocs} times in {calls} calls"
    );
    assert!(next.iter().all(|v| v.is_finite()) && rew.iter().all(|v| v.is_finite()));
}
