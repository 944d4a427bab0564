//! `Humanoid-v5` (348 observations: `qpos[2:]`, `qvel`, `cinert`, `cvel`, `qfrc_actuator[6:]` and
//! `cfrc_ext` of bodies 1..) and `HumanoidTruncatedObs-v5` (`qpos[2:] ++ qvel`, 45 values; same
//! dynamics and reward, as Gymnasium's `Humanoid-v5` with the four `include_*_in_observation`
//! switches off).
//!
//! Reward: `1.25 *` x velocity of the centre of mass + 5 while healthy (`1 < z < 2`)
//! - `0.1 * sum(ctrl^2)` (float64: Gymnasium squares `data.ctrl`, not the action)
//! - `min(5e-7 * sum(cfrc_ext^2), 10)`.

use std::sync::Arc;

use super::numpy::{sum, sum_iter, sum_of_squares};
use super::{ResetNoise, Sim, Task, rows};
use crate::env::TaskFns;

/// Number of `qpos[2:] ++ qvel` entries, the truncated observation.
const TRUNCATED_DIM: usize = 45;

/// Gymnasium's `mass_center`: `einsum("b,bj->j", body_mass, xipos) / body_mass.sum()`, x and y.
/// numpy's einsum accumulates over bodies in order, starting from zero.
fn mass_center(sim: &Sim) -> [f64; 2] {
    let mass = sim.model().body_mass();
    let xipos = sim.data().xipos();
    let mut num = [0.0_f64; 3];
    for (m, p) in mass.iter().zip(xipos) {
        for (n, x) in num.iter_mut().zip(p) {
            *n += m * x;
        }
    }
    let denom = sum(mass);
    [num[0] / denom, num[1] / denom]
}

fn healthy(sim: &Sim) -> bool {
    let z = sim.data().qpos()[2];
    1.0 < z && z < 2.0
}

fn outcome(sim: &Sim, velocity: [f64; 2], _action: &[f32]) -> (f64, bool) {
    let d = sim.data();
    let healthy = healthy(sim);
    let forward = 1.25 * velocity[0];
    let rewards = forward + if healthy { 5.0 } else { 0.0 };
    let ctrl_cost = 0.1 * sum_of_squares(d.ctrl());
    let cfrc = d.cfrc_ext().as_flattened();
    let contact = 5e-7 * sum_iter(cfrc.iter().map(|&f| f * f));
    let contact_cost = contact.clamp(f64::NEG_INFINITY, 10.0);
    (rewards - (ctrl_cost + contact_cost), !healthy)
}

fn observe_state(sim: &Sim, obs: &mut Vec<f64>) {
    let d = sim.data();
    obs.extend_from_slice(&d.qpos()[2..]);
    obs.extend_from_slice(d.qvel());
}

/// `Humanoid-v5`: 348 observations, 17 actions.
pub struct Humanoid;

impl Task for Humanoid {
    const ID: &'static str = "Humanoid-v5";
    const XML: &'static str = "humanoid.xml";
    const FRAME_SKIP: usize = 5;
    const NOISE: ResetNoise = ResetNoise::Uniform(1e-2);
    const SOURCE: &'static str = "humanoid_v5.py";

    fn position(sim: &Sim) -> [f64; 2] {
        mass_center(sim)
    }
    fn observe(sim: &Sim, obs: &mut Vec<f64>) {
        observe_state(sim, obs);
        let d = sim.data();
        obs.extend_from_slice(d.cinert()[1..].as_flattened());
        obs.extend_from_slice(d.cvel()[1..].as_flattened());
        obs.extend_from_slice(&d.qfrc_actuator()[6..]);
        obs.extend_from_slice(d.cfrc_ext()[1..].as_flattened());
    }
    fn outcome(sim: &Sim, velocity: [f64; 2], action: &[f32], _: &[f64]) -> (f64, bool) {
        outcome(sim, velocity, action)
    }
    fn task_fns() -> Arc<dyn TaskFns> {
        Arc::new(HumanoidTerminal)
    }
}

/// `HumanoidTruncatedObs-v5`: `Humanoid-v5` observing only `qpos[2:] ++ qvel` (45 values).
pub struct HumanoidTruncatedObs;

impl Task for HumanoidTruncatedObs {
    const ID: &'static str = "HumanoidTruncatedObs-v5";
    const XML: &'static str = "humanoid.xml";
    const FRAME_SKIP: usize = 5;
    const NOISE: ResetNoise = ResetNoise::Uniform(1e-2);
    const SOURCE: &'static str = "humanoid_v5.py (qpos[2:] and qvel observed only)";

    fn position(sim: &Sim) -> [f64; 2] {
        mass_center(sim)
    }
    fn observe(sim: &Sim, obs: &mut Vec<f64>) {
        observe_state(sim, obs);
        debug_assert_eq!(obs.len(), TRUNCATED_DIM);
    }
    fn outcome(sim: &Sim, velocity: [f64; 2], action: &[f32], _: &[f64]) -> (f64, bool) {
        outcome(sim, velocity, action)
    }
    fn task_fns() -> Arc<dyn TaskFns> {
        Arc::new(HumanoidTerminal)
    }
}

/// Humanoid's termination on observations (full or truncated): terminal when `z = obs[0]` is
/// outside (1.0, 2.0) (a NaN is outside); compared in float32.
#[derive(Debug, Clone, Copy, Default)]
pub struct HumanoidTerminal;

impl TaskFns for HumanoidTerminal {
    fn is_terminal(&self, obs: &[f32], out: &mut [bool]) {
        rows(obs, out, |o| {
            let z = o[0];
            !(1.0 < z && z < 2.0)
        })
    }
}
