//! `loop-rl dataset make` and `loop-rl dataset info` end to end on Pendulum-v1 with a short SAC
//! run: every kind written with its metadata, medium-expert the medium and expert rows,
//! medium-replay the SAC run's first transitions, a second call reusing the SAC run and writing
//! the same files, and bad input as one-line errors.

use std::path::Path;
use std::process::{Command, Output};

use loop_rl::data::Dataset;

fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_loop-rl"))
        .args(args)
        .output()
        .expect("loop-rl runs")
}

/// `dataset make` with a short SAC run; `extra` flags replace the defaults of the same name.
fn make(out: &Path, extra: &[&str]) -> Output {
    let defaults: [(&str, &str); 5] = [
        ("--sac-steps", "3000"),
        ("--eval-every", "500"),
        ("--size", "500"),
        ("--reference-episodes", "2"),
        ("--env", "Pendulum-v1"),
    ];
    let mut args = vec!["dataset", "make", "--out", out.to_str().unwrap()];
    for (flag, value) in defaults {
        if !extra.contains(&flag) {
            args.extend([flag, value]);
        }
    }
    args.extend([
        "--set",
        "run.threads=1",
        "--set",
        "run.eval_episodes=2",
        "--set",
        "sac.start_steps=500",
    ]);
    args.extend_from_slice(extra);
    run(&args)
}

#[test]
fn dataset_make_writes_every_kind_the_d4rl_way() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("pendulum");
    let first = make(&out, &[]);
    let stderr = String::from_utf8_lossy(&first.stderr);
    assert!(first.status.success(), "{stderr}");
    let read = |kind: &str| Dataset::read(&out.join(format!("pendulum-{kind}-v1.hdf5"))).unwrap();
    let random = read("random");
    let medium = read("medium");
    let replay = read("medium-replay");
    let expert = read("expert");
    let mixed = read("medium-expert");

    for (kind, d) in [
        ("random", &random),
        ("medium", &medium),
        ("medium-replay", &replay),
        ("expert", &expert),
        ("medium-expert", &mixed),
    ] {
        let m = &d.meta;
        assert_eq!(m.env_id.as_deref(), Some("Pendulum-v1"), "{kind}");
        assert_eq!(m.kind.as_deref(), Some(kind));
        assert_eq!(m.seed, Some(0));
        assert_eq!(m.size, Some(500));
        let (lo, hi) = (m.ref_min_score.unwrap(), m.ref_max_score.unwrap());
        assert!(lo < hi, "{kind}: random {lo} must be below expert {hi}");
        assert!(d.actions.iter().all(|a| (-2.0..=2.0).contains(a)), "{kind}");
        assert!(d.next_observations.is_some(), "{kind}");
    }
    // Random, medium and expert hold --size rows of 200-step Pendulum episodes.
    for d in [&random, &medium, &expert] {
        assert_eq!(d.len(), 500);
        let info = d.info();
        assert_eq!((info.timeouts, info.terminals), (2, 0));
        assert_eq!(info.episode_len_max, 200);
    }
    // The medium policy comes from an earlier (or the same) snapshot than the expert.
    let steps = &medium.meta.policy_steps;
    assert!(steps["medium"] <= steps["expert"], "{steps:?}");
    assert!(steps["expert"] % 500 == 0 && steps["expert"] <= 3000);
    // medium-expert: the medium rows, then the expert rows.
    assert_eq!(mixed.len(), 1000);
    assert_eq!(mixed.observations[..500 * 3], medium.observations[..]);
    assert_eq!(mixed.actions[500..], expert.actions[..]);
    // medium-replay: SAC's transitions up to the medium policy's step, in the order played;
    // the first sac.start_steps of them are uniform random, each row continues the previous one.
    assert_eq!(replay.len(), steps["medium"]);
    let next = replay.next_observations.as_ref().unwrap();
    for i in 0..replay.len() - 1 {
        if !replay.timeouts[i] && !replay.terminals[i] {
            assert_eq!(
                next[i * 3..i * 3 + 3],
                replay.observations[(i + 1) * 3..(i + 2) * 3]
            );
        }
    }
    // The SAC run is a normal run directory with policy snapshots.
    let source = out.join("sac-source-seed0");
    assert!(source.join("metrics.csv").exists());
    assert!(source.join("policies/step-000003000").is_dir());

    // `dataset info` prints the reference scores and the normalised return.
    let info = run(&[
        "dataset",
        "info",
        out.join("pendulum-medium-v1.hdf5").to_str().unwrap(),
    ]);
    let text = String::from_utf8_lossy(&info.stdout);
    assert!(
        info.status.success(),
        "{}",
        String::from_utf8_lossy(&info.stderr)
    );
    for needle in [
        "Pendulum-v1",
        "medium",
        "rows:         500",
        "normalised:",
        "references:",
    ] {
        assert!(text.contains(needle), "`{needle}` not in:\n{text}");
    }
    let json = run(&[
        "dataset",
        "info",
        "--json",
        out.join("pendulum-random-v1.hdf5").to_str().unwrap(),
    ]);
    let v: serde_json::Value = serde_json::from_slice(&json.stdout).unwrap();
    assert_eq!(v["info"]["rows"], 500);
    assert_eq!(v["meta"]["kind"], "random");

    // A second call reuses the finished SAC run and writes the same data.
    let metrics_before = std::fs::read(source.join("metrics.csv")).unwrap();
    let second = make(&out, &["--kind", "medium,random", "--format", "npz"]);
    assert!(
        second.status.success(),
        "{}",
        String::from_utf8_lossy(&second.stderr)
    );
    assert!(!String::from_utf8_lossy(&second.stderr).contains("training the SAC source run"));
    assert_eq!(
        std::fs::read(source.join("metrics.csv")).unwrap(),
        metrics_before
    );
    let again = Dataset::read(&out.join("pendulum-medium-v1.npz")).unwrap();
    assert_eq!(again, medium);
    let again = Dataset::read(&out.join("pendulum-random-v1.npz")).unwrap();
    assert_eq!(again, random);
}

#[test]
fn dataset_bad_inputs_are_one_line_errors() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x");
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["--kind", "meduim"], "unknown dataset kind `meduim`"),
        (vec!["--format", "csv"], "--format `csv`"),
        (vec!["--medium-fraction", "1.5"], "--medium-fraction"),
        (vec!["--size", "0"], "--size"),
    ];
    for (extra, needle) in cases {
        let o = make(&out, &extra);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
        assert!(
            stderr.trim().lines().count() == 1 && stderr.contains(needle),
            "{stderr}"
        );
    }
    assert!(!out.exists(), "nothing is written on bad input");
    let o = make(&out, &["--env", "NoSuchTask-v0"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(!String::from_utf8_lossy(&o.stderr).contains("panicked"));
    // A --source (here the default one under --out) that is not a SAC run on this task.
    let other = dir.path().join("other");
    let source = other.join("sac-source-seed0");
    let o = run(&[
        "train",
        "--algo",
        "random",
        "--env",
        "Pendulum-v1",
        "--steps",
        "10",
        "--out",
        source.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = make(&other, &["--kind", "medium"]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("is a random run on Pendulum-v1, not a SAC run"),
        "{stderr}"
    );
    let missing = dir.path().join("missing.hdf5");
    let o = run(&["dataset", "info", missing.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("does not exist"), "{stderr}");
}
