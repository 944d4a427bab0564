//! Claw-v1 against PDDM's own DClawTurnEnv (its code unchanged, its own model files, on the
//! `mujoco` 3.17.0 Python bindings): the trajectories in `testdata/claw` were written by
//! `scripts/gen_claw_reference.py`. Ours loads ROBEL 0.1.2's model files instead, so agreement
//! also shows that the two compile to the same model. Observation, full state and reward must
//! have the same bits at every step.
#![cfg(feature = "mujoco")]

use crate::common;

use loop_envs::Env;
use loop_envs::make;
use loop_envs::mujoco::dclaw::{ClawTurn, EPISODE_STEPS, ID, OBS_DIM};
use ndarray::{Array1, Array2};

const CASES: [&str; 3] = ["random", "slow", "near"];

struct Reference {
    start: Vec<f64>,
    actions: Array2<f32>,
    obs: Array2<f64>,
    reward: Array1<f64>,
    qpos: Array2<f64>,
    qvel: Array2<f64>,
}

fn reference(case: &str) -> Reference {
    let f = common::Fixtures::new("claw", case);
    let start: Array1<f64> = f.load("start");
    Reference {
        start: start.to_vec(),
        actions: f.load("actions"),
        obs: f.load("obs"),
        reward: f.load("reward"),
        qpos: f.load("qpos"),
        qvel: f.load("qvel"),
    }
}

fn assert_bits(ours: &[f64], theirs: &[f64], what: &str) {
    common::assert_bits(ours, theirs, "PDDM", what);
}

fn state_row(r: &Reference, t: usize) -> Vec<f64> {
    let mut s: Vec<f64> = r.qpos.row(t).iter().chain(r.qvel.row(t)).copied().collect();
    s.push(r.start[1]);
    s
}

#[test]
fn trajectories_match_pddm_bit_for_bit() {
    let mut env = ClawTurn::new().unwrap();
    for case in CASES {
        let r = reference(case);
        let obs0 = env.reset_to(r.start[0], r.start[1]);
        assert_eq!(obs0.len(), OBS_DIM);
        assert_bits(
            &obs0,
            &r.obs.row(0).to_vec(),
            &format!("{case} obs after reset"),
        );
        assert_bits(
            &env.state().unwrap(),
            &state_row(&r, 0),
            &format!("{case} reset state"),
        );
        for (t, action) in r.actions.rows().into_iter().enumerate() {
            let step = env.step(action.as_slice().unwrap());
            let what = format!("{case} step {t}");
            assert_bits(
                &step.obs,
                &r.obs.row(t + 1).to_vec(),
                &format!("{what} obs"),
            );
            assert_bits(
                &env.state().unwrap(),
                &state_row(&r, t + 1),
                &format!("{what} state"),
            );
            assert_bits(&[step.reward], &[r.reward[t]], &format!("{what} reward"));
            assert!(!step.terminated, "{what}: the task never terminates");
        }
    }
}

#[test]
fn set_state_continues_a_trajectory() {
    // From the reference's state at step 50 our steps follow its trajectory, to rounding: the
    // constraint solver's warm start (the previous step's accelerations) is not part of the
    // state, so the first solves start elsewhere and converge to within their tolerance.
    let r = reference("random");
    let mut env = ClawTurn::new().unwrap();
    env.set_state(&state_row(&r, 50)).unwrap();
    for t in 50..60 {
        let step = env.step(r.actions.row(t).as_slice().unwrap());
        for (i, (a, b)) in step.obs.iter().zip(r.obs.row(t + 1)).enumerate() {
            assert!((a - b).abs() < 1e-9, "step {t} obs[{i}]: {a} vs PDDM {b}");
        }
    }
}

#[test]
fn registry_episode_is_500_steps_from_seeded_resets() {
    let mut env = make(ID).unwrap();
    let a = env.reset(Some(4));
    let b = env.reset(Some(4));
    assert_eq!(a, b);
    // Goal ±U(π/2, π), valve U(−π/4, π/4).
    let (goal, valve) = (a[20], a[18]);
    assert!((std::f64::consts::FRAC_PI_2..std::f64::consts::PI).contains(&goal.abs()));
    assert!(valve.abs() <= std::f64::consts::FRAC_PI_4);
    let zero = [0.0f32; 9];
    for t in 0..EPISODE_STEPS {
        let step = env.step(&zero);
        assert_eq!(step.truncated, t + 1 == EPISODE_STEPS, "step {t}");
        assert!(!step.terminated);
    }
}
