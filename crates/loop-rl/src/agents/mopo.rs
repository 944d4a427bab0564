//! MOPO (Yu et al. 2020), offline: SAC trained on a mixture of dataset transitions and short
//! model rollouts whose rewards are penalised by the ensemble's uncertainty, on the same ensemble,
//! SAC and minibatch code as MBPO. The schedule follows its authors' code (`mopo/algorithms/
//! mopo.py` with the `examples/config/d4rl/` settings):
//!
//! - before the first gradient step the ensemble (section `model`, learning the reward) is fitted
//!   once on the whole dataset, or loaded from `offline.model`;
//! - every `mopo.rollout_every` gradient steps (step 0 included) `mopo.rollout_batch_size`
//!   rollouts of `mopo.rollout_length` steps start from dataset states drawn uniformly: SAC's
//!   stochastic actor acts, a uniformly random elite per row samples `[Δs, r]`, the stored reward
//!   is r − λ·u(s, a) with u the largest norm over all members of the predicted standard
//!   deviations, and rows stop at the task's termination of the predicted state; the model buffer
//!   keeps `mopo.retain_epochs` rounds;
//! - each gradient step is one SAC update on a minibatch of `sac.batch_size` rows,
//!   ⌊`mopo.real_ratio` · batch⌋ from the dataset and the rest from the model buffer.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use loop_envs::{BoxSpace, TaskFns};
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

use super::crr::check_dataset;
use super::rollouts::RolloutScratch;
use super::sac::SacAgent;
use super::{Learner, MetricSink, OfflineLearner};
use crate::buffer::{Batch, ReplayBuffer, TransitionData};
use crate::config::{Config, MopoConfig};
use crate::error::{Error, Result};
use crate::io::{read_json, write_json};
use crate::model::{
    DynamicsModel, EpochProgress, PenalisedScratch, PredictWorkspace, penalised_step,
};
use crate::model_planner::PlanningPrior;
use crate::seeding::Seeds;

/// What the last rollout round produced.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
struct RoundStats {
    /// Mean steps per rollout (shorter than the length where rows terminate).
    mean_length: f64,
    /// Means over the round's transitions of u(s, a), of the model's reward and of the stored
    /// (penalised) reward.
    uncertainty: f64,
    model_reward: f64,
    penalised_reward: f64,
    seconds: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct RolloutState {
    /// Rollout start states, actions and model noise.
    rng: Pcg64,
    /// Minibatch rows from the real data and the model buffer.
    batch_rng: Pcg64,
    rounds: usize,
    last_round: Option<RoundStats>,
}

/// MOPO's data: rounds of penalised model rollouts into a model buffer, and SAC minibatches that
/// mix real rows with its rows. Offline MOPO starts its rollouts from the dataset, LOOP-MOPO's
/// learner from its replay buffer.
pub(crate) struct PenalisedRollouts {
    cfg: MopoConfig,
    buffer: ReplayBuffer,
    rollouts: RolloutScratch,
    penalised: PenalisedScratch,
    ws: PredictWorkspace,
    uncertainty: Vec<f32>,
    raw_reward: Vec<f32>,
    state: RolloutState,
}

impl PenalisedRollouts {
    pub fn new(cfg: &MopoConfig, obs_dim: usize, act_dim: usize, seeds: &Seeds) -> Self {
        Self {
            buffer: ReplayBuffer::new(cfg.model_buffer_size().max(1), obs_dim, act_dim),
            cfg: cfg.clone(),
            rollouts: RolloutScratch::default(),
            penalised: PenalisedScratch::default(),
            ws: PredictWorkspace::new(),
            uncertainty: Vec::new(),
            raw_reward: Vec::new(),
            state: RolloutState {
                rng: seeds.rng("mopo-rollout"),
                batch_rng: seeds.rng("mopo-batch"),
                rounds: 0,
                last_round: None,
            },
        }
    }

    /// The buffer of penalised model transitions.
    pub fn buffer(&self) -> &ReplayBuffer {
        &self.buffer
    }

    /// A round of `rollout_batch_size` penalised rollouts of `rollout_length` steps from states
    /// drawn uniformly from `starts` (`[N, obs_dim]`), `sac`'s stochastic actor acting.
    pub fn round(
        &mut self,
        starts: &[f32],
        sac: &mut SacAgent,
        model: &DynamicsModel,
        task: &dyn TaskFns,
    ) -> Result<()> {
        self.draw_starts(starts, model.obs_dim());
        self.roll_out(sac, model, task)
    }

    /// The start states of the next round: `rollout_batch_size` drawn uniformly from `starts`.
    pub fn draw_starts(&mut self, starts: &[f32], obs_dim: usize) {
        let n = self.cfg.rollout_batch_size;
        self.rollouts
            .draw_starts(starts, obs_dim, n, &mut self.state.rng);
    }

    /// The round's rollouts from the states of [`PenalisedRollouts::draw_starts`].
    pub fn roll_out(
        &mut self,
        sac: &mut SacAgent,
        model: &DynamicsModel,
        task: &dyn TaskFns,
    ) -> Result<()> {
        let start = Instant::now();
        let dims = (model.obs_dim(), model.act_dim());
        let n = self.cfg.rollout_batch_size;
        let lambda = self.cfg.penalty as f32;
        let rng = &mut self.state.rng;
        let (ws, scratch) = (&mut self.ws, &mut self.penalised);
        let (u, raw) = (&mut self.uncertainty, &mut self.raw_reward);
        let mut sums = [0.0f64; 3];
        let mut step = |obs: &[f32],
                        actions: &[f32],
                        rows: usize,
                        rng: &mut Pcg64,
                        next: &mut [f32],
                        reward: &mut [f32]| {
            u.resize(rows, 0.0);
            raw.resize(rows, 0.0);
            penalised_step(model, obs, actions, rows, rng, next, raw, u, ws, scratch)?;
            for ((r, &m), &ui) in reward.iter_mut().zip(raw.iter()).zip(u.iter()) {
                *r = m - lambda * ui;
                sums[0] += ui as f64;
                sums[1] += m as f64;
                sums[2] += *r as f64;
            }
            Ok(())
        };
        let added = self.rollouts.roll_out(
            self.cfg.rollout_length,
            sac,
            &mut step,
            task,
            &mut self.buffer,
            dims,
            rng,
        )?;
        let per = |sum: f64| sum / added.max(1) as f64;
        self.state.rounds += 1;
        self.state.last_round = Some(RoundStats {
            mean_length: added as f64 / n as f64,
            uncertainty: per(sums[0]),
            model_reward: per(sums[1]),
            penalised_reward: per(sums[2]),
            seconds: start.elapsed().as_secs_f64(),
        });
        Ok(())
    }

    /// Fills `batch` with ⌊`real_ratio` · size⌋ rows from `real` (`real(batch, rng, at, count)`
    /// fills rows `at..at + count`) and the rest from the model buffer; all real while the model
    /// buffer is empty.
    pub fn fill_batch(
        &mut self,
        batch: &mut Batch,
        real: impl FnOnce(&mut Batch, &mut Pcg64, usize, usize),
    ) {
        let b = batch.size;
        let from_real = if self.buffer.is_empty() {
            b
        } else {
            ((b as f64 * self.cfg.real_ratio) as usize).min(b)
        };
        let rng = &mut self.state.batch_rng;
        real(batch, rng, 0, from_real);
        if from_real < b {
            self.buffer
                .sample_rows_into(rng, batch, from_real, b - from_real);
        }
    }

    pub fn report_metrics(&self, out: &mut MetricSink) {
        let round = self.state.last_round.as_ref();
        out.put("rollout_rounds", Some(self.state.rounds as f64))
            .put("rollout_mean_length", round.map(|r| r.mean_length))
            .put("model_buffer_rows", Some(self.buffer.len() as f64))
            .put("model_uncertainty", round.map(|r| r.uncertainty))
            .put("model_reward_mean", round.map(|r| r.model_reward))
            .put("penalised_reward_mean", round.map(|r| r.penalised_reward))
            .put("rollout_ms", round.map(|r| r.seconds * 1e3));
    }

    pub fn save(&self, dir: &Path, with_buffer: bool) -> Result<()> {
        if with_buffer && !self.buffer.is_empty() {
            self.buffer.save(&dir.join("model_buffer.npz"))?;
        }
        write_json(&dir.join("mopo_rollouts.json"), &self.state)
    }

    pub fn load(&mut self, dir: &Path, with_buffer: bool) -> Result<()> {
        let (o, a) = (self.buffer.obs_dim(), self.buffer.act_dim());
        self.buffer = ReplayBuffer::new(self.cfg.model_buffer_size().max(1), o, a);
        let file = dir.join("model_buffer.npz");
        if with_buffer && file.is_file() {
            self.buffer.load(&file)?;
        }
        self.state = read_json(&dir.join("mopo_rollouts.json"))?;
        Ok(())
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct MopoState {
    /// Hold-out draws and shuffles of the model fit.
    model_rng: Pcg64,
    /// Whether the ensemble was fitted (or loaded from `offline.model`).
    fitted: bool,
    updates: usize,
    holdout_mse: Option<f64>,
    epochs: Option<usize>,
}

/// MOPO (see the module docs).
pub struct MopoAgent {
    cfg: MopoConfig,
    sac: SacAgent,
    model: DynamicsModel,
    /// `offline.model`: a fitted model directory to use instead of fitting.
    model_dir: String,
    data: PenalisedRollouts,
    task: Arc<dyn TaskFns>,
    obs_dim: usize,
    low: Vec<f32>,
    high: Vec<f32>,
    batch: Batch,
    state: MopoState,
}

impl MopoAgent {
    pub fn new(
        config: &Config,
        obs_dim: usize,
        action_space: &BoxSpace,
        task: Arc<dyn TaskFns>,
        seeds: &Seeds,
    ) -> Result<Self> {
        if !config.model.learn_reward {
            return Err(Error::Input(
                "mopo trains SAC on the model's penalised rewards: set model.learn_reward = true"
                    .into(),
            ));
        }
        let cfg = config.mopo.clone();
        let sac = SacAgent::new(&config.sac, obs_dim, action_space, seeds)?;
        let (low, high) = action_space.bounds_f32();
        let act_dim = low.len();
        let model = DynamicsModel::new(
            &config.model,
            obs_dim,
            act_dim,
            &mut seeds.rng("offline-model-init"),
        )?;
        Ok(Self {
            data: PenalisedRollouts::new(&cfg, obs_dim, act_dim, seeds),
            batch: Batch::new(config.sac.batch_size, obs_dim, act_dim),
            model_dir: config.offline.model.clone(),
            state: MopoState {
                model_rng: seeds.rng("offline-model-fit"),
                fitted: false,
                updates: 0,
                holdout_mse: None,
                epochs: None,
            },
            obs_dim,
            low,
            high,
            cfg,
            sac,
            model,
            task,
        })
    }

    pub fn sac(&self) -> &SacAgent {
        &self.sac
    }

    pub fn model(&self) -> &DynamicsModel {
        &self.model
    }

    /// The buffer of penalised model transitions.
    pub fn model_buffer(&self) -> &ReplayBuffer {
        self.data.buffer()
    }
}

impl Learner for MopoAgent {
    fn act_eval(&mut self, obs: &[f64], new_episode: bool, action: &mut [f32]) -> Result<()> {
        self.sac.act_eval(obs, new_episode, action)
    }

    fn report_metrics(&self, out: &mut MetricSink) {
        self.sac.report_metrics(out);
        out.put("model_holdout_mse", self.state.holdout_mse)
            .put("model_epochs", self.state.epochs.map(|e| e as f64));
        self.data.report_metrics(out);
    }

    fn reset_metrics(&mut self) {
        self.sac.reset_metrics();
    }

    fn save(&mut self, dir: &Path, with_buffer: bool) -> Result<()> {
        // Offline, SAC's own replay buffer stays empty: the dataset is the real data.
        self.sac.save(dir, false)?;
        if self.state.fitted {
            self.model.save(&dir.join("model"))?;
        }
        self.data.save(dir, with_buffer)?;
        write_json(&dir.join("mopo_state.json"), &self.state)
    }

    fn load(&mut self, dir: &Path, with_buffer: bool) -> Result<()> {
        self.sac.load(dir, false)?;
        let state: MopoState = read_json(&dir.join("mopo_state.json"))?;
        let (o, a) = (self.model.obs_dim(), self.model.act_dim());
        if state.fitted {
            self.model = DynamicsModel::load_for(&dir.join("model"), o, a)?;
        }
        self.data.load(dir, with_buffer)?;
        self.state = state;
        Ok(())
    }

    fn planning_prior(&mut self) -> Option<&mut dyn PlanningPrior> {
        Some(self)
    }

    fn dynamics_model(&self) -> Option<&DynamicsModel> {
        Some(&self.model)
    }
}

impl OfflineLearner for MopoAgent {
    fn check_data(&self, data: &TransitionData) -> Result<()> {
        check_dataset(data, self.obs_dim, &self.low, &self.high)
    }

    fn prepare(
        &mut self,
        data: &TransitionData,
        progress: &mut dyn FnMut(&EpochProgress<'_>),
    ) -> Result<Option<String>> {
        if self.state.fitted {
            return Ok(None);
        }
        let line = if self.model_dir.is_empty() {
            let t = Instant::now();
            let report = self.model.fit_with_progress(
                &data.transitions(),
                &mut self.state.model_rng,
                progress,
            )?;
            self.state.holdout_mse = Some(report.elite_holdout_mse());
            self.state.epochs = Some(report.epochs);
            format!(
                "ensemble fitted on {} transitions: {} epochs in {:.0} s, elite hold-out MSE {:.5}",
                data.len(),
                report.epochs,
                t.elapsed().as_secs_f64(),
                report.elite_holdout_mse()
            )
        } else {
            let dir = Path::new(&self.model_dir);
            let (o, a) = (self.model.obs_dim(), self.model.act_dim());
            let model = crate::model::cli::load_offline_model(dir, o, a)?;
            if !model.learns_reward() {
                return Err(Error::Input(format!(
                    "offline.model {} does not learn the reward, which MOPO's rollouts need: fit one with model.learn_reward = true",
                    dir.display()
                )));
            }
            self.model = model;
            format!("ensemble loaded from {}", dir.display())
        };
        self.state.fitted = true;
        Ok(Some(line))
    }

    fn update(&mut self, data: &TransitionData) -> Result<()> {
        if !self.state.fitted {
            return Err(Error::Input(
                "MOPO: the ensemble is not fitted yet (prepare was not called)".into(),
            ));
        }
        if self.state.updates.is_multiple_of(self.cfg.rollout_every) {
            self.data
                .round(&data.obs, &mut self.sac, &self.model, self.task.as_ref())?;
        }
        self.data
            .fill_batch(&mut self.batch, |batch, rng, at, count| {
                data.sample_rows_into(batch, rng, at, count)
            });
        self.sac.update_on(&self.batch, None)?;
        self.state.updates += 1;
        Ok(())
    }
}

forward_planning_prior!(MopoAgent, sac);
