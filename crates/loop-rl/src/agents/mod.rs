//! Learners that act in the online loop. Each implements [`Agent`]; the loop in `train::online`
//! is the same for all of them.

pub mod crr;
pub mod loop_sac;
pub mod random;
pub mod sac;

pub use crr::CrrAgent;
pub use loop_sac::{LoopMode, LoopSacAgent};
pub use random::RandomAgent;
pub use sac::SacAgent;

use std::path::Path;

use crate::config::Config;
use crate::error::{Error, Result};
use crate::report::Row;
use crate::seeding::Seeds;
use loop_envs::Env;

/// A network error as this crate's error (the agents' candle and loop-nn calls).
pub(crate) fn nn(e: impl std::fmt::Display) -> Error {
    Error::Input(format!("network: {e}"))
}

/// The agent that `config.run.algo` names, for this task (its spec and, for the planners, its
/// termination function).
pub fn build(config: &Config, env: &dyn Env) -> Result<Box<dyn Agent>> {
    let seeds = Seeds::new(config.run.seed);
    let spec = env.spec();
    let planning = |mode| -> Result<Box<dyn Agent>> {
        Ok(Box::new(LoopSacAgent::new(
            config,
            mode,
            spec.obs_dim(),
            &spec.action_space,
            env.task_fns(),
            &seeds,
        )?))
    };
    match config.run.algo.as_str() {
        "random" => Ok(Box::new(RandomAgent::new(
            &spec.action_space,
            seeds.rng("policy"),
        ))),
        "sac" => Ok(Box::new(SacAgent::new(
            &config.sac,
            spec.obs_dim(),
            &spec.action_space,
            &seeds,
        )?)),
        "loop-sac" => planning(LoopMode::LoopSac),
        "sac-evalloop" => planning(LoopMode::SacEvalLoop),
        "pets" => planning(LoopMode::Pets),
        other => Err(Error::Input(format!(
            "run.algo `{other}` is not implemented"
        ))),
    }
}

/// The offline learner that `config.run.algo` names (`crr`), for this task.
pub fn build_offline(config: &Config, env: &dyn Env) -> Result<Box<dyn OfflineAgent>> {
    let seeds = Seeds::new(config.run.seed);
    let spec = env.spec();
    match config.run.algo.as_str() {
        "crr" => Ok(Box::new(CrrAgent::new(
            &config.crr,
            spec.obs_dim(),
            &spec.action_space,
            &seeds,
        )?)),
        other => Err(Error::Input(format!(
            "run.algo `{other}` is not an offline algorithm"
        ))),
    }
}

/// A learner of the offline loop: gradient steps on a fixed dataset, deterministic evaluation.
pub trait OfflineAgent {
    /// The columns this agent adds to `metrics.csv`.
    fn metric_columns(&self) -> Vec<&'static str>;
    /// Checks that the dataset fits this agent's task (dimensions, action bounds).
    fn check_data(&self, data: &crate::data::TransitionData) -> Result<()>;
    /// One gradient step on a minibatch of `data`.
    fn update(&mut self, data: &crate::data::TransitionData) -> Result<()>;
    /// The deterministic action for evaluation.
    fn act_eval(&mut self, obs: &[f64], action: &mut [f32]) -> Result<()>;
    /// Averages since the last call.
    fn take_metrics(&mut self) -> Row;
    /// Networks, optimiser moments and random streams.
    fn save(&self, dir: &Path) -> Result<()>;
    fn load(&mut self, dir: &Path) -> Result<()>;
}

/// One environment transition, as the agent sees it.
#[derive(Debug, Clone, Copy)]
pub struct Transition<'a> {
    pub obs: &'a [f64],
    pub action: &'a [f32],
    pub reward: f64,
    pub cost: f64,
    pub next_obs: &'a [f64],
    /// Terminal: no bootstrap past `next_obs`.
    pub terminated: bool,
    /// Cut by the time limit: bootstrap as usual.
    pub truncated: bool,
}

/// An agent of the online loop.
pub trait Agent {
    /// The columns this agent adds to `metrics.csv` (after the loop's own).
    fn metric_columns(&self) -> Vec<&'static str>;

    /// The action to execute in the training environment; `step` counts environment steps so far,
    /// `new_episode` says that `obs` is the first observation of an episode.
    fn act(
        &mut self,
        obs: &[f64],
        step: usize,
        new_episode: bool,
        action: &mut [f32],
    ) -> Result<()>;

    /// The deterministic action for evaluation (on the loop's separate evaluation environment).
    fn act_eval(&mut self, obs: &[f64], new_episode: bool, action: &mut [f32]) -> Result<()>;

    /// Other deterministic policies the loop evaluates at each evaluation, by the metrics column
    /// of their mean return (e.g. LOOP's `eval_actor_return`: the bare actor without planning).
    fn extra_evaluations(&self) -> Vec<&'static str> {
        Vec::new()
    }

    /// The action of extra evaluation `which` (an index into [`Agent::extra_evaluations`]).
    fn act_eval_extra(
        &mut self,
        which: usize,
        obs: &[f64],
        new_episode: bool,
        action: &mut [f32],
    ) -> Result<()> {
        let _ = (obs, new_episode, action);
        Err(Error::Input(format!(
            "this agent has no extra evaluation {which}"
        )))
    }

    /// Learns from one transition (store it, update what is due).
    fn observe(&mut self, transition: &Transition<'_>) -> Result<()>;

    /// The agent's metrics since the last call (averages of losses and the like).
    fn take_metrics(&mut self) -> Row;

    /// Writes everything needed to continue training into `dir` (networks, optimiser moments,
    /// random streams; the replay buffer when `with_buffer`).
    fn save(&self, dir: &Path, with_buffer: bool) -> Result<()>;

    /// Restores what [`Agent::save`] wrote.
    fn load(&mut self, dir: &Path, with_buffer: bool) -> Result<()>;
}
