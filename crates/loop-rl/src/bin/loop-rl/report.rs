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
}

pub(crate) fn cmd_report(args: ReportArgs) -> anyhow::Result<()> {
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
