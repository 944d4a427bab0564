//! The `loop-rl` command-line tool.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, bail};
use clap::{Args, Parser, Subcommand};
use ndarray::{Array1, Array2};

use loop_envs::ActionRepeat;
use loop_envs::render::Renderer;
use loop_rl::agents;
use loop_rl::config::{Config, PRESETS};
use loop_rl::io::{Npz, read_npy};
use loop_rl::report::plot;
use loop_rl::rollout::rollout;
use loop_rl::seeding::Seeds;
use loop_rl::train::{self, RunDir, build_env, evaluate, evaluate_extras, run_dir, train_online};
use loop_rl::video;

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
}

#[derive(Subcommand)]
enum OfflineCommand {
    /// Evaluate a grid of ARC-offline settings (appendix C.3) on a trained loop-crr / loop-plas
    /// run, a few validation episodes each; rank them and re-evaluate the best on the run's own
    /// evaluation episodes.
    Sweep(SweepArgs),
    /// Base learner vs LOOP on top of it in normalised scores, per dataset and task, mean ± std
    /// over seeds (the appendix's Table 5), from loop-crr / loop-plas run directories.
    Table(OfflineTableArgs),
}

#[derive(Args)]
struct SweepArgs {
    /// The run directory (train --algo loop-crr or loop-plas).
    run: PathBuf,
    /// Horizons h.
    #[arg(long, value_delimiter = ',', default_values_t = [2usize, 4, 10])]
    horizon: Vec<usize>,
    /// 1/η values (the factor of R in exp((1/η)(R − max R)), as Table 4 lists it).
    #[arg(long, value_delimiter = ',', default_values_t = [0.01, 0.03, 0.1, 1.0, 3.0, 10.0])]
    inv_eta: Vec<f64>,
    /// β_pess values.
    #[arg(long, value_delimiter = ',', default_values_t = [0.0, 0.5, 1.0, 5.0])]
    beta_pess: Vec<f64>,
    /// σ values of the actor noise (the authors' grid; it covers Table 4's σ).
    #[arg(long, value_delimiter = ',', default_values_t = [0.01, 0.05, 0.1, 0.2, 0.4, 0.8])]
    sigma: Vec<f64>,
    /// Action-smoothing β values (planner.action_smoothing; the authors' grid: 0,0.2).
    #[arg(long, value_delimiter = ',', default_values_t = [0.0])]
    smoothing: Vec<f64>,
    /// Pessimism statistics that β_pess multiplies (planner.pessimism): member-variance (the
    /// appendix's), particle-std (the authors' code's).
    #[arg(long, value_delimiter = ',', default_value = "member-variance")]
    pessimism: Vec<loop_rl::config::Pessimism>,
    /// Validation episodes per setting (seeds apart from the run's evaluation seeds).
    #[arg(long, default_value_t = 2)]
    episodes: usize,
    /// Output directory [default: RUN/sweep]; an existing sweep.csv there is continued.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
}

#[derive(Args)]
struct OfflineTableArgs {
    /// Run directories, or folders that contain them.
    #[arg(required = true)]
    runs: Vec<PathBuf>,
    /// Also write offline_table.md and offline_table.csv into DIR.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
}

fn cmd_offline(command: OfflineCommand) -> anyhow::Result<()> {
    match command {
        OfflineCommand::Sweep(args) => {
            set_threads(1)?;
            install_stop_handler()?;
            let grid = train::SweepGrid {
                horizon: args.horizon,
                inv_eta: args.inv_eta,
                beta_pess: args.beta_pess,
                sigma: args.sigma,
                smoothing: args.smoothing,
                pessimism: args.pessimism,
            };
            let s = train::offline_sweep(
                &args.run,
                &grid,
                args.episodes,
                args.out.as_deref(),
                &train::INTERRUPTED,
            )?;
            println!("results: {}", s.csv.display());
            if s.interrupted {
                println!(
                    "interrupted after {} settings; the same command continues the sweep",
                    s.rows.len()
                );
                std::process::exit(130);
            }
            if let Some((best, loop_r, base_r)) = s.best_held_out {
                println!(
                    "best: h {} 1/η {} β_pess {} ({}) σ {} smoothing {} ({}); on the run's evaluation episodes LOOP {loop_r:.2}, base {base_r:.2}",
                    best.horizon,
                    best.inv_eta,
                    best.beta_pess,
                    best.pessimism.as_str(),
                    best.sigma,
                    best.smoothing,
                    best.flags()
                );
            }
            if let Some(md) = &s.markdown {
                println!("table: {}", md.display());
            }
            Ok(())
        }
        OfflineCommand::Table(args) => {
            let found = loop_rl::report::offline::collect(&args.runs)?;
            for u in &found.unfinished {
                eprintln!(
                    "skipped unfinished run {}: last evaluated at step {} of {} (continue it with `loop-rl train --resume {}`)",
                    u.dir.display(),
                    u.evaluated_at,
                    u.steps,
                    u.dir.display()
                );
            }
            for d in &found.unscored {
                eprintln!(
                    "skipped finished run {}: no normalised scores (its dataset records no reference scores and is not a D4RL task)",
                    d.display()
                );
            }
            let (md, csv) = loop_rl::report::offline::table(&found.results);
            print!("{md}");
            if let Some(dir) = &args.out {
                std::fs::create_dir_all(dir)
                    .with_context(|| format!("creating {}", dir.display()))?;
                for (name, text) in [("offline_table.md", &md), ("offline_table.csv", &csv)] {
                    let path = dir.join(name);
                    std::fs::write(&path, text)
                        .with_context(|| format!("writing {}", path.display()))?;
                    println!("wrote {}", path.display());
                }
            }
            Ok(())
        }
    }
}

#[derive(Subcommand)]
enum DatasetCommand {
    /// Make D4RL-style datasets (random, medium, medium-replay, medium-expert, expert) for a task
    /// from a SAC run (trained here, or resumed, unless --source holds a finished one).
    Make(Box<DatasetMakeArgs>),
    /// Rows, episodes, returns, reference scores and metadata of a dataset file.
    Info(DatasetInfoArgs),
}

#[derive(Args)]
struct DatasetMakeArgs {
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
struct DatasetInfoArgs {
    /// A D4RL .hdf5, a Minari dataset directory (or its main_data.hdf5), or an .npz.
    #[arg(value_name = "FILE")]
    path: PathBuf,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
}

fn cmd_dataset(command: DatasetCommand) -> anyhow::Result<()> {
    match command {
        DatasetCommand::Info(args) => cmd_dataset_info(args),
        DatasetCommand::Make(args) => cmd_dataset_make(*args),
    }
}

fn cmd_dataset_info(args: DatasetInfoArgs) -> anyhow::Result<()> {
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

fn cmd_dataset_make(args: DatasetMakeArgs) -> anyhow::Result<()> {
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
fn train_source(config: &Config, dir: &Path) -> anyhow::Result<()> {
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

#[derive(Args)]
struct ReportArgs {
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

fn cmd_report(args: ReportArgs) -> anyhow::Result<()> {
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

#[derive(Subcommand)]
enum BenchCommand {
    /// ARC with the paper's Table 3 settings on random networks: hz, ms_per_call, gflops.
    Plan(BenchPlanArgs),
}

#[derive(Args)]
struct BenchPlanArgs {
    /// Observation and action dimensions, e.g. 17,6 (HalfCheetah).
    #[arg(long, value_name = "OBS,ACT", default_value = "17,6")]
    env_dims: String,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

fn cmd_bench_plan(args: BenchPlanArgs) -> anyhow::Result<()> {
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

#[derive(Args)]
struct EvalArgs {
    /// The run directory.
    #[arg(long, value_name = "DIR")]
    run: PathBuf,
    /// Episodes [default: the run's run.eval_episodes].
    #[arg(long)]
    episodes: Option<usize>,
    /// Seed of the first episode (episode k uses seed + k) [default: the run's evaluation seed].
    #[arg(long, value_parser = parse_seed, allow_hyphen_values = true)]
    seed: Option<u64>,
    /// Also record the first episode's seed as a video: .gif, .mp4 (needs ffmpeg) or .png (the
    /// last frame), one frame per step at the task's rate, the return on the last frame.
    #[arg(long, value_name = "OUT.gif|OUT.mp4|OUT.png")]
    video: Option<PathBuf>,
    /// Record only the first N steps of the video's episode.
    #[arg(long, value_name = "N", requires = "video")]
    video_steps: Option<usize>,
    #[command(flatten)]
    frame: FrameArgs,
}

/// The size of video frames.
#[derive(Args, Clone)]
struct FrameArgs {
    /// Frame width in pixels (at most 640).
    #[arg(long, default_value_t = loop_rl::video::DEFAULT_WIDTH)]
    width: usize,
    /// Frame height in pixels (at most 480).
    #[arg(long, default_value_t = loop_rl::video::DEFAULT_HEIGHT)]
    height: usize,
}

/// The layers that make a config: defaults ← preset ← file ← flags ← `--set`.
#[derive(Args, Clone, Default)]
struct ConfigArgs {
    /// A named preset (`loop-rl config presets` lists them).
    #[arg(long)]
    preset: Option<String>,
    /// A TOML config file; keys it does not name keep their defaults.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Override one key, e.g. `--set planner.horizon=4` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    overrides: Vec<String>,
}

#[derive(Args)]
struct TrainArgs {
    /// Algorithm (run.algo): `loop-sac`, `sac`, `sac-evalloop`, `pets`, `safeloop`, `ppo-lag`,
    /// `random`; offline (with --dataset): `crr`, `plas`, `loop-crr`, `loop-plas`.
    #[arg(long)]
    algo: Option<String>,
    /// Task id (env.id), e.g. Pendulum-v1 (`loop-rl env list`); offline, default: the dataset's.
    #[arg(long)]
    env: Option<String>,
    /// The dataset of an offline algorithm (offline.dataset): D4RL .hdf5, Minari directory, .npz.
    #[arg(long, value_name = "FILE", conflicts_with = "resume")]
    dataset: Option<PathBuf>,
    /// Environment steps (run.steps; gradient steps for offline algorithms); with --resume, the
    /// new total.
    #[arg(long)]
    steps: Option<usize>,
    /// Master seed (run.seed).
    #[arg(long, value_parser = parse_seed, allow_hyphen_values = true)]
    seed: Option<u64>,
    /// Run directory [default: runs/<task>/<algo>/<seed>-<timestamp>].
    #[arg(long, value_name = "DIR", conflicts_with = "resume")]
    out: Option<PathBuf>,
    /// Continue the run in DIR from its latest checkpoint, with its own config.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["algo", "env", "seed", "preset", "config", "overrides"])]
    resume: Option<PathBuf>,
    /// With --resume: start with an empty replay buffer instead of the saved one.
    #[arg(long, requires = "resume")]
    no_buffer: bool,
    #[command(flatten)]
    config: ConfigArgs,
}

#[derive(Subcommand)]
enum EnvCommand {
    /// Every registered task with its dimensions, action bounds and episode length.
    List,
    /// Set a physical state, apply fixed actions, write the trajectory as .npz.
    Rollout(RolloutArgs),
    /// Apply fixed actions from a reset (or a set state) and write the episode as a video.
    Render(RenderArgs),
}

#[derive(Args)]
struct RenderArgs {
    /// Task id (a MuJoCo task).
    #[arg(long)]
    env: String,
    /// The actions: a float32 .npy array [T, act_dim].
    #[arg(long, value_name = "ACTIONS.npy")]
    actions: PathBuf,
    /// Start from this physical state (a float64 .npy vector) instead of the reset's.
    #[arg(long, value_name = "STATE.npy")]
    init_state: Option<PathBuf>,
    /// Seed of the reset.
    #[arg(long, default_value_t = 0, value_parser = parse_seed, allow_hyphen_values = true)]
    seed: u64,
    /// Action repeat (env.action_repeat): each action held for this many task steps.
    #[arg(long, default_value_t = 1)]
    action_repeat: usize,
    /// The video: .gif, .mp4 (needs ffmpeg) or .png (the last frame).
    #[arg(long, value_name = "OUT.gif|OUT.mp4|OUT.png")]
    out: PathBuf,
    #[command(flatten)]
    frame: FrameArgs,
}

#[derive(Args)]
struct RolloutArgs {
    /// Task id.
    #[arg(long)]
    env: String,
    /// The physical state: a float64 .npy vector (MuJoCo tasks: qpos ++ qvel).
    #[arg(long, value_name = "STATE.npy")]
    init_state: PathBuf,
    /// The actions: a float32 .npy array [T, act_dim].
    #[arg(long, value_name = "ACTIONS.npy")]
    actions: PathBuf,
    /// Output .npz with obs [T+1, obs_dim] f64, reward [T] f64, terminated [T] bool, truncated [T] bool.
    #[arg(long, value_name = "OUT.npz")]
    out: PathBuf,
}

#[derive(Subcommand)]
enum ConfigCommand {
    /// Print the resolved config as TOML.
    Show(ConfigArgs),
    /// List the presets.
    Presets,
}

#[derive(Subcommand)]
enum ModelCommand {
    /// Train a dynamics ensemble (config section `model`) and write a model directory.
    Fit(ModelFitArgs),
    /// Print the 1-step MSE per member and the k-step open-loop error (k = 1, 3, 10).
    Eval(ModelEvalArgs),
}

#[derive(Args)]
struct ModelFitArgs {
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
struct ModelEvalArgs {
    /// A model directory written by `loop-rl model fit`.
    #[arg(long, value_name = "DIR")]
    model: PathBuf,
    /// Transitions or a dataset (as for `model fit`).
    #[arg(long, value_name = "FILE")]
    data: PathBuf,
}

fn cmd_model(command: ModelCommand) -> anyhow::Result<()> {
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

fn resolve(args: &ConfigArgs, flags: &[(&str, toml::Value)]) -> anyhow::Result<Config> {
    Ok(resolve_noted(args, flags)?.config)
}

/// The library's resolution of the layers (with the planner preset it chose, if any).
fn resolve_noted(
    args: &ConfigArgs,
    flags: &[(&str, toml::Value)],
) -> anyhow::Result<train::Resolved> {
    let layers = train::Layers {
        preset: args.preset.clone(),
        file: args.config.clone(),
        flags: flags
            .iter()
            .map(|(k, v)| (k.to_string(), v.clone()))
            .collect(),
        overrides: args.overrides.clone(),
    };
    Ok(train::resolve(&layers)?)
}

fn planner_preset_note(name: &str) -> String {
    format!("planner preset: {name} (pass --preset to choose another)")
}

fn cmd_train(args: TrainArgs) -> anyhow::Result<()> {
    if args.no_buffer && args.resume.is_none() {
        bail!(
            "--no-buffer applies to --resume DIR only (the resumed run starts with an empty replay buffer): add --resume DIR or drop --no-buffer"
        );
    }
    let start = match &args.resume {
        Some(dir) => train::start_resume(dir, args.steps, !args.no_buffer)?,
        None => {
            let mut flags: Vec<(&str, toml::Value)> = Vec::new();
            if let Some(algo) = &args.algo {
                flags.push(("run.algo", algo.clone().into()));
            }
            if let Some(env) = &args.env {
                flags.push(("env.id", env.clone().into()));
            }
            if let Some(steps) = args.steps {
                flags.push(("run.steps", (steps as i64).into()));
            }
            if let Some(seed) = args.seed {
                flags.push(("run.seed", toml_u64(seed)?));
            }
            if let Some(path) = &args.dataset {
                flags.push(("offline.dataset", path.display().to_string().into()));
            }
            let resolved = resolve_noted(&args.config, &flags)?;
            if let Some(name) = &resolved.planner_preset {
                println!("{}", planner_preset_note(name));
            }
            let config = resolved.config;
            let out = args
                .out
                .clone()
                .unwrap_or_else(|| run_dir::default_path(&config));
            train::start_new(config, &out)?
        }
    };
    if let Some(note) = &start.note {
        println!("{note}");
    }
    let train::Start {
        config,
        run,
        resume,
        mut dataset,
        ..
    } = start;
    set_threads(config.run.threads)?;
    let env = build_env(&config)?;
    let spec = env.spec().clone();
    init_log(&run.log_file())?;
    install_stop_handler()?;

    let summary = if is_offline(&config) {
        let mut agent = agents::build_offline(&config, env.as_ref())?;
        drop(env);
        let (data, refs) = match dataset.take() {
            Some(loaded) => loaded,
            None => train::load_dataset(&config)?,
        };
        train::train_offline(
            &config,
            agent.as_mut(),
            &data,
            refs.as_ref(),
            &run,
            resume,
            &train::INTERRUPTED,
        )?
    } else {
        let mut agent = agents::build(&config, env.as_ref())?;
        drop(env);
        train_online(&config, agent.as_mut(), &run, resume, &train::INTERRUPTED)?
    };
    // A missing font must not cost the run its exit status: the metrics are already written.
    let plots = match plot::plot_run(
        &run.path,
        &spec.id,
        config.run.algo.as_str(),
        config.run.seed,
    ) {
        Ok(paths) => paths,
        Err(e) => {
            eprintln!("warning: no learning-curve plot: {e}");
            Vec::new()
        }
    };
    let result = match (summary.final_eval_return, summary.final_eval_std) {
        (Some(m), Some(s)) => format!("final evaluation return {m:.2} ± {s:.2}"),
        _ => "no evaluation in this session".into(),
    };
    println!(
        "{} {} on {} after {} steps: {result}",
        if summary.interrupted {
            "interrupted:"
        } else {
            "done:"
        },
        config.run.algo,
        spec.id,
        summary.steps
    );
    println!("run directory: {}", run.path.display());
    println!("  metrics:    {}", run.path.join("metrics.csv").display());
    println!("  config:     {}", run.path.join("config.toml").display());
    println!("  log:        {}", run.log_file().display());
    for p in &plots {
        println!("  plot:       {}", p.display());
    }
    if let Some(ckpt) = &summary.checkpoint {
        println!("  checkpoint: {}", ckpt.display());
    }
    if summary.interrupted {
        println!("resume with: loop-rl train --resume {}", run.path.display());
        std::process::exit(130);
    }
    Ok(())
}

fn cmd_eval(args: EvalArgs) -> anyhow::Result<()> {
    let (run, config) = RunDir::open(&args.run)?;
    let Some((checkpoint, state)) = run.latest_checkpoint()? else {
        bail!(
            "{} has no checkpoint yet (the run stopped before its first): continue it with `loop-rl train --resume {}`",
            args.run.display(),
            args.run.display()
        );
    };
    // A bad video name or size is reported before the evaluation runs.
    let mut renderer = match &args.video {
        Some(path) => {
            video::VideoFormat::from_path(path)?;
            Some(Renderer::new(args.frame.width, args.frame.height)?)
        }
        None => None,
    };
    set_threads(config.run.threads)?;
    let mut env = build_env(&config)?;
    let episodes = args.episodes.unwrap_or(config.run.eval_episodes);
    if episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let seed = args
        .seed
        .unwrap_or_else(|| Seeds::new(config.run.seed).seed("eval"));
    // Both kinds of agent may have extra policies (LOOP: the bare actor, the base learner).
    let mut online = None;
    let mut offline = None;
    let result = if is_offline(&config) {
        let mut agent = agents::build_offline(&config, env.as_ref())?;
        agent.load(&checkpoint, false)?;
        let result = evaluate(env.as_mut(), episodes, seed, |o, new, a| {
            agent.act_eval(o, new, a)
        })?;
        offline = Some(agent);
        result
    } else {
        let mut agent = agents::build(&config, env.as_ref())?;
        agent.load(&checkpoint, false)?;
        let result = evaluate(env.as_mut(), episodes, seed, |o, new, a| {
            agent.act_eval(o, new, a)
        })?;
        online = Some(agent);
        result
    };
    println!(
        "{} on {} at {} {} ({}): return {:.2} ± {:.2} over {episodes} episodes, mean length {:.1}",
        config.run.algo,
        config.env.id,
        if is_offline(&config) {
            "gradient step"
        } else {
            "step"
        },
        state.step,
        checkpoint.display(),
        result.mean_return(),
        result.std_return(),
        result.mean_length()
    );
    for (k, (r, l)) in result.returns.iter().zip(&result.lengths).enumerate() {
        println!("  episode {k}: return {r:.2}, length {l}");
    }
    // The agent's other policies on the same episodes (LOOP: the bare actor).
    let mut extras = Vec::new();
    if let Some(agent) = online.as_mut() {
        extras = evaluate_extras(env.as_mut(), agent.as_mut(), episodes, seed)?;
    }
    if let Some(agent) = offline.as_mut() {
        for (which, name) in agent.extra_evaluations().into_iter().enumerate() {
            let r = evaluate(env.as_mut(), episodes, seed, |o, new, a| {
                agent.act_eval_extra(which, o, new, a)
            })?;
            extras.push((name, r));
        }
    }
    for (name, extra) in extras {
        println!(
            "{name}: {:.2} ± {:.2} over {episodes} episodes",
            extra.mean_return(),
            extra.std_return()
        );
    }
    if let (Some(path), Some(renderer)) = (&args.video, renderer.as_mut()) {
        // The same deterministic policy as the evaluation, whichever kind of agent it is.
        let policy: video::BoxedPolicy<'_> = match (online.as_mut(), offline.as_mut()) {
            (Some(agent), _) => Box::new(|o, new, a| agent.act_eval(o, new, a)),
            (None, Some(agent)) => Box::new(|o, new, a| agent.act_eval(o, new, a)),
            (None, None) => unreachable!("one kind of agent was built"),
        };
        let recorded =
            video::record_policy(env.as_mut(), renderer, seed, args.video_steps, path, policy)?;
        print_recorded(path, &recorded);
    }
    Ok(())
}

fn print_recorded(path: &Path, r: &video::Recorded) {
    println!(
        "video: {} ({} frames at {:.4} fps; episode of {} steps, return {:.2}, cost {:.2})",
        path.display(),
        r.frames,
        r.fps,
        r.steps,
        r.episode_return,
        r.episode_cost
    );
}

fn cmd_env_render(args: RenderArgs) -> anyhow::Result<()> {
    // Checked before anything is built, so a wrong name costs nothing.
    video::VideoFormat::from_path(&args.out)?;
    let actions: Array2<f32> = read_npy(&args.actions, "float32 ('<f4')")?;
    let state: Option<Array1<f64>> = match &args.init_state {
        Some(p) => Some(read_npy(p, "float64 ('<f8')")?),
        None => None,
    };
    let env = loop_envs::make(&args.env)?;
    let mut env: Box<dyn loop_envs::Env> = if args.action_repeat > 1 {
        Box::new(ActionRepeat::new(env, args.action_repeat)?)
    } else if args.action_repeat == 0 {
        bail!("--action-repeat must be at least 1");
    } else {
        env
    };
    let mut renderer = Renderer::new(args.frame.width, args.frame.height)?;
    let recorded = video::record_actions(
        env.as_mut(),
        &mut renderer,
        args.seed,
        state.as_ref().map(|s| s.as_slice().expect("contiguous")),
        &actions,
        &args.out,
    )?;
    print_recorded(&args.out, &recorded);
    Ok(())
}

/// First Ctrl-C: stop at the next step boundary and checkpoint; second: exit now.
fn install_stop_handler() -> anyhow::Result<()> {
    ctrlc::set_handler(|| {
        if train::stop_requested() {
            std::process::exit(130);
        }
        train::request_stop();
    })
    .context("installing the Ctrl-C handler")
}

/// Whether the run's algorithm learns from a dataset (the offline loop).
fn is_offline(config: &Config) -> bool {
    train::setup::is_offline(config)
}

/// A seed as a TOML integer (TOML integers are signed 64-bit).
fn toml_u64(v: u64) -> anyhow::Result<toml::Value> {
    let v = i64::try_from(v)
        .map_err(|_| anyhow::anyhow!("--seed {v} is too large: at most {}", i64::MAX))?;
    Ok(v.into())
}

/// clap's parser of a seed: a non-negative integer, with an error that says so.
fn parse_seed(text: &str) -> Result<u64, String> {
    text.trim().parse::<u64>().map_err(|_| {
        format!("`{text}` is not a seed: a seed must be a non-negative integer (0, 1, 2, …)")
    })
}

/// The numerical kernels run on rayon's global pool: size it once per process.
fn set_threads(threads: usize) -> anyhow::Result<()> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build_global()
        .context("starting the thread pool")
}

fn init_log(path: &Path) -> anyhow::Result<()> {
    let file =
        std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    tracing_subscriber::fmt()
        .with_writer(std::sync::Mutex::new(file))
        .with_ansi(false)
        .with_target(false)
        .init();
    Ok(())
}

fn cmd_env_list() -> anyhow::Result<()> {
    // Rows first, so that the bounds column can widen for its widest entry.
    let mut rows = Vec::new();
    for entry in loop_envs::registry::entries() {
        let env = match (entry.build)() {
            Ok(env) => env,
            Err(e) => {
                rows.push(Err(format!("{:<28} unavailable: {e}", entry.id)));
                continue;
            }
        };
        let spec = env.spec();
        let (lo, hi) = (&spec.action_space.low, &spec.action_space.high);
        let uniform = lo.iter().all(|v| *v == lo[0]) && hi.iter().all(|v| *v == hi[0]);
        // Action spaces are float32 (as in Gymnasium): print them at that precision.
        let f32s = |v: &[f64]| v.iter().map(|x| *x as f32).collect::<Vec<_>>();
        let bounds = if uniform {
            format!("[{}, {}]^{}", lo[0] as f32, hi[0] as f32, lo.len())
        } else {
            format!("{:?}..{:?}", f32s(lo), f32s(hi))
        };
        rows.push(Ok((
            entry.id,
            spec.obs_dim(),
            spec.act_dim(),
            bounds,
            entry.max_episode_steps,
        )));
    }
    // 28 as before, wider only when some task's bounds need it.
    let width = rows
        .iter()
        .filter_map(|r| r.as_ref().ok().map(|r| r.3.chars().count()))
        .fold(28, usize::max);
    println!(
        "{:<28} {:>7} {:>7} {:>width$} {:>8}",
        "id", "obs_dim", "act_dim", "action bounds", "max_steps"
    );
    for row in rows {
        match row {
            Ok((id, obs, act, bounds, steps)) => {
                println!("{id:<28} {obs:>7} {act:>7} {bounds:>width$} {steps:>8}")
            }
            Err(line) => println!("{line}"),
        }
    }
    Ok(())
}

fn cmd_env_rollout(args: RolloutArgs) -> anyhow::Result<()> {
    let state: Array1<f64> = read_npy(&args.init_state, "float64 ('<f8')")?;
    let actions: Array2<f32> = read_npy(&args.actions, "float32 ('<f4')")?;
    let result = rollout(&args.env, state.as_slice().expect("contiguous"), &actions)?;
    // Written beside OUT, flushed and renamed: a full disk leaves the previous OUT as it was.
    loop_rl::io::write_file_atomic(&args.out, |tmp| {
        let mut npz = Npz::create(tmp)?;
        npz.add("obs", &result.obs)?;
        npz.add("reward", &result.reward)?;
        npz.add("terminated", &result.terminated)?;
        npz.add("truncated", &result.truncated)?;
        npz.finish()
    })?;
    println!(
        "{}: {} steps, return {:.4}, {} terminated, {} truncated → {}",
        args.env,
        actions.nrows(),
        result.reward.sum(),
        result.terminated.iter().filter(|t| **t).count(),
        result.truncated.iter().filter(|t| **t).count(),
        args.out.display()
    );
    Ok(())
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Train(args) => cmd_train(args),
        Command::Eval(args) => cmd_eval(args),
        Command::Env(EnvCommand::List) => cmd_env_list(),
        Command::Env(EnvCommand::Rollout(args)) => cmd_env_rollout(args),
        Command::Env(EnvCommand::Render(args)) => cmd_env_render(args),
        Command::Config(ConfigCommand::Show(args)) => {
            let resolved = resolve_noted(&args, &[])?;
            if let Some(name) = &resolved.planner_preset {
                println!("# {}", planner_preset_note(name));
            }
            print!("{}", resolved.config.to_toml());
            Ok(())
        }
        Command::Config(ConfigCommand::Presets) => {
            for (name, about, _) in PRESETS {
                println!("{name:<30} {about}");
            }
            for (name, about, _) in loop_rl::config::table4_presets() {
                println!("{name:<30} {about}");
            }
            Ok(())
        }
        Command::Model(command) => cmd_model(command),
        Command::Bench(BenchCommand::Plan(args)) => cmd_bench_plan(args),
        Command::Report(args) => cmd_report(args),
        Command::Dataset(command) => cmd_dataset(command),
        Command::Offline(command) => cmd_offline(command),
    }
}

fn main() -> ExitCode {
    // A closed pipe (`loop-rl dataset info FILE | head`) ends the process quietly, as it does
    // other Unix tools, instead of a panic in println!.
    // SAFETY: before any other thread exists; SIG_DFL is a valid disposition for SIGPIPE.
    unsafe { libc::signal(libc::SIGPIPE, libc::SIG_DFL) };
    // SAFETY: first thing in main, before any other thread exists.
    unsafe { loop_nn::init_threading(None) };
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
