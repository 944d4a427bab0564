//! `loop-rl env list|rollout|render`.

use std::path::PathBuf;

use anyhow::bail;
use clap::{Args, Subcommand};
use ndarray::{Array1, Array2};

use loop_envs::ActionRepeat;
use loop_envs::render::Renderer;
use loop_rl::io::{Npz, read_npy};
use loop_rl::rollout::rollout;
use loop_rl::video;

use crate::common::*;

#[derive(Subcommand)]
pub(crate) enum EnvCommand {
    /// Every registered task with its dimensions, action bounds and episode length.
    List,
    /// Set a physical state, apply fixed actions, write the trajectory as .npz.
    Rollout(RolloutArgs),
    /// Apply fixed actions from a reset (or a set state) and write the episode as a video.
    Render(RenderArgs),
}

#[derive(Args)]
pub(crate) struct RenderArgs {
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
pub(crate) struct RolloutArgs {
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

pub(crate) fn cmd_env_render(args: RenderArgs) -> anyhow::Result<()> {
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

pub(crate) fn cmd_env_list() -> anyhow::Result<()> {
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

pub(crate) fn cmd_env_rollout(args: RolloutArgs) -> anyhow::Result<()> {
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

pub(crate) fn cmd_env(command: EnvCommand) -> anyhow::Result<()> {
    match command {
        EnvCommand::List => cmd_env_list(),
        EnvCommand::Rollout(args) => cmd_env_rollout(args),
        EnvCommand::Render(args) => cmd_env_render(args),
    }
}
