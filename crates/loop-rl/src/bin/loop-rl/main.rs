//! The `loop-rl` command-line tool.

mod bench;
mod common;
mod config;
mod dataset;
mod diagnose;
mod env;
mod eval;
mod grid;
mod model;
mod offline;
mod report;
mod train;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

use bench::{BenchCommand, cmd_bench};
use config::{ConfigCommand, cmd_config};
use dataset::{DatasetCommand, cmd_dataset};
use diagnose::{DiagnoseArgs, cmd_diagnose};
use env::{EnvCommand, cmd_env};
use eval::{EvalArgs, cmd_eval};
use grid::{GridArgs, cmd_grid};
use model::{ModelCommand, cmd_model};
use offline::{OfflineCommand, cmd_offline};
use report::{ReportArgs, cmd_report};
use train::{TrainArgs, cmd_train};

/// LOOP — Learning Off-Policy with Online Planning (Sikchi, Zhou, Held; CoRL 2021).
#[derive(Parser)]
#[command(name = "loop-rl", version, about, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Train an agent; writes config, metrics, log and checkpoints into a run directory.
    Train(TrainArgs),
    /// Inspect and roll out environments.
    #[command(subcommand)]
    Env(EnvCommand),
    /// Evaluate the latest checkpoint of a run with deterministic episodes.
    Eval(EvalArgs),
    /// Theorem 1 in numbers for a LOOP run: its value and model errors on evaluation episodes
    /// and the bound on the H-step lookahead policy's gap as a function of H.
    Diagnose(DiagnoseArgs),
    /// Show the resolved configuration, or the presets.
    #[command(subcommand)]
    Config(ConfigCommand),
    /// Fit the dynamics ensemble on transitions or a dataset, or evaluate a fitted one.
    #[command(subcommand)]
    Model(ModelCommand),
    /// Benchmarks.
    #[command(subcommand)]
    Bench(BenchCommand),
    /// Learning curves (mean ± std over seeds, one line per algorithm, one plot per task) and
    /// tables of returns at chosen steps, from run directories.
    Report(ReportArgs),
    /// Offline datasets: make them the D4RL way from our own SAC, or describe one.
    #[command(subcommand)]
    Dataset(DatasetCommand),
    /// LOOP offline: sweep ARC-offline's settings on a trained run, or tabulate runs (Table 5).
    #[command(subcommand)]
    Offline(OfflineCommand),
    /// Grids of runs (tasks × algorithms × variants × seeds): run them here or as a Slurm job
    /// array, see where they stand (`grid status`); run again to continue.
    Grid(GridArgs),
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Train(args) => cmd_train(args),
        Command::Eval(args) => cmd_eval(args),
        Command::Diagnose(args) => cmd_diagnose(args),
        Command::Env(command) => cmd_env(command),
        Command::Config(command) => cmd_config(command),
        Command::Model(command) => cmd_model(command),
        Command::Bench(command) => cmd_bench(command),
        Command::Report(args) => cmd_report(args),
        Command::Dataset(command) => cmd_dataset(command),
        Command::Offline(command) => cmd_offline(command),
        Command::Grid(args) => cmd_grid(args),
    }
}

fn main() -> ExitCode {
    // A closed pipe (`loop-rl dataset info FILE | head`) ends the process quietly, as it does
    // other Unix tools, instead of a panic in println!.
    // SAFETY: before any other thread exists; SIG_DFL is a valid disposition for SIGPIPE.
    unsafe { libc::signal(libc::SIGPIPE, libc::SIG_DFL) };
    // SAFETY: first thing in main, before any other thread exists.
    unsafe { loop_nn::init_threading(None) };
    // SAFETY: before any other thread exists or anything has loaded a MuJoCo model.
    unsafe { loop_envs::mujoco::print_each_warning_once() };
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) if !e.use_stderr() => e.exit(),
        Err(e) => {
            // One line, like every other error: clap's message up to its usage text.
            let text = e.render().to_string();
            let message: Vec<&str> = text
                .lines()
                .map(str::trim)
                .take_while(|l| !l.starts_with("Usage:") && !l.starts_with("For more information"))
                .filter(|l| !l.is_empty())
                .collect();
            let message = message.join(" ");
            eprintln!(
                "error: {} (see --help)",
                message.trim_start_matches("error: ")
            );
            return ExitCode::from(2);
        }
    };
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            let chain: Vec<String> = e.chain().map(|c| c.to_string()).collect();
            eprintln!("error: {}", chain.join(": "));
            ExitCode::from(2)
        }
    }
}
