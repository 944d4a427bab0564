//! A planning step allocates nothing once the planner's buffers have their size (a counting
//! global allocator, so this is its own test binary). Toy dynamics, value and actor that allocate
//! nothing themselves, so every allocation counted would be the planner's. Only this thread's
//! allocations are counted (the test harness allocates on its own threads meanwhile).

#[path = "it/common/mod.rs"]
mod common;
use common::plan as plan_common;

use loop_envs::NeverTerminal;
use loop_nn::{Device, TanhGaussian, TwinQ};
use loop_rl::config::{ModelConfig, PlannerConfig, PlannerKind};
use loop_rl::model::{DynamicsModel, ModelDynamics};
use loop_rl::plan::{
    ActorWorkspace, CriticValue, CriticWorkspace, DeterministicActor, PlanInputs, Planner,
};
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
                .act(PlanInputs {
                    obs: &obs,
                    explore,
                    dynamics: &mut dynamics,
                    value: &mut value,
                    actor: &mut actor,
                    task: &NeverTerminal,
                    rng: &mut rng,
                })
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

/// LOOP-SAC's planning path: the real ensemble through `ModelDynamics`, the twin critic and the
/// actor through their adapters. Our code allocates nothing when warm; the `gemm` crate allocates
/// its packing buffer inside each large matrix product (gemm-common 0.19, `MemBuffer::new` per
/// call), a fixed count per planning call. So: the count is the same every call and does not grow
/// with the number of candidates (an allocation per row or candidate would).
#[test]
fn planning_through_the_real_networks_allocates_per_matmul_not_per_row() {
    let (o, a) = (5, 2);
    let model_cfg = ModelConfig {
        hidden: vec![64, 64],
        weight_decay: vec![0.0; 3],
        ..ModelConfig::default()
    };
    let mut init = Pcg64::seed_from_u64(0);
    let model = DynamicsModel::new(&model_cfg, o, a, &mut init).unwrap();
    let (low, high) = (vec![-1.0f32; a], vec![1.0f32; a]);
    let critic = TwinQ::new(o + a, &[64, 64], &Device::Cpu, &mut init).unwrap();
    let actor = TanhGaussian::new(o, &[64, 64], &low, &high, &Device::Cpu, &mut init).unwrap();
    let obs = [0.1f32, -0.2, 0.3, 0.0, 0.5];
    let mut steady = Vec::new();
    // One worker thread, so that every allocation of the call happens on the counted thread.
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    for population in [100, 300] {
        let cfg = PlannerConfig {
            population,
            ..PlannerConfig::default()
        };
        let mut planner = Planner::new(&cfg, 0.99, o, &low, &high).unwrap();
        let mut ws = model.workspace(0);
        let (mut cws, mut aws) = (CriticWorkspace::default(), ActorWorkspace::default());
        let mut rng = Pcg64::seed_from_u64(1);
        let counts: Vec<usize> = pool.install(|| {
            [true, true, false, true]
                .into_iter()
                .map(|explore| {
                    let before = allocs();
                    planner
                        .act(PlanInputs {
                            obs: &obs,
                            explore,
                            dynamics: &mut ModelDynamics::new(&model, true, &mut ws).unwrap(),
                            value: &mut CriticValue {
                                net: &critic,
                                ws: &mut cws,
                            },
                            actor: &mut DeterministicActor {
                                net: &actor,
                                low: &low,
                                high: &high,
                                ws: &mut aws,
                            },
                            task: &NeverTerminal,
                            rng: &mut rng,
                        })
                        .unwrap();
                    allocs() - before
                })
                .collect()
        });
        let warm = counts[1];
        assert!(
            counts[1..].iter().all(|&c| c.abs_diff(warm) <= 2),
            "N {population}: allocations per planning step vary: {counts:?}"
        );
        steady.push(warm);
    }
    assert!(
        steady[0].abs_diff(steady[1]) <= 2,
        "allocations grow with the candidates: {steady:?} for N = 100, 300"
    );
}
