//! The trained ensemble as the planner's [`Dynamics`]: one sampled step per row through the
//! row's member (TS-∞), and the shared first step that evaluates each (member, candidate) input
//! once and samples it once per particle.

use rand::RngCore;
use rand_distr::{Distribution, StandardNormal};

use super::ensemble::{DynamicsModel, Members, PredictWorkspace, rows_per_block};
use crate::error::{Error, Result};
use crate::plan::Dynamics;
use loop_nn::kernels::fast_exp;

/// A [`DynamicsModel`] borrowed for one planning call, with the caller's workspace.
pub struct ModelDynamics<'a> {
    model: &'a DynamicsModel,
    members: Members,
    ws: &'a mut PredictWorkspace,
}

impl<'a> ModelDynamics<'a> {
    /// Plans through the elites (`elites_only`, the default) or through every member. The model
    /// must learn the reward: the planner scores imagined rewards.
    pub fn new(
        model: &'a DynamicsModel,
        elites_only: bool,
        ws: &'a mut PredictWorkspace,
    ) -> Result<Self> {
        if !model.learns_reward() {
            return Err(Error::Input(
                "planning needs a model that predicts the reward; set model.learn_reward = true"
                    .into(),
            ));
        }
        let members = if elites_only {
            Members::Elites
        } else {
            Members::All
        };
        Ok(Self { model, members, ws })
    }

    /// `s + mean(Δs) + σ·ε` into `next` and `mean(r) + σ_r·ε_r` returned, for one predicted row
    /// `y` (means, then bounded log-variances), state `s` and draws `eps` (`o` for the state, then
    /// one for the reward).
    #[inline]
    fn sample(y: &[f32], s: &[f32], eps: &[f32], next: &mut [f32]) -> f32 {
        let d = y.len() / 2;
        let o = s.len();
        let (mean, lv) = y.split_at(d);
        for ((((x, sj), m), l), e) in next.iter_mut().zip(s).zip(mean).zip(lv).zip(eps) {
            *x = sj + m + fast_exp(0.5 * l) * e;
        }
        mean[o] + fast_exp(0.5 * lv[o]) * eps[o]
    }
}

impl Dynamics for ModelDynamics<'_> {
    fn obs_dim(&self) -> usize {
        self.model.obs_dim()
    }
    fn act_dim(&self) -> usize {
        self.model.act_dim()
    }
    fn members(&self) -> usize {
        match self.members {
            Members::Elites => self.model.num_elites(),
            Members::All => self.model.members(),
        }
    }

    fn step(
        &mut self,
        obs: &[f32],
        actions: &[f32],
        rows: usize,
        rng: &mut dyn RngCore,
        next_obs: &mut [f32],
        reward: &mut [f32],
    ) -> Result<()> {
        // One sample per input row: the shared step with a single particle.
        self.step_particles(obs, actions, rows, 1, rng, next_obs, reward)
            .map(|_| ())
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
    ) -> Result<bool> {
        let o = self.model.obs_dim();
        let inputs = self.members() * rows;
        let outputs = inputs * particles;
        // The draws come first, in the order that output rows (input i, particle q at row
        // i·P + q) consume them, so that the rows can then be computed on every thread.
        let mut noise = std::mem::take(&mut self.ws.noise);
        noise.resize(outputs * (o + 1), 0.0);
        for v in noise.iter_mut() {
            *v = StandardNormal.sample(&mut *rng);
        }
        let dist = self
            .model
            .predict_distribution(self.members, obs, actions, rows, self.ws)?;
        let d2 = 2 * self.model.target_dim();
        let next_obs = &mut next_obs[..outputs * o];
        let reward = &mut reward[..outputs];
        let fill = |first: usize, next: &mut [f32], rew: &mut [f32]| {
            for (j, (x, r)) in next.chunks_exact_mut(o).zip(rew.iter_mut()).enumerate() {
                let row = first + j;
                let i = row / particles;
                *r = Self::sample(
                    &dist[i * d2..(i + 1) * d2],
                    &obs[i * o..(i + 1) * o],
                    &noise[row * (o + 1)..(row + 1) * (o + 1)],
                    x,
                );
            }
        };
        if let Some(per) = rows_per_block(outputs) {
            use rayon::prelude::*;
            next_obs
                .par_chunks_mut(per * o)
                .zip(reward.par_chunks_mut(per))
                .enumerate()
                .for_each(|(b, (next, rew))| fill(b * per, next, rew));
        } else {
            fill(0, next_obs, reward);
        }
        self.ws.noise = noise;
        Ok(true)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ModelConfig;
    use rand::SeedableRng;
    use rand_pcg::Pcg64;

    fn model() -> DynamicsModel {
        let cfg = ModelConfig {
            ensemble_size: 3,
            elites: 2,
            hidden: vec![16, 16],
            weight_decay: vec![0.0; 3],
            ..ModelConfig::default()
        };
        DynamicsModel::new(&cfg, 3, 2, &mut Pcg64::seed_from_u64(0)).unwrap()
    }

    /// The adapter's sampled step has the model's own mean and spread: averaging many samples
    /// of one row gives `step_mean`.
    #[test]
    fn sampled_steps_average_to_the_mean_prediction() {
        let m = model();
        let mut ws = PredictWorkspace::new();
        let (k, rows) = (2, 4000);
        let obs: Vec<f32> = (0..k * rows * 3)
            .map(|i| (i % 3) as f32 * 0.3 - 0.2)
            .collect();
        let act: Vec<f32> = (0..k * rows * 2).map(|i| (i % 2) as f32 * 0.5).collect();
        let (mut next, mut rew) = (vec![0.0; k * rows * 3], vec![0.0; k * rows]);
        let mut rng = Pcg64::seed_from_u64(1);
        let mut dynamics = ModelDynamics::new(&m, true, &mut ws).unwrap();
        assert_eq!(dynamics.members(), 2);
        dynamics
            .step(&obs, &act, rows, &mut rng, &mut next, &mut rew)
            .unwrap();
        let (mut mean_next, mut mean_rew) = (vec![0.0; k * rows * 3], vec![0.0; k * rows]);
        let mut ws2 = PredictWorkspace::new();
        m.step_mean(
            Members::Elites,
            &obs,
            &act,
            rows,
            &mut mean_next,
            Some(&mut mean_rew),
            &mut ws2,
        )
        .unwrap();
        for member in 0..k {
            let avg = |v: &[f32]| v.iter().map(|&x| x as f64).sum::<f64>() / v.len() as f64;
            let got = avg(&rew[member * rows..(member + 1) * rows]);
            let want = mean_rew[member * rows] as f64;
            // Untrained log-variances are near 0 (σ ≈ 1): 4000 samples give ±0.05.
            assert!(
                (got - want).abs() < 0.06,
                "member {member}: {got} vs {want}"
            );
        }
    }

    #[test]
    fn shared_first_step_samples_each_input_per_particle() {
        let m = model();
        let mut ws = PredictWorkspace::new();
        let (k, rows, p) = (2, 3, 4);
        let obs = vec![0.1f32; k * rows * 3];
        let act = vec![0.2f32; k * rows * 2];
        let (mut next, mut rew) = (vec![0.0; k * rows * p * 3], vec![0.0; k * rows * p]);
        let mut rng = Pcg64::seed_from_u64(2);
        let mut dynamics = ModelDynamics::new(&m, true, &mut ws).unwrap();
        assert!(
            dynamics
                .step_particles(&obs, &act, rows, p, &mut rng, &mut next, &mut rew)
                .unwrap()
        );
        // Particles of one input differ (independent noise); every output is finite.
        assert!(rew.iter().all(|r| r.is_finite()));
        assert_ne!(rew[0], rew[1]);
        assert_ne!(next[..3], next[3..6]);
    }

    #[test]
    fn a_model_without_reward_cannot_plan() {
        let cfg = ModelConfig {
            ensemble_size: 2,
            elites: 1,
            hidden: vec![8],
            weight_decay: vec![0.0; 2],
            learn_reward: false,
            ..ModelConfig::default()
        };
        let m = DynamicsModel::new(&cfg, 3, 1, &mut Pcg64::seed_from_u64(0)).unwrap();
        let mut ws = PredictWorkspace::new();
        let err = ModelDynamics::new(&m, true, &mut ws).err().unwrap();
        assert!(err.to_string().contains("model.learn_reward"), "{err}");
    }
}
