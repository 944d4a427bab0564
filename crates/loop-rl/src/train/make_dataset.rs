//! `loop-rl dataset make`: datasets made the D4RL way from our own SAC (Fu et al. 2020, §5):
//!
//! - `random`: a uniformly random policy;
//! - `expert`: the best policy of a SAC run (by its deterministic evaluation);
//! - `medium`: the policy of that run whose evaluation stands nearest a fraction of the way from
//!   random to expert (default 0.4, within D4RL's "about one third to one half");
//! - `medium-replay`: that run's replay buffer up to the medium policy's step;
//! - `medium-expert`: the medium and expert rows, concatenated (50/50).
//!
//! Behaviour policies act stochastically (the SAC policy's samples, as when it trained). Each file
//! records its task id, kind, seed, the behaviour policies' returns and steps, and the reference
//! returns of a random and the expert policy measured on the same task version.

use std::path::{Path, PathBuf};

use loop_envs::Env;

use crate::agents::{Learner, SacAgent, uniform_action};
use crate::buffer::ReplayBuffer;
use crate::config::{Algo, Config};
use crate::data::{Dataset, DatasetMeta};
use crate::error::{Error, Result};
use crate::report::metrics::read_columns;
use crate::seeding::Seeds;
use crate::train::RunDir;
use crate::train::checkpoint;
use crate::train::eval::evaluate;
use crate::train::online::{POLICIES, build_env};

/// The kinds of dataset D4RL defines for its locomotion tasks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
// Declared in the order they are made: medium-expert reuses the medium and expert rows.
pub enum Kind {
    Random,
    Medium,
    MediumReplay,
    Expert,
    MediumExpert,
}

impl Kind {
    pub const ALL: [Kind; 5] = [
        Kind::Random,
        Kind::Medium,
        Kind::MediumReplay,
        Kind::Expert,
        Kind::MediumExpert,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Kind::Random => "random",
            Kind::Medium => "medium",
            Kind::MediumReplay => "medium-replay",
            Kind::MediumExpert => "medium-expert",
            Kind::Expert => "expert",
        }
    }

    /// Parses a comma-separated list (`all` for every kind).
    pub fn parse_list(text: &str) -> Result<Vec<Kind>> {
        let mut out = Vec::new();
        for part in text.split(',').map(str::trim).filter(|p| !p.is_empty()) {
            if part == "all" {
                out.extend(Kind::ALL);
                continue;
            }
            let kind = Kind::ALL
                .into_iter()
                .find(|k| k.name() == part)
                .ok_or_else(|| {
                    Error::Input(format!(
                        "unknown dataset kind `{part}`; known: random, medium, medium-replay, medium-expert, expert, all"
                    ))
                })?;
            out.push(kind);
        }
        if out.is_empty() {
            return Err(Error::Input(
                "name at least one dataset kind (random, medium, medium-replay, medium-expert, expert, all)".into(),
            ));
        }
        out.sort();
        out.dedup();
        Ok(out)
    }

    fn needs_sac(self) -> bool {
        self != Kind::Random
    }
}

/// What to make.
#[derive(Debug, Clone)]
pub struct MakeSpec {
    /// The task and the SAC run's settings (`run.steps` is the SAC budget, `run.seed` the seed of
    /// everything here, `run.eval_every` how often a policy is snapshotted).
    pub config: Config,
    pub kinds: Vec<Kind>,
    /// Where the datasets go.
    pub out_dir: PathBuf,
    /// The SAC run the behaviour policies come from: trained here (resumed if interrupted) unless
    /// it has finished already.
    pub source_run: PathBuf,
    /// Rows of the random, medium and expert datasets (medium-replay has as many as SAC took to
    /// reach the medium policy; medium-expert twice this).
    pub size: usize,
    /// Where the medium policy stands between random (0) and expert (1).
    pub medium_fraction: f64,
    /// Episodes that measure the random and expert reference returns.
    pub reference_episodes: usize,
    /// `hdf5` or `npz`.
    pub format: String,
}

/// One dataset written.
#[derive(Debug, Clone)]
pub struct Made {
    pub kind: Kind,
    pub path: PathBuf,
    pub rows: usize,
    pub episodes: usize,
    pub mean_return: f64,
}

/// The file name D4RL would give: `halfcheetah-medium-v5.hdf5` for `HalfCheetah-v5`.
pub fn file_name(env_id: &str, kind: Kind, format: &str) -> String {
    let lower = env_id.to_ascii_lowercase();
    let (task, version) = match lower.rfind("-v") {
        Some(i) => (&lower[..i], &lower[i + 1..]),
        None => (lower.as_str(), "v0"),
    };
    format!("{task}-{}-{version}.{format}", kind.name())
}

impl MakeSpec {
    pub fn validate(&self) -> Result<()> {
        if self.size == 0 {
            return Err(Error::Input("--size must be at least 1 row".into()));
        }
        if !(self.medium_fraction > 0.0 && self.medium_fraction < 1.0) {
            return Err(Error::Input(format!(
                "--medium-fraction {} must lie strictly between 0 (random) and 1 (expert)",
                self.medium_fraction
            )));
        }
        if self.reference_episodes == 0 {
            return Err(Error::Input(
                "--reference-episodes must be at least 1".into(),
            ));
        }
        if self.format != "hdf5" && self.format != "npz" {
            return Err(Error::Input(format!(
                "--format `{}`: use hdf5 (D4RL's layout) or npz",
                self.format
            )));
        }
        if self.config.run.algo != Algo::Sac {
            return Err(Error::Input(format!(
                "datasets come from a SAC run; run.algo is `{}`",
                self.config.run.algo
            )));
        }
        Ok(())
    }
}

/// One policy snapshot of the SAC run.
#[derive(Debug, Clone)]
struct Snapshot {
    step: usize,
    /// Its deterministic evaluation return in the run's metrics.
    eval_return: f64,
    dir: PathBuf,
}

/// The policies of a finished SAC run, with their evaluation returns.
struct Source {
    /// By step.
    snapshots: Vec<Snapshot>,
    /// The final checkpoint (its replay buffer holds every transition in order).
    checkpoint: PathBuf,
}

/// Makes the datasets of `spec`, training the SAC source run first when they need it and it is
/// not finished. `train` runs (or resumes) the SAC run; the CLI passes the online loop.
pub fn make(
    spec: &MakeSpec,
    train: impl FnOnce(&Config, &Path) -> Result<()>,
    mut log: impl FnMut(&str),
) -> Result<Vec<Made>> {
    spec.validate()?;
    let config = &spec.config;
    let seeds = Seeds::new(config.run.seed);
    let mut env = build_env(config)?;
    let env_id = env.spec().id.clone();

    let source = if spec.kinds.iter().any(|k| k.needs_sac()) {
        if spec.source_run.join("config.toml").exists() {
            let (_, existing) = RunDir::open(&spec.source_run)?;
            if existing.env.id != config.env.id || existing.run.algo != Algo::Sac {
                return Err(Error::Input(format!(
                    "{} is a {} run on {}, not a SAC run on {}; name another --source (or --out)",
                    spec.source_run.display(),
                    existing.run.algo,
                    existing.env.id,
                    config.env.id
                )));
            }
        }
        if !source_finished(&spec.source_run, config.run.steps)? {
            log(&format!(
                "training the SAC source run ({} steps) → {}",
                config.run.steps,
                spec.source_run.display()
            ));
            train(config, &spec.source_run)?;
        }
        Some(read_source(&spec.source_run)?)
    } else {
        None
    };

    let random_ref = {
        let mut rng = seeds.rng("dataset-random-reference");
        let (low, high) = env.spec().action_space.bounds_f32();
        evaluate(
            env.as_mut(),
            spec.reference_episodes,
            seeds.seed("dataset-reference"),
            |_, _, a| {
                uniform_action(&mut rng, &low, &high, a);
                Ok(())
            },
        )?
        .mean_return()
    };
    log(&format!(
        "reference: random policy {random_ref:.2} over {} episodes",
        spec.reference_episodes
    ));

    let mut meta = DatasetMeta {
        env_id: Some(env_id.clone()),
        seed: Some(config.run.seed),
        ref_min_score: Some(random_ref),
        size: Some(spec.size),
        source: Some(format!(
            "loop-rl {} dataset make (SAC source run {})",
            env!("CARGO_PKG_VERSION"),
            spec.source_run.display()
        )),
        ..DatasetMeta::default()
    };

    // Expert and medium policies, and the expert's reference return.
    let mut picked: Option<(Snapshot, Snapshot)> = None;
    if let Some(source) = &source {
        let expert = source
            .snapshots
            .iter()
            .max_by(|a, b| a.eval_return.total_cmp(&b.eval_return))
            .cloned()
            .ok_or_else(|| {
                Error::Input(format!(
                    "{}: the SAC run has no policy snapshots (it must be trained with run.policy_snapshots = true)",
                    spec.source_run.display()
                ))
            })?;
        let mut expert_agent = load_policy(config, env.as_ref(), &expert.dir, &seeds)?;
        let expert_ref = evaluate(
            env.as_mut(),
            spec.reference_episodes,
            seeds.seed("dataset-reference"),
            |o, new, a| expert_agent.act_eval(o, new, a),
        )?
        .mean_return();
        log(&format!(
            "reference: expert policy (step {}) {expert_ref:.2} over {} episodes",
            expert.step, spec.reference_episodes
        ));
        if expert_ref <= random_ref {
            return Err(Error::Input(format!(
                "the SAC run's best policy ({expert_ref:.2}) is no better than random ({random_ref:.2}); train longer (--sac-steps)"
            )));
        }
        meta.ref_max_score = Some(expert_ref);
        meta.policy_returns
            .insert("expert".into(), expert.eval_return);
        meta.policy_steps.insert("expert".into(), expert.step);
        let target = random_ref + spec.medium_fraction * (expert_ref - random_ref);
        let medium = source
            .snapshots
            .iter()
            .filter(|s| s.step <= expert.step)
            .min_by(|a, b| {
                (a.eval_return - target)
                    .abs()
                    .total_cmp(&(b.eval_return - target).abs())
            })
            .cloned()
            .expect("the expert itself qualifies");
        let fraction = (medium.eval_return - random_ref) / (expert_ref - random_ref);
        log(&format!(
            "medium policy: step {} with evaluation return {:.2} ({:.0} % of the way from random to expert; target {:.0} %)",
            medium.step,
            medium.eval_return,
            100.0 * fraction,
            100.0 * spec.medium_fraction
        ));
        if !(1.0 / 3.0..=0.5).contains(&fraction) {
            log(&format!(
                "warning: no snapshot lies between one third and one half of the expert's return (nearest: {:.0} %); evaluate more often (--eval-every) for a closer medium policy",
                100.0 * fraction
            ));
        }
        meta.policy_returns
            .insert("medium".into(), medium.eval_return);
        meta.policy_steps.insert("medium".into(), medium.step);
        picked = Some((expert, medium));
    }

    std::fs::create_dir_all(&spec.out_dir).map_err(|source| Error::Io {
        path: spec.out_dir.clone(),
        source,
    })?;
    let mut made = Vec::new();
    let mut cache: Vec<(Kind, Dataset)> = Vec::new();
    for &kind in &spec.kinds {
        let mut data = match kind {
            Kind::Random => rollouts(env.as_mut(), spec.size, seeds.seed("dataset-random"), None)?,
            Kind::Medium | Kind::Expert => {
                let (expert, medium) = picked.as_ref().expect("SAC source");
                let snap = if kind == Kind::Medium { medium } else { expert };
                let mut agent = load_policy(config, env.as_ref(), &snap.dir, &seeds)?;
                rollouts(
                    env.as_mut(),
                    spec.size,
                    seeds.seed(&format!("dataset-{}", kind.name())),
                    Some(&mut agent),
                )?
            }
            Kind::MediumReplay => {
                let (_, medium) = picked.as_ref().expect("SAC source");
                let source = source.as_ref().expect("SAC source");
                replay_prefix(config, env.as_ref(), &source.checkpoint, medium.step)?
            }
            Kind::MediumExpert => {
                let (expert, medium) = picked.as_ref().expect("SAC source");
                let mut parts = Vec::new();
                for (k, snap) in [(Kind::Medium, medium), (Kind::Expert, expert)] {
                    let part = match cache.iter().find(|(c, _)| *c == k) {
                        Some((_, d)) => d.clone(),
                        None => {
                            let mut agent = load_policy(config, env.as_ref(), &snap.dir, &seeds)?;
                            rollouts(
                                env.as_mut(),
                                spec.size,
                                seeds.seed(&format!("dataset-{}", k.name())),
                                Some(&mut agent),
                            )?
                        }
                    };
                    parts.push(part);
                }
                let mut joined = parts.remove(0);
                joined.append(&parts[0])?;
                joined
            }
        };
        data.meta = DatasetMeta {
            kind: Some(kind.name().into()),
            ..meta.clone()
        };
        let info = data.info();
        let path = spec.out_dir.join(file_name(&env_id, kind, &spec.format));
        data.write(&path)?;
        log(&format!(
            "wrote {} ({} rows, {} episodes, mean episode return {:.2})",
            path.display(),
            info.rows,
            info.episodes,
            info.return_mean
        ));
        made.push(Made {
            kind,
            path,
            rows: info.rows,
            episodes: info.episodes,
            mean_return: info.return_mean,
        });
        cache.push((kind, data));
    }
    Ok(made)
}

/// Whether `run` holds a finished SAC run of `steps` steps.
fn source_finished(run: &Path, steps: usize) -> Result<bool> {
    if !run.join("checkpoints").join(checkpoint::LATEST).exists() {
        return Ok(false);
    }
    let (_, state) = checkpoint::latest(run)?;
    Ok(state.step >= steps)
}

fn read_source(run: &Path) -> Result<Source> {
    let metrics = run.join("metrics.csv");
    let columns = read_columns(&metrics, &["step", "eval_return"])?;
    let snapshots = checkpoint::snapshots(&run.join(POLICIES))?
        .into_iter()
        .filter_map(|(step, dir)| {
            let row = columns[0]
                .iter()
                .position(|s| s.is_some_and(|s| s as usize == step))?;
            columns[1][row].map(|eval_return| Snapshot {
                step,
                eval_return,
                dir,
            })
        })
        .collect();
    let (checkpoint, _) = checkpoint::latest(run)?;
    Ok(Source {
        snapshots,
        checkpoint,
    })
}

/// A SAC agent with the snapshot's networks (no buffer).
fn load_policy(config: &Config, env: &dyn Env, dir: &Path, seeds: &Seeds) -> Result<SacAgent> {
    let spec = env.spec();
    let mut agent = SacAgent::new(&config.sac, spec.obs_dim(), &spec.action_space, seeds)?;
    agent.load(dir, false)?;
    Ok(agent)
}

/// `rows` environment steps of `policy` (uniform random when `None`), episode after episode;
/// the last episode may be cut by the row budget (it then ends in neither flag).
fn rollouts(
    env: &mut dyn Env,
    rows: usize,
    seed: u64,
    mut policy: Option<&mut SacAgent>,
) -> Result<Dataset> {
    let od = env.spec().obs_dim();
    let (low, high) = env.spec().action_space.bounds_f32();
    let ad = low.len();
    let mut rng = Seeds::new(seed).rng("actions");
    let mut data = Dataset {
        obs_dim: od,
        act_dim: ad,
        observations: Vec::with_capacity(rows * od),
        actions: Vec::with_capacity(rows * ad),
        rewards: Vec::with_capacity(rows),
        terminals: Vec::with_capacity(rows),
        timeouts: Vec::with_capacity(rows),
        next_observations: Some(Vec::with_capacity(rows * od)),
        meta: DatasetMeta::default(),
    };
    let mut action = vec![0f32; ad];
    let mut episode = 0u64;
    let mut obs = env.reset(Some(seed));
    for _ in 0..rows {
        match policy.as_deref_mut() {
            Some(agent) => agent.sample_action(&obs, &mut action)?,
            None => uniform_action(&mut rng, &low, &high, &mut action),
        }
        let step = env.step(&action);
        data.observations.extend(obs.iter().map(|&v| v as f32));
        data.actions.extend_from_slice(&action);
        data.rewards.push(step.reward as f32);
        data.terminals.push(step.terminated);
        data.timeouts.push(step.truncated && !step.terminated);
        if let Some(next) = data.next_observations.as_mut() {
            next.extend(step.obs.iter().map(|&v| v as f32));
        }
        if step.terminated || step.truncated {
            episode += 1;
            obs = env.reset(Some(seed.wrapping_add(episode)));
        } else {
            obs = step.obs;
        }
    }
    Ok(data)
}

/// The first `rows` transitions of the run's replay buffer (its order is the order of play).
fn replay_prefix(
    config: &Config,
    env: &dyn Env,
    checkpoint: &Path,
    rows: usize,
) -> Result<Dataset> {
    let spec = env.spec();
    let (od, ad) = (spec.obs_dim(), spec.act_dim());
    let mut buffer = ReplayBuffer::new(config.sac.buffer_size, od, ad);
    buffer.load(&checkpoint.join("replay.npz"))?;
    if buffer.len() == buffer.capacity() && config.run.steps > buffer.capacity() {
        return Err(Error::Input(format!(
            "the SAC run's replay buffer ({} rows) wrapped around; its first {rows} transitions are gone: make sac.buffer_size at least run.steps",
            buffer.capacity()
        )));
    }
    let rows = rows.min(buffer.len());
    Ok(Dataset {
        obs_dim: od,
        act_dim: ad,
        observations: buffer.obs()[..rows * od].to_vec(),
        actions: buffer.actions()[..rows * ad].to_vec(),
        rewards: buffer.rewards()[..rows].to_vec(),
        terminals: buffer.terminated()[..rows]
            .iter()
            .map(|&t| t != 0.0)
            .collect(),
        timeouts: (0..rows)
            .map(|i| buffer.truncated()[i] && buffer.terminated()[i] == 0.0)
            .collect(),
        next_observations: Some(buffer.next_obs()[..rows * od].to_vec()),
        meta: DatasetMeta::default(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kinds_parse_and_files_are_named_like_d4rl() {
        assert_eq!(
            Kind::parse_list("expert, random,random").unwrap(),
            vec![Kind::Random, Kind::Expert]
        );
        assert_eq!(Kind::parse_list("all").unwrap(), Kind::ALL.to_vec());
        let e = Kind::parse_list("meduim").unwrap_err().to_string();
        assert!(e.contains("unknown dataset kind `meduim`"), "{e}");
        assert_eq!(
            file_name("HalfCheetah-v5", Kind::MediumReplay, "hdf5"),
            "halfcheetah-medium-replay-v5.hdf5"
        );
        assert_eq!(
            file_name("Pendulum-v1", Kind::Random, "npz"),
            "pendulum-random-v1.npz"
        );
    }
}
