//! Datasets as D4RL's dicts of numpy arrays: read from our HDF5 / npz / Minari readers, turned
//! into Q-learning transitions by the CLI's rule, and written from a user's dict.

use std::path::PathBuf;

use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::{PyKeyError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use loop_rl::data::{Dataset, DatasetMeta, NextObs};

use crate::errors::IntoPy;

fn matrix<'py>(py: Python<'py>, values: Vec<f32>, cols: usize) -> PyResult<Bound<'py, PyAny>> {
    let rows = values.len() / cols.max(1);
    Ok(PyArray1::from_vec(py, values)
        .reshape([rows, cols])?
        .into_any())
}

/// D4RL's dict of a dataset.
fn to_dict<'py>(py: Python<'py>, data: Dataset) -> PyResult<Bound<'py, PyDict>> {
    let out = PyDict::new(py);
    out.set_item("observations", matrix(py, data.observations, data.obs_dim)?)?;
    out.set_item("actions", matrix(py, data.actions, data.act_dim)?)?;
    out.set_item("rewards", PyArray1::from_vec(py, data.rewards))?;
    out.set_item("terminals", PyArray1::from_vec(py, data.terminals))?;
    out.set_item("timeouts", PyArray1::from_vec(py, data.timeouts))?;
    if let Some(next) = data.next_observations {
        out.set_item("next_observations", matrix(py, next, data.obs_dim)?)?;
    }
    Ok(out)
}

/// Reads a dataset (D4RL `.hdf5`/`.h5`, a Minari dataset directory, or `.npz`) as D4RL's dict.
#[pyfunction]
pub fn read_dataset(py: Python<'_>, path: PathBuf) -> PyResult<Bound<'_, PyDict>> {
    let data = Dataset::read(&path).py_err()?;
    to_dict(py, data)
}

/// A dataset's metadata (task, kind, reference scores, provenance) as a dict.
#[pyfunction]
pub fn dataset_meta(py: Python<'_>, path: PathBuf) -> PyResult<Bound<'_, PyAny>> {
    let meta = Dataset::read(&path).py_err()?.meta;
    let text = serde_json::to_string(&meta).map_err(|e| PyValueError::new_err(e.to_string()))?;
    py.import("json")?.call_method1("loads", (text,))
}

fn next_obs_rule(next_obs: &str) -> PyResult<NextObs> {
    match next_obs {
        "auto" => Ok(NextObs::Auto),
        "shifted" => Ok(NextObs::Shifted),
        other => Err(PyValueError::new_err(format!(
            "next_obs={other:?}: use \"auto\" (the file's next_observations when it has them) or \"shifted\" (the next row's observation)"
        ))),
    }
}

/// A dataset from D4RL's dict (the arrays converted to float32 / bool by the Python side).
fn from_dict(data: &Bound<'_, PyDict>, meta: DatasetMeta) -> PyResult<Dataset> {
    let get = |key: &str| -> PyResult<Bound<'_, PyAny>> {
        data.get_item(key)?.ok_or_else(|| {
            PyKeyError::new_err(format!(
                "the dataset dict has no `{key}`: D4RL's layout has observations, actions, rewards, terminals, timeouts (and optionally next_observations)"
            ))
        })
    };
    let obs_item = get("observations")?;
    let observations: PyReadonlyArray2<f32> = obs_item.extract()?;
    let act_item = get("actions")?;
    let actions: PyReadonlyArray2<f32> = act_item.extract()?;
    let rewards: PyReadonlyArray1<f32> = get("rewards")?.extract()?;
    let terminals: PyReadonlyArray1<bool> = get("terminals")?.extract()?;
    let timeouts: PyReadonlyArray1<bool> = get("timeouts")?.extract()?;
    let next_observations = match data.get_item("next_observations")? {
        Some(next) => Some(
            next.extract::<PyReadonlyArray2<f32>>()?
                .as_slice()?
                .to_vec(),
        ),
        None => None,
    };
    let dataset = Dataset {
        obs_dim: observations.as_array().ncols(),
        act_dim: actions.as_array().ncols(),
        observations: observations.as_slice()?.to_vec(),
        actions: actions.as_slice()?.to_vec(),
        rewards: rewards.as_slice()?.to_vec(),
        terminals: terminals.as_slice()?.to_vec(),
        timeouts: timeouts.as_slice()?.to_vec(),
        next_observations,
        meta,
    };
    dataset.validate("the dataset dict").py_err()?;
    Ok(dataset)
}

/// Q-learning transitions by the CLI's rule (D4RL's `qlearning_dataset`): a path or a dict in,
/// `observations`, `actions`, `next_observations`, `rewards`, `terminals` out.
#[pyfunction]
#[pyo3(signature = (dataset, next_obs="auto"))]
pub fn qlearning_dataset<'py>(
    py: Python<'py>,
    dataset: &Bound<'py, PyAny>,
    next_obs: &str,
) -> PyResult<Bound<'py, PyDict>> {
    let rule = next_obs_rule(next_obs)?;
    let data = match dataset.cast::<PyDict>() {
        Ok(dict) => from_dict(dict, DatasetMeta::default())?,
        Err(_) => Dataset::read(&dataset.extract::<PathBuf>()?).py_err()?,
    };
    let t = data.qlearning(rule);
    let out = PyDict::new(py);
    out.set_item("observations", matrix(py, t.obs, t.obs_dim)?)?;
    out.set_item("actions", matrix(py, t.actions, t.act_dim)?)?;
    out.set_item("next_observations", matrix(py, t.next_obs, t.obs_dim)?)?;
    out.set_item("rewards", PyArray1::from_vec(py, t.rewards))?;
    out.set_item("terminals", PyArray1::from_vec(py, t.terminated))?;
    Ok(out)
}

/// Writes D4RL's dict to `path` (`.hdf5`/`.h5` or `.npz`), with `env_id` and `kind` recorded.
#[pyfunction]
#[pyo3(signature = (data, path, env_id=None, kind=None))]
pub fn write_dataset(
    data: &Bound<'_, PyDict>,
    path: PathBuf,
    env_id: Option<String>,
    kind: Option<String>,
) -> PyResult<()> {
    let meta = DatasetMeta {
        env_id,
        kind,
        source: Some("loop_rl.write_dataset (Python)".into()),
        ..DatasetMeta::default()
    };
    from_dict(data, meta)?.write(&path).py_err()
}
