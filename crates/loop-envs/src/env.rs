//! The environment API: Gymnasium's `reset`/`step` with `terminated` and `truncated` kept apart,
//! a settable physical state, and batched termination and cost functions on observations for
//! planners.

use std::sync::Arc;

use crate::space::BoxSpace;

/// What one environment step returns.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    pub obs: Vec<f64>,
    pub reward: f64,
    /// Safety cost of this step (0 for tasks without constraints).
    pub cost: f64,
    /// The MDP reached a terminal state: do not bootstrap past it.
    pub terminated: bool,
    /// The episode was cut (time limit): bootstrap as usual.
    pub truncated: bool,
}

/// Static description of a task.
#[derive(Debug, Clone)]
pub struct EnvSpec {
    /// Registry id with its version, e.g. `Pendulum-v1`.
    pub id: String,
    /// Where the semantics come from, written into result files (e.g. "Gymnasium 1.4.0").
    pub source: String,
    pub observation_space: BoxSpace,
    pub action_space: BoxSpace,
    /// The time limit that `registry::make` wraps the task with.
    pub max_episode_steps: Option<usize>,
    /// Length of the vector that `state`/`set_state` use, if the state can be set.
    pub state_dim: Option<usize>,
}

impl EnvSpec {
    pub fn obs_dim(&self) -> usize {
        self.observation_space.dim()
    }
    pub fn act_dim(&self) -> usize {
        self.action_space.dim()
    }
}

/// Errors of environment construction and state setting.
#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    #[error("unknown environment id `{id}`; known ids: {}", known.join(", "))]
    UnknownId { id: String, known: Vec<String> },
    #[error("`{id}` has no settable state")]
    StateUnsupported { id: String },
    #[error("state for `{id}` must have {expected} values, got {got}")]
    StateShape {
        id: String,
        expected: usize,
        got: usize,
    },
    #[error("state for `{id}` contains a non-finite value at index {index}")]
    StateNotFinite { id: String, index: usize },
    #[error("{0}")]
    Setup(String),
    /// An environment implemented outside Rust (a Python `gymnasium.Env` behind the bindings)
    /// failed or returned something unusable; the text names what and the fix.
    #[error("{0}")]
    Foreign(String),
}

/// Functions of predicted observations that planners need: they see observations only, never the
/// simulator. Batched: `obs` holds `out.len()` rows of `obs_dim` values.
pub trait TaskFns: Send + Sync {
    /// Whether each observation is terminal (the default: never).
    fn is_terminal(&self, obs: &[f32], out: &mut [bool]) {
        let _ = obs;
        out.fill(false);
    }
    /// Safety cost of each observation (the default: zero).
    fn cost(&self, obs: &[f32], out: &mut [f32]) {
        let _ = obs;
        out.fill(0.0);
    }
}

/// Termination and cost functions for tasks that never terminate and have no cost.
#[derive(Debug, Clone, Copy, Default)]
pub struct NeverTerminal;
impl TaskFns for NeverTerminal {}

/// A Gymnasium-style environment. Observations are f64 (as the simulators produce them); actions are
/// f32 (as policies produce them, and as Gymnasium's float32 action spaces hand them to the task).
pub trait Env: Send {
    fn spec(&self) -> &EnvSpec;

    /// Starts an episode. `Some(seed)` reseeds the task's own random stream; `None` continues it.
    fn reset(&mut self, seed: Option<u64>) -> Vec<f64>;

    /// Applies one action. `action.len()` must equal the action dimension (checked by callers that
    /// take user input; a wrong length here is a programming error and panics).
    fn step(&mut self, action: &[f32]) -> Step;

    /// [`Env::reset`] for callers that can report a failure: an environment whose steps can fail
    /// (user code behind a foreign-language binding) overrides the two `try_` methods; the
    /// native tasks never fail.
    fn try_reset(&mut self, seed: Option<u64>) -> Result<Vec<f64>, EnvError> {
        Ok(self.reset(seed))
    }

    /// [`Env::step`] for callers that can report a failure (see [`Env::try_reset`]).
    fn try_step(&mut self, action: &[f32]) -> Result<Step, EnvError> {
        Ok(self.step(action))
    }

    /// The physical state (for MuJoCo tasks `qpos ++ qvel`), if it can be read.
    fn state(&self) -> Option<Vec<f64>> {
        None
    }

    /// Sets the physical state and returns the observation of that state.
    fn set_state(&mut self, state: &[f64]) -> Result<Vec<f64>, EnvError> {
        let _ = state;
        Err(EnvError::StateUnsupported {
            id: self.spec().id.clone(),
        })
    }

    /// The task's termination and cost functions on observations, shareable with planners.
    fn task_fns(&self) -> Arc<dyn TaskFns>;

    /// Batched termination function on observations (see [`TaskFns::is_terminal`]).
    fn is_terminal(&self, obs: &[f32], out: &mut [bool]) {
        self.task_fns().is_terminal(obs, out)
    }

    /// Batched cost function on observations (see [`TaskFns::cost`]).
    fn cost(&self, obs: &[f32], out: &mut [f32]) {
        self.task_fns().cost(obs, out)
    }

    /// Simulated seconds that one step spans (a video's frame interval), if the task has a clock.
    fn step_seconds(&self) -> Option<f64> {
        None
    }

    /// The MuJoCo scene of the current state, for [`crate::render::Renderer`]; `None` for tasks
    /// without one.
    #[cfg(feature = "mujoco")]
    fn scene(&mut self) -> Option<crate::mujoco::Scene<'_>> {
        None
    }
}

/// Checks a user-given state vector against a spec: length and finiteness.
pub fn check_state(spec: &EnvSpec, state: &[f64]) -> Result<(), EnvError> {
    let expected = spec.state_dim.ok_or_else(|| EnvError::StateUnsupported {
        id: spec.id.clone(),
    })?;
    if state.len() != expected {
        return Err(EnvError::StateShape {
            id: spec.id.clone(),
            expected,
            got: state.len(),
        });
    }
    if let Some(index) = state.iter().position(|v| !v.is_finite()) {
        return Err(EnvError::StateNotFinite {
            id: spec.id.clone(),
            index,
        });
    }
    Ok(())
}
