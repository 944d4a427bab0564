//! Offline datasets (spec §2.6): step-wise logs of a behaviour policy in D4RL's layout, read from
//! D4RL HDF5 files, Minari datasets or our `.npz`, written as D4RL HDF5 or `.npz`; the
//! transitions that Q-learning and the dynamics model train on, built the way D4RL's
//! `qlearning_dataset` builds them; normalised scores.
//!
//! The D4RL layout: `observations [N, obs_dim]`, `actions [N, act_dim]`, `rewards [N]`,
//! `terminals [N]`, `timeouts [N]` and optionally `next_observations [N, obs_dim]`. Row `i` is one
//! environment step; an episode ends at a row whose `terminals` or `timeouts` is set.

#[cfg(feature = "hdf5")]
pub mod hdf5;
pub mod npz;
pub mod score;
pub mod transitions;

use std::collections::BTreeMap;
use std::ops::Range;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::buffer::TransitionData;
pub use crate::config::NextObs;
use crate::error::{Error, Result};
pub use score::{ReferenceScores, normalised_score};

/// Where a dataset came from and how to score it: written into the files we make, read back from
/// them (other files leave most of it empty).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct DatasetMeta {
    /// Task id with its version, e.g. `HalfCheetah-v5`.
    pub env_id: Option<String>,
    /// `random`, `medium`, `medium-replay`, `medium-expert`, `expert`, or another name.
    pub kind: Option<String>,
    /// Seed of the run that made it.
    pub seed: Option<u64>,
    /// Return of a uniformly random policy on the same task version (the 0 of the score).
    pub ref_min_score: Option<f64>,
    /// Return of the expert policy on the same task version (the 100 of the score).
    pub ref_max_score: Option<f64>,
    /// Mean evaluation return of each behaviour policy that produced rows (e.g. `medium`).
    pub policy_returns: BTreeMap<String, f64>,
    /// Environment steps of training behind each behaviour policy.
    pub policy_steps: BTreeMap<String, usize>,
    /// Rows made per behaviour policy (`dataset make --size`; D4RL's datasets have 1M).
    pub size: Option<usize>,
    /// Free-form provenance (tool version, command, source file).
    pub source: Option<String>,
}

/// A step-wise dataset in D4RL's layout (row-major f32 arrays).
#[derive(Debug, Clone, PartialEq)]
pub struct Dataset {
    pub obs_dim: usize,
    pub act_dim: usize,
    pub observations: Vec<f32>,
    pub actions: Vec<f32>,
    pub rewards: Vec<f32>,
    pub terminals: Vec<bool>,
    pub timeouts: Vec<bool>,
    pub next_observations: Option<Vec<f32>>,
    pub meta: DatasetMeta,
}

/// Summary statistics of a dataset (what `loop-rl dataset info` prints).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DatasetInfo {
    pub rows: usize,
    pub obs_dim: usize,
    pub act_dim: usize,
    pub episodes: usize,
    pub terminals: usize,
    pub timeouts: usize,
    pub episode_len_min: usize,
    pub episode_len_mean: f64,
    pub episode_len_max: usize,
    pub return_mean: f64,
    pub return_std: f64,
    pub return_min: f64,
    pub return_max: f64,
    pub has_next_observations: bool,
}

impl Dataset {
    /// Rows (environment steps).
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    /// Checks shapes and values; `what` names the file in the error. A wrong length names the
    /// array and the length expected; a non-finite value names the array and the row.
    pub fn validate(&self, what: &str) -> Result<()> {
        let n = self.len();
        if n == 0 {
            return Err(Error::Input(format!("{what}: the dataset has no rows")));
        }
        if self.obs_dim == 0 || self.act_dim == 0 {
            return Err(Error::Input(format!(
                "{what}: observations and actions need at least one column (found {} and {})",
                self.obs_dim, self.act_dim
            )));
        }
        let check_len = |name: &str, len: usize, width: usize| -> Result<()> {
            if len != n * width {
                return Err(Error::Input(format!(
                    "{what}: `{name}` has {} rows, expected {n} (the length of `rewards`)",
                    len as f64 / width as f64
                )));
            }
            Ok(())
        };
        check_len("observations", self.observations.len(), self.obs_dim)?;
        check_len("actions", self.actions.len(), self.act_dim)?;
        check_len("terminals", self.terminals.len(), 1)?;
        check_len("timeouts", self.timeouts.len(), 1)?;
        if let Some(next) = &self.next_observations {
            check_len("next_observations", next.len(), self.obs_dim)?;
        }
        let mut arrays = vec![
            ("observations", &self.observations, self.obs_dim),
            ("actions", &self.actions, self.act_dim),
            ("rewards", &self.rewards, 1),
        ];
        if let Some(next) = &self.next_observations {
            arrays.push(("next_observations", next, self.obs_dim));
        }
        for (name, values, width) in arrays {
            if let Some(i) = values.iter().position(|v| !v.is_finite()) {
                return Err(Error::Input(format!(
                    "{what}: `{name}` holds a non-finite value ({}) in row {}",
                    values[i],
                    i / width
                )));
            }
        }
        Ok(())
    }

    /// Row ranges of the episodes: each ends at a terminal or timeout row; rows after the last
    /// such row form a final, unfinished episode.
    pub fn episodes(&self) -> Vec<Range<usize>> {
        let mut out = Vec::new();
        let mut start = 0;
        for i in 0..self.len() {
            if self.terminals[i] || self.timeouts[i] {
                out.push(start..i + 1);
                start = i + 1;
            }
        }
        if start < self.len() {
            out.push(start..self.len());
        }
        out
    }

    /// The undiscounted return of every episode (see [`Dataset::episodes`]).
    pub fn episode_returns(&self) -> Vec<f64> {
        self.episodes()
            .into_iter()
            .map(|r| self.rewards[r].iter().map(|&x| f64::from(x)).sum())
            .collect()
    }

    pub fn info(&self) -> DatasetInfo {
        let episodes = self.episodes();
        let lens: Vec<usize> = episodes.iter().map(|r| r.len()).collect();
        let returns = self.episode_returns();
        let k = returns.len().max(1) as f64;
        let mean = returns.iter().sum::<f64>() / k;
        let var = returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / k;
        DatasetInfo {
            rows: self.len(),
            obs_dim: self.obs_dim,
            act_dim: self.act_dim,
            episodes: episodes.len(),
            terminals: self.terminals.iter().filter(|&&t| t).count(),
            timeouts: self.timeouts.iter().filter(|&&t| t).count(),
            episode_len_min: lens.iter().copied().min().unwrap_or(0),
            episode_len_mean: lens.iter().sum::<usize>() as f64 / k,
            episode_len_max: lens.iter().copied().max().unwrap_or(0),
            return_mean: mean,
            return_std: var.sqrt(),
            return_min: returns.iter().copied().fold(f64::INFINITY, f64::min),
            return_max: returns.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            has_next_observations: self.next_observations.is_some(),
        }
    }

    /// Q-learning transitions the way D4RL's `qlearning_dataset` (with `terminate_on_end =
    /// False`) selects them: row `i` for `i < N - 1`, except timeout rows (their successor is
    /// unknown without `next_observations`, and a time limit is no terminal), with `terminated`
    /// from `terminals`. `next` picks where the next observation comes from.
    pub fn qlearning(&self, next: NextObs) -> TransitionData {
        let (od, ad) = (self.obs_dim, self.act_dim);
        let mut out = TransitionData {
            obs_dim: od,
            act_dim: ad,
            obs: Vec::new(),
            actions: Vec::new(),
            rewards: Vec::new(),
            next_obs: Vec::new(),
            terminated: Vec::new(),
        };
        let file_next = match next {
            NextObs::Auto => self.next_observations.as_deref(),
            NextObs::Shifted => None,
        };
        for i in 0..self.len().saturating_sub(1) {
            if self.timeouts[i] {
                continue;
            }
            out.obs
                .extend_from_slice(&self.observations[i * od..(i + 1) * od]);
            out.actions
                .extend_from_slice(&self.actions[i * ad..(i + 1) * ad]);
            out.rewards.push(self.rewards[i]);
            let next_row = match file_next {
                Some(next) => &next[i * od..(i + 1) * od],
                None => &self.observations[(i + 1) * od..(i + 2) * od],
            };
            out.next_obs.extend_from_slice(next_row);
            out.terminated.push(self.terminals[i]);
        }
        out
    }

    /// Rows `range` as a dataset of their own (metadata kept).
    pub fn slice(&self, range: Range<usize>) -> Dataset {
        let (od, ad) = (self.obs_dim, self.act_dim);
        Dataset {
            obs_dim: od,
            act_dim: ad,
            observations: self.observations[range.start * od..range.end * od].to_vec(),
            actions: self.actions[range.start * ad..range.end * ad].to_vec(),
            rewards: self.rewards[range.clone()].to_vec(),
            terminals: self.terminals[range.clone()].to_vec(),
            timeouts: self.timeouts[range.clone()].to_vec(),
            next_observations: self
                .next_observations
                .as_ref()
                .map(|n| n[range.start * od..range.end * od].to_vec()),
            meta: self.meta.clone(),
        }
    }

    /// Appends `other`'s rows (same dimensions; `next_observations` kept only if both have them).
    pub fn append(&mut self, other: &Dataset) -> Result<()> {
        if (self.obs_dim, self.act_dim) != (other.obs_dim, other.act_dim) {
            return Err(Error::Input(format!(
                "cannot join datasets of different shapes: obs/act dims {}/{} and {}/{}",
                self.obs_dim, self.act_dim, other.obs_dim, other.act_dim
            )));
        }
        self.observations.extend_from_slice(&other.observations);
        self.actions.extend_from_slice(&other.actions);
        self.rewards.extend_from_slice(&other.rewards);
        self.terminals.extend_from_slice(&other.terminals);
        self.timeouts.extend_from_slice(&other.timeouts);
        self.next_observations = match (self.next_observations.take(), &other.next_observations) {
            (Some(mut a), Some(b)) => {
                a.extend_from_slice(b);
                Some(a)
            }
            _ => None,
        };
        Ok(())
    }

    /// Reads a dataset: a D4RL-layout HDF5 file (`.hdf5`, `.h5`), a Minari dataset (its
    /// directory, or its `data/main_data.hdf5`), or an `.npz` in the D4RL layout. The result is
    /// validated.
    pub fn read(path: &Path) -> Result<Dataset> {
        let data = if let Some(reason) = crate::io::missing_reason(path) {
            return Err(Error::Input(format!("dataset {} {reason}", path.display())));
        } else if path.is_dir() || is_hdf5(path) {
            read_hdf5(path)?
        } else if path.extension().is_some_and(|e| e == "npz") {
            npz::read(path)?
        } else {
            return Err(Error::Input(format!(
                "{}: not a dataset this tool reads (D4RL .hdf5/.h5, a Minari dataset directory, or .npz)",
                path.display()
            )));
        };
        data.validate(&path.display().to_string())?;
        Ok(data)
    }

    /// Writes the dataset in the D4RL layout: HDF5 for `.hdf5`/`.h5`, else `.npz`; the metadata
    /// goes along (HDF5 attributes; a JSON array in the `.npz`).
    pub fn write(&self, path: &Path) -> Result<()> {
        self.validate("dataset to write")?;
        let write: fn(&Dataset, &Path) -> Result<()> =
            match path.extension().and_then(|e| e.to_str()) {
                Some("hdf5" | "h5") => write_hdf5,
                Some("npz") => npz::write,
                _ => {
                    return Err(Error::Input(format!(
                        "{}: name the output `.hdf5` (D4RL layout) or `.npz`",
                        path.display()
                    )));
                }
            };
        // Written beside the destination, flushed and renamed into place: an interruption or a
        // full disk leaves either the old file or the new one, never half a file.
        crate::io::write_file_atomic(path, |tmp| write(self, tmp))
    }

    /// The reference scores to normalise returns with: the file's own (measured on the same task
    /// version), else D4RL's constants for the task family (halfcheetah, hopper, walker2d, ant).
    pub fn reference_scores(&self) -> Option<ReferenceScores> {
        if let (Some(min), Some(max)) = (self.meta.ref_min_score, self.meta.ref_max_score) {
            return Some(ReferenceScores {
                min,
                max,
                source: "measured on this task version when the dataset was made".into(),
            });
        }
        self.meta.env_id.as_deref().and_then(score::d4rl_reference)
    }
}

/// Flags from numbers: each must be 0 or 1 (false or true); anything else (NaN, 0.5, 7) is an
/// error naming the array (`what`: file and array) and the row.
pub(crate) fn flags_from_values(
    values: impl IntoIterator<Item = f64>,
    what: &str,
) -> Result<Vec<bool>> {
    values
        .into_iter()
        .enumerate()
        .map(|(row, v)| {
            if v == 0.0 {
                Ok(false)
            } else if v == 1.0 {
                Ok(true)
            } else {
                Err(Error::Input(format!(
                    "{what} holds {v} in row {row}; a flag must be 0 or 1 (or a bool)"
                )))
            }
        })
        .collect()
}

/// D4RL's episode length for its MuJoCo tasks: a file without `timeouts` marks one every this many
/// steps after a reset, as `qlearning_dataset` does for files that predate the array.
pub const D4RL_MAX_EPISODE_STEPS: usize = 1000;

/// Timeouts for a file that has none, by D4RL's rule: a step counter that a timeout resets to 0
/// and a terminal to 1 (qlearning_dataset resets it on the terminal row and then counts that row),
/// with a timeout where it reaches [`D4RL_MAX_EPISODE_STEPS`] − 1. A warning names the file.
pub(crate) fn timeouts_from_episode_length(terminals: &[bool], path: &Path) -> Vec<bool> {
    tracing::warn!(
        "{}: no `timeouts` array; assuming episodes are cut every {D4RL_MAX_EPISODE_STEPS} steps (D4RL's rule for such files)",
        path.display()
    );
    let mut step = 0;
    terminals
        .iter()
        .map(|&terminal| {
            let timeout = step == D4RL_MAX_EPISODE_STEPS - 1;
            step = if timeout {
                0
            } else if terminal {
                1
            } else {
                step + 1
            };
            timeout
        })
        .collect()
}

fn is_hdf5(path: &Path) -> bool {
    path.extension().is_some_and(|e| e == "hdf5" || e == "h5")
}

#[cfg(feature = "hdf5")]
fn read_hdf5(path: &Path) -> Result<Dataset> {
    hdf5::read(path)
}

#[cfg(feature = "hdf5")]
fn write_hdf5(data: &Dataset, path: &Path) -> Result<()> {
    hdf5::write_d4rl(data, path)
}

#[cfg(not(feature = "hdf5"))]
fn read_hdf5(path: &Path) -> Result<Dataset> {
    Err(no_hdf5(path))
}

#[cfg(not(feature = "hdf5"))]
fn write_hdf5(_: &Dataset, path: &Path) -> Result<()> {
    Err(no_hdf5(path))
}

#[cfg(not(feature = "hdf5"))]
fn no_hdf5(path: &Path) -> Error {
    Error::Input(format!(
        "{}: this build of loop-rl has no HDF5 support; rebuild with the default `hdf5` feature (needs libhdf5-dev: scripts/setup.sh installs it), or use .npz",
        path.display()
    ))
}

/// Reads transitions for the dynamics model or an offline learner: our `.npz` transitions layout
/// (`obs`, `actions`, `rewards`, `next_obs`, `terminated`) or any [`Dataset`] file, turned into
/// Q-learning transitions with `next`.
pub fn read_transitions(path: &Path, next: NextObs) -> Result<TransitionData> {
    if path.extension().is_some_and(|e| e == "npz") && npz::is_transitions_layout(path)? {
        return TransitionData::read(path);
    }
    Ok(Dataset::read(path)?.qlearning(next))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two episodes: a terminal at row 2, a timeout at row 5, then two unfinished rows.
    fn toy() -> Dataset {
        let n = 8;
        let observations: Vec<f32> = (0..n).map(|i| i as f32).collect();
        Dataset {
            obs_dim: 1,
            act_dim: 1,
            next_observations: Some(observations.iter().map(|o| o + 0.5).collect()),
            observations,
            actions: (0..n).map(|i| -(i as f32)).collect(),
            rewards: (0..n).map(|i| 10.0 + i as f32).collect(),
            terminals: (0..n).map(|i| i == 2).collect(),
            timeouts: (0..n).map(|i| i == 5).collect(),
            meta: DatasetMeta::default(),
        }
    }

    #[test]
    fn episodes_end_at_terminals_and_timeouts() {
        let d = toy();
        assert_eq!(d.episodes(), vec![0..3, 3..6, 6..8]);
        assert_eq!(d.episode_returns(), vec![33.0, 42.0, 33.0]);
        let info = d.info();
        assert_eq!((info.episodes, info.terminals, info.timeouts), (3, 1, 1));
        assert_eq!((info.episode_len_min, info.episode_len_max), (2, 3));
    }

    #[test]
    fn qlearning_skips_timeouts_and_the_last_row_like_d4rl() {
        let d = toy();
        let shifted = d.qlearning(NextObs::Shifted);
        // Rows 0..7 without the timeout row 5.
        assert_eq!(shifted.obs, vec![0.0, 1.0, 2.0, 3.0, 4.0, 6.0]);
        assert_eq!(shifted.next_obs, vec![1.0, 2.0, 3.0, 4.0, 5.0, 7.0]);
        assert_eq!(
            shifted.terminated,
            vec![false, false, true, false, false, false]
        );
        assert_eq!(shifted.rewards, vec![10.0, 11.0, 12.0, 13.0, 14.0, 16.0]);
        // With the file's next observations the terminal row keeps its true successor.
        let auto = d.qlearning(NextObs::Auto);
        assert_eq!(auto.obs, shifted.obs);
        assert_eq!(auto.next_obs, vec![0.5, 1.5, 2.5, 3.5, 4.5, 6.5]);
    }

    #[test]
    fn validation_names_the_array_and_the_row() {
        let mut d = toy();
        d.rewards[4] = f32::NAN;
        let e = d.validate("f.hdf5").unwrap_err().to_string();
        assert!(e.contains("`rewards`") && e.contains("row 4"), "{e}");
        let mut d = toy();
        d.actions.pop();
        let e = d.validate("f.hdf5").unwrap_err().to_string();
        assert!(e.contains("`actions` has 7 rows, expected 8"), "{e}");
        let mut d = toy();
        d.next_observations.as_mut().unwrap()[7] = f32::INFINITY;
        let e = d.validate("f.hdf5").unwrap_err().to_string();
        assert!(
            e.contains("`next_observations`") && e.contains("row 7"),
            "{e}"
        );
    }
}
