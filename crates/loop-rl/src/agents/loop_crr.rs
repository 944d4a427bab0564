//! Online LOOP-CRR's learner (appendix D.7): CRR (section `crr`) as the off-policy learner that
//! ARC plans on, in the online setting (`--algo loop-crr` without a dataset). It keeps its own
//! replay buffer (`crr.buffer_size`), acts uniformly for `crr.start_steps` steps and then with a
//! sample of its tanh-Gaussian policy while the planner cannot, and makes `crr.updates_per_step`
//! (20) CRR gradient steps per environment step on replay minibatches. The dataset's actions of
//! offline CRR are here the actions ARC executed: CRR's advantage-weighted regression imitates the
//! better ones.

use std::path::Path;

use loop_envs::BoxSpace;
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

use super::blocks::{UpdateSchedule, uniform_action};
use super::crr::CrrAgent;
use super::{Learner, LoopLearner, MetricSink, OnlineLearner};
use crate::buffer::{ReplayBuffer, Transition};
use crate::config::CrrConfig;
use crate::error::Result;
use crate::io::{read_json, write_json};
use crate::model_planner::PlanningPrior;
use crate::seeding::Seeds;

#[derive(Debug, Clone, Serialize, Deserialize)]
struct CrrLearnerState {
    /// Exploration: uniform actions before `start_steps`, policy samples after.
    act_rng: Pcg64,
    #[serde(flatten)]
    schedule: UpdateSchedule,
}

/// CRR learning online from its replay buffer (see the module docs).
pub struct CrrLearner {
    crr: CrrAgent,
    cfg: CrrConfig,
    buffer: ReplayBuffer,
    low: Vec<f32>,
    high: Vec<f32>,
    obs32: Vec<f32>,
    state: CrrLearnerState,
}

impl CrrLearner {
    pub fn new(
        cfg: &CrrConfig,
        obs_dim: usize,
        action_space: &BoxSpace,
        seeds: &Seeds,
    ) -> Result<Self> {
        let (low, high) = action_space.bounds_f32();
        Ok(Self {
            crr: CrrAgent::new(cfg, obs_dim, action_space, seeds)?,
            cfg: cfg.clone(),
            buffer: ReplayBuffer::new(cfg.buffer_size, obs_dim, low.len()),
            obs32: vec![0.0; obs_dim],
            state: CrrLearnerState {
                act_rng: seeds.rng("policy"),
                schedule: UpdateSchedule::default(),
            },
            low,
            high,
        })
    }

    pub fn crr(&self) -> &CrrAgent {
        &self.crr
    }

    /// The gradient steps due after the transition just stored: none before `start_steps` or
    /// while the buffer holds less than a minibatch, then `updates_per_step` per step.
    fn due_updates(&mut self) -> usize {
        self.state.schedule.due(
            self.cfg.start_steps,
            self.buffer.len(),
            self.cfg.batch_size,
            self.cfg.updates_per_step,
        )
    }
}

impl Learner for CrrLearner {
    fn act_eval(&mut self, obs: &[f64], new_episode: bool, action: &mut [f32]) -> Result<()> {
        self.crr.act_eval(obs, new_episode, action)
    }

    fn end_evaluation(&mut self) {
        self.crr.end_evaluation();
    }

    fn report_metrics(&self, out: &mut MetricSink) {
        self.crr.report_metrics(out);
    }

    fn reset_metrics(&mut self) {
        self.crr.reset_metrics();
    }

    fn save(&mut self, dir: &Path, with_buffer: bool) -> Result<()> {
        self.crr.save(dir, with_buffer)?;
        if with_buffer {
            self.buffer.save(&dir.join("replay.npz"))?;
        }
        write_json(&dir.join("crr_online_state.json"), &self.state)
    }

    fn load(&mut self, dir: &Path, with_buffer: bool) -> Result<()> {
        self.crr.load(dir, with_buffer)?;
        if with_buffer {
            self.buffer.load(&dir.join("replay.npz"))?;
        }
        self.state = read_json(&dir.join("crr_online_state.json"))?;
        Ok(())
    }

    fn planning_prior(&mut self) -> Option<&mut dyn PlanningPrior> {
        Some(self)
    }
}

impl OnlineLearner for CrrLearner {
    fn act(&mut self, obs: &[f64], step: usize, _new: bool, action: &mut [f32]) -> Result<()> {
        if step < self.cfg.start_steps {
            uniform_action(&mut self.state.act_rng, &self.low, &self.high, action);
            return Ok(());
        }
        for (d, s) in self.obs32.iter_mut().zip(obs) {
            *d = *s as f32;
        }
        self.crr
            .sample_batch(&self.obs32, 1, &mut self.state.act_rng, action)
    }

    fn observe(&mut self, t: &Transition<'_>) -> Result<()> {
        self.store(t);
        for _ in 0..self.due_updates() {
            self.crr.update_from_buffer(&self.buffer)?;
        }
        Ok(())
    }
}

forward_planning_prior!(CrrLearner, crr);

impl LoopLearner for CrrLearner {
    fn store(&mut self, t: &Transition<'_>) {
        self.buffer.push(t);
        self.state.schedule.record_step();
    }

    fn buffer(&self) -> &ReplayBuffer {
        &self.buffer
    }
}
