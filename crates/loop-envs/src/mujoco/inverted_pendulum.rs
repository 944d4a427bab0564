//! `InvertedPendulum-v5`: a cart-pole with observations `qpos ++ qvel` (4 values), one action.
//! Reward 1 per step until the pole leaves |angle| <= 0.2 (or a value is not finite), which
//! terminates with reward 0.

use std::sync::Arc;

use super::{CameraView, ResetNoise, Sim, Task, rows};
use crate::env::TaskFns;

/// `InvertedPendulum-v5`.
pub struct InvertedPendulum;

impl Task for InvertedPendulum {
    const ID: &'static str = "InvertedPendulum-v5";
    const XML: &'static str = "inverted_pendulum.xml";
    const FRAME_SKIP: usize = 2;
    const NOISE: ResetNoise = ResetNoise::Uniform(0.01);
    const SOURCE: &'static str = "inverted_pendulum_v5.py";
    const CAMERA: CameraView = CameraView::free(2.5, 90.0, -10.0);

    fn position(_: &Sim) -> [f64; 2] {
        [0.0, 0.0]
    }
    fn observe(sim: &Sim, obs: &mut Vec<f64>) {
        let d = sim.data();
        obs.extend_from_slice(d.qpos());
        obs.extend_from_slice(d.qvel());
    }
    fn outcome(_: &Sim, _: [f64; 2], _: &[f32], obs: &[f64]) -> (f64, bool) {
        let terminated = !obs.iter().all(|v| v.is_finite()) || obs[1].abs() > 0.2;
        (if terminated { 0.0 } else { 1.0 }, terminated)
    }
    fn task_fns() -> Arc<dyn TaskFns> {
        Arc::new(InvertedPendulumTerminal)
    }
}

/// InvertedPendulum's termination on observations: a non-finite value or `|obs[1]| > 0.2`
/// (compared in float32).
#[derive(Debug, Clone, Copy, Default)]
pub struct InvertedPendulumTerminal;

impl TaskFns for InvertedPendulumTerminal {
    fn is_terminal(&self, obs: &[f32], out: &mut [bool]) {
        rows(obs, out, |o| {
            !o.iter().all(|v| v.is_finite()) || o[1].abs() > 0.2
        })
    }
}
