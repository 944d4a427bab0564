//! safeARC (spec §2.7, Algorithm 4) on toy problems: the scorer's rolled-out cost, the planner
//! keeping out of a hazard that the reward leads into, and its fallback to minimising cost when
//! too few candidates are safe.

use crate::common::plan::{ConstActor, Constant, Linear, Quadratic};
use loop_envs::TaskFns;
use loop_rl::config::{PlannerConfig, SafeConfig, TerminalQ};
use loop_rl::plan::{CostRollout, PlanInputs, Planner, Scorer};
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
        include_current: false,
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
        include_current: false,
    }));
    score_two(&mut scorer, &cand);
    assert!(
        (scorer.worst_cost()[0] - 2.8).abs() < 1e-5,
        "{}",
        scorer.worst_cost()[0]
    );
    // Algorithm 4 (the default): the current state s0 = 0.5 counts first, the predicted states
    // one discount later: 2·(0.5 + 0.9·0.6 + 0.81·0.8) and 2·0.5.
    scorer.set_cost(Some(CostRollout {
        scale: 2.0,
        discounted: true,
        include_current: true,
    }));
    score_two(&mut scorer, &cand);
    let worst = scorer.worst_cost();
    assert!((worst[0] - 3.376).abs() < 1e-5, "{}", worst[0]);
    assert!((worst[1] - 1.0).abs() < 1e-6, "{}", worst[1]);
    scorer.set_cost(Some(CostRollout {
        scale: 2.0,
        discounted: false,
        include_current: true,
    }));
    score_two(&mut scorer, &cand);
    assert!((scorer.worst_cost()[0] - 3.8).abs() < 1e-5);
    // Without a cost the scorer keeps no costs.
    let mut plain = Scorer::new(1, 1, 3, 2);
    score_two(&mut plain, &cand);
    assert!(plain.worst_cost().is_empty());
}

fn plan(safe: Option<SafeConfig>, s0: f32, task: &dyn TaskFns, seed: u64) -> (f32, Planner) {
    plan_with(safe, s0, task, seed, false)
}

/// One planning step from `s0` (`explore`: the training rule for the executed action).
fn plan_with(
    safe: Option<SafeConfig>,
    s0: f32,
    task: &dyn TaskFns,
    seed: u64,
    explore: bool,
) -> (f32, Planner) {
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
        .act(PlanInputs {
            obs: &[s0],
            explore,
            dynamics: &mut dynamics,
            value: &mut value,
            actor: &mut ConstActor(vec![-1.0]),
            task,
            rng: &mut rng,
        })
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

/// Issue 20 item 3: Algorithm 4 counts the current state's cost. Standing inside a hazard whose
/// cost already exceeds d0, no candidate is safe and safeARC minimises cost; counting only the
/// predicted states (the old rule), the candidates that step out at once are safe.
#[test]
fn the_current_state_cost_counts_by_default() {
    let hazard = Hazard {
        radius: 0.6,
        graded: true,
    };
    // s0 = 0.55: depth 0.05, scaled cost 0.5 > d0 = 0.3.
    let safe = SafeConfig {
        cost_threshold: 0.3,
        min_safe: 10,
        cost_scale: 10.0,
        ..SafeConfig::default()
    };
    assert!(
        safe.cost_includes_current_state,
        "Algorithm 4 is the default"
    );
    let old_rule = SafeConfig {
        cost_includes_current_state: false,
        ..safe.clone()
    };
    for seed in 0..3 {
        let (_, planner) = plan(Some(safe.clone()), 0.55, &hazard, seed);
        let stats = planner.stats();
        assert!(stats.cost_fallback, "seed {seed}: {stats:?}");
        assert_eq!(stats.safe_candidates, 0, "seed {seed}");
        assert!(stats.planned_cost >= 0.5 - 1e-6, "seed {seed}: {stats:?}");
        let (a, planner) = plan(Some(old_rule.clone()), 0.55, &hazard, seed);
        let stats = planner.stats();
        assert!(!stats.cost_fallback, "seed {seed}: {stats:?}");
        assert!(
            0.55 + a >= 0.6,
            "seed {seed}: steps out of the hazard, got {a}"
        );
    }
}

/// Issue 20 item 2: Algorithm 4 outputs μ_T, so by default safeARC executes the mean's first
/// action in training too (the same action as in evaluation, from the same noise);
/// `safe.train_action = "sample"` executes a candidate drawn by weight.
#[test]
fn safe_arc_executes_the_mean_in_training_by_default() {
    let hazard = Hazard {
        radius: 0.3,
        graded: false,
    };
    let safe = SafeConfig {
        cost_threshold: 0.5,
        cost_scale: 1.0,
        ..SafeConfig::default()
    };
    assert_eq!(safe.train_action, loop_rl::config::TrainAction::Mean);
    let sampled = SafeConfig {
        train_action: loop_rl::config::TrainAction::Sample,
        ..safe.clone()
    };
    let mut differs = 0;
    for seed in 0..5 {
        let (eval, _) = plan_with(Some(safe.clone()), 1.0, &hazard, seed, false);
        let (train, planner) = plan_with(Some(safe.clone()), 1.0, &hazard, seed, true);
        assert_eq!(eval, train, "seed {seed}");
        assert_eq!(
            planner.solution()[0],
            train,
            "the mean is the next warm start"
        );
        let (drawn, _) = plan_with(Some(sampled.clone()), 1.0, &hazard, seed, true);
        differs += usize::from(drawn != eval);
    }
    assert!(
        differs >= 4,
        "a weight-sampled candidate is not the mean ({differs} of 5)"
    );
}

/// Issue 20 item 4: the authors' adaptive iterations stop after iteration 6 once at least m
/// candidates are safe, and run all `planner.iterations` while too few are; the default runs
/// them all every step.
#[test]
fn adaptive_iterations_stop_once_enough_candidates_are_safe() {
    let far = Hazard {
        radius: 0.0,
        graded: false,
    };
    let everywhere = Hazard {
        radius: 100.0,
        graded: true,
    };
    let adaptive = SafeConfig {
        adaptive_iterations: true,
        ..SafeConfig::default()
    };
    for seed in 0..3 {
        let (_, p) = plan(Some(adaptive.clone()), 1.0, &far, seed);
        assert_eq!(p.stats().iterations, 6, "all safe: stops after iteration 6");
        let (_, p) = plan(Some(adaptive.clone()), 1.0, &everywhere, seed);
        assert_eq!(
            p.stats().iterations,
            8,
            "none safe: the cap, planner.iterations"
        );
        let (_, p) = plan(Some(SafeConfig::default()), 1.0, &far, seed);
        assert_eq!(p.stats().iterations, 8, "fixed iterations by default");
    }
    // The first five iterations are the same either way (the variance restarts after the 5th).
    let (a, _) = plan(Some(adaptive), 1.0, &far, 0);
    let (b, _) = plan(Some(SafeConfig::default()), 1.0, &far, 0);
    assert_ne!(
        a, b,
        "iterations 6-8 and the variance restart change the plan"
    );
}
