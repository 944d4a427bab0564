//! `loop-rl eval`.

use std::path::PathBuf;

use anyhow::bail;
use clap::Args;

use loop_envs::render::Renderer;
use loop_rl::agents;
use loop_rl::seeding::Seeds;
use loop_rl::train::{RunDir, build_env, evaluate, evaluate_extras};
use loop_rl::video;

use crate::common::*;

#[derive(Args)]
pub(crate) struct EvalArgs {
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

pub(crate) fn cmd_eval(args: EvalArgs) -> anyhow::Result<()> {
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
