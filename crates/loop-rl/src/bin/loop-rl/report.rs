//! `loop-rl report`.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

#[derive(Args)]
pub(crate) struct ReportArgs {
    /// Run directories, or folders that contain them (searched recursively).
    #[arg(required = true, value_name = "RUN_DIR")]
    runs: Vec<PathBuf>,
    /// Where to write the plots, returns.csv and returns.md.
    #[arg(long, value_name = "DIR", default_value = "runs/report")]
    out: PathBuf,
    /// Steps for the table, e.g. 2000,5000,10000 [default: each group's last evaluation].
    #[arg(long, value_name = "STEPS", value_delimiter = ',')]
    at: Vec<u64>,
    /// The metrics column to report.
    #[arg(long, default_value = "eval_return")]
    metric: String,
    /// Report the first step at which a return is reached: TASK=VALUE (or VALUE for every
    /// task); repeatable, e.g. --reach Pendulum-v1=-200 --reach InvertedPendulum-v5=1000.
    #[arg(long, value_name = "TASK=VALUE")]
    reach: Vec<String>,
    /// rliable's statistics instead: IQM, mean, median and optimality gap with stratified-bootstrap
    /// CIs, P(X > Y) for every two labels, performance profiles, IQM over training, and every
    /// run's scores in long format (scores.csv).
    #[arg(long)]
    aggregate: bool,
    /// With --aggregate: a task's random and expert returns, TASK=RANDOM,EXPERT (repeatable);
    /// its scores become (score − random) / (expert − random).
    #[arg(
        long = "ref",
        value_name = "TASK=RANDOM,EXPERT",
        requires = "aggregate"
    )]
    references: Vec<String>,
    /// With --aggregate: `d4rl` normalises every task that has D4RL's reference returns
    /// (halfcheetah, hopper, walker2d, ant) with them; `none` (default) only the --ref tasks.
    #[arg(long, default_value = "none", requires = "aggregate")]
    normalise: String,
    /// With --aggregate: the optimality gap's threshold γ, an expert's score on the scale scored
    /// [default: 100 for eval_score and eval_base_score without references (D4RL's 0–100), else 1]
    #[arg(long, requires = "aggregate")]
    gamma: Option<f64>,
    /// With --aggregate: bootstrap samples per interval.
    #[arg(long, default_value_t = 50_000, requires = "aggregate")]
    reps: usize,
    /// With --aggregate: the intervals' coverage.
    #[arg(long, default_value_t = 0.95, requires = "aggregate")]
    confidence: f64,
    /// With --aggregate: the bootstrap's seed.
    #[arg(long, default_value_t = 0, requires = "aggregate")]
    bootstrap_seed: u64,
}

fn cmd_aggregate(args: &ReportArgs) -> anyhow::Result<()> {
    use loop_rl::report::aggregate::{self, AggregateSpec, References};
    use loop_rl::report::compare;
    use loop_rl::report::stats::Bootstrap;
    if args.at.len() > 1 {
        anyhow::bail!(
            "--aggregate scores each run at one step: pass one --at STEP (or none: each run's last evaluation)"
        );
    }
    if !(args.confidence > 0.0 && args.confidence < 1.0) {
        anyhow::bail!(
            "--confidence {} must lie in (0, 1), e.g. 0.95",
            args.confidence
        );
    }
    if args.reps < 100 {
        anyhow::bail!(
            "--reps {} is too few for an interval: use at least 100 (default 50000)",
            args.reps
        );
    }
    if args.gamma.is_some_and(|g| !g.is_finite()) {
        anyhow::bail!("--gamma must be a finite number");
    }
    if args.normalise == "d4rl" && aggregate::SCORE_COLUMNS.contains(&args.metric.as_str()) {
        anyhow::bail!(
            "--normalise d4rl with --metric {}: that column is already D4RL's normalised score \
             (0–100); aggregate it without --normalise, or --metric eval_return with --normalise d4rl \
             for the 0–1 scale",
            args.metric
        );
    }
    let dirs = compare::find_runs(&args.runs)?;
    let mut runs = Vec::new();
    for d in &dirs {
        match aggregate::read_run(d, &args.metric) {
            // A grid in progress holds runs that have not evaluated yet: no score to give them.
            Ok(r) if r.points.is_empty() => eprintln!(
                "warning: {} has no {} yet (no evaluation recorded: still running?); leaving that run out",
                d.display(),
                args.metric
            ),
            Ok(r) => runs.push(r),
            Err(e) if compare::is_missing_column(&e) => {
                eprintln!("warning: {e}; leaving that run out")
            }
            Err(e) => return Err(e.into()),
        }
    }
    let mut references = std::collections::BTreeMap::new();
    match args.normalise.as_str() {
        "none" => {}
        "d4rl" => {
            for r in &runs {
                if let Some(refs) = loop_rl::data::score::d4rl_reference(&r.task) {
                    references.insert(
                        r.task.clone(),
                        References {
                            random: refs.min,
                            expert: refs.max,
                        },
                    );
                }
            }
        }
        other => anyhow::bail!("--normalise {other}: expected `none` or `d4rl`"),
    }
    for r in &args.references {
        let parsed = r.rsplit_once('=').and_then(|(task, v)| {
            let (a, b) = v.split_once(',')?;
            let (a, b): (f64, f64) = (a.trim().parse().ok()?, b.trim().parse().ok()?);
            (a.is_finite() && b.is_finite() && a != b).then(|| {
                (
                    task.to_string(),
                    References {
                        random: a,
                        expert: b,
                    },
                )
            })
        });
        let Some((task, refs)) = parsed else {
            anyhow::bail!(
                "--ref {r}: expected TASK=RANDOM,EXPERT with two different finite numbers, e.g. InvertedPendulum-v5=5,1000"
            );
        };
        if !runs.iter().any(|x| x.task == task) {
            anyhow::bail!("--ref {r}: no run is on task {task}");
        }
        references.insert(task, refs);
    }
    let spec = AggregateSpec {
        metric: args.metric.clone(),
        at: args.at.first().copied(),
        references,
        gamma: args.gamma,
        bootstrap: Bootstrap {
            reps: args.reps,
            confidence: args.confidence,
            seed: args.bootstrap_seed,
        },
        taus: Vec::new(),
    };
    let written = aggregate::write(&runs, &spec, &args.out)?;
    print!("{}", written.markdown);
    println!();
    for f in &written.files {
        println!("wrote {}", f.display());
    }
    Ok(())
}

pub(crate) fn cmd_report(args: ReportArgs) -> anyhow::Result<()> {
    if args.aggregate {
        return cmd_aggregate(&args);
    }
    use loop_rl::report::compare;
    let mut reach = Vec::new();
    for r in &args.reach {
        let (task, value) = match r.rsplit_once('=') {
            Some((t, v)) => (t.to_string(), v),
            None => ("*".to_string(), r.as_str()),
        };
        let value: f64 = value.trim().parse().ok().filter(|v: &f64| v.is_finite()).with_context(|| {
            format!("--reach {r}: expected TASK=VALUE or VALUE with a finite number, e.g. Pendulum-v1=-200")
        })?;
        reach.push((task, value));
    }
    let dirs = compare::find_runs(&args.runs)?;
    // Runs without the metric (e.g. SAC has no eval_actor_return) are left out, with a warning.
    let mut runs = Vec::new();
    let mut missing = Vec::new();
    for d in &dirs {
        match compare::read_run(d, &args.metric) {
            Ok(r) => runs.push(r),
            Err(e) if compare::is_missing_column(&e) => missing.push(e),
            Err(e) => return Err(e.into()),
        }
    }
    if runs.is_empty() {
        return Err(missing.remove(0).into());
    }
    for e in &missing {
        eprintln!("warning: {e}; leaving that run out");
    }
    let spec = compare::ReportSpec {
        metric: args.metric.clone(),
        at: args.at.clone(),
        reach,
    };
    let (files, md) = compare::write_report(&runs, &spec, &args.out)?;
    println!("{} runs\n", runs.len());
    print!("{md}");
    for p in &files.plots {
        println!("plot:     {}", p.display());
    }
    println!("table:    {}", files.markdown.display());
    println!("csv:      {}", files.csv.display());
    Ok(())
}
