//! Grids of runs: a grid file's cells ([`spec`]), stored in the grid's directory
//! (`<out>/grid.json`, with a copy of the file as `<out>/grid.toml`), each cell an ordinary run
//! directory. A cell is started, or resumed from its checkpoint, by [`start_cell`] in a process
//! of its own (`loop-rl grid run-cell DIR INDEX`), locally ([`local`]) or as a Slurm array task
//! ([`slurm`]). Whether a cell is done, running, failed or pending is read from its run directory
//! ([`status`]), never from a scheduler's memory, so any process can say it and a grid that is run
//! again skips finished cells and resumes interrupted ones.

pub mod local;
pub mod slurm;
pub mod spec;
pub mod status;

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

pub use spec::Cell;
pub use status::{CellState, cell_state};

use crate::error::{Error, IoContext, Result};
use crate::train::{self, RunDir, Start};

/// The cells of a grid directory.
pub const GRID_JSON: &str = "grid.json";
/// The grid file it was made from, as given.
pub const GRID_TOML: &str = "grid.toml";
/// Per-cell logs of the processes that ran them, and their attempts.
pub const GRID_STATE: &str = ".grid";

/// A grid as stored in its directory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Grid {
    /// The grid file it came from.
    pub source: PathBuf,
    pub cells: Vec<Cell>,
}

impl Grid {
    /// The run directory of a cell.
    pub fn cell_dir(&self, root: &Path, cell: &Cell) -> PathBuf {
        root.join(&cell.dir)
    }

    pub fn cell(&self, index: usize) -> Result<&Cell> {
        self.cells.get(index).ok_or_else(|| {
            Error::Input(format!(
                "the grid has cells 0..{}; there is no cell {index}",
                self.cells.len().saturating_sub(1)
            ))
        })
    }
}

/// The grid stored in `root` (made by [`prepare`]).
pub fn open(root: &Path) -> Result<Grid> {
    let path = root.join(GRID_JSON);
    let text = std::fs::read_to_string(&path).map_err(|_| {
        Error::Input(format!(
            "{} is not a grid directory (no {GRID_JSON}); make one with `loop-rl grid GRID.toml --out {}`",
            root.display(),
            root.display()
        ))
    })?;
    serde_json::from_str(&text)
        .map_err(|e| Error::Input(format!("{}: not a loop-rl grid ({e})", path.display())))
}

/// Reads the grid file, checks that every cell resolves to a valid config, and stores the grid in
/// `root`. A `root` that already holds a grid must hold this one (the same cells with the same
/// settings): running a grid again continues it.
pub fn prepare(grid_file: &Path, root: &Path) -> Result<Grid> {
    let cells = spec::parse_file(grid_file)?;
    let mut configs = Vec::with_capacity(cells.len());
    for cell in &cells {
        let resolved = train::resolve(&cell.layers())
            .map_err(|e| Error::Input(format!("cell {} ({}): {e}", cell.index, cell.name())))?;
        configs.push(resolved.config);
    }
    let grid = Grid {
        source: std::fs::canonicalize(grid_file).unwrap_or_else(|_| grid_file.to_path_buf()),
        cells,
    };
    // Another grid's directory is named as such before any of its runs is compared.
    let stored = if root.join(GRID_JSON).exists() {
        let stored = open(root)?;
        if stored.cells != grid.cells {
            return Err(Error::Input(format!(
                "{} holds another grid ({}, {} cells; {}); run that one again to continue it (`loop-rl grid run-cell {} N` continues any of its cells), or choose another --out",
                root.display(),
                stored.source.display(),
                stored.cells.len(),
                first_difference(&stored.cells, &grid.cells),
                root.display(),
            )));
        }
        Some(stored)
    } else {
        None
    };
    // A run the cell would continue must be the cell's own.
    for (cell, config) in grid.cells.iter().zip(&configs) {
        let dir = root.join(&cell.dir);
        if dir.join("config.toml").exists() {
            let (_, existing) = RunDir::open(&dir)?;
            if existing != *config {
                return Err(Error::Input(format!(
                    "{} holds a run with another config than cell {} of {}; choose another --out (results are never overwritten)",
                    dir.display(),
                    cell.index,
                    grid_file.display()
                )));
            }
        }
    }
    if let Some(stored) = stored {
        return Ok(stored);
    }
    std::fs::create_dir_all(root.join(GRID_STATE)).at(root)?;
    let copy = root.join(GRID_TOML);
    std::fs::copy(grid_file, &copy).at(&copy)?;
    let tmp = root.join(".grid.json.tmp");
    let text = serde_json::to_string_pretty(&grid).expect("a grid serialises");
    std::fs::write(&tmp, text).at(&tmp)?;
    std::fs::rename(&tmp, root.join(GRID_JSON)).at(root.join(GRID_JSON))?;
    Ok(grid)
}

/// The first way the stored cells differ from a grid file's, for the error that refuses it.
fn first_difference(stored: &[spec::Cell], file: &[spec::Cell]) -> String {
    let Some((a, b)) = stored.iter().zip(file).find(|(a, b)| a != b) else {
        let n = file.len();
        return format!("this file has {n} cell{}", if n == 1 { "" } else { "s" });
    };
    if a.dir != b.dir {
        return format!(
            "its cell {} is {}, this file's {}",
            a.index,
            a.name(),
            b.name()
        );
    }
    let here = format!("its cell {} ({})", a.index, a.name());
    if a.preset != b.preset || a.config_file != b.config_file {
        return format!("{here} has another preset or config file than this file's");
    }
    let value = |cell: &spec::Cell, key: &str| {
        cell.setting(key)
            .map_or("unset".to_string(), |v| v.to_string())
    };
    let key = a
        .set
        .iter()
        .chain(&b.set)
        .map(|(k, _)| k.as_str())
        .find(|k| value(a, k) != value(b, k));
    match key {
        Some(k) => format!(
            "{here} has {k} = {}, this file's {}",
            value(a, k),
            value(b, k)
        ),
        None => format!("{here} has its settings in another order than this file's"),
    }
}

/// How to train cell `index` of the grid in `root`: `None` when it is done; else a new run, or
/// the run resumed from its latest checkpoint (or from step 0 when it never wrote one).
pub fn start_cell(root: &Path, grid: &Grid, index: usize) -> Result<Option<Start>> {
    let cell = grid.cell(index)?;
    let dir = grid.cell_dir(root, cell);
    if let CellState::Done { .. } = cell_state(root, grid, cell) {
        return Ok(None);
    }
    if dir.join("config.toml").exists() {
        return train::start_resume(&dir, None, true).map(Some);
    }
    let config = train::resolve(&cell.layers())?.config;
    train::start_new(config, &dir).map(Some)
}

/// The log file of cell `index`'s processes (appended to by every attempt).
pub fn cell_log(root: &Path, index: usize) -> PathBuf {
    root.join(GRID_STATE).join(format!("cell-{index}.log"))
}

#[cfg(test)]
mod tests {
    use super::*;

    const GRID: &str = "tasks = [\"Pendulum-v1\"]\nalgos = [\"sac\"]\nseeds = [0, 1]\n[set]\n";

    #[test]
    fn a_directory_of_another_grid_is_refused_with_the_first_difference() {
        let tmp = tempfile::tempdir().unwrap();
        let root = tmp.path().join("out");
        let write = |name: &str, text: &str| {
            let path = tmp.path().join(name);
            std::fs::write(&path, text).unwrap();
            path
        };
        let a = write("a.toml", &format!("{GRID}\"run.steps\" = 1000\n"));
        let grid = prepare(&a, &root).unwrap();
        // Cell 0's run has begun: the same file again continues the grid.
        start_cell(&root, &grid, 0).unwrap().unwrap();
        assert!(root.join("Pendulum-v1/sac/0/config.toml").is_file());
        assert_eq!(prepare(&a, &root).unwrap().cells.len(), 2);
        // Another file is named as another grid, not only as another config for cell 0's run.
        let err = |file: &Path| prepare(file, &root).unwrap_err().to_string();
        let e = err(&write("b.toml", &format!("{GRID}\"run.steps\" = 2000\n")));
        assert!(
            e.contains("its cell 0 (Pendulum-v1/sac/0) has run.steps = 1000, this file's 2000"),
            "{e}"
        );
        assert!(e.contains("grid run-cell"), "{e}");
        let one_seed = GRID.replace("[0, 1]", "[0]");
        let e = err(&write(
            "c.toml",
            &format!("{one_seed}\"run.steps\" = 1000\n"),
        ));
        assert!(e.contains("this file has 1 cell)"), "{e}");
        let other_seed = GRID.replace("[0, 1]", "[0, 2]");
        let e = err(&write(
            "d.toml",
            &format!("{other_seed}\"run.steps\" = 1000\n"),
        ));
        assert!(
            e.contains("its cell 1 is Pendulum-v1/sac/1, this file's Pendulum-v1/sac/2"),
            "{e}"
        );
    }
}
