//! `loop-rl model fit|eval`.

use std::path::PathBuf;

use clap::{Args, Subcommand};

use crate::common::*;

#[derive(Subcommand)]
pub(crate) enum ModelCommand {
    /// Train a dynamics ensemble (config section `model`) and write a model directory.
    Fit(ModelFitArgs),
    /// Print the 1-step MSE per member and the k-step open-loop error (k = 1, 3, 10).
    Eval(ModelEvalArgs),
}

#[derive(Args)]
pub(crate) struct ModelFitArgs {
    /// Transitions: an .npz with obs [N, obs_dim], actions [N, act_dim], rewards [N], next_obs
    /// [N, obs_dim], terminated [N]; or a dataset (D4RL .hdf5, Minari directory, D4RL-layout .npz).
    #[arg(long, value_name = "FILE")]
    data: PathBuf,
    /// The model directory to write (weights, normaliser, elites, config).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Replace an existing model directory --out (once the new one is completely written).
    #[arg(long)]
    force: bool,
    /// Master seed (run.seed).
    #[arg(long, value_parser = parse_seed, allow_hyphen_values = true)]
    seed: Option<u64>,
    #[command(flatten)]
    config: ConfigArgs,
}

#[derive(Args)]
pub(crate) struct ModelEvalArgs {
    /// A model directory written by `loop-rl model fit`.
    #[arg(long, value_name = "DIR")]
    model: PathBuf,
    /// Transitions or a dataset (as for `model fit`).
    #[arg(long, value_name = "FILE")]
    data: PathBuf,
}

pub(crate) fn cmd_model(command: ModelCommand) -> anyhow::Result<()> {
    match command {
        ModelCommand::Fit(args) => {
            let mut flags: Vec<(&str, toml::Value)> = Vec::new();
            if let Some(seed) = args.seed {
                flags.push(("run.seed", toml_u64(seed)?));
            }
            let config = resolve(&args.config, &flags)?;
            // SAFETY: no other thread exists yet in this command.
            unsafe { loop_nn::init_threading(Some(config.run.threads)) };
            loop_rl::model::cli::fit_command(&args.data, &args.out, &config, args.force)?;
        }
        ModelCommand::Eval(args) => {
            // SAFETY: no other thread exists yet in this command.
            unsafe { loop_nn::init_threading(None) };
            loop_rl::model::cli::eval_command(&args.model, &args.data)?;
        }
    }
    Ok(())
}
