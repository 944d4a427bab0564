//! `loop-rl report --aggregate` against the `rliable` package itself (installed by
//! scripts/setup.sh into .deps/rliable, apart from the test environment): the same runs give the
//! same point estimates (to rounding) of the aggregates, the probability of improvement, the
//! performance profiles and the IQM curves, and intervals that agree within the bootstrap's own
//! noise.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_loop-rl"))
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

const TASKS: [(&str, f64, f64); 3] = [
    // D4RL's constants (the CLI's --normalise d4rl) and one given on the command line.
    ("HalfCheetah-v5", -280.178953, 12135.0),
    ("Hopper-v5", -20.272305, 3234.3),
    ("InvertedPendulum-v5", 5.0, 1000.0),
];
const LABELS: [&str; 2] = ["loop-sac", "sac"];
const STEPS: [u64; 4] = [1000, 2000, 3000, 4000];

/// Deterministic returns: a task's scale times a label's level plus spread, with a few exact
/// ties across labels (P(X > Y) counts them ½).
fn value(label: usize, task: usize, seed: u64, step: usize) -> f64 {
    let h =
        (seed * 2654435761 + task as u64 * 40503 + label as u64 * 9973 + step as u64 * 31) % 1000;
    let (lo, hi) = (TASKS[task].1, TASKS[task].2);
    let level = [0.55, 0.4][label] * (step + 1) as f64 / STEPS.len() as f64;
    let noise = if seed == 4 {
        0.0
    } else {
        h as f64 / 1000.0 * 0.5 - 0.25
    };
    let share = if seed == 4 { 0.3 } else { level + noise };
    lo + (hi - lo) * share
}

fn write_runs(dir: &Path) -> serde_json::Value {
    let mut labels = serde_json::Map::new();
    for (l, label) in LABELS.iter().enumerate() {
        let mut tasks = serde_json::Map::new();
        for (t, (task, _, _)) in TASKS.iter().enumerate() {
            let mut runs = Vec::new();
            for seed in 0..5u64 {
                let run = dir.join(task).join(label).join(seed.to_string());
                std::fs::create_dir_all(&run).unwrap();
                std::fs::write(
                    run.join("config.toml"),
                    format!(
                        "[run]\nalgo = \"sac\"\nlabel = \"{label}\"\nseed = {seed}\n[env]\nid = \"{task}\"\n"
                    ),
                )
                .unwrap();
                let mut csv = String::from("step,eval_return,eval_return_std,wall_s,env\n");
                let mut points = Vec::new();
                for (k, step) in STEPS.iter().enumerate() {
                    let v = value(l, t, seed, k);
                    csv.push_str(&format!("{step},{v},0,1,{task}\n"));
                    points.push(serde_json::json!([step, v]));
                }
                std::fs::write(run.join("metrics.csv"), csv).unwrap();
                runs.push(serde_json::Value::Array(points));
            }
            tasks.insert(task.to_string(), serde_json::Value::Array(runs));
        }
        labels.insert(label.to_string(), serde_json::Value::Object(tasks));
    }
    serde_json::Value::Object(labels)
}

/// A CSV as rows of (key columns joined by '|', [value, low, high]).
fn read_csv(path: &Path, keys: &[&str]) -> BTreeMap<String, [f64; 3]> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |n: &str| header.iter().position(|h| *h == n).unwrap();
    lines
        .map(|l| {
            let cells: Vec<&str> = l.split(',').collect();
            let key = keys
                .iter()
                .map(|k| cells[col(k)])
                .collect::<Vec<_>>()
                .join("|");
            let num = |n: &str| cells[col(n)].parse::<f64>().unwrap();
            (key, [num("value"), num("low"), num("high")])
        })
        .collect()
}

/// Point estimates equal to rounding; interval ends within `tol` of rliable's interval width
/// (two bootstraps differ by their sampling noise only: about 2 % of the width at 10k samples).
fn close_within(ours: [f64; 3], theirs: [f64; 3], tol: f64, what: &str) {
    close_on_grid(ours, theirs, tol, 0.0, what)
}

/// As `close_within`, for a statistic that takes values on a grid of step `atom` (a profile is a
/// mean over tasks of the fraction of 5 runs above tau: multiples of 1/15). A percentile of such
/// a bootstrap lands on one of two neighbouring atoms when the sampled share sits near the cut,
/// so two bootstraps may differ by one atom whatever their sample count.
fn close_on_grid(ours: [f64; 3], theirs: [f64; 3], tol: f64, atom: f64, what: &str) {
    let scale = 1e-9 * (1.0 + theirs[0].abs());
    assert!(
        (ours[0] - theirs[0]).abs() <= scale,
        "{what}: point estimate {} vs rliable's {}",
        ours[0],
        theirs[0]
    );
    let tol = (tol * (theirs[2] - theirs[1]).abs()).max(atom) + 1e-9;
    assert!(
        (ours[1] - theirs[1]).abs() <= tol && (ours[2] - theirs[2]).abs() <= tol,
        "{what}: interval [{}, {}] vs rliable's [{}, {}]",
        ours[1],
        ours[2],
        theirs[1],
        theirs[2]
    );
}

fn close(ours: [f64; 3], theirs: [f64; 3], what: &str) {
    close_within(ours, theirs, 0.08, what)
}

fn triple(v: &serde_json::Value) -> [f64; 3] {
    [
        v[0].as_f64().unwrap(),
        v[1].as_f64().unwrap(),
        v[2].as_f64().unwrap(),
    ]
}

#[test]
fn aggregate_statistics_match_rliable() {
    let tmp = tempfile::tempdir().unwrap();
    let runs = tmp.path().join("runs");
    let labels = write_runs(&runs);
    let out = tmp.path().join("report");
    let report = bin()
        .arg("report")
        .arg(&runs)
        .args([
            "--aggregate",
            "--normalise",
            "d4rl",
            "--ref",
            "InvertedPendulum-v5=5,1000",
        ])
        .args(["--reps", "10000", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        report.status.success(),
        "{}",
        String::from_utf8_lossy(&report.stderr)
    );
    let stdout = String::from_utf8_lossy(&report.stdout);
    assert!(
        stdout.contains("30 runs of 2 labels on 3 tasks"),
        "{stdout}"
    );

    let aggregates = read_csv(&out.join("aggregates.csv"), &["label", "aggregate"]);
    let improvement = read_csv(&out.join("improvement.csv"), &["x", "y"]);
    let profile = read_csv(&out.join("profile.csv"), &["label", "tau"]);
    let efficiency = read_csv(&out.join("efficiency.csv"), &["label", "step"]);
    let taus: Vec<f64> = {
        let mut t: Vec<f64> = profile
            .keys()
            .filter(|k| k.starts_with("sac|"))
            .map(|k| k[4..].parse().unwrap())
            .collect();
        t.sort_by(f64::total_cmp);
        t
    };
    assert_eq!(taus.len(), 101);

    let input = serde_json::json!({
        "labels": labels,
        "refs": TASKS.iter().map(|(t, lo, hi)| (t.to_string(), serde_json::json!([lo, hi]))).collect::<serde_json::Map<_, _>>(),
        "gamma": 1.0,
        // Every tenth threshold (rliable's bootstrap is slow), and its slowest part, P(X > Y), on
        // fewer samples: compared with a wider tolerance.
        "taus": taus.iter().step_by(10).collect::<Vec<_>>(),
        "reps": 10000,
        "improvement_reps": 2000,
    });
    let input_path = tmp.path().join("input.json");
    std::fs::write(&input_path, input.to_string()).unwrap();
    let py = Command::new("python3")
        .env("PYTHONPATH", root().join(".deps/rliable"))
        .arg(root().join("scripts/rliable_check.py"))
        .arg(&input_path)
        .output()
        .unwrap();
    assert!(
        py.status.success(),
        "rliable failed (scripts/setup.sh installs it into .deps/rliable): {}",
        String::from_utf8_lossy(&py.stderr)
    );
    let theirs: serde_json::Value = serde_json::from_slice(&py.stdout).unwrap();

    for label in LABELS {
        for name in ["median", "iqm", "mean", "optimality_gap"] {
            close(
                aggregates[&format!("{label}|{name}")],
                triple(&theirs["aggregates"][label][name]),
                &format!("{name} of {label}"),
            );
        }
        for (i, tau) in taus.iter().step_by(10).enumerate() {
            let key = profile
                .keys()
                .find(|k| {
                    k.split_once('|')
                        .is_some_and(|(l, t)| l == label && t.parse::<f64>().unwrap() == *tau)
                })
                .unwrap()
                .clone();
            close_on_grid(
                profile[&key],
                triple(&theirs["profile"][label][i]),
                0.08,
                1.0 / (5.0 * TASKS.len() as f64),
                &format!("profile of {label} at {tau}"),
            );
        }
        for row in theirs["efficiency"][label].as_array().unwrap() {
            let step = row[0].as_u64().unwrap();
            let t = [
                row[1].as_f64().unwrap(),
                row[2].as_f64().unwrap(),
                row[3].as_f64().unwrap(),
            ];
            close(
                efficiency[&format!("{label}|{step}")],
                t,
                &format!("IQM of {label} at {step}"),
            );
        }
    }
    for (x, y) in [("loop-sac", "sac"), ("sac", "loop-sac")] {
        close_within(
            improvement[&format!("{x}|{y}")],
            triple(&theirs["improvement"][&format!("{x}|{y}")]),
            0.15,
            &format!("P({x} > {y})"),
        );
    }
    // The long format has every evaluation of every run.
    let scores = std::fs::read_to_string(out.join("scores.csv")).unwrap();
    assert_eq!(scores.lines().count(), 1 + 30 * STEPS.len());
    for f in [
        "aggregates.png",
        "profile.svg",
        "efficiency.png",
        "aggregates.md",
    ] {
        assert!(out.join(f).is_file(), "{f}");
    }
}

#[test]
fn aggregate_input_errors_say_what_to_fix() {
    let tmp = tempfile::tempdir().unwrap();
    let runs = tmp.path().join("runs");
    write_runs(&runs);
    let err = |args: &[&str]| {
        let o = bin()
            .arg("report")
            .arg(&runs)
            .arg("--aggregate")
            .args(args)
            .arg("--out")
            .arg(tmp.path().join("r"))
            .output()
            .unwrap();
        assert!(!o.status.success());
        String::from_utf8_lossy(&o.stderr).to_string()
    };
    assert!(err(&["--ref", "Nope-v0=0,1"]).contains("no run is on task Nope-v0"));
    assert!(err(&["--ref", "Hopper-v5=1,1"]).contains("TASK=RANDOM,EXPERT"));
    assert!(err(&["--at", "1000,2000"]).contains("one --at STEP"));
    assert!(err(&["--at", "1500"]).contains("no eval_return at step 1500"));
    assert!(err(&["--normalise", "atari"]).contains("`none` or `d4rl`"));
    assert!(err(&["--confidence", "95"]).contains("(0, 1)"));
}

#[test]
fn aggregate_leaves_out_runs_that_have_not_evaluated_yet() {
    // A grid in progress: one more sac seed on Hopper whose metrics hold training rows only.
    let tmp = tempfile::tempdir().unwrap();
    let runs = tmp.path().join("runs");
    write_runs(&runs);
    let fresh = runs.join("Hopper-v5/sac/5");
    std::fs::create_dir_all(&fresh).unwrap();
    std::fs::write(
        fresh.join("config.toml"),
        "[run]\nalgo = \"sac\"\nlabel = \"sac\"\nseed = 5\n[env]\nid = \"Hopper-v5\"\n",
    )
    .unwrap();
    std::fs::write(
        fresh.join("metrics.csv"),
        "step,eval_return,eval_return_std,wall_s,env\n500,,,3,Hopper-v5\n",
    )
    .unwrap();
    let aggregate = |args: &[&str], out: &str| {
        bin()
            .arg("report")
            .arg(&runs)
            .arg("--aggregate")
            .args(args)
            .arg("--out")
            .arg(tmp.path().join(out))
            .output()
            .unwrap()
    };
    let o = aggregate(&["--reps", "200"], "r");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert!(
        stderr.contains("Hopper-v5/sac/5") && stderr.contains("leaving that run out"),
        "{stderr}"
    );
    // The 30 evaluated runs are scored, the fresh one is not.
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("30 runs of 2 labels on 3 tasks"),
        "{stdout}"
    );
    // Asked for a step, a run that evaluated but not there is still an error.
    let o = aggregate(&["--at", "1500"], "r2");
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("no eval_return at step 1500"));
}

/// An offline run of `label` on the dataset `task` at `dir/<label>/<seed>`: its config and
/// `metrics.csv`.
fn write_offline_run(dir: &Path, label: &str, seed: u64, task: &str, metrics_csv: &str) {
    let run = dir.join(label).join(seed.to_string());
    std::fs::create_dir_all(&run).unwrap();
    std::fs::write(
        run.join("config.toml"),
        format!(
            "[run]\nalgo = \"{label}\"\nseed = {seed}\n[offline]\ndataset = \"d/{task}.hdf5\"\n"
        ),
    )
    .unwrap();
    std::fs::write(run.join("metrics.csv"), metrics_csv).unwrap();
}

#[test]
fn labels_evaluated_at_different_steps_each_get_their_own_iqm_curve() {
    // LOOP-CRR evaluates from the start, LOOP-PLAS only after its VAE's steps: the runs share
    // their last step only. Each run's score is its last evaluation; each label's IQM curve runs
    // over the steps its own runs share.
    let tmp = tempfile::tempdir().unwrap();
    let runs = tmp.path().join("runs");
    let labels = [
        ("loop-crr", [5000, 10000, 15000]),
        ("loop-plas", [15000, 20000, 25000]),
    ];
    for (l, (label, steps)) in labels.iter().enumerate() {
        for task in ["hopper-medium-v5", "walker2d-medium-v5"] {
            for seed in 0..3u64 {
                let mut csv = String::from("step,eval_return,env\n");
                for (k, step) in steps.iter().enumerate() {
                    let v = 10.0 * (l + 1) as f64 + k as f64 + seed as f64 * 0.5;
                    csv.push_str(&format!("{step},{v},{task}\n"));
                }
                write_offline_run(&runs.join(task), label, seed, task, &csv);
            }
        }
    }
    let out = tmp.path().join("r");
    let o = bin()
        .arg("report")
        .arg(&runs)
        .args(["--aggregate", "--reps", "200", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let curve = read_csv(&out.join("efficiency.csv"), &["label", "step"]);
    let keys: Vec<&str> = curve.keys().map(String::as_str).collect();
    assert_eq!(
        keys,
        [
            "loop-crr|10000",
            "loop-crr|15000",
            "loop-crr|5000",
            "loop-plas|15000",
            "loop-plas|20000",
            "loop-plas|25000"
        ]
    );
    // At the last step the curve's IQM is the aggregate's (both score each run's last
    // evaluation): per label, scores base + {0, 0.5, 1} on two tasks, IQM = the middle four's
    // mean = base + 0.5.
    let aggregates = read_csv(&out.join("aggregates.csv"), &["label", "aggregate"]);
    for (label, last, base) in [("loop-crr", 15000, 12.0), ("loop-plas", 25000, 22.0)] {
        let iqm = aggregates[&format!("{label}|iqm")][0];
        assert!((iqm - (base + 0.5)).abs() < 1e-9, "{label} IQM {iqm}");
        assert_eq!(curve[&format!("{label}|{last}")][0], iqm, "{label}");
    }
}

#[test]
fn d4rl_score_columns_take_an_experts_100_as_the_optimality_gaps_threshold() {
    // Offline runs' eval_score is D4RL's normalised score, 0–100: the optimality gap's γ is an
    // expert's 100 there unless --gamma says otherwise, and D4RL normalisation on top of it is
    // refused (it would normalise a score as if it were a return).
    let tmp = tempfile::tempdir().unwrap();
    let runs = tmp.path().join("runs");
    for (label, scores) in [
        ("crr", [40.0, 60.0, 120.0]),
        ("loop-crr", [70.0, 80.0, 90.0]),
    ] {
        for (seed, score) in scores.iter().enumerate() {
            let csv = format!("step,eval_score,eval_return\n15000,{score},1000\n");
            write_offline_run(&runs, label, seed as u64, "hopper-medium-v5", &csv);
        }
    }
    let aggregate = |extra: &[&str]| {
        let out = tmp.path().join(format!("r{}", extra.len()));
        let o = bin()
            .arg("report")
            .arg(&runs)
            .args(["--aggregate", "--metric", "eval_score", "--reps", "200"])
            .args(extra)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        (o, out)
    };
    let gap = |out: &Path, label: &str| {
        read_csv(&out.join("aggregates.csv"), &["label", "aggregate"])
            [&format!("{label}|optimality_gap")][0]
    };
    let (o, out) = aggregate(&[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("optimality gap's γ = 100"), "{stdout}");
    assert!(stdout.contains("normalised score as recorded (0 = random, 100 = expert)"));
    // 100 − mean(min(score, 100)).
    assert!((gap(&out, "crr") - (100.0 - 200.0 / 3.0)).abs() < 1e-9);
    assert!((gap(&out, "loop-crr") - 20.0).abs() < 1e-9);
    let (o, out) = aggregate(&["--gamma", "50"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!((gap(&out, "crr") - (50.0 - 140.0 / 3.0)).abs() < 1e-9);
    assert!(gap(&out, "loop-crr").abs() < 1e-9);
    // Rescaled to 0–1 by --ref, γ is the normalised expert's 1 again.
    let (o, out) = aggregate(&["--ref", "hopper-medium-v5=0,100"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!((gap(&out, "loop-crr") - 0.2).abs() < 1e-9);
    let (o, _) = aggregate(&["--normalise", "d4rl"]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("already D4RL's normalised score"), "{err}");
}
