//! Datasets as `.npz`: the D4RL arrays (`observations`, `actions`, `rewards`, `terminals`,
//! `timeouts`, optional `next_observations`) plus `loop_rl_metadata`, the metadata as UTF-8 JSON
//! bytes (`uint8`; in numpy: `json.loads(bytes(f["loop_rl_metadata"]))`).

use std::path::Path;

use ndarray::{Array1, Array2, Ix1, Ix2};

use super::{Dataset, DatasetMeta};
use crate::error::{Error, Result};
use crate::io::{Npz, NpzFile, RawByte, read_npz};

const METADATA: &str = "loop_rl_metadata";

/// Whether an `.npz` holds our transitions layout (`obs`, `next_obs`, …) rather than a dataset.
pub fn is_transitions_layout(path: &Path) -> Result<bool> {
    let file = read_npz(path)?;
    Ok(file.has("obs") && !file.has("observations"))
}

/// A float array of any float dtype (float32 or float64, converted), chosen by its header.
fn floats<D: ndarray::Dimension>(file: &mut NpzFile, name: &str) -> Result<ndarray::Array<f32, D>> {
    let header = file.header(name)?;
    match header.descr.as_str() {
        "<f8" | ">f8" => Ok(file.get::<f64, D>(name)?.mapv(|v| v as f32)),
        _ => file.get::<f32, D>(name),
    }
}

fn matrix(file: &mut NpzFile, name: &str) -> Result<Array2<f32>> {
    floats::<Ix2>(file, name)
}

fn vector(file: &mut NpzFile, name: &str) -> Result<Array1<f32>> {
    floats::<Ix1>(file, name)
}

/// A flag array of bools or of numbers that are 0 or 1: any other value (NaN, 0.5, 7, or a bool
/// byte other than 0 and 1) is an error naming the array and the row.
pub(crate) fn flags(file: &mut NpzFile, name: &str) -> Result<Vec<bool>> {
    let header = file.header(name)?;
    let what = format!("{}: array `{name}`", file.path().display());
    let values: Vec<f64> = match header.descr.trim_start_matches(['<', '>', '|', '=']) {
        // Bool bytes are read as uint8, so that a byte other than 0 and 1 names its row.
        "b1" | "u1" => file
            .get::<RawByte, Ix1>(name)?
            .iter()
            .map(|v| f64::from(v.0))
            .collect(),
        "i1" => file
            .get::<i8, Ix1>(name)?
            .iter()
            .map(|&v| f64::from(v))
            .collect(),
        "i4" => file
            .get::<i32, Ix1>(name)?
            .iter()
            .map(|&v| f64::from(v))
            .collect(),
        "i8" => file
            .get::<i64, Ix1>(name)?
            .iter()
            .map(|&v| v as f64)
            .collect(),
        "f8" => file.get::<f64, Ix1>(name)?.to_vec(),
        _ => file
            .get::<f32, Ix1>(name)?
            .iter()
            .map(|&v| f64::from(v))
            .collect(),
    };
    super::flags_from_values(values, &what)
}

fn flat(a: Array2<f32>) -> Vec<f32> {
    a.as_standard_layout().iter().copied().collect()
}

/// Reads a D4RL-layout `.npz` (not yet validated; [`Dataset::read`] validates).
pub fn read(path: &Path) -> Result<Dataset> {
    let mut file = read_npz(path)?;
    if file.has("obs") && !file.has("observations") {
        return Err(Error::Input(format!(
            "{}: this is a transitions file (obs, actions, rewards, next_obs, terminated), not a step-wise dataset; `loop-rl model fit` reads it, dataset commands need observations/actions/rewards/terminals/timeouts",
            path.display()
        )));
    }
    let observations = matrix(&mut file, "observations")?;
    let actions = matrix(&mut file, "actions")?;
    let rewards = vector(&mut file, "rewards")?.to_vec();
    let terminals = flags(&mut file, "terminals")?;
    let next_observations = if file.has("next_observations") {
        Some(flat(matrix(&mut file, "next_observations")?))
    } else {
        None
    };
    let meta = if file.has(METADATA) {
        let bytes = file.get::<u8, Ix1>(METADATA)?.to_vec();
        serde_json::from_slice(&bytes).map_err(|e| {
            Error::Input(format!(
                "{}: `{METADATA}` is not valid JSON ({e})",
                path.display()
            ))
        })?
    } else {
        DatasetMeta::default()
    };
    let timeouts = if file.has("timeouts") {
        flags(&mut file, "timeouts")?
    } else {
        super::timeouts_from_episode_length(&terminals, path)
    };
    Ok(Dataset {
        obs_dim: observations.ncols(),
        act_dim: actions.ncols(),
        observations: flat(observations),
        actions: flat(actions),
        rewards,
        terminals,
        timeouts,
        next_observations,
        meta,
    })
}

/// Writes float32 arrays, bool flags and the metadata.
pub fn write(data: &Dataset, path: &Path) -> Result<()> {
    let n = data.len();
    let arr2 = |v: &[f32], d: usize| {
        Array2::from_shape_vec((n, d), v.to_vec()).map_err(|e| Error::Input(e.to_string()))
    };
    let mut npz = Npz::create(path)?;
    npz.add("observations", &arr2(&data.observations, data.obs_dim)?)?;
    npz.add("actions", &arr2(&data.actions, data.act_dim)?)?;
    npz.add("rewards", &Array1::from(data.rewards.clone()))?;
    npz.add("terminals", &Array1::from(data.terminals.clone()))?;
    npz.add("timeouts", &Array1::from(data.timeouts.clone()))?;
    if let Some(next) = &data.next_observations {
        npz.add("next_observations", &arr2(next, data.obs_dim)?)?;
    }
    let meta = serde_json::to_vec(&data.meta).expect("metadata serialises");
    npz.add(METADATA, &Array1::from(meta))?;
    npz.finish()
}
