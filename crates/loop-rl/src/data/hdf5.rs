//! HDF5 datasets through `hdf5-metno` (Debian's libhdf5): D4RL's layout (arrays at the root) and
//! Minari's (one group per episode, `episode_<k>/{observations [T+1], actions, rewards,
//! terminations, truncations}`, with `metadata.json` beside `main_data.hdf5`).

use std::path::{Path, PathBuf};

use hdf5::types::{TypeDescriptor, VarLenUnicode};
use hdf5::{File, Group};

// hdf5-metno brings its own ndarray version: arrays cross as slices with explicit shapes.

use super::{Dataset, DatasetMeta};
use crate::error::{Error, Result};
use crate::io::{missing_reason, one_line};

/// Our metadata, as a JSON string attribute of the root group.
const METADATA_ATTR: &str = "loop_rl_metadata";

fn h5err(path: &Path, what: &str) -> impl Fn(hdf5::Error) -> Error {
    let path = path.display().to_string();
    let what = what.to_string();
    move |e| Error::Input(format!("{path}: {what}: {}", one_line(&e.to_string())))
}

/// Values that unwritten storage (an HDF5 fill value) may stand for without being in the file:
/// a few small arrays of a legitimate file can be left unwritten, a dataset's rows cannot.
pub const UNBACKED_SLACK_BYTES: u64 = 1 << 20;

/// Names of the registered HDF5 filters that a dataset may need and libhdf5 may lack.
fn filter_name(id: i32) -> String {
    let known = match id {
        1 => "deflate (gzip)",
        2 => "shuffle",
        3 => "fletcher32",
        4 => "szip",
        5 => "nbit",
        6 => "scaleoffset",
        305 => "lzo",
        307 => "bzip2",
        32000 => "lzf",
        32001 => "blosc",
        32004 => "lz4",
        32008 => "bitshuffle",
        32013 => "zfp",
        32015 => "zstd",
        32026 => "blosc2",
        _ => return format!("the filter with HDF5 id {id}"),
    };
    format!("the {known} filter (HDF5 id {id})")
}

/// Checks what reading `label` (a dataset of `path`, a file of `file_len` bytes) would take before
/// it is read, and returns its number of values: every filter it is stored with is available; the
/// storage it claims lies within the file; the values are backed by that storage (uncompressed:
/// at most the stored bytes, compressed: at most [`crate::io::MAX_DEFLATE_RATIO`] times them; plus
/// [`UNBACKED_SLACK_BYTES`] of unwritten fill values); and `out_size` bytes per value fit in the
/// memory available.
fn check_readable(
    ds: &hdf5::Dataset,
    label: &str,
    path: &Path,
    file_len: u64,
    out_size: u64,
) -> Result<usize> {
    let what = format!("{}: {label}", path.display());
    for filter in ds.filters() {
        if !filter.is_available() || !filter.decode_enabled() {
            return Err(Error::Input(format!(
                "{what} is compressed with {}, which this libhdf5 does not have: install the filter's HDF5 plugin and set HDF5_PLUGIN_PATH to its directory, or rewrite the file without it (h5py: compression=\"gzip\")",
                filter_name(filter.id())
            )));
        }
    }
    let shape = ds
        .space()
        .map_err(h5err(path, &format!("{label}: reading its shape")))?
        .shape();
    let elem = ds
        .dtype()
        .map_err(h5err(path, &format!("{label}: reading its type")))?
        .size() as u64;
    let claim = |bytes: Option<u64>| {
        bytes.ok_or_else(|| {
            Error::Input(format!(
                "{what} claims shape {shape:?}: more bytes than a 64-bit size can count (a corrupt file)"
            ))
        })
    };
    let values = claim(shape.iter().try_fold(1u64, |n, &d| n.checked_mul(d as u64)))?;
    let logical = claim(values.checked_mul(elem))?;
    let stored = ds.storage_size();
    if stored > file_len {
        return Err(Error::Input(format!(
            "{what} claims {stored} bytes of storage, but the file has only {file_len}: it is truncated or corrupt"
        )));
    }
    let compressed = !ds.filters().is_empty();
    let backed = if compressed {
        stored.saturating_mul(crate::io::MAX_DEFLATE_RATIO)
    } else {
        stored
    }
    .saturating_add(UNBACKED_SLACK_BYTES);
    if logical > backed {
        return Err(Error::Input(format!(
            "{what} claims shape {shape:?} ({logical} bytes), but the file stores only {stored} bytes of it{}: the rest would be unwritten fill values; a corrupt or unfinished file",
            if compressed { " (compressed)" } else { "" }
        )));
    }
    crate::io::check_memory(&what, claim(values.checked_mul(out_size))?)?;
    usize::try_from(values).map_err(|_| claim(None).unwrap_err())
}

/// Reads a D4RL-layout file, a Minari `main_data.hdf5`, or a Minari dataset directory.
pub fn read(path: &Path) -> Result<Dataset> {
    let named_hdf5 = path.extension().is_some_and(|e| e == "hdf5" || e == "h5");
    let file_path = if path.is_dir() && !named_hdf5 {
        let inner = path.join("data").join("main_data.hdf5");
        if let Some(reason) = missing_reason(&inner) {
            return Err(Error::Input(format!(
                "{}: a directory, but not a Minari dataset: its data/main_data.hdf5 {reason}",
                path.display()
            )));
        }
        inner
    } else {
        path.to_path_buf()
    };
    if let Some(reason) = missing_reason(&file_path) {
        return Err(Error::Input(format!(
            "dataset {} {reason}",
            file_path.display()
        )));
    }
    if file_path.is_dir() {
        return Err(Error::Input(format!(
            "{}: a directory where an HDF5 file is expected; give the Minari dataset's directory (the one holding data/ and metadata.json) or a D4RL .hdf5 file",
            file_path.display()
        )));
    }
    let file_len = std::fs::metadata(&file_path)
        .map_err(|e| Error::Input(format!("cannot open {}: {e}", file_path.display())))?
        .len();
    let file = File::open(&file_path).map_err(|e| {
        Error::Input(format!(
            "{}: not a readable HDF5 file ({})",
            file_path.display(),
            one_line(&e.to_string())
        ))
    })?;
    let names = file
        .member_names()
        .map_err(h5err(&file_path, "listing the root group"))?;
    if names.iter().any(|n| n == "observations") {
        read_d4rl(&file, &file_path, file_len)
    } else if names.iter().any(|n| n.starts_with("episode_")) {
        read_minari(&file, &file_path, file_len)
    } else {
        Err(Error::Input(format!(
            "{}: neither D4RL's layout (no `observations` at the root) nor Minari's (no `episode_<k>` groups); it holds: {}",
            file_path.display(),
            names.join(", ")
        )))
    }
}

/// A float array (any float or integer type, converted to f32) and its shape.
fn floats(group: &Group, name: &str, path: &Path, file_len: u64) -> Result<(Vec<f32>, Vec<usize>)> {
    let ds = group
        .dataset(name)
        .map_err(|_| missing(group, name, path))?;
    let label = format!("`{}{name}`", prefix(group));
    check_readable(&ds, &label, path, file_len, 4)?;
    let desc = ds
        .dtype()
        .and_then(|t| t.to_descriptor())
        .map_err(h5err(path, &format!("{label}: reading its type")))?;
    if !matches!(
        desc,
        TypeDescriptor::Integer(_) | TypeDescriptor::Unsigned(_) | TypeDescriptor::Float(_)
    ) {
        return Err(Error::Input(format!(
            "{}: {label} holds {desc}, not numbers (float or integer arrays are read)",
            path.display()
        )));
    }
    let data = ds
        .read_raw::<f32>()
        .map_err(h5err(path, &format!("{label}: cannot read it")))?;
    Ok((data, ds.shape()))
}

/// One byte of an HDF5 bool (h5py's enum of int8 `FALSE` = 0, `TRUE` = 1), read without
/// interpreting it: a byte other than 0 or 1 stays visible (reading it as a Rust `bool` would be
/// undefined behaviour).
#[derive(Clone, Copy)]
#[repr(transparent)]
struct FlagByte(u8);

// SAFETY: one byte, every value valid; HDF5 sees it as h5py's bool enum (base int8).
unsafe impl hdf5::H5Type for FlagByte {
    fn type_descriptor() -> TypeDescriptor {
        TypeDescriptor::Boolean
    }
}

/// A flag array: bool (h5py's enum), or numbers that are 0 or 1. Any other value (NaN, 0.5, 7)
/// is an error naming the array and the row.
fn flags(group: &Group, name: &str, path: &Path, file_len: u64) -> Result<Vec<bool>> {
    let ds = group
        .dataset(name)
        .map_err(|_| missing(group, name, path))?;
    let label = format!("`{}{name}`", prefix(group));
    check_readable(&ds, &label, path, file_len, 9)?;
    let desc = ds
        .dtype()
        .and_then(|t| t.to_descriptor())
        .map_err(h5err(path, &format!("{label}: reading its type")))?;
    let what = format!("{label}: cannot read it");
    let whole = format!("{}: {label}", path.display());
    match desc {
        TypeDescriptor::Boolean => {
            let bytes = ds.read_raw::<FlagByte>().map_err(h5err(path, &what))?;
            super::flags_from_values(bytes.into_iter().map(|b| f64::from(b.0)), &whole)
        }
        TypeDescriptor::Enum(e) => Err(Error::Input(format!(
            "{}: {label} is an enum ({}), not h5py's bool (FALSE = 0, TRUE = 1): store flags as bool or as numbers 0/1",
            path.display(),
            e.members
                .iter()
                .map(|m| format!("{} = {}", m.name, m.value))
                .collect::<Vec<_>>()
                .join(", ")
        ))),
        TypeDescriptor::Integer(_) | TypeDescriptor::Unsigned(_) | TypeDescriptor::Float(_) => {
            let values = ds.read_raw::<f64>().map_err(h5err(path, &what))?;
            super::flags_from_values(values, &whole)
        }
        other => Err(Error::Input(format!(
            "{}: {label} holds {other}, not flags (bool, or numbers 0/1)",
            path.display()
        ))),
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

fn read_d4rl(file: &File, path: &Path, file_len: u64) -> Result<Dataset> {
    let (observations, obs_shape) = floats(file, "observations", path, file_len)?;
    let (actions, act_shape) = floats(file, "actions", path, file_len)?;
    let (rewards, reward_shape) = floats(file, "rewards", path, file_len)?;
    let (n, obs_dim) = rows_cols(&obs_shape, "observations", path)?;
    let (_, act_dim) = rows_cols(&act_shape, "actions", path)?;
    if !matches!(reward_shape.as_slice(), [_] | [_, 1]) {
        return Err(Error::Input(format!(
            "{}: `rewards` has shape {reward_shape:?}; expected [N]",
            path.display()
        )));
    }
    let terminals = flags(file, "terminals", path, file_len)?;
    let names = file.member_names().unwrap_or_default();
    let timeouts = if names.iter().any(|x| x == "timeouts") {
        flags(file, "timeouts", path, file_len)?
    } else {
        super::timeouts_from_episode_length(&terminals, path)
    };
    let next_observations = if names.iter().any(|x| x == "next_observations") {
        let (next, shape) = floats(file, "next_observations", path, file_len)?;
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
fn read_minari(file: &File, path: &Path, file_len: u64) -> Result<Dataset> {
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
        let (obs, obs_shape) = floats(&group, "observations", path, file_len)?;
        let (actions, act_shape) = floats(&group, "actions", path, file_len)?;
        let (rewards, _) = floats(&group, "rewards", path, file_len)?;
        let terminations = flags(&group, "terminations", path, file_len)?;
        let mut truncations = flags(&group, "truncations", path, file_len)?;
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
    data.meta = minari_meta(file, path)?;
    Ok(data)
}

/// The task id and dataset id of a Minari dataset: from `metadata.json` next to the file
/// (Minari ≥ 0.5), else from the root's attributes (older versions). A `metadata.json` that
/// cannot be read or is not a JSON object is an error naming it.
fn minari_meta(file: &File, path: &Path) -> Result<DatasetMeta> {
    let json_path: Option<PathBuf> = path
        .parent()
        .map(|dir| dir.join("metadata.json"))
        .filter(|p| std::fs::symlink_metadata(p).is_ok());
    let json: Option<serde_json::Value> = match &json_path {
        None => None,
        Some(p) => {
            let bad = |why: String| {
                Error::Input(format!(
                    "{}: {why}; Minari writes it as a JSON object (fix it, or remove it to take the task id from the HDF5 file's attributes)",
                    p.display()
                ))
            };
            let text =
                std::fs::read_to_string(p).map_err(|e| bad(format!("cannot read it ({e})")))?;
            let value: serde_json::Value =
                serde_json::from_str(&text).map_err(|e| bad(format!("not valid JSON ({e})")))?;
            if !value.is_object() {
                return Err(bad("not a JSON object".into()));
            }
            Some(value)
        }
    };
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
    Ok(DatasetMeta {
        env_id,
        source: field("dataset_id").map(|id| format!("Minari dataset {id}")),
        ..DatasetMeta::default()
    })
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
