//! The on-policy rollout of one epoch and its generalised advantage estimates (PPO-Lagrangian).

use serde::{Deserialize, Serialize};

/// Generalised advantage estimates and value targets (advantage + value) of one epoch. Step `t`
/// has reward `rewards[t]` and value `values[t]`; `ends` lists the steps after which a segment
/// stops (episode end or epoch cut) with the value to bootstrap from there (0 when terminated).
/// Every step belongs to the segment of the first end at or after it.
pub fn gae(
    rewards: &[f64],
    values: &[f32],
    ends: &[SegmentEnd],
    gamma: f64,
    lambda: f64,
) -> (Vec<f64>, Vec<f64>) {
    let n = rewards.len();
    let mut adv = vec![0.0; n];
    let mut start = 0;
    for end in ends {
        let mut next_value = end.value as f64;
        let mut running = 0.0;
        for t in (start..=end.step).rev() {
            let v = values[t] as f64;
            let delta = rewards[t] + gamma * next_value - v;
            running = delta + gamma * lambda * running;
            adv[t] = running;
            next_value = v;
        }
        start = end.step + 1;
    }
    let targets = adv.iter().zip(values).map(|(a, v)| a + *v as f64).collect();
    (adv, targets)
}

/// Where a segment of the epoch stops, and the reward and cost values to bootstrap from.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct SegmentEnd {
    pub step: usize,
    pub value: f32,
    pub cost_value: f32,
}

/// The unfinished epoch. `act` appends a row of observation, action, log-density and values;
/// the `observe` that follows completes it with the reward and cost.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Rollout {
    /// Normalised observations `[n, obs_dim]`, as the policy saw them.
    pub obs: Vec<f32>,
    /// The unclipped Gaussian samples `[n, act_dim]` (the environment got them clipped).
    pub actions: Vec<f32>,
    pub log_probs: Vec<f32>,
    pub values: Vec<f32>,
    pub cost_values: Vec<f32>,
    pub rewards: Vec<f64>,
    pub costs: Vec<f64>,
    pub ends: Vec<SegmentEnd>,
}

impl Rollout {
    /// Completed steps.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    /// Whether `act` has started a step that `observe` has not completed.
    pub fn pending(&self) -> bool {
        self.log_probs.len() > self.rewards.len()
    }

    /// Empties the rollout, keeping its capacity.
    pub fn clear(&mut self) {
        self.obs.clear();
        self.actions.clear();
        self.log_probs.clear();
        self.values.clear();
        self.cost_values.clear();
        self.rewards.clear();
        self.costs.clear();
        self.ends.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gae_reduces_to_td_error_and_discounted_return() {
        let rewards = [1.0, 0.5, -1.0, 2.0, 0.0];
        let values = [0.3f32, -0.2, 0.7, 0.1, 0.4];
        // Segment 0..=2 terminated (bootstrap 0), segment 3..=4 cut with bootstrap 1.5.
        let ends = [
            SegmentEnd {
                step: 2,
                value: 0.0,
                cost_value: 0.0,
            },
            SegmentEnd {
                step: 4,
                value: 1.5,
                cost_value: 0.0,
            },
        ];
        let g = 0.9;
        let next = [
            values[1] as f64,
            values[2] as f64,
            0.0,
            values[4] as f64,
            1.5,
        ];
        let (td, _) = gae(&rewards, &values, &ends, g, 0.0);
        for t in 0..5 {
            let delta = rewards[t] + g * next[t] - values[t] as f64;
            assert!((td[t] - delta).abs() < 1e-12, "λ = 0 at {t}");
        }
        // λ = 1: the target is the discounted return to the segment's end plus its bootstrap.
        let (_, mc) = gae(&rewards, &values, &ends, g, 1.0);
        let ret0 = 1.0 + g * 0.5 - g * g;
        let ret3 = 2.0 + g * 0.0 + g * g * 1.5;
        assert!((mc[0] - ret0).abs() < 1e-6 && (mc[3] - ret3).abs() < 1e-6);
        assert!((mc[4] - g * 1.5).abs() < 1e-6);
    }
}
