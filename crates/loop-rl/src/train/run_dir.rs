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
        let text = drop_retired_keys(&text, &file)?;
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

/// Keys that older versions wrote into `config.toml` and that no longer exist, with why. A run
/// directory of an older version still opens (for `--resume` and `eval`); the key is ignored.
const RETIRED_KEYS: &[(&str, &str, &str)] = &[
    (
        "sac",
        "log_std_min",
        "the log-std clamp is loop-nn's fixed [-20, 2]",
    ),
    (
        "sac",
        "log_std_max",
        "the log-std clamp is loop-nn's fixed [-20, 2]",
    ),
];

fn drop_retired_keys(text: &str, file: &Path) -> Result<String> {
    let mut table: toml::Table = text
        .parse()
        .map_err(|e| Error::Input(format!("{}: not TOML ({e})", file.display())))?;
    let mut dropped = false;
    for (section, key, why) in RETIRED_KEYS {
        if let Some(toml::Value::Table(t)) = table.get_mut(*section)
            && t.remove(*key).is_some()
        {
            eprintln!(
                "warning: {}: ignoring retired key {section}.{key} ({why})",
                file.display()
            );
            dropped = true;
        }
    }
    Ok(if dropped {
        toml::to_string(&table).expect("a parsed table serialises")
    } else {
        text.to_string()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_of_an_older_version_with_retired_keys_opens() {
        let dir = tempfile::tempdir().unwrap();
        let config = Config::default();
        RunDir::create(dir.path(), &config, "test").unwrap();
        let file = dir.path().join("config.toml");
        let text = std::fs::read_to_string(&file).unwrap();
        let old = text.replace("[sac]\n", "[sac]\nlog_std_min = -20.0\nlog_std_max = 2.0\n");
        assert_ne!(old, text);
        std::fs::write(&file, old).unwrap();
        let (_, opened) = RunDir::open(dir.path()).unwrap();
        assert_eq!(opened, config);
        // Any other unknown key is still an error.
        let bad = text.replace("[sac]\n", "[sac]\nlog_std_mox = 2.0\n");
        std::fs::write(&file, bad).unwrap();
        let err = RunDir::open(dir.path()).err().unwrap().to_string();
        assert!(err.contains("log_std_mox"), "{err}");
    }
}
