//! LOOP-SAC, SAC-evalLOOP and PETS through the online loop, on small networks so the tests stay
//! quick: what each logs, that the planner really acts, and that an interrupted run resumes to
//! the uninterrupted one's metrics.

use crate::common::{full_and_resumed, train_to_end};
use loop_rl::{Config, ConfigBuilder};

/// Pendulum with small networks: random actions to step 150, model fits every 100 steps.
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
train_every = 100
[planner]
population = 16
cem_elites = 10
particles = 2
iterations = 2
actor_fraction = 0.25
"#
        ))
        .unwrap()
        .build()
        .unwrap()
}

#[test]
fn loop_sac_logs_planner_actor_and_model_metrics() {
    let tmp = tempfile::tempdir().unwrap();
    let rows = train_to_end(&config("loop-sac", 400), tmp.path());
    assert_eq!(rows.len(), 2);
    let last = &rows[1];
    for col in [
        "eval_return",
        "eval_actor_return",
        "actor_divergence",
        "model_holdout_mse",
        "plan_ms",
        "sac_ms",
        "model_ms",
        "q_loss",
    ] {
        let v = last
            .get(col)
            .unwrap_or_else(|| panic!("no column {col}: {last:?}"));
        assert!(v.is_finite(), "{col} = {v}");
    }
    // Fits at 100, 200, 300, 400; the planner acted from step 150 on, and it is not the actor.
    assert_eq!(last["model_fits"], 4.0);
    assert!(last["plan_ms"] > 0.0 && last["model_ms"] > 0.0);
    assert!(last["actor_divergence"] > 0.0);
    // ARC and the bare actor are different policies: their returns differ.
    assert_ne!(last["eval_return"], last["eval_actor_return"]);
}

/// Issue 20 item 11 (appendix B.3): with H = 0 ARC reduces to its prior, so LOOP-SAC deploys
/// SAC's actor itself: every LOOP evaluation equals the bare actor's on the same episodes, and
/// training acts with samples of the policy (which the divergence from its mean shows).
#[test]
fn loop_sac_with_horizon_zero_deploys_the_actor() {
    let tmp = tempfile::tempdir().unwrap();
    let mut cfg = config("loop-sac", 400);
    cfg.planner.horizon = 0;
    let rows = train_to_end(&cfg, tmp.path());
    assert_eq!(rows.len(), 2);
    for row in &rows {
        assert_eq!(row["eval_return"], row["eval_actor_return"], "{row:?}");
    }
    assert!(
        rows[1]["actor_divergence"] > 0.0,
        "training samples the policy"
    );
}

#[test]
fn sac_evalloop_trains_like_sac_and_pets_learns_no_value() {
    let tmp = tempfile::tempdir().unwrap();
    let evalloop = train_to_end(&config("sac-evalloop", 400), &tmp.path().join("evalloop"));
    let sac = train_to_end(&config("sac", 400), &tmp.path().join("sac"));
    // SAC-evalLOOP acts with SAC: the bare actor's evaluation is plain SAC's, step for step;
    // its `eval_return` is ARC's.
    for (e, s) in evalloop.iter().zip(&sac) {
        assert_eq!(e["eval_actor_return"], s["eval_return"]);
        assert_eq!(e["q_loss"], s["q_loss"]);
    }
    assert!(
        evalloop[1]["plan_ms"] == 0.0,
        "SAC-evalLOOP plans only to evaluate"
    );
    assert!(evalloop[1].contains_key("model_holdout_mse"));

    let pets = train_to_end(&config("pets", 400), &tmp.path().join("pets"));
    let last = &pets[1];
    assert!(!last.contains_key("q_loss") && !last.contains_key("eval_actor_return"));
    assert!(last["plan_ms"] > 0.0 && last["eval_return"].is_finite());
}

#[test]
fn loop_sac_resumes_mid_episode_to_the_uninterrupted_run() {
    let tmp = tempfile::tempdir().unwrap();
    // Cut at 345: inside an episode, after the checkpoint at 250 and the model fit at 300.
    let (a, b) = full_and_resumed(&config("loop-sac", 600), tmp.path(), 345);
    assert_eq!(a.len(), 3);
    assert_eq!(
        a, b,
        "resumed LOOP-SAC run differs from the uninterrupted one"
    );
}
