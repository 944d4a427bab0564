//! `loop-rl dataset make|info`.

use std::path::{Path, PathBuf};

use anyhow::bail;
use clap::{Args, Subcommand};

use loop_rl::agents;
use loop_rl::config::Config;
use loop_rl::train::{self, RunDir, build_env, train_online};

use crate::common::*;

#[derive(Subcommand)]
pub(crate) enum DatasetCommand {
    /// Make D4RL-style datasets (random, medium, medium-replay, medium-expert, expert) for a task
    /// from a SAC run (trained here, or resumed, unless --source holds a finished one).
    Make(Box<DatasetMakeArgs>),
    /// Rows, episodes, returns, reference scores and metadata of a dataset file.
    Info(DatasetInfoArgs),
}

#[derive(Args)]
pub(crate) struct DatasetMakeArgs {
    /// Task id (env.id), e.g. HalfCheetah-v5.
    #[arg(long)]
    env: String,
    /// Which datasets, comma-separated, or `all`.
    #[arg(long, default_value = "all")]
    kind: String,
    /// Rows of the random, medium and expert datasets (D4RL: 1M; medium-expert has twice this,
    /// medium-replay as many as SAC took to reach the medium policy).
    #[arg(long, default_value_t = 100_000)]
    size: usize,
    /// Environment steps of the SAC run that yields the expert and medium policies.
    #[arg(long, default_value_t = 100_000)]
    sac_steps: usize,
    /// Evaluate (and snapshot) the SAC policy every this many steps: the medium policy is the
    /// snapshot nearest the target.
    #[arg(long, default_value_t = 5_000)]
    eval_every: usize,
    /// The medium policy's place between random (0) and expert (1) returns.
    #[arg(long, default_value_t = 0.4)]
    medium_fraction: f64,
    /// Episodes that measure the random and expert reference returns.
    #[arg(long, default_value_t = 10)]
    reference_episodes: usize,
    /// Seed of the SAC run and of every rollout.
    #[arg(long, default_value_t = 0, value_parser = parse_seed, allow_hyphen_values = true)]
    seed: u64,
    /// Output directory [default: datasets/<task>].
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// The SAC run directory [default: <out>/sac-source-seed<seed>].
    #[arg(long, value_name = "RUN_DIR")]
    source: Option<PathBuf>,
    /// File format: hdf5 (D4RL's layout) or npz.
    #[arg(long, default_value = "hdf5")]
    format: String,
    #[command(flatten)]
    config: ConfigArgs,
}

#[derive(Args)]
pub(crate) struct DatasetInfoArgs {
    /// A D4RL .hdf5, a Minari dataset directory (or its main_data.hdf5), or an .npz.
    #[arg(value_name = "FILE")]
    path: PathBuf,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
}

pub(crate) fn cmd_dataset(command: DatasetCommand) -> anyhow::Result<()> {
    match command {
        DatasetCommand::Info(args) => cmd_dataset_info(args),
        DatasetCommand::Make(args) => cmd_dataset_make(*args),
    }
}

pub(crate) fn cmd_dataset_info(args: DatasetInfoArgs) -> anyhow::Result<()> {
    let data = loop_rl::data::Dataset::read(&args.path)?;
    let info = data.info();
    let refs = data.reference_scores();
    let score = refs
        .as_ref()
        .map(|r| loop_rl::data::normalised_score(info.return_mean, r));
    if args.json {
        let v = serde_json::json!({
            "path": args.path,
            "info": info,
            "meta": data.meta,
            "reference_scores": refs,
            "normalised_mean_return": score,
        });
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    let m = &data.meta;
    println!("{}", args.path.display());
    println!(
        "  task:         {}",
        m.env_id.as_deref().unwrap_or("(not recorded)")
    );
    if let Some(kind) = &m.kind {
        println!("  kind:         {kind}");
    }
    println!(
        "  rows:         {} (obs dim {}, action dim {}; next_observations {})",
        info.rows,
        info.obs_dim,
        info.act_dim,
        if info.has_next_observations {
            "stored"
        } else {
            "from the next row"
        }
    );
    println!(
        "  episodes:     {} (length {} / {:.1} / {} min/mean/max; {} terminals, {} timeouts)",
        info.episodes,
        info.episode_len_min,
        info.episode_len_mean,
        info.episode_len_max,
        info.terminals,
        info.timeouts
    );
    println!(
        "  returns:      {:.2} ± {:.2} (min {:.2}, max {:.2})",
        info.return_mean, info.return_std, info.return_min, info.return_max
    );
    match (&refs, score) {
        (Some(r), Some(s)) => {
            println!(
                "  references:   random {:.2}, expert {:.2} ({})",
                r.min, r.max, r.source
            );
            println!("  normalised:   {s:.1} (mean episode return)");
        }
        _ => {
            println!("  references:   none (no reference scores in the file, and not a D4RL task)")
        }
    }
    for (name, ret) in &m.policy_returns {
        let steps = m
            .policy_steps
            .get(name)
            .map(|s| format!(" after {s} SAC steps"))
            .unwrap_or_default();
        println!("  policy:       {name}: evaluation return {ret:.2}{steps}");
    }
    if let Some(size) = m.size {
        println!("  size:         {size} rows per behaviour policy requested");
    }
    if let Some(seed) = m.seed {
        println!("  seed:         {seed}");
    }
    if let Some(source) = &m.source {
        println!("  source:       {source}");
    }
    Ok(())
}

pub(crate) fn cmd_dataset_make(args: DatasetMakeArgs) -> anyhow::Result<()> {
    use loop_rl::train::make_dataset::{Kind, MakeSpec, make};
    let flags: Vec<(&str, toml::Value)> = vec![
        ("env.id", args.env.clone().into()),
        ("run.algo", "sac".into()),
        ("run.steps", (args.sac_steps as i64).into()),
        ("run.seed", toml_u64(args.seed)?),
        ("run.eval_every", (args.eval_every as i64).into()),
        ("run.policy_snapshots", true.into()),
    ];
    let config = resolve(&args.config, &flags)?;
    let kinds = Kind::parse_list(&args.kind)?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("datasets").join(args.env.to_ascii_lowercase()));
    let source = args
        .source
        .clone()
        .unwrap_or_else(|| out.join(format!("sac-source-seed{}", args.seed)));
    let spec = MakeSpec {
        config: config.clone(),
        kinds,
        out_dir: out,
        source_run: source,
        size: args.size,
        medium_fraction: args.medium_fraction,
        reference_episodes: args.reference_episodes,
        format: args.format.clone(),
    };
    spec.validate()?;
    // Check the task before anything is written.
    build_env(&config)?;
    set_threads(config.run.threads)?;
    install_stop_handler()?;
    let made = make(
        &spec,
        |config, dir| {
            train_source(config, dir).map_err(|e| loop_rl::Error::Input(format!("{e:#}")))
        },
        |line| eprintln!("{line}"),
    )?;
    println!("datasets for {}:", config.env.id);
    for m in &made {
        println!(
            "  {:<14} {} ({} rows, {} episodes, mean return {:.2})",
            m.kind.name(),
            m.path.display(),
            m.rows,
            m.episodes,
            m.mean_return
        );
    }
    println!("describe one with: loop-rl dataset info FILE");
    Ok(())
}

/// Trains (or resumes) the SAC run behind `dataset make` in `dir`; an interruption keeps its
/// checkpoint, and the same command continues it.
pub(crate) fn train_source(config: &Config, dir: &Path) -> anyhow::Result<()> {
    let start = if dir.join("config.toml").exists() {
        // The source run's own config, trained to the requested total; a finished one is reused.
        let (run, _) = RunDir::open(dir)?;
        if let Some((_, state)) = run.latest_checkpoint()?
            && state.step >= config.run.steps
        {
            return Ok(());
        }
        drop(run);
        train::start_resume(dir, Some(config.run.steps), true)?
    } else {
        train::start_new(config.clone(), dir)?
    };
    let train::Start {
        config,
        run,
        resume,
        ..
    } = start;
    let env = build_env(&config)?;
    let mut agent = agents::build(&config, env.as_ref())?;
    drop(env);
    init_log(&run.log_file())?;
    let summary = train_online(&config, agent.as_mut(), &run, resume, &train::INTERRUPTED)?;
    if summary.interrupted {
        bail!(
            "interrupted after {} SAC steps; the run is checkpointed in {}: run the same command again to continue",
            summary.steps,
            run.path.display()
        );
    }
    Ok(())
}
