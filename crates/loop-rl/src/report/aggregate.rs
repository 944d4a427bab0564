//! `loop-rl report --aggregate`: rliable's statistics ([`super::stats`]) over runs × tasks, per
//! label: IQM, mean, median and optimality gap with stratified-bootstrap confidence intervals, the
//! probability of improvement between every two labels, run-score performance profiles and IQM
//! curves over training; CSV, markdown and plots, and every run's scores in long format.
//!
//! A run's score is its metric at `--at` (default: its last evaluation), normalised per task as
//! (score − random) / (expert − random) with the task's references (given, or D4RL's constants),
//! so that 0 is a random policy and 1 an expert; raw where no reference is asked for. A task is
//! an env id, or for an offline run its dataset (the file name without its extension).

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::metrics::read_columns;
use super::plot::{Curve, IntervalPanel, plot_curves, plot_intervals};
use super::stats::{Aggregate, Bootstrap, Estimate, Scores, score_distribution};
use crate::error::{Error, IoContext, Result};

/// A statistic of one label's scores.
type Statistic = Box<dyn Fn(&Scores) -> f64>;

/// One run's identity and its metric over training.
#[derive(Debug, Clone, PartialEq)]
pub struct RunScores {
    pub dir: PathBuf,
    pub task: String,
    pub label: String,
    pub seed: u64,
    pub points: Vec<(u64, f64)>,
}

/// The task of a run (its env id, or its dataset's name), its label (`run.label`, else the
/// algorithm) and its seed, read from `config.toml` as plain TOML.
fn identity(dir: &Path) -> Result<(String, String, u64)> {
    let file = dir.join("config.toml");
    let text = std::fs::read_to_string(&file).at(&file)?;
    let table: toml::Table = text
        .parse()
        .map_err(|e| Error::Input(format!("{}: not TOML ({e})", file.display())))?;
    let get = |s: &str, k: &str| table.get(s).and_then(|t| t.get(k)).cloned();
    let string = |s: &str, k: &str| get(s, k).and_then(|v| v.as_str().map(String::from));
    let algo = string("run", "algo").unwrap_or_else(|| "random".into());
    let offline = algo
        .parse::<crate::config::Algo>()
        .is_ok_and(|a| a.is_offline());
    let dataset = string("offline", "dataset").filter(|d| offline && !d.is_empty());
    let task = match dataset {
        Some(d) => Path::new(&d)
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or(d),
        None => string("env", "id").unwrap_or_else(|| "Pendulum-v1".into()),
    };
    let label = string("run", "label")
        .filter(|l| !l.is_empty())
        .unwrap_or(algo);
    let seed = get("run", "seed").and_then(|v| v.as_integer()).unwrap_or(0) as u64;
    Ok((task, label, seed))
}

/// Reads one run's identity and its `metric` column.
pub fn read_run(dir: &Path, metric: &str) -> Result<RunScores> {
    let (task, label, seed) = identity(dir)?;
    let cols = read_columns(&dir.join("metrics.csv"), &["step", metric])?;
    let points = cols[0]
        .iter()
        .zip(&cols[1])
        .filter_map(|(s, v)| Some(((*s)? as u64, (*v)?)))
        .collect();
    Ok(RunScores {
        dir: dir.to_path_buf(),
        task,
        label,
        seed,
        points,
    })
}

/// A task's reference returns: 0 and 1 after normalisation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct References {
    pub random: f64,
    pub expert: f64,
}

/// What to aggregate.
#[derive(Debug, Clone)]
pub struct AggregateSpec {
    pub metric: String,
    /// The step of each run's score; `None`: its last evaluation.
    pub at: Option<u64>,
    /// Per task, its references; tasks without are left raw.
    pub references: BTreeMap<String, References>,
    /// The optimality gap's threshold; `None`: an expert's score on the scale scored, 100 when
    /// every task is a D4RL score column left as recorded, else 1 (a normalised score's expert;
    /// rliable's default).
    pub gamma: Option<f64>,
    pub bootstrap: Bootstrap,
    /// Thresholds of the performance profiles (empty: 101 from the lowest to the highest score).
    pub taus: Vec<f64>,
}

/// The metrics columns that hold D4RL's normalised score (100 × (return − random) / (expert −
/// random)) rather than a return: already on a 0–100 scale.
pub const SCORE_COLUMNS: [&str; 2] = ["eval_score", "eval_base_score"];

/// What [`write`] wrote.
#[derive(Debug, Clone)]
pub struct AggregateFiles {
    pub files: Vec<PathBuf>,
    /// The markdown summary, also in `aggregates.md`.
    pub markdown: String,
}

fn normalise(refs: Option<&References>, v: f64) -> f64 {
    match refs {
        Some(r) => (v - r.random) / (r.expert - r.random),
        None => v,
    }
}

/// Per label, per task (in `tasks`' order), the runs' normalised scores at `at` (or at their
/// last evaluation); runs without a value there are an error naming them.
pub fn score_matrix<'a>(
    runs: impl IntoIterator<Item = &'a RunScores>,
    tasks: &[String],
    spec: &AggregateSpec,
) -> Result<BTreeMap<String, Vec<Vec<f64>>>> {
    let mut out: BTreeMap<String, Vec<Vec<f64>>> = BTreeMap::new();
    for r in runs {
        let Some(t) = tasks.iter().position(|t| *t == r.task) else {
            continue;
        };
        let value = match spec.at {
            Some(step) => r.points.iter().find(|p| p.0 == step).map(|p| p.1),
            None => r.points.last().map(|p| p.1),
        }
        .ok_or_else(|| {
            Error::Input(match spec.at {
                Some(step) => format!(
                    "{} has no {} at step {step}; pass --at a step every run evaluated at",
                    r.dir.display(),
                    spec.metric
                ),
                None => format!(
                    "{} has no {} at all (no evaluation recorded yet); leave that run out",
                    r.dir.display(),
                    spec.metric
                ),
            })
        })?;
        let per_task = out
            .entry(r.label.clone())
            .or_insert_with(|| vec![Vec::new(); tasks.len()]);
        per_task[t].push(normalise(spec.references.get(&r.task), value));
    }
    Ok(out)
}

/// The tasks every label has runs on; and, for a warning, those some label lacks.
fn common_tasks(runs: &[RunScores]) -> (Vec<String>, Vec<String>) {
    let labels: BTreeSet<&str> = runs.iter().map(|r| r.label.as_str()).collect();
    let all: BTreeSet<&str> = runs.iter().map(|r| r.task.as_str()).collect();
    let (mut common, mut partial) = (Vec::new(), Vec::new());
    for t in all {
        let has: BTreeSet<&str> = runs
            .iter()
            .filter(|r| r.task == t)
            .map(|r| r.label.as_str())
            .collect();
        if has == labels {
            common.push(t.to_string());
        } else {
            partial.push(t.to_string());
        }
    }
    (common, partial)
}

fn fmt(e: &Estimate) -> String {
    format!("{:.3} [{:.3}, {:.3}]", e.value, e.low, e.high)
}

/// Computes everything and writes it into `out`: `scores.csv`, `aggregates.csv`,
/// `improvement.csv`, `profile.csv`, `efficiency.csv`, `aggregates.md` and the plots
/// `aggregates`, `profile` and `efficiency` (SVG and PNG). Returns the paths and the markdown.
pub fn write(runs: &[RunScores], spec: &AggregateSpec, out: &Path) -> Result<AggregateFiles> {
    if runs.is_empty() {
        return Err(Error::Input("no runs to aggregate".into()));
    }
    let (tasks, dropped) = common_tasks(runs);
    if tasks.is_empty() {
        return Err(Error::Input(format!(
            "no task has runs of every label ({}); aggregate the labels of one set of tasks",
            runs.iter()
                .map(|r| r.label.as_str())
                .collect::<BTreeSet<_>>()
                .into_iter()
                .collect::<Vec<_>>()
                .join(", ")
        )));
    }
    std::fs::create_dir_all(out).at(out)?;
    let matrix = score_matrix(runs, &tasks, spec)?;
    let b = spec.bootstrap;
    let mut files = Vec::new();
    let mut md = String::new();
    let raw: Vec<&String> = tasks
        .iter()
        .filter(|t| !spec.references.contains_key(*t))
        .collect();
    let recorded_scores = raw.len() == tasks.len() && SCORE_COLUMNS.contains(&spec.metric.as_str());
    let gamma = spec
        .gamma
        .unwrap_or(if recorded_scores { 100.0 } else { 1.0 });
    let _ = writeln!(
        md,
        "{} runs of {} labels on {} tasks; score: {} {}, {}.",
        runs.iter().filter(|r| tasks.contains(&r.task)).count(),
        matrix.len(),
        tasks.len(),
        spec.metric,
        spec.at
            .map_or("at each run's last evaluation".into(), |s| format!(
                "at step {s}"
            )),
        if raw.is_empty() {
            "normalised (0 = random, 1 = expert)".to_string()
        } else if recorded_scores {
            "D4RL's normalised score as recorded (0 = random, 100 = expert)".to_string()
        } else if raw.len() == tasks.len() {
            "raw (no references)".to_string()
        } else {
            format!(
                "normalised, except {} (no references)",
                raw.iter()
                    .map(|t| t.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        }
    );
    let _ = writeln!(
        md,
        "Intervals: {:.0} % stratified-bootstrap percentile intervals, {} samples (seed {}); \
         optimality gap's γ = {}.\n",
        b.confidence * 100.0,
        b.reps,
        b.seed,
        gamma
    );
    if !dropped.is_empty() {
        let _ = writeln!(
            md,
            "Left out (not every label has runs on them): {}.\n",
            dropped.join(", ")
        );
    }

    // Long format: every evaluation of every run.
    let mut long = String::from("task,label,seed,step,metric,value,normalised\n");
    for r in runs {
        for (step, v) in &r.points {
            let _ = writeln!(
                long,
                "{},{},{},{step},{},{v},{}",
                r.task,
                r.label,
                r.seed,
                spec.metric,
                normalise(spec.references.get(&r.task), *v)
            );
        }
    }
    let path = out.join("scores.csv");
    std::fs::write(&path, long).at(&path)?;
    files.push(path);

    // Aggregates.
    let stats: Vec<Statistic> = Aggregate::ALL
        .iter()
        .map(|a| {
            let a = *a;
            Box::new(move |s: &Scores| a.of(s, gamma)) as Statistic
        })
        .collect();
    let stat_refs: Vec<&dyn Fn(&Scores) -> f64> = stats.iter().map(|s| s.as_ref()).collect();
    let mut csv = String::from("label,aggregate,value,low,high,runs,tasks\n");
    let _ = writeln!(
        md,
        "| label | runs | median | IQM | mean | optimality gap |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|");
    let mut panels: Vec<IntervalPanel> = Aggregate::ALL
        .iter()
        .map(|a| (a.name().replace('_', " "), Vec::new()))
        .collect();
    for (k, (label, scores)) in matrix.iter().enumerate() {
        let est = b.estimate_many(scores, k as u64, &stat_refs);
        let n: usize = scores.iter().map(Vec::len).sum();
        for (a, e) in Aggregate::ALL.iter().zip(&est) {
            let _ = writeln!(
                csv,
                "{label},{},{},{},{},{n},{}",
                a.name(),
                e.value,
                e.low,
                e.high,
                tasks.len()
            );
        }
        for (panel, e) in panels.iter_mut().zip(&est) {
            panel.1.push((label.clone(), e.value, e.low, e.high));
        }
        let _ = writeln!(
            md,
            "| {label} | {n} | {} |",
            est.iter().map(fmt).collect::<Vec<_>>().join(" | ")
        );
    }
    let path = out.join("aggregates.csv");
    std::fs::write(&path, csv).at(&path)?;
    files.push(path);
    files.extend(plot_intervals(
        &out.join("aggregates"),
        &format!("{} ({:.0} % CIs)", spec.metric, b.confidence * 100.0),
        &panels,
    )?);

    // Probability of improvement, every ordered pair.
    let labels: Vec<&String> = matrix.keys().collect();
    if labels.len() > 1 {
        let mut csv = String::from("x,y,value,low,high\n");
        let _ = writeln!(md, "\n| P(X > Y) | value [CI] |");
        let _ = writeln!(md, "|---|---|");
        let mut stream = 1000u64;
        for x in &labels {
            for y in &labels {
                if x == y {
                    continue;
                }
                let e = b.improvement(&matrix[*x], &matrix[*y], stream);
                stream += 1;
                let _ = writeln!(csv, "{x},{y},{},{},{}", e.value, e.low, e.high);
                let _ = writeln!(md, "| P({x} > {y}) | {} |", fmt(&e));
            }
        }
        let path = out.join("improvement.csv");
        std::fs::write(&path, csv).at(&path)?;
        files.push(path);
    }

    // Performance profiles.
    let taus = if spec.taus.is_empty() {
        let all = matrix.values().flatten().flatten().copied();
        let (lo, hi) = all.fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(v), b.max(v)));
        let (lo, hi) = if hi > lo {
            (lo, hi)
        } else {
            (lo - 1.0, hi + 1.0)
        };
        (0..=100)
            .map(|i| lo + (hi - lo) * i as f64 / 100.0)
            .collect()
    } else {
        spec.taus.clone()
    };
    let profile_stats: Vec<Statistic> = taus
        .iter()
        .map(|&t| Box::new(move |s: &Scores| score_distribution(s, t)) as Statistic)
        .collect();
    let profile_refs: Vec<&dyn Fn(&Scores) -> f64> =
        profile_stats.iter().map(|s| s.as_ref()).collect();
    let mut csv = String::from("label,tau,value,low,high\n");
    let mut curves = Vec::new();
    for (k, (label, scores)) in matrix.iter().enumerate() {
        let est = b.estimate_many(scores, 2000 + k as u64, &profile_refs);
        for (t, e) in taus.iter().zip(&est) {
            let _ = writeln!(csv, "{label},{t},{},{},{}", e.value, e.low, e.high);
        }
        curves.push(Curve {
            label: label.clone(),
            x: taus.clone(),
            mean: est.iter().map(|e| e.value).collect(),
            spread: Vec::new(),
            band: Some(est.iter().map(|e| (e.low, e.high)).collect()),
        });
    }
    let path = out.join("profile.csv");
    std::fs::write(&path, csv).at(&path)?;
    files.push(path);
    files.extend(plot_curves(
        &out.join("profile"),
        "performance profile (fraction of runs with score > τ)",
        "τ (score)",
        "fraction of runs",
        &curves,
    )?);

    // IQM over training, at the steps every run of the label evaluated at.
    let mut csv = String::from("label,step,value,low,high\n");
    let mut curves = Vec::new();
    for (k, label) in labels.iter().enumerate() {
        let of_label: Vec<&RunScores> = runs
            .iter()
            .filter(|r| r.label == **label && tasks.contains(&r.task))
            .collect();
        let mut steps: Option<BTreeSet<u64>> = None;
        for r in &of_label {
            let s: BTreeSet<u64> = r.points.iter().map(|p| p.0).collect();
            steps = Some(match steps {
                None => s,
                Some(prev) => prev.intersection(&s).copied().collect(),
            });
        }
        let mut curve = Curve {
            label: (*label).clone(),
            x: Vec::new(),
            mean: Vec::new(),
            spread: Vec::new(),
            band: Some(Vec::new()),
        };
        for step in steps.unwrap_or_default() {
            let at = AggregateSpec {
                at: Some(step),
                ..spec.clone()
            };
            // Only this label's runs: another label may evaluate at other steps (PLAS only
            // after its VAE's steps, CRR from the start).
            let m = score_matrix(of_label.iter().copied(), &tasks, &at)?;
            let e = b.estimate(&m[*label], 3000 + k as u64, super::stats::iqm);
            let _ = writeln!(csv, "{label},{step},{},{},{}", e.value, e.low, e.high);
            curve.x.push(step as f64);
            curve.mean.push(e.value);
            if let Some(band) = &mut curve.band {
                band.push((e.low, e.high));
            }
        }
        curves.push(curve);
    }
    let path = out.join("efficiency.csv");
    std::fs::write(&path, csv).at(&path)?;
    files.push(path);
    files.extend(plot_curves(
        &out.join("efficiency"),
        &format!(
            "IQM of {} over training ({:.0} % CIs)",
            spec.metric,
            b.confidence * 100.0
        ),
        "environment steps",
        "IQM",
        &curves,
    )?);

    let path = out.join("aggregates.md");
    std::fs::write(&path, &md).at(&path)?;
    files.push(path);
    Ok(AggregateFiles {
        files,
        markdown: md,
    })
}
