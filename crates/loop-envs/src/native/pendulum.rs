//! `Pendulum-v1`: Gymnasium 1.4.0's `classic_control/pendulum.py` (g = 10), 200-step episodes.
//!
//! The arithmetic mirrors numpy's type promotion in the Python source: the clipped action stays
//! float32 where it is multiplied by Python scalars (`3.0 * u`, `0.001 * u**2`), everything else is
//! float64, and the observation is cast to float32.

use std::f64::consts::PI;
use std::sync::Arc;

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

use crate::env::{Env, EnvError, EnvSpec, NeverTerminal, Step, TaskFns, check_state};
use crate::space::BoxSpace;

const MAX_SPEED: f64 = 8.0;
const MAX_TORQUE: f32 = 2.0;
const DT: f64 = 0.05;
const G: f64 = 10.0;
const M: f64 = 1.0;
const L: f64 = 1.0;

pub const ID: &str = "Pendulum-v1";
pub const MAX_EPISODE_STEPS: usize = 200;

/// Inverted pendulum swing-up; state `[theta, theta_dot]`.
pub struct Pendulum {
    spec: EnvSpec,
    theta: f64,
    theta_dot: f64,
    rng: Pcg64,
}

impl Default for Pendulum {
    fn default() -> Self {
        Self::new()
    }
}

impl Pendulum {
    pub fn new() -> Self {
        let spec = EnvSpec {
            id: ID.into(),
            source: "native Rust, Gymnasium 1.4.0 pendulum.py equations".into(),
            observation_space: BoxSpace::new(
                vec![-1.0, -1.0, -MAX_SPEED],
                vec![1.0, 1.0, MAX_SPEED],
            ),
            action_space: BoxSpace::uniform(1, -(MAX_TORQUE as f64), MAX_TORQUE as f64),
            max_episode_steps: Some(MAX_EPISODE_STEPS),
            state_dim: Some(2),
        };
        Self {
            spec,
            theta: 0.0,
            theta_dot: 0.0,
            rng: Pcg64::seed_from_u64(0),
        }
    }

    fn obs(&self) -> Vec<f64> {
        vec![
            self.theta.cos() as f32 as f64,
            self.theta.sin() as f32 as f64,
            self.theta_dot as f32 as f64,
        ]
    }
}

/// `((x + pi) % (2 pi)) - pi` with Python's floored modulo.
pub fn angle_normalize(x: f64) -> f64 {
    (x + PI).rem_euclid(2.0 * PI) - PI
}

impl Env for Pendulum {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: Option<u64>) -> Vec<f64> {
        if let Some(seed) = seed {
            self.rng = Pcg64::seed_from_u64(seed);
        }
        self.theta = self.rng.random_range(-PI..PI);
        self.theta_dot = self.rng.random_range(-1.0..1.0);
        self.obs()
    }

    fn step(&mut self, action: &[f32]) -> Step {
        assert_eq!(action.len(), 1, "Pendulum-v1 takes a 1-dimensional action");
        let u = action[0].clamp(-MAX_TORQUE, MAX_TORQUE);
        let (th, thdot) = (self.theta, self.theta_dot);
        let costs =
            angle_normalize(th).powi(2) + 0.1 * (thdot * thdot) + (0.001_f32 * (u * u)) as f64;
        let torque_term = ((3.0 / (M * L * L)) as f32 * u) as f64;
        let new_thdot = (thdot + (3.0 * G / (2.0 * L) * th.sin() + torque_term) * DT)
            .clamp(-MAX_SPEED, MAX_SPEED);
        self.theta = th + new_thdot * DT;
        self.theta_dot = new_thdot;
        Step {
            obs: self.obs(),
            reward: -costs,
            cost: 0.0,
            terminated: false,
            truncated: false,
        }
    }

    fn state(&self) -> Option<Vec<f64>> {
        Some(vec![self.theta, self.theta_dot])
    }

    fn set_state(&mut self, state: &[f64]) -> Result<Vec<f64>, EnvError> {
        check_state(&self.spec, state)?;
        self.theta = state[0];
        self.theta_dot = state[1];
        Ok(self.obs())
    }

    fn task_fns(&self) -> Arc<dyn TaskFns> {
        Arc::new(NeverTerminal)
    }
}
