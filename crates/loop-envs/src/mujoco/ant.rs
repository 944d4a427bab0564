//! `Ant-v5` (105 observations: `qpos[2:]`, `qvel`, clipped contact forces of bodies 1..) and
//! `AntTruncatedObs-v5` (the 27 observations without contact forces; same dynamics and reward, as
//! Gymnasium's `Ant-v5` with `include_cfrc_ext_in_observation=False`).
//!
//! Reward: x velocity of the torso's frame (`xpos` of body 1) + 1 while healthy
//! - `0.5 * sum(action^2)` (float32) - `5e-4 * sum(clip(cfrc_ext, -1, 1)^2)` over all bodies.
//!   Healthy: the state is finite and `0.2 <= z <= 1.0`.

use std::sync::Arc;

use super::locomotion::ctrl_cost_f32;
use super::numpy::sum_iter;
use super::{ResetNoise, Sim, Task, rows};
use crate::env::TaskFns;

/// Number of `qpos[2:] ++ qvel` entries, the truncated observation.
const TRUNCATED_DIM: usize = 27;

fn torso_xy(sim: &Sim) -> [f64; 2] {
    let p = sim.data().xpos()[1];
    [p[0], p[1]]
}

fn healthy(sim: &Sim) -> bool {
    let d = sim.data();
    let finite = d.qpos().iter().chain(d.qvel()).all(|v| v.is_finite());
    let z = d.qpos()[2];
    finite && (0.2..=1.0).contains(&z)
}

fn clipped_contact(f: f64) -> f64 {
    f.clamp(-1.0, 1.0)
}

/// `5e-4 * np.sum(np.square(np.clip(cfrc_ext, -1, 1)))` over the (nbody, 6) array.
fn contact_cost(sim: &Sim) -> f64 {
    let cfrc = sim.data().cfrc_ext().as_flattened();
    5e-4 * sum_iter(cfrc.iter().map(|&f| {
        let c = clipped_contact(f);
        c * c
    }))
}

fn outcome(sim: &Sim, velocity: [f64; 2], action: &[f32]) -> (f64, bool) {
    let healthy = healthy(sim);
    let forward = velocity[0] * 1.0;
    let rewards = forward + if healthy { 1.0 } else { 0.0 };
    let costs = ctrl_cost_f32(0.5, action) as f64 + contact_cost(sim);
    (rewards - costs, !healthy)
}

fn observe_state(sim: &Sim, obs: &mut Vec<f64>) {
    let d = sim.data();
    obs.extend_from_slice(&d.qpos()[2..]);
    obs.extend_from_slice(d.qvel());
}

/// `Ant-v5`: 105 observations, 8 actions.
pub struct Ant;

impl Task for Ant {
    const ID: &'static str = "Ant-v5";
    const XML: &'static str = "ant.xml";
    const FRAME_SKIP: usize = 5;
    const NOISE: ResetNoise = ResetNoise::UniformNormal(0.1);
    const SOURCE: &'static str = "ant_v5.py";

    fn position(sim: &Sim) -> [f64; 2] {
        torso_xy(sim)
    }
    fn observe(sim: &Sim, obs: &mut Vec<f64>) {
        observe_state(sim, obs);
        let cfrc = sim.data().cfrc_ext();
        obs.extend(cfrc[1..].iter().flatten().map(|&f| clipped_contact(f)));
    }
    fn outcome(sim: &Sim, velocity: [f64; 2], action: &[f32], _: &[f64]) -> (f64, bool) {
        outcome(sim, velocity, action)
    }
    fn task_fns() -> Arc<dyn TaskFns> {
        Arc::new(AntTerminal)
    }
}

/// `AntTruncatedObs-v5`: `Ant-v5` observing only `qpos[2:] ++ qvel` (27 values).
pub struct AntTruncatedObs;

impl Task for AntTruncatedObs {
    const ID: &'static str = "AntTruncatedObs-v5";
    const XML: &'static str = "ant.xml";
    const FRAME_SKIP: usize = 5;
    const NOISE: ResetNoise = ResetNoise::UniformNormal(0.1);
    const SOURCE: &'static str = "ant_v5.py (include_cfrc_ext_in_observation=False)";

    fn position(sim: &Sim) -> [f64; 2] {
        torso_xy(sim)
    }
    fn observe(sim: &Sim, obs: &mut Vec<f64>) {
        observe_state(sim, obs);
        debug_assert_eq!(obs.len(), TRUNCATED_DIM);
    }
    fn outcome(sim: &Sim, velocity: [f64; 2], action: &[f32], _: &[f64]) -> (f64, bool) {
        outcome(sim, velocity, action)
    }
    fn task_fns() -> Arc<dyn TaskFns> {
        Arc::new(AntTerminal)
    }
}

/// Ant's termination on observations (full or truncated): terminal when `z = obs[0]` is outside
/// [0.2, 1.0] or any of `qpos[2:] ++ qvel` (the first 27 values) is not finite; compared in
/// float32.
#[derive(Debug, Clone, Copy, Default)]
pub struct AntTerminal;

impl TaskFns for AntTerminal {
    fn is_terminal(&self, obs: &[f32], out: &mut [bool]) {
        rows(obs, out, |o| {
            let z = o[0];
            let finite = o[..TRUNCATED_DIM.min(o.len())]
                .iter()
                .all(|v| v.is_finite());
            !(finite && (0.2..=1.0).contains(&z))
        })
    }
}
