//! Learners that act in the online loop. Each implements [`Agent`]; the loop in `train::online`
//! is the same for all of them.

pub mod crr;
pub mod loop_offline;
pub mod loop_sac;
pub mod plas;
pub mod ppo_lag;
pub mod random;
pub mod sac;

pub use crr::CrrAgent;
pub use loop_offline::LoopOfflineAgent;
pub use loop_sac::{LoopMode, LoopSacAgent};
pub use plas::PlasAgent;
pub use ppo_lag::PpoLagAgent;
pub use random::RandomAgent;
pub use sac::SacAgent;

use std::path::Path;

use crate::buffer::Transition;
use crate::config::{Algo, Config};
use crate::error::{Error, Result};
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
        Algo::PpoLag => Ok(Box::new(PpoLagAgent::new(
            &config.ppo_lag,
            config.run.steps,
            spec.obs_dim(),
            &spec.action_space,
            &seeds,
        )?)),
        other => Err(Error::Input(format!(
            "run.algo `{other}` learns offline: pass --dataset FILE (offline.dataset)"
        ))),
    }
}

/// The offline learner that `config.run.algo` names (`crr`, `plas`, `loop-crr`, `loop-plas`),
/// for this task.
pub fn build_offline(config: &Config, env: &dyn Env) -> Result<Box<dyn OfflineAgent>> {
    if config.run.algo.is_offline_loop() {
        return Ok(Box::new(build_loop_offline(config, env)?));
    }
    build_offline_base(config, env, config.run.algo)
}

/// The base learner `algo` (`crr` or `plas`).
fn build_offline_base(config: &Config, env: &dyn Env, algo: Algo) -> Result<Box<dyn OfflineAgent>> {
    let seeds = Seeds::new(config.run.seed);
    let spec = env.spec();
    let (obs_dim, space) = (spec.obs_dim(), &spec.action_space);
    Ok(match algo {
        Algo::Crr => Box::new(CrrAgent::new(&config.crr, obs_dim, space, &seeds)?),
        Algo::Plas => Box::new(PlasAgent::new(&config.plas, obs_dim, space, &seeds)?),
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

/// A learner of the offline loop: gradient steps on a fixed dataset, deterministic evaluation.
pub trait OfflineAgent {
    /// The columns this agent adds to `metrics.csv`.
    fn metric_columns(&self) -> Vec<&'static str>;
    /// Checks that the dataset fits this agent's task (dimensions, action bounds).
    fn check_data(&self, data: &crate::buffer::TransitionData) -> Result<()>;
    /// Gradient steps at the start of `run.steps` that train a part the policy builds on (PLAS's
    /// VAE) and not the policy: the loop does not evaluate before they are done.
    fn pretrain_steps(&self) -> usize {
        0
    }
    /// Work before the first gradient step of a fresh run (LOOP: fitting the ensemble on
    /// `data`); returns a line for the log when there was some. The loop checkpoints after it.
    fn prepare(&mut self, data: &crate::buffer::TransitionData) -> Result<Option<String>> {
        let _ = data;
        Ok(None)
    }
    /// One gradient step on a minibatch of `data`.
    fn update(&mut self, data: &crate::buffer::TransitionData) -> Result<()>;
    /// The deterministic action for evaluation; `new_episode` says `obs` starts an episode.
    fn act_eval(&mut self, obs: &[f64], new_episode: bool, action: &mut [f32]) -> Result<()>;
    /// Other deterministic policies the loop evaluates on the same episodes, by the metrics
    /// column of their mean return (LOOP offline: `eval_base_return`, the base learner alone).
    fn extra_evaluations(&self) -> Vec<&'static str> {
        Vec::new()
    }
    /// The action of extra evaluation `which`.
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
    /// The deterministic policy on a batch, `obs` `[rows, obs_dim]` → `out` `[rows, act_dim]`:
    /// the actor prior of ARC-offline.
    fn policy_batch(&mut self, obs: &[f32], rows: usize, out: &mut [f32]) -> Result<()> {
        let _ = (obs, rows, out);
        Err(Error::Input(
            "this learner has no batched policy to plan with".into(),
        ))
    }
    /// The critic on a batch, combined as `which` says: ARC-offline's terminal value.
    fn q_batch(
        &mut self,
        obs: &[f32],
        actions: &[f32],
        rows: usize,
        which: crate::config::TerminalQ,
        out: &mut [f32],
    ) -> Result<()> {
        let _ = (obs, actions, rows, which, out);
        Err(Error::Input(
            "this learner has no critic to plan with".into(),
        ))
    }
    /// Averages since the last call.
    fn take_metrics(&mut self) -> Row;
    /// Networks, optimiser moments and random streams.
    fn save(&self, dir: &Path) -> Result<()>;
    fn load(&mut self, dir: &Path) -> Result<()>;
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
