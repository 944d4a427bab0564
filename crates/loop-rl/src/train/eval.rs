//! Evaluation: whole episodes with a deterministic policy on an environment instance of its own.
//! Every evaluation of a run uses the same episode seeds, so learning curves compare like with like.

use loop_envs::Env;

use crate::agents::OnlineLearner;
use crate::error::{Error, Result};

/// Returns, lengths and costs of the evaluated episodes.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalResult {
    pub returns: Vec<f64>,
    pub lengths: Vec<usize>,
    pub costs: Vec<f64>,
}

impl EvalResult {
    pub fn mean_return(&self) -> f64 {
        mean(&self.returns)
    }
    /// Population standard deviation (numpy's default), as SB3 and CleanRL report it.
    pub fn std_return(&self) -> f64 {
        let m = self.mean_return();
        (self.returns.iter().map(|r| (r - m).powi(2)).sum::<f64>() / self.returns.len() as f64)
            .sqrt()
    }
    pub fn mean_length(&self) -> f64 {
        mean(&self.lengths.iter().map(|l| *l as f64).collect::<Vec<_>>())
    }
    pub fn mean_cost(&self) -> f64 {
        mean(&self.costs)
    }
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// Runs `episodes` episodes, episode k reset with seed `seed + k`; `policy(obs, new_episode,
/// action)`. The environment must end its episodes (registry tasks carry a time limit).
pub fn evaluate(
    env: &mut dyn Env,
    episodes: usize,
    seed: u64,
    mut policy: impl FnMut(&[f64], bool, &mut [f32]) -> Result<()>,
) -> Result<EvalResult> {
    let limit = env.spec().max_episode_steps.ok_or_else(|| {
        Error::Input(format!(
            "{} has no time limit; evaluation needs episodes that end",
            env.spec().id
        ))
    })?;
    let mut action = vec![0f32; env.spec().act_dim()];
    let mut result = EvalResult {
        returns: Vec::with_capacity(episodes),
        lengths: Vec::with_capacity(episodes),
        costs: Vec::with_capacity(episodes),
    };
    for k in 0..episodes {
        let mut obs = env.try_reset(Some(seed.wrapping_add(k as u64)))?;
        let (mut ret, mut cost, mut len) = (0.0, 0.0, 0);
        loop {
            policy(&obs, len == 0, &mut action)?;
            let step = env.try_step(&action)?;
            ret += step.reward;
            cost += step.cost;
            len += 1;
            if step.terminated || step.truncated || len >= limit {
                break;
            }
            obs = step.obs;
        }
        result.returns.push(ret);
        result.lengths.push(len);
        result.costs.push(cost);
    }
    Ok(result)
}

/// Each of `agent`'s extra evaluations ([`Agent::extra_evaluations`], e.g. LOOP's bare actor) on
/// the same episodes as [`evaluate`]: its metrics column and its result, in order.
pub fn evaluate_extras(
    env: &mut dyn Env,
    agent: &mut dyn OnlineLearner,
    episodes: usize,
    seed: u64,
) -> Result<Vec<(&'static str, EvalResult)>> {
    let names = agent.extra_evaluations();
    let mut out = Vec::with_capacity(names.len());
    for (which, name) in names.into_iter().enumerate() {
        let result = evaluate(env, episodes, seed, |o, new, a| {
            agent.act_eval_extra(which, o, new, a)
        })?;
        out.push((name, result));
    }
    Ok(out)
}
