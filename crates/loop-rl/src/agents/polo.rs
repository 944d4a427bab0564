//! Modified POLO (appendix D.2; Lowrey et al. 2019, "Plan Online, Learn Offline"), on the same
//! dynamics ensemble, replay buffer and planner as LOOP-SAC, with a learned model where POLO had
//! the simulator.
//!
//! - Acting: MPPI over H imagined rewards plus γ^H V(s_{H+1}) (the planner's state-value mode),
//!   warm-started from the previous step's plan, as LOOP's planner is. `planner.kind = cem`
//!   plans with CEM instead, to act and for the targets (appendix D.2 speaks of "the limited
//!   computation of CEM used for the value function update").
//! - Learning V: every `polo.update_every` steps, `polo.value_updates` times, `polo.value_batch`
//!   states are drawn IID from the replay buffer; each is planned from cold (no warm start: the
//!   states are unrelated, the amortisation LOOP and PETS rely on is lost, which is the cost the
//!   paper points to) with the current V, and the weighted mean H-step return of the planner's
//!   last iteration is the state's target (MPPI: softmax weights; CEM: the mean over its
//!   elites); one Adam step regresses V on the batch. With `polo.target_tau < 1` the target
//!   plans bootstrap with a polyak-averaged copy of V (moved after each step) instead of V.
//!
//! There is no actor and no Q: unlike LOOP, the value is that of the planner itself (the H-step
//! lookahead policy's, with V as its own bootstrap).

use std::path::Path;
use std::time::Instant;

use super::uniform_action;
use loop_envs::{BoxSpace, TaskFns};
use loop_nn::{Activation, Adam, AdamConfig, Device, InferenceWorkspace, Mlp, Tensor};
use rand::Rng;
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

use super::parts::{Part, load_parts, save_parts};
use super::{Learner, MetricSink, OnlineLearner, finite_loss};
use crate::buffer::{ReplayBuffer, Transition, Transitions};
use crate::config::{Config, PlannerConfig, PlannerKind, PoloConfig, TerminalQ};
use crate::error::{Error, Result};
use crate::model::DynamicsModel;
use crate::model_planner::{ModelPlanner, PlanFor};
use crate::plan::{NoActor, PlanStats, Planner, Value};
use crate::seeding::Seeds;

/// The state value V(s) as the planner's terminal value (the action it is given is ignored).
struct StateValue<'a> {
    net: &'a Mlp,
    ws: &'a mut InferenceWorkspace,
}

impl Value for StateValue<'_> {
    fn q(
        &mut self,
        obs: &[f32],
        _actions: &[f32],
        rows: usize,
        _which: TerminalQ,
        out: &mut [f32],
    ) -> Result<()> {
        self.net
            .infer(obs, rows, &mut out[..rows], self.ws)
            .map_err(Error::from)
    }
}

/// Sums since the last metrics row.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
struct Stats {
    steps: usize,
    plan_s: f64,
    value_s: f64,
    model_s: f64,
    planned: usize,
    plan_best_return: f64,
    plan_ess: f64,
    value_steps: usize,
    value_loss: f64,
    value_target: f64,
}

/// What a checkpoint restores besides the networks, the model and the buffer.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct PoloState {
    /// Uniform warm-up actions.
    explore_rng: Pcg64,
    /// The training planner's noise.
    plan_rng: Pcg64,
    /// The evaluation planner's noise, restarted after every evaluation.
    eval_rng: Pcg64,
    /// Hold-out draws and shuffles of the model fits.
    model_rng: Pcg64,
    /// Which replay states the value targets are planned from, and that planning's noise.
    target_rng: Pcg64,
    /// The training planner's warm start.
    solution: Vec<f32>,
    steps_seen: usize,
    fits: usize,
    last_holdout_mse: Option<f64>,
    last_epochs: Option<usize>,
    /// Target plans since the start of the run (the cost POLO adds to planning).
    target_plans: usize,
    stats: Stats,
}

/// Modified POLO (see the module docs).
pub struct PoloAgent {
    cfg: PoloConfig,
    buffer: ReplayBuffer,
    core: ModelPlanner,
    /// Plans from the IID replay states of the value targets (reset before each).
    target_planner: Planner,
    value: Mlp,
    /// The polyak copy of V the target plans bootstrap with (`polo.target_tau < 1`).
    value_target: Option<Mlp>,
    value_opt: Adam,
    ws: InferenceWorkspace,
    train_every: usize,
    start_steps: usize,
    eval_rng_start: Pcg64,
    low: Vec<f32>,
    high: Vec<f32>,
    obs_dim: usize,
    /// Scratch: one replay state, the batch's states and targets.
    state_row: Vec<f32>,
    batch_obs: Vec<f32>,
    batch_targets: Vec<f32>,
    state: PoloState,
}

impl PoloAgent {
    pub fn new(
        config: &Config,
        obs_dim: usize,
        action_space: &BoxSpace,
        task: Arc<dyn TaskFns>,
        seeds: &Seeds,
    ) -> Result<Self> {
        let cfg = config.polo.clone();
        let act_dim = action_space.low.len();
        let model = DynamicsModel::new(&config.model, obs_dim, act_dim, &mut seeds.rng("model"))?;
        let mut pcfg: PlannerConfig = config.planner.clone();
        if pcfg.kind == PlannerKind::Arc {
            pcfg.kind = PlannerKind::Mppi;
        }
        pcfg.actor_fraction = 0.0;
        let (low, high) = action_space.bounds_f32();
        let gamma = config.sac.gamma;
        let planner = || -> Result<Planner> {
            let mut p = Planner::new(&pcfg, gamma, obs_dim, &low, &high)?;
            p.set_state_value(true);
            Ok(p)
        };
        let (training, evaluation, target_planner) = (planner()?, planner()?, planner()?);
        let solution = training.solution().to_vec();
        let mut widths = vec![obs_dim];
        widths.extend_from_slice(&cfg.value_hidden);
        widths.push(1);
        let value = Mlp::new(
            &widths,
            Activation::Relu,
            Activation::Identity,
            &Device::Cpu,
            &mut seeds.rng("init"),
        )?;
        let value_opt = Adam::plain(value.params().vars(), AdamConfig::with_lr(cfg.value_lr))?;
        let value_target = if cfg.target_tau < 1.0 {
            Some(value.deep_clone()?)
        } else {
            None
        };
        Ok(Self {
            buffer: ReplayBuffer::new(config.sac.buffer_size, obs_dim, act_dim),
            core: ModelPlanner::new(model, Some(training), evaluation, task)?,
            target_planner,
            value,
            value_target,
            value_opt,
            ws: InferenceWorkspace::new(),
            train_every: config.model.train_every,
            start_steps: config.sac.start_steps,
            eval_rng_start: seeds.rng("eval-plan"),
            obs_dim,
            state_row: vec![0.0; obs_dim],
            batch_obs: Vec::with_capacity(cfg.value_batch * obs_dim),
            batch_targets: Vec::with_capacity(cfg.value_batch),
            state: PoloState {
                explore_rng: seeds.rng("explore"),
                plan_rng: seeds.rng("plan"),
                eval_rng: seeds.rng("eval-plan"),
                model_rng: seeds.rng("model-fit"),
                target_rng: seeds.rng("polo-targets"),
                solution,
                steps_seen: 0,
                fits: 0,
                last_holdout_mse: None,
                last_epochs: None,
                target_plans: 0,
                stats: Stats::default(),
            },
            low,
            high,
            cfg,
        })
    }

    pub fn buffer(&self) -> &ReplayBuffer {
        &self.buffer
    }

    pub fn model(&self) -> &DynamicsModel {
        self.core.model()
    }

    /// V(s) for `rows` observations `[rows, obs_dim]`.
    pub fn state_values(&mut self, obs: &[f32], rows: usize) -> Result<Vec<f32>> {
        let mut out = vec![0.0; rows];
        self.value.infer(obs, rows, &mut out, &mut self.ws)?;
        Ok(out)
    }

    /// The value target of one state: a cold plan from `state_row` with the current V (or its
    /// target copy), its last iteration's weighted mean return (softmax weights, or CEM's
    /// elites).
    fn plan_target(&mut self) -> Result<f32> {
        self.target_planner.reset();
        let mut value = StateValue {
            net: self.value_target.as_ref().unwrap_or(&self.value),
            ws: &mut self.ws,
        };
        let stats = self.core.plan_with(
            &mut self.target_planner,
            &self.state_row,
            false,
            &mut value,
            &mut NoActor,
            &mut self.state.target_rng,
        )?;
        self.state.target_plans += 1;
        Ok(stats.mean_return as f32)
    }

    /// One value gradient step: `polo.value_batch` IID replay states, their planned targets, one
    /// Adam step on the mean squared error.
    fn value_step(&mut self) -> Result<()> {
        let (n, o) = (self.cfg.value_batch, self.obs_dim);
        self.batch_obs.clear();
        self.batch_targets.clear();
        for _ in 0..n {
            let i = self.state.target_rng.random_range(0..self.buffer.len());
            self.state_row
                .copy_from_slice(&self.buffer.obs()[i * o..(i + 1) * o]);
            let y = self.plan_target()?;
            self.batch_obs.extend_from_slice(&self.state_row);
            self.batch_targets.push(y);
        }
        let dev = Device::Cpu;
        let x = Tensor::from_slice(&self.batch_obs, (n, o), &dev)?;
        let y = Tensor::from_slice(&self.batch_targets, n, &dev)?;
        let v = self.value.forward(&x)?.squeeze(1)?;
        let loss = (v - y)?.sqr()?.mean_all()?;
        let l = finite_loss(&loss, "POLO value")?;
        let grads = loss.backward()?;
        self.value_opt.step(&grads)?;
        if let Some(target) = &self.value_target {
            target
                .params()
                .polyak_from(&self.value.params(), self.cfg.target_tau)?;
        }
        let s = &mut self.state.stats;
        s.value_steps += 1;
        s.value_loss += l;
        s.value_target += self.batch_targets.iter().map(|&t| t as f64).sum::<f64>() / n as f64;
        Ok(())
    }

    /// Plans with the training or evaluation planner and the current V.
    fn plan(&mut self, obs: &[f64], which: PlanFor, action: &mut [f32]) -> Result<PlanStats> {
        let rng = match which {
            PlanFor::Training => &mut self.state.plan_rng,
            PlanFor::Evaluation => &mut self.state.eval_rng,
        };
        let mut value = StateValue {
            net: &self.value,
            ws: &mut self.ws,
        };
        self.core
            .plan(which, obs, &mut value, &mut NoActor, rng, action)
    }

    fn parts(&mut self) -> Vec<Part<'_>> {
        let mut parts = vec![Part::Params("polo_value.safetensors", self.value.params())];
        if let Some(target) = &self.value_target {
            parts.push(Part::Params(
                "polo_value_target.safetensors",
                target.params(),
            ));
        }
        parts.push(Part::Optimiser(
            "polo_value_adam.safetensors",
            &mut self.value_opt,
        ));
        parts.push(Part::Json("polo_state.json", &mut self.state));
        parts
    }
}

impl Learner for PoloAgent {
    fn act_eval(&mut self, obs: &[f64], new_episode: bool, action: &mut [f32]) -> Result<()> {
        if self.state.fits == 0 {
            // Nothing to plan with yet: uniform, from the evaluation stream.
            uniform_action(&mut self.state.eval_rng, &self.low, &self.high, action);
            return Ok(());
        }
        if new_episode {
            self.core.reset(PlanFor::Evaluation)?;
        }
        self.plan(obs, PlanFor::Evaluation, action)?;
        Ok(())
    }

    fn end_evaluation(&mut self) {
        self.state.eval_rng = self.eval_rng_start.clone();
    }

    fn report_metrics(&self, out: &mut MetricSink) {
        let st = &self.state;
        let s = &st.stats;
        let per_step_ms = |secs: f64| (s.steps > 0).then(|| secs / s.steps as f64 * 1e3);
        let per_plan = |sum: f64| (s.planned > 0).then(|| sum / s.planned as f64);
        let per_value = |sum: f64| (s.value_steps > 0).then(|| sum / s.value_steps as f64);
        out.put("value_loss", per_value(s.value_loss))
            .put("value_target", per_value(s.value_target))
            .put("target_plans", Some(st.target_plans as f64))
            .put("model_holdout_mse", st.last_holdout_mse)
            .put("model_epochs", st.last_epochs.map(|e| e as f64))
            .put("model_fits", Some(st.fits as f64))
            .put("plan_ms", per_step_ms(s.plan_s))
            .put("value_ms", per_step_ms(s.value_s))
            .put("model_ms", per_step_ms(s.model_s))
            .put("plan_best_return", per_plan(s.plan_best_return))
            .put("plan_ess", per_plan(s.plan_ess));
    }

    fn reset_metrics(&mut self) {
        self.state.stats = Stats::default();
    }

    fn save(&mut self, dir: &Path, with_buffer: bool) -> Result<()> {
        if with_buffer {
            self.buffer.save(&dir.join("replay.npz"))?;
        }
        self.core.save_model(&dir.join("model"))?;
        self.state.solution = self.core.planner(PlanFor::Training)?.solution().to_vec();
        save_parts(dir, self.parts())
    }

    fn load(&mut self, dir: &Path, with_buffer: bool) -> Result<()> {
        if with_buffer {
            self.buffer.load(&dir.join("replay.npz"))?;
        }
        self.core.load_model(&dir.join("model"))?;
        load_parts(dir, self.parts())?;
        let solution = self.state.solution.clone();
        self.core
            .planner_mut(PlanFor::Training)?
            .set_solution(&solution)
    }

    fn dynamics_model(&self) -> Option<&DynamicsModel> {
        Some(self.core.model())
    }
}

impl OnlineLearner for PoloAgent {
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
        if step < self.start_steps || self.state.fits == 0 {
            uniform_action(&mut self.state.explore_rng, &self.low, &self.high, action);
            return Ok(());
        }
        let t = Instant::now();
        let stats = self.plan(obs, PlanFor::Training, action)?;
        let s = &mut self.state.stats;
        s.plan_s += t.elapsed().as_secs_f64();
        s.planned += 1;
        s.plan_best_return += stats.best_return;
        s.plan_ess += stats.ess;
        Ok(())
    }

    fn observe(&mut self, t: &Transition<'_>) -> Result<()> {
        self.buffer.push(t);
        self.state.steps_seen += 1;
        let mut model_s = 0.0;
        let min_rows = self.core.model().min_fit_rows();
        if self.state.steps_seen.is_multiple_of(self.train_every) && self.buffer.len() >= min_rows {
            let start = Instant::now();
            let data = Transitions::from_buffer(&self.buffer);
            let report = self.core.fit(&data, &mut self.state.model_rng)?;
            self.state.fits += 1;
            self.state.last_holdout_mse = Some(report.elite_holdout_mse());
            self.state.last_epochs = Some(report.epochs);
            model_s = start.elapsed().as_secs_f64();
        }
        let mut value_s = 0.0;
        let due = self.state.fits > 0
            && self.state.steps_seen >= self.start_steps
            && self.state.steps_seen.is_multiple_of(self.cfg.update_every);
        if due {
            let start = Instant::now();
            for _ in 0..self.cfg.value_updates {
                self.value_step()?;
            }
            value_s = start.elapsed().as_secs_f64();
        }
        let s = &mut self.state.stats;
        s.steps += 1;
        s.model_s += model_s;
        s.value_s += value_s;
        Ok(())
    }
}
