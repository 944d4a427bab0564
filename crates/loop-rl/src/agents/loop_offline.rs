//! LOOP for offline RL (Algorithm 2, spec §2.6): the dynamics ensemble fitted once on the dataset,
//! an offline learner (CRR or PLAS) trained on it, and ARC-offline deploying that learner's actor
//! and critic: β = 1 (every candidate from the actor, plus Gaussian noise σ), one iteration,
//! horizon h, temperature η and the pessimism penalty β_pess (the `planner` section; Table 4's
//! values are the presets `loop-crr/<task>-<kind>`, `loop-plas/<task>-<kind>`).
//!
//! Every evaluation logs the planner's return as `eval_return` and the base learner's own
//! deterministic policy as `eval_base_return` on the same episodes: Table 5's two columns.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use loop_envs::TaskFns;
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

use super::{Learner, MetricSink, OfflineBase, OfflineLearner};
use crate::buffer::TransitionData;
use crate::config::{Config, PlannerConfig};
use crate::error::{Error, Result};
use crate::io::{read_json, write_json};
use crate::model::{DynamicsModel, EpochProgress};
use crate::model_planner::{ModelPlanner, PlanFor, PlanningPrior, PriorPlan};
use crate::plan::Planner;
use crate::seeding::Seeds;

/// Sums over the planned evaluation steps since the last metrics row.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
struct Stats {
    planned: usize,
    plan_s: f64,
    ess: f64,
    best_return: f64,
    /// Summed L2 distance between the base policy's action and ARC's.
    divergence: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct LoopOfflineState {
    /// Whether the ensemble was fitted (or loaded from `offline.model`).
    fitted: bool,
    holdout_mse: Option<f64>,
    epochs: Option<usize>,
    stats: Stats,
}

/// LOOP-CRR or LOOP-PLAS: a base offline learner, the ensemble and the ARC-offline planner.
pub struct LoopOfflineAgent {
    base: Box<dyn OfflineBase>,
    /// The ensemble and the ARC-offline planner (evaluation only: offline, nothing acts in
    /// training).
    core: ModelPlanner,
    /// `offline.model`: a fitted model directory to use instead of fitting.
    model_dir: String,
    model_rng: Pcg64,
    gamma: f64,
    obs_dim: usize,
    low: Vec<f32>,
    high: Vec<f32>,
    /// The evaluation planner's noise, restarted after every evaluation so that each evaluation
    /// (and `loop-rl eval` of a checkpoint) plans with the same noise.
    eval_rng: Pcg64,
    eval_rng_start: Pcg64,
    base_action: Vec<f32>,
    state: LoopOfflineState,
}

impl LoopOfflineAgent {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        config: &Config,
        base: Box<dyn OfflineBase>,
        gamma: f64,
        obs_dim: usize,
        low: &[f32],
        high: &[f32],
        task: Arc<dyn TaskFns>,
        seeds: &Seeds,
    ) -> Result<Self> {
        let act_dim = low.len();
        let model = DynamicsModel::new(
            &config.model,
            obs_dim,
            act_dim,
            &mut seeds.rng("offline-model-init"),
        )?;
        let planner = Planner::new(&config.planner, gamma, obs_dim, low, high)?;
        Ok(Self {
            base,
            core: ModelPlanner::new(model, None, planner, task)?,
            model_dir: config.offline.model.clone(),
            model_rng: seeds.rng("offline-model-fit"),
            gamma,
            obs_dim,
            low: low.to_vec(),
            high: high.to_vec(),
            eval_rng: seeds.rng("offline-plan"),
            eval_rng_start: seeds.rng("offline-plan"),
            base_action: vec![0.0; act_dim],
            state: LoopOfflineState {
                fitted: false,
                holdout_mse: None,
                epochs: None,
                stats: Stats::default(),
            },
        })
    }

    /// Replaces the planner's settings (`loop-rl offline sweep` evaluates a grid of them on one
    /// trained agent). The evaluation noise restarts.
    pub fn set_planner(&mut self, cfg: &PlannerConfig) -> Result<()> {
        let planner = Planner::new(cfg, self.gamma, self.obs_dim, &self.low, &self.high)?;
        self.core.set_evaluation_planner(planner)?;
        self.eval_rng = self.eval_rng_start.clone();
        Ok(())
    }

    pub fn model(&self) -> &DynamicsModel {
        self.core.model()
    }
}

impl Learner for LoopOfflineAgent {
    fn act_eval(&mut self, obs: &[f64], new_episode: bool, action: &mut [f32]) -> Result<()> {
        if !self.state.fitted {
            return Err(Error::Input(
                "LOOP offline: the ensemble is not fitted yet (prepare was not called)".into(),
            ));
        }
        if new_episode {
            self.core.reset(PlanFor::Evaluation)?;
        }
        let t = Instant::now();
        let stats = {
            let base: &mut dyn PlanningPrior = self.base.as_mut();
            let prior = PriorPlan::new(base);
            self.core.plan(
                PlanFor::Evaluation,
                obs,
                &mut &prior,
                &mut &prior,
                &mut self.eval_rng,
                action,
            )?
        };
        let plan_s = t.elapsed().as_secs_f64();
        self.base
            .act_eval(obs, new_episode, &mut self.base_action)?;
        let d2: f32 = self
            .base_action
            .iter()
            .zip(action.iter())
            .map(|(a, b)| (a - b) * (a - b))
            .sum();
        let s = &mut self.state.stats;
        s.planned += 1;
        s.plan_s += plan_s;
        s.ess += stats.ess;
        s.best_return += stats.best_return;
        s.divergence += d2.sqrt() as f64;
        Ok(())
    }

    fn extra_evaluations(&self) -> Vec<&'static str> {
        vec!["eval_base_return"]
    }

    fn act_eval_extra(
        &mut self,
        which: usize,
        obs: &[f64],
        new_episode: bool,
        action: &mut [f32],
    ) -> Result<()> {
        if which != 0 {
            return Err(Error::Input(format!("no extra evaluation {which}")));
        }
        self.base.act_eval(obs, new_episode, action)
    }

    fn end_evaluation(&mut self) {
        self.base.end_evaluation();
        self.eval_rng = self.eval_rng_start.clone();
    }

    fn report_metrics(&self, out: &mut MetricSink) {
        self.base.report_metrics(out);
        let st = &self.state;
        let s = &st.stats;
        let per_plan = |sum: f64| (s.planned > 0).then(|| sum / s.planned as f64);
        out.put("model_holdout_mse", st.holdout_mse)
            .put("model_epochs", st.epochs.map(|e| e as f64))
            .put("plan_ms", per_plan(s.plan_s).map(|v| v * 1e3))
            .put("plan_ess", per_plan(s.ess))
            .put("plan_best_return", per_plan(s.best_return))
            .put("actor_divergence", per_plan(s.divergence));
    }

    fn reset_metrics(&mut self) {
        self.base.reset_metrics();
        self.state.stats = Stats::default();
    }

    fn save(&mut self, dir: &Path, with_buffer: bool) -> Result<()> {
        self.base.save(dir, with_buffer)?;
        self.core.save_model(&dir.join("model"))?;
        write_json(&dir.join("loop_offline_state.json"), &self.state)
    }

    fn load(&mut self, dir: &Path, with_buffer: bool) -> Result<()> {
        self.base.load(dir, with_buffer)?;
        self.core.load_model(&dir.join("model"))?;
        self.state = read_json(&dir.join("loop_offline_state.json"))?;
        self.eval_rng = self.eval_rng_start.clone();
        Ok(())
    }

    fn planning_prior(&mut self) -> Option<&mut dyn PlanningPrior> {
        Some(self.base.as_mut())
    }

    fn dynamics_model(&self) -> Option<&DynamicsModel> {
        Some(self.core.model())
    }
}

impl OfflineLearner for LoopOfflineAgent {
    fn check_data(&self, data: &TransitionData) -> Result<()> {
        self.base.check_data(data)
    }

    fn pretrain_steps(&self) -> usize {
        self.base.pretrain_steps()
    }

    fn prepare(
        &mut self,
        data: &TransitionData,
        progress: &mut dyn FnMut(&EpochProgress<'_>),
    ) -> Result<Option<String>> {
        let base = self.base.prepare(data, progress)?;
        if self.state.fitted {
            return Ok(base);
        }
        let line = if self.model_dir.is_empty() {
            let t = Instant::now();
            let report =
                self.core
                    .fit_with_progress(&data.transitions(), &mut self.model_rng, progress)?;
            self.core.resize()?;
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
            let (o, a) = (self.core.model().obs_dim(), self.core.model().act_dim());
            let model = crate::model::cli::load_offline_model(dir, o, a)?;
            self.core.set_model(model)?;
            format!("ensemble loaded from {}", dir.display())
        };
        self.state.fitted = true;
        self.eval_rng = self.eval_rng_start.clone();
        Ok(Some(match base {
            Some(b) => format!("{b}; {line}"),
            None => line,
        }))
    }

    fn update(&mut self, data: &TransitionData) -> Result<()> {
        self.base.update(data)
    }
}
