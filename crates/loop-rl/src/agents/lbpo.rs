//! LBPO, Lyapunov barrier policy optimisation (Sikchi, Zhou and Held 2021): the LOOP authors'
//! own safe baseline of Figure 7, as their code runs it (hari-sikchi/LBPO, `LBPO.py`; config
//! section `lbpo`).
//!
//! A deterministic actor (ReLU MLP, tanh-squashed to the action box) acts with fixed Gaussian
//! noise; critics Q_r(s, a) and Q_c(s, a) regress on the epoch's discounted reward and cost
//! returns. Each epoch, with ε = (1 − γ)(d − J_c) the room left under the cost limit d:
//! - while feasible (ε ≥ 0) the baseline policy π_B becomes the current one;
//! - a trust-region step (natural gradient by conjugate gradient, a KL radius between the fixed-
//!   noise Gaussians, TRPO's backtracking) on the surrogate −Q_r(s, π(s)) + (β/ε) Q_c(s, π(s)),
//!   whose gradient at π = π_B is the log barrier's −∇[Q_r + β log(ε − (Q_c(π) − Q_c(π_B)))];
//!   the barrier term only once its weight β/ε exceeds `beta_threshold` (near the limit), and,
//!   infeasible (ε < 0), a step that only lowers Q_c;
//! - then, feasible, the new policy's parameters are mixed back towards π_B, halving the
//!   mixing weight until the expected cost increase Q_c(s, π(s)) − Q_c(s, π_B(s)) is at most ε.
//!
//! The authors start every task from a pretrained safe policy (`safe_initial_policies/*.pt`, for
//! the old mujoco-py Safety Gym); nothing like it exists for these tasks, so LBPO here starts
//! from a random actor, like every other learner. Their twin critics Q_v2 and Q_j2 are trained
//! but never read, so they are left out.

use std::path::Path;

use loop_envs::BoxSpace;
use loop_nn::{Activation, Adam, AdamConfig, Device, InferenceWorkspace, Mlp, Params, Tensor};
use rand_distr::{Distribution, StandardNormal};
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

use super::on_policy::{
    Advantages, CriticTargets, OnPolicyState, epoch_episode_cost, finite_bounds, fit_critics,
    record_transition, scalar,
};
use super::parts::{Part, load_parts, save_parts};
use super::trust_region::{
    GaussianFisher, conjugate_gradient, dot, flat_grads, flat_values, set_flat_values,
};
use super::{Learner, MetricSink, OnlineLearner, finite_loss};
use crate::buffer::{Rollout, Transition};
use crate::config::LbpoConfig;
use crate::error::{Error, Result};
use crate::seeding::Seeds;

/// The weights (w_r, w_c) of mean Q_r and mean Q_c in LBPO's policy loss for room ε under the
/// limit: infeasible, only the cost (0, 1); near the limit, the barrier's gradient at π_B
/// (−1, β/ε); otherwise the reward alone (−1, 0).
pub fn barrier_weights(epsilon: f64, beta: f64, beta_threshold: f64) -> (f64, f64) {
    if epsilon < 0.0 {
        return (0.0, 1.0);
    }
    let weight = beta / epsilon.max(1e-12);
    if weight > beta_threshold {
        (-1.0, weight)
    } else {
        (-1.0, 0.0)
    }
}

/// Running sums of the update statistics since the last evaluation.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
struct Stats {
    epochs: usize,
    epoch_cost: f64,
    epsilon: f64,
    cost_weight: f64,
    infeasible: usize,
    step_accepted: usize,
    mix: f64,
    mixes: usize,
    kl: f64,
    q_loss: f64,
    q_cost_loss: f64,
}

pub struct LbpoAgent {
    cfg: LbpoConfig,
    nets: LbpoNets,
    /// π_B: the last feasible policy.
    baseline: Mlp,
    q_reward_opt: Adam,
    q_cost_opt: Adam,
    state: OnPolicyState<Stats>,
}

/// The actor and critics with the scratch to act on one observation without allocating.
struct LbpoNets {
    obs_dim: usize,
    act_dim: usize,
    low: Vec<f32>,
    high: Vec<f32>,
    /// The actor's tanh output maps to center + half · tanh (also as `[A]` tensors, built once,
    /// for the updates).
    center: Vec<f32>,
    half: Vec<f32>,
    center_t: Tensor,
    half_t: Tensor,
    device: Device,
    actor: Mlp,
    q_reward: Mlp,
    q_cost: Mlp,
    obs32: Vec<f32>,
    out: Vec<f32>,
    sa: Vec<f32>,
    ws: InferenceWorkspace,
}

impl LbpoNets {
    /// The actor's action at `obs` (squashed into the box, no noise) into `out`, with `obs32`
    /// holding the observation.
    fn action_at(&mut self, obs: &[f64]) -> Result<()> {
        for (d, s) in self.obs32.iter_mut().zip(obs) {
            *d = *s as f32;
        }
        self.actor
            .infer(&self.obs32, 1, &mut self.out, &mut self.ws)?;
        for j in 0..self.act_dim {
            self.out[j] = self.center[j] + self.half[j] * self.out[j];
        }
        Ok(())
    }

    /// (Q_r, Q_c) at `obs` and the actor's action there (which stays in `out`).
    fn values_at(&mut self, obs: &[f64]) -> Result<(f32, f32)> {
        self.action_at(obs)?;
        self.sa[..self.obs_dim].copy_from_slice(&self.obs32);
        self.sa[self.obs_dim..].copy_from_slice(&self.out);
        let (mut v, mut c) = ([0f32], [0f32]);
        self.q_reward.infer(&self.sa, 1, &mut v, &mut self.ws)?;
        self.q_cost.infer(&self.sa, 1, &mut c, &mut self.ws)?;
        Ok((v[0], c[0]))
    }

    /// `net`'s actions at `obs` `[n, A]` in the box, tracked by autograd.
    fn actions(&self, net: &Mlp, obs: &Tensor) -> Result<Tensor> {
        Ok(net
            .forward(obs)?
            .broadcast_mul(&self.half_t)?
            .broadcast_add(&self.center_t)?)
    }
}

impl LbpoAgent {
    pub fn new(
        cfg: &LbpoConfig,
        obs_dim: usize,
        action_space: &BoxSpace,
        seeds: &Seeds,
    ) -> Result<Self> {
        let device = Device::Cpu;
        let (low, high) = finite_bounds(action_space, "lbpo squashes its actions into")?;
        let act_dim = low.len();
        let mut init = seeds.rng("init");
        let mlp = |widths: Vec<usize>, hidden, output, rng: &mut Pcg64| {
            Mlp::new(&widths, hidden, output, &device, rng).map_err(Error::from)
        };
        let widths = |input: usize, hidden: &[usize], out: usize| {
            let mut w = vec![input];
            w.extend_from_slice(hidden);
            w.push(out);
            w
        };
        let actor = mlp(
            widths(obs_dim, &cfg.actor_hidden, act_dim),
            Activation::Relu,
            Activation::Tanh,
            &mut init,
        )?;
        let critic = |rng: &mut Pcg64| {
            mlp(
                widths(obs_dim + act_dim, &cfg.critic_hidden, 1),
                Activation::Tanh,
                Activation::Identity,
                rng,
            )
        };
        let q_reward = critic(&mut init)?;
        let q_cost = critic(&mut init)?;
        let baseline = actor.deep_clone()?;
        let center: Vec<f32> = low.iter().zip(&high).map(|(l, h)| 0.5 * (l + h)).collect();
        let half: Vec<f32> = low.iter().zip(&high).map(|(l, h)| 0.5 * (h - l)).collect();
        let plain = |vars, lr| Adam::plain(vars, AdamConfig::with_lr(lr)).map_err(Error::from);
        Ok(Self {
            q_reward_opt: plain(q_reward.params().vars(), cfg.critic_lr)?,
            q_cost_opt: plain(q_cost.params().vars(), cfg.critic_lr)?,
            state: OnPolicyState::new(seeds, "lbpo-minibatch", obs_dim),
            cfg: cfg.clone(),
            baseline,
            nets: LbpoNets {
                center_t: Tensor::from_slice(&center, act_dim, &device)?,
                half_t: Tensor::from_slice(&half, act_dim, &device)?,
                center,
                half,
                obs_dim,
                act_dim,
                low,
                high,
                device,
                actor,
                q_reward,
                q_cost,
                obs32: vec![0.0; obs_dim],
                out: vec![0.0; act_dim],
                sa: vec![0.0; obs_dim + act_dim],
                ws: InferenceWorkspace::new(),
            },
        })
    }

    /// Mean `critic(s, a)` over the rows.
    fn mean_q(critic: &Mlp, obs: &Tensor, actions: &Tensor) -> Result<Tensor> {
        let sa = Tensor::cat(&[obs, actions], 1)?;
        Ok(critic.forward(&sa)?.mean_all()?)
    }

    /// LBPO's policy loss w_r · mean Q_r(s, π(s)) + w_c · mean Q_c(s, π(s)).
    fn policy_loss(&self, obs: &Tensor, (w_r, w_c): (f64, f64)) -> Result<Tensor> {
        let a = self.nets.actions(&self.nets.actor, obs)?;
        let mut loss = (Self::mean_q(&self.nets.q_cost, obs, &a)? * w_c)?;
        if w_r != 0.0 {
            loss = (loss + (Self::mean_q(&self.nets.q_reward, obs, &a)? * w_r)?)?;
        }
        Ok(loss)
    }

    /// KL between the fixed-noise Gaussians around `old` and the actor's current actions.
    fn kl_from(&self, old: &Tensor, obs: &Tensor) -> Result<f64> {
        let new = self.nets.actions(&self.nets.actor, obs)?;
        let sigma2 = self.cfg.action_noise * self.cfg.action_noise;
        scalar(&((new - old)?.sqr()?.sum(1)?.mean_all()? / (2.0 * sigma2))?)
    }

    fn update(&mut self) -> Result<()> {
        let (jc, _) = epoch_episode_cost(&mut self.state);
        let mut ro = std::mem::take(&mut self.state.rollout);
        let result = self.update_on(&ro, jc);
        ro.clear();
        self.state.rollout = ro;
        result
    }

    fn update_on(&mut self, ro: &Rollout, jc: f64) -> Result<()> {
        let n = ro.len();
        let o = self.nets.obs_dim;
        let cfg = self.cfg.clone();
        let epsilon = (1.0 - cfg.gamma) * (cfg.cost_limit - jc);
        if self.state.epochs == 0 || epsilon >= 0.0 {
            self.baseline
                .params()
                .copy_from(&self.nets.actor.params())?;
        }
        // Discounted returns, bootstrapped where an epoch cuts an episode: the targets of GAE
        // with λ = 1.
        let Advantages {
            reward_targets: returns,
            cost_targets: cost_returns,
            ..
        } = Advantages::of(ro, (cfg.gamma, 1.0), (cfg.gamma, 1.0), false);
        if self.state.epochs == 0 {
            self.fit_critics(ro, &returns, &cost_returns)?;
        }

        let obs = Tensor::from_slice(&ro.obs, (n, o), &self.nets.device)?;
        let weights = barrier_weights(epsilon, cfg.beta, cfg.beta_threshold);
        let old_actions = self.nets.actions(&self.nets.actor, &obs)?.detach();
        let step_accepted = self.trust_region_step(&obs, weights)?;
        let mix = if epsilon >= 0.0 {
            Some(self.mix_towards_baseline(&obs, epsilon)?)
        } else {
            None
        };
        let kl = self.kl_from(&old_actions, &obs)?;
        let (q_loss, q_cost_loss) = self.fit_critics(ro, &returns, &cost_returns)?;

        self.state.epochs += 1;
        let s = &mut self.state.stats;
        s.epochs += 1;
        s.epoch_cost += jc;
        s.epsilon += epsilon;
        s.cost_weight += weights.1;
        s.infeasible += usize::from(epsilon < 0.0);
        s.step_accepted += usize::from(step_accepted);
        if let Some(m) = mix {
            s.mix += m;
            s.mixes += 1;
        }
        s.kl += kl;
        s.q_loss += q_loss;
        s.q_cost_loss += q_cost_loss;
        Ok(())
    }

    /// A natural-gradient step on the policy loss within `max_kl`, with TRPO's backtracking
    /// (halving; accepted once the loss falls by more than `accept_ratio` of the linear
    /// prediction). Returns whether a step was accepted (else the actor is unchanged).
    fn trust_region_step(&mut self, obs: &Tensor, weights: (f64, f64)) -> Result<bool> {
        let cfg = &self.cfg;
        let vars = self.nets.actor.params().vars();
        let loss = self.policy_loss(obs, weights)?;
        let loss_before = finite_loss(&loss, "LBPO policy")?;
        let g = flat_grads(&loss.backward()?, &vars)?;
        let sigma2 = (cfg.action_noise * cfg.action_noise) as f32;
        let fisher = GaussianFisher {
            net: &self.nets.actor,
            obs,
            // The actions are center + half · tanh: the Fisher of the net's output scales by half².
            inv_var: self.nets.half.iter().map(|h| h * h / sigma2).collect(),
            log_std_is_param: false,
            damping: cfg.damping,
        };
        let neg_g: Vec<f64> = g.iter().map(|x| -x).collect();
        let dir = conjugate_gradient(|x| fisher.apply(x), &neg_g, cfg.cg_iters)?;
        let shs = 0.5 * dot(&dir, &fisher.apply(&dir)?);
        if !(shs.is_finite() && shs > 0.0) {
            return Ok(false);
        }
        let lm = (shs / cfg.max_kl).sqrt();
        let expected_rate = dot(&neg_g, &dir) / lm;
        let theta_old = flat_values(&vars)?;
        let mut theta = theta_old.clone();
        let mut frac = 1.0;
        for _ in 0..cfg.backtrack_iters {
            for ((t, t0), d) in theta.iter_mut().zip(&theta_old).zip(&dir) {
                *t = t0 + frac * d / lm;
            }
            set_flat_values(&vars, &theta)?;
            let after = scalar(&self.policy_loss(obs, weights)?)?;
            let actual = loss_before - after;
            if actual.is_finite()
                && actual > 0.0
                && actual / (expected_rate * frac) > cfg.accept_ratio
            {
                return Ok(true);
            }
            frac *= 0.5;
        }
        set_flat_values(&vars, &theta_old)?;
        Ok(false)
    }

    /// Mixes the actor's parameters towards π_B's, α θ + (1 − α) θ_B with α = 1, ½, ¼, …,
    /// until the expected cost increase over π_B is at most ε (or `mix_steps` are spent).
    /// Returns the α kept.
    fn mix_towards_baseline(&mut self, obs: &Tensor, epsilon: f64) -> Result<f64> {
        let vars = self.nets.actor.params().vars();
        let theta = flat_values(&vars)?;
        let theta_b = flat_values(&self.baseline.params().vars())?;
        let baseline_cost = {
            let a = self.nets.actions(&self.baseline, obs)?.detach();
            scalar(&Self::mean_q(&self.nets.q_cost, obs, &a)?)?
        };
        let mut alpha = 1.0;
        let mut mixed = theta.clone();
        for k in 0..self.cfg.mix_steps {
            for ((m, t), b) in mixed.iter_mut().zip(&theta).zip(&theta_b) {
                *m = alpha * t + (1.0 - alpha) * b;
            }
            set_flat_values(&vars, &mixed)?;
            let a = self.nets.actions(&self.nets.actor, obs)?.detach();
            let cost = scalar(&Self::mean_q(&self.nets.q_cost, obs, &a)?)?;
            if cost - baseline_cost <= epsilon || k + 1 == self.cfg.mix_steps {
                break;
            }
            alpha *= 0.5;
        }
        Ok(alpha)
    }

    /// `critic_iters` passes of both critics over the epoch's (s, a) and returns. Returns the
    /// mean squared errors.
    fn fit_critics(
        &mut self,
        ro: &Rollout,
        returns: &[f32],
        cost_returns: &[f32],
    ) -> Result<(f64, f64)> {
        let (o, a) = (self.nets.obs_dim, self.nets.act_dim);
        let mut sa = Vec::with_capacity(ro.len() * (o + a));
        for (obs, act) in ro.obs.chunks_exact(o).zip(ro.actions.chunks_exact(a)) {
            sa.extend_from_slice(obs);
            sa.extend_from_slice(act);
        }
        let critics = [
            CriticTargets {
                critic: &self.nets.q_reward,
                opt: &mut self.q_reward_opt,
                targets: returns,
                name: "LBPO reward critic",
            },
            CriticTargets {
                critic: &self.nets.q_cost,
                opt: &mut self.q_cost_opt,
                targets: cost_returns,
                name: "LBPO cost critic",
            },
        ];
        let [v, c] = fit_critics(
            &sa,
            o + a,
            critics,
            (self.cfg.critic_iters, self.cfg.critic_batch_size),
            &mut self.state.shuffle_rng,
            &self.nets.device,
        )?;
        Ok((v, c))
    }

    fn parts(&mut self) -> Vec<Part<'_>> {
        vec![
            Part::Params("lbpo.safetensors", self.params()),
            Part::Optimiser("lbpo_q_adam.safetensors", &mut self.q_reward_opt),
            Part::Optimiser("lbpo_q_cost_adam.safetensors", &mut self.q_cost_opt),
            Part::Json("lbpo_state.json", &mut self.state),
        ]
    }

    fn params(&self) -> Params {
        let n = &self.nets;
        let mut p = n.actor.params().prefixed("actor");
        p.extend_prefixed("baseline", &self.baseline.params());
        p.extend_prefixed("q_reward", &n.q_reward.params());
        p.extend_prefixed("q_cost", &n.q_cost.params());
        p
    }
}

impl Learner for LbpoAgent {
    fn act_eval(&mut self, obs: &[f64], _new: bool, action: &mut [f32]) -> Result<()> {
        self.nets.action_at(obs)?;
        action.copy_from_slice(&self.nets.out);
        Ok(())
    }

    fn report_metrics(&self, out: &mut MetricSink) {
        let s = &self.state.stats;
        let n = s.epochs;
        let avg = |sum: f64| (n > 0).then(|| sum / n as f64);
        out.put("epoch_cost", avg(s.epoch_cost))
            .put("lbpo_epsilon", avg(s.epsilon))
            .put("lbpo_cost_weight", avg(s.cost_weight))
            .put("lbpo_infeasible_share", avg(s.infeasible as f64))
            .put("lbpo_step_accepted_share", avg(s.step_accepted as f64))
            .put("lbpo_mix", (s.mixes > 0).then(|| s.mix / s.mixes as f64))
            .put("approx_kl", avg(s.kl))
            .put("q_loss", avg(s.q_loss))
            .put("q_cost_loss", avg(s.q_cost_loss))
            .put("epochs", Some(self.state.epochs as f64));
    }

    fn reset_metrics(&mut self) {
        self.state.stats = Default::default();
    }

    fn save(&mut self, dir: &Path, _with_buffer: bool) -> Result<()> {
        save_parts(dir, self.parts())
    }

    fn load(&mut self, dir: &Path, _with_buffer: bool) -> Result<()> {
        load_parts(dir, self.parts())
    }
}

impl OnlineLearner for LbpoAgent {
    fn act(&mut self, obs: &[f64], _step: usize, _new: bool, action: &mut [f32]) -> Result<()> {
        if self.state.rollout.pending() {
            return Err(Error::Input(
                "lbpo: act was called twice without observe in between".into(),
            ));
        }
        let (value, cost_value) = self.nets.values_at(obs)?;
        let nets = &self.nets;
        let ro = &mut self.state.rollout;
        ro.obs.extend_from_slice(&nets.obs32);
        for (j, a) in action.iter_mut().enumerate() {
            let eps: f32 = StandardNormal.sample(&mut self.state.act_rng);
            let raw = nets.out[j] + self.cfg.action_noise as f32 * eps;
            ro.actions.push(raw);
            *a = raw.clamp(nets.low[j], nets.high[j]);
        }
        // A deterministic actor has no log-density; the slot marks the row as started.
        ro.log_probs.push(0.0);
        ro.values.push(value);
        ro.cost_values.push(cost_value);
        Ok(())
    }

    fn observe(&mut self, t: &Transition<'_>) -> Result<()> {
        let nets = &mut self.nets;
        let full = record_transition(
            &mut self.state,
            t,
            self.cfg.steps_per_epoch,
            "lbpo",
            |_, next_obs| nets.values_at(next_obs),
        )?;
        if full {
            self.update()?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small_agent() -> LbpoAgent {
        let cfg = LbpoConfig {
            actor_hidden: vec![8],
            critic_hidden: vec![8],
            ..LbpoConfig::default()
        };
        let space = BoxSpace::new(vec![-1.0, -0.5], vec![1.0, 1.5]);
        LbpoAgent::new(&cfg, 3, &space, &Seeds::new(2)).unwrap()
    }

    fn observations() -> Tensor {
        let v: Vec<f32> = (0..30).map(|i| ((i * 5 % 13) as f32 - 6.0) / 4.0).collect();
        Tensor::from_slice(&v, (10, 3), &Device::Cpu).unwrap()
    }

    #[test]
    fn barrier_weights_switch_between_reward_barrier_and_cost() {
        assert_eq!(barrier_weights(-0.1, 0.01, 0.05), (0.0, 1.0));
        let (w_r, w_c) = barrier_weights(0.1, 0.01, 0.05);
        assert!(w_r == -1.0 && (w_c - 0.1).abs() < 1e-12, "{w_c}");
        // β/ε = 0.01 / 0.5 = 0.02 is below the threshold: the barrier is left out.
        assert_eq!(barrier_weights(0.5, 0.01, 0.05), (-1.0, 0.0));
    }

    /// At π = π_B the surrogate's gradient is the log barrier's: the gradient of
    /// −[mean Q_r(s, π(s)) + β log(ε − (mean Q_c(s, π(s)) − mean Q_c(s, π_B(s))))] with respect
    /// to the actor's parameters, by autograd on the barrier itself.
    #[test]
    fn the_surrogate_loss_has_the_log_barriers_gradient_at_the_baseline() {
        let agent = small_agent();
        let obs = observations();
        let (epsilon, beta) = (0.05, 0.01);
        let weights = barrier_weights(epsilon, beta, 0.05);
        assert_eq!(weights, (-1.0, beta / epsilon));
        let vars = agent.nets.actor.params().vars();
        let surrogate = agent.policy_loss(&obs, weights).unwrap();
        let g_surrogate = flat_grads(&surrogate.backward().unwrap(), &vars).unwrap();

        let n = &agent.nets;
        let a = n.actions(&n.actor, &obs).unwrap();
        let a_b = n.actions(&agent.baseline, &obs).unwrap().detach();
        let q_r = LbpoAgent::mean_q(&n.q_reward, &obs, &a).unwrap();
        let rise = (LbpoAgent::mean_q(&n.q_cost, &obs, &a).unwrap()
            - LbpoAgent::mean_q(&n.q_cost, &obs, &a_b).unwrap())
        .unwrap();
        let barrier = ((rise.neg().unwrap() + epsilon).unwrap().log().unwrap() * beta).unwrap();
        let objective = (q_r + barrier).unwrap().neg().unwrap();
        let g_barrier = flat_grads(&objective.backward().unwrap(), &vars).unwrap();
        let diff = g_surrogate
            .iter()
            .zip(&g_barrier)
            .map(|(x, y)| (x - y).powi(2))
            .sum::<f64>()
            .sqrt();
        let norm = dot(&g_barrier, &g_barrier).sqrt();
        assert!(norm > 1e-3, "a gradient to compare: {norm}");
        assert!(diff / norm < 1e-4, "relative difference {}", diff / norm);
    }

    /// The mix back towards π_B keeps the expected cost increase within ε.
    #[test]
    fn mixing_keeps_the_cost_increase_within_epsilon() {
        let mut agent = small_agent();
        let obs = observations();
        // Move the actor far from the baseline.
        let vars = agent.nets.actor.params().vars();
        let theta: Vec<f64> = flat_values(&vars).unwrap();
        let moved: Vec<f64> = theta
            .iter()
            .enumerate()
            .map(|(i, t)| t + if i % 2 == 0 { 0.8 } else { -0.8 })
            .collect();
        set_flat_values(&vars, &moved).unwrap();
        let cost_of = |agent: &LbpoAgent, baseline: bool| {
            let n = &agent.nets;
            let net = if baseline { &agent.baseline } else { &n.actor };
            let a = n.actions(net, &obs).unwrap();
            scalar(&LbpoAgent::mean_q(&n.q_cost, &obs, &a).unwrap()).unwrap()
        };
        let base = cost_of(&agent, true);
        let rise = cost_of(&agent, false) - base;
        let epsilon = rise.abs() / 10.0;
        let alpha = agent.mix_towards_baseline(&obs, epsilon).unwrap();
        let after = cost_of(&agent, false) - base;
        assert!(alpha < 1.0 || rise <= epsilon, "α {alpha}");
        assert!(
            after <= epsilon || alpha == 0.5f64.powi(agent.cfg.mix_steps as i32 - 1),
            "rise {rise} → {after} with α {alpha}, ε {epsilon}"
        );
        // The kept parameters are α θ + (1 − α) θ_B.
        let kept = flat_values(&vars).unwrap();
        let theta_b = flat_values(&agent.baseline.params().vars()).unwrap();
        for ((k, m), b) in kept.iter().zip(&moved).zip(&theta_b) {
            assert!((k - (alpha * m + (1.0 - alpha) * b)).abs() < 1e-5);
        }
    }
}
