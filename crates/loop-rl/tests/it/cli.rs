//! The `loop-rl` binary end to end: env list, rollout against Gymnasium's reference data, training
//! runs and their determinism, and every bad-input path (one-line errors, no panics).

use crate::common;

use std::path::{Path, PathBuf};

use crate::common::seeded_metrics;
use std::process::{Command, Output};

use ndarray::{Array1, Array2, array};
use ndarray_npy::{NpzReader, read_npy, write_npy};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_loop-rl"))
}

fn run(args: &[&str]) -> Output {
    bin().args(args).output().expect("loop-rl runs")
}

/// Asserts a clean user-input failure: exit code 2, one `error:` line mentioning `needle`.
fn assert_user_error(out: &Output, needle: &str) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "stderr: {stderr}");
    assert!(!stderr.contains("panicked"), "panic: {stderr}");
    let lines: Vec<&str> = stderr
        .lines()
        .filter(|l| !l.starts_with("MuJoCo WARNING"))
        .collect();
    assert_eq!(lines.len(), 1, "expected one line, got: {stderr}");
    assert!(lines[0].starts_with("error: "), "{stderr}");
    assert!(lines[0].contains(needle), "`{needle}` not in: {stderr}");
}

fn native_ref(id: &str, file: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../loop-envs/testdata/native")
        .join(id)
        .join(file)
}

#[test]
fn env_list_shows_native_tasks() {
    let out = run(&["env", "list"]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    let pendulum = text.lines().find(|l| l.starts_with("Pendulum-v1")).unwrap();
    let cols: Vec<&str> = pendulum.split_whitespace().collect();
    assert_eq!(cols, ["Pendulum-v1", "3", "1", "[-2,", "2]^1", "200"]);
    let car = text
        .lines()
        .find(|l| l.starts_with("MountainCarContinuous-v0"))
        .unwrap();
    assert!(car.ends_with("999"));
}

#[test]
fn rollout_reproduces_gymnasium_reference() {
    let dir = tempfile::tempdir().unwrap();
    let out_path = dir.path().join("out.npz");
    let id = "MountainCarContinuous-v0";
    let out = run(&[
        "env",
        "rollout",
        "--env",
        id,
        "--init-state",
        native_ref(id, "case2_state.npy").to_str().unwrap(),
        "--actions",
        native_ref(id, "case2_actions.npy").to_str().unwrap(),
        "--out",
        out_path.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut npz = NpzReader::new(std::fs::File::open(&out_path).unwrap()).unwrap();
    let obs: Array2<f64> = npz.by_name("obs").unwrap();
    let reward: Array1<f64> = npz.by_name("reward").unwrap();
    let terminated: Array1<bool> = npz.by_name("terminated").unwrap();
    let truncated: Array1<bool> = npz.by_name("truncated").unwrap();
    let obs_ref: Array2<f64> = read_npy(native_ref(id, "case2_obs.npy")).unwrap();
    let reward_ref: Array1<f64> = read_npy(native_ref(id, "case2_reward.npy")).unwrap();
    let term_ref: Array1<bool> = read_npy(native_ref(id, "case2_terminated.npy")).unwrap();
    let trunc_ref: Array1<bool> = read_npy(native_ref(id, "case2_truncated.npy")).unwrap();
    assert_eq!(obs.dim(), (1011, 2));
    // Bit-exact: MountainCarContinuous emulates numpy's promotion rules.
    assert_eq!(obs, obs_ref);
    assert_eq!(reward, reward_ref);
    assert_eq!(terminated, term_ref);
    assert_eq!(truncated, trunc_ref);
    assert!(terminated.iter().any(|t| *t) && truncated.iter().any(|t| *t));
}

struct RolloutFiles {
    _dir: tempfile::TempDir,
    state: PathBuf,
    actions: PathBuf,
    out: PathBuf,
}

fn rollout_files(state: impl FnOnce(&Path), actions: impl FnOnce(&Path)) -> RolloutFiles {
    let dir = tempfile::tempdir().unwrap();
    let files = RolloutFiles {
        state: dir.path().join("state.npy"),
        actions: dir.path().join("actions.npy"),
        out: dir.path().join("out.npz"),
        _dir: dir,
    };
    state(&files.state);
    actions(&files.actions);
    files
}

fn rollout_cmd(env: &str, f: &RolloutFiles) -> Output {
    run(&[
        "env",
        "rollout",
        "--env",
        env,
        "--init-state",
        f.state.to_str().unwrap(),
        "--actions",
        f.actions.to_str().unwrap(),
        "--out",
        f.out.to_str().unwrap(),
    ])
}

fn good_state(p: &Path) {
    write_npy(p, &array![0.1f64, 0.0]).unwrap();
}
fn good_actions(p: &Path) {
    write_npy(p, &Array2::<f32>::zeros((5, 1))).unwrap();
}

#[test]
fn rollout_bad_inputs_are_one_line_errors() {
    let f = rollout_files(good_state, good_actions);
    assert!(rollout_cmd("Pendulum-v1", &f).status.success());
    assert_user_error(
        &rollout_cmd("Pendulum-v9", &f),
        "unknown environment id `Pendulum-v9`",
    );

    let f = rollout_files(|_| {}, good_actions);
    assert_user_error(&rollout_cmd("Pendulum-v1", &f), "cannot open");

    let f = rollout_files(
        |p| write_npy(p, &array![0.1f32, 0.0]).unwrap(),
        good_actions,
    );
    assert_user_error(&rollout_cmd("Pendulum-v1", &f), "expected dtype float64");

    let f = rollout_files(
        |p| write_npy(p, &array![0.1f64, 0.0, 3.0]).unwrap(),
        good_actions,
    );
    assert_user_error(&rollout_cmd("Pendulum-v1", &f), "must have 2 values, got 3");

    let f = rollout_files(
        |p| write_npy(p, &array![[0.1f64, 0.0]]).unwrap(),
        good_actions,
    );
    assert_user_error(&rollout_cmd("Pendulum-v1", &f), "expected a 1-D array");

    let f = rollout_files(good_state, |p| {
        write_npy(p, &Array2::<f64>::zeros((5, 1))).unwrap()
    });
    assert_user_error(&rollout_cmd("Pendulum-v1", &f), "expected dtype float32");

    let f = rollout_files(good_state, |p| {
        write_npy(p, &Array2::<f32>::zeros((5, 3))).unwrap()
    });
    assert_user_error(&rollout_cmd("Pendulum-v1", &f), "actions have 3 columns");

    let f = rollout_files(good_state, |p| {
        write_npy(p, &Array1::<f32>::zeros(5)).unwrap()
    });
    assert_user_error(&rollout_cmd("Pendulum-v1", &f), "expected a 2-D array");

    let f = rollout_files(good_state, |p| std::fs::write(p, b"not numpy").unwrap());
    assert_user_error(&rollout_cmd("Pendulum-v1", &f), "not a readable .npy file");
}

#[test]
fn a_mujoco_warning_prints_once_per_run() {
    // half_cheetah.xml's deprecated `settotalmass` warns at every load of the model, and a run
    // loads it for each environment it makes (training, evaluation): the CLI prints it once.
    let tmp = tempfile::tempdir().unwrap();
    let out = train(
        &tmp.path().join("run"),
        &[
            "--algo",
            "sac",
            "--env",
            "HalfCheetah-v5",
            "--steps",
            "200",
            "--set",
            "run.eval_every=100",
            "--set",
            "run.eval_episodes=1",
            "--set",
            "run.threads=1",
        ],
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let warnings: Vec<&str> = stderr
        .lines()
        .filter(|l| l.contains("settotalmass"))
        .collect();
    assert_eq!(warnings.len(), 1, "{stderr}");
    assert!(warnings[0].starts_with("MuJoCo WARNING: "), "{stderr}");
}

fn train(dir: &Path, extra: &[&str]) -> Output {
    let mut args = vec!["train", "--out", dir.to_str().unwrap()];
    args.extend_from_slice(extra);
    run(&args)
}

#[test]
fn train_writes_a_complete_run_directory() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    let out = train(
        &dir,
        &[
            "--steps",
            "2500",
            "--set",
            "run.eval_every=1000",
            "--set",
            "run.eval_episodes=2",
        ],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8(out.stdout).unwrap();
    assert!(stdout.contains("metrics.csv"), "{stdout}");
    for f in ["config.toml", "metrics.csv", "metrics.jsonl", "train.log"] {
        assert!(dir.join(f).is_file(), "{f} missing");
    }
    assert!(dir.join("checkpoints").is_dir());
    let csv = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
    let mut lines = csv.lines();
    assert!(
        lines
            .next()
            .unwrap()
            .starts_with("step,eval_return,eval_return_std,wall_s,")
    );
    let steps: Vec<&str> = lines.map(|l| l.split(',').next().unwrap()).collect();
    assert_eq!(
        steps,
        ["1000", "2000", "2500"],
        "evaluations every 1000 steps and at the end"
    );
    assert_eq!(
        std::fs::read_to_string(dir.join("metrics.jsonl"))
            .unwrap()
            .lines()
            .count(),
        3
    );
    // The resolved config is a valid config that reproduces the run.
    let config = std::fs::read_to_string(dir.join("config.toml")).unwrap();
    let parsed = loop_rl::ConfigBuilder::new()
        .toml_str(&config)
        .unwrap()
        .build()
        .unwrap();
    assert_eq!(parsed.run.steps, 2500);
    assert_eq!(parsed.run.eval_episodes, 2);
    assert_eq!(parsed.env.id, "Pendulum-v1");
    // Results are never overwritten.
    assert_user_error(&train(&dir, &["--steps", "10"]), "already holds a run");
}

#[test]
fn same_seed_same_metrics() {
    let tmp = tempfile::tempdir().unwrap();
    let args = [
        "--env",
        "MountainCarContinuous-v0",
        "--steps",
        "3000",
        "--set",
        "run.eval_every=1500",
        "--set",
        "run.eval_episodes=2",
    ];
    let mut a = args.to_vec();
    a.extend(["--seed", "3"]);
    let mut c = args.to_vec();
    c.extend(["--seed", "4"]);
    for (name, extra) in [("a", &a), ("b", &a), ("c", &c)] {
        assert!(train(&tmp.path().join(name), extra).status.success());
    }
    let (ra, rb, rc) = (
        seeded_metrics(&tmp.path().join("a")),
        seeded_metrics(&tmp.path().join("b")),
        seeded_metrics(&tmp.path().join("c")),
    );
    assert_eq!(ra.len(), 2);
    assert_eq!(ra, rb, "same seed must give identical metrics");
    assert_ne!(ra, rc, "another seed must give other metrics");
}

#[test]
fn train_bad_inputs_are_one_line_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path().join("r");
    assert_user_error(
        &train(&d, &["--set", "planner.horizn=4"]),
        "unknown config key `planner.horizn`; did you mean `planner.horizon`?",
    );
    assert_user_error(
        &train(&d, &["--set", "plannr.horizon=4"]),
        "did you mean `planner",
    );
    assert_user_error(
        &train(&d, &["--set", "planner.horizon"]),
        "is not of the form section.key=value",
    );
    assert_user_error(
        &train(&d, &["--set", "planner.horizon=abc"]),
        "`planner.horizon` expects an integer, got a string",
    );
    // H = 0 is appendix B.3's special case (the actor itself), no longer an error; a zero
    // population still is.
    assert_user_error(
        &train(&d, &["--set", "planner.population=0"]),
        "planner.population must be at least 1",
    );
    assert_user_error(
        &train(&d, &["--set", "planner.terminal_q=max"]),
        "unknown variant `max`",
    );
    assert_user_error(
        &train(&d, &["--preset", "cheetah"]),
        "unknown preset `cheetah`; known presets: pendulum",
    );
    assert_user_error(
        &train(&d, &["--config", "/nonexistent/x.toml"]),
        "cannot read config file /nonexistent/x.toml",
    );
    let bad = tmp.path().join("bad.toml");
    std::fs::write(&bad, "[model]\nensmble_size = 5\n").unwrap();
    assert_user_error(
        &train(&d, &["--config", bad.to_str().unwrap()]),
        "unknown config key `model.ensmble_size`; did you mean `model.ensemble_size`?",
    );
    std::fs::write(&bad, "[model\n").unwrap();
    assert_user_error(
        &train(&d, &["--config", bad.to_str().unwrap()]),
        bad.to_str().unwrap(),
    );
    assert_user_error(
        &train(&d, &["--algo", "ppo"]),
        "run.algo = `ppo` is not an algorithm",
    );
    assert_user_error(
        &train(&d, &["--env", "Pendulum-v0"]),
        "unknown environment id `Pendulum-v0`",
    );
    assert!(!d.exists(), "a failed start writes nothing");
}

#[test]
fn config_layers_apply_in_order() {
    let tmp = tempfile::tempdir().unwrap();
    let file = tmp.path().join("c.toml");
    std::fs::write(
        &file,
        "[run]\nsteps = 777\neval_every = 7\n[planner]\ntemperature = 2\n",
    )
    .unwrap();
    let out = run(&[
        "config",
        "show",
        "--preset",
        "halfcheetah",
        "--config",
        file.to_str().unwrap(),
        "--set",
        "run.eval_every=9",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let c = loop_rl::ConfigBuilder::new()
        .toml_str(&String::from_utf8(out.stdout).unwrap())
        .unwrap()
        .build()
        .unwrap();
    assert_eq!(c.env.id, "HalfCheetah-v5", "from the preset");
    assert_eq!(c.run.steps, 777, "the file overrides the preset");
    assert_eq!(c.run.eval_every, 9, "--set overrides the file");
    assert_eq!(
        c.planner.temperature, 2.0,
        "integers are accepted for floats"
    );
    assert_eq!(c.planner.horizon, 3, "untouched keys keep the spec default");
}

#[test]
fn eval_and_resume_from_the_cli() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    let d = dir.to_str().unwrap();
    assert!(
        train(
            &dir,
            &[
                "--steps",
                "600",
                "--set",
                "run.eval_every=300",
                "--set",
                "run.eval_episodes=1"
            ]
        )
        .status
        .success()
    );
    let out = run(&["eval", "--run", d, "--episodes", "3"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.contains("at step 600") && text.contains("over 3 episodes"),
        "{text}"
    );
    assert_eq!(
        text.lines()
            .filter(|l| l.trim_start().starts_with("episode"))
            .count(),
        3
    );

    // A finished run needs a larger total; then it continues and appends rows.
    assert_user_error(&run(&["train", "--resume", d]), "already reached 600 steps");
    let out = run(&["train", "--resume", d, "--steps", "900"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let csv = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
    let steps: Vec<&str> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap())
        .collect();
    assert_eq!(steps, ["300", "600", "900"]);

    let empty = tmp.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    assert_user_error(
        &run(&["train", "--resume", empty.to_str().unwrap()]),
        "is not a loop-rl run directory",
    );
    assert_user_error(
        &run(&["eval", "--run", empty.to_str().unwrap()]),
        "is not a loop-rl run directory",
    );
    assert_user_error(
        &run(&["eval", "--run", d, "--episodes", "0"]),
        "--episodes must be at least 1",
    );
    let out = run(&["train", "--resume", d, "--env", "Pendulum-v1"]);
    assert_eq!(
        out.status.code(),
        Some(2),
        "--resume takes the run's own config"
    );
}

#[test]
fn report_averages_runs_over_seeds() {
    let tmp = tempfile::tempdir().unwrap();
    for seed in ["0", "1"] {
        let dir = tmp.path().join("runs").join(seed);
        let out = train(
            &dir,
            &[
                "--steps",
                "400",
                "--seed",
                seed,
                "--set",
                "run.eval_every=200",
                "--set",
                "run.eval_episodes=1",
            ],
        );
        assert!(out.status.success());
    }
    let report = tmp.path().join("report");
    let out = run(&[
        "report",
        tmp.path().join("runs").to_str().unwrap(),
        "--out",
        report.to_str().unwrap(),
        "--at",
        "200,400",
        "--reach",
        "Pendulum-v1=-100000",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let md = std::fs::read_to_string(report.join("returns.md")).unwrap();
    // One group (random on Pendulum-v1) with both seeds; any return clears −100000 at once.
    assert!(md.contains("| random | 0 1 |"), "{md}");
    assert!(md.contains("200; 200, 200 |"), "{md}");
    let csv = std::fs::read_to_string(report.join("returns.csv")).unwrap();
    assert_eq!(csv.lines().count(), 3, "{csv}");
    for f in ["Pendulum-v1.svg", "Pendulum-v1.png"] {
        assert!(report.join(f).is_file(), "{f}");
    }
    assert_user_error(
        &run(&["report", tmp.path().join("none").to_str().unwrap()]),
        "not a directory",
    );
    assert_user_error(&run(&["report", report.to_str().unwrap()]), "no runs");
    assert_user_error(
        &run(&[
            "report",
            tmp.path().join("runs").to_str().unwrap(),
            "--reach",
            "Pendulum-v1=high",
        ]),
        "--reach Pendulum-v1=high",
    );
    assert_user_error(
        &run(&[
            "report",
            tmp.path().join("runs").to_str().unwrap(),
            "--metric",
            "eval_retrun",
        ]),
        "no column `eval_retrun`",
    );
    // A metric only some runs have: the others are left out with a warning.
    let csv = tmp.path().join("runs/1/metrics.csv");
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    let mut patched = format!("{},only_here\n", lines.next().unwrap());
    for l in lines {
        patched.push_str(&format!("{l},1.5\n"));
    }
    std::fs::write(&csv, patched).unwrap();
    let out = run(&[
        "report",
        tmp.path().join("runs").to_str().unwrap(),
        "--out",
        report.to_str().unwrap(),
        "--metric",
        "only_here",
    ]);
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("leaving that run out"));
    let md = std::fs::read_to_string(report.join("returns.md")).unwrap();
    assert!(md.contains("| random | 1 | 1.5 ± 0.0 @ 400 |"), "{md}");
}

#[test]
fn loop_sac_eval_reproduces_the_last_evaluation() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    let d = dir.to_str().unwrap();
    let small = [
        "--algo",
        "loop-sac",
        "--steps",
        "400",
        "--set",
        "run.eval_every=200",
        "--set",
        "run.eval_episodes=1",
        "--set",
        "sac.start_steps=150",
        "--set",
        "sac.actor_hidden=[32, 32]",
        "--set",
        "sac.critic_hidden=[32, 32]",
        "--set",
        "sac.batch_size=32",
        "--set",
        "model.ensemble_size=3",
        "--set",
        "model.elites=2",
        "--set",
        "model.hidden=[32, 32]",
        "--set",
        "model.weight_decay=[0.0, 0.0, 0.0]",
        "--set",
        "model.max_epochs=3",
        "--set",
        "model.train_every=100",
        "--set",
        "planner.population=16",
        "--set",
        "planner.particles=2",
    ];
    let out = train(&dir, &small);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rows = common::metrics(&dir);
    let last = rows.last().unwrap();
    let out = run(&["eval", "--run", d]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.contains(&format!("return {:.2} ±", last["eval_return"])),
        "{text}\nlast row: {last:?}"
    );
    assert!(
        text.contains(&format!(
            "eval_actor_return: {:.2} ±",
            last["eval_actor_return"]
        )),
        "{text}"
    );
}
