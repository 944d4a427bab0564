//! Where a run's environments come from, and how the caller steers a run: the registry's tasks
//! (the CLI), or environments a binding supplies (a Python `gymnasium.Env`), and the hooks that
//! stop a run at a step boundary and see each metrics row.

use std::sync::atomic::{AtomicBool, Ordering};

use loop_envs::{ActionRepeat, Env};

use crate::config::Config;
use crate::error::{Error, Result};
use crate::report::Row;

/// The prefix of `env.id` for a run on an environment that a binding supplied (e.g.
/// `python:Pendulum-v1`): such a run resumes only through that binding.
pub const FOREIGN_PREFIX: &str = "python:";

/// Which instance a loop asks for: training and evaluation never share one, so that evaluating
/// does not disturb the training episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EnvRole {
    Training,
    Evaluation,
}

/// A source of environment instances for one run.
pub trait EnvSource: Send {
    /// An instance for `role` (without the configured action repeat, which [`make_env`] adds).
    fn make(&self, role: EnvRole) -> Result<Box<dyn Env>>;
    /// Whether steps carry a safety cost (the loop then logs costs).
    fn has_cost(&self) -> bool;
}

/// The registry's task that `env.id` names, as `loop_envs::make` builds it.
#[derive(Debug, Clone)]
pub struct RegistryEnvs {
    id: String,
}

impl RegistryEnvs {
    pub fn of(config: &Config) -> Self {
        Self {
            id: config.env.id.clone(),
        }
    }
}

impl EnvSource for RegistryEnvs {
    fn make(&self, _role: EnvRole) -> Result<Box<dyn Env>> {
        if let Some(name) = self.id.strip_prefix(FOREIGN_PREFIX) {
            return Err(Error::Input(format!(
                "env.id `{}` is a Python environment ({name}) that only the Python package can step: train or resume this run from Python (loop_rl.train(env, resume=DIR))",
                self.id
            )));
        }
        Ok(loop_envs::make(&self.id)?)
    }
    fn has_cost(&self) -> bool {
        loop_envs::registry::has_cost(&self.id)
    }
}

/// An instance from `envs` for `role`, with `config`'s action repeat.
pub fn make_env(config: &Config, envs: &dyn EnvSource, role: EnvRole) -> Result<Box<dyn Env>> {
    let env = envs.make(role)?;
    Ok(if config.env.action_repeat > 1 {
        Box::new(ActionRepeat::new(env, config.env.action_repeat)?)
    } else {
        env
    })
}

/// What the caller of a training loop sees and steers.
pub trait RunHooks: Send {
    /// Called at every step boundary with the steps done so far: `Ok(true)` stops the run there
    /// (a checkpoint is written, as on Ctrl-C); an error ends it (the last checkpoint is kept).
    fn step_boundary(&mut self, step: usize) -> Result<bool>;
    /// Called after each metrics row is written.
    fn evaluated(&mut self, step: usize, row: &Row) -> Result<()> {
        let _ = (step, row);
        Ok(())
    }
    /// Whether the loop prints its progress on stderr (a bar or periodic lines); when false the
    /// lines go to the run's log only.
    fn prints_progress(&self) -> bool {
        true
    }
}

/// The CLI's hooks: a stop flag that a Ctrl-C handler raises.
pub struct StopFlag<'a>(pub &'a AtomicBool);

impl RunHooks for StopFlag<'_> {
    fn step_boundary(&mut self, _step: usize) -> Result<bool> {
        Ok(self.0.load(Ordering::SeqCst))
    }
}
