//! Building blocks that several learners share: a sampled minibatch as tensors, the TD target
//! r + γ (1 − terminated) V(s′), the twin-critic regression step towards it, a tanh-Gaussian
//! actor with twin critics as ARC's prior and terminal value, and the online off-policy
//! learners' schedule (uniform warm-up actions, gradient steps per environment step).

use loop_nn::{Adam, Device, TanhGaussian, Tensor, TwinQ};
use rand::{Rng, RngCore};
use serde::{Deserialize, Serialize};

use crate::config::TerminalQ;
use crate::plan::{
    Actor as _, ActorWorkspace, CriticValue, CriticWorkspace, DeterministicActor, Value as _,
};

use super::finite_loss;
use crate::buffer::Batch;
use crate::error::Result;

/// A uniform action in the box `[low, high]` (one draw per dimension, in order): the online
/// learners' actions before their `start_steps`, and the random policy's.
pub(crate) fn uniform_action(rng: &mut impl Rng, low: &[f32], high: &[f32], action: &mut [f32]) {
    for ((a, lo), hi) in action.iter_mut().zip(low).zip(high) {
        *a = rng.random_range(*lo..=*hi);
    }
}

/// When an online off-policy learner makes its gradient steps: none until it has seen
/// `start_steps` transitions and its buffer holds a minibatch, then `per_step` per environment
/// step, the fractional part carried over. Flattened into the learner's checkpointed state, so
/// its two counters keep their checkpoint names.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub(crate) struct UpdateSchedule {
    /// Fractional update credit (for `updates_per_step` below 1 or not an integer).
    pub update_credit: f64,
    /// Transitions stored so far.
    pub steps_seen: usize,
}

impl UpdateSchedule {
    /// Counts a stored transition.
    pub fn record_step(&mut self) {
        self.steps_seen += 1;
    }

    /// The gradient steps due after the transition just stored, given the buffer's length.
    pub fn due(
        &mut self,
        start_steps: usize,
        buffer_len: usize,
        batch_size: usize,
        per_step: f64,
    ) -> usize {
        if self.steps_seen < start_steps || buffer_len < batch_size {
            return 0;
        }
        self.update_credit += per_step;
        let mut due = 0;
        while self.update_credit >= 1.0 {
            self.update_credit -= 1.0;
            due += 1;
        }
        due
    }
}

/// A minibatch of `b` transitions as tensors: `obs` and `next_obs` `[b, obs_dim]`, `actions`
/// `[b, act_dim]`, `rewards` and `not_done` (1 − terminated) `[b]`.
pub(crate) struct BatchTensors {
    pub obs: Tensor,
    pub actions: Tensor,
    pub rewards: Tensor,
    pub next_obs: Tensor,
    pub not_done: Tensor,
}

impl BatchTensors {
    pub fn new(batch: &Batch, obs_dim: usize, act_dim: usize, dev: &Device) -> Result<Self> {
        let b = batch.size;
        let not_done: Vec<f32> = batch.terminated.iter().map(|t| 1.0 - t).collect();
        Ok(Self {
            obs: Tensor::from_slice(&batch.obs, (b, obs_dim), dev)?,
            actions: Tensor::from_slice(&batch.actions, (b, act_dim), dev)?,
            rewards: Tensor::from_slice(&batch.rewards, b, dev)?,
            next_obs: Tensor::from_slice(&batch.next_obs, (b, obs_dim), dev)?,
            not_done: Tensor::from_vec(not_done, b, dev)?,
        })
    }

    /// The TD target r + γ (1 − terminated) `next_value`, detached.
    pub fn td_target(&self, next_value: Tensor, gamma: f64) -> Result<Tensor> {
        Ok((&self.rewards + ((next_value * &self.not_done)? * gamma)?)?.detach())
    }
}

/// One gradient step of the twin critics towards `y` `[b]` on `obs_act` `[b, obs + act]`: the
/// sum over the two critics of each one's mean squared error, checked finite before the step
/// (`network` names the learner's critic in the error). Returns both critics' predictions
/// `[2, b]` (from before the step) and the loss.
pub(crate) fn twin_td_step(
    critics: &TwinQ,
    opt: &mut Adam,
    obs_act: &Tensor,
    y: &Tensor,
    network: &str,
) -> Result<(Tensor, Tensor)> {
    let q = critics.forward(obs_act)?;
    let err = q.broadcast_sub(&y.unsqueeze(0)?)?;
    let q_loss = err.sqr()?.mean(1)?.sum_all()?;
    finite_loss(&q_loss, network)?;
    opt.backward_step(&q_loss)?;
    Ok((q, q_loss))
}

/// [`twin_td_step`] with a weight per row: each critic's loss is Σ w (Q − y)² / Σ w (SAC-VE's
/// expansion rows, masked past a predicted termination). Returns the loss.
pub(crate) fn twin_weighted_td_step(
    critics: &TwinQ,
    opt: &mut Adam,
    obs_act: &Tensor,
    y: &Tensor,
    w: &Tensor,
    network: &str,
) -> Result<Tensor> {
    let q = critics.forward(obs_act)?;
    let err = q.broadcast_sub(&y.unsqueeze(0)?)?;
    let total = w.sum_all()?.to_scalar::<f32>()?.max(f32::MIN_POSITIVE) as f64;
    let q_loss = (err.sqr()?.broadcast_mul(&w.unsqueeze(0)?)?.sum_all()? / total)?;
    finite_loss(&q_loss, network)?;
    opt.backward_step(&q_loss)?;
    Ok(q_loss)
}

/// The planner's scratch for a tanh-Gaussian actor and twin critics (SAC, CRR): their batched
/// deterministic action, policy samples and critic values, without allocating once grown.
#[derive(Debug, Default)]
pub(crate) struct PriorScratch {
    actor: ActorWorkspace,
    critic: CriticWorkspace,
}

impl PriorScratch {
    /// `low + (tanh(mean) + 1)·(high − low)/2` per row.
    pub fn policy(
        &mut self,
        actor: &TanhGaussian,
        (low, high): (&[f32], &[f32]),
        obs: &[f32],
        rows: usize,
        out: &mut [f32],
    ) -> Result<()> {
        DeterministicActor {
            net: actor,
            low,
            high,
            ws: &mut self.actor,
        }
        .act(obs, rows, out)
    }

    /// One sample of the tanh-Gaussian policy per row, scaled to the bounds.
    pub fn sample(
        &mut self,
        actor: &TanhGaussian,
        (low, high): (&[f32], &[f32]),
        obs: &[f32],
        rows: usize,
        rng: &mut dyn RngCore,
        out: &mut [f32],
    ) -> Result<()> {
        DeterministicActor {
            net: actor,
            low,
            high,
            ws: &mut self.actor,
        }
        .sample(obs, rows, rng, out)
    }

    /// The twin critics combined as `which` says.
    pub fn q(
        &mut self,
        critics: &TwinQ,
        obs: &[f32],
        actions: &[f32],
        rows: usize,
        which: TerminalQ,
        out: &mut [f32],
    ) -> Result<()> {
        CriticValue {
            net: critics,
            ws: &mut self.critic,
        }
        .q(obs, actions, rows, which, out)
    }
}

#[cfg(test)]
mod tests {
    use super::UpdateSchedule;

    /// Nothing before `start_steps` or a full minibatch; then 1.5 updates per step come as 1, 2,
    /// 1, 2 (the half carried over), and 0.5 per step as one every other step.
    #[test]
    fn update_schedule_waits_then_carries_the_fraction() {
        let mut s = UpdateSchedule::default();
        let mut due = Vec::new();
        for buffer_len in 1..=6 {
            s.record_step();
            due.push(s.due(3, buffer_len, 2, 1.5));
        }
        assert_eq!(due, [0, 0, 1, 2, 1, 2]);
        // A buffer smaller than a minibatch holds the updates back even past start_steps.
        assert_eq!(s.due(0, 1, 2, 1.5), 0);
        let mut half = UpdateSchedule::default();
        let due: Vec<usize> = (0..4).map(|_| half.due(0, 10, 1, 0.5)).collect();
        assert_eq!(due, [0, 1, 0, 1]);
    }

    /// Flattened into a learner's state, the counters keep the names older checkpoints use.
    #[test]
    fn update_schedule_keeps_checkpoint_names() {
        #[derive(serde::Serialize, serde::Deserialize)]
        struct State {
            #[serde(flatten)]
            schedule: UpdateSchedule,
            updates: u64,
        }
        let old = r#"{"update_credit":0.25,"steps_seen":7,"updates":3}"#;
        let state: State = serde_json::from_str(old).unwrap();
        assert_eq!(
            state.schedule,
            UpdateSchedule {
                update_credit: 0.25,
                steps_seen: 7
            }
        );
        assert_eq!(serde_json::to_string(&state).unwrap(), old);
    }
}
