//! The LOOP core that every planning learner wraps (LOOP-SAC, safeLOOP, PETS, SAC-evalLOOP,
//! LOOP offline): the dynamics ensemble, the planner that rolls candidates through it, and the
//! buffers that one planning call needs, kept sized to the model and the planner.
//!
//! A learner owns one [`ModelPlanner`] and chooses the parts around it: which prior and terminal
//! value the planner uses (a [`PlanningPrior`] through [`PriorPlan`], or none for PETS), which
//! noise stream each call draws from, and what it logs.

use std::cell::RefCell;
use std::path::Path;
use std::sync::Arc;

use loop_envs::TaskFns;
use rand::Rng;

use crate::buffer::Transitions;
use crate::config::TerminalQ;
use crate::error::{Error, Result};
use crate::model::{DynamicsModel, EpochProgress, FitReport, ModelDynamics, PredictWorkspace};
use crate::plan::{Actor, PlanInputs, PlanStats, Planner, Value};

/// A learner that can serve as ARC's actor prior and terminal value (SAC, CRR, PLAS).
pub trait PlanningPrior {
    /// The deterministic policy on a batch, `obs` `[rows, obs_dim]` → `out` `[rows, act_dim]`.
    fn policy_batch(&mut self, obs: &[f32], rows: usize, out: &mut [f32]) -> Result<()>;
    /// One sample of the stochastic policy per row, noise from `rng` (safeARC's stochastic
    /// candidates); a deterministic policy returns [`PlanningPrior::policy_batch`]'s action.
    fn sample_batch(
        &mut self,
        obs: &[f32],
        rows: usize,
        rng: &mut dyn rand::RngCore,
        out: &mut [f32],
    ) -> Result<()> {
        let _ = rng;
        self.policy_batch(obs, rows, out)
    }
    /// The critic on a batch, combined as `which` says.
    fn q_batch(
        &mut self,
        obs: &[f32],
        actions: &[f32],
        rows: usize,
        which: TerminalQ,
        out: &mut [f32],
    ) -> Result<()>;
}

/// Which of the two planners a call uses: training keeps its own warm start and noise apart
/// from evaluation's, so evaluating does not change what training does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlanFor {
    Training,
    Evaluation,
}

/// The dynamics ensemble and the planners over it.
pub struct ModelPlanner {
    model: DynamicsModel,
    model_ws: PredictWorkspace,
    /// The planner that acts in training (none for learners that plan only to evaluate).
    training: Option<Planner>,
    evaluation: Planner,
    task: Arc<dyn TaskFns>,
    obs32: Vec<f32>,
}

impl ModelPlanner {
    /// `model` planned over by `evaluation` and, where the learner plans in training too,
    /// `training` (same settings, its own warm start).
    pub fn new(
        model: DynamicsModel,
        training: Option<Planner>,
        evaluation: Planner,
        task: Arc<dyn TaskFns>,
    ) -> Result<Self> {
        let obs_dim = model.obs_dim();
        let mut core = Self {
            model_ws: model.workspace(1),
            model,
            training,
            evaluation,
            task,
            obs32: vec![0.0; obs_dim],
        };
        core.resize()?;
        Ok(core)
    }

    /// Sizes the planners' and the model's buffers for the current model and planners (after
    /// either changed), and fails now, not at the first planned step, for a model that cannot
    /// plan.
    pub fn resize(&mut self) -> Result<()> {
        let (elites_only, particles) = {
            let cfg = self.evaluation.config();
            (cfg.elites_only, cfg.particles)
        };
        let members = if elites_only {
            self.model.num_elites()
        } else {
            self.model.members()
        };
        for p in self.training.iter_mut().chain([&mut self.evaluation]) {
            p.reserve(members);
        }
        let (n_cand, _) = self.evaluation.candidates();
        self.model_ws = self.model.workspace(n_cand * particles);
        ModelDynamics::new(&self.model, elites_only, &mut self.model_ws)?;
        Ok(())
    }

    pub fn model(&self) -> &DynamicsModel {
        &self.model
    }

    /// Replaces the model (a loaded one); the buffers follow.
    pub fn set_model(&mut self, model: DynamicsModel) -> Result<()> {
        self.model = model;
        self.resize()
    }

    /// Loads the model saved under `dir` by [`ModelPlanner::save_model`].
    pub fn load_model(&mut self, dir: &Path) -> Result<()> {
        let (o, a) = (self.model.obs_dim(), self.model.act_dim());
        self.set_model(DynamicsModel::load_for(dir, o, a)?)
    }

    /// Saves the model (its optimiser state too) under `dir`.
    pub fn save_model(&self, dir: &Path) -> Result<()> {
        self.model.save(dir)
    }

    /// One training call of the ensemble on `data` (spec §2.3); `rng` draws the hold-out and
    /// the shuffles.
    pub fn fit<R: Rng + ?Sized>(&mut self, data: &Transitions, rng: &mut R) -> Result<FitReport> {
        self.model.fit(data, rng)
    }

    /// [`ModelPlanner::fit`] that reports each epoch to `progress` as it ends.
    pub fn fit_with_progress<R: Rng + ?Sized>(
        &mut self,
        data: &Transitions,
        rng: &mut R,
        progress: &mut dyn FnMut(&EpochProgress<'_>),
    ) -> Result<FitReport> {
        self.model.fit_with_progress(data, rng, progress)
    }

    pub fn planner(&self, which: PlanFor) -> Result<&Planner> {
        match which {
            PlanFor::Training => self.training.as_ref().ok_or_else(no_training_planner),
            PlanFor::Evaluation => Ok(&self.evaluation),
        }
    }

    pub fn planner_mut(&mut self, which: PlanFor) -> Result<&mut Planner> {
        match which {
            PlanFor::Training => self.training.as_mut().ok_or_else(no_training_planner),
            PlanFor::Evaluation => Ok(&mut self.evaluation),
        }
    }

    /// Replaces the evaluation planner (`loop-rl offline sweep` evaluates a grid of settings on
    /// one trained learner); the buffers follow.
    pub fn set_evaluation_planner(&mut self, planner: Planner) -> Result<()> {
        self.evaluation = planner;
        self.resize()
    }

    /// Starts an episode: the planner forgets its warm start.
    pub fn reset(&mut self, which: PlanFor) -> Result<()> {
        self.planner_mut(which)?.reset();
        Ok(())
    }

    /// Plans from `obs` with the training or the evaluation planner, `value` as the terminal
    /// value and `actor` as the prior, noise from `rng`; writes the action to execute into
    /// `action` and returns the call's statistics.
    #[allow(clippy::too_many_arguments)]
    pub fn plan<V: Value + ?Sized, A: Actor + ?Sized, R: Rng + ?Sized>(
        &mut self,
        which: PlanFor,
        obs: &[f64],
        value: &mut V,
        actor: &mut A,
        rng: &mut R,
        action: &mut [f32],
    ) -> Result<PlanStats> {
        for (d, s) in self.obs32.iter_mut().zip(obs) {
            *d = *s as f32;
        }
        let planner = match which {
            PlanFor::Training => self.training.as_mut().ok_or_else(no_training_planner)?,
            PlanFor::Evaluation => &mut self.evaluation,
        };
        let elites_only = planner.config().elites_only;
        let mut dynamics = ModelDynamics::new(&self.model, elites_only, &mut self.model_ws)?;
        let planned = planner.act(PlanInputs {
            obs: &self.obs32,
            explore: which == PlanFor::Training,
            dynamics: &mut dynamics,
            value,
            actor,
            task: self.task.as_ref(),
            rng,
        })?;
        action.copy_from_slice(planned);
        Ok(planner.stats())
    }
}

impl ModelPlanner {
    /// Plans from `obs` with a planner the learner keeps itself (POLO's value targets, planned
    /// from replay states), through this model and task; `explore` as in [`PlanInputs`]. The
    /// planner must have the evaluation planner's candidates and particles, which the model's
    /// buffers are sized for.
    #[allow(clippy::too_many_arguments)]
    pub fn plan_with<V: Value + ?Sized, A: Actor + ?Sized, R: Rng + ?Sized>(
        &mut self,
        planner: &mut Planner,
        obs: &[f32],
        explore: bool,
        value: &mut V,
        actor: &mut A,
        rng: &mut R,
    ) -> Result<PlanStats> {
        let same_rows = planner.candidates() == self.evaluation.candidates()
            && planner.config().particles == self.evaluation.config().particles
            && planner.config().elites_only == self.evaluation.config().elites_only;
        if !same_rows {
            return Err(Error::Input(
                "plan_with: the planner must have the evaluation planner's candidates, particles and elites_only".into(),
            ));
        }
        let elites_only = planner.config().elites_only;
        let mut dynamics = ModelDynamics::new(&self.model, elites_only, &mut self.model_ws)?;
        planner.act(PlanInputs {
            obs,
            explore,
            dynamics: &mut dynamics,
            value,
            actor,
            task: self.task.as_ref(),
            rng,
        })?;
        Ok(planner.stats())
    }
}

fn no_training_planner() -> Error {
    Error::Input("this learner plans only to evaluate: it has no training planner".into())
}

/// A [`PlanningPrior`] as the planner's actor and terminal value: both borrow it for one call.
pub struct PriorPlan<'a>(RefCell<&'a mut dyn PlanningPrior>);

impl<'a> PriorPlan<'a> {
    pub fn new(prior: &'a mut dyn PlanningPrior) -> Self {
        Self(RefCell::new(prior))
    }
}

impl Actor for &PriorPlan<'_> {
    fn act(&mut self, obs: &[f32], rows: usize, out: &mut [f32]) -> Result<()> {
        self.0.borrow_mut().policy_batch(obs, rows, out)
    }

    fn sample(
        &mut self,
        obs: &[f32],
        rows: usize,
        rng: &mut dyn rand::RngCore,
        out: &mut [f32],
    ) -> Result<()> {
        self.0.borrow_mut().sample_batch(obs, rows, rng, out)
    }
}

impl Value for &PriorPlan<'_> {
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
