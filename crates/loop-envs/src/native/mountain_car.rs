//! `MountainCarContinuous-v0`: Gymnasium 1.4.0's `classic_control/continuous_mountain_car.py`,
//! 999-step episodes.
//!
//! The Python source mixes numpy float32 and float64 scalars with Python floats, and the result of
//! each operation depends on numpy's promotion rules (NEP 50: a Python float adopts the numpy
//! operand's precision). The state is float64 right after `reset` and float32 after every step.
//! [`Num`] tracks the kind of every intermediate so that the trajectory matches to the last bit.

use std::sync::Arc;

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

use crate::env::{Env, EnvError, EnvSpec, Step, TaskFns, check_state};
use crate::space::BoxSpace;

const MIN_ACTION: f64 = -1.0;
const MAX_ACTION: f64 = 1.0;
const MIN_POSITION: f64 = -1.2;
const MAX_POSITION: f64 = 0.6;
const MAX_SPEED: f64 = 0.07;
const GOAL_POSITION: f64 = 0.45;
const GOAL_VELOCITY: f64 = 0.0;
const POWER: f64 = 0.0015;

pub const ID: &str = "MountainCarContinuous-v0";
pub const MAX_EPISODE_STEPS: usize = 999;

/// A scalar as the Python source holds it: a numpy float32, a numpy float64 or a Python float.
#[derive(Debug, Clone, Copy)]
enum Num {
    F32(f32),
    F64(f64),
    Py(f64),
}

impl Num {
    fn value(self) -> f64 {
        match self {
            Num::F32(v) => v as f64,
            Num::F64(v) | Num::Py(v) => v,
        }
    }

    /// `self + other` (or `- other` with `sign = -1`) under NEP 50.
    fn add(self, other: Num, sign: f64) -> Num {
        use Num::*;
        match (self, other) {
            (F32(a), F32(b)) => F32(a + sign as f32 * b),
            (F32(a), Py(b)) => F32(a + sign as f32 * b as f32),
            (Py(a), F32(b)) => F32(a as f32 + sign as f32 * b),
            (Py(a), Py(b)) => Py(a + sign * b),
            (a, b) => F64(a.value() + sign * b.value()),
        }
    }

    /// `self > other` with `other` a Python float, compared in `self`'s precision.
    fn gt(self, other: f64) -> bool {
        match self {
            Num::F32(v) => v > other as f32,
            Num::F64(v) | Num::Py(v) => v > other,
        }
    }

    fn lt(self, other: f64) -> bool {
        match self {
            Num::F32(v) => v < other as f32,
            Num::F64(v) | Num::Py(v) => v < other,
        }
    }

    fn ge(self, other: f64) -> bool {
        !self.lt(other) && !self.value().is_nan()
    }

    fn eq(self, other: f64) -> bool {
        match self {
            Num::F32(v) => v == other as f32,
            Num::F64(v) | Num::Py(v) => v == other,
        }
    }
}

/// The car's state, `[position, velocity]`.
pub struct MountainCarContinuous {
    spec: EnvSpec,
    position: Num,
    velocity: Num,
    rng: Pcg64,
}

impl Default for MountainCarContinuous {
    fn default() -> Self {
        Self::new()
    }
}

impl MountainCarContinuous {
    pub fn new() -> Self {
        let spec = EnvSpec {
            id: ID.into(),
            source: "native Rust, Gymnasium 1.4.0 continuous_mountain_car.py equations".into(),
            observation_space: BoxSpace::new(
                vec![MIN_POSITION as f32 as f64, -MAX_SPEED as f32 as f64],
                vec![MAX_POSITION as f32 as f64, MAX_SPEED as f32 as f64],
            ),
            action_space: BoxSpace::uniform(1, MIN_ACTION, MAX_ACTION),
            max_episode_steps: Some(MAX_EPISODE_STEPS),
            state_dim: Some(2),
        };
        Self {
            spec,
            position: Num::F64(0.0),
            velocity: Num::F64(0.0),
            rng: Pcg64::seed_from_u64(0),
        }
    }

    fn obs(&self) -> Vec<f64> {
        vec![
            self.position.value() as f32 as f64,
            self.velocity.value() as f32 as f64,
        ]
    }
}

impl Env for MountainCarContinuous {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: Option<u64>) -> Vec<f64> {
        if let Some(seed) = seed {
            self.rng = Pcg64::seed_from_u64(seed);
        }
        self.position = Num::F64(self.rng.random_range(-0.6..-0.4));
        self.velocity = Num::F64(0.0);
        self.obs()
    }

    fn step(&mut self, action: &[f32]) -> Step {
        assert_eq!(
            action.len(),
            1,
            "MountainCarContinuous-v0 takes a 1-dimensional action"
        );
        let a = action[0];
        // force = min(max(action[0], -1.0), 1.0): Python's max/min return their first argument
        // unless the second compares strictly greater/less.
        let mut force = Num::F32(a);
        if force.lt(MIN_ACTION) {
            force = Num::Py(MIN_ACTION);
        }
        if force.gt(MAX_ACTION) {
            force = Num::Py(MAX_ACTION);
        }
        let push = match force {
            Num::F32(f) => Num::F32(f * POWER as f32),
            other => Num::Py(other.value() * POWER),
        };
        let three_pos = match self.position {
            Num::F32(p) => (3.0_f32 * p) as f64,
            other => 3.0 * other.value(),
        };
        let gravity = Num::Py(0.0025 * three_pos.cos());
        let dv = push.add(gravity, -1.0);
        let mut velocity = self.velocity.add(dv, 1.0);
        if velocity.gt(MAX_SPEED) {
            velocity = Num::Py(MAX_SPEED);
        }
        if velocity.lt(-MAX_SPEED) {
            velocity = Num::Py(-MAX_SPEED);
        }
        let mut position = self.position.add(velocity, 1.0);
        if position.gt(MAX_POSITION) {
            position = Num::Py(MAX_POSITION);
        }
        if position.lt(MIN_POSITION) {
            position = Num::Py(MIN_POSITION);
        }
        if position.eq(MIN_POSITION) && velocity.lt(0.0) {
            velocity = Num::Py(0.0);
        }
        let terminated = position.ge(GOAL_POSITION) && velocity.ge(GOAL_VELOCITY);
        let mut reward = if terminated { 100.0 } else { 0.0 };
        reward -= (a as f64).powi(2) * 0.1;
        self.position = Num::F32(position.value() as f32);
        self.velocity = Num::F32(velocity.value() as f32);
        Step {
            obs: self.obs(),
            reward,
            cost: 0.0,
            terminated,
            truncated: false,
        }
    }

    fn state(&self) -> Option<Vec<f64>> {
        Some(vec![self.position.value(), self.velocity.value()])
    }

    fn set_state(&mut self, state: &[f64]) -> Result<Vec<f64>, EnvError> {
        check_state(&self.spec, state)?;
        // As `env.unwrapped.state = np.array([p, v])`: a float64 array until the next step.
        self.position = Num::F64(state[0]);
        self.velocity = Num::F64(state[1]);
        Ok(self.obs())
    }

    fn task_fns(&self) -> Arc<dyn TaskFns> {
        Arc::new(MountainCarGoal)
    }
}

/// Termination on observations: the goal is reached (position ≥ 0.45 with velocity ≥ 0).
#[derive(Debug, Clone, Copy)]
pub struct MountainCarGoal;

impl TaskFns for MountainCarGoal {
    fn is_terminal(&self, obs: &[f32], out: &mut [bool]) {
        for (row, done) in obs.chunks_exact(2).zip(out.iter_mut()) {
            *done = row[0] >= GOAL_POSITION as f32 && row[1] >= GOAL_VELOCITY as f32;
        }
    }
}
