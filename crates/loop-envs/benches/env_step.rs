//! Env-step throughput of the MuJoCo tasks, and the ratio against Python Gymnasium 1.4.0 stepping
//! the same actions from the same state in the same run.
//!
//! `cargo bench -p loop-envs --bench env_step` — for each task, alternately: a Python process
//! (`scripts/bench_gymnasium_step.py`, `PYTHONPATH=.deps/py`) timing `rounds` rounds, then as many
//! Rust rounds. A round is reset(seed 0), set the reference state of `testdata/mujoco/<id>`, and
//! 1000 steps of its recorded actions through `make(id)` (Python: `gym.make(id)`); only the steps
//! are timed. Medians are reported, in steps per second; the table also goes to
//! `<target>/env_step.json` when `CARGO_TARGET_DIR` is set, else `target/env_step.json`.
//!
//! Without `--bench` (as `cargo test --all-targets` runs it) it only steps each task briefly.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use loop_envs::make;
use ndarray::{Array1, Array2};
use ndarray_npy::read_npy;

const TASKS: [&str; 7] = [
    "HalfCheetah-v5",
    "Hopper-v5",
    "Walker2d-v5",
    "Ant-v5",
    "Swimmer-v5",
    "InvertedPendulum-v5",
    "Humanoid-v5",
];
const ROUNDS: usize = 7;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

struct Case {
    state: Vec<f64>,
    actions: Vec<Vec<f32>>,
}

fn case(id: &str) -> Case {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("testdata/mujoco")
        .join(id);
    let qpos: Array1<f64> = read_npy(dir.join("qpos.npy")).expect("reference qpos");
    let qvel: Array1<f64> = read_npy(dir.join("qvel.npy")).expect("reference qvel");
    let actions: Array2<f32> = read_npy(dir.join("actions.npy")).expect("reference actions");
    Case {
        state: qpos.iter().chain(qvel.iter()).copied().collect(),
        actions: actions.rows().into_iter().map(|r| r.to_vec()).collect(),
    }
}

/// Steps per second of each of `rounds` rounds (after one warm-up round).
fn rust_rates(id: &str, c: &Case, rounds: usize, steps: usize) -> Vec<f64> {
    let mut env = make(id).expect("task builds");
    let mut rates = Vec::new();
    let mut checksum = 0.0;
    for _ in 0..=rounds {
        env.reset(Some(0));
        env.set_state(&c.state).expect("reference state");
        let start = Instant::now();
        for a in &c.actions[..steps] {
            let s = env.step(a);
            checksum += s.reward;
        }
        rates.push(steps as f64 / start.elapsed().as_secs_f64());
    }
    std::hint::black_box(checksum);
    rates.split_off(1)
}

fn python_rates(id: &str, rounds: usize) -> Result<Vec<f64>, String> {
    let root = repo();
    let out = Command::new("python3")
        .arg(root.join("scripts/bench_gymnasium_step.py"))
        .args(["--task", id, "--rounds", &rounds.to_string()])
        .env("PYTHONPATH", root.join(".deps/py"))
        // MuJoCo appends its warnings to MUJOCO_LOG.TXT in the working directory.
        .current_dir(std::env::temp_dir())
        .output()
        .map_err(|e| format!("could not run python3: {e}"))?;
    if !out.status.success() {
        return Err(format!(
            "bench_gymnasium_step.py failed (run scripts/setup.sh): {}",
            String::from_utf8_lossy(&out.stderr).trim()
        ));
    }
    let text = String::from_utf8_lossy(&out.stdout);
    // {"task": ..., "steps": ..., "steps_per_s": [a, b, ...]}
    let list = text
        .split("\"steps_per_s\": [")
        .nth(1)
        .and_then(|s| s.split(']').next())
        .ok_or_else(|| format!("unexpected output: {text}"))?;
    list.split(',')
        .map(|v| v.trim().parse::<f64>().map_err(|e| format!("{v}: {e}")))
        .collect()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    }
}

fn main() {
    let bench = std::env::args().any(|a| a == "--bench");
    if !bench {
        for id in TASKS {
            let c = case(id);
            let r = rust_rates(id, &c, 1, 10);
            assert!(r.iter().all(|x| x.is_finite() && *x > 0.0));
        }
        println!("env_step: smoke run only (use `cargo bench` for timings)");
        return;
    }
    println!(
        "{:<22} {:>14} {:>14} {:>8}",
        "task", "rust steps/s", "gym steps/s", "ratio"
    );
    let mut json = Vec::new();
    for id in TASKS {
        let c = case(id);
        let py = python_rates(id, ROUNDS);
        let rust = median(rust_rates(id, &c, ROUNDS, c.actions.len()));
        match py {
            Ok(py) => {
                let py = median(py);
                println!("{id:<22} {rust:>14.0} {py:>14.0} {:>7.2}x", rust / py);
                json.push(format!(
                    "{{\"task\": \"{id}\", \"rust_steps_per_s\": {rust:.1}, \
                     \"gymnasium_steps_per_s\": {py:.1}, \"ratio\": {:.3}}}",
                    rust / py
                ));
            }
            Err(e) => {
                println!("{id:<22} {rust:>14.0} {:>14} {:>8}", "-", "-");
                eprintln!("  {id}: no Gymnasium timing: {e}");
                json.push(format!(
                    "{{\"task\": \"{id}\", \"rust_steps_per_s\": {rust:.1}}}"
                ));
            }
        }
    }
    let target = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo().join("target"));
    let path = target.join("env_step.json");
    match std::fs::write(&path, format!("[\n  {}\n]\n", json.join(",\n  "))) {
        Ok(()) => println!("written: {}", path.display()),
        Err(e) => eprintln!("could not write {}: {e}", path.display()),
    }
}
