//! ARC, CEM and MPPI on toy problems with known optima, and the scorer's exact arithmetic.

use crate::common::plan::{ConstActor, Constant, GainActor, Linear, Quadratic};
use loop_envs::{NeverTerminal, TaskFns};
use loop_rl::config::{PlannerConfig, PlannerKind, TerminalQ, TrainAction};
use loop_rl::plan::{PlanInputs, Planner, Scorer, ZeroValue};
use rand::SeedableRng;
use rand_pcg::Pcg64;

const S0: [f32; 2] = [0.5, -0.3];
const LOW: [f32; 2] = [-1.0, -1.0];
const HIGH: [f32; 2] = [1.0, 1.0];

fn cfg(kind: PlannerKind) -> PlannerConfig {
    PlannerConfig {
        kind,
        // The elites these convergence bounds were measured with (the default is now the
        // authors' 20, which converges more slowly in 5 iterations).
        cem_elites: 10,
        ..PlannerConfig::default()
    }
}

/// Linear dynamics s' = s + a, reward −scale·|s'|², terminal value −scale·|s + a|²: from S0 the
/// best first action is −S0 (reach the origin at once and stay there).
fn lq_first_action(c: &PlannerConfig, seed: u64, scale: f32) -> Vec<f32> {
    let mut planner = Planner::new(c, 0.99, 2, &LOW, &HIGH).unwrap();
    let mut dynamics = Linear::new(2, 3, 0.0, scale);
    let mut value = Quadratic {
        target: vec![0.0, 0.0],
        scale,
    };
    // A poor actor: ARC must still find the optimum.
    let mut actor = ConstActor(vec![0.9, 0.9]);
    let mut rng = Pcg64::seed_from_u64(seed);
    planner
        .act(PlanInputs {
            obs: &S0,
            explore: false,
            dynamics: &mut dynamics,
            value: &mut value,
            actor: &mut actor,
            task: &NeverTerminal,
            rng: &mut rng,
        })
        .unwrap()
        .to_vec()
}

/// The largest error of the first action over 10 seeds, with the spec's defaults (one call,
/// 5 iterations, starting from μ = 0, σ = 0.5: the prior's error is 0.5).
fn worst_lq_error(kind: PlannerKind, scale: f32) -> f32 {
    (0..10)
        .map(|seed| {
            let a = lq_first_action(&cfg(kind), seed, scale);
            (a[0] + 0.5).abs().max((a[1] - 0.3).abs())
        })
        .fold(0.0, f32::max)
}

fn assert_near(a: &[f32], b: &[f32], tol: f32, what: &str) {
    let err = a
        .iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0f32, f32::max);
    assert!(
        err <= tol,
        "{what}: {a:?} vs {b:?} (max error {err} > {tol})"
    );
}

#[test]
fn arc_converges_to_the_lq_optimum() {
    let err = worst_lq_error(PlannerKind::Arc, 5.0);
    assert!(err <= 0.2, "Arc: worst first-action error {err} > 0.2");
}

#[test]
fn cem_converges_to_the_lq_optimum() {
    let err = worst_lq_error(PlannerKind::Cem, 5.0);
    assert!(err <= 0.1, "Cem: worst first-action error {err} > 0.1");
}

#[test]
fn mppi_converges_to_the_lq_optimum() {
    let err = worst_lq_error(PlannerKind::Mppi, 2.0);
    assert!(err <= 0.15, "Mppi: worst first-action error {err} > 0.15");
}

#[test]
fn a_terminal_value_that_prefers_one_action_wins() {
    // H = 1: the score is Q(s, a_1) alone.
    for kind in [PlannerKind::Arc, PlannerKind::Cem, PlannerKind::Mppi] {
        let c = PlannerConfig {
            horizon: 1,
            ..cfg(kind)
        };
        let mut planner = Planner::new(&c, 0.99, 2, &LOW, &HIGH).unwrap();
        let mut value = Quadratic {
            target: vec![0.8, 0.2],
            scale: 50.0,
        };
        let mut rng = Pcg64::seed_from_u64(7);
        // s = 0 so the preferred action is the target itself.
        let a = planner
            .act(PlanInputs {
                obs: &[0.0, 0.0],
                explore: false,
                dynamics: &mut Linear::new(2, 2, 0.0, 1.0),
                value: &mut value,
                actor: &mut ConstActor(vec![-0.5, -0.5]),
                task: &NeverTerminal,
                rng: &mut rng,
            })
            .unwrap()
            .to_vec();
        assert_near(&a, &[0.8, 0.2], 0.1, &format!("{kind:?}"));
    }
}

#[test]
fn actor_fraction_one_yields_only_actor_sequences() {
    let c = PlannerConfig {
        actor_fraction: 1.0,
        ..PlannerConfig::default()
    };
    let mut planner = Planner::new(&c, 0.99, 2, &LOW, &HIGH).unwrap();
    assert_eq!(planner.candidates(), (100, 100));
    let mut rng = Pcg64::seed_from_u64(3);
    let mut dynamics = Linear::new(2, 3, 0.05, 20.0);
    let mut value = Quadratic {
        target: vec![0.0, 0.0],
        scale: 20.0,
    };
    for explore in [false, true] {
        planner.reset();
        let a = planner
            .act(PlanInputs {
                obs: &S0,
                explore,
                dynamics: &mut dynamics,
                value: &mut value,
                actor: &mut GainActor(0.5),
                task: &NeverTerminal,
                rng: &mut rng,
            })
            .unwrap()
            .to_vec();
        // Every candidate starts with π(S0) = −0.5·S0, so the plan does too.
        assert_near(&a, &[-0.25, 0.15], 1e-6, "β = 1");
        // And the whole solution is an actor rollout: a_t = −0.5 s_t, |a_t| ≤ 0.15-ish, never
        // the Gaussian's.
        for (t, v) in planner.solution().iter().enumerate() {
            assert!(v.abs() <= 0.3, "slot {t}: {v}");
        }
    }
}

/// Value ±1e6 by the sign of the first coordinate of the last action a_H.
struct Huge;
impl loop_rl::plan::Value for Huge {
    fn q(
        &mut self,
        _: &[f32],
        actions: &[f32],
        _: usize,
        _: TerminalQ,
        out: &mut [f32],
    ) -> loop_rl::Result<()> {
        for (y, a) in out.iter_mut().zip(actions.chunks_exact(2)) {
            *y = if a[0] > 0.0 { 1e6 } else { -1e6 };
        }
        Ok(())
    }
}

#[test]
fn weights_stay_finite_with_huge_returns() {
    for kind in [PlannerKind::Arc, PlannerKind::Cem, PlannerKind::Mppi] {
        for explore in [false, true] {
            let mut planner = Planner::new(&cfg(kind), 0.99, 2, &LOW, &HIGH).unwrap();
            let mut rng = Pcg64::seed_from_u64(11);
            let a = planner
                .act(PlanInputs {
                    obs: &S0,
                    explore,
                    dynamics: &mut Linear::new(2, 3, 0.0, 1.0),
                    value: &mut Huge,
                    actor: &mut ConstActor(vec![-0.5, 0.0]),
                    task: &NeverTerminal,
                    rng: &mut rng,
                })
                .unwrap()
                .to_vec();
            assert!(a.iter().all(|v| v.is_finite()), "{kind:?}: {a:?}");
            // Q(s_H, a_H) reads the last action (slot H − 1 = 2).
            let last = planner.solution()[4];
            assert!(
                last > 0.0,
                "{kind:?}: the +1e6 half must win, got a_H[0] = {last}"
            );
            let s = planner.stats();
            assert!(s.best_return.is_finite() && s.mean_return.is_finite() && s.ess >= 1.0);
        }
    }
}

/// Terminal once the first coordinate exceeds 0.5.
struct Cliff;
impl TaskFns for Cliff {
    fn is_terminal(&self, obs: &[f32], out: &mut [bool]) {
        for (t, s) in out.iter_mut().zip(obs.chunks_exact(2)) {
            *t = s[0] > 0.5;
        }
    }
}

#[test]
fn termination_zeroes_later_rewards_and_the_terminal_value() {
    // Reward −|s'|² + bias (bias 1 on member 0, 3 on member 1), terminal value 100.
    let mut dynamics = Linear::new(2, 2, 0.0, 0.0);
    dynamics.bias = vec![1.0, 3.0];
    let gamma = 0.9f32;
    let mut scorer = Scorer::new(2, 2, 3, 2);
    // Three candidates [C, H = 3, A = 2] from s0 = 0.
    let cand = [
        // terminal after step 1 (s1 = 0.6): only r(s0, a0) counts.
        0.6, 0.0, 0.0, 0.0, 0.0, 0.0, //
        // terminal after step 2 (s2 = 0.3 + 0.3): r0 + γ r1.
        0.3, 0.0, 0.3, 0.0, 0.0, 0.0, //
        // never terminal: r0 + γ r1 + γ² Q.
        0.1, 0.0, 0.1, 0.0, 0.9, 0.0,
    ];
    let mut out = [0.0f64; 3];
    let mut rng = Pcg64::seed_from_u64(0);
    for (beta_pess, var) in [(0.0f32, 0.0f32), (0.5, 1.0)] {
        scorer
            .score(
                &[0.0, 0.0],
                &cand,
                3,
                &mut dynamics,
                &mut Constant(100.0),
                TerminalQ::Q1,
                &Cliff,
                gamma,
                beta_pess,
                &mut rng,
                &mut out,
            )
            .unwrap();
        // Per member the returns differ by the bias per counted reward; the mean bias is 2 and
        // the variance across members is 1 per counted reward squared.
        let r1 = 2.0;
        let want = [
            r1 - beta_pess * var,
            r1 + gamma * r1 - beta_pess * var * (1.0 + gamma).powi(2),
            r1 + gamma * r1 + gamma * gamma * 100.0 - beta_pess * var * (1.0 + gamma).powi(2),
        ];
        for c in 0..3 {
            assert!(
                (out[c] as f32 - want[c]).abs() < 1e-4,
                "β_pess {beta_pess}, candidate {c}: {} vs {}",
                out[c],
                want[c]
            );
        }
    }
}

#[test]
fn discount_off_sums_plainly() {
    let mut scorer = Scorer::new(2, 2, 3, 1);
    let mut dynamics = Linear::new(2, 1, 0.0, 0.0);
    dynamics.bias = vec![1.0];
    let cand = [0.0f32; 6];
    let mut out = [0.0f64; 1];
    let mut rng = Pcg64::seed_from_u64(0);
    for (gamma, want) in [(1.0f32, 12.0f32), (0.5, 1.0 + 0.5 + 0.25 * 10.0)] {
        scorer
            .score(
                &[0.0, 0.0],
                &cand,
                1,
                &mut dynamics,
                &mut Constant(10.0),
                TerminalQ::Q1,
                &NeverTerminal,
                gamma,
                0.0,
                &mut rng,
                &mut out,
            )
            .unwrap();
        assert!((out[0] as f32 - want).abs() < 1e-5, "γ {gamma}: {}", out[0]);
    }
}

#[test]
fn without_terminal_value_all_h_rewards_count() {
    // Reward 1 per step, terminal value 10: with the value H − 1 rewards + γ^{H−1}·10, without
    // it H rewards and no value (PETS); the shared first step (P = 2) scores the same.
    let gamma = 0.5f32;
    for shared in [false, true] {
        let mut dynamics = Linear::new(2, 1, 0.0, 0.0);
        dynamics.bias = vec![1.0];
        dynamics.shared = shared;
        let mut scorer = Scorer::new(2, 2, 3, 2);
        let cand = [0.0f32; 6];
        let mut out = [0.0f64; 1];
        let mut rng = Pcg64::seed_from_u64(0);
        for (with_value, want) in [(true, 1.0 + 0.5 + 0.25 * 10.0), (false, 1.0 + 0.5 + 0.25)] {
            scorer.set_terminal_value(with_value);
            scorer
                .score(
                    &[0.0, 0.0],
                    &cand,
                    1,
                    &mut dynamics,
                    &mut Constant(10.0),
                    TerminalQ::Q1,
                    &NeverTerminal,
                    gamma,
                    0.0,
                    &mut rng,
                    &mut out,
                )
                .unwrap();
            assert!(
                (out[0] as f32 - want).abs() < 1e-5,
                "value {with_value}, shared {shared}: {}",
                out[0]
            );
        }
    }
}

#[test]
fn same_seed_same_actions() {
    for kind in [PlannerKind::Arc, PlannerKind::Cem, PlannerKind::Mppi] {
        let run = |seed: u64| -> Vec<f32> {
            let mut planner = Planner::new(&cfg(kind), 0.99, 2, &LOW, &HIGH).unwrap();
            let mut dynamics = Linear::new(2, 3, 0.1, 5.0);
            let mut rng = Pcg64::seed_from_u64(seed);
            let mut s = S0.to_vec();
            let mut actions = Vec::new();
            for _ in 0..4 {
                let a = planner
                    .act(PlanInputs {
                        obs: &s,
                        explore: true,
                        dynamics: &mut dynamics,
                        value: &mut ZeroValue,
                        actor: &mut GainActor(1.0),
                        task: &NeverTerminal,
                        rng: &mut rng,
                    })
                    .unwrap()
                    .to_vec();
                for j in 0..2 {
                    s[j] += 0.5 * a[j];
                }
                actions.extend(a);
            }
            actions
        };
        let (a, b, c) = (run(5), run(5), run(6));
        assert_eq!(a, b, "{kind:?}: same seed, same actions");
        assert_ne!(a, c, "{kind:?}: another seed, other actions");
    }
}

#[test]
fn train_time_sample_executes_a_candidate_and_keeps_it() {
    let c = PlannerConfig {
        train_action: TrainAction::Sample,
        ..PlannerConfig::default()
    };
    let mut planner = Planner::new(&c, 0.99, 2, &LOW, &HIGH).unwrap();
    let mut rng = Pcg64::seed_from_u64(2);
    let a = planner
        .act(PlanInputs {
            obs: &S0,
            explore: true,
            dynamics: &mut Linear::new(2, 3, 0.0, 20.0),
            value: &mut ZeroValue,
            actor: &mut GainActor(1.0),
            task: &NeverTerminal,
            rng: &mut rng,
        })
        .unwrap()
        .to_vec();
    // The executed action is the first slot of the kept solution, and it is in the bounds.
    assert_eq!(&planner.solution()[..2], &a[..]);
    assert!(a.iter().all(|v| (-1.0..=1.0).contains(v)));
}

#[test]
fn a_shared_first_step_scores_like_the_replicated_one() {
    // Noise-free toy: a model that evaluates the first step once per candidate (step_particles)
    // and one that is given every particle's row must score every candidate identically.
    let mut rng = Pcg64::seed_from_u64(4);
    let cand: Vec<f32> = (0..7 * 3 * 2)
        .map(|i| ((i * 37 % 19) as f32 / 9.5) - 1.0)
        .collect();
    let mut scores = Vec::new();
    for shared in [false, true] {
        let mut dynamics = Linear::new(2, 3, 0.0, 2.0);
        dynamics.bias = vec![0.5, -0.25, 1.0];
        dynamics.shared = shared;
        let mut scorer = Scorer::new(2, 2, 3, 4);
        let mut out = [0.0f64; 7];
        scorer
            .score(
                &S0,
                &cand,
                7,
                &mut dynamics,
                &mut Quadratic {
                    target: vec![0.1, 0.2],
                    scale: 3.0,
                },
                TerminalQ::Q1,
                &Cliff,
                0.9,
                0.3,
                &mut rng,
                &mut out,
            )
            .unwrap();
        scores.push(out);
    }
    assert_eq!(scores[0], scores[1]);
}

/// An actor whose mean is −0.5·s and whose "sample" is a fixed +0.7, so that a test can tell
/// which of the two the planner used.
struct TwoFaced;
impl loop_rl::plan::Actor for TwoFaced {
    fn act(&mut self, obs: &[f32], _: usize, out: &mut [f32]) -> loop_rl::Result<()> {
        for (y, s) in out.iter_mut().zip(obs) {
            *y = -0.5 * s;
        }
        Ok(())
    }
    fn sample(
        &mut self,
        _: &[f32],
        _: usize,
        _: &mut dyn rand::RngCore,
        out: &mut [f32],
    ) -> loop_rl::Result<()> {
        out.fill(0.7);
        Ok(())
    }
}

/// Issue 20 item 11 (appendix B.3): H = 0 reduces ARC to its prior, the actor itself: the
/// actor's mean in evaluation, a sample of its policy in training (SAC's deployment rule), and
/// the mean in training too with `train_action = mean`. CEM and MPPI have no prior: refused.
#[test]
fn horizon_zero_deploys_the_actor_itself() {
    let c = PlannerConfig {
        horizon: 0,
        ..PlannerConfig::default()
    };
    let mut planner = Planner::new(&c, 0.99, 2, &LOW, &HIGH).unwrap();
    let mut rng = Pcg64::seed_from_u64(0);
    let mut act = |p: &mut Planner, explore: bool| {
        p.act(PlanInputs {
            obs: &S0,
            explore,
            dynamics: &mut Linear::new(2, 3, 0.0, 1.0),
            value: &mut Constant(0.0),
            actor: &mut TwoFaced,
            task: &NeverTerminal,
            rng: &mut rng,
        })
        .unwrap()
        .to_vec()
    };
    assert_eq!(
        act(&mut planner, false),
        vec![-0.25, 0.15],
        "the actor's mean"
    );
    assert_eq!(
        act(&mut planner, true),
        vec![0.7, 0.7],
        "a sample of the policy"
    );
    let mut mean_rule = Planner::new(
        &PlannerConfig {
            train_action: TrainAction::Mean,
            ..c.clone()
        },
        0.99,
        2,
        &LOW,
        &HIGH,
    )
    .unwrap();
    assert_eq!(act(&mut mean_rule, true), vec![-0.25, 0.15]);
    for kind in [PlannerKind::Cem, PlannerKind::Mppi] {
        let err = Planner::new(&PlannerConfig { kind, ..c.clone() }, 0.99, 2, &LOW, &HIGH)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(err.contains("horizon 0"), "{kind:?}: {err}");
    }
    let no_actor = PlannerConfig {
        actor_fraction: 0.0,
        ..c
    };
    assert!(Planner::new(&no_actor, 0.99, 2, &LOW, &HIGH).is_err());
}

/// Issue 20 item 9: the authors' offline action smoothing blends each candidate with the
/// previous step's plan — slot t with slot t (t < H − 1), the last with slot H − 2 — from an
/// episode's second step on; 0 (the default) leaves the candidates alone.
#[test]
fn action_smoothing_blends_with_the_previous_plan() {
    let offline = |smoothing: f64| PlannerConfig {
        horizon: 3,
        actor_fraction: 1.0,
        iterations: 1,
        action_smoothing: smoothing,
        ..PlannerConfig::default()
    };
    assert_eq!(PlannerConfig::default().action_smoothing, 0.0);
    let run = |smoothing: f64| {
        let mut p = Planner::new(&offline(smoothing), 0.99, 2, &LOW, &HIGH).unwrap();
        // A constant actor and zero dynamics noise: every candidate is the same sequence, so
        // the plan is exactly the blended sequence.
        let step = |p: &mut Planner, a: f32| {
            p.act(PlanInputs {
                obs: &S0,
                explore: false,
                dynamics: &mut Linear::new(2, 3, 0.0, 1.0),
                value: &mut Constant(0.0),
                actor: &mut ConstActor(vec![a, a]),
                task: &NeverTerminal,
                rng: &mut Pcg64::seed_from_u64(1),
            })
            .unwrap();
            p.solution().to_vec()
        };
        let first = step(&mut p, 0.8);
        let second = step(&mut p, -0.4);
        p.reset();
        let after_reset = step(&mut p, -0.4);
        (first, second, after_reset)
    };
    let (first, second, after_reset) = run(0.25);
    assert_eq!(
        first,
        vec![0.8; 6],
        "no previous plan at an episode's first step"
    );
    // 0.75·(−0.4) + 0.25·0.8 = −0.1 in every slot (the previous plan is constant).
    for v in &second {
        assert!((v + 0.1).abs() < 1e-6, "{second:?}");
    }
    assert_eq!(
        after_reset,
        vec![-0.4; 6],
        "reset forgets the previous plan"
    );
    let (_, plain, _) = run(0.0);
    assert_eq!(plain, vec![-0.4; 6]);
    let bad = Planner::new(&offline(1.0), 0.99, 2, &LOW, &HIGH);
    assert!(bad.is_err(), "β must lie in [0, 1)");
}
