//! MuJoCo tasks against Gymnasium 1.4.0 + MuJoCo 3.17.0, bit for bit: the reference trajectories in
//! `testdata/mujoco` were written by `scripts/gen_mujoco_reference.py` (a fixed qpos/qvel, then 1000
//! fixed float32 actions of which about 9 % of the components lie up to 10 % beyond the bounds).
//! Observation, reward and `terminated` must have the same bits at every step; `truncated` must be
//! set exactly at step 1000. The truncated-observation variants must reproduce the first 27 (Ant)
//! or 45 (Humanoid) observation values and the same rewards.
#![cfg(feature = "mujoco")]

use crate::common;

use loop_envs::make;
use ndarray::{Array1, Array2};

struct Reference {
    state: Vec<f64>,
    actions: Array2<f32>,
    obs: Array2<f64>,
    reward: Array1<f64>,
    terminated: Array1<bool>,
    truncated: Array1<bool>,
}

fn reference(id: &str) -> Reference {
    let f = common::Fixtures::new("mujoco", id);
    let qpos: Array1<f64> = f.load("qpos");
    let qvel: Array1<f64> = f.load("qvel");
    Reference {
        state: qpos.iter().chain(qvel.iter()).copied().collect(),
        actions: f.load("actions"),
        obs: f.load("obs"),
        reward: f.load("reward"),
        terminated: f.load("terminated"),
        truncated: f.load("truncated"),
    }
}

fn assert_bits(ours: &[f64], theirs: &[f64], what: &str) {
    common::assert_bits(ours, theirs, "Gymnasium", what);
}

/// Replays the reference of `ref_id` on task `id`, comparing the first `dim` observation values
/// (all of them when `dim` is `None`).
fn replay(id: &str, ref_id: &str, dim: Option<usize>) {
    let r = reference(ref_id);
    let steps = r.actions.nrows();
    assert_eq!(steps, 1000, "{ref_id}: reference has 1000 steps");
    let dim = dim.unwrap_or(r.obs.ncols());
    let mut env = make(id).unwrap();
    assert_eq!(env.spec().obs_dim(), dim, "{id}: observation size");
    assert_eq!(env.spec().act_dim(), r.actions.ncols(), "{id}: action size");
    env.reset(Some(0));
    let obs0 = env.set_state(&r.state).unwrap();
    let row = |t: usize| r.obs.row(t).as_slice().unwrap()[..dim].to_vec();
    assert_bits(&obs0, &row(0), &format!("{id} obs after set_state"));
    for (t, action) in r.actions.rows().into_iter().enumerate() {
        let step = env.step(action.as_slice().unwrap());
        assert_bits(&step.obs, &row(t + 1), &format!("{id} step {t} obs"));
        assert_bits(
            &[step.reward],
            &[r.reward[t]],
            &format!("{id} step {t} reward"),
        );
        assert_eq!(
            step.terminated, r.terminated[t],
            "{id} step {t}: terminated"
        );
        assert_eq!(step.truncated, r.truncated[t], "{id} step {t}: truncated");
        assert_eq!(step.cost, 0.0, "{id} step {t}: cost");
    }
}

#[test]
fn half_cheetah_matches_gymnasium_bitwise() {
    replay("HalfCheetah-v5", "HalfCheetah-v5", None);
}

#[test]
fn hopper_matches_gymnasium_bitwise() {
    replay("Hopper-v5", "Hopper-v5", None);
}

#[test]
fn walker2d_matches_gymnasium_bitwise() {
    replay("Walker2d-v5", "Walker2d-v5", None);
}

#[test]
fn ant_matches_gymnasium_bitwise() {
    replay("Ant-v5", "Ant-v5", None);
}

#[test]
fn ant_truncated_obs_matches_gymnasium_slice_bitwise() {
    replay("AntTruncatedObs-v5", "Ant-v5", Some(27));
}

#[test]
fn swimmer_matches_gymnasium_bitwise() {
    replay("Swimmer-v5", "Swimmer-v5", None);
}

#[test]
fn inverted_pendulum_matches_gymnasium_bitwise() {
    replay("InvertedPendulum-v5", "InvertedPendulum-v5", None);
}

#[test]
fn humanoid_matches_gymnasium_bitwise() {
    replay("Humanoid-v5", "Humanoid-v5", None);
}

#[test]
fn humanoid_truncated_obs_matches_gymnasium_slice_bitwise() {
    replay("HumanoidTruncatedObs-v5", "Humanoid-v5", Some(45));
}
