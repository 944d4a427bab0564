//! Planar locomotion: `HalfCheetah-v5`, `Hopper-v5`, `Walker2d-v5`, `Swimmer-v5` and the LOOP
//! authors' fixed swimmer, `SwimmerFixed-v5`.
//!
//! Observations drop the x position (Swimmer: x and y) and keep the rest of `qpos` and all of
//! `qvel`; Hopper and Walker2d clip `qvel` to [-10, 10]. The forward reward is the x velocity of
//! the root over one step; the control cost is `w * sum(action^2)` in float32 (numpy promotes the
//! Python weight to the action's float32); a healthy bonus of 1 is paid while healthy.

use std::sync::Arc;

use super::numpy::sum_of_squares;
use super::{CameraView, ResetNoise, Sim, Task, rows};
use crate::env::{NeverTerminal, TaskFns};

/// `w * np.sum(np.square(action))` with a float32 action: float32 throughout.
pub(crate) fn ctrl_cost_f32(weight: f64, action: &[f32]) -> f32 {
    weight as f32 * sum_of_squares(action)
}

fn x_position(sim: &Sim) -> [f64; 2] {
    [sim.data().qpos()[0], 0.0]
}

fn xy_position(sim: &Sim) -> [f64; 2] {
    let q = sim.data().qpos();
    [q[0], q[1]]
}

/// `qpos[skip:] ++ qvel`, with `qvel` optionally clipped to `[-clip, clip]`.
fn planar_obs(sim: &Sim, skip: usize, clip: Option<f64>, obs: &mut Vec<f64>) {
    let d = sim.data();
    obs.extend_from_slice(&d.qpos()[skip..]);
    match clip {
        Some(c) => obs.extend(d.qvel().iter().map(|v| v.clamp(-c, c))),
        None => obs.extend_from_slice(d.qvel()),
    }
}

/// `HalfCheetah-v5`: 17 observations, 6 actions, never terminates.
pub struct HalfCheetah;

impl Task for HalfCheetah {
    const ID: &'static str = "HalfCheetah-v5";
    const XML: &'static str = "half_cheetah.xml";
    const FRAME_SKIP: usize = 5;
    const NOISE: ResetNoise = ResetNoise::UniformNormal(0.1);
    const SOURCE: &'static str = "half_cheetah_v5.py";

    fn position(sim: &Sim) -> [f64; 2] {
        x_position(sim)
    }
    fn observe(sim: &Sim, obs: &mut Vec<f64>) {
        planar_obs(sim, 1, None, obs);
    }
    fn outcome(_: &Sim, velocity: [f64; 2], action: &[f32], _: &[f64]) -> (f64, bool) {
        let forward = 1.0 * velocity[0];
        (forward - ctrl_cost_f32(0.1, action) as f64, false)
    }
    fn task_fns() -> Arc<dyn TaskFns> {
        Arc::new(NeverTerminal)
    }
}

/// `Swimmer-v5`: 8 observations, 2 actions, never terminates.
pub struct Swimmer;

impl Task for Swimmer {
    const ID: &'static str = "Swimmer-v5";
    const XML: &'static str = "swimmer.xml";
    const FRAME_SKIP: usize = 4;
    const NOISE: ResetNoise = ResetNoise::Uniform(0.1);
    const SOURCE: &'static str = "swimmer_v5.py";
    // From above: the swimmer moves in the horizontal plane.
    const CAMERA: CameraView = CameraView {
        elevation: -90.0,
        ..CameraView::track(1, 3.0)
    };

    fn position(sim: &Sim) -> [f64; 2] {
        xy_position(sim)
    }
    fn observe(sim: &Sim, obs: &mut Vec<f64>) {
        planar_obs(sim, 2, None, obs);
    }
    fn outcome(_: &Sim, velocity: [f64; 2], action: &[f32], _: &[f64]) -> (f64, bool) {
        let forward = 1.0 * velocity[0];
        (forward - ctrl_cost_f32(1e-4, action) as f64, false)
    }
    fn task_fns() -> Arc<dyn TaskFns> {
        Arc::new(NeverTerminal)
    }
}

/// `SwimmerFixed-v5`: `Swimmer-v5`'s model, observation and control cost, with the LOOP authors'
/// "fixed swimmer" forward reward (their `envs/swimmer.py` on `fixed_swimmer.xml`): the x
/// velocity of the swimmer's front tip instead of its root's.
///
/// Their model is Gymnasium's swimmer shifted by −1.5 along x (three capsules of length 1 from
/// the tip at the body origin, the root hinge at their middle, collisions off either way), so the
/// generalised coordinates and their dynamics are the same; Gymnasium's torso capsule runs from
/// x = 1.5 to 0.5 in the torso frame, so the tip's x is `qpos[0] + 1.5·cos(qpos[2])`. Their
/// reward read the tip from mujoco-py's `site_xpos` after the step, which MuJoCo computes before
/// the last integration; here it is taken from `qpos` after the step, as Gymnasium v5 does for
/// the root.
pub struct SwimmerFixed;

/// The front tip's distance from the torso frame's origin in Gymnasium's `swimmer.xml`.
const SWIMMER_TIP: f64 = 1.5;

impl Task for SwimmerFixed {
    const ID: &'static str = "SwimmerFixed-v5";
    const XML: &'static str = "swimmer.xml";
    const FRAME_SKIP: usize = 4;
    const NOISE: ResetNoise = ResetNoise::Uniform(0.1);
    const SOURCE: &'static str = "swimmer_v5.py with the LOOP authors' front-tip reward";
    // From above: the swimmer moves in the horizontal plane.
    const CAMERA: CameraView = CameraView {
        elevation: -90.0,
        ..CameraView::track(1, 3.0)
    };

    fn position(sim: &Sim) -> [f64; 2] {
        let q = sim.data().qpos();
        [
            q[0] + SWIMMER_TIP * q[2].cos(),
            q[1] + SWIMMER_TIP * q[2].sin(),
        ]
    }
    fn observe(sim: &Sim, obs: &mut Vec<f64>) {
        Swimmer::observe(sim, obs);
    }
    fn outcome(sim: &Sim, velocity: [f64; 2], action: &[f32], obs: &[f64]) -> (f64, bool) {
        Swimmer::outcome(sim, velocity, action, obs)
    }
    fn task_fns() -> Arc<dyn TaskFns> {
        Arc::new(NeverTerminal)
    }
}

/// `Hopper-v5`: 11 observations, 3 actions.
pub struct Hopper;

/// Hopper's health on the simulator state: `z = qpos[1] > 0.7`, `|angle = qpos[2]| < 0.2`, and
/// every entry of `qpos[2:] ++ qvel` (qvel unclipped) strictly inside (-100, 100).
fn hopper_healthy(sim: &Sim) -> bool {
    let d = sim.data();
    let (q, v) = (d.qpos(), d.qvel());
    let in_range = |s: &f64| -100.0 < *s && *s < 100.0;
    let state_ok = q[2..].iter().chain(v).all(in_range);
    let (z, angle) = (q[1], q[2]);
    state_ok && 0.7 < z && z < f64::INFINITY && -0.2 < angle && angle < 0.2
}

impl Task for Hopper {
    const ID: &'static str = "Hopper-v5";
    const XML: &'static str = "hopper.xml";
    const FRAME_SKIP: usize = 4;
    const NOISE: ResetNoise = ResetNoise::Uniform(5e-3);
    const SOURCE: &'static str = "hopper_v5.py";
    const CAMERA: CameraView = CameraView::track(1, 3.0);

    fn position(sim: &Sim) -> [f64; 2] {
        x_position(sim)
    }
    fn observe(sim: &Sim, obs: &mut Vec<f64>) {
        planar_obs(sim, 1, Some(10.0), obs);
    }
    fn outcome(sim: &Sim, velocity: [f64; 2], action: &[f32], _: &[f64]) -> (f64, bool) {
        let healthy = hopper_healthy(sim);
        let forward = 1.0 * velocity[0];
        let rewards = forward + if healthy { 1.0 } else { 0.0 };
        (rewards - ctrl_cost_f32(1e-3, action) as f64, !healthy)
    }
    fn task_fns() -> Arc<dyn TaskFns> {
        Arc::new(HopperTerminal)
    }
}

/// Hopper's termination on observations `[z, angle, qpos[3:], clip(qvel, ±10)]`: unhealthy when
/// `z <= 0.7`, `|angle| >= 0.2`, any `|obs[1:]| >= 100`, or a value is not finite. (The simulator
/// checks the unclipped velocities against 100; clipped ones never reach it, so a state that is
/// unhealthy only by a velocity beyond 100 is not terminal here.) Thresholds are compared in
/// float32, the precision of the observations.
#[derive(Debug, Clone, Copy, Default)]
pub struct HopperTerminal;

impl TaskFns for HopperTerminal {
    fn is_terminal(&self, obs: &[f32], out: &mut [bool]) {
        rows(obs, out, |o| {
            let (z, angle) = (o[0], o[1]);
            let state_ok = o[1..].iter().all(|&s| -100.0 < s && s < 100.0);
            !(state_ok && 0.7 < z && z < f32::INFINITY && -0.2 < angle && angle < 0.2)
        })
    }
}

/// `Walker2d-v5` (model `walker2d_v5.xml`): 17 observations, 6 actions.
pub struct Walker2d;

fn walker_healthy(z: f64, angle: f64) -> bool {
    0.8 < z && z < 2.0 && -1.0 < angle && angle < 1.0
}

impl Task for Walker2d {
    const ID: &'static str = "Walker2d-v5";
    const XML: &'static str = "walker2d_v5.xml";
    const FRAME_SKIP: usize = 4;
    const NOISE: ResetNoise = ResetNoise::Uniform(5e-3);
    const SOURCE: &'static str = "walker2d_v5.py";

    fn position(sim: &Sim) -> [f64; 2] {
        x_position(sim)
    }
    fn observe(sim: &Sim, obs: &mut Vec<f64>) {
        planar_obs(sim, 1, Some(10.0), obs);
    }
    fn outcome(sim: &Sim, velocity: [f64; 2], action: &[f32], _: &[f64]) -> (f64, bool) {
        let q = sim.data().qpos();
        let healthy = walker_healthy(q[1], q[2]);
        let forward = 1.0 * velocity[0];
        let rewards = forward + if healthy { 1.0 } else { 0.0 };
        (rewards - ctrl_cost_f32(1e-3, action) as f64, !healthy)
    }
    fn task_fns() -> Arc<dyn TaskFns> {
        Arc::new(Walker2dTerminal)
    }
}

/// Walker2d's termination on observations: unhealthy when `z = obs[0]` is outside (0.8, 2.0) or
/// `angle = obs[1]` outside (-1, 1) (a NaN is outside); compared in float32.
#[derive(Debug, Clone, Copy, Default)]
pub struct Walker2dTerminal;

impl TaskFns for Walker2dTerminal {
    fn is_terminal(&self, obs: &[f32], out: &mut [bool]) {
        rows(obs, out, |o| {
            let (z, angle) = (o[0], o[1]);
            !(0.8 < z && z < 2.0 && -1.0 < angle && angle < 1.0)
        })
    }
}
