//! The offline loop: gradient steps of an offline learner on a fixed dataset, with deterministic
//! evaluations on the task every `run.eval_every` gradient steps (return and normalised score)
//! and checkpoints every `run.checkpoint_every` — the same run directory, metrics and resume
//! rules as the online loop (the dataset is read again from `offline.dataset` on resume).

use std::sync::atomic::AtomicBool;
use std::time::Instant;

use super::checkpoint::LoopState;
use super::envs::{EnvRole, EnvSource, RegistryEnvs, RunHooks, StopFlag, make_env};
use super::eval::evaluate;
use super::online::{Resume, Summary, at_step};
use super::progress::{LineThrottle, Progress};
use super::run_dir::RunDir;
use crate::agents::OfflineLearner;
use crate::buffer::TransitionData;
use crate::config::Config;
use crate::data::{ReferenceScores, normalised_score};
use crate::error::{Error, IoContext, Result};
use crate::report::{MetricsWriter, Row};
use crate::seeding::Seeds;

/// The columns the offline loop writes after the leading four.
pub const OFFLINE_COLUMNS: [&str; 4] = [
    "eval_score",
    "eval_episode_length",
    "updates_per_s",
    "dataset_transitions",
];

/// The dataset of `config.offline` as Q-learning transitions, with its reference scores (none
/// for a transitions `.npz`).
pub fn load_dataset(config: &Config) -> Result<(TransitionData, Option<ReferenceScores>)> {
    let path = std::path::Path::new(&config.offline.dataset);
    let next = config.offline.next_obs;
    if path.extension().is_some_and(|e| e == "npz")
        && crate::data::npz::is_transitions_layout(path)?
    {
        return Ok((TransitionData::read(path)?, None));
    }
    let dataset = crate::data::Dataset::read(path)?;
    let data = dataset.qlearning(next);
    if data.is_empty() {
        let info = dataset.info();
        return Err(Error::Input(format!(
            "{}: no Q-learning transitions in its {} rows ({} of them timeouts): the last row and every timeout row are left out (as D4RL's qlearning_dataset does), and an offline learner needs at least one transition; use a dataset with more steps per episode",
            path.display(),
            info.rows,
            info.timeouts
        )));
    }
    Ok((data, dataset.reference_scores()))
}

/// Trains `agent` on `data` to `config.run.steps` gradient steps, logging into `run`.
pub fn train_offline(
    config: &Config,
    agent: &mut dyn OfflineLearner,
    data: &TransitionData,
    refs: Option<&ReferenceScores>,
    run: &RunDir,
    resume: Option<Resume>,
    stop: &AtomicBool,
) -> Result<Summary> {
    let envs = RegistryEnvs::of(config);
    train_offline_with(
        config,
        agent,
        data,
        refs,
        run,
        resume,
        &envs,
        &mut StopFlag(stop),
    )
}

/// [`train_offline`], evaluating on the environments of `envs`, steered by `hooks`.
#[allow(clippy::too_many_arguments)]
pub fn train_offline_with(
    config: &Config,
    agent: &mut dyn OfflineLearner,
    data: &TransitionData,
    refs: Option<&ReferenceScores>,
    run: &RunDir,
    resume: Option<Resume>,
    envs: &dyn EnvSource,
    hooks: &mut dyn RunHooks,
) -> Result<Summary> {
    agent.check_data(data)?;
    let seeds = Seeds::new(config.run.seed);
    let eval_seed = seeds.seed("eval");
    let mut eval_env = make_env(config, envs, EnvRole::Evaluation)?;
    let env_id = eval_env.spec().id.clone();
    // Each extra evaluation (LOOP offline: the base learner alone) logs its mean return, its
    // spread and its normalised score.
    let extra_evals = agent.extra_evaluations();
    let extra_cols: Vec<[String; 3]> = extra_evals
        .iter()
        .map(|c| {
            let stem = c.strip_suffix("_return").unwrap_or(c);
            [c.to_string(), format!("{c}_std"), format!("{stem}_score")]
        })
        .collect();
    let mut columns: Vec<&str> = OFFLINE_COLUMNS.to_vec();
    for cols in &extra_cols {
        columns.extend(cols.iter().map(String::as_str));
    }
    columns.extend(agent.metric_columns());
    let tags = [("env", env_id.as_str())];
    let metrics_path = run.path.join("metrics.csv");
    let resumed = resume.is_some();
    let (mut state, metrics) = match resume {
        None => (
            LoopState::default(),
            MetricsWriter::create(&run.path, &columns, &tags).at(&metrics_path)?,
        ),
        Some(r) => {
            agent.load(&r.checkpoint, true)?;
            let metrics = MetricsWriter::resume(&run.path, &columns, &tags, r.state.metrics_rows)
                .at(&metrics_path)?;
            (r.state, metrics)
        }
    };
    let mut metrics = if config.run.tensorboard {
        metrics
            .with_tensorboard(&run.path, resumed.then_some(state.step as u64 + 1))
            .at(&run.path)?
    } else {
        metrics
    };
    let mut progress = Progress::new(
        config.run.steps,
        state.step,
        config.run.log_every_s,
        hooks.prints_progress(),
    );
    let pretrain = agent.pretrain_steps();
    progress.line(&format!(
        "{} {} on {env_id} ({} transitions of {}) to {} gradient steps, seed {} → {}",
        if state.step > 0 {
            "resuming"
        } else {
            "training"
        },
        config.run.algo,
        data.len(),
        config.offline.dataset,
        config.run.steps,
        config.run.seed,
        run.path.display()
    ));
    let start = Instant::now();
    let wall_before = state.wall_s;
    let mut update_time = 0.0;
    let mut summary = Summary {
        steps: state.step,
        interrupted: false,
        final_eval_return: None,
        final_eval_std: None,
        checkpoint: None,
    };
    let save = |state: &mut LoopState, agent: &mut dyn OfflineLearner, metrics: &MetricsWriter| {
        state.metrics_rows = metrics.rows();
        state.wall_s = wall_before + start.elapsed().as_secs_f64();
        run.write_checkpoint(state, |dir| agent.save(dir, true))
    };
    if state.step == 0 {
        // LOOP offline fits its ensemble here; the checkpoint keeps it if the run is stopped.
        // A fit's epochs as `model fit` prints them, at most one line every `run.log_every_s`.
        let mut epochs = LineThrottle::new(config.run.log_every_s);
        let prepared = agent.prepare(data, &mut |p| {
            if let Some(line) = epochs.offer(p.line()) {
                progress.line(&line);
            }
        });
        if let Some(line) = epochs.flush() {
            progress.line(&line);
        }
        if let Some(line) = prepared.map_err(|e| at_step(e, 0, run))? {
            progress.line(&line);
            summary.checkpoint =
                Some(save(&mut state, agent, &metrics).map_err(|e| at_step(e, 0, run))?);
        }
    }
    while state.step < config.run.steps {
        if hooks
            .step_boundary(state.step)
            .map_err(|e| at_step(e, state.step, run))?
        {
            summary.interrupted = true;
            summary.checkpoint =
                Some(save(&mut state, agent, &metrics).map_err(|e| at_step(e, state.step, run))?);
            break;
        }
        let t0 = Instant::now();
        agent
            .update(data)
            .map_err(|e| at_step(e, state.step + 1, run))?;
        update_time += t0.elapsed().as_secs_f64();
        state.step += 1;
        state.steps_since_eval += 1;
        summary.steps = state.step;
        let step = state.step;
        let due = step > pretrain && (step - pretrain).is_multiple_of(config.run.eval_every);
        if due || step == config.run.steps {
            let result = evaluate(
                eval_env.as_mut(),
                config.run.eval_episodes,
                eval_seed,
                |o, new, a| agent.act_eval(o, new, a),
            )
            .map_err(|e| at_step(e, step, run))?;
            let mut row = Row::new();
            row.set("step", step as f64)
                .set("eval_return", result.mean_return())
                .set("eval_return_std", result.std_return())
                .set("wall_s", wall_before + start.elapsed().as_secs_f64())
                .set("eval_episode_length", result.mean_length())
                .set(
                    "updates_per_s",
                    state.steps_since_eval as f64 / update_time.max(1e-9),
                )
                .set("dataset_transitions", data.len() as f64);
            if let Some(r) = refs {
                row.set("eval_score", normalised_score(result.mean_return(), r));
            }
            for (which, cols) in extra_cols.iter().enumerate() {
                let extra = evaluate(
                    eval_env.as_mut(),
                    config.run.eval_episodes,
                    eval_seed,
                    |o, new, a| agent.act_eval_extra(which, o, new, a),
                )
                .map_err(|e| at_step(e, step, run))?;
                row.set(&cols[0], extra.mean_return())
                    .set(&cols[1], extra.std_return());
                if let Some(r) = refs {
                    row.set(&cols[2], normalised_score(extra.mean_return(), r));
                }
            }
            agent.end_evaluation();
            row.extend(&agent.take_metrics());
            metrics.write(&row).at(&metrics_path)?;
            hooks
                .evaluated(step, &row)
                .map_err(|e| at_step(e, step, run))?;
            progress.eval(step, result.mean_return(), result.std_return());
            summary.final_eval_return = Some(result.mean_return());
            summary.final_eval_std = Some(result.std_return());
            state.steps_since_eval = 0;
            update_time = 0.0;
        }
        if step % config.run.checkpoint_every == 0 || step == config.run.steps {
            summary.checkpoint =
                Some(save(&mut state, agent, &metrics).map_err(|e| at_step(e, state.step, run))?);
        }
        progress.tick(step);
    }
    progress.finish();
    if summary.interrupted {
        progress.line(&format!(
            "interrupted after {} gradient steps; checkpoint saved, continue with `{}`",
            summary.steps,
            run.resume_command()
        ));
    }
    Ok(summary)
}
