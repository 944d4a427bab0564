//! `loop-rl bench plan` and `loop-rl bench fit`.

use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::{Args, Subcommand, ValueEnum};
use loop_nn::FitPath;
use loop_rl::bench_fit::{BenchFitOptions, bench_fit, path_name, synthetic_transitions, write_raw};
use loop_rl::config::ModelConfig;

#[derive(Subcommand)]
pub(crate) enum BenchCommand {
    /// ARC with the paper's Table 3 settings on random networks: hz, ms_per_call, gflops.
    Plan(BenchPlanArgs),
    /// The dynamics ensemble's training (default model config) on synthetic transitions:
    /// seconds per epoch of the fused step and of the autograd reference.
    Fit(BenchFitArgs),
}

#[derive(Clone, Copy, ValueEnum)]
enum FitPathArg {
    /// The fused training step, then the autograd reference (and their ratio).
    Both,
    Fused,
    Reference,
}

#[derive(Args)]
pub(crate) struct BenchFitArgs {
    /// Transitions (the hold-out is 20 % of them, at most 5000).
    #[arg(long, default_value_t = 50_000)]
    rows: usize,
    /// Observation and action dimensions, e.g. 17,6 (HalfCheetah).
    #[arg(long, value_name = "OBS,ACT", default_value = "17,6")]
    dims: String,
    /// Epochs per timed fit (early stopping off).
    #[arg(long, default_value_t = 3)]
    epochs: usize,
    /// Timed fits per path; the median is reported.
    #[arg(long, default_value_t = 1)]
    repeats: usize,
    #[arg(long, value_enum, default_value = "both")]
    path: FitPathArg,
    /// Also write the data as raw float32 files for scripts/bench_torch_model_fit.py.
    #[arg(long, value_name = "DIR")]
    write_data: Option<PathBuf>,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
pub(crate) struct BenchPlanArgs {
    /// Observation and action dimensions, e.g. 17,6 (HalfCheetah).
    #[arg(long, value_name = "OBS,ACT", default_value = "17,6")]
    env_dims: String,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

/// `OBS,ACT` of `flag`, both at least 1 and at most [`loop_rl::bench_plan::MAX_ENV_DIM`].
fn parse_dims(flag: &str, text: &str) -> anyhow::Result<(usize, usize)> {
    let dims: Vec<usize> = text
        .split(',')
        .map(|v| v.trim().parse::<usize>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("{flag} {text}: expected OBS,ACT, e.g. 17,6"))?;
    let [obs, act] = dims[..] else {
        bail!("{flag} {text}: expected OBS,ACT, e.g. 17,6");
    };
    if obs == 0 || act == 0 {
        bail!("{flag} {text}: dimensions must be at least 1");
    }
    Ok((obs, act))
}

pub(crate) fn cmd_bench_plan(args: BenchPlanArgs) -> anyhow::Result<()> {
    let (obs, act) = parse_dims("--env-dims", &args.env_dims)?;
    loop_rl::bench_plan::bench_plan(obs, act, args.json)?;
    Ok(())
}

pub(crate) fn cmd_bench_fit(args: BenchFitArgs) -> anyhow::Result<()> {
    let (obs, act) = parse_dims("--dims", &args.dims)?;
    let max = loop_rl::bench_plan::MAX_ENV_DIM;
    if obs > max || act > max {
        bail!("--dims {}: each dimension must be at most {max}", args.dims);
    }
    if let Some(dir) = &args.write_data {
        write_raw(
            &synthetic_transitions(args.rows, obs, act, 0),
            dir,
            &ModelConfig::default(),
        )?;
    }
    let paths = match args.path {
        FitPathArg::Both => vec![FitPath::Fused, FitPath::Reference],
        FitPathArg::Fused => vec![FitPath::Fused],
        FitPathArg::Reference => vec![FitPath::Reference],
    };
    let opts = BenchFitOptions {
        rows: args.rows,
        obs_dim: obs,
        act_dim: act,
        epochs: args.epochs,
        repeats: args.repeats,
        paths,
    };
    let timings = bench_fit(&opts)?;
    let cfg = ModelConfig::default();
    let threads = rayon::current_num_threads();
    let ratio = match timings.as_slice() {
        [f, r] => Some(f.seconds_per_epoch / r.seconds_per_epoch),
        _ => None,
    };
    if args.json {
        let mut obj = serde_json::json!({
            "bench": "fit",
            "rows": args.rows,
            "obs_dim": obs,
            "act_dim": act,
            "epochs": args.epochs,
            "repeats": args.repeats,
            "members": cfg.ensemble_size,
            "hidden": cfg.hidden,
            "batch_size": cfg.batch_size,
            "threads": threads,
        });
        for t in &timings {
            obj[path_name(t.path)] = serde_json::json!({
                "seconds_per_epoch": t.seconds_per_epoch,
                "samples": t.samples,
                "gflops": t.gflops,
                "elite_holdout_mse": t.elite_holdout_mse,
            });
        }
        if let Some(r) = ratio {
            obj["fused_over_reference"] = serde_json::json!(r);
        }
        println!("{obj}");
    } else {
        println!(
            "bench fit: {} transitions ({obs}+{act} dims), {} members x {:?} SiLU, batch {}, {} epochs per fit, {} fit(s) per path, {threads} threads",
            args.rows, cfg.ensemble_size, cfg.hidden, cfg.batch_size, args.epochs, args.repeats
        );
        for t in &timings {
            println!(
                "{:<10} {:>8.3} s/epoch  {:>6.1} GFLOP/s  elite hold-out MSE {:.4e}",
                path_name(t.path),
                t.seconds_per_epoch,
                t.gflops,
                t.elite_holdout_mse
            );
        }
        if let Some(r) = ratio {
            println!("fused / reference time: {r:.2}");
        }
    }
    Ok(())
}

pub(crate) fn cmd_bench(command: BenchCommand) -> anyhow::Result<()> {
    // 0: rayon's own choice (RAYON_NUM_THREADS, else every core), with this thread a worker.
    crate::common::set_threads(0)?;
    match command {
        BenchCommand::Plan(args) => cmd_bench_plan(args),
        BenchCommand::Fit(args) => cmd_bench_fit(args),
    }
}
