//! safeLOOP and the unconstrained LOOP-SAC on a safety task through the online loop, on small
//! networks: the cost metrics of the task and of safeARC, and an exact resume mid-episode (the
//! episode cost included).

use crate::common::{full_and_resumed, train_to_end};
use loop_rl::{Config, ConfigBuilder};

/// SafetyPointGoal1 (ego obs, action repeat 5; 200-step episodes) with small networks: random
/// actions to step 100, model fits every 100 steps, a short safeARC.
fn config(algo: &str, steps: usize) -> Config {
    config_on("SafetyPointGoal1-v0-loop", algo, steps)
}

fn config_on(env: &str, algo: &str, steps: usize) -> Config {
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
id = "{env}"
[sac]
actor_hidden = [32, 32]
critic_hidden = [32, 32]
batch_size = 32
start_steps = 100
[model]
ensemble_size = 3
elites = 2
hidden = [32, 32]
weight_decay = [2.5e-5, 5e-5, 1e-4]
batch_size = 32
max_epochs = 3
train_every = 100
[planner]
horizon = 4
population = 16
particles = 2
iterations = 2
actor_fraction = 0.25
[safe]
min_safe = 4
"#
        ))
        .unwrap()
        .build()
        .unwrap()
}

#[test]
fn safeloop_logs_task_and_planner_costs() {
    let tmp = tempfile::tempdir().unwrap();
    let rows = train_to_end(&config("safeloop", 400), &tmp.path().join("safe"));
    assert_eq!(rows.len(), 2);
    let last = &rows[1];
    for col in [
        "eval_return",
        "eval_cost",
        "train_episode_cost",
        "train_cost_rate",
        "plan_cost",
        "plan_safe_candidates",
        "plan_unsafe_share",
        "actor_divergence",
    ] {
        let v = last
            .get(col)
            .unwrap_or_else(|| panic!("no column {col}: {last:?}"));
        assert!(v.is_finite(), "{col} = {v}");
        assert!(col == "eval_return" || *v >= 0.0, "{col} = {v}");
    }
    // A step's cost is 0..5 (five repeats); an episode has 200 steps.
    assert!(last["train_cost_rate"] <= 5.0);
    assert!(last["eval_cost"] <= 1000.0);
    // 16 Gaussian + 4 actor candidates.
    assert!(last["plan_safe_candidates"] <= 20.0);
    assert!(last["plan_unsafe_share"] <= 1.0);
    // Fixed iterations by default.
    assert_eq!(last["plan_iterations"], 2.0);

    // The unconstrained reference logs the task's costs but plans without them.
    let rows = train_to_end(&config("loop-sac", 200), &tmp.path().join("loop"));
    let last = &rows[0];
    assert!(last.contains_key("eval_cost") && last.contains_key("train_cost_rate"));
    assert!(!last.contains_key("plan_cost"));
}

#[test]
fn safeloop_resumes_mid_episode_to_the_uninterrupted_run() {
    let tmp = tempfile::tempdir().unwrap();
    // Cut at 330: inside the second episode, after the checkpoint at 250 and the fit at 300.
    let (a, b) = full_and_resumed(&config("safeloop", 500), tmp.path(), 330);
    assert_eq!(a.len(), 3);
    assert_eq!(
        a, b,
        "resumed safeLOOP run differs from the uninterrupted one"
    );
}

/// The authors' safeARC through the whole loop: adaptive iterations (at least 6 of 8 per step)
/// and one deterministic + stochastic actor candidates drawn from SAC's own policy.
#[test]
fn safeloop_runs_the_authors_adaptive_safe_arc() {
    let tmp = tempfile::tempdir().unwrap();
    let mut cfg = config("safeloop", 200);
    cfg.planner.iterations = 8;
    cfg.planner.actor_candidates = loop_rl::config::ActorCandidates::OneDeterministic;
    cfg.safe.adaptive_iterations = true;
    let rows = train_to_end(&cfg, tmp.path());
    let it = rows[0]["plan_iterations"];
    assert!((6.0..=8.0).contains(&it), "plan_iterations {it}");
    assert!(rows[0]["eval_return"].is_finite());
}

/// The RC car: its 0/1 cost (outside the circle's band) reaches the episode metrics, and safeARC
/// plans with the same indicator on predicted states.
#[test]
fn safeloop_on_drift_counts_the_steps_outside_the_band() {
    let tmp = tempfile::tempdir().unwrap();
    let mut cfg = config_on("Drift-v0-loop", "safeloop", 400);
    cfg.safe.cost_scale = 1.0;
    let rows = train_to_end(&cfg, tmp.path());
    assert_eq!(rows.len(), 2);
    for row in &rows {
        // 100-step episodes of at most cost 1 a step.
        let (episode, rate) = (row["train_episode_cost"], row["train_cost_rate"]);
        assert!((0.0..=100.0).contains(&episode), "{row:?}");
        assert!((0.0..=1.0).contains(&rate), "{row:?}");
        assert!((0.0..=100.0).contains(&row["eval_cost"]), "{row:?}");
    }
    // Uniform wheel speeds up to 10 m/s throw the car out of the band on most steps.
    assert!(rows[0]["train_episode_cost"] > 10.0, "{:?}", rows[0]);
    let last = &rows[1];
    assert!(
        last["plan_cost"].is_finite() && last["plan_cost"] >= 0.0,
        "{last:?}"
    );
    assert!(last["plan_safe_candidates"] <= 20.0, "{last:?}");
}
