//! LOOP-SAC (Algorithm 1, spec §2.5) and the paper's online comparisons that share its parts:
//! a SAC learner (the terminal value and the actor prior), the dynamics ensemble retrained every
//! K_m steps on the whole buffer, and a planner.
//!
//! - [`LoopMode::LoopSac`]: ARC acts; SAC learns off-policy from what ARC collected.
//! - [`LoopMode::SacEvalLoop`]: SAC acts and learns as plain SAC; ARC with its actor and critic
//!   is only evaluated (appendix D.6).
//! - [`LoopMode::Pets`]: the PETS-restricted baseline: CEM over H imagined rewards, no terminal
//!   value and no actor (`planner.kind = arc` is read as CEM here; `mppi` stays MPPI).
//! - [`LoopMode::LoopSarsa`]: LOOP-SARSA (appendix C.2, eq. 71): LOOP-SAC whose critic learns the
//!   SARSA backup r + γ Q(s′, a′) on replay tuples (s, a, r, s′, a′), the value of the policy that
//!   filled the buffer, instead of SAC's soft backup; the actor (ARC's prior) learns as SAC's.
//! - [`LoopMode::SafeLoop`]: safeLOOP (spec §2.7): LOOP-SAC whose planner is safeARC, constrained
//!   by the task's cost on predicted observations (config section `safe`).
//! - [`LoopMode::LoopMopo`]: LOOP-MOPO (appendix D.7): ARC plans on MOPO's SAC, trained on replay
//!   and penalised rollouts of the ensemble LOOP plans with ([`super::MopoLearner`]).
//! - [`LoopMode::LoopCrr`]: online LOOP-CRR (appendix D.7): ARC plans on CRR learning from the
//!   replay buffer ([`super::CrrLearner`]); discount `crr.gamma`, warm-up `crr.start_steps`.
//!
//! The learner is a [`LoopLearner`]: SAC, LOOP-MOPO's MOPO learner or online CRR.
//!
//! Every evaluation logs the planner's return as `eval_return` and, where an actor learns, the bare
//! actor's as `eval_actor_return`. The training and the evaluation planner have separate warm
//! starts and random streams, so evaluating does not change what training does.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use super::uniform_action;
use loop_envs::{BoxSpace, TaskFns};
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

use super::sac::{CriticTarget, SacAgent};
use super::{CrrLearner, Learner, LoopLearner, MetricSink, MopoLearner, OnlineLearner};
use crate::buffer::Transition;
use crate::buffer::Transitions;
use crate::config::{Config, PlannerConfig, PlannerKind};
use crate::error::{Error, Result};
use crate::io::{read_json, write_json};
use crate::model::DynamicsModel;
use crate::model_planner::{ModelPlanner, PlanFor, PlanningPrior, PriorPlan};
use crate::plan::{NoActor, PlanStats, Planner, ZeroValue};
use crate::seeding::Seeds;

/// Which of the planning agents.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LoopMode {
    /// `loop-sac`: ARC acts, SAC learns the value and the actor prior.
    LoopSac,
    /// `sac-evalloop`: SAC acts and learns; ARC only at evaluation.
    SacEvalLoop,
    /// `pets`: CEM over H model rewards, no value, no actor.
    Pets,
    /// `safeloop`: LOOP-SAC with safeARC.
    SafeLoop,
    /// `loop-sarsa`: LOOP-SAC with a SARSA critic target.
    LoopSarsa,
    /// `loop-mopo`: ARC plans on MOPO's SAC.
    LoopMopo,
    /// `loop-crr` without a dataset: ARC plans on CRR, online.
    LoopCrr,
}

impl LoopMode {
    fn learns_sac(self) -> bool {
        self != LoopMode::Pets
    }
    /// ARC acts in training and SAC learns from it.
    fn plans_for_sac(self) -> bool {
        matches!(
            self,
            LoopMode::LoopSac
                | LoopMode::SafeLoop
                | LoopMode::LoopSarsa
                | LoopMode::LoopMopo
                | LoopMode::LoopCrr
        )
    }
}

/// Sums since the last metrics row.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
struct Stats {
    steps: usize,
    plan_s: f64,
    sac_s: f64,
    model_s: f64,
    /// Planned training steps and the summed L2 distance ‖π_mean(s) − a_ARC‖.
    planned: usize,
    divergence: f64,
    plan_best_return: f64,
    plan_ess: f64,
    /// safeARC: summed planned cost, safe candidates, and steps that fell back to minimising cost.
    #[serde(default)]
    plan_cost: f64,
    #[serde(default)]
    plan_safe: f64,
    #[serde(default)]
    plan_fallbacks: usize,
    /// safeARC: summed iterations (fewer than planner.iterations with adaptive iterations).
    #[serde(default)]
    plan_iterations: usize,
}

/// What a checkpoint restores besides the networks.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct LoopState {
    /// Noise of the training planner (candidates, model samples, the executed draw).
    plan_rng: Pcg64,
    /// Noise of the evaluation planner; restarted after every evaluation, so each evaluation (and
    /// `loop-rl eval` of a checkpoint) plans with the same noise.
    eval_rng: Pcg64,
    /// Hold-out draws and shuffles of the model fits.
    model_rng: Pcg64,
    /// The training planner's warm start.
    solution: Vec<f32>,
    steps_seen: usize,
    fits: usize,
    last_holdout_mse: Option<f64>,
    last_epochs: Option<usize>,
    /// Adam steps of the last fit (absent in checkpoints written before it was logged).
    #[serde(default)]
    last_updates: Option<usize>,
    stats: Stats,
}

/// LOOP-SAC, SAC-evalLOOP, PETS, safeLOOP, LOOP-SARSA or LOOP-MOPO (see the module docs).
pub struct LoopSacAgent {
    mode: LoopMode,
    /// The learner ARC plans on (its actor and critic; PETS keeps only its buffer).
    sac: Box<dyn LoopLearner>,
    /// The ensemble with the training and the evaluation planner.
    core: ModelPlanner,
    train_every: usize,
    start_steps: usize,
    /// The start of the evaluation planner's stream.
    eval_rng_start: Pcg64,
    low: Vec<f32>,
    high: Vec<f32>,
    obs32: Vec<f32>,
    actor_action: Vec<f32>,
    state: LoopState,
}

impl LoopSacAgent {
    pub fn new(
        config: &Config,
        mode: LoopMode,
        obs_dim: usize,
        action_space: &BoxSpace,
        task: Arc<dyn TaskFns>,
        seeds: &Seeds,
    ) -> Result<Self> {
        let target = if mode == LoopMode::LoopSarsa {
            CriticTarget::Sarsa
        } else {
            CriticTarget::Soft
        };
        let sac: Box<dyn LoopLearner> = match mode {
            LoopMode::LoopMopo => Box::new(MopoLearner::new(
                config,
                obs_dim,
                action_space,
                task.clone(),
                seeds,
            )?),
            LoopMode::LoopCrr => {
                Box::new(CrrLearner::new(&config.crr, obs_dim, action_space, seeds)?)
            }
            _ => Box::new(
                SacAgent::new(&config.sac, obs_dim, action_space, seeds)?
                    .with_critic_target(target),
            ),
        };
        // The learner's own discount and warm-up.
        let (gamma, start_steps) = if mode == LoopMode::LoopCrr {
            (config.crr.gamma, config.crr.start_steps)
        } else {
            (config.sac.gamma, config.sac.start_steps)
        };
        let act_dim = action_space.low.len();
        let model = DynamicsModel::new(&config.model, obs_dim, act_dim, &mut seeds.rng("model"))?;
        let mut pcfg: PlannerConfig = config.planner.clone();
        if mode == LoopMode::Pets {
            if pcfg.kind == PlannerKind::Arc {
                pcfg.kind = PlannerKind::Cem;
            }
            pcfg.actor_fraction = 0.0;
        }
        let (low, high) = action_space.bounds_f32();
        let mut planner = Planner::new(&pcfg, gamma, obs_dim, &low, &high)?;
        let mut eval_planner = Planner::new(&pcfg, gamma, obs_dim, &low, &high)?;
        for p in [&mut planner, &mut eval_planner] {
            p.set_terminal_value(mode != LoopMode::Pets);
            if mode == LoopMode::SafeLoop {
                p.set_safety(Some(config.safe.clone()))?;
            }
        }
        let solution = planner.solution().to_vec();
        Ok(Self {
            mode,
            state: LoopState {
                plan_rng: seeds.rng("plan"),
                eval_rng: seeds.rng("eval-plan"),
                model_rng: seeds.rng("model-fit"),
                solution,
                steps_seen: 0,
                fits: 0,
                last_holdout_mse: None,
                last_epochs: None,
                last_updates: None,
                stats: Stats::default(),
            },
            sac,
            core: ModelPlanner::new(model, Some(planner), eval_planner, task)?,
            train_every: config.model.train_every,
            start_steps,
            eval_rng_start: seeds.rng("eval-plan"),
            obs32: vec![0.0; obs_dim],
            actor_action: vec![0.0; act_dim],
            low,
            high,
        })
    }

    /// The learner ARC plans on.
    pub fn learner(&self) -> &dyn LoopLearner {
        self.sac.as_ref()
    }

    pub fn model(&self) -> &DynamicsModel {
        self.core.model()
    }

    /// Plans from `obs` with the training or the evaluation planner: SAC's actor and critic as
    /// the prior and terminal value (PETS: neither). The call's statistics.
    fn plan(&mut self, obs: &[f64], which: PlanFor, action: &mut [f32]) -> Result<PlanStats> {
        let rng = match which {
            PlanFor::Training => &mut self.state.plan_rng,
            PlanFor::Evaluation => &mut self.state.eval_rng,
        };
        if self.mode == LoopMode::Pets {
            return self
                .core
                .plan(which, obs, &mut ZeroValue, &mut NoActor, rng, action);
        }
        let sac: &mut dyn PlanningPrior = self.sac.as_mut();
        let prior = PriorPlan::new(sac);
        self.core
            .plan(which, obs, &mut &prior, &mut &prior, rng, action)
    }

    /// The actor's deterministic action for the observation in `obs32`, into `actor_action`.
    fn actor_mean(&mut self, obs: &[f64]) -> Result<()> {
        for (d, s) in self.obs32.iter_mut().zip(obs) {
            *d = *s as f32;
        }
        self.sac
            .policy_batch(&self.obs32, 1, &mut self.actor_action)
    }

    /// One training call of the ensemble on the whole buffer.
    fn fit_model(&mut self) -> Result<()> {
        let data = Transitions::from_buffer(self.sac.buffer());
        let report = self.core.fit(&data, &mut self.state.model_rng)?;
        self.state.fits += 1;
        self.state.last_holdout_mse = Some(report.elite_holdout_mse());
        self.state.last_epochs = Some(report.epochs);
        self.state.last_updates = Some(report.updates);
        self.sac.model_refitted(self.core.model())
    }

    /// Whether the planner can act: past the random warm-up and with a trained model.
    fn can_plan(&self, step: usize) -> bool {
        step >= self.start_steps && self.state.fits > 0
    }
}

impl Learner for LoopSacAgent {
    fn extra_evaluations(&self) -> Vec<&'static str> {
        if self.mode.learns_sac() {
            vec!["eval_actor_return"]
        } else {
            Vec::new()
        }
    }

    fn act_eval(&mut self, obs: &[f64], new_episode: bool, action: &mut [f32]) -> Result<()> {
        if self.state.fits == 0 {
            // Nothing to plan with yet: the actor (PETS: uniform, as in its warm-up, drawn from
            // the evaluation stream so that evaluating leaves training's streams alone).
            if self.mode.learns_sac() {
                return self.sac.act_eval(obs, new_episode, action);
            }
            uniform_action(&mut self.state.eval_rng, &self.low, &self.high, action);
            return Ok(());
        }
        if new_episode {
            self.core.reset(PlanFor::Evaluation)?;
        }
        self.plan(obs, PlanFor::Evaluation, action)?;
        Ok(())
    }

    fn act_eval_extra(
        &mut self,
        which: usize,
        obs: &[f64],
        new_episode: bool,
        action: &mut [f32],
    ) -> Result<()> {
        if which != 0 || !self.mode.learns_sac() {
            return Err(Error::Input(format!("no extra evaluation {which}")));
        }
        self.sac.act_eval(obs, new_episode, action)
    }

    fn end_evaluation(&mut self) {
        self.sac.end_evaluation();
        self.state.eval_rng = self.eval_rng_start.clone();
    }

    fn report_metrics(&self, out: &mut MetricSink) {
        if self.mode.learns_sac() {
            self.sac.report_metrics(out);
        }
        let st = &self.state;
        let s = &st.stats;
        let per_step_ms = |secs: f64| (s.steps > 0).then(|| secs / s.steps as f64 * 1e3);
        let per_plan = |sum: f64| (s.planned > 0).then(|| sum / s.planned as f64);
        out.put("model_holdout_mse", st.last_holdout_mse)
            .put("model_epochs", st.last_epochs.map(|e| e as f64))
            .put("model_updates", st.last_updates.map(|u| u as f64))
            .put("model_fits", Some(st.fits as f64))
            .put("plan_ms", per_step_ms(s.plan_s))
            .put("sac_ms", per_step_ms(s.sac_s))
            .put("model_ms", per_step_ms(s.model_s));
        if self.mode != LoopMode::SacEvalLoop {
            out.put("plan_best_return", per_plan(s.plan_best_return))
                .put("plan_ess", per_plan(s.plan_ess));
        }
        if self.mode.plans_for_sac() {
            out.put("actor_divergence", per_plan(s.divergence));
        }
        if self.mode == LoopMode::SafeLoop {
            out.put("plan_cost", per_plan(s.plan_cost))
                .put("plan_safe_candidates", per_plan(s.plan_safe))
                .put("plan_unsafe_share", per_plan(s.plan_fallbacks as f64))
                .put("plan_iterations", per_plan(s.plan_iterations as f64));
        }
    }

    fn reset_metrics(&mut self) {
        if self.mode.learns_sac() {
            self.sac.reset_metrics();
        }
        self.state.stats = Stats::default();
    }

    fn save(&mut self, dir: &Path, with_buffer: bool) -> Result<()> {
        self.sac.save(dir, with_buffer)?;
        self.core.save_model(&dir.join("model"))?;
        let mut state = self.state.clone();
        state.solution = self.core.planner(PlanFor::Training)?.solution().to_vec();
        write_json(&dir.join("loop_state.json"), &state)
    }

    fn load(&mut self, dir: &Path, with_buffer: bool) -> Result<()> {
        self.sac.load(dir, with_buffer)?;
        self.core.load_model(&dir.join("model"))?;
        let state: LoopState = read_json(&dir.join("loop_state.json"))?;
        self.core
            .planner_mut(PlanFor::Training)?
            .set_solution(&state.solution)?;
        self.state = state;
        Ok(())
    }

    fn planning_prior(&mut self) -> Option<&mut dyn PlanningPrior> {
        // PETS plans without an actor or a terminal value: its SAC is never trained.
        (self.mode != LoopMode::Pets).then_some(self.sac.as_mut() as &mut dyn PlanningPrior)
    }

    fn dynamics_model(&self) -> Option<&DynamicsModel> {
        Some(self.core.model())
    }
}

impl OnlineLearner for LoopSacAgent {
    fn act(
        &mut self,
        obs: &[f64],
        step: usize,
        new_episode: bool,
        action: &mut [f32],
    ) -> Result<()> {
        if new_episode {
            self.core.reset(PlanFor::Training)?;
        }
        if self.mode == LoopMode::SacEvalLoop || !self.can_plan(step) {
            // SAC's own rule: uniform before start_steps, then the stochastic actor.
            return self.sac.act(obs, step, new_episode, action);
        }
        let t = Instant::now();
        let stats = self.plan(obs, PlanFor::Training, action)?;
        let s = &mut self.state.stats;
        s.plan_s += t.elapsed().as_secs_f64();
        s.planned += 1;
        s.plan_best_return += stats.best_return;
        s.plan_ess += stats.ess;
        s.plan_cost += stats.planned_cost;
        s.plan_safe += stats.safe_candidates as f64;
        s.plan_fallbacks += stats.cost_fallback as usize;
        s.plan_iterations += stats.iterations;
        if self.mode.plans_for_sac() {
            self.actor_mean(obs)?;
            let d2: f32 = self
                .actor_action
                .iter()
                .zip(action.iter())
                .map(|(a, b)| (a - b) * (a - b))
                .sum();
            self.state.stats.divergence += d2.sqrt() as f64;
        }
        Ok(())
    }

    fn observe(&mut self, t: &Transition<'_>) -> Result<()> {
        let start = Instant::now();
        if self.mode.learns_sac() {
            self.sac.observe(t)?;
        } else {
            self.sac.store(t);
        }
        let sac_s = start.elapsed().as_secs_f64();
        self.state.steps_seen += 1;
        let mut model_s = 0.0;
        // The fit needs a non-empty hold-out and training split.
        let min_rows = self.core.model().min_fit_rows();
        if self.state.steps_seen.is_multiple_of(self.train_every)
            && self.sac.buffer().len() >= min_rows
        {
            let start = Instant::now();
            self.fit_model()?;
            model_s = start.elapsed().as_secs_f64();
        }
        let s = &mut self.state.stats;
        s.steps += 1;
        s.sac_s += sac_s;
        s.model_s += model_s;
        Ok(())
    }
}
