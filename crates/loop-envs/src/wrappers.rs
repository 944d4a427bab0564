//! Wrappers: a time limit that truncates (never terminates) and an action repeat that sums reward
//! and cost.

use std::sync::Arc;

use crate::env::{Env, EnvError, EnvSpec, Step, TaskFns};

/// Sets `truncated` once `max_episode_steps` steps have passed since the last reset, as
/// Gymnasium's `TimeLimit` does; `terminated` is passed through untouched.
pub struct TimeLimit {
    inner: Box<dyn Env>,
    spec: EnvSpec,
    elapsed: usize,
}

impl TimeLimit {
    pub fn new(inner: Box<dyn Env>, max_episode_steps: usize) -> Self {
        let mut spec = inner.spec().clone();
        spec.max_episode_steps = Some(max_episode_steps);
        Self {
            inner,
            spec,
            elapsed: 0,
        }
    }

    /// Steps taken since the last reset.
    pub fn elapsed(&self) -> usize {
        self.elapsed
    }

    /// Counts one step of the inner task and truncates it at the limit.
    fn count(&mut self, mut step: Step) -> Step {
        self.elapsed += 1;
        if let Some(max) = self.spec.max_episode_steps
            && self.elapsed >= max
        {
            step.truncated = true;
        }
        step
    }
}

impl Env for TimeLimit {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }
    fn reset(&mut self, seed: Option<u64>) -> Vec<f64> {
        self.elapsed = 0;
        self.inner.reset(seed)
    }
    fn step(&mut self, action: &[f32]) -> Step {
        let step = self.inner.step(action);
        self.count(step)
    }
    fn try_reset(&mut self, seed: Option<u64>) -> Result<Vec<f64>, EnvError> {
        self.elapsed = 0;
        self.inner.try_reset(seed)
    }
    fn try_step(&mut self, action: &[f32]) -> Result<Step, EnvError> {
        let step = self.inner.try_step(action)?;
        Ok(self.count(step))
    }
    fn state(&self) -> Option<Vec<f64>> {
        self.inner.state()
    }
    fn set_state(&mut self, state: &[f64]) -> Result<Vec<f64>, EnvError> {
        self.inner.set_state(state)
    }
    fn task_fns(&self) -> Arc<dyn TaskFns> {
        self.inner.task_fns()
    }
    fn step_seconds(&self) -> Option<f64> {
        self.inner.step_seconds()
    }
    #[cfg(feature = "mujoco")]
    fn scene(&mut self) -> Option<crate::mujoco::Scene<'_>> {
        self.inner.scene()
    }
}

/// Repeats each action `repeat` times, summing reward and cost, and stops early when the inner
/// episode ends. The episode length seen from outside shrinks by the same factor (rounded up).
pub struct ActionRepeat {
    inner: Box<dyn Env>,
    spec: EnvSpec,
    repeat: usize,
}

impl ActionRepeat {
    /// `repeat` must be at least 1.
    pub fn new(inner: Box<dyn Env>, repeat: usize) -> Result<Self, EnvError> {
        if repeat == 0 {
            return Err(EnvError::Setup(
                "action repeat must be at least 1 (set env.action_repeat = 1 for none)".into(),
            ));
        }
        let mut spec = inner.spec().clone();
        spec.max_episode_steps = spec.max_episode_steps.map(|m| m.div_ceil(repeat));
        Ok(Self {
            inner,
            spec,
            repeat,
        })
    }

    /// The repeated steps, each taken by `step` (infallible or fallible).
    fn repeat_steps<E>(
        &mut self,
        action: &[f32],
        mut step: impl FnMut(&mut dyn Env, &[f32]) -> Result<Step, E>,
    ) -> Result<Step, E> {
        let mut total = step(self.inner.as_mut(), action)?;
        for _ in 1..self.repeat {
            if total.terminated || total.truncated {
                break;
            }
            let next = step(self.inner.as_mut(), action)?;
            total.reward += next.reward;
            total.cost += next.cost;
            total.obs = next.obs;
            total.terminated = next.terminated;
            total.truncated = next.truncated;
        }
        Ok(total)
    }
}

impl Env for ActionRepeat {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }
    fn reset(&mut self, seed: Option<u64>) -> Vec<f64> {
        self.inner.reset(seed)
    }
    fn step(&mut self, action: &[f32]) -> Step {
        let Ok(step) = self.repeat_steps(action, |env, a| {
            Ok::<_, std::convert::Infallible>(env.step(a))
        });
        step
    }
    fn try_reset(&mut self, seed: Option<u64>) -> Result<Vec<f64>, EnvError> {
        self.inner.try_reset(seed)
    }
    fn try_step(&mut self, action: &[f32]) -> Result<Step, EnvError> {
        self.repeat_steps(action, |env, a| env.try_step(a))
    }
    fn state(&self) -> Option<Vec<f64>> {
        self.inner.state()
    }
    fn set_state(&mut self, state: &[f64]) -> Result<Vec<f64>, EnvError> {
        self.inner.set_state(state)
    }
    fn task_fns(&self) -> Arc<dyn TaskFns> {
        self.inner.task_fns()
    }
    fn step_seconds(&self) -> Option<f64> {
        self.inner.step_seconds().map(|s| s * self.repeat as f64)
    }
    #[cfg(feature = "mujoco")]
    fn scene(&mut self) -> Option<crate::mujoco::Scene<'_>> {
        self.inner.scene()
    }
}
