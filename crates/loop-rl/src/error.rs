//! The library's error type: every failure names what was wrong and, where there is one, the fix.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error(transparent)]
    Env(#[from] loop_envs::EnvError),
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{0}")]
    Input(String),
    /// A network failure (loop-nn: shapes, devices, checkpoint tensors) in a learner.
    #[error("network: {0}")]
    Network(#[from] loop_nn::Error),
    /// A failure of the dynamics ensemble's networks.
    #[error("dynamics model: {0}")]
    Model(loop_nn::Error),
    /// A failure of the networks the planner reads in place (actor, critic).
    #[error("planner networks: {0}")]
    PlannerNetwork(loop_nn::Error),
    /// A tensor operation's failure in a learner.
    #[error("network: {0}")]
    Tensor(#[from] candle_core::Error),
    /// A saved dynamics model of other dimensions than the task's.
    #[error("{}: the model is for {model_obs}+{model_act} dims, this task has {obs_dim}+{act_dim}", dir.display())]
    ModelDims {
        dir: PathBuf,
        model_obs: usize,
        model_act: usize,
        obs_dim: usize,
        act_dim: usize,
    },
    /// A `metrics.csv` without a column that was asked for.
    #[error("{}: no column `{name}` (columns: {})", path.display(), columns.join(", "))]
    MissingColumn {
        path: PathBuf,
        name: String,
        columns: Vec<String>,
    },
}

pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Attaches a path to an I/O error.
pub trait IoContext<T> {
    fn at(self, path: impl Into<PathBuf>) -> Result<T>;
}

impl<T> IoContext<T> for std::io::Result<T> {
    fn at(self, path: impl Into<PathBuf>) -> Result<T> {
        self.map_err(|source| Error::Io {
            path: path.into(),
            source,
        })
    }
}
