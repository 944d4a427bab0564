//! Toy dynamics, values and actors with known optima for the planner tests.
#![allow(dead_code)]

use loop_rl::config::TerminalQ;
use loop_rl::plan::{Actor, Dynamics, Value};
use rand::RngCore;
use rand_distr::{Distribution, StandardNormal};

/// `s' = s + a + σ·ε` (obs and action of the same dimension), reward `−scale·|s'|²` plus
/// `bias[k]` for member `k`. With `shared`, it implements `step_particles` (one evaluation per
/// input row, sampled once per particle).
pub struct Linear {
    pub dim: usize,
    pub members: usize,
    pub noise: f32,
    pub scale: f32,
    pub bias: Vec<f32>,
    pub shared: bool,
}

impl Linear {
    pub fn new(dim: usize, members: usize, noise: f32, scale: f32) -> Self {
        Self {
            dim,
            members,
            noise,
            scale,
            bias: vec![0.0; members],
            shared: false,
        }
    }

    fn sample(
        &self,
        s: &[f32],
        a: &[f32],
        member: usize,
        rng: &mut dyn RngCore,
        n: &mut [f32],
    ) -> f32 {
        let mut r = 0.0;
        for ((nj, sj), aj) in n.iter_mut().zip(s).zip(a) {
            let eps: f32 = if self.noise > 0.0 {
                StandardNormal.sample(&mut *rng)
            } else {
                0.0
            };
            *nj = sj + aj + self.noise * eps;
            r += *nj * *nj;
        }
        -self.scale * r + self.bias[member]
    }
}

impl Dynamics for Linear {
    fn obs_dim(&self) -> usize {
        self.dim
    }
    fn act_dim(&self) -> usize {
        self.dim
    }
    fn members(&self) -> usize {
        self.members
    }
    fn step(
        &mut self,
        obs: &[f32],
        actions: &[f32],
        rows: usize,
        rng: &mut dyn RngCore,
        next_obs: &mut [f32],
        reward: &mut [f32],
    ) -> loop_rl::Result<()> {
        let d = self.dim;
        assert_eq!(obs.len(), self.members * rows * d);
        assert_eq!(actions.len(), obs.len());
        assert_eq!(reward.len(), self.members * rows);
        for (i, ((n, s), a)) in next_obs
            .chunks_exact_mut(d)
            .zip(obs.chunks_exact(d))
            .zip(actions.chunks_exact(d))
            .enumerate()
        {
            reward[i] = self.sample(s, a, i / rows, rng, n);
        }
        Ok(())
    }
    fn step_particles(
        &mut self,
        obs: &[f32],
        actions: &[f32],
        rows: usize,
        particles: usize,
        rng: &mut dyn RngCore,
        next_obs: &mut [f32],
        reward: &mut [f32],
    ) -> loop_rl::Result<bool> {
        if !self.shared {
            return Ok(false);
        }
        let d = self.dim;
        assert_eq!(obs.len(), self.members * rows * d);
        assert_eq!(next_obs.len(), self.members * rows * particles * d);
        for (i, (s, a)) in obs.chunks_exact(d).zip(actions.chunks_exact(d)).enumerate() {
            for q in 0..particles {
                let r = i * particles + q;
                reward[r] = self.sample(s, a, i / rows, rng, &mut next_obs[r * d..(r + 1) * d]);
            }
        }
        Ok(true)
    }
}

/// `Q(s, a) = −scale·|s + a − target|²` (the value of reaching `target`).
pub struct Quadratic {
    pub target: Vec<f32>,
    pub scale: f32,
}

impl Value for Quadratic {
    fn q(
        &mut self,
        obs: &[f32],
        actions: &[f32],
        rows: usize,
        _: TerminalQ,
        out: &mut [f32],
    ) -> loop_rl::Result<()> {
        let d = self.target.len();
        assert_eq!(obs.len(), rows * d);
        for ((y, s), a) in out
            .iter_mut()
            .zip(obs.chunks_exact(d))
            .zip(actions.chunks_exact(d))
        {
            *y = -self.scale
                * (0..d)
                    .map(|j| (s[j] + a[j] - self.target[j]).powi(2))
                    .sum::<f32>();
        }
        Ok(())
    }
}

/// A constant value.
pub struct Constant(pub f32);

impl Value for Constant {
    fn q(
        &mut self,
        _: &[f32],
        _: &[f32],
        _: usize,
        _: TerminalQ,
        out: &mut [f32],
    ) -> loop_rl::Result<()> {
        out.fill(self.0);
        Ok(())
    }
}

/// A deterministic actor that always answers `action`, whatever the state.
pub struct ConstActor(pub Vec<f32>);

impl Actor for ConstActor {
    fn act(&mut self, _: &[f32], rows: usize, out: &mut [f32]) -> loop_rl::Result<()> {
        for row in out.chunks_exact_mut(self.0.len()).take(rows) {
            row.copy_from_slice(&self.0);
        }
        Ok(())
    }
}

/// A deterministic actor `a = −gain·s` (clipped to ±1).
pub struct GainActor(pub f32);

impl Actor for GainActor {
    fn act(&mut self, obs: &[f32], _: usize, out: &mut [f32]) -> loop_rl::Result<()> {
        for (y, s) in out.iter_mut().zip(obs) {
            *y = (-self.0 * s).clamp(-1.0, 1.0);
        }
        Ok(())
    }
}
