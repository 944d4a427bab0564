//! Issue 21, principle 5: a command never destroys a good file. `model fit --out` refuses an
//! existing model directory unless `--force`, and then replaces it whole only once the new one is
//! written; `env rollout --out` replaces its `.npz` only with a complete one. A full disk is
//! simulated with a file-size limit (RLIMIT_FSIZE, SIGXFSZ ignored: a write past it fails with
//! EFBIG, as on a full disk).

use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Command, Output};

use ndarray::{Array1, Array2};

use crate::common::model as model_common;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_loop-rl"))
}

/// Runs the binary with writes limited to files of at most `limit` bytes.
fn run_limited(args: &[&str], limit: u64) -> Output {
    let mut cmd = bin();
    cmd.args(args);
    // SAFETY: only async-signal-safe calls between fork and exec.
    unsafe {
        cmd.pre_exec(move || {
            let lim = libc::rlimit {
                rlim_cur: limit,
                rlim_max: limit,
            };
            if libc::setrlimit(libc::RLIMIT_FSIZE, &lim) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
            Ok(())
        });
    }
    cmd.output().expect("loop-rl runs")
}

fn run(args: &[&str]) -> Output {
    bin().args(args).output().expect("loop-rl runs")
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Exit status 2 with one `error:` line holding `needle`.
fn assert_one_error(out: &Output, needle: &str) {
    let text = stderr(out);
    assert_eq!(out.status.code(), Some(2), "{text}");
    // `model fit`'s progress lines (it fails after training when the disk is full) aside.
    let lines: Vec<&str> = text
        .lines()
        .filter(|l| !l.contains(" WARN ") && !l.starts_with("model fit: "))
        .collect();
    assert!(
        lines.len() == 1 && lines[0].starts_with("error: ") && lines[0].contains(needle),
        "expected one error line with `{needle}`: {text}"
    );
}

/// Every file under `dir` with its bytes, sorted by path.
fn snapshot(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            out.extend(snapshot(&path));
        } else {
            out.push((path.display().to_string(), std::fs::read(&path).unwrap()));
        }
    }
    out.sort();
    out
}

fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

const SMALL_MODEL: [&str; 12] = [
    "--set",
    "model.ensemble_size=3",
    "--set",
    "model.elites=2",
    "--set",
    "model.hidden=[32, 32]",
    "--set",
    "model.weight_decay=[2.5e-5, 5e-5, 1e-4]",
    "--set",
    "model.max_epochs=3",
    "--set",
    "run.threads=1",
];

fn fit(data: &Path, out: &Path, extra: &[&str]) -> Vec<String> {
    let mut args: Vec<String> = ["model", "fit", "--data"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    args.push(data.display().to_string());
    args.push("--out".into());
    args.push(out.display().to_string());
    args.extend(SMALL_MODEL.iter().map(|s| s.to_string()));
    args.extend(extra.iter().map(|s| s.to_string()));
    args
}

fn refs(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

#[test]
fn model_fit_refuses_an_existing_model_and_replaces_it_whole_with_force() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data.npz");
    model_common::random_transitions("Pendulum-v1", 400, 3)
        .write(&data)
        .unwrap();
    let out = dir.path().join("model");
    let first = run(&refs(&fit(&data, &out, &["--seed", "1"])));
    assert!(first.status.success(), "{}", stderr(&first));
    let good = snapshot(&out);
    assert!(good.iter().any(|(p, _)| p.ends_with("model.json")));

    // Again without --force: refused before training, the model untouched.
    let again = run(&refs(&fit(&data, &out, &["--seed", "2"])));
    assert_one_error(&again, "already holds a model; pass --force");
    assert_eq!(snapshot(&out), good);

    // A full disk while writing the new model (--force): the old one stays whole.
    let full = run_limited(&refs(&fit(&data, &out, &["--seed", "2", "--force"])), 4096);
    assert_one_error(&full, "File too large");
    assert_eq!(
        snapshot(&out),
        good,
        "the old model survives a failed write"
    );
    assert_eq!(
        names(dir.path()),
        ["data.npz", "model"],
        "no temporary left"
    );
    loop_rl::model::DynamicsModel::load(&out).unwrap();

    // With --force and room: replaced as a whole by the new model (another seed).
    let forced = run(&refs(&fit(&data, &out, &["--seed", "2", "--force"])));
    assert!(forced.status.success(), "{}", stderr(&forced));
    let new = snapshot(&out);
    assert_ne!(new, good);
    assert_eq!(
        new.iter().map(|(p, _)| p.clone()).collect::<Vec<_>>(),
        good.iter().map(|(p, _)| p.clone()).collect::<Vec<_>>()
    );
    assert_eq!(names(dir.path()), ["data.npz", "model"]);

    // --force never replaces a directory that is not a model, nor a file.
    let other = dir.path().join("project");
    std::fs::create_dir(&other).unwrap();
    std::fs::write(other.join("notes.txt"), "keep").unwrap();
    let o = run(&refs(&fit(&data, &other, &["--force"])));
    assert_one_error(&o, "not a model directory");
    assert_eq!(std::fs::read(other.join("notes.txt")).unwrap(), b"keep");
    let o = run(&refs(&fit(&data, &data, &["--force"])));
    assert_one_error(&o, "is a file, not a model directory");
    // An empty directory is fine.
    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    let o = run(&refs(&fit(&data, &empty, &[])));
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn env_rollout_keeps_the_previous_output_when_the_write_fails() {
    let dir = tempfile::tempdir().unwrap();
    let state = dir.path().join("state.npy");
    ndarray_npy::write_npy(&state, &Array1::from(vec![0.1f64, 0.0])).unwrap();
    let short = dir.path().join("short.npy");
    ndarray_npy::write_npy(&short, &Array2::<f32>::zeros((5, 1))).unwrap();
    let long = dir.path().join("long.npy");
    ndarray_npy::write_npy(&long, &Array2::<f32>::from_elem((2000, 1), 0.3)).unwrap();
    let out = dir.path().join("out.npz");
    let args = |actions: &Path| -> Vec<String> {
        [
            "env",
            "rollout",
            "--env",
            "Pendulum-v1",
            "--init-state",
            state.to_str().unwrap(),
            "--actions",
            actions.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]
        .map(String::from)
        .to_vec()
    };
    let o = run(&refs(&args(&short)));
    assert!(o.status.success(), "{}", stderr(&o));
    let good = std::fs::read(&out).unwrap();
    // 2000 steps need ~64 kB: a disk that holds only 8 kB more.
    let o = run_limited(&refs(&args(&long)), 8192);
    assert_one_error(&o, "out.npz");
    assert_eq!(std::fs::read(&out).unwrap(), good, "the good .npz survives");
    assert_eq!(
        names(dir.path()),
        ["long.npy", "out.npz", "short.npy", "state.npy"],
        "no temporary left"
    );
    // Non-finite actions are rejected at the boundary, naming the row; nothing is written.
    for (value, shown) in [(f32::NAN, "NaN"), (f32::INFINITY, "inf")] {
        let mut a = Array2::<f32>::zeros((5, 1));
        a[[3, 0]] = value;
        let bad = dir.path().join("bad.npy");
        ndarray_npy::write_npy(&bad, &a).unwrap();
        std::fs::remove_file(&out).unwrap();
        let o = run(&refs(&args(&bad)));
        assert_one_error(
            &o,
            &format!("non-finite value ({shown}) in row 3, column 0"),
        );
        assert!(!out.exists());
        std::fs::write(&out, &good).unwrap();
    }
    ndarray_npy::write_npy(&state, &Array1::from(vec![f64::NAN, 0.0])).unwrap();
    let o = run(&refs(&args(&short)));
    assert_one_error(
        &o,
        "initial state holds a non-finite value (NaN) at index 0",
    );
    assert_eq!(std::fs::read(&out).unwrap(), good);
}
