//! Soft Actor-Critic (Haarnoja et al. 2018; spec §2.2, appendix C.2): twin critics with the
//! minimum of the polyak targets, a tanh-Gaussian actor, and a temperature learned towards the
//! target entropy −scale·|A|. The learner is also LOOP's terminal-value learner: `update` takes
//! whatever transitions are in the buffer, whoever collected them.

use std::path::Path;

use loop_envs::BoxSpace;
use loop_nn::{
    Adam, AdamConfig, Device, InferenceWorkspace, Params, TanhGaussian, Tensor, TwinQ, Var,
};
use rand_distr::{Distribution, StandardNormal};
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

use super::blocks::{
    BatchTensors, PriorScratch, UpdateSchedule, twin_td_step, twin_weighted_td_step, uniform_action,
};
use super::parts::{Part, load_parts, save_parts};
use super::{Learner, MetricSink, OnlineLearner, finite_loss};
use crate::buffer::Transition;
use crate::buffer::{Batch, ReplayBuffer};
use crate::config::{SacConfig, TerminalQ};
use crate::error::Result;
use crate::model_planner::PlanningPrior;
use crate::seeding::Seeds;

/// What the critics regress on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CriticTarget {
    /// SAC's soft backup r + γ (1 − terminated) (min Q′(s′, a′) − α log π(a′|s′)), a′ ~ π(·|s′).
    Soft,
    /// The SARSA backup of the paper's eq. 71, r + γ (1 − terminated) min Q′(s′, a′) with a′ the
    /// action the buffer holds for the next step: the value of the policy that collected the data
    /// (LOOP-SARSA's terminal value). The actor still learns SAC's objective on this critic: it is
    /// ARC's prior.
    Sarsa,
}

/// The networks a replacement of SAC's critic target reads (all as constants).
pub(crate) struct SacNets<'a> {
    pub actor: &'a TanhGaussian,
    pub critics: &'a TwinQ,
    /// The temperature α of this update.
    pub alpha: f64,
    pub gamma: f64,
}

/// Rows the critics regress on: `inputs` `[n, obs + act]`, `targets` `[n]` and `weights` `[n]`
/// (each critic's loss is Σ w (Q − y)² / Σ w).
pub struct RegressionRows {
    pub inputs: Vec<f32>,
    pub targets: Vec<f32>,
    pub weights: Vec<f32>,
}

/// A critic target that replaces SAC's one-step backup (SAC-VE's H-step value expansion). Its
/// noise comes from SAC's update stream.
pub(crate) trait CriticRows {
    fn rows(&mut self, nets: SacNets<'_>, batch: &Batch, rng: &mut Pcg64)
    -> Result<RegressionRows>;
}

/// Running means of the update statistics since the last evaluation.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
struct Stats {
    n: usize,
    q_loss: f64,
    pi_loss: f64,
    alpha: f64,
    entropy: f64,
    q_mean: f64,
}

/// The random streams and counters a checkpoint must restore.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct SacState {
    /// Minibatch sampling.
    sample_rng: Pcg64,
    /// Reparameterisation noise of the updates.
    update_rng: Pcg64,
    /// Exploration: random actions before `start_steps`, policy noise after.
    act_rng: Pcg64,
    #[serde(flatten)]
    schedule: UpdateSchedule,
    updates: u64,
    stats: Stats,
}

pub struct SacAgent {
    cfg: SacConfig,
    target: CriticTarget,
    low: Vec<f32>,
    high: Vec<f32>,
    obs_dim: usize,
    act_dim: usize,
    device: Device,
    actor: TanhGaussian,
    critics: TwinQ,
    log_alpha: Var,
    target_entropy: f64,
    actor_opt: Adam,
    critic_opt: Adam,
    alpha_opt: Adam,
    buffer: ReplayBuffer,
    batch: Batch,
    state: SacState,
    // Scratch for acting on one observation without allocating.
    obs32: Vec<f32>,
    actor_out: Vec<f32>,
    ws: InferenceWorkspace,
    /// Scratch of the batched policy and critic that LOOP plans with.
    plan: PriorScratch,
}

impl SacAgent {
    pub fn new(
        cfg: &SacConfig,
        obs_dim: usize,
        action_space: &BoxSpace,
        seeds: &Seeds,
    ) -> Result<Self> {
        let device = Device::Cpu;
        let (low, high) = action_space.bounds_f32();
        let act_dim = low.len();
        let mut init = seeds.rng("init");
        let actor = TanhGaussian::new(obs_dim, &cfg.actor_hidden, &low, &high, &device, &mut init)?;
        let critics = TwinQ::new(obs_dim + act_dim, &cfg.critic_hidden, &device, &mut init)?;
        let log_alpha = Var::new(cfg.init_log_alpha as f32, &device)?;
        let actor_opt = Adam::plain(actor.params().vars(), AdamConfig::with_lr(cfg.actor_lr))?;
        let critic_opt = Adam::plain(
            critics.trainable().vars(),
            AdamConfig::with_lr(cfg.critic_lr),
        )?;
        let alpha_opt = Adam::plain(vec![log_alpha.clone()], AdamConfig::with_lr(cfg.alpha_lr))?;
        Ok(Self {
            target_entropy: -cfg.target_entropy_scale * act_dim as f64,
            cfg: cfg.clone(),
            target: CriticTarget::Soft,
            obs_dim,
            act_dim,
            actor,
            critics,
            log_alpha,
            actor_opt,
            critic_opt,
            alpha_opt,
            buffer: ReplayBuffer::new(cfg.buffer_size, obs_dim, act_dim),
            batch: Batch::new(cfg.batch_size, obs_dim, act_dim),
            state: SacState {
                sample_rng: seeds.rng("buffer"),
                update_rng: seeds.rng("sac-update"),
                act_rng: seeds.rng("explore"),
                schedule: UpdateSchedule::default(),
                updates: 0,
                stats: Stats::default(),
            },
            obs32: vec![0.0; obs_dim],
            actor_out: vec![0.0; 2 * act_dim],
            ws: InferenceWorkspace::new(),
            plan: PriorScratch::default(),
            low,
            high,
            device,
        })
    }

    /// An action drawn from the stochastic policy (tanh of a Gaussian sample, scaled to the
    /// bounds), from the agent's exploration stream: what SAC executes after `start_steps`, and what
    /// a behaviour policy of `loop-rl dataset make` records.
    pub fn sample_action(&mut self, obs: &[f64], action: &mut [f32]) -> Result<()> {
        self.actor_forward(obs)?;
        let a_dim = self.act_dim;
        for (j, a) in action.iter_mut().enumerate() {
            let mean = self.actor_out[j];
            let log_std = self.actor_out[a_dim + j]
                .clamp(loop_nn::actor::LOG_STD_MIN, loop_nn::actor::LOG_STD_MAX);
            let eps: f32 = StandardNormal.sample(&mut self.state.act_rng);
            *a = self.scale((mean + log_std.exp() * eps).tanh(), j);
        }
        Ok(())
    }

    /// The same agent with critic target `target` (SAC's soft backup unless told otherwise).
    pub fn with_critic_target(mut self, target: CriticTarget) -> Self {
        self.target = target;
        self
    }

    pub fn critic_target(&self) -> CriticTarget {
        self.target
    }

    pub fn config(&self) -> &SacConfig {
        &self.cfg
    }

    /// Stores a transition without learning from it (a planner without a value, e.g. PETS, keeps
    /// only the buffer).
    pub fn store(&mut self, t: &Transition<'_>) {
        self.buffer.push(t);
        self.state.schedule.record_step();
    }

    pub fn buffer(&self) -> &ReplayBuffer {
        &self.buffer
    }

    pub fn actor(&self) -> &TanhGaussian {
        &self.actor
    }

    pub fn critics(&self) -> &TwinQ {
        &self.critics
    }

    pub fn alpha(&self) -> f64 {
        self.log_alpha
            .as_tensor()
            .to_scalar::<f32>()
            .map(|v| (v as f64).exp())
            .unwrap_or(f64::NAN)
    }

    /// Raw actor outputs (mean, log-std) for one observation.
    fn actor_forward(&mut self, obs: &[f64]) -> Result<()> {
        for (d, s) in self.obs32.iter_mut().zip(obs) {
            *d = *s as f32;
        }
        self.actor
            .net()
            .infer(&self.obs32, 1, &mut self.actor_out, &mut self.ws)
            .map_err(crate::Error::from)
    }

    fn scale(&self, unit: f32, j: usize) -> f32 {
        let (lo, hi) = (self.low[j], self.high[j]);
        0.5 * (hi - lo) * unit + 0.5 * (hi + lo)
    }

    /// One gradient step on critics, actor and temperature, on a minibatch drawn from the buffer
    /// (with next actions for the SARSA target).
    pub fn update(&mut self) -> Result<()> {
        match self.target {
            CriticTarget::Soft => self
                .buffer
                .sample_into(&mut self.state.sample_rng, &mut self.batch),
            CriticTarget::Sarsa => self
                .buffer
                .sample_sarsa_into(&mut self.state.sample_rng, &mut self.batch)?,
        }
        let batch = std::mem::take(&mut self.batch);
        let result = self.update_on(&batch, None);
        self.batch = batch;
        result
    }

    /// [`SacAgent::update`] with the critics regressing on `rows`' targets (SAC-VE).
    pub(crate) fn update_with(&mut self, rows: &mut dyn CriticRows) -> Result<()> {
        self.buffer
            .sample_into(&mut self.state.sample_rng, &mut self.batch);
        let batch = std::mem::take(&mut self.batch);
        let result = self.update_on(&batch, Some(rows));
        self.batch = batch;
        result
    }

    /// One gradient step on critics, actor and temperature on `batch` (`batch.size` rows; MBPO's
    /// mixture of real and model rows), the critics regressing on `rows`' targets when given and on
    /// this agent's [`CriticTarget`] otherwise.
    pub(crate) fn update_on(
        &mut self,
        batch: &Batch,
        rows: Option<&mut dyn CriticRows>,
    ) -> Result<()> {
        let b = batch.size;
        let dev = &self.device;
        let t = BatchTensors::new(batch, self.obs_dim, self.act_dim, dev)?;
        let (obs, next) = (&t.obs, &t.next_obs);
        let log_alpha = self.log_alpha.as_tensor().to_scalar::<f32>()? as f64;
        let alpha = log_alpha.exp();

        let q_loss = match (rows, self.target) {
            (Some(rows), _) => {
                let nets = SacNets {
                    actor: &self.actor,
                    critics: &self.critics,
                    alpha,
                    gamma: self.cfg.gamma,
                };
                let r = rows.rows(nets, batch, &mut self.state.update_rng)?;
                let n = r.targets.len();
                let inputs = Tensor::from_vec(r.inputs, (n, self.obs_dim + self.act_dim), dev)?;
                let y = Tensor::from_vec(r.targets, n, dev)?;
                let w = Tensor::from_vec(r.weights, n, dev)?;
                twin_weighted_td_step(
                    &self.critics,
                    &mut self.critic_opt,
                    &inputs,
                    &y,
                    &w,
                    "SAC critic",
                )?
            }
            (None, target) => {
                let y = match target {
                    // r + γ (1 − terminated) (min Q'(s', a') − α log π(a'|s')), a' ~ π(·|s').
                    CriticTarget::Soft => {
                        let eps = self.actor.noise(b, dev, &mut self.state.update_rng)?;
                        let next_pi = self.actor.sample_detached(next, &eps)?;
                        let next_in = Tensor::cat(&[next, &next_pi.action.detach()], 1)?;
                        let q_next = self.critics.min_target(&next_in)?;
                        let soft = (q_next - (next_pi.log_prob.detach() * alpha)?)?;
                        t.td_target(soft, self.cfg.gamma)?
                    }
                    // r + γ (1 − terminated) min Q'(s', a'), a' the stored next action.
                    CriticTarget::Sarsa => {
                        let next_a =
                            Tensor::from_slice(&batch.next_actions, (b, self.act_dim), dev)?;
                        let next_in = Tensor::cat(&[next, &next_a], 1)?;
                        t.td_target(self.critics.min_target(&next_in)?, self.cfg.gamma)?
                    }
                };
                let obs_act = Tensor::cat(&[obs, &t.actions], 1)?;
                twin_td_step(
                    &self.critics,
                    &mut self.critic_opt,
                    &obs_act,
                    &y,
                    "SAC critic",
                )?
                .1
            }
        };

        // Actor: minimise E[α log π(a|s) − min Q(s, a)], a reparameterised, critics constant.
        let eps = self.actor.noise(b, dev, &mut self.state.update_rng)?;
        let pi = self.actor.sample(obs, &eps)?;
        let pi_in = Tensor::cat(&[obs, &pi.action], 1)?;
        let q_pi = self.critics.min_detached(&pi_in)?;
        let pi_loss = ((&pi.log_prob * alpha)? - &q_pi)?.mean_all()?;
        finite_loss(&pi_loss, "SAC actor")?;
        self.actor_opt.backward_step(&pi_loss)?;

        // Temperature: minimise −log α · E[log π + target entropy].
        let log_prob_mean = pi.log_prob.detach().mean_all()?.to_scalar::<f32>()? as f64;
        if self.cfg.learn_alpha {
            let alpha_loss = (self.log_alpha.as_tensor() * -(log_prob_mean + self.target_entropy))?;
            finite_loss(&alpha_loss, "SAC temperature (log α)")?;
            self.alpha_opt.backward_step(&alpha_loss)?;
        }
        self.critics.update_target(self.cfg.tau)?;

        let s = &mut self.state.stats;
        s.n += 1;
        s.q_loss += q_loss.to_scalar::<f32>()? as f64;
        s.pi_loss += pi_loss.to_scalar::<f32>()? as f64;
        s.alpha += alpha;
        s.entropy += -log_prob_mean;
        s.q_mean += q_pi.mean_all()?.to_scalar::<f32>()? as f64;
        self.state.updates += 1;
        Ok(())
    }

    /// The gradient steps due after the transition just stored: none before `start_steps` or
    /// while the buffer holds less than a minibatch, then `updates_per_step` per step (its
    /// fractional part carried over).
    pub fn due_updates(&mut self) -> usize {
        self.state.schedule.due(
            self.cfg.start_steps,
            self.buffer.len(),
            self.cfg.batch_size,
            self.cfg.updates_per_step,
        )
    }

    /// The checkpoint (the replay buffer aside).
    fn parts(&mut self) -> Vec<Part<'_>> {
        vec![
            Part::Params("sac.safetensors", self.params()),
            Part::Optimiser("sac_actor_adam.safetensors", &mut self.actor_opt),
            Part::Optimiser("sac_critic_adam.safetensors", &mut self.critic_opt),
            Part::Optimiser("sac_alpha_adam.safetensors", &mut self.alpha_opt),
            Part::Json("sac_state.json", &mut self.state),
        ]
    }

    fn params(&self) -> Params {
        let mut p = self.actor.params().prefixed("actor");
        p.extend_prefixed("critics", &self.critics.params());
        p.push("log_alpha", self.log_alpha.clone());
        p
    }
}

impl Learner for SacAgent {
    fn act_eval(&mut self, obs: &[f64], _new: bool, action: &mut [f32]) -> Result<()> {
        self.actor_forward(obs)?;
        for (j, a) in action.iter_mut().enumerate() {
            *a = self.scale(self.actor_out[j].tanh(), j);
        }
        Ok(())
    }

    fn report_metrics(&self, out: &mut MetricSink) {
        let s = &self.state.stats;
        let avg = |sum: f64| (s.n > 0).then(|| sum / s.n as f64);
        out.put("q_loss", avg(s.q_loss))
            .put("pi_loss", avg(s.pi_loss))
            .put("alpha", avg(s.alpha))
            .put("entropy", avg(s.entropy))
            .put("q_mean", avg(s.q_mean))
            .put("updates", Some(self.state.updates as f64));
    }

    fn reset_metrics(&mut self) {
        self.state.stats = Default::default();
    }

    fn save(&mut self, dir: &Path, with_buffer: bool) -> Result<()> {
        save_parts(dir, self.parts())?;
        if with_buffer {
            self.buffer.save(&dir.join("replay.npz"))?;
        }
        Ok(())
    }

    fn load(&mut self, dir: &Path, with_buffer: bool) -> Result<()> {
        load_parts(dir, self.parts())?;
        if with_buffer {
            self.buffer.load(&dir.join("replay.npz"))?;
        }
        Ok(())
    }

    fn planning_prior(&mut self) -> Option<&mut dyn PlanningPrior> {
        Some(self)
    }
}

impl OnlineLearner for SacAgent {
    fn act(&mut self, obs: &[f64], step: usize, _new: bool, action: &mut [f32]) -> Result<()> {
        if step < self.cfg.start_steps {
            uniform_action(&mut self.state.act_rng, &self.low, &self.high, action);
            return Ok(());
        }
        self.sample_action(obs, action)
    }

    fn observe(&mut self, t: &Transition<'_>) -> Result<()> {
        self.store(t);
        for _ in 0..self.due_updates() {
            self.update()?;
        }
        Ok(())
    }
}
impl super::LoopLearner for SacAgent {
    fn store(&mut self, t: &Transition<'_>) {
        SacAgent::store(self, t);
    }

    fn buffer(&self) -> &ReplayBuffer {
        SacAgent::buffer(self)
    }
}

/// SAC as ARC's prior and terminal value: the deterministic actor (tanh of the mean, scaled to
/// the bounds), samples of its tanh-Gaussian policy, and the twin critics.
impl PlanningPrior for SacAgent {
    fn policy_batch(&mut self, obs: &[f32], rows: usize, out: &mut [f32]) -> Result<()> {
        let bounds = (&self.low[..], &self.high[..]);
        self.plan.policy(&self.actor, bounds, obs, rows, out)
    }

    fn sample_batch(
        &mut self,
        obs: &[f32],
        rows: usize,
        rng: &mut dyn rand::RngCore,
        out: &mut [f32],
    ) -> Result<()> {
        let bounds = (&self.low[..], &self.high[..]);
        self.plan.sample(&self.actor, bounds, obs, rows, rng, out)
    }

    fn q_batch(
        &mut self,
        obs: &[f32],
        actions: &[f32],
        rows: usize,
        which: TerminalQ,
        out: &mut [f32],
    ) -> Result<()> {
        self.plan.q(&self.critics, obs, actions, rows, which, out)
    }
}
