//! safeARC (spec §2.7, Algorithm 4) on toy problems: the scorer's rolled-out cost, the planner
//! keeping out of a hazard that the reward leads into, and its fallback to minimising cost when
//! too few candidates are safe.

mod plan_common;

use loop_envs::TaskFns;
use loop_rl::config::{PlannerConfig, SafeConfig, TerminalQ};
use loop_rl::plan::{CostRollout, Planner, Scorer};
use plan_common::{ConstActor, Constant, Linear, Quadratic};
use rand::SeedableRng;
use rand_pcg::Pcg64;

/// Cost `s[0]` itself (for exact sums), never terminal.
struct Identity;
impl TaskFns for Identity {
    fn cost(&self, obs: &[f32], out: &mut [f32]) {
        out.copy_from_slice(obs);
    }
}

/// A hazard `|s| < radius` around the origin: cost 1 inside (`graded`: radius − |s|).
struct Hazard {
    radius: f32,
    graded: bool,
}
impl TaskFns for Hazard {
    fn cost(&self, obs: &[f32], out: &mut [f32]) {
        for (c, s) in out.iter_mut().zip(obs) {
            let depth = self.radius - s.abs();
            *c = if depth <= 0.0 {
                0.0
            } else if self.graded {
                depth
            } else {
                1.0
            };
        }
    }
}

/// Scores two candidates `[C = 2, H = 3, A = 1]` from s0 = 0.5 with s' = s + a, no reward, a zero
/// terminal value, γ = 0.9 and the cost `s` itself.
fn score_two(scorer: &mut Scorer, cand: &[f32]) {
    let mut out = [0.0f64; 2];
    scorer
        .score(
            &[0.5],
            cand,
            2,
            &mut Linear::new(1, 3, 0.0, 0.0),
            &mut Constant(0.0),
            TerminalQ::Q1,
            &Identity,
            0.9,
            0.0,
            &mut Pcg64::seed_from_u64(0),
            &mut out,
        )
        .unwrap();
}

#[test]
fn scorer_sums_the_discounted_scaled_cost_of_the_predicted_states() {
    // H = 3 with a terminal value: the states s1, s2 are predicted and cost.
    let mut scorer = Scorer::new(1, 1, 3, 2);
    scorer.set_cost(Some(CostRollout {
        scale: 2.0,
        discounted: true,
    }));
    let cand = [0.1f32, 0.2, 0.3, -0.5, 0.0, 0.0];
    score_two(&mut scorer, &cand);
    let worst = scorer.worst_cost();
    assert_eq!(worst.len(), 2);
    // 2·(0.6 + 0.9·0.8) and 2·(0.0 + 0.9·0.0).
    assert!((worst[0] - 2.64).abs() < 1e-5, "{}", worst[0]);
    assert!(worst[1].abs() < 1e-6, "{}", worst[1]);
    // Undiscounted (the authors' code): 2·(0.6 + 0.8).
    scorer.set_cost(Some(CostRollout {
        scale: 2.0,
        discounted: false,
    }));
    score_two(&mut scorer, &cand);
    assert!(
        (scorer.worst_cost()[0] - 2.8).abs() < 1e-5,
        "{}",
        scorer.worst_cost()[0]
    );
    // Without a cost the scorer keeps no costs.
    let mut plain = Scorer::new(1, 1, 3, 2);
    score_two(&mut plain, &cand);
    assert!(plain.worst_cost().is_empty());
}

fn plan(safe: Option<SafeConfig>, s0: f32, task: &dyn TaskFns, seed: u64) -> (f32, Planner) {
    let cfg = PlannerConfig {
        horizon: 4,
        iterations: 8,
        ..PlannerConfig::default()
    };
    let mut planner = Planner::new(&cfg, 0.99, 1, &[-1.0], &[1.0]).unwrap();
    planner.set_safety(safe).unwrap();
    // The reward and the terminal value pull towards the origin (steeply, so that η = 1 weights
    // are sharp).
    let mut dynamics = Linear::new(1, 3, 0.0, 10.0);
    let mut value = Quadratic {
        target: vec![0.0],
        scale: 10.0,
    };
    let mut rng = Pcg64::seed_from_u64(seed);
    let a = planner
        .act(
            &[s0],
            false,
            &mut dynamics,
            &mut value,
            &mut ConstActor(vec![-1.0]),
            task,
            &mut rng,
        )
        .unwrap()[0];
    (a, planner)
}

#[test]
fn safe_arc_stops_short_of_a_hazard_that_the_reward_leads_into() {
    let hazard = Hazard {
        radius: 0.3,
        graded: false,
    };
    let safe = SafeConfig {
        cost_threshold: 0.5,
        min_safe: 10,
        cost_scale: 1.0,
        ..SafeConfig::default()
    };
    for seed in 0..5 {
        // Unconstrained, ARC goes straight for the origin, through the hazard.
        let (a, _) = plan(None, 1.0, &hazard, seed);
        assert!(
            1.0 + a < 0.3,
            "seed {seed}: unconstrained next state {}",
            1.0 + a
        );
        // Constrained, it approaches the hazard's edge but stays out.
        let (a, planner) = plan(Some(safe.clone()), 1.0, &hazard, seed);
        let next = 1.0 + a;
        assert!(
            (0.3..0.6).contains(&next),
            "seed {seed}: safe next state {next}"
        );
        let stats = planner.stats();
        assert!(!stats.cost_fallback, "seed {seed}");
        assert!(stats.safe_candidates >= 10, "seed {seed}: {stats:?}");
        assert!(stats.planned_cost < 0.5, "seed {seed}: {stats:?}");
    }
}

#[test]
fn with_too_few_safe_candidates_safe_arc_minimises_cost() {
    // Inside a wide graded hazard no candidate can be safe: leave it as fast as possible.
    let hazard = Hazard {
        radius: 5.0,
        graded: true,
    };
    let safe = SafeConfig {
        cost_threshold: 0.2,
        min_safe: 10,
        cost_scale: 10.0,
        ..SafeConfig::default()
    };
    for seed in 0..5 {
        let (a, planner) = plan(Some(safe.clone()), 0.5, &hazard, seed);
        let stats = planner.stats();
        assert!(stats.cost_fallback, "seed {seed}: {stats:?}");
        assert_eq!(stats.safe_candidates, 0);
        // Away from the origin, against the reward: +1 is the fastest way out from s0 = 0.5.
        assert!(a > 0.8, "seed {seed}: first action {a}");
    }
}

#[test]
fn invalid_safety_settings_are_errors() {
    let mut planner = Planner::new(&PlannerConfig::default(), 0.99, 1, &[-1.0], &[1.0]).unwrap();
    for bad in [
        SafeConfig {
            min_safe: 0,
            ..SafeConfig::default()
        },
        SafeConfig {
            min_safe: 1000,
            ..SafeConfig::default()
        },
        SafeConfig {
            cost_scale: 0.0,
            ..SafeConfig::default()
        },
        SafeConfig {
            cost_threshold: f64::NAN,
            ..SafeConfig::default()
        },
    ] {
        let msg = planner.set_safety(Some(bad)).unwrap_err().to_string();
        assert!(msg.contains("safe"), "{msg}");
    }
    let mut cem = Planner::new(
        &PlannerConfig {
            kind: loop_rl::config::PlannerKind::Cem,
            ..PlannerConfig::default()
        },
        0.99,
        1,
        &[-1.0],
        &[1.0],
    )
    .unwrap();
    assert!(cem.set_safety(Some(SafeConfig::default())).is_err());
}
