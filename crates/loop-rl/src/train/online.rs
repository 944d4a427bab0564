//! The online loop shared by every agent: act in the training environment, hand the transition to
//! the agent, evaluate every `eval_every` steps on a separate environment, log one metrics row per
//! evaluation.

use std::time::Instant;

use loop_envs::{ActionRepeat, Env};

use super::eval::evaluate;
use super::progress::Progress;
use super::run_dir::RunDir;
use super::stop_requested;
use crate::agents::{Agent, Transition};
use crate::config::Config;
use crate::error::{IoContext, Result};
use crate::report::{MetricsWriter, Row};
use crate::seeding::Seeds;

/// The columns the loop itself writes after the leading four.
pub const LOOP_COLUMNS: [&str; 4] = [
    "train_episode_return",
    "train_episodes",
    "eval_episode_length",
    "env_steps_per_s",
];

/// Columns whose values depend on the machine's speed; everything else is a function of the seed.
pub const WALL_CLOCK_COLUMNS: [&str; 2] = ["wall_s", "env_steps_per_s"];

/// How a run ended.
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    pub steps: usize,
    pub interrupted: bool,
    pub final_eval_return: Option<f64>,
    pub final_eval_std: Option<f64>,
}

/// The task of `config.env`, with its time limit and the configured action repeat.
pub fn build_env(config: &Config) -> Result<Box<dyn Env>> {
    let env = loop_envs::make(&config.env.id)?;
    Ok(if config.env.action_repeat > 1 {
        Box::new(ActionRepeat::new(env, config.env.action_repeat)?)
    } else {
        env
    })
}

/// Trains `agent` for `config.run.steps` environment steps and logs into `run`.
pub fn train_online(config: &Config, agent: &mut dyn Agent, run: &RunDir) -> Result<Summary> {
    let seeds = Seeds::new(config.run.seed);
    let mut env = build_env(config)?;
    let mut eval_env = build_env(config)?;
    let eval_seed = seeds.seed("eval");
    let env_id = env.spec().id.clone();

    let mut columns: Vec<&str> = LOOP_COLUMNS.to_vec();
    columns.extend(agent.metric_columns());
    let mut metrics =
        MetricsWriter::create(&run.path, &columns, &[("env", &env_id)]).at(&run.path)?;
    let mut progress = Progress::new(config.run.steps, config.run.log_every_s);
    progress.line(&format!(
        "training {} on {env_id} for {} steps, seed {} → {}",
        config.run.algo,
        config.run.steps,
        config.run.seed,
        run.path.display()
    ));

    let start = Instant::now();
    let mut train_time = 0.0;
    let mut steps_since_eval = 0usize;
    let mut action = vec![0f32; env.spec().act_dim()];
    let mut obs = env.reset(Some(seeds.seed("env")));
    let (mut episode_return, mut finished_returns) = (0.0, Vec::new());
    let mut summary = Summary {
        steps: 0,
        interrupted: false,
        final_eval_return: None,
        final_eval_std: None,
    };

    for step in 1..=config.run.steps {
        if stop_requested() {
            summary.interrupted = true;
            break;
        }
        let t0 = Instant::now();
        agent.act(&obs, step - 1, &mut action)?;
        let out = env.step(&action);
        agent.observe(&Transition {
            obs: &obs,
            action: &action,
            reward: out.reward,
            cost: out.cost,
            next_obs: &out.obs,
            terminated: out.terminated,
            truncated: out.truncated,
        })?;
        episode_return += out.reward;
        if out.terminated || out.truncated {
            finished_returns.push(episode_return);
            episode_return = 0.0;
            obs = env.reset(None);
        } else {
            obs = out.obs;
        }
        train_time += t0.elapsed().as_secs_f64();
        steps_since_eval += 1;
        summary.steps = step;

        if step % config.run.eval_every == 0 || step == config.run.steps {
            let result = evaluate(
                eval_env.as_mut(),
                config.run.eval_episodes,
                eval_seed,
                |o, a| agent.act_eval(o, a),
            )?;
            let mut row = Row::new();
            row.set("step", step as f64)
                .set("eval_return", result.mean_return())
                .set("eval_return_std", result.std_return())
                .set("wall_s", start.elapsed().as_secs_f64())
                .set("eval_episode_length", result.mean_length())
                .set("train_episodes", finished_returns.len() as f64)
                .set(
                    "env_steps_per_s",
                    steps_since_eval as f64 / train_time.max(1e-9),
                );
            if !finished_returns.is_empty() {
                let mean = finished_returns.iter().sum::<f64>() / finished_returns.len() as f64;
                row.set("train_episode_return", mean);
            }
            row.extend(&agent.take_metrics());
            metrics.write(&row).at(run.path.join("metrics.csv"))?;
            progress.eval(step, result.mean_return(), result.std_return());
            summary.final_eval_return = Some(result.mean_return());
            summary.final_eval_std = Some(result.std_return());
            finished_returns.clear();
            steps_since_eval = 0;
            train_time = 0.0;
        }
        progress.tick(step);
    }
    progress.finish();
    if summary.interrupted {
        progress.line(&format!(
            "interrupted after {} steps; every evaluation so far is in {}",
            summary.steps,
            run.path.join("metrics.csv").display()
        ));
    }
    Ok(summary)
}
