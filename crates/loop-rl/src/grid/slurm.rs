//! Running a grid on a Slurm cluster: one job array whose task `i` runs
//! `loop-rl grid run-cell DIR i` (only the cells not yet done are in the array).
//!
//! - `--requeue`: a preempted task goes back to the queue and resumes from its checkpoint; Slurm
//!   sends SIGTERM first, which makes the cell checkpoint at its next step boundary, and SIGKILL
//!   after the cluster's `KillWait` (a cell in a long model fit may not reach a boundary by
//!   then: it resumes from its previous checkpoint, exactly, losing only the steps since).
//! - `--signal=B:USR1@<grace>`: before the time limit, the batch script stops the cell (SIGTERM,
//!   the same checkpoint) and requeues its own task with `scontrol requeue`, so a time limit
//!   shorter than a run costs nothing.
//! - Logs: `<out>/.grid/slurm-<job>_<task>.out`, appended across requeues.
//!
//! The submitted job's id is kept in `<out>/.grid/slurm.json`, so `grid status` can put Slurm's
//! view (`squeue`) beside the run directories' own.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use serde::{Deserialize, Serialize};

use super::{GRID_STATE, Grid, cell_state};
use crate::error::{Error, IoContext, Result};

/// The options of `--slurm`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SlurmOptions {
    pub partition: Option<String>,
    /// `--time`, in any form sbatch takes (`HH:MM:SS`, `D-HH:MM`, minutes).
    pub time: Option<String>,
    /// `--cpus-per-task` (default: the cells' `run.threads`).
    pub cpus_per_task: Option<usize>,
    /// Array tasks at once (`%K`).
    pub max_parallel: Option<usize>,
    /// `--mem`, e.g. `4G`.
    pub mem: Option<String>,
    /// Seconds before the time limit at which a task checkpoints and requeues itself.
    pub grace_s: usize,
    /// Further `#SBATCH` lines, e.g. `--account=abc` or `--qos=long`.
    pub extra: Vec<String>,
}

/// What a submission recorded.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Submission {
    pub job_id: String,
    pub script: PathBuf,
    /// The cells in the array (task id = cell index).
    pub cells: Vec<usize>,
    pub submitted_at: String,
}

/// `--array`'s list: `0-3,7,9-10`.
pub fn array_spec(cells: &[usize]) -> String {
    let mut parts = Vec::new();
    let mut i = 0;
    while i < cells.len() {
        let start = cells[i];
        let mut end = start;
        while i + 1 < cells.len() && cells[i + 1] == end + 1 {
            i += 1;
            end = cells[i];
        }
        parts.push(if start == end {
            start.to_string()
        } else {
            format!("{start}-{end}")
        });
        i += 1;
    }
    parts.join(",")
}

fn shell_quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

/// The batch script of the grid in `root` for `cells`, which runs `exe`.
pub fn script(
    root: &Path,
    grid: &Grid,
    cells: &[usize],
    exe: &Path,
    opts: &SlurmOptions,
) -> Result<String> {
    if cells.is_empty() {
        return Err(Error::Input("no cells to submit".into()));
    }
    let threads = cells
        .iter()
        .map(|&i| {
            grid.cells[i]
                .setting("run.threads")
                .and_then(|v| v.as_integer())
                .unwrap_or(1) as usize
        })
        .max()
        .unwrap_or(1);
    let root = std::fs::canonicalize(root).at(root)?;
    let state = root.join(GRID_STATE);
    let mut array = array_spec(cells);
    if let Some(k) = opts.max_parallel {
        array.push_str(&format!("%{k}"));
    }
    let name: String = root
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "grid".into())
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || "-_.".contains(c) {
                c
            } else {
                '_'
            }
        })
        .collect();
    let mut s = String::from("#!/bin/bash\n");
    s.push_str(&format!(
        "# loop-rl grid {} ({} cells)\n",
        root.display(),
        cells.len()
    ));
    s.push_str(&format!("#SBATCH --job-name=loop-{name}\n"));
    s.push_str(&format!("#SBATCH --array={array}\n"));
    s.push_str(&format!(
        "#SBATCH --cpus-per-task={}\n",
        opts.cpus_per_task.unwrap_or(threads)
    ));
    if let Some(p) = &opts.partition {
        s.push_str(&format!("#SBATCH --partition={p}\n"));
    }
    if let Some(t) = &opts.time {
        s.push_str(&format!("#SBATCH --time={t}\n"));
    }
    if let Some(m) = &opts.mem {
        s.push_str(&format!("#SBATCH --mem={m}\n"));
    }
    s.push_str(&format!(
        "#SBATCH --output={}/slurm-%A_%a.out\n",
        state.display()
    ));
    s.push_str("#SBATCH --open-mode=append\n#SBATCH --requeue\n");
    s.push_str(&format!("#SBATCH --signal=B:USR1@{}\n", opts.grace_s));
    for line in &opts.extra {
        s.push_str(&format!("#SBATCH {line}\n"));
    }
    s.push_str(&format!(
        r#"
# Each array task is one cell; a cell that is done exits at once, an interrupted one resumes.
set -u
echo "[$(date -u +%FT%TZ)] task ${{SLURM_ARRAY_TASK_ID}} on $(hostname), restart ${{SLURM_RESTART_COUNT:-0}}"
{exe} grid run-cell {root} "$SLURM_ARRAY_TASK_ID" &
cell=$!
# Near the time limit: let the cell checkpoint, then put this task back in the queue.
near_limit() {{
  kill -TERM "$cell" 2>/dev/null
  wait "$cell"
  scontrol requeue "${{SLURM_ARRAY_JOB_ID}}_${{SLURM_ARRAY_TASK_ID}}"
  exit 0
}}
# Preemption, requeue or scancel: Slurm signals every process of the task, the cell too, which
# checkpoints at its next step boundary (Slurm requeues a preempted task itself).
stopped() {{
  wait "$cell"
  exit 143
}}
trap near_limit USR1
trap stopped TERM
wait "$cell"
status=$?
# `wait` returns early when a trap runs; wait for the cell itself.
while kill -0 "$cell" 2>/dev/null; do wait "$cell"; status=$?; done
exit $status
"#,
        exe = shell_quote(&exe.display().to_string()),
        root = shell_quote(&root.display().to_string()),
    ));
    Ok(s)
}

fn submission_file(root: &Path) -> PathBuf {
    root.join(GRID_STATE).join("slurm.json")
}

/// The last submission of the grid in `root`, if any.
pub fn last_submission(root: &Path) -> Option<Submission> {
    let text = std::fs::read_to_string(submission_file(root)).ok()?;
    serde_json::from_str(&text).ok()
}

/// The cells that are not done (those a submission runs).
pub fn unfinished(root: &Path, grid: &Grid) -> Vec<usize> {
    grid.cells
        .iter()
        .filter(|c| !matches!(cell_state(root, grid, c), super::CellState::Done { .. }))
        .map(|c| c.index)
        .collect()
}

/// Writes the batch script to `<out>/.grid/slurm-<n>.sh` and, unless `dry_run`, submits it with
/// `sbatch --parsable`. The script's path, and the submission.
pub fn submit(
    root: &Path,
    grid: &Grid,
    exe: &Path,
    opts: &SlurmOptions,
    dry_run: bool,
) -> Result<(PathBuf, Option<Submission>)> {
    let cells = unfinished(root, grid);
    if cells.is_empty() {
        return Err(Error::Input(format!(
            "every cell of {} is done; nothing to submit",
            root.display()
        )));
    }
    let text = script(root, grid, &cells, exe, opts)?;
    let state = root.join(GRID_STATE);
    std::fs::create_dir_all(&state).at(&state)?;
    let n = std::fs::read_dir(&state)
        .at(&state)?
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().ends_with(".sh"))
        .count();
    let path = state.join(format!("slurm-{n}.sh"));
    std::fs::write(&path, text).at(&path)?;
    if dry_run {
        return Ok((path, None));
    }
    let out = Command::new("sbatch")
        .arg("--parsable")
        .arg(&path)
        .output()
        .map_err(|e| {
            Error::Input(format!(
                "cannot run sbatch ({e}): is Slurm installed on this machine? The script is {}; `--dry-run` writes it without submitting",
                path.display()
            ))
        })?;
    if !out.status.success() {
        return Err(Error::Input(format!(
            "sbatch refused {}: {}",
            path.display(),
            String::from_utf8_lossy(&out.stderr).trim()
        )));
    }
    // --parsable: `<job id>[;<cluster>]`.
    let job_id = String::from_utf8_lossy(&out.stdout)
        .trim()
        .split(';')
        .next()
        .unwrap_or_default()
        .to_string();
    let submission = Submission {
        job_id,
        script: path.clone(),
        cells,
        submitted_at: jiff::Timestamp::now().to_string(),
    };
    let file = submission_file(root);
    std::fs::write(
        &file,
        serde_json::to_string_pretty(&submission).expect("serialises"),
    )
    .at(&file)?;
    Ok((path, Some(submission)))
}

/// Slurm's view of a job array: each queued or running task's state (`PENDING`, `RUNNING`,
/// `REQUEUED`, ...), by array task id, from `squeue`. Tasks that left the queue are absent.
pub fn squeue_states(job_id: &str) -> Result<BTreeMap<usize, String>> {
    let out = Command::new("squeue")
        .args(["-h", "-r", "-j", job_id, "-o", "%K %T"])
        .output()
        .map_err(|e| Error::Input(format!("cannot run squeue: {e}")))?;
    if !out.status.success() {
        // squeue fails for a job id it no longer knows: nothing of it is queued.
        return Ok(BTreeMap::new());
    }
    Ok(parse_task_states(&String::from_utf8_lossy(&out.stdout)))
}

fn parse_task_states(text: &str) -> BTreeMap<usize, String> {
    text.lines()
        .filter_map(|l| {
            let (task, state) = l.trim().split_once(' ')?;
            Some((task.parse().ok()?, state.trim().to_string()))
        })
        .collect()
}

/// Slurm's accounting view (`sacct`), where accounting is configured: each array task's last
/// state (`COMPLETED`, `FAILED`, `CANCELLED`, ...). `None` when sacct cannot answer.
pub fn sacct_states(job_id: &str) -> Option<BTreeMap<usize, String>> {
    let out = Command::new("sacct")
        .args(["-n", "-P", "-X", "-j", job_id, "-o", "JobID,State"])
        .output()
        .ok()?;
    if !out.status.success() {
        return None;
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let mut states = BTreeMap::new();
    for line in text.lines() {
        let Some((id, state)) = line.split_once('|') else {
            continue;
        };
        if let Some(task) = id
            .split_once('_')
            .and_then(|(_, t)| t.parse::<usize>().ok())
        {
            states.insert(
                task,
                state.split_whitespace().next().unwrap_or("").to_string(),
            );
        }
    }
    Some(states)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn array_specs_compress_runs() {
        assert_eq!(array_spec(&[0, 1, 2, 3]), "0-3");
        assert_eq!(array_spec(&[0, 2, 3, 4, 7, 9, 10]), "0,2-4,7,9-10");
        assert_eq!(array_spec(&[5]), "5");
    }

    #[test]
    fn squeue_lines_parse() {
        let s = parse_task_states("0 RUNNING\n3 PENDING\n\n12 REQUEUED\n");
        assert_eq!(s.len(), 3);
        assert_eq!(s[&12], "REQUEUED");
    }
}
