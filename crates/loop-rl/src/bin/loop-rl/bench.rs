//! `loop-rl bench plan`.

use anyhow::{Context, bail};
use clap::{Args, Subcommand};

#[derive(Subcommand)]
pub(crate) enum BenchCommand {
    /// ARC with the paper's Table 3 settings on random networks: hz, ms_per_call, gflops.
    Plan(BenchPlanArgs),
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

pub(crate) fn cmd_bench_plan(args: BenchPlanArgs) -> anyhow::Result<()> {
    let dims: Vec<usize> = args
        .env_dims
        .split(',')
        .map(|v| v.trim().parse::<usize>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("--env-dims {}: expected OBS,ACT, e.g. 17,6", args.env_dims))?;
    let [obs, act] = dims[..] else {
        bail!("--env-dims {}: expected OBS,ACT, e.g. 17,6", args.env_dims);
    };
    if obs == 0 || act == 0 {
        bail!(
            "--env-dims {}: dimensions must be at least 1",
            args.env_dims
        );
    }
    loop_rl::bench_plan::bench_plan(obs, act, args.json)?;
    Ok(())
}

pub(crate) fn cmd_bench(command: BenchCommand) -> anyhow::Result<()> {
    match command {
        BenchCommand::Plan(args) => cmd_bench_plan(args),
    }
}
