//! Checkpoints: everything a run needs to continue exactly where it stopped.
//!
//! `checkpoints/step-<N>/` holds `loop.json` (the loop's own state: step, episode counter, the
//! actions of the unfinished episode, the statistics since the last evaluation) and the agent's
//! files. The environment is not serialised: each training episode starts from a seed derived from
//! the run's seed and the episode index, and the unfinished episode is replayed from its actions,
//! which reproduces the simulator state bit for bit. A checkpoint is written into a temporary
//! directory and renamed into place, then `checkpoints/latest` names it, so an interruption at any
//! moment leaves the previous checkpoint intact.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{Error, IoContext, Result};

/// The online loop's state at a step boundary.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct LoopState {
    /// Environment steps taken.
    pub step: usize,
    /// Index of the current training episode (its reset seed derives from it).
    pub episode: u64,
    /// Actions of the current episode so far, row-major [len, act_dim].
    pub episode_actions: Vec<f32>,
    pub episode_return: f64,
    /// Returns of training episodes finished since the last evaluation.
    pub finished_returns: Vec<f64>,
    pub steps_since_eval: usize,
    /// Rows in metrics.csv when the checkpoint was written.
    pub metrics_rows: usize,
    /// Wall-clock seconds of the run so far (so `wall_s` continues across a resume).
    pub wall_s: f64,
    /// Safety tasks: the current training episode's summed cost, the costs of the training
    /// episodes finished since the last evaluation, and the cost summed over the steps since then.
    #[serde(default)]
    pub episode_cost: f64,
    #[serde(default)]
    pub finished_costs: Vec<f64>,
    #[serde(default)]
    pub cost_since_eval: f64,
    /// The run this checkpoint belongs to (absent in checkpoints of older versions).
    #[serde(default)]
    pub run: Option<RunIdentity>,
}

/// Who a run is: a checkpoint records it, and a run refuses another run's checkpoint.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct RunIdentity {
    pub algo: String,
    pub env_id: String,
    pub seed: u64,
    /// FNV-1a of the run's `config.toml` (which holds a per-run id, so two runs never share it).
    pub config_hash: String,
}

pub const LATEST: &str = "latest";

/// Writes a checkpoint of `state` plus whatever `save_agent` writes into the directory it is given.
pub fn write(
    checkpoints: &Path,
    state: &LoopState,
    save_agent: impl FnOnce(&Path) -> Result<()>,
) -> Result<PathBuf> {
    let dest = write_snapshot(checkpoints, state.step, |tmp| {
        let json = serde_json::to_string(state).expect("loop state serialises");
        std::fs::write(tmp.join("loop.json"), json).at(tmp.join("loop.json"))?;
        save_agent(tmp)
    })?;
    let name = format!("step-{:09}", state.step);
    let latest_tmp = checkpoints.join(".latest.tmp");
    std::fs::write(&latest_tmp, &name).at(&latest_tmp)?;
    std::fs::rename(&latest_tmp, checkpoints.join(LATEST)).at(checkpoints.join(LATEST))?;
    // Older checkpoints are superseded: keep the disk use bounded (replay buffers are large).
    for entry in std::fs::read_dir(checkpoints).at(checkpoints)? {
        let path = entry.at(checkpoints)?.path();
        let file_name = path
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or_default();
        if path.is_dir() && file_name.starts_with("step-") && file_name != name {
            std::fs::remove_dir_all(&path).at(&path)?;
        }
    }
    Ok(dest)
}

/// Writes `dir/step-<N>/` through a temporary directory, flushed to disk and then put in place in
/// one step ([`crate::io::write_dir_atomic`]: an interruption leaves no half snapshot); older
/// snapshots stay. Returns the snapshot's path.
pub fn write_snapshot(
    dir: &Path,
    step: usize,
    save: impl FnOnce(&Path) -> Result<()>,
) -> Result<PathBuf> {
    let dest = dir.join(format!("step-{step:09}"));
    crate::io::write_dir_atomic(&dest, save)?;
    Ok(dest)
}

/// The complete snapshots under `dir` (`step-<N>/`), by step.
pub fn snapshots(dir: &Path) -> Result<Vec<(usize, PathBuf)>> {
    let mut out = Vec::new();
    if !dir.exists() {
        return Ok(out);
    }
    for entry in std::fs::read_dir(dir).at(dir)? {
        let path = entry.at(dir)?.path();
        let step = path
            .file_name()
            .and_then(|n| n.to_str())
            .and_then(|n| n.strip_prefix("step-"))
            .and_then(|n| n.parse().ok());
        if let (Some(step), true) = (step, path.is_dir()) {
            out.push((step, path));
        }
    }
    out.sort();
    Ok(out)
}

/// The latest complete checkpoint of a run directory, with its loop state.
pub fn latest(run: &Path) -> Result<(PathBuf, LoopState)> {
    let checkpoints = run.join("checkpoints");
    let pointer = checkpoints.join(LATEST);
    let name = std::fs::read_to_string(&pointer).map_err(|_| {
        Error::Input(format!(
            "{} has no checkpoint to resume from (expected {}); is it a loop-rl run directory?",
            run.display(),
            pointer.display()
        ))
    })?;
    let name = name.trim();
    // `latest` names a checkpoint of this run: `step-<N>`, a directory inside checkpoints/.
    let valid = name
        .strip_prefix("step-")
        .is_some_and(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()));
    let dir = checkpoints.join(name);
    if !valid || !std::fs::symlink_metadata(&dir).is_ok_and(|m| m.is_dir()) {
        return Err(Error::Input(format!(
            "{} names `{name}`, which is not a checkpoint directory of this run (expected step-<N> inside {}); the checkpoint pointer is damaged",
            pointer.display(),
            checkpoints.display()
        )));
    }
    let file = dir.join("loop.json");
    let text = std::fs::read_to_string(&file).at(&file)?;
    let state: LoopState = serde_json::from_str(&text)
        .map_err(|e| Error::Input(format!("{}: corrupt checkpoint ({e})", file.display())))?;
    Ok((dir, state))
}
