//! The paper's online baselines on the shared LOOP core (appendix C.2): SAC-VE's value-expansion
//! target against a hand computation, LOOP-SARSA's critic reaching the SARSA fixed point of a
//! tiny chain, MBPO's rollout-length schedule and model buffer, POLO's value targets and their
//! cost, and each one's exact resume and config errors.

use loop_envs::{BoxSpace, TaskFns};
use loop_nn::{Activation, Device, InferenceWorkspace, Mlp};
use loop_rl::agents::sac_ve::{Expansion, value_expansion_rows};
use loop_rl::agents::{CriticTarget, SacAgent};
use loop_rl::buffer::{Batch, Transition};
use loop_rl::config::{MbpoConfig, PlannerKind};
use loop_rl::model_planner::PlanningPrior;
use loop_rl::plan::Dynamics;
use loop_rl::{Config, ConfigBuilder, Seeds};
use rand::{RngCore, SeedableRng};
use rand_pcg::Pcg64;

use crate::common::{full_and_resumed, train_to_end};

/// s′ = s + a + bias[member], r = 2s + a: one observation and one action dimension.
struct Shift {
    bias: Vec<f32>,
}

impl Dynamics for Shift {
    fn obs_dim(&self) -> usize {
        1
    }
    fn act_dim(&self) -> usize {
        1
    }
    fn members(&self) -> usize {
        self.bias.len()
    }
    fn step(
        &mut self,
        obs: &[f32],
        actions: &[f32],
        rows: usize,
        _rng: &mut dyn RngCore,
        next_obs: &mut [f32],
        reward: &mut [f32],
    ) -> loop_rl::Result<()> {
        for i in 0..obs.len() {
            next_obs[i] = obs[i] + actions[i] + self.bias[i / rows];
            reward[i] = 2.0 * obs[i] + actions[i];
        }
        Ok(())
    }
}

/// Terminal where s > 3.
struct Above3;

impl TaskFns for Above3 {
    fn is_terminal(&self, obs: &[f32], out: &mut [bool]) {
        for (d, s) in out.iter_mut().zip(obs) {
            *d = *s > 3.0;
        }
    }
}

fn batch(rows: &[(f32, f32, f32, f32, bool)]) -> Batch {
    let mut b = Batch::new(rows.len(), 1, 1);
    for (i, &(s, a, r, s1, d)) in rows.iter().enumerate() {
        b.obs[i] = s;
        b.actions[i] = a;
        b.rewards[i] = r;
        b.next_obs[i] = s1;
        b.terminated[i] = if d { 1.0 } else { 0.0 };
    }
    b
}

/// π(s) = −s/2 with log π = s/10; Q′(s, a) = s − a.
fn expand(
    horizon: usize,
    rows: &[(f32, f32, f32, f32, bool)],
) -> loop_rl::agents::sac::RegressionRows {
    let mut policy = |obs: &[f32], n: usize, _rng: &mut Pcg64| {
        assert_eq!(obs.len(), n);
        Ok((
            obs.iter().map(|s| -0.5 * s).collect(),
            obs.iter().map(|s| 0.1 * s).collect(),
        ))
    };
    let mut target_q =
        |obs: &[f32], act: &[f32], _n: usize| Ok(obs.iter().zip(act).map(|(s, a)| s - a).collect());
    let mut dynamics = Shift {
        bias: vec![0.0, 3.0],
    };
    value_expansion_rows(
        Expansion {
            horizon,
            gamma: 0.9,
            alpha: 0.2,
            dynamics: &mut dynamics,
            task: &Above3,
        },
        &batch(rows),
        &mut policy,
        &mut target_q,
        &mut Pcg64::seed_from_u64(0),
    )
    .unwrap()
}

fn close(a: &[f32], b: &[f32]) {
    assert_eq!(a.len(), b.len(), "{a:?} vs {b:?}");
    for (x, y) in a.iter().zip(b) {
        assert!((x - y).abs() < 1e-5, "{a:?} vs {b:?}");
    }
}

#[test]
fn sac_ve_targets_are_the_hand_computed_h_step_expansion() {
    // Two rows, one per member (row 0: bias 0; row 1: bias 3), H = 2.
    let r = expand(
        2,
        &[(1.0, 0.3, 0.7, 2.0, false), (0.0, 0.0, 1.0, 1.0, false)],
    );
    // Row 0: s1 = 2, a1 = −1 (log π 0.2), r1 = 3, s2 = 1, a2 = −0.5 (0.1), r2 = 1.5, s3 = 0.5;
    // end a3 = −0.25 (0.05): V = 0.75 − 0.2·0.05 = 0.74.
    // y2 = 1.5 + 0.9·0.74 = 2.166; y1 = 3 + 0.9·(2.166 − 0.02) = 4.9314;
    // y0 = 0.7 + 0.9·(4.9314 − 0.04) = 5.10226.
    // Row 1: s1 = 1, a1 = −0.5 (0.1), r1 = 1.5, s2 = 3.5 > 3 terminal: y1 = 1.5, y0 = 1 +
    // 0.9·(1.5 − 0.02) = 2.332; s2's row is past the termination (weight 0, target r2 = 5.25).
    // Rows ordered by step, then row.
    close(&r.targets, &[5.10226, 2.332, 4.9314, 1.5, 2.166, 5.25]);
    close(&r.weights, &[1.0, 1.0, 1.0, 1.0, 1.0, 0.0]);
    close(
        &r.inputs,
        &[
            1.0, 0.3, 0.0, 0.0, 2.0, -1.0, 1.0, -0.5, 1.0, -0.5, 3.5, -1.75,
        ],
    );
}

#[test]
fn sac_ve_stops_at_a_real_termination_and_is_sacs_target_at_horizon_zero() {
    // A stored terminal transition: y0 = r0 and the imagined rows after it weigh nothing.
    let r = expand(
        1,
        &[(0.5, 0.1, 0.3, 9.0, true), (0.0, 0.0, 1.0, 1.0, false)],
    );
    assert_eq!((r.targets[0], r.weights[2]), (0.3, 0.0));
    // H = 0: r + γ (min Q′(s′, a′) − α log π(a′|s′)) with a′ = π(s′): 0.7 + 0.9·(2 + 1 − 0.04).
    let r = expand(
        0,
        &[(1.0, 0.3, 0.7, 2.0, false), (0.0, 0.0, 1.0, 1.0, false)],
    );
    close(
        &r.targets,
        &[0.7 + 0.9 * (3.0 - 0.2 * 0.2), 1.0 + 0.9 * (1.5 - 0.2 * 0.1)],
    );
    close(&r.weights, &[1.0, 1.0]);
}

/// Episodes of a two-step chain: s = 0 --(a = 0.5, r = 1)--> s = 1 --(a = −0.5, r = 2)--> s = 2,
/// terminal.
fn chain_agent(target: CriticTarget) -> SacAgent {
    let cfg = ConfigBuilder::new()
        .toml_str(
            "[sac]\nactor_hidden = [32, 32]\ncritic_hidden = [32, 32]\nbatch_size = 64\ncritic_lr = 1e-3\ngamma = 0.9\nstart_steps = 0\n",
        )
        .unwrap()
        .build()
        .unwrap();
    let space = BoxSpace::new(vec![-1.0], vec![1.0]);
    let mut sac = SacAgent::new(&cfg.sac, 1, &space, &Seeds::new(3))
        .unwrap()
        .with_critic_target(target);
    for _ in 0..100 {
        for (s, a, r, s1, d) in [(0.0, 0.5, 1.0, 1.0, false), (1.0, -0.5, 2.0, 2.0, true)] {
            sac.store(&Transition {
                obs: &[s],
                action: &[a],
                reward: r,
                cost: 0.0,
                next_obs: &[s1],
                terminated: d,
                truncated: false,
            });
        }
    }
    for _ in 0..3000 {
        sac.update().unwrap();
    }
    sac
}

fn chain_q(sac: &mut SacAgent) -> [f32; 2] {
    let mut q = [0.0f32; 2];
    sac.q_batch(
        &[0.0, 1.0],
        &[0.5, -0.5],
        2,
        loop_rl::config::TerminalQ::Min,
        &mut q,
    )
    .unwrap();
    q
}

#[test]
fn loop_sarsa_critic_reaches_the_sarsa_fixed_point_of_a_chain() {
    // SARSA on the stored tuples: Q(1, −0.5) = 2 (terminal), Q(0, 0.5) = 1 + 0.9·2 = 2.8, the
    // value of the actions that were taken, whatever the actor does.
    let q = chain_q(&mut chain_agent(CriticTarget::Sarsa));
    assert!(
        (q[1] - 2.0).abs() < 0.1 && (q[0] - 2.8).abs() < 0.15,
        "{q:?}"
    );
    // SAC's soft backup bootstraps s = 1 through the actor and its entropy instead.
    let soft = chain_q(&mut chain_agent(CriticTarget::Soft));
    assert!((soft[0] - 2.8).abs() > 0.15, "soft {soft:?} vs sarsa {q:?}");
}

#[test]
fn mbpo_rollout_lengths_follow_its_published_schedules() {
    let schedule = |s: [usize; 4]| MbpoConfig {
        rollout_schedule: s.to_vec(),
        ..MbpoConfig::default()
    };
    // Hopper [20, 150, 1, 15]: 1 up to epoch 20, linear to 15 at epoch 150, truncated.
    let hopper = schedule([20, 150, 1, 15]);
    let lengths: Vec<usize> = [0, 20, 21, 85, 149, 150, 400]
        .iter()
        .map(|&e| hopper.rollout_length(e))
        .collect();
    assert_eq!(lengths, [1, 1, 1, 8, 14, 15, 15]);
    // HalfCheetah [20, 150, 1, 1]: always 1. Ant [20, 100, 1, 25]: 13 at epoch 60.
    assert_eq!(schedule([20, 150, 1, 1]).rollout_length(120), 1);
    assert_eq!(schedule([20, 100, 1, 25]).rollout_length(60), 13);
    // The model buffer holds retain × length × rollouts per epoch (100k × 1000 / 250 = 400k).
    assert_eq!(hopper.model_buffer_size(15, 250), 6_000_000);
}

/// Pendulum with small networks: the random warm-up to step 150 (MBPO: 100), model fits every
/// 50 steps (MBPO) or 100 (the others).
fn config(algo: &str, steps: usize) -> Config {
    ConfigBuilder::new()
        .toml_str(&format!(
            r#"
[run]
algo = "{algo}"
steps = {steps}
eval_every = 200
eval_episodes = 1
checkpoint_every = 250
[env]
id = "Pendulum-v1"
[sac]
actor_hidden = [32, 32]
critic_hidden = [32, 32]
batch_size = 32
start_steps = 150
[model]
ensemble_size = 3
elites = 2
hidden = [32, 32]
weight_decay = [2.5e-5, 5e-5, 1e-4]
batch_size = 32
max_epochs = 5
train_every = {train_every}
[planner]
population = 16
cem_elites = 10
particles = 2
iterations = 2
actor_fraction = 0.25
[mbpo]
start_steps = 100
epoch_length = 100
rollout_batch_size = 64
rollout_schedule = [1, 3, 1, 4]
updates_per_step = 2
[polo]
value_batch = 4
update_every = 2
value_hidden = [32, 32]
"#,
            train_every = if algo == "mbpo" { 50 } else { 100 }
        ))
        .unwrap()
        .build()
        .unwrap()
}

#[test]
fn mbpo_fills_its_model_buffer_on_schedule() {
    let tmp = tempfile::tempdir().unwrap();
    let rows = train_to_end(&config("mbpo", 400), tmp.path());
    let last = rows.last().unwrap();
    // Post-warm-up steps 0, 50, …, 250 retrain and roll out: 6 rounds. Epochs 0–1 roll out 1
    // step (capacity 1 × 64 × 100 / 50 = 128 rows), epoch 2 (steps 200, 250) 2 steps (capacity
    // 256): Pendulum never terminates, so the buffer ends full at 256 rows and every rollout
    // runs its whole length.
    assert_eq!(last["model_fits"], 6.0);
    assert_eq!(last["rollout_length"], 2.0);
    assert_eq!(last["rollout_mean_length"], 2.0);
    assert_eq!(last["model_buffer_rows"], 256.0);
    // G = 2 updates for each of the 300 post-warm-up steps.
    assert_eq!(last["updates"], 600.0);
    assert!(last["eval_return"].is_finite() && last["q_loss"].is_finite());
}

#[test]
fn baselines_resume_mid_episode_to_the_uninterrupted_run() {
    // Cut at 345: inside an episode, after the checkpoint at 250 and a model fit at 300.
    for algo in ["mbpo", "sac-ve", "loop-sarsa", "polo"] {
        let tmp = tempfile::tempdir().unwrap();
        let (a, b) = full_and_resumed(&config(algo, 500), tmp.path(), 345);
        assert_eq!(a.len(), 3, "{algo}");
        assert_eq!(
            a, b,
            "resumed {algo} run differs from the uninterrupted one"
        );
    }
}

#[test]
fn sac_ve_and_loop_sarsa_learn_through_the_online_loop() {
    for algo in ["sac-ve", "loop-sarsa"] {
        let tmp = tempfile::tempdir().unwrap();
        let rows = train_to_end(&config(algo, 400), tmp.path());
        let last = rows.last().unwrap();
        assert_eq!(last["model_fits"], 4.0, "{algo}");
        assert!(
            last["q_loss"].is_finite() && last["eval_return"].is_finite(),
            "{algo}: {last:?}"
        );
    }
}

#[test]
fn polo_plans_its_value_targets_from_replay_states_on_schedule() {
    // MPPI (POLO's optimiser; `arc` is read as MPPI) and CEM (`planner.kind = cem`, which
    // appendix D.2 names for the value update) plan the same number of targets.
    let mut targets = Vec::new();
    for kind in [PlannerKind::Arc, PlannerKind::Cem] {
        let tmp = tempfile::tempdir().unwrap();
        let mut cfg = config("polo", 400);
        cfg.planner.kind = kind;
        let rows = train_to_end(&cfg, tmp.path());
        let last = rows.last().unwrap();
        // Value rounds at steps 150, 152, …, 400 (past the warm-up and the first fit at 100,
        // every 2nd step): 126 rounds of one gradient step on 4 planned states.
        assert_eq!(last["target_plans"], 504.0, "{kind:?}");
        assert_eq!(last["model_fits"], 4.0, "{kind:?}");
        assert!(
            last["value_loss"].is_finite() && last["value_ms"] > 0.0,
            "{kind:?}: {last:?}"
        );
        assert!(
            last["plan_ms"] > 0.0 && last["eval_return"].is_finite(),
            "{kind:?}: {last:?}"
        );
        // A target is a planned return: Pendulum's rewards are never positive, so neither are
        // the returns the planner finds once V has learned from them.
        assert!(last["value_target"] < 0.0, "{kind:?}: {last:?}");
        targets.push(last["value_target"]);
    }
    // The switch reaches the planner: the same seed plans other targets.
    assert_ne!(targets[0], targets[1]);
}

/// V's outputs on a fixed grid of Pendulum observations, from a POLO checkpoint's `file`
/// (`polo_value.safetensors` or `polo_value_target.safetensors`) of the latest checkpoint in `run`.
fn value_outputs(run: &std::path::Path, file: &str) -> Vec<f32> {
    let (ckpt, _) = loop_rl::train::checkpoint::latest(run).unwrap();
    let net = Mlp::new(
        &[3, 32, 32, 1],
        Activation::Relu,
        Activation::Identity,
        &Device::Cpu,
        &mut Pcg64::seed_from_u64(9),
    )
    .unwrap();
    net.params().load(ckpt.join(file)).unwrap();
    let obs: Vec<f32> = (0..30).map(|i| (i as f32 * 0.37).sin() * 2.0).collect();
    let mut out = vec![0.0; 10];
    net.infer(&obs, 10, &mut out, &mut InferenceWorkspace::new())
        .unwrap();
    out
}

fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

#[test]
fn polo_target_copy_of_v_starts_at_v_and_lags_it() {
    // V's initial weights: a run that stops at step 100, before the first value round (150).
    let tmp = tempfile::tempdir().unwrap();
    let init_dir = tmp.path().join("init");
    train_to_end(&config("polo", 100), &init_dir);
    let v0 = value_outputs(&init_dir, "polo_value.safetensors");
    // The default (τ = 1) keeps no copy: the target plans bootstrap with V itself.
    let plain_dir = tmp.path().join("plain");
    let plain = train_to_end(&config("polo", 400), &plain_dir);
    let (ckpt, _) = loop_rl::train::checkpoint::latest(&plain_dir).unwrap();
    assert!(!ckpt.join("polo_value_target.safetensors").exists());
    // τ = 1e-6: over 126 value steps the copy moves by about 1e-4 of the way, so it stays at V's
    // initial weights while V itself learns.
    let mut cfg = config("polo", 400);
    cfg.polo.target_tau = 1e-6;
    let frozen_dir = tmp.path().join("frozen");
    let frozen = train_to_end(&cfg, &frozen_dir);
    let target = value_outputs(&frozen_dir, "polo_value_target.safetensors");
    let v = value_outputs(&frozen_dir, "polo_value.safetensors");
    let moved = max_abs_diff(&v, &v0);
    assert!(moved > 0.3, "V should have learned: {v:?} vs {v0:?}");
    assert!(
        max_abs_diff(&target, &v0) < 1e-3 * moved,
        "the copy left V's initial weights: {target:?} vs {v0:?}"
    );
    // The same number of target plans, other targets: the copy is what they bootstrap with.
    let (a, b) = (plain.last().unwrap(), frozen.last().unwrap());
    assert_eq!(a["target_plans"], b["target_plans"]);
    assert_ne!(a["value_target"], b["value_target"]);
    // τ = 0.05: the copy sits strictly between V's start and V.
    cfg.polo.target_tau = 0.05;
    let lag_dir = tmp.path().join("lag");
    train_to_end(&cfg, &lag_dir);
    let target = value_outputs(&lag_dir, "polo_value_target.safetensors");
    let v = value_outputs(&lag_dir, "polo_value.safetensors");
    assert!(
        max_abs_diff(&target, &v) > 1e-3 && max_abs_diff(&target, &v0) > 1e-3,
        "{target:?} {v:?} {v0:?}"
    );
    // A resumed run restores the copy.
    let mut cfg = config("polo", 500);
    cfg.polo.target_tau = 0.05;
    let (a, b) = full_and_resumed(&cfg, &tmp.path().join("resume"), 345);
    assert_eq!(
        a, b,
        "resumed polo run (target copy) differs from the uninterrupted one"
    );
}

/// LOOP-MOPO (appendix D.7) on the test config, with Table 8's ReLU model and rollout length 1.
fn loop_mopo_config(steps: usize) -> Config {
    let mut cfg = config("loop-mopo", steps);
    cfg.model.activation = loop_rl::config::ModelActivation::Relu;
    cfg.sac.updates_per_step = 2.0;
    cfg.mopo.rollout_batch_size = 64;
    cfg.mopo.rollout_length = 1;
    cfg.mopo.penalty = 1.0;
    cfg.mopo.retain_epochs = 3;
    cfg
}

#[test]
fn loop_mopo_plans_on_sac_trained_on_penalised_rollouts_of_each_refit() {
    let tmp = tempfile::tempdir().unwrap();
    let rows = train_to_end(&loop_mopo_config(400), tmp.path());
    let last = rows.last().unwrap();
    // A round of 64 one-step rollouts after each of the fits at steps 100, 200, 300, 400; the
    // model buffer keeps 3 rounds.
    assert_eq!(last["model_fits"], 4.0);
    assert_eq!(last["rollout_rounds"], 4.0);
    assert_eq!(last["rollout_mean_length"], 1.0);
    assert_eq!(last["model_buffer_rows"], 192.0);
    let (u, m, p) = (
        last["model_uncertainty"],
        last["model_reward_mean"],
        last["penalised_reward_mean"],
    );
    assert!(
        u > 0.0 && (p - (m - u)).abs() < 1e-4 * (1.0 + m.abs()),
        "{last:?}"
    );
    // 2 updates for each step from the 150th transition on.
    assert_eq!(last["updates"], 2.0 * 251.0);
    // ARC acts in training and is evaluated beside the bare actor.
    assert!(
        last["actor_divergence"].is_finite() && last["plan_ms"] > 0.0,
        "{last:?}"
    );
    assert!(last["eval_actor_return"].is_finite() && last["eval_return"].is_finite());

    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = full_and_resumed(&loop_mopo_config(500), tmp.path(), 345);
    assert_eq!(a.len(), 3);
    assert_eq!(
        a, b,
        "resumed loop-mopo run differs from the uninterrupted one"
    );
}

/// Online LOOP-CRR (appendix D.7) on the test config: CRR with small networks, 2 updates per
/// step after its 150-step warm-up.
fn loop_crr_online_config(steps: usize) -> Config {
    let mut cfg = config("loop-crr", steps);
    cfg.crr.actor_hidden = vec![32, 32];
    cfg.crr.critic_hidden = vec![32, 32];
    cfg.crr.batch_size = 32;
    cfg.crr.updates_per_step = 2.0;
    cfg.crr.start_steps = 150;
    cfg
}

#[test]
fn loop_crr_without_a_dataset_plans_on_crr_learning_online() {
    let cfg = loop_crr_online_config(400);
    assert!(!cfg.learns_offline(), "no dataset: the online loop");
    let tmp = tempfile::tempdir().unwrap();
    let rows = train_to_end(&cfg, tmp.path());
    let last = rows.last().unwrap();
    assert_eq!(last["model_fits"], 4.0);
    // CRR's columns: 2 updates for each step from the 150th transition on.
    assert_eq!(last["updates"], 2.0 * 251.0);
    assert!(
        (0.0..=1.0).contains(&last["advantage_positive"]),
        "{last:?}"
    );
    assert!(
        last["weight_mean"] > 0.0 && last["q_loss"].is_finite(),
        "{last:?}"
    );
    // ARC acts on CRR's actor and critic; the bare actor is evaluated beside it.
    assert!(
        last["actor_divergence"].is_finite() && last["plan_ms"] > 0.0,
        "{last:?}"
    );
    assert!(last["eval_actor_return"].is_finite() && last["eval_return"].is_finite());

    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = full_and_resumed(&loop_crr_online_config(500), tmp.path(), 345);
    assert_eq!(a.len(), 3);
    assert_eq!(
        a, b,
        "resumed online loop-crr run differs from the uninterrupted one"
    );

    // The CLI takes the same route: `train --algo loop-crr` without --dataset learns online.
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("loop-crr.toml");
    std::fs::write(&file, loop_crr_online_config(200).to_toml()).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_loop-rl"))
        .args(["train", "--config"])
        .arg(&file)
        .arg("--out")
        .arg(dir.path().join("run"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let csv = std::fs::read_to_string(dir.path().join("run/metrics.csv")).unwrap();
    assert!(
        csv.lines().next().unwrap().contains("actor_divergence"),
        "{csv}"
    );
}

#[test]
fn baseline_config_errors_name_the_key_and_the_fix() {
    let err = |toml: &str| {
        ConfigBuilder::new()
            .toml_str(toml)
            .unwrap()
            .build()
            .unwrap_err()
            .to_string()
    };
    let e = err("[run]\nalgo = \"mbpo\"\n[mbpo]\nrollout_schedule = [20, 150, 1]\n");
    assert!(
        e.contains("mbpo.rollout_schedule") && e.contains("4 entries"),
        "{e}"
    );
    let e = err("[mbpo]\nrollout_schedule = [150, 20, 1, 1]\n");
    assert!(e.contains("min_epoch"), "{e}");
    let e = err("[mbpo]\nreal_ratio = 1.5\n");
    assert!(e.contains("mbpo.real_ratio"), "{e}");
    let e = err("[run]\nalgo = \"polo\"\n[planner]\nhorizon = 0\n");
    assert!(e.contains("planner.horizon") && e.contains("polo"), "{e}");
    let e = err("[polo]\nvalue_batch = 0\n");
    assert!(e.contains("polo.value_batch"), "{e}");
    let e = err("[polo]\ntarget_tau = 0.0\n");
    assert!(e.contains("polo.target_tau"), "{e}");
    let e = err("[run]\nalgo = \"loop-mopo\"\n[model]\nlearn_reward = false\n");
    assert!(
        e.contains("loop-mopo") && e.contains("model.learn_reward = true"),
        "{e}"
    );
    let e = err("[model]\nactivation = \"tanh\"\n");
    assert!(e.contains("model.activation") || e.contains("tanh"), "{e}");
    // A model without rewards cannot imagine them.
    let cfg = ConfigBuilder::new()
        .toml_str("[run]\nalgo = \"sac-ve\"\n[model]\nlearn_reward = false\n")
        .unwrap()
        .build()
        .unwrap();
    let env = loop_rl::train::build_env(&cfg).unwrap();
    let e = loop_rl::agents::build(&cfg, env.as_ref()).err().unwrap();
    assert!(e.to_string().contains("model.learn_reward"), "{e}");
}
