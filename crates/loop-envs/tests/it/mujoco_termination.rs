//! Termination functions on observations (what planners use) against the environments' own
//! `terminated`, on real trajectories: the Gymnasium reference rollouts in `testdata/mujoco`, and
//! rollouts of our tasks from random and from deliberately unhealthy states. Also: `cost` is zero.
#![cfg(feature = "mujoco")]

use std::path::PathBuf;

use loop_envs::{Env, make};
use ndarray::{Array1, Array2};
use ndarray_npy::read_npy;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

/// The termination function of `env` on float32 observations, row by row and as one batch.
fn terminal_of(env: &dyn Env, rows: &[Vec<f64>]) -> Vec<bool> {
    let flat: Vec<f32> = rows.iter().flatten().map(|&v| v as f32).collect();
    let mut batch = vec![false; rows.len()];
    env.is_terminal(&flat, &mut batch);
    for (row, &b) in rows.iter().zip(&batch) {
        let one: Vec<f32> = row.iter().map(|&v| v as f32).collect();
        let mut out = [!b];
        env.is_terminal(&one, &mut out);
        assert_eq!(out[0], b, "batched and single-row is_terminal disagree");
    }
    let mut cost = vec![1.0_f32; rows.len()];
    env.cost(&flat, &mut cost);
    assert!(cost.iter().all(|&c| c == 0.0), "cost must be 0");
    batch
}

/// Gymnasium's trajectory of `ref_id`: obs after each step and `terminated`.
fn reference(ref_id: &str, dim: usize) -> (Vec<Vec<f64>>, Vec<bool>) {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("testdata/mujoco")
        .join(ref_id);
    let obs: Array2<f64> = read_npy(dir.join("obs.npy")).unwrap();
    let term: Array1<bool> = read_npy(dir.join("terminated.npy")).unwrap();
    let rows = obs
        .rows()
        .into_iter()
        .skip(1)
        .map(|r| r.as_slice().unwrap()[..dim].to_vec())
        .collect();
    (rows, term.to_vec())
}

/// Rollouts of our task with uniform random actions (some beyond the bounds), resetting on
/// termination; `starts` are states to begin episodes from (then random resets).
fn own_rollouts(
    env: &mut dyn Env,
    steps: usize,
    starts: &[Vec<f64>],
) -> (Vec<Vec<f64>>, Vec<bool>) {
    let mut rng = Pcg64::seed_from_u64(7);
    let space = env.spec().action_space.clone();
    let mut starts = starts.iter();
    let mut begin = |env: &mut dyn Env, seed: u64| {
        env.reset(Some(seed));
        if let Some(s) = starts.next() {
            env.set_state(s).unwrap();
        }
    };
    begin(env, 0);
    let (mut rows, mut terms) = (Vec::new(), Vec::new());
    for t in 0..steps {
        let a: Vec<f32> = (0..space.dim())
            .map(|i| {
                let (lo, hi) = (space.low[i], space.high[i]);
                let mid = (lo + hi) / 2.0;
                (mid + (hi - lo) / 2.0 * rng.random_range(-1.1..1.1)) as f32
            })
            .collect();
        let step = env.step(&a);
        assert_eq!(step.cost, 0.0);
        rows.push(step.obs);
        terms.push(step.terminated);
        if step.terminated || step.truncated {
            begin(env, t as u64 + 1);
        }
    }
    (rows, terms)
}

fn assert_agree(id: &str, what: &str, env: &dyn Env, rows: &[Vec<f64>], terms: &[bool]) {
    let ours = terminal_of(env, rows);
    for (t, (&o, &e)) in ours.iter().zip(terms).enumerate() {
        assert_eq!(
            o,
            e,
            "{id} {what} step {t}: is_terminal(obs) = {o}, environment terminated = {e}; obs {:?}",
            &rows[t][..rows[t].len().min(6)]
        );
    }
}

/// Checks the termination function of `id` on Gymnasium's trajectory and on our own rollouts, and
/// that both outcomes occur where `expect_both` says so.
fn check(id: &str, ref_id: &str, unhealthy_starts: &[Vec<f64>], expect_both: bool) {
    let mut env = make(id).unwrap();
    let dim = env.spec().obs_dim();
    let (rows, terms) = reference(ref_id, dim);
    assert_agree(id, "Gymnasium trajectory", env.as_ref(), &rows, &terms);
    let (own, own_terms) = own_rollouts(env.as_mut(), 1500, unhealthy_starts);
    assert_agree(id, "own rollouts", env.as_ref(), &own, &own_terms);
    let all: Vec<bool> = terms.iter().chain(&own_terms).copied().collect();
    if expect_both {
        assert!(all.iter().any(|&t| t), "{id}: no terminal step seen");
        assert!(all.iter().any(|&t| !t), "{id}: no non-terminal step seen");
    } else {
        assert!(all.iter().all(|&t| !t), "{id}: never terminates");
    }
}

/// The default state of `id` after reset(seed 0) with `edit` applied.
fn state_with(id: &str, edit: impl Fn(&mut Vec<f64>)) -> Vec<f64> {
    let mut env = make(id).unwrap();
    env.reset(Some(0));
    let mut s = env.state().unwrap();
    edit(&mut s);
    s
}

#[test]
fn half_cheetah_never_terminates() {
    check("HalfCheetah-v5", "HalfCheetah-v5", &[], false);
}

#[test]
fn swimmer_never_terminates() {
    check("Swimmer-v5", "Swimmer-v5", &[], false);
}

#[test]
fn hopper_termination_matches_environment() {
    // qpos = [x, z, angle, thigh, leg, foot]; start tilted, then very fast (|qvel| > 100 is
    // unhealthy in the simulator but clipped to 10 in the observation: the termination function
    // cannot see it, so that case is excluded here and documented on `HopperTerminal`).
    let tilted = state_with("Hopper-v5", |s| s[2] = 0.25);
    let low = state_with("Hopper-v5", |s| s[1] = 0.6);
    check("Hopper-v5", "Hopper-v5", &[tilted, low], true);
}

#[test]
fn walker2d_termination_matches_environment() {
    let high = state_with("Walker2d-v5", |s| s[1] = 2.1);
    let tilted = state_with("Walker2d-v5", |s| s[2] = -1.05);
    check("Walker2d-v5", "Walker2d-v5", &[high, tilted], true);
}

#[test]
fn ant_termination_matches_environment() {
    // qpos[2] is the torso height: start above 1.0 (falls through the healthy band) and at 0.2.
    let high = state_with("Ant-v5", |s| s[2] = 1.3);
    let low = state_with("Ant-v5", |s| s[2] = 0.15);
    check("Ant-v5", "Ant-v5", &[high.clone(), low.clone()], true);
    check("AntTruncatedObs-v5", "Ant-v5", &[high, low], true);
}

#[test]
fn inverted_pendulum_termination_matches_environment() {
    check("InvertedPendulum-v5", "InvertedPendulum-v5", &[], true);
}

#[test]
fn humanoid_termination_matches_environment() {
    let high = state_with("Humanoid-v5", |s| s[2] = 2.3);
    check(
        "Humanoid-v5",
        "Humanoid-v5",
        std::slice::from_ref(&high),
        true,
    );
    check("HumanoidTruncatedObs-v5", "Humanoid-v5", &[high], true);
}

#[test]
fn termination_thresholds_on_synthetic_observations() {
    let t = |id: &str, obs: Vec<f32>| {
        let env = make(id).unwrap();
        let mut full = vec![0.0_f32; env.spec().obs_dim()];
        full[..obs.len()].copy_from_slice(&obs);
        let mut out = [false];
        env.is_terminal(&full, &mut out);
        out[0]
    };
    // Hopper: z > 0.7, |angle| < 0.2, |obs[1:]| < 100, finite.
    assert!(!t("Hopper-v5", vec![1.25, 0.0]));
    assert!(t("Hopper-v5", vec![0.7, 0.0]));
    assert!(t("Hopper-v5", vec![1.25, 0.2]));
    assert!(t("Hopper-v5", vec![1.25, 0.0, 100.0]));
    assert!(t("Hopper-v5", vec![f32::NAN, 0.0]));
    // Walker2d: 0.8 < z < 2, |angle| < 1.
    assert!(!t("Walker2d-v5", vec![1.25, 0.5]));
    assert!(t("Walker2d-v5", vec![2.0, 0.0]));
    assert!(t("Walker2d-v5", vec![0.8, 0.0]));
    assert!(t("Walker2d-v5", vec![1.25, -1.0]));
    // Ant: 0.2 <= z <= 1 (inclusive), finite state.
    assert!(!t("Ant-v5", vec![1.0]));
    assert!(!t("Ant-v5", vec![0.2]));
    assert!(t("Ant-v5", vec![1.01]));
    assert!(t("Ant-v5", vec![0.5, f32::INFINITY]));
    assert!(t("AntTruncatedObs-v5", vec![0.1]));
    // Humanoid: 1 < z < 2.
    assert!(!t("Humanoid-v5", vec![1.4]));
    assert!(t("Humanoid-v5", vec![1.0]));
    assert!(t("HumanoidTruncatedObs-v5", vec![2.0]));
    // InvertedPendulum: |angle| > 0.2 or non-finite.
    assert!(!t("InvertedPendulum-v5", vec![0.0, 0.2]));
    assert!(t("InvertedPendulum-v5", vec![0.0, -0.21]));
    assert!(t("InvertedPendulum-v5", vec![f32::NAN, 0.0]));
    // Never terminal.
    assert!(!t("HalfCheetah-v5", vec![1e9, f32::NAN]));
    assert!(!t("Swimmer-v5", vec![1e9, f32::NAN]));
}
