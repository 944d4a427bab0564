//! CRR through `loop-rl train --algo crr --dataset FILE`: it learns a policy far better than the
//! random behaviour from an expert dataset made by `loop-rl dataset make`, an interrupted run
//! resumes to the uninterrupted run's metrics, and bad input is a one-line error.

mod common;

use std::path::Path;
use std::process::{Command, Output};

use common::{metrics, seeded_metrics};

fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_loop-rl"))
        .args(args)
        .output()
        .expect("loop-rl runs")
}

fn ok(out: &Output) {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Random and expert Pendulum datasets from a 5000-step SAC run (SAC reaches about −150 there).
fn make_datasets(dir: &Path) {
    ok(&run(&[
        "dataset",
        "make",
        "--env",
        "Pendulum-v1",
        "--kind",
        "random,expert",
        "--sac-steps",
        "5000",
        "--eval-every",
        "1000",
        "--size",
        "4000",
        "--reference-episodes",
        "3",
        "--out",
        dir.to_str().unwrap(),
        "--set",
        "run.threads=1",
        "--set",
        "run.eval_episodes=3",
    ]));
}

fn train_crr(dataset: &Path, out: &Path, steps: &str, extra: &[&str]) -> Output {
    let mut args = vec![
        "train",
        "--algo",
        "crr",
        "--dataset",
        dataset.to_str().unwrap(),
        "--steps",
        steps,
        "--out",
        out.to_str().unwrap(),
        "--set",
        "run.threads=1",
        "--set",
        "run.eval_episodes=3",
    ];
    args.extend_from_slice(extra);
    run(&args)
}

#[test]
fn crr_learns_from_an_expert_dataset_and_resumes_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    make_datasets(&data);
    let expert = data.join("pendulum-expert-v1.hdf5");
    let info = loop_rl::data::Dataset::read(&expert).unwrap();
    let (random_ref, expert_ref) = (
        info.meta.ref_min_score.unwrap(),
        info.meta.ref_max_score.unwrap(),
    );
    assert!(
        expert_ref > random_ref + 500.0,
        "the SAC expert ({expert_ref}) must be good for this test"
    );

    // The task comes from the dataset; evaluations every 1000 gradient steps.
    let full = dir.path().join("full");
    ok(&train_crr(
        &expert,
        &full,
        "3000",
        &[
            "--set",
            "run.eval_every=1000",
            "--set",
            "run.checkpoint_every=1000",
        ],
    ));
    let rows = metrics(&full);
    assert_eq!(rows.len(), 3);
    let last = rows.last().unwrap();
    let ret = last["eval_return"];
    // Far above the random policy, most of the way to the expert.
    assert!(
        ret > random_ref + 0.6 * (expert_ref - random_ref),
        "CRR {ret}, random {random_ref}, expert {expert_ref}"
    );
    let score = last["eval_score"];
    assert!((score - 100.0 * (ret - random_ref) / (expert_ref - random_ref)).abs() < 1e-6);
    for col in [
        "q_loss",
        "pi_loss",
        "weight_mean",
        "advantage_positive",
        "updates",
    ] {
        assert!(last.contains_key(col), "{col} missing");
    }
    assert_eq!(last["updates"], 3000.0);

    // 2000 steps, then resume to 3000: the same metrics as the uninterrupted run.
    let cut = dir.path().join("cut");
    ok(&train_crr(
        &expert,
        &cut,
        "2000",
        &[
            "--set",
            "run.eval_every=1000",
            "--set",
            "run.checkpoint_every=1000",
        ],
    ));
    ok(&run(&[
        "train",
        "--resume",
        cut.to_str().unwrap(),
        "--steps",
        "3000",
    ]));
    assert_eq!(seeded_metrics(&cut), seeded_metrics(&full));

    // `eval` of the run's checkpoint reproduces its last evaluation.
    let out = run(&["eval", "--run", full.to_str().unwrap()]);
    ok(&out);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains(&format!("return {ret:.2}")),
        "{text} vs {ret}"
    );

    // Bad input: a dataset of another task, and crr without a dataset.
    let o = train_crr(
        &expert,
        &dir.path().join("x"),
        "10",
        &["--env", "MountainCarContinuous-v0"],
    );
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("obs/action dims 3/1") && stderr.contains("2/1"),
        "{stderr}"
    );
    let o = run(&[
        "train",
        "--algo",
        "crr",
        "--env",
        "Pendulum-v1",
        "--out",
        dir.path().join("y").to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("--dataset"), "{stderr}");
    assert!(!dir.path().join("x").exists() && !dir.path().join("y").exists());
}
