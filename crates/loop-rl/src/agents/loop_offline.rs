//! LOOP for offline RL (Algorithm 2, spec §2.6): the dynamics ensemble fitted once on the dataset,
//! an offline learner (CRR or PLAS) trained on it, and ARC-offline deploying that learner's actor
//! and critic: β = 1 (every candidate from the actor, plus Gaussian noise σ), one iteration,
//! horizon h, temperature η and the pessimism penalty β_pess (the `planner` section; Table 4's
//! values are the presets `loop-crr/<task>-<kind>`, `loop-plas/<task>-<kind>`).
//!
//! Every evaluation logs the planner's return as `eval_return` and the base learner's own
//! deterministic policy as `eval_base_return` on the same episodes: Table 5's two columns.

use std::cell::RefCell;
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use loop_envs::TaskFns;
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

use super::{Learner, OfflineBase, OfflineLearner};
use crate::buffer::TransitionData;
use crate::config::{Config, PlannerConfig, TerminalQ};
use crate::error::{Error, Result};
use crate::io::{read_json, write_json};
use crate::model::{DynamicsModel, ModelDynamics, PredictWorkspace};
use crate::plan::{Actor, PlanInputs, Planner, Value};
use crate::report::Row;
use crate::seeding::Seeds;

/// The base learner as the planner's actor and terminal value: both borrow it for one call.
struct Base<'a>(RefCell<&'a mut dyn OfflineBase>);

impl Actor for &Base<'_> {
    fn act(&mut self, obs: &[f32], rows: usize, out: &mut [f32]) -> Result<()> {
        self.0.borrow_mut().policy_batch(obs, rows, out)
    }
}

impl Value for &Base<'_> {
    fn q(
        &mut self,
        obs: &[f32],
        actions: &[f32],
        rows: usize,
        which: TerminalQ,
        out: &mut [f32],
    ) -> Result<()> {
        self.0.borrow_mut().q_batch(obs, actions, rows, which, out)
    }
}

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
    model: DynamicsModel,
    model_ws: PredictWorkspace,
    /// `offline.model`: a fitted model directory to use instead of fitting.
    model_dir: String,
    model_rng: Pcg64,
    planner: Planner,
    gamma: f64,
    low: Vec<f32>,
    high: Vec<f32>,
    task: Arc<dyn TaskFns>,
    /// The evaluation planner's noise, restarted after every evaluation so that each evaluation
    /// (and `loop-rl eval` of a checkpoint) plans with the same noise.
    eval_rng: Pcg64,
    eval_rng_start: Pcg64,
    obs32: Vec<f32>,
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
        let mut agent = Self {
            base,
            model_ws: model.workspace(1),
            model,
            model_dir: config.offline.model.clone(),
            model_rng: seeds.rng("offline-model-fit"),
            planner: Planner::new(&config.planner, gamma, obs_dim, low, high)?,
            gamma,
            low: low.to_vec(),
            high: high.to_vec(),
            task,
            eval_rng: seeds.rng("offline-plan"),
            eval_rng_start: seeds.rng("offline-plan"),
            obs32: vec![0.0; obs_dim],
            base_action: vec![0.0; act_dim],
            state: LoopOfflineState {
                fitted: false,
                holdout_mse: None,
                epochs: None,
                stats: Stats::default(),
            },
        };
        agent.fit_planner_to_model()?;
        Ok(agent)
    }

    /// Replaces the planner's settings (`loop-rl offline sweep` evaluates a grid of them on one
    /// trained agent). The evaluation noise restarts.
    pub fn set_planner(&mut self, cfg: &PlannerConfig) -> Result<()> {
        let obs_dim = self.obs32.len();
        self.planner = Planner::new(cfg, self.gamma, obs_dim, &self.low, &self.high)?;
        self.fit_planner_to_model()
    }

    /// Sizes the planner's and the model's buffers for the current planner and model (after
    /// either changed); the evaluation noise restarts.
    fn fit_planner_to_model(&mut self) -> Result<()> {
        let (elites_only, particles) = {
            let cfg = self.planner.config();
            (cfg.elites_only, cfg.particles)
        };
        let members = if elites_only {
            self.model.num_elites()
        } else {
            self.model.members()
        };
        self.planner.reserve(members);
        let (n_cand, _) = self.planner.candidates();
        self.model_ws = self.model.workspace(n_cand * particles);
        // Fails now, not at the first planned step, for a model that cannot plan.
        ModelDynamics::new(&self.model, elites_only, &mut self.model_ws)?;
        self.eval_rng = self.eval_rng_start.clone();
        Ok(())
    }

    pub fn model(&self) -> &DynamicsModel {
        &self.model
    }

    fn plan(&mut self, obs: &[f64], action: &mut [f32]) -> Result<()> {
        for (d, s) in self.obs32.iter_mut().zip(obs) {
            *d = *s as f32;
        }
        let elites_only = self.planner.config().elites_only;
        let mut dynamics = ModelDynamics::new(&self.model, elites_only, &mut self.model_ws)?;
        let base = Base(RefCell::new(self.base.as_mut()));
        let a = self.planner.act(PlanInputs {
            obs: &self.obs32,
            explore: false,
            dynamics: &mut dynamics,
            value: &mut &base,
            actor: &mut &base,
            task: self.task.as_ref(),
            rng: &mut self.eval_rng,
        })?;
        action.copy_from_slice(a);
        Ok(())
    }
}

impl Learner for LoopOfflineAgent {
    fn metric_columns(&self) -> Vec<&'static str> {
        let mut c = self.base.metric_columns();
        c.extend([
            "model_holdout_mse",
            "model_epochs",
            "plan_ms",
            "plan_ess",
            "plan_best_return",
            "actor_divergence",
        ]);
        c
    }

    fn act_eval(&mut self, obs: &[f64], new_episode: bool, action: &mut [f32]) -> Result<()> {
        if !self.state.fitted {
            return Err(Error::Input(
                "LOOP offline: the ensemble is not fitted yet (prepare was not called)".into(),
            ));
        }
        if new_episode {
            self.planner.reset();
        }
        let t = Instant::now();
        self.plan(obs, action)?;
        let plan_s = t.elapsed().as_secs_f64();
        self.base
            .act_eval(obs, new_episode, &mut self.base_action)?;
        let d2: f32 = self
            .base_action
            .iter()
            .zip(action.iter())
            .map(|(a, b)| (a - b) * (a - b))
            .sum();
        let stats = self.planner.stats();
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

    fn take_metrics(&mut self) -> Row {
        let s = std::mem::take(&mut self.state.stats);
        let mut row = self.base.take_metrics();
        if let Some(m) = self.state.holdout_mse {
            row.set("model_holdout_mse", m);
        }
        if let Some(e) = self.state.epochs {
            row.set("model_epochs", e as f64);
        }
        if s.planned > 0 {
            let n = s.planned as f64;
            row.set("plan_ms", s.plan_s / n * 1e3)
                .set("plan_ess", s.ess / n)
                .set("plan_best_return", s.best_return / n)
                .set("actor_divergence", s.divergence / n);
        }
        row
    }

    fn save(&self, dir: &Path, with_buffer: bool) -> Result<()> {
        self.base.save(dir, with_buffer)?;
        self.model.save(&dir.join("model"))?;
        write_json(&dir.join("loop_offline_state.json"), &self.state)
    }

    fn load(&mut self, dir: &Path, with_buffer: bool) -> Result<()> {
        self.base.load(dir, with_buffer)?;
        self.model = DynamicsModel::load_for(
            &dir.join("model"),
            self.model.obs_dim(),
            self.model.act_dim(),
        )?;
        self.state = read_json(&dir.join("loop_offline_state.json"))?;
        self.fit_planner_to_model()
    }
}

impl OfflineLearner for LoopOfflineAgent {
    fn check_data(&self, data: &TransitionData) -> Result<()> {
        self.base.check_data(data)
    }

    fn pretrain_steps(&self) -> usize {
        self.base.pretrain_steps()
    }

    fn prepare(&mut self, data: &TransitionData) -> Result<Option<String>> {
        let base = self.base.prepare(data)?;
        if self.state.fitted {
            return Ok(base);
        }
        let line = if self.model_dir.is_empty() {
            let t = Instant::now();
            let report = self.model.fit(&data.transitions(), &mut self.model_rng)?;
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
            self.model = DynamicsModel::load_for(dir, o, a).map_err(|e| match e {
                e @ Error::ModelDims { .. } => Error::Input(format!(
                    "offline.model {e}; fit one on this dataset with `loop-rl model fit --data DATASET --out DIR`"
                )),
                other => other,
            })?;
            format!("ensemble loaded from {}", dir.display())
        };
        self.state.fitted = true;
        self.fit_planner_to_model()?;
        Ok(Some(match base {
            Some(b) => format!("{b}; {line}"),
            None => line,
        }))
    }

    fn update(&mut self, data: &TransitionData) -> Result<()> {
        self.base.update(data)
    }
}
