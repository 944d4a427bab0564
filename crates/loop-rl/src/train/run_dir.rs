//! A run directory: `config.toml` (the resolved config), `metrics.csv` + `metrics.jsonl`,
//! `train.log` and `checkpoints/`. A directory that already holds a run is never overwritten.

use std::path::{Path, PathBuf};

use crate::config::Config;
use crate::error::{Error, IoContext, Result};

pub struct RunDir {
    pub path: PathBuf,
}

/// `runs/<task>/<algo>/<seed>-<UTC timestamp>`.
pub fn default_path(config: &Config) -> PathBuf {
    let stamp = jiff::Timestamp::now()
        .strftime("%Y%m%dT%H%M%SZ")
        .to_string();
    PathBuf::from("runs")
        .join(&config.env.id)
        .join(&config.run.algo)
        .join(format!("{}-{stamp}", config.run.seed))
}

impl RunDir {
    /// Creates the directory (or uses an empty existing one) and writes `config.toml`.
    pub fn create(path: &Path, config: &Config, env_source: &str) -> Result<Self> {
        if path.join("metrics.csv").exists() || path.join("config.toml").exists() {
            return Err(Error::Input(format!(
                "{} already holds a run; choose another --out (results are never overwritten)",
                path.display()
            )));
        }
        std::fs::create_dir_all(path.join("checkpoints")).at(path)?;
        let header = format!(
            "# loop-rl {} — resolved config of this run\n# task: {} ({env_source})\n\n",
            env!("CARGO_PKG_VERSION"),
            config.env.id
        );
        let file = path.join("config.toml");
        std::fs::write(&file, header + &config.to_toml()).at(&file)?;
        Ok(Self {
            path: path.to_path_buf(),
        })
    }

    /// An existing run directory (for `--resume` and `eval`), with its resolved config.
    pub fn open(path: &Path) -> Result<(Self, Config)> {
        let file = path.join("config.toml");
        let text = std::fs::read_to_string(&file).map_err(|_| {
            Error::Input(format!(
                "{} is not a loop-rl run directory (no config.toml)",
                path.display()
            ))
        })?;
        let config = crate::config::ConfigBuilder::new()
            .toml_str(&text)
            .and_then(|b| b.build())
            .map_err(|e| Error::Input(format!("{}: {e}", file.display())))?;
        Ok((
            Self {
                path: path.to_path_buf(),
            },
            config,
        ))
    }

    pub fn checkpoints(&self) -> PathBuf {
        self.path.join("checkpoints")
    }

    pub fn log_file(&self) -> PathBuf {
        self.path.join("train.log")
    }
}
