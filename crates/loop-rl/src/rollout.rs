//! Open-loop rollouts from a set state: the `loop-rl env rollout` command and parity checks.

use ndarray::{Array1, Array2};

use crate::error::{Error, Result};

/// What a rollout of T actions produced.
#[derive(Debug, Clone, PartialEq)]
pub struct Rollout {
    /// [T+1, obs_dim]: the observation of the set state, then one per step.
    pub obs: Array2<f64>,
    pub reward: Array1<f64>,
    pub terminated: Array1<bool>,
    pub truncated: Array1<bool>,
}

/// Makes `env_id` (with its time limit), resets it with seed 0, sets `state` and applies every row
/// of `actions`, continuing past terminations so that all T rows exist. A non-finite value in the
/// state or the actions is an error naming where it is (MuJoCo would reset itself silently).
pub fn rollout(env_id: &str, state: &[f64], actions: &Array2<f32>) -> Result<Rollout> {
    let mut env = loop_envs::make(env_id)?;
    let act_dim = env.spec().act_dim();
    check_actions(env_id, act_dim, actions)?;
    if let Some(i) = state.iter().position(|v| !v.is_finite()) {
        return Err(Error::Input(format!(
            "the initial state holds a non-finite value ({}) at index {i}; every value must be finite",
            state[i]
        )));
    }
    env.reset(Some(0));
    let first = env.set_state(state)?;
    let t_len = actions.nrows();
    let mut obs = Array2::zeros((t_len + 1, first.len()));
    obs.row_mut(0).assign(&Array1::from(first));
    let mut reward = Array1::zeros(t_len);
    let mut terminated = Array1::from_elem(t_len, false);
    let mut truncated = Array1::from_elem(t_len, false);
    let mut action = vec![0f32; act_dim];
    for (t, row) in actions.rows().into_iter().enumerate() {
        action.iter_mut().zip(row).for_each(|(a, v)| *a = *v);
        let step = env.step(&action);
        obs.row_mut(t + 1).assign(&Array1::from(step.obs));
        reward[t] = step.reward;
        terminated[t] = step.terminated;
        truncated[t] = step.truncated;
    }
    Ok(Rollout {
        obs,
        reward,
        terminated,
        truncated,
    })
}

/// Checks user-given actions for `env_id`: `[T, act_dim]`, every value finite.
pub fn check_actions(env_id: &str, act_dim: usize, actions: &Array2<f32>) -> Result<()> {
    if actions.ncols() != act_dim {
        return Err(Error::Input(format!(
            "actions have {} columns, {env_id} takes {act_dim}-dimensional actions (shape must be [T, {act_dim}])",
            actions.ncols()
        )));
    }
    for (t, row) in actions.rows().into_iter().enumerate() {
        if let Some(j) = row.iter().position(|v| !v.is_finite()) {
            return Err(Error::Input(format!(
                "the actions hold a non-finite value ({}) in row {t}, column {j}; every action must be finite",
                row[j]
            )));
        }
    }
    Ok(())
}
