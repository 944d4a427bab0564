//! HDF5 datasets through `hdf5-metno` (Debian's libhdf5): D4RL's layout (arrays at the root) and
//! Minari's (one group per episode, `episode_<k>/{observations [T+1], actions, rewards,
//! terminations, truncations}`, with `metadata.json` beside `main_data.hdf5`).

use std::path::{Path, PathBuf};

use hdf5::types::{TypeDescriptor, VarLenUnicode};
use hdf5::{File, Group};

// hdf5-metno brings its own ndarray version: arrays cross as slices with explicit shapes.

use super::{Dataset, DatasetMeta};
use crate::error::{Error, Result};

/// Our metadata, as a JSON string attribute of the root group.
const METADATA_ATTR: &str = "loop_rl_metadata";

fn h5err(path: &Path, what: &str) -> impl Fn(hdf5::Error) -> Error {
    let path = path.display().to_string();
    let what = what.to_string();
    move |e| Error::Input(format!("{path}: {what}: {e}"))
}

/// Reads a D4RL-layout file, a Minari `main_data.hdf5`, or a Minari dataset directory.
pub fn read(path: &Path) -> Result<Dataset> {
    let file_path = if path.is_dir() {
        let inner = path.join("data").join("main_data.hdf5");
        if !inner.exists() {
            return Err(Error::Input(format!(
                "{}: a directory, but not a Minari dataset (no data/main_data.hdf5)",
                path.display()
            )));
        }
        inner
    } else {
        path.to_path_buf()
    };
    if !file_path.exists() {
        return Err(Error::Input(format!(
            "dataset {} does not exist",
            file_path.display()
        )));
    }
    let file = File::open(&file_path).map_err(|e| {
        Error::Input(format!(
            "{}: not a readable HDF5 file ({e})",
            file_path.display()
        ))
    })?;
    let names = file
        .member_names()
        .map_err(h5err(&file_path, "listing the root group"))?;
    if names.iter().any(|n| n == "observations") {
        read_d4rl(&file, &file_path)
    } else if names.iter().any(|n| n.starts_with("episode_")) {
        read_minari(&file, &file_path)
    } else {
        Err(Error::Input(format!(
            "{}: neither D4RL's layout (no `observations` at the root) nor Minari's (no `episode_<k>` groups); it holds: {}",
            file_path.display(),
            names.join(", ")
        )))
    }
}

/// A float array (any float or integer type, converted to f32) and its shape.
fn floats(group: &Group, name: &str, path: &Path) -> Result<(Vec<f32>, Vec<usize>)> {
    let ds = group
        .dataset(name)
        .map_err(|_| missing(group, name, path))?;
    let data = ds.read_raw::<f32>().map_err(h5err(
        path,
        &format!("`{}{name}` is not a numeric array", prefix(group)),
    ))?;
    Ok((data, ds.shape()))
}

/// A flag array: bool (h5py's enum), or numbers (non-zero = set).
fn flags(group: &Group, name: &str, path: &Path) -> Result<Vec<bool>> {
    let ds = group
        .dataset(name)
        .map_err(|_| missing(group, name, path))?;
    let what = format!("`{}{name}` is not a bool or numeric array", prefix(group));
    let desc = ds
        .dtype()
        .and_then(|t| t.to_descriptor())
        .map_err(h5err(path, &what))?;
    match desc {
        TypeDescriptor::Boolean | TypeDescriptor::Enum(_) => {
            ds.read_raw::<bool>().map_err(h5err(path, &what))
        }
        _ => Ok(ds
            .read_raw::<f64>()
            .map_err(h5err(path, &what))?
            .into_iter()
            .map(|v| v != 0.0)
            .collect()),
    }
}

fn prefix(group: &Group) -> String {
    let name = group.name();
    if name == "/" {
        String::new()
    } else {
        format!("{}/", name.trim_start_matches('/'))
    }
}

fn missing(group: &Group, name: &str, path: &Path) -> Error {
    let known = group.member_names().unwrap_or_default().join(", ");
    Error::Input(format!(
        "{}: no array `{}{name}` (it holds: {known})",
        path.display(),
        prefix(group)
    ))
}

/// Rows and columns of a `[N, d]` array (`[N]` counts as one column).
fn rows_cols(shape: &[usize], name: &str, path: &Path) -> Result<(usize, usize)> {
    match shape {
        [n] => Ok((*n, 1)),
        [n, d] => Ok((*n, *d)),
        other => Err(Error::Input(format!(
            "{}: `{name}` has shape {other:?}; expected [N, dim]",
            path.display()
        ))),
    }
}

fn read_d4rl(file: &File, path: &Path) -> Result<Dataset> {
    let (observations, obs_shape) = floats(file, "observations", path)?;
    let (actions, act_shape) = floats(file, "actions", path)?;
    let (rewards, reward_shape) = floats(file, "rewards", path)?;
    let (n, obs_dim) = rows_cols(&obs_shape, "observations", path)?;
    let (_, act_dim) = rows_cols(&act_shape, "actions", path)?;
    if !matches!(reward_shape.as_slice(), [_] | [_, 1]) {
        return Err(Error::Input(format!(
            "{}: `rewards` has shape {reward_shape:?}; expected [N]",
            path.display()
        )));
    }
    let terminals = flags(file, "terminals", path)?;
    let names = file.member_names().unwrap_or_default();
    let timeouts = if names.iter().any(|x| x == "timeouts") {
        flags(file, "timeouts", path)?
    } else {
        super::timeouts_from_episode_length(&terminals, path)
    };
    let next_observations = if names.iter().any(|x| x == "next_observations") {
        let (next, shape) = floats(file, "next_observations", path)?;
        if shape != obs_shape {
            return Err(Error::Input(format!(
                "{}: `next_observations` has shape {shape:?}, `observations` {obs_shape:?}; they must match",
                path.display()
            )));
        }
        Some(next)
    } else {
        None
    };
    let meta = read_meta(file, path)?;
    let _ = n;
    Ok(Dataset {
        obs_dim,
        act_dim,
        observations,
        actions,
        rewards,
        terminals,
        timeouts,
        next_observations,
        meta,
    })
}

fn read_meta(file: &File, path: &Path) -> Result<DatasetMeta> {
    let Ok(attr) = file.attr(METADATA_ATTR) else {
        return Ok(DatasetMeta::default());
    };
    let text = attr
        .read_scalar::<VarLenUnicode>()
        .map_err(h5err(path, &format!("attribute `{METADATA_ATTR}`")))?;
    serde_json::from_str(text.as_str()).map_err(|e| {
        Error::Input(format!(
            "{}: attribute `{METADATA_ATTR}` is not valid JSON ({e})",
            path.display()
        ))
    })
}

/// Minari episodes as D4RL rows: step `t` of an episode is `observations[t] → observations[t+1]`;
/// `terminations` become `terminals`, `truncations` `timeouts` (an episode that ends with neither
/// gets a timeout on its last step, so episodes stay apart).
fn read_minari(file: &File, path: &Path) -> Result<Dataset> {
    let mut episodes: Vec<(u64, String)> = file
        .member_names()
        .map_err(h5err(path, "listing the episodes"))?
        .into_iter()
        .filter_map(|n| {
            n.strip_prefix("episode_")
                .and_then(|k| k.parse().ok())
                .map(|k| (k, n.clone()))
        })
        .collect();
    episodes.sort();
    let mut data: Option<Dataset> = None;
    for (_, name) in &episodes {
        let group = file.group(name).map_err(h5err(path, name))?;
        if group.group("observations").is_ok() {
            return Err(Error::Input(format!(
                "{}: `{name}/observations` is a dictionary observation; only Box (array) observations are supported",
                path.display()
            )));
        }
        let (obs, obs_shape) = floats(&group, "observations", path)?;
        let (actions, act_shape) = floats(&group, "actions", path)?;
        let (rewards, _) = floats(&group, "rewards", path)?;
        let terminations = flags(&group, "terminations", path)?;
        let mut truncations = flags(&group, "truncations", path)?;
        let (t1, obs_dim) = rows_cols(&obs_shape, &format!("{name}/observations"), path)?;
        let (t, act_dim) = rows_cols(&act_shape, &format!("{name}/actions"), path)?;
        if t1 != t + 1 || rewards.len() != t || terminations.len() != t || truncations.len() != t {
            return Err(Error::Input(format!(
                "{}: `{name}` has {t1} observations, {t} actions, {} rewards, {} terminations and {} truncations; Minari's layout has T + 1 observations and T of the rest",
                path.display(),
                rewards.len(),
                terminations.len(),
                truncations.len()
            )));
        }
        if t == 0 {
            continue;
        }
        if !terminations[t - 1] && !truncations[t - 1] {
            truncations[t - 1] = true;
        }
        let episode = Dataset {
            obs_dim,
            act_dim,
            observations: obs[..t * obs_dim].to_vec(),
            actions,
            rewards,
            terminals: terminations,
            timeouts: truncations,
            next_observations: Some(obs[obs_dim..].to_vec()),
            meta: DatasetMeta::default(),
        };
        match &mut data {
            None => data = Some(episode),
            Some(d) => d
                .append(&episode)
                .map_err(|e| Error::Input(format!("{}: `{name}`: {e}", path.display())))?,
        }
    }
    let mut data = data
        .ok_or_else(|| Error::Input(format!("{}: the Minari file has no steps", path.display())))?;
    data.meta = minari_meta(file, path);
    Ok(data)
}

/// The task id and dataset id of a Minari dataset: from `metadata.json` next to the file
/// (Minari ≥ 0.5), else from the root's attributes (older versions).
fn minari_meta(file: &File, path: &Path) -> DatasetMeta {
    let json: Option<serde_json::Value> = path
        .parent()
        .map(|dir| dir.join("metadata.json"))
        .and_then(|p: PathBuf| std::fs::read_to_string(p).ok())
        .and_then(|text| serde_json::from_str(&text).ok());
    let field = |key: &str| -> Option<String> {
        if let Some(v) = json.as_ref().and_then(|j| j.get(key)) {
            return v.as_str().map(str::to_string);
        }
        file.attr(key)
            .ok()
            .and_then(|a| a.read_scalar::<VarLenUnicode>().ok())
            .map(|s| s.as_str().to_string())
    };
    let env_id = field("env_spec").and_then(|spec| {
        serde_json::from_str::<serde_json::Value>(&spec)
            .ok()
            .and_then(|v| v.get("id").and_then(|i| i.as_str()).map(str::to_string))
    });
    DatasetMeta {
        env_id,
        source: field("dataset_id").map(|id| format!("Minari dataset {id}")),
        ..DatasetMeta::default()
    }
}

/// Writes the D4RL layout: float32 arrays, bool flags, and the metadata as attributes (the whole
/// of it as JSON in `loop_rl_metadata`, plus `env_id`, `kind`, `ref_min_score`, `ref_max_score`).
pub fn write_d4rl(data: &Dataset, path: &Path) -> Result<()> {
    let err = h5err(path, "writing");
    {
        let file = File::create(path).map_err(&err)?;
        let n = data.len();
        let put2 = |name: &str, values: &[f32], dim: usize| -> Result<()> {
            file.new_dataset::<f32>()
                .shape((n, dim))
                .create(name)
                .and_then(|ds| ds.write_raw(values))
                .map_err(&err)
        };
        put2("observations", &data.observations, data.obs_dim)?;
        put2("actions", &data.actions, data.act_dim)?;
        if let Some(next) = &data.next_observations {
            put2("next_observations", next, data.obs_dim)?;
        }
        file.new_dataset_builder()
            .with_data(data.rewards.as_slice())
            .create("rewards")
            .map_err(&err)?;
        for (name, values) in [("terminals", &data.terminals), ("timeouts", &data.timeouts)] {
            file.new_dataset_builder()
                .with_data(values.as_slice())
                .create(name)
                .map_err(&err)?;
        }
        let put_str = |name: &str, value: &str| -> Result<()> {
            let value: VarLenUnicode = value
                .parse()
                .map_err(|e| Error::Input(format!("attribute {name}: {e}")))?;
            file.new_attr::<VarLenUnicode>()
                .create(name)
                .and_then(|a| a.write_scalar(&value))
                .map_err(&err)
        };
        let json = serde_json::to_string(&data.meta).expect("metadata serialises");
        put_str(METADATA_ATTR, &json)?;
        if let Some(id) = &data.meta.env_id {
            put_str("env_id", id)?;
        }
        if let Some(kind) = &data.meta.kind {
            put_str("kind", kind)?;
        }
        for (name, value) in [
            ("ref_min_score", data.meta.ref_min_score),
            ("ref_max_score", data.meta.ref_max_score),
        ] {
            if let Some(v) = value {
                file.new_attr::<f64>()
                    .create(name)
                    .and_then(|a| a.write_scalar(&v))
                    .map_err(&err)?;
            }
        }
    }
    Ok(())
}
