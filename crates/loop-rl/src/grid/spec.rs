//! A grid file and the cells it describes: tasks (or datasets) × algorithms × variants × seeds,
//! each an ordinary run directory `<out>/<task>/<label>/<seed>/`.
//!
//! ```toml
//! tasks = ["Pendulum-v1", "InvertedPendulum-v5"]   # or datasets = ["…/hopper-medium-v5.hdf5"];
//!                                                  # an entry may be { id = "…" (datasets: path),
//!                                                  #   preset = "…", set = { … } }
//! algos = ["sac", "loop-sac"]                      # or { algo = "loop-sac", label = "loop-cem",
//!                                                  #      preset = "…", set = { … } }
//! seeds = [0, 1, 2]                                # or { from = 0, to = 4 } (inclusive)
//! preset = "pendulum"                              # optional, for every cell
//! config = "base.toml"                             # optional, for every cell
//! threads = 1                                      # run.threads of each cell (default 1)
//! [set]                                            # overrides for every cell
//! "run.steps" = 10000
//! [[variant]]                                      # optional, crossed with the rest
//! label = "eta0.1"
//! set = { "planner.temperature" = 0.1 }
//! ```
//!
//! Overrides apply in the order grid, task, algorithm, variant; the most specific preset wins
//! (variant, algorithm, task, grid). A cell's label is its algorithm's (`label`, else the algorithm's name), joined with its
//! variant's by `-`; it becomes the run's `run.label`, so `loop-rl report` groups by it. Paths in
//! the file (datasets, `config`, and the path settings of [`PATH_KEYS`] in any `set`) are relative
//! to the file's directory, and each cell stores them absolute, so a cell runs the same from any
//! working directory (a Slurm task's, `grid run-cell`'s).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::config::{Algo, PRESETS};
use crate::error::{Error, Result};
use crate::train::Layers;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct GridFile {
    tasks: Option<Vec<TaskEntry>>,
    datasets: Option<Vec<TaskEntry>>,
    algos: Vec<AlgoEntry>,
    seeds: Seeds,
    preset: Option<String>,
    config: Option<PathBuf>,
    threads: Option<usize>,
    #[serde(default)]
    set: toml::Table,
    #[serde(default)]
    variant: Vec<Variant>,
}

/// A task (`"Hopper-v5"` or `{ id = "Hopper-v5", preset = "hopper", set = { ... } }`) or a
/// dataset (`"d.hdf5"` or `{ path = "d.hdf5", set = { "offline.model" = "..." } }`).
#[derive(Debug, Deserialize)]
#[serde(untagged)]
enum TaskEntry {
    Name(String),
    Table(TaskTable),
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct TaskTable {
    id: Option<String>,
    path: Option<String>,
    preset: Option<String>,
    #[serde(default)]
    set: toml::Table,
}

impl TaskEntry {
    /// The id or path, the preset and the overrides; `key` is `id` (tasks) or `path` (datasets).
    fn parts(&self, key: &str) -> Result<(String, Option<String>, Overrides)> {
        match self {
            TaskEntry::Name(n) => Ok((n.clone(), None, Vec::new())),
            TaskEntry::Table(t) => {
                let value = if key == "id" { &t.id } else { &t.path };
                let other = if key == "id" { &t.path } else { &t.id };
                let Some(value) = value.clone().filter(|_| other.is_none()) else {
                    return Err(Error::Input(format!(
                        "each table in {} needs `{key}` (and not `{}`)",
                        if key == "id" { "tasks" } else { "datasets" },
                        if key == "id" { "path" } else { "id" }
                    )));
                };
                let mut set = Vec::new();
                flatten("", &t.set, &mut set);
                Ok((value, t.preset.clone(), set))
            }
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(untagged)]
enum AlgoEntry {
    Name(String),
    Table(AlgoTable),
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct AlgoTable {
    algo: String,
    label: Option<String>,
    preset: Option<String>,
    #[serde(default)]
    set: toml::Table,
}

#[derive(Debug, Deserialize)]
#[serde(untagged)]
enum Seeds {
    List(Vec<u64>),
    Range { from: u64, to: u64 },
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Variant {
    label: String,
    preset: Option<String>,
    #[serde(default)]
    set: toml::Table,
}

/// Keys a grid names with its own lists; `set` may not change them (the cell's directory says
/// them).
const IDENTITY_KEYS: [(&str, &str); 5] = [
    ("run.algo", "algos"),
    ("run.seed", "seeds"),
    ("env.id", "tasks"),
    ("offline.dataset", "datasets"),
    ("run.label", "algos' label or a variant's label"),
];

/// Settings whose value is a path: a relative one in a grid file is relative to the file.
pub const PATH_KEYS: [&str; 1] = ["offline.model"];

/// A typed config override: key path and value.
type Override = (String, toml::Value);
/// Overrides in the order they apply.
type Overrides = Vec<Override>;

/// One cell: a run of the grid.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Cell {
    pub index: usize,
    /// The task id, or the dataset's name (its file stem).
    pub task: String,
    pub label: String,
    pub seed: u64,
    /// `<task>/<label>/<seed>`, relative to the grid's directory.
    pub dir: PathBuf,
    pub preset: Option<String>,
    pub config_file: Option<PathBuf>,
    /// Typed overrides, applied in order after the preset and the file.
    pub set: Vec<(String, toml::Value)>,
}

impl Cell {
    /// The config layers of this cell.
    pub fn layers(&self) -> Layers {
        Layers {
            preset: self.preset.clone(),
            file: self.config_file.clone(),
            flags: self.set.clone(),
            overrides: Vec::new(),
        }
    }

    /// `<task>/<label>/<seed>`, for messages.
    pub fn name(&self) -> String {
        format!("{}/{}/{}", self.task, self.label, self.seed)
    }

    /// The value this cell sets `key` to: the last of its overrides that names it (overrides
    /// apply in order).
    pub fn setting(&self, key: &str) -> Option<&toml::Value> {
        self.set
            .iter()
            .rev()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v)
    }
}

/// Flattens a table of overrides (`"run.steps" = 1` or `run.steps = 1`, which TOML nests) into
/// key paths.
fn flatten(prefix: &str, table: &toml::Table, out: &mut Vec<(String, toml::Value)>) {
    for (k, v) in table {
        let path = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match v {
            toml::Value::Table(t) => flatten(&path, t, out),
            other => out.push((path, other.clone())),
        }
    }
}

fn check_label(label: &str, what: &str) -> Result<()> {
    let bad = label.is_empty()
        || label == "."
        || label == ".."
        || label
            .chars()
            .any(|c| !(c.is_ascii_alphanumeric() || "-_.+=".contains(c)));
    if bad {
        return Err(Error::Input(format!(
            "{what} `{label}` cannot name a directory: use letters, digits and - _ . + ="
        )));
    }
    Ok(())
}

fn check_preset(name: &str) -> Result<()> {
    if PRESETS.iter().any(|(n, _, _)| *n == name)
        || crate::config::table_presets()
            .iter()
            .any(|(n, _, _)| n == name)
    {
        Ok(())
    } else {
        Err(Error::Input(format!(
            "unknown preset `{name}` (`loop-rl config presets` lists them)"
        )))
    }
}

/// The cells of the grid file at `path`, in order: task, algorithm, variant, seed.
pub fn parse_file(path: &Path) -> Result<Vec<Cell>> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| Error::Input(format!("cannot read the grid file {}: {e}", path.display())))?;
    let base = path.parent().unwrap_or(Path::new("."));
    let base = std::fs::canonicalize(base).unwrap_or_else(|_| base.to_path_buf());
    parse(&text, &base).map_err(|e| Error::Input(format!("{}: {e}", path.display())))
}

/// The cells of grid text whose relative paths are relative to `base`.
pub fn parse(text: &str, base: &Path) -> Result<Vec<Cell>> {
    let grid: GridFile = toml::from_str(text).map_err(|e| {
        Error::Input(
            e.to_string()
                .split_whitespace()
                .collect::<Vec<_>>()
                .join(" "),
        )
    })?;
    let absolute = |p: &Path| {
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            base.join(p)
        }
    };
    // (task name, the flag that sets it, preset, overrides)
    let mut tasks: Vec<(String, Override, Option<String>, Overrides)> = Vec::new();
    match (&grid.tasks, &grid.datasets) {
        (Some(t), None) if !t.is_empty() => {
            for entry in t {
                let (id, preset, set) = entry.parts("id")?;
                tasks.push((id.clone(), ("env.id".into(), id.into()), preset, set));
            }
        }
        (None, Some(d)) if !d.is_empty() => {
            for entry in d {
                let (p, preset, set) = entry.parts("path")?;
                let path = absolute(Path::new(&p));
                let name = path
                    .file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_else(|| p.clone());
                let flag = ("offline.dataset".into(), path.display().to_string().into());
                tasks.push((name, flag, preset, set));
            }
        }
        (Some(_), Some(_)) => {
            return Err(Error::Input(
                "a grid names `tasks` or `datasets`, not both".into(),
            ));
        }
        _ => {
            return Err(Error::Input(
                "a grid needs a non-empty `tasks = [...]` (task ids) or `datasets = [...]` (dataset files)"
                    .into(),
            ));
        }
    };
    let seeds: Vec<u64> = match grid.seeds {
        Seeds::List(s) => s,
        Seeds::Range { from, to } if from <= to => (from..=to).collect(),
        Seeds::Range { from, to } => {
            return Err(Error::Input(format!(
                "seeds = {{ from = {from}, to = {to} }}: `from` must not exceed `to`"
            )));
        }
    };
    if seeds.is_empty() || grid.algos.is_empty() {
        return Err(Error::Input(
            "a grid needs at least one of `algos` and of `seeds`".into(),
        ));
    }
    if let Some(s) = seeds.iter().find(|s| i64::try_from(**s).is_err()) {
        return Err(Error::Input(format!(
            "seed {s} is too large: at most {}",
            i64::MAX
        )));
    }
    let threads = grid.threads.unwrap_or(1);
    if threads == 0 {
        return Err(Error::Input("threads must be at least 1".into()));
    }
    let config_file = grid.config.as_deref().map(absolute);
    if let Some(f) = &config_file
        && !f.is_file()
    {
        return Err(Error::Input(format!(
            "config = {}: no such file",
            f.display()
        )));
    }
    let check_set = |set: &[(String, toml::Value)], what: &str| -> Result<()> {
        for (k, _) in set {
            if let Some((_, instead)) = IDENTITY_KEYS.iter().find(|(key, _)| key == k) {
                return Err(Error::Input(format!(
                    "{what} sets `{k}`, which the grid's {instead} name (each cell's directory says it): set it there"
                )));
            }
        }
        Ok(())
    };
    // Path settings are made absolute against the grid file's directory, as dataset paths are.
    let absolute_paths = |set: &mut Overrides| {
        for (k, v) in set.iter_mut() {
            if let toml::Value::String(p) = v
                && PATH_KEYS.contains(&k.as_str())
                && !p.is_empty()
            {
                *p = absolute(Path::new(p.as_str())).display().to_string();
            }
        }
    };
    let mut grid_set = Vec::new();
    flatten("", &grid.set, &mut grid_set);
    check_set(&grid_set, "[set]")?;
    absolute_paths(&mut grid_set);
    for (name, _, preset, set) in tasks.iter_mut() {
        check_label(name, "task")?;
        if let Some(p) = preset {
            check_preset(p)?;
        }
        check_set(set, &format!("task `{name}`"))?;
        absolute_paths(set);
    }
    if let Some(p) = &grid.preset {
        check_preset(p)?;
    }

    // (label, algo, preset, set)
    let mut algos = Vec::new();
    for entry in &grid.algos {
        let (algo, label, preset, mut set) = match entry {
            AlgoEntry::Name(a) => (a.clone(), a.clone(), None, Vec::new()),
            AlgoEntry::Table(t) => {
                let mut set = Vec::new();
                flatten("", &t.set, &mut set);
                (
                    t.algo.clone(),
                    t.label.clone().unwrap_or_else(|| t.algo.clone()),
                    t.preset.clone(),
                    set,
                )
            }
        };
        algo.parse::<Algo>()
            .map_err(|e| Error::Input(format!("algos: {e}")))?;
        check_label(&label, "algorithm label")?;
        if let Some(p) = &preset {
            check_preset(p)?;
        }
        check_set(&set, &format!("algorithm `{label}`"))?;
        absolute_paths(&mut set);
        algos.push((label, algo, preset, set));
    }
    // (label, preset, set); one unlabelled entry when the grid has no variants.
    let mut variants: Vec<(Option<String>, Option<String>, Overrides)> = Vec::new();
    for v in &grid.variant {
        check_label(&v.label, "variant label")?;
        if let Some(p) = &v.preset {
            check_preset(p)?;
        }
        let mut set = Vec::new();
        flatten("", &v.set, &mut set);
        check_set(&set, &format!("variant `{}`", v.label))?;
        absolute_paths(&mut set);
        variants.push((Some(v.label.clone()), v.preset.clone(), set));
    }
    if variants.is_empty() {
        variants.push((None, None, Vec::new()));
    }

    let mut cells = Vec::new();
    for (task, task_flag, tpreset, tset) in &tasks {
        for (alabel, algo, apreset, aset) in &algos {
            for (vlabel, vpreset, vset) in &variants {
                let label = match vlabel {
                    Some(v) => format!("{alabel}-{v}"),
                    None => alabel.clone(),
                };
                for seed in &seeds {
                    let mut set = vec![("run.threads".to_string(), (threads as i64).into())];
                    set.extend(grid_set.iter().cloned());
                    set.extend(tset.iter().cloned());
                    set.extend(aset.iter().cloned());
                    set.extend(vset.iter().cloned());
                    set.push(("run.algo".into(), algo.clone().into()));
                    set.push(task_flag.clone());
                    set.push(("run.seed".into(), (*seed as i64).into()));
                    set.push(("run.label".into(), label.clone().into()));
                    let dir = PathBuf::from(task).join(&label).join(seed.to_string());
                    if let Some(other) = cells.iter().find(|c: &&Cell| c.dir == dir) {
                        return Err(Error::Input(format!(
                            "two cells would share {} (cell {}): give the algorithms or variants distinct labels",
                            dir.display(),
                            other.index
                        )));
                    }
                    cells.push(Cell {
                        index: cells.len(),
                        task: task.clone(),
                        label: label.clone(),
                        seed: *seed,
                        dir,
                        preset: vpreset
                            .clone()
                            .or_else(|| apreset.clone())
                            .or_else(|| tpreset.clone())
                            .or_else(|| grid.preset.clone()),
                        config_file: config_file.clone(),
                        set,
                    });
                }
            }
        }
    }
    Ok(cells)
}

#[cfg(test)]
mod tests {
    use super::*;

    const GRID: &str = r#"
tasks = ["Pendulum-v1", "InvertedPendulum-v5"]
algos = ["sac", { algo = "loop-sac", label = "loop", set = { "planner.horizon" = 2 } }]
seeds = [0, 1, 2]
[set]
"run.steps" = 10000
run.eval_every = 500
[[variant]]
label = "eta0.1"
set = { "planner.temperature" = 0.1 }
[[variant]]
label = "cem"
set = { planner.kind = "cem" }
"#;

    #[test]
    fn the_product_of_tasks_algos_variants_and_seeds() {
        let cells = parse(GRID, Path::new("/g")).unwrap();
        assert_eq!(cells.len(), 2 * 2 * 2 * 3);
        let c = &cells[9];
        assert_eq!(c.dir, PathBuf::from("Pendulum-v1/loop-cem/0"));
        assert_eq!(c.label, "loop-cem");
        let keys: Vec<&str> = c.set.iter().map(|(k, _)| k.as_str()).collect();
        assert_eq!(
            keys,
            [
                "run.threads",
                "run.eval_every",
                "run.steps",
                "planner.horizon",
                "planner.kind",
                "run.algo",
                "env.id",
                "run.seed",
                "run.label"
            ]
        );
        // Every cell resolves to a valid config that says what its directory says.
        for c in &cells {
            let config = crate::train::resolve(&c.layers()).unwrap().config;
            assert_eq!(config.run.seed, c.seed);
            assert_eq!(config.env.id, c.task);
            assert_eq!(config.run.label, c.label);
            assert_eq!(config.run.steps, 10000);
            assert_eq!(config.run.threads, 1);
        }
    }

    #[test]
    fn bad_grids_say_what_to_fix() {
        let err = |text: &str| parse(text, Path::new("/g")).unwrap_err().to_string();
        assert!(err("algos = [\"sac\"]\nseeds = [0]\n").contains("tasks"));
        let e = err("tasks = [\"Pendulum-v1\"]\nalgos = [\"sax\"]\nseeds = [0]\n");
        assert!(e.contains("sax"), "{e}");
        let e = err(
            "tasks = [\"Pendulum-v1\"]\nalgos = [\"sac\"]\nseeds = [0]\n[set]\n\"run.seed\" = 3\n",
        );
        assert!(e.contains("run.seed") && e.contains("seeds"), "{e}");
        let e = err("tasks = [\"Pendulum-v1\"]\nalgos = [\"sac\", \"sac\"]\nseeds = [0]\n");
        assert!(e.contains("share"), "{e}");
        let e = err(
            "tasks = [\"Pendulum-v1\"]\nalgos = [\"sac\"]\nseeds = [0]\npreset = \"pendulumm\"\n",
        );
        assert!(e.contains("pendulumm"), "{e}");
        let e = err(
            "tasks = [\"Pendulum-v1\"]\nalgos = [\"sac\"]\nseeds = [0]\n[[variant]]\nlabel = \"a/b\"\n",
        );
        assert!(e.contains("a/b"), "{e}");
        let e = err("tasks = [\"Pendulum-v1\"]\nalgos = [\"sac\"]\nseed = [0]\n");
        assert!(e.contains("seed"), "{e}");
    }

    #[test]
    fn tasks_and_datasets_with_settings_of_their_own() {
        let cells = parse(
            r#"
tasks = ["Pendulum-v1", { id = "InvertedPendulum-v5", preset = "invertedpendulum", set = { "run.eval_episodes" = 3 } }]
algos = ["sac"]
seeds = [0]
preset = "pendulum"
[set]
"run.eval_episodes" = 5
"#,
            Path::new("/g"),
        )
        .unwrap();
        let config = |i: usize| crate::train::resolve(&cells[i].layers()).unwrap().config;
        assert_eq!(cells[0].preset.as_deref(), Some("pendulum"));
        assert_eq!(config(0).run.eval_episodes, 5);
        assert_eq!(cells[1].preset.as_deref(), Some("invertedpendulum"));
        assert_eq!(config(1).run.eval_episodes, 3);
        assert_eq!(config(1).env.id, "InvertedPendulum-v5");
        let err = parse(
            "datasets = [{ id = \"x\" }]\nalgos = [\"crr\"]\nseeds = [0]\n",
            Path::new("/g"),
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("needs `path`"), "{err}");
    }

    #[test]
    fn seed_ranges_and_datasets() {
        let cells = parse(
            "datasets = [\"d/hopper-medium-v5.hdf5\"]\nalgos = [\"crr\"]\nseeds = { from = 0, to = 4 }\n",
            Path::new("/g"),
        )
        .unwrap();
        assert_eq!(cells.len(), 5);
        assert_eq!(cells[4].dir, PathBuf::from("hopper-medium-v5/crr/4"));
        assert!(cells[0].set.contains(&(
            "offline.dataset".into(),
            "/g/d/hopper-medium-v5.hdf5".into()
        )));
    }

    #[test]
    fn path_settings_are_relative_to_the_grid_file_like_dataset_paths() {
        let cells = parse(
            r#"
datasets = [
  { path = "../data/hopper-medium-v5.hdf5", set = { "offline.model" = "../models/hopper-medium-v5" } },
  "../data/walker2d-medium-v5.hdf5",
]
algos = ["loop-crr", { algo = "loop-plas", set = { "offline.model" = "/abs/models/m" } }]
seeds = [0]
[set]
"offline.model" = "models/shared"
[[variant]]
label = "own"
set = { offline = { model = "" } }
"#,
            Path::new("/g/grids"),
        )
        .unwrap();
        // Every offline.model a cell sets, in the order they apply: [set]'s relative path and
        // the dataset's own, both from /g/grids; an absolute path stays; the variant's empty
        // value (fit the ensemble in the run) stays empty, and it applies.
        let models = |i: usize| -> Vec<&str> {
            cells[i]
                .set
                .iter()
                .filter(|(k, _)| k == "offline.model")
                .map(|(_, v)| v.as_str().unwrap())
                .collect()
        };
        assert_eq!(
            cells[0].dir,
            PathBuf::from("hopper-medium-v5/loop-crr-own/0")
        );
        assert_eq!(
            models(0),
            [
                "/g/grids/models/shared",
                "/g/grids/../models/hopper-medium-v5",
                ""
            ]
        );
        assert_eq!(
            models(1),
            [
                "/g/grids/models/shared",
                "/g/grids/../models/hopper-medium-v5",
                "/abs/models/m",
                ""
            ]
        );
        assert_eq!(models(2), ["/g/grids/models/shared", ""]);
        assert_eq!(
            cells[0].setting("offline.model").unwrap().as_str(),
            Some("")
        );
        assert!(cells[2].set.contains(&(
            "offline.dataset".into(),
            "/g/grids/../data/walker2d-medium-v5.hdf5".into()
        )));
    }
}
