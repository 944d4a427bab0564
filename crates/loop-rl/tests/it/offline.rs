//! The offline learners through `loop-rl train --dataset FILE`, on Pendulum datasets made once by
//! `loop-rl dataset make`: CRR and PLAS learn policies far better than the random behaviour from
//! the expert's data, LOOP-CRR plans with CRR's actor and critic and logs both, interrupted runs
//! resume to the uninterrupted runs' metrics, `offline sweep` and `offline table` read the runs,
//! and bad input is a one-line error.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

use crate::common::{metrics, seeded_metrics};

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

/// The datasets, made once for every test of this file.
fn datasets() -> &'static Path {
    static DATA: OnceLock<tempfile::TempDir> = OnceLock::new();
    DATA.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        make_datasets(&dir.path().join("data"));
        dir
    })
    .path()
}

/// The expert dataset and its (random, expert) reference returns.
fn expert() -> (PathBuf, f64, f64) {
    let expert = datasets().join("data/pendulum-expert-v1.hdf5");
    let info = loop_rl::data::Dataset::read(&expert).unwrap();
    let refs = (
        info.meta.ref_min_score.unwrap(),
        info.meta.ref_max_score.unwrap(),
    );
    assert!(
        refs.1 > refs.0 + 500.0,
        "the SAC expert ({}) must be good for this test",
        refs.1
    );
    (expert, refs.0, refs.1)
}

fn train_crr(dataset: &Path, out: &Path, steps: &str, extra: &[&str]) -> Output {
    train_algo("crr", dataset, out, steps, extra)
}

fn train_algo(algo: &str, dataset: &Path, out: &Path, steps: &str, extra: &[&str]) -> Output {
    let mut args = vec![
        "train",
        "--algo",
        algo,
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
        // The ensemble fits of these tests keep the 100-epoch cap they were written with (the
        // default has none: the appendix's "till convergence" takes far longer on this data).
        "--set",
        "model.max_epochs=100",
    ];
    args.extend_from_slice(extra);
    run(&args)
}

#[test]
fn crr_learns_from_an_expert_dataset_and_resumes_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let (expert, random_ref, expert_ref) = expert();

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
    // The sweep needs a LOOP offline run.
    let o = run(&["offline", "sweep", full.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("`crr` run") && stderr.contains("loop-crr"),
        "{stderr}"
    );
}

/// A MOPO run's settings small enough for a test: 2000-row rollout rounds every 500 steps.
fn mopo_flags<'a>(extra: &[&'a str]) -> Vec<&'a str> {
    let mut v = vec![
        "--set",
        "run.eval_every=1000",
        "--set",
        "run.checkpoint_every=1000",
        "--set",
        "mopo.rollout_batch_size=2000",
        "--set",
        "mopo.rollout_every=500",
        "--set",
        "mopo.rollout_length=3",
        "--set",
        "model.max_epochs=30",
    ];
    v.extend_from_slice(extra);
    v
}

#[test]
fn mopo_penalises_model_rewards_resumes_exactly_and_has_a_table_column() {
    let dir = tempfile::tempdir().unwrap();
    let (expert, ..) = expert();
    let full = dir.path().join("full");
    ok(&train_algo(
        "mopo",
        &expert,
        &full,
        "2000",
        &mopo_flags(&["--set", "mopo.penalty=2.5"]),
    ));
    let rows = metrics(&full);
    assert_eq!(rows.len(), 2);
    for row in &rows {
        // Each stored reward is the model's minus λ·u over the same transitions, so the round's
        // means obey the same identity; u is a norm of standard deviations: positive.
        let (u, m, p) = (
            row["model_uncertainty"],
            row["model_reward_mean"],
            row["penalised_reward_mean"],
        );
        assert!(u > 0.0, "{row:?}");
        assert!(
            (p - (m - 2.5 * u)).abs() < 1e-4 * (1.0 + m.abs()),
            "{row:?}"
        );
        // Pendulum never terminates: every rollout runs its 3 steps.
        assert_eq!(row["rollout_mean_length"], 3.0);
    }
    // 4 rounds of 2000 × 3 rows; the buffer keeps 5 rounds.
    let last = rows.last().unwrap();
    assert_eq!(
        (
            last["rollout_rounds"],
            last["model_buffer_rows"],
            last["updates"]
        ),
        (4.0, 24000.0, 2000.0)
    );

    // 1000 steps, then resume to 2000: the same metrics as the uninterrupted run.
    let cut = dir.path().join("cut");
    ok(&train_algo(
        "mopo",
        &expert,
        &cut,
        "1000",
        &mopo_flags(&["--set", "mopo.penalty=2.5"]),
    ));
    ok(&run(&[
        "train",
        "--resume",
        cut.to_str().unwrap(),
        "--steps",
        "2000",
    ]));
    assert_eq!(seeded_metrics(&cut), seeded_metrics(&full));

    // Without the penalty the stored rewards are the model's.
    let plain = dir.path().join("plain");
    ok(&train_algo(
        "mopo",
        &expert,
        &plain,
        "500",
        &mopo_flags(&["--set", "mopo.penalty=0", "--set", "run.eval_every=500"]),
    ));
    let row = &metrics(&plain)[0];
    assert_eq!(row["penalised_reward_mean"], row["model_reward_mean"]);

    // `offline table` shows MOPO's runs in a column of their own.
    let out = run(&[
        "offline",
        "table",
        full.to_str().unwrap(),
        cut.to_str().unwrap(),
    ]);
    ok(&out);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("| MOPO | seeds |"), "{text}");
    assert!(text.contains("| expert | pendulum |"), "{text}");

    // Bad input: a model that cannot give MOPO its rewards.
    let o = train_algo(
        "mopo",
        &expert,
        &dir.path().join("x"),
        "10",
        &["--set", "model.learn_reward=false"],
    );
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("model.learn_reward = true"), "{stderr}");
    let o = train_algo(
        "mopo",
        &expert,
        &dir.path().join("y"),
        "10",
        &["--set", "mopo.rollout_length=0"],
    );
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("mopo.rollout_length"), "{stderr}");
    assert!(!dir.path().join("x").exists() && !dir.path().join("y").exists());
}

#[test]
fn plas_learns_from_an_expert_dataset_and_resumes_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let (expert, random_ref, expert_ref) = expert();
    // 2000 VAE steps (at 10× PLAS's learning rate: 4000 rows need no more), then 2000 policy
    // steps; evaluations once the policy learns.
    let schedule = [
        "--set",
        "plas.vae_steps=2000",
        "--set",
        "plas.vae_lr=1e-3",
        "--set",
        "run.eval_every=1000",
        "--set",
        "run.checkpoint_every=1000",
    ];
    let full = dir.path().join("full");
    ok(&train_algo("plas", &expert, &full, "4000", &schedule));
    let rows = metrics(&full);
    assert_eq!(
        rows.iter().map(|r| r["step"]).collect::<Vec<_>>(),
        [3000.0, 4000.0]
    );
    let last = rows.last().unwrap();
    let ret = last["eval_return"];
    assert!(
        ret > random_ref + 0.6 * (expert_ref - random_ref),
        "PLAS {ret}, random {random_ref}, expert {expert_ref}"
    );
    assert_eq!((last["vae_updates"], last["updates"]), (2000.0, 2000.0));
    // The SAC expert's actions are stochastic: the reconstruction error is about their variance.
    assert!(rows[0]["recon_loss"] < 0.25, "{:?}", rows[0]);
    for col in ["kl_loss", "q_loss", "pi_loss", "q_mean"] {
        assert!(rows[0].contains_key(col), "{col} missing");
    }

    // Stopped after the first evaluation and resumed: the same metrics.
    let cut = dir.path().join("cut");
    ok(&train_algo("plas", &expert, &cut, "3000", &schedule));
    ok(&run(&[
        "train",
        "--resume",
        cut.to_str().unwrap(),
        "--steps",
        "4000",
    ]));
    assert_eq!(seeded_metrics(&cut), seeded_metrics(&full));

    // A schedule with no policy steps is refused before anything is written.
    let o = train_algo("plas", &expert, &dir.path().join("x"), "2000", &schedule);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("plas.vae_steps"), "{stderr}");
    assert!(!dir.path().join("x").exists());
}

#[test]
fn loop_crr_plans_on_crr_resumes_and_sweeps() {
    let dir = tempfile::tempdir().unwrap();
    let (expert, random_ref, expert_ref) = expert();
    let schedule = [
        "--set",
        "run.eval_every=1000",
        "--set",
        "run.checkpoint_every=1000",
    ];
    let full = dir.path().join("full");
    let out = train_algo("loop-crr", &expert, &full, "2000", &schedule);
    ok(&out);
    // Pendulum has no Table 4 entry: the generic ARC-offline preset.
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("planner preset: arc-offline"), "{stdout}");
    let config = std::fs::read_to_string(full.join("config.toml")).unwrap();
    for line in ["actor_fraction = 1.0", "iterations = 1", "horizon = 2"] {
        assert!(config.contains(line), "{line} in {config}");
    }
    let rows = metrics(&full);
    assert_eq!(rows.len(), 2);
    let last = rows.last().unwrap();
    // LOOP and the bare CRR policy, both far above random, on the same episodes.
    for col in ["eval_return", "eval_base_return"] {
        let r = last[col];
        assert!(
            r > random_ref + 0.6 * (expert_ref - random_ref),
            "{col} {r}, random {random_ref}, expert {expert_ref}"
        );
    }
    // The ensemble fitted inside `train` reports its epochs as `model fit` does: the first and
    // the last at least, on stderr and in the run's log, before the fitted-ensemble line.
    let epochs = last["model_epochs"] as usize;
    let stderr = String::from_utf8_lossy(&out.stderr);
    let log = std::fs::read_to_string(full.join("train.log")).unwrap();
    for text in [&*stderr, &log] {
        let (fit, summary) = text
            .split_once("ensemble fitted on")
            .expect("the fit's summary");
        let prefix = "model fit: epoch ";
        let shown: Vec<usize> = fit
            .lines()
            .filter_map(|l| Some(&l[l.find(prefix)? + prefix.len()..]))
            .map(|rest| rest.split(|c: char| !c.is_ascii_digit()).next().unwrap())
            .map(|n| n.parse().unwrap())
            .collect();
        assert_eq!(shown.first(), Some(&1), "{text}");
        assert_eq!(shown.last(), Some(&epochs), "{text}");
        assert!(shown.windows(2).all(|w| w[0] < w[1]), "{text}");
        assert!(!summary.contains("model fit: epoch"), "{text}");
    }
    for col in [
        "eval_score",
        "eval_base_score",
        "model_holdout_mse",
        "model_epochs",
        "plan_ms",
        "plan_ess",
        "actor_divergence",
        "weight_mean",
    ] {
        assert!(last.contains_key(col), "{col} missing");
    }

    // H = 0 (appendix B.3): ARC-offline reduces to the learner's own policy, so LOOP's
    // evaluation equals the base CRR policy's on the same episodes.
    let h0 = dir.path().join("h0");
    let mut h0_args = schedule.to_vec();
    h0_args.extend(["--set", "planner.horizon=0"]);
    ok(&train_algo("loop-crr", &expert, &h0, "1000", &h0_args));
    let h0_rows = metrics(&h0);
    assert_eq!(h0_rows.len(), 1);
    assert_eq!(h0_rows[0]["eval_return"], h0_rows[0]["eval_base_return"]);
    assert_eq!(h0_rows[0]["actor_divergence"], 0.0);

    // Stopped after the first evaluation and resumed: the same metrics (the fitted ensemble is
    // in the checkpoint).
    let cut = dir.path().join("cut");
    ok(&train_algo("loop-crr", &expert, &cut, "1000", &schedule));
    ok(&run(&[
        "train",
        "--resume",
        cut.to_str().unwrap(),
        "--steps",
        "2000",
    ]));
    assert_eq!(seeded_metrics(&cut), seeded_metrics(&full));

    // `eval` reproduces both numbers of the last evaluation.
    let o = run(&["eval", "--run", full.to_str().unwrap()]);
    ok(&o);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains(&format!("return {:.2}", last["eval_return"]))
            && text.contains(&format!(
                "eval_base_return: {:.2}",
                last["eval_base_return"]
            )),
        "{text} vs {last:?}"
    );

    // A two-point sweep; a second call finds both points done and only re-ranks.
    let sweep = |extra: &[&str]| {
        let mut args = vec![
            "offline",
            "sweep",
            full.to_str().unwrap(),
            "--horizon",
            "1,2",
            "--inv-eta",
            "1",
            "--beta-pess",
            "0",
            "--sigma",
            "0.05",
            "--episodes",
            "1",
        ];
        args.extend_from_slice(extra);
        let o = run(&args);
        ok(&o);
        String::from_utf8_lossy(&o.stdout).to_string()
    };
    let first = sweep(&[]);
    assert!(first.contains("[2/2] h 2"), "{first}");
    let csv = std::fs::read_to_string(full.join("sweep/sweep.csv")).unwrap();
    assert_eq!(csv.lines().count(), 3, "{csv}");
    let again = sweep(&[]);
    assert!(
        !again.contains("[1/2]") && again.contains("best: h"),
        "{again}"
    );
    let md = std::fs::read_to_string(full.join("sweep/sweep.md")).unwrap();
    assert!(
        md.contains("| 1 | 1 | 0 | 0.05 |") && md.contains("| 2 | 1 | 0 | 0.05 |"),
        "{md}"
    );

    // Table 5 from the run.
    let o = run(&["offline", "table", full.to_str().unwrap()]);
    ok(&o);
    let table = String::from_utf8_lossy(&o.stdout);
    let row = format!(
        "| expert | pendulum | {:.2} ± 0.00 | {:.2} ± 0.00 |",
        last["eval_base_score"], last["eval_score"]
    );
    assert!(table.contains(&row), "{table} lacks {row}");

    // A fitted model directory instead of the fit; one of another task is refused.
    let model = dir.path().join("model");
    ok(&run(&[
        "model",
        "fit",
        "--data",
        expert.to_str().unwrap(),
        "--out",
        model.to_str().unwrap(),
        "--set",
        "model.max_epochs=3",
    ]));
    let set = format!("offline.model={}", model.display());
    let o = train_algo(
        "loop-crr",
        &expert,
        &dir.path().join("m"),
        "10",
        &["--set", &set, "--set", "run.eval_episodes=1"],
    );
    ok(&o);
    assert!(String::from_utf8_lossy(&o.stderr).contains("ensemble loaded from"));
}
