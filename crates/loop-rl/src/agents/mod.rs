//! The learners. Each implements [`Learner`] and [`OnlineLearner`] or [`OfflineLearner`]; the
//! loops in `train::online` and `train::offline` are the same for all of them. SAC, CRR and PLAS
//! also implement [`crate::model_planner::PlanningPrior`]: LOOP plans with their actor and critic.

/// Implements [`PlanningPrior`] for a learner by forwarding its three methods to the prior in
/// `self.$field` (MOPO's and LOOP-MOPO's SAC, online LOOP-CRR's CRR).
macro_rules! forward_planning_prior {
    ($learner:ty, $field:ident) => {
        impl $crate::model_planner::PlanningPrior for $learner {
            fn policy_batch(
                &mut self,
                obs: &[f32],
                rows: usize,
                out: &mut [f32],
            ) -> $crate::error::Result<()> {
                self.$field.policy_batch(obs, rows, out)
            }

            fn sample_batch(
                &mut self,
                obs: &[f32],
                rows: usize,
                rng: &mut dyn rand::RngCore,
                out: &mut [f32],
            ) -> $crate::error::Result<()> {
                self.$field.sample_batch(obs, rows, rng, out)
            }

            fn q_batch(
                &mut self,
                obs: &[f32],
                actions: &[f32],
                rows: usize,
                which: $crate::config::TerminalQ,
                out: &mut [f32],
            ) -> $crate::error::Result<()> {
                self.$field.q_batch(obs, actions, rows, which, out)
            }
        }
    };
}

mod blocks;
pub mod cpo;
pub mod crr;
pub mod lbpo;
pub mod loop_crr;
pub mod loop_mopo;
pub mod loop_offline;
pub mod loop_sac;
pub mod mbpo;
pub mod mopo;
mod on_policy;
mod parts;
pub mod plas;
pub mod polo;
pub mod ppo_lag;
pub mod random;
mod rollouts;
pub mod sac;
pub mod sac_ve;
mod trust_region;

pub(crate) use blocks::uniform_action;
pub use cpo::CpoAgent;
pub use crr::CrrAgent;
pub use lbpo::LbpoAgent;
pub use loop_crr::CrrLearner;
pub use loop_mopo::MopoLearner;
pub use loop_offline::LoopOfflineAgent;
pub use loop_sac::{LoopMode, LoopSacAgent};
pub use mbpo::MbpoAgent;
pub use mopo::MopoAgent;
pub use plas::PlasAgent;
pub use polo::PoloAgent;
pub use ppo_lag::PpoLagAgent;
pub use random::RandomAgent;
pub use sac::{CriticTarget, SacAgent};
pub use sac_ve::SacVeAgent;

use std::path::Path;

use crate::buffer::{ReplayBuffer, Transition};
use crate::config::{Algo, Config};
use crate::error::{Error, Result};
use crate::model_planner::PlanningPrior;
use crate::report::Row;
use crate::seeding::Seeds;
use loop_envs::Env;

/// A loss's value, or an error naming the network when it is NaN or ±∞. Checked before the
/// gradient step, so that the weights stay those of the last good step.
pub(crate) fn finite_loss(loss: &loop_nn::Tensor, network: &str) -> Result<f64> {
    let values = loss
        .to_dtype(candle_core::DType::F64)
        .and_then(|t| t.flatten_all())
        .and_then(|t| t.to_vec1::<f64>())?;
    let sum: f64 = values.iter().sum();
    if !sum.is_finite() {
        return Err(Error::Input(format!(
            "the {network} loss is {sum} (training diverged); lower the learning rates or check the data's scale"
        )));
    }
    Ok(sum)
}

/// The agent that `config.run.algo` names, for this task (its spec and, for the planners, its
/// termination function).
pub fn build(config: &Config, env: &dyn Env) -> Result<Box<dyn OnlineLearner>> {
    let seeds = Seeds::new(config.run.seed);
    let spec = env.spec();
    let planning = |mode| -> Result<Box<dyn OnlineLearner>> {
        Ok(Box::new(LoopSacAgent::new(
            config,
            mode,
            spec.obs_dim(),
            &spec.action_space,
            env.task_fns(),
            &seeds,
        )?))
    };
    match config.run.algo {
        Algo::Random => Ok(Box::new(RandomAgent::new(
            &spec.action_space,
            seeds.rng("policy"),
        ))),
        Algo::Sac => Ok(Box::new(SacAgent::new(
            &config.sac,
            spec.obs_dim(),
            &spec.action_space,
            &seeds,
        )?)),
        Algo::LoopSac => planning(LoopMode::LoopSac),
        Algo::SacEvalLoop => planning(LoopMode::SacEvalLoop),
        Algo::Pets => planning(LoopMode::Pets),
        Algo::SafeLoop => planning(LoopMode::SafeLoop),
        Algo::LoopSarsa => planning(LoopMode::LoopSarsa),
        Algo::LoopMopo => planning(LoopMode::LoopMopo),
        Algo::LoopCrr => planning(LoopMode::LoopCrr),
        Algo::SacVe => Ok(Box::new(SacVeAgent::new(
            config,
            spec.obs_dim(),
            &spec.action_space,
            env.task_fns(),
            &seeds,
        )?)),
        Algo::Mbpo => Ok(Box::new(MbpoAgent::new(
            config,
            spec.obs_dim(),
            &spec.action_space,
            env.task_fns(),
            &seeds,
        )?)),
        Algo::Polo => Ok(Box::new(PoloAgent::new(
            config,
            spec.obs_dim(),
            &spec.action_space,
            env.task_fns(),
            &seeds,
        )?)),
        Algo::PpoLag => Ok(Box::new(PpoLagAgent::new(
            &config.ppo_lag,
            config.run.steps,
            spec.obs_dim(),
            &spec.action_space,
            &seeds,
        )?)),
        Algo::Cpo => Ok(Box::new(CpoAgent::new(
            &config.cpo,
            spec.obs_dim(),
            &spec.action_space,
            &seeds,
        )?)),
        Algo::Lbpo => Ok(Box::new(LbpoAgent::new(
            &config.lbpo,
            spec.obs_dim(),
            &spec.action_space,
            &seeds,
        )?)),
        other => Err(Error::Input(format!(
            "run.algo `{other}` learns offline: pass --dataset FILE (offline.dataset)"
        ))),
    }
}

/// The offline learner that `config.run.algo` names (`crr`, `plas`, `mopo`, `loop-crr`,
/// `loop-plas`), for this task.
pub fn build_offline(config: &Config, env: &dyn Env) -> Result<Box<dyn OfflineLearner>> {
    if config.run.algo.is_offline_loop() {
        return Ok(Box::new(build_loop_offline(config, env)?));
    }
    let base: Box<dyn OfflineLearner> = build_offline_base(config, env, config.run.algo)?;
    Ok(base)
}

/// The base learner `algo` (`crr`, `plas` or `mopo`).
fn build_offline_base(config: &Config, env: &dyn Env, algo: Algo) -> Result<Box<dyn OfflineBase>> {
    let seeds = Seeds::new(config.run.seed);
    let spec = env.spec();
    let (obs_dim, space) = (spec.obs_dim(), &spec.action_space);
    Ok(match algo {
        Algo::Crr => Box::new(CrrAgent::new(&config.crr, obs_dim, space, &seeds)?),
        Algo::Plas => Box::new(PlasAgent::new(&config.plas, obs_dim, space, &seeds)?),
        Algo::Mopo => Box::new(MopoAgent::new(
            config,
            obs_dim,
            space,
            env.task_fns(),
            &seeds,
        )?),
        other => {
            return Err(Error::Input(format!(
                "run.algo `{other}` is not an offline algorithm"
            )));
        }
    })
}

/// LOOP offline (`loop-crr`, `loop-plas`): the base learner under ARC-offline.
pub fn build_loop_offline(config: &Config, env: &dyn Env) -> Result<LoopOfflineAgent> {
    let algo = config.run.algo;
    let Some(base_algo) = algo.base_learner() else {
        return Err(Error::Input(format!(
            "run.algo `{algo}` is not a LOOP offline algorithm (loop-crr, loop-plas)"
        )));
    };
    let base = build_offline_base(config, env, base_algo)?;
    let gamma = if base_algo == Algo::Plas {
        config.plas.gamma
    } else {
        config.crr.gamma
    };
    let spec = env.spec();
    let (low, high) = spec.action_space.bounds_f32();
    LoopOfflineAgent::new(
        config,
        base,
        gamma,
        spec.obs_dim(),
        &low,
        &high,
        env.task_fns(),
        &Seeds::new(config.run.seed),
    )
}

/// Where a learner reports its metrics: each column once, with its value (`None`: nothing to
/// report this time, e.g. no update since the last row, which leaves the cell empty).
#[derive(Debug, Default)]
pub struct MetricSink {
    names: Vec<&'static str>,
    row: Row,
}

impl MetricSink {
    pub fn put(&mut self, column: &'static str, value: Option<f64>) -> &mut Self {
        self.names.push(column);
        if let Some(v) = value {
            self.row.set(column, v);
        }
        self
    }
}

/// What every learner has, online or offline: its metrics, its deterministic policy and the
/// other policies it evaluates, and its checkpoint.
pub trait Learner {
    /// Reports each metrics column this learner adds to `metrics.csv` (after the loop's own)
    /// with its value since the last row: one declaration of the columns and their values.
    fn report_metrics(&self, out: &mut MetricSink);

    /// Starts the next metrics interval (clears the running sums [`Learner::report_metrics`]
    /// averages).
    fn reset_metrics(&mut self) {}

    /// The columns of [`Learner::report_metrics`], in order.
    fn metric_columns(&self) -> Vec<&'static str> {
        let mut sink = MetricSink::default();
        self.report_metrics(&mut sink);
        sink.names
    }

    /// The deterministic action for evaluation (on the loop's separate evaluation environment);
    /// `new_episode` says that `obs` is the first observation of an episode.
    fn act_eval(&mut self, obs: &[f64], new_episode: bool, action: &mut [f32]) -> Result<()>;

    /// Other deterministic policies the loop evaluates on the same episodes, by the metrics
    /// column of their mean return (LOOP's `eval_actor_return`: the bare actor; LOOP offline's
    /// `eval_base_return`: the base learner alone).
    fn extra_evaluations(&self) -> Vec<&'static str> {
        Vec::new()
    }

    /// The action of extra evaluation `which` (an index into [`Learner::extra_evaluations`]).
    fn act_eval_extra(
        &mut self,
        which: usize,
        obs: &[f64],
        new_episode: bool,
        action: &mut [f32],
    ) -> Result<()> {
        let _ = (obs, new_episode, action);
        Err(Error::Input(format!(
            "this learner has no extra evaluation {which}"
        )))
    }

    /// Called once after each evaluation (all its episodes, the extra ones too): a planner
    /// restarts its evaluation noise here, so that every evaluation (and `loop-rl eval` of a
    /// checkpoint) plans with the same noise.
    fn end_evaluation(&mut self) {}

    /// The learner's metrics since the last call (averages of losses and the like); the next
    /// interval starts.
    fn take_metrics(&mut self) -> Row {
        let mut sink = MetricSink::default();
        self.report_metrics(&mut sink);
        self.reset_metrics();
        sink.row
    }

    /// Writes everything needed to continue training into `dir` (networks, optimiser moments,
    /// random streams; the replay buffer when `with_buffer` and the learner has one).
    fn save(&mut self, dir: &Path, with_buffer: bool) -> Result<()>;

    /// Restores what [`Learner::save`] wrote.
    fn load(&mut self, dir: &Path, with_buffer: bool) -> Result<()>;

    /// The actor and critic that LOOP plans on (the bindings' `actor` and `q`); `None` for a
    /// learner without them (PETS, PPO-Lag, random).
    fn planning_prior(&mut self) -> Option<&mut dyn PlanningPrior> {
        None
    }

    /// The learned dynamics ensemble, for a learner that plans through one.
    fn dynamics_model(&self) -> Option<&crate::model::DynamicsModel> {
        None
    }
}

/// A learner of the online loop: it acts in the training environment and learns from each
/// transition.
pub trait OnlineLearner: Learner {
    /// The action to execute in the training environment; `step` counts environment steps so far,
    /// `new_episode` says that `obs` is the first observation of an episode.
    fn act(
        &mut self,
        obs: &[f64],
        step: usize,
        new_episode: bool,
        action: &mut [f32],
    ) -> Result<()>;

    /// Learns from one transition (store it, update what is due).
    fn observe(&mut self, transition: &Transition<'_>) -> Result<()>;
}

/// The off-policy learner that online LOOP plans on (SAC; LOOP-MOPO's MOPO learner): it acts
/// while the planner cannot (its own warm-up rule), learns from every transition it observes,
/// and is ARC's prior and terminal value.
pub trait LoopLearner: OnlineLearner + PlanningPrior {
    /// Stores a transition without learning from it (PETS never trains its learner).
    fn store(&mut self, t: &Transition<'_>);

    /// The replay buffer the ensemble is fitted on.
    fn buffer(&self) -> &ReplayBuffer;

    /// Called after each refit of the ensemble that LOOP plans with (LOOP-MOPO rolls it out).
    fn model_refitted(&mut self, model: &crate::model::DynamicsModel) -> Result<()> {
        let _ = model;
        Ok(())
    }
}

/// A learner of the offline loop: gradient steps on a fixed dataset.
pub trait OfflineLearner: Learner {
    /// Checks that the dataset fits this learner's task (dimensions, action bounds).
    fn check_data(&self, data: &crate::buffer::TransitionData) -> Result<()>;
    /// Gradient steps at the start of `run.steps` that train a part the policy builds on (PLAS's
    /// VAE) and not the policy: the loop does not evaluate before they are done.
    fn pretrain_steps(&self) -> usize {
        0
    }
    /// Work before the first gradient step of a fresh run (LOOP: fitting the ensemble on
    /// `data`); returns a line for the log when there was some. The loop checkpoints after it.
    /// A long preparation reports its progress (a fit's epochs) to `progress`, one line each.
    fn prepare(
        &mut self,
        data: &crate::buffer::TransitionData,
        progress: &mut dyn FnMut(&crate::model::EpochProgress<'_>),
    ) -> Result<Option<String>> {
        let _ = (data, progress);
        Ok(None)
    }
    /// One gradient step on a minibatch of `data`.
    fn update(&mut self, data: &crate::buffer::TransitionData) -> Result<()>;
}

/// An offline learner that LOOP offline plans on.
pub trait OfflineBase: OfflineLearner + PlanningPrior {}

impl<T: OfflineLearner + PlanningPrior> OfflineBase for T {}
