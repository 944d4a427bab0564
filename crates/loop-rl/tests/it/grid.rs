//! `loop-rl grid` through the CLI: a grid killed with SIGKILL at a random moment and run again
//! finishes every cell with no step counted twice and the same seeded metrics as cells that
//! were never interrupted; `grid status` names the states and a failure's error line.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::common::seeded_metrics;
use loop_rl::grid::{self, CellState};
use loop_rl::train::run_dir;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_loop-rl"))
}

const GRID: &str = r#"
tasks = ["Pendulum-v1"]
algos = ["sac"]
seeds = [0, 1, 2]
[set]
"run.steps" = 1000
"run.eval_every" = 250
"run.eval_episodes" = 1
"run.checkpoint_every" = 250
"sac.start_steps" = 200
"#;

fn write_grid(dir: &Path, text: &str) -> PathBuf {
    let path = dir.join("grid.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn wait_until(what: &str, limit: Duration, mut done: impl FnMut() -> bool) {
    let t = Instant::now();
    while !done() {
        assert!(t.elapsed() < limit, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn a_grid_killed_at_a_random_moment_finishes_with_no_step_counted_twice() {
    let tmp = tempfile::tempdir().unwrap();
    let file = write_grid(tmp.path(), GRID);
    let out = tmp.path().join("out");
    let mut runner = bin()
        .args(["grid"])
        .arg(&file)
        .arg("--out")
        .arg(&out)
        .args(["--jobs", "2"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Kill it once some cell has checkpointed, after a random further delay.
    let grid_json = out.join(grid::GRID_JSON);
    wait_until("the grid to start", Duration::from_secs(60), || {
        grid_json.exists()
    });
    let g = grid::open(&out).unwrap();
    wait_until("a first checkpoint", Duration::from_secs(120), || {
        g.cells.iter().any(|c| {
            matches!(
                grid::cell_state(&out, &g, c),
                CellState::Running { step, .. } if step > 0
            )
        })
    });
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .subsec_nanos();
    std::thread::sleep(Duration::from_millis(u64::from(nanos % 1500)));
    runner.kill().unwrap();
    runner.wait().unwrap();
    // Its cells stop at their next step boundary (the kernel's SIGTERM), checkpointing.
    wait_until("the cells to stop", Duration::from_secs(120), || {
        g.cells
            .iter()
            .all(|c| run_dir::lock_holder(&g.cell_dir(&out, c)).is_none())
    });
    let states: Vec<CellState> = g
        .cells
        .iter()
        .map(|c| grid::cell_state(&out, &g, c))
        .collect();
    assert!(
        states
            .iter()
            .all(|s| !matches!(s, CellState::Failed { .. })),
        "{states:?}"
    );

    // Run again: it finishes; a third run has nothing left to do.
    for _ in 0..2 {
        let status = bin()
            .arg("grid")
            .arg(&file)
            .arg("--out")
            .arg(&out)
            .args(["--jobs", "2"])
            .output()
            .unwrap();
        assert!(
            status.status.success(),
            "{}",
            String::from_utf8_lossy(&status.stderr)
        );
    }

    // The same cells, never interrupted.
    let reference = tmp.path().join("reference");
    let status = bin()
        .arg("grid")
        .arg(&file)
        .arg("--out")
        .arg(&reference)
        .args(["--jobs", "2"])
        .output()
        .unwrap();
    assert!(status.status.success());
    for c in &g.cells {
        let dir = g.cell_dir(&out, c);
        assert_eq!(
            grid::cell_state(&out, &g, c),
            CellState::Done { step: 1000 }
        );
        let steps: Vec<String> = std::fs::read_to_string(dir.join("metrics.csv"))
            .unwrap()
            .lines()
            .skip(1)
            .map(|l| l.split(',').next().unwrap().to_string())
            .collect();
        assert_eq!(steps, ["250", "500", "750", "1000"], "{}", c.name());
        assert_eq!(
            seeded_metrics(&dir),
            seeded_metrics(&g.cell_dir(&reference, c)),
            "{}",
            c.name()
        );
        let manifest = loop_rl::train::manifest::read(&dir).unwrap().unwrap();
        let last = manifest.sessions.last().unwrap();
        assert_eq!(last.end_step, Some(1000));
        assert_eq!(manifest.seed, c.seed);
    }
    // The status command agrees.
    let text = bin().args(["grid", "status"]).arg(&out).output().unwrap();
    let text = String::from_utf8_lossy(&text.stdout);
    assert!(
        text.contains("3 cells: 3 done, 0 running, 0 failed"),
        "{text}"
    );
}

#[test]
fn grid_status_names_a_failed_cell_and_its_error() {
    let tmp = tempfile::tempdir().unwrap();
    let file = write_grid(
        tmp.path(),
        "tasks = [\"HalfCheetah-v5\", \"Pendulum-v1\"]\nalgos = [\"random\"]\nseeds = [0]\n[set]\n\"run.steps\" = 100\n\"run.eval_every\" = 100\n\"run.eval_episodes\" = 1\n",
    );
    let out = tmp.path().join("out");
    // The MuJoCo task cannot find its models; the native one runs.
    let run = bin()
        .arg("grid")
        .arg(&file)
        .arg("--out")
        .arg(&out)
        .env("LOOP_RL_MUJOCO_ASSETS", tmp.path().join("no-such-assets"))
        .output()
        .unwrap();
    assert!(!run.status.success());
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(stderr.contains("1 cells failed"), "{stderr}");
    let text = bin().args(["grid", "status"]).arg(&out).output().unwrap();
    assert!(text.status.success());
    let text = String::from_utf8_lossy(&text.stdout);
    assert!(
        text.contains("2 cells: 1 done, 0 running, 1 failed"),
        "{text}"
    );
    let failed = text
        .lines()
        .find(|l| l.contains("HalfCheetah-v5/random/0"))
        .unwrap();
    assert!(
        failed.contains("failed") && failed.contains("no-such-assets"),
        "{failed}"
    );
    // --json: one object per cell.
    let json = bin()
        .args(["grid", "status", "--json"])
        .arg(&out)
        .output()
        .unwrap();
    let rows: Vec<serde_json::Value> = String::from_utf8_lossy(&json.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(rows.len(), 2);
    assert_eq!(rows[0]["state"], "failed");
    assert_eq!(rows[1]["state"], "done");

    // Another grid into the same directory is refused, naming the way out.
    let other = write_grid(tmp.path(), &GRID.replace("[0, 1, 2]", "[7]"));
    let run = bin()
        .arg("grid")
        .arg(&other)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(!run.status.success());
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(stderr.contains("another grid"), "{stderr}");
    // And a directory that is no grid says so.
    let run = bin()
        .args(["grid", "status"])
        .arg(tmp.path())
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&run.stderr).contains("not a grid directory"));
}

#[test]
fn a_slurm_dry_run_writes_an_array_script_without_submitting() {
    let tmp = tempfile::tempdir().unwrap();
    let file = write_grid(tmp.path(), GRID);
    let out = tmp.path().join("out");
    let run = bin()
        .arg("grid")
        .arg(&file)
        .arg("--out")
        .arg(&out)
        .args([
            "--slurm",
            "--dry-run",
            "--partition",
            "gpu-long",
            "--time",
            "4:00:00",
            "--max-parallel",
            "2",
            "--sbatch=--account=abc",
        ])
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let script_path = out.join(".grid/slurm-0.sh");
    let script = std::fs::read_to_string(&script_path).unwrap();
    for line in [
        "#SBATCH --array=0-2%2",
        "#SBATCH --cpus-per-task=1",
        "#SBATCH --partition=gpu-long",
        "#SBATCH --time=4:00:00",
        "#SBATCH --requeue",
        "#SBATCH --signal=B:USR1@300",
        "#SBATCH --account=abc",
        "grid run-cell",
        "scontrol requeue",
    ] {
        assert!(script.contains(line), "{line} in\n{script}");
    }
    // Valid bash, and nothing was submitted.
    let syntax = Command::new("bash")
        .arg("-n")
        .arg(&script_path)
        .status()
        .unwrap();
    assert!(syntax.success());
    assert!(!out.join(".grid/slurm.json").exists());
}

#[test]
fn every_documented_grid_parses_and_its_online_cells_resolve() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../grids");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    files.sort();
    assert!(files.len() >= 7, "{files:?}");
    for file in files {
        let cells = grid::spec::parse_file(&file).unwrap_or_else(|e| panic!("{e}"));
        assert!(!cells.is_empty(), "{}", file.display());
        for cell in cells {
            // Dataset cells need the datasets (their grid's header says how to make them). Their
            // ensembles are found from the grid file, as the datasets are: beside them.
            let path_of = |key: &str| {
                cell.setting(key)
                    .map(|v| PathBuf::from(v.as_str().unwrap()))
            };
            if let Some(dataset) = path_of("offline.dataset") {
                if let Some(model) = path_of("offline.model") {
                    assert!(
                        model.is_absolute(),
                        "{}: {}",
                        file.display(),
                        model.display()
                    );
                    assert_eq!(
                        model.ancestors().nth(2),
                        dataset.ancestors().nth(3),
                        "{}: {} beside {}",
                        file.display(),
                        model.display(),
                        dataset.display()
                    );
                }
                continue;
            }
            let resolved = loop_rl::train::setup::resolve(&cell.layers())
                .unwrap_or_else(|e| panic!("{} cell {}: {e}", file.display(), cell.name()));
            assert_eq!(resolved.config.run.label, cell.label, "{}", file.display());
        }
    }
}
