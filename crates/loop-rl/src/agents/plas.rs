//! PLAS, policy in the latent action space (Zhou et al. 2020; spec §2.6), the second offline
//! learner LOOP deploys:
//!
//! - a conditional VAE of the dataset's actions, encoder q(z | s, a) and decoder a = D(s, z)
//!   (tanh, scaled to the action bounds), trained alone for the first `plas.vae_steps` gradient
//!   steps on reconstruction MSE + `kl_weight` × KL(q ‖ N(0, I)), then frozen;
//! - a deterministic latent policy z = z_max · tanh(f(s)), so the policy's action D(s, π(s)) stays
//!   on the data's support, optionally followed by a perturbation layer
//!   a + Φ·tanh(g(s, a)) (scaled to half the action range, clipped to the bounds);
//! - TD3-style twin critics with polyak targets (critics and policy), the target
//!   λ·min(Q1', Q2') + (1 − λ)·max(Q1', Q2') at the target policy's next action, and the policy
//!   trained to maximise Q1(s, D(s, π(s))).

use std::path::Path;

use loop_envs::BoxSpace;
use loop_nn::{
    Activation, Adam, AdamConfig, Device, InferenceWorkspace, Mlp, Params, Tensor, TwinQ,
};
use rand_distr::{Distribution, StandardNormal};
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

use super::blocks::{BatchTensors, twin_td_step};
use super::parts::{Part, load_parts, save_parts};
use super::{Learner, MetricSink, OfflineLearner, finite_loss};
use crate::buffer::Batch;
use crate::buffer::TransitionData;
use crate::config::{PlasConfig, TerminalQ};
use crate::error::{Error, Result};
use crate::model_planner::PlanningPrior;
use crate::plan::{CriticValue, CriticWorkspace, Value as _};
use crate::seeding::Seeds;

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
struct Stats {
    vae_n: usize,
    vae_loss: f64,
    recon_loss: f64,
    kl_loss: f64,
    n: usize,
    q_loss: f64,
    pi_loss: f64,
    q_mean: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct PlasState {
    sample_rng: Pcg64,
    update_rng: Pcg64,
    vae_updates: u64,
    updates: u64,
    stats: Stats,
}

/// The policy's networks on the allocation-free slice path (evaluation and planning).
#[derive(Debug, Default)]
struct PolicyWorkspace {
    z: Vec<f32>,
    sz: Vec<f32>,
    sa: Vec<f32>,
    delta: Vec<f32>,
    ws: InferenceWorkspace,
}

fn grow(v: &mut Vec<f32>, n: usize) {
    if v.len() < n {
        v.resize(n, 0.0);
    }
}

pub struct PlasAgent {
    cfg: PlasConfig,
    obs_dim: usize,
    act_dim: usize,
    latent: usize,
    low: Vec<f32>,
    high: Vec<f32>,
    device: Device,
    /// Half the action range and its midpoint `[1, A]`, to scale tanh outputs to the bounds.
    half: Tensor,
    mid: Tensor,
    low_t: Tensor,
    high_t: Tensor,
    encoder: Mlp,
    decoder: Mlp,
    actor: Mlp,
    actor_target: Mlp,
    perturb: Option<(Mlp, Mlp)>,
    critics: TwinQ,
    vae_opt: Adam,
    actor_opt: Adam,
    critic_opt: Adam,
    batch: Batch,
    state: PlasState,
    policy_ws: PolicyWorkspace,
    critic_ws: CriticWorkspace,
    obs32: Vec<f32>,
}

impl PlasAgent {
    pub fn new(
        cfg: &PlasConfig,
        obs_dim: usize,
        action_space: &BoxSpace,
        seeds: &Seeds,
    ) -> Result<Self> {
        let device = Device::Cpu;
        let (low, high) = action_space.bounds_f32();
        let a = low.len();
        let latent = cfg.latent_factor * a;
        let mut init = seeds.rng("init");
        let widths = |first: usize, hidden: &[usize], last: usize| {
            let mut w = vec![first];
            w.extend_from_slice(hidden);
            w.push(last);
            w
        };
        let (relu, id, tanh) = (Activation::Relu, Activation::Identity, Activation::Tanh);
        let encoder = Mlp::new(
            &widths(obs_dim + a, &cfg.vae_hidden, 2 * latent),
            relu,
            id,
            &device,
            &mut init,
        )?;
        let decoder = Mlp::new(
            &widths(obs_dim + latent, &cfg.vae_hidden, a),
            relu,
            tanh,
            &device,
            &mut init,
        )?;
        let actor = Mlp::new(
            &widths(obs_dim, &cfg.actor_hidden, latent),
            relu,
            tanh,
            &device,
            &mut init,
        )?;
        let actor_target = actor.deep_clone()?;
        let perturb = if cfg.perturbation > 0.0 {
            let net = Mlp::new(
                &widths(obs_dim + a, &cfg.perturbation_hidden, a),
                relu,
                tanh,
                &device,
                &mut init,
            )?;
            let target = net.deep_clone()?;
            Some((net, target))
        } else {
            None
        };
        let critics = TwinQ::new(obs_dim + a, &cfg.critic_hidden, &device, &mut init)?;
        let mut vae_vars = encoder.params().vars();
        vae_vars.extend(decoder.params().vars());
        let vae_opt = Adam::plain(vae_vars, AdamConfig::with_lr(cfg.vae_lr))?;
        let mut actor_vars = actor.params().vars();
        if let Some((p, _)) = &perturb {
            actor_vars.extend(p.params().vars());
        }
        let actor_opt = Adam::plain(actor_vars, AdamConfig::with_lr(cfg.actor_lr))?;
        let critic_opt = Adam::plain(
            critics.trainable().vars(),
            AdamConfig::with_lr(cfg.critic_lr),
        )?;
        let row = |v: Vec<f32>| Tensor::from_vec(v, (1, a), &device).map_err(Error::from);
        let half = row(low.iter().zip(&high).map(|(l, h)| 0.5 * (h - l)).collect())?;
        let mid = row(low.iter().zip(&high).map(|(l, h)| 0.5 * (h + l)).collect())?;
        Ok(Self {
            cfg: cfg.clone(),
            obs_dim,
            act_dim: a,
            latent,
            half,
            mid,
            low_t: row(low.clone())?,
            high_t: row(high.clone())?,
            low,
            high,
            device,
            encoder,
            decoder,
            actor,
            actor_target,
            perturb,
            critics,
            vae_opt,
            actor_opt,
            critic_opt,
            batch: Batch::new(cfg.batch_size, obs_dim, a),
            state: PlasState {
                sample_rng: seeds.rng("buffer"),
                update_rng: seeds.rng("plas-update"),
                vae_updates: 0,
                updates: 0,
                stats: Stats::default(),
            },
            policy_ws: PolicyWorkspace::default(),
            critic_ws: CriticWorkspace::default(),
            obs32: vec![0.0; obs_dim],
        })
    }

    /// The checkpoint.
    fn parts(&mut self) -> Vec<Part<'_>> {
        vec![
            Part::Params("plas.safetensors", self.params()),
            Part::Optimiser("plas_vae_adam.safetensors", &mut self.vae_opt),
            Part::Optimiser("plas_actor_adam.safetensors", &mut self.actor_opt),
            Part::Optimiser("plas_critic_adam.safetensors", &mut self.critic_opt),
            Part::Json("plas_state.json", &mut self.state),
        ]
    }

    fn params(&self) -> Params {
        let mut p = self.encoder.params().prefixed("encoder");
        p.extend_prefixed("decoder", &self.decoder.params());
        p.extend_prefixed("actor", &self.actor.params());
        p.extend_prefixed("actor_target", &self.actor_target.params());
        if let Some((net, target)) = &self.perturb {
            p.extend_prefixed("perturbation", &net.params());
            p.extend_prefixed("perturbation_target", &target.params());
        }
        p.extend_prefixed("critics", &self.critics.params());
        p
    }

    /// The tanh output of a network scaled to the action bounds.
    fn to_bounds(&self, t: &Tensor) -> Result<Tensor> {
        t.broadcast_mul(&self.half)
            .and_then(|x| x.broadcast_add(&self.mid))
            .map_err(Error::from)
    }

    /// The policy's action for `obs` `[n, O]` through `actor` (and `perturb`): the decoder and
    /// the given networks as constants when `detached`, else gradients reach the policy only.
    fn policy_action(
        &self,
        obs: &Tensor,
        actor: &Mlp,
        perturb: Option<&Mlp>,
        detached: bool,
    ) -> Result<Tensor> {
        let z = if detached {
            actor.forward_detached(obs)
        } else {
            actor.forward(obs)
        }?;
        let z = (z * self.cfg.max_latent_action)?;
        let sz = Tensor::cat(&[obs, &z], 1)?;
        let decoded = self.to_bounds(&self.decoder.forward_detached(&sz)?)?;
        let Some(p) = perturb else {
            return Ok(decoded);
        };
        let sa = Tensor::cat(&[obs, &decoded], 1)?;
        let g = if detached {
            p.forward_detached(&sa)
        } else {
            p.forward(&sa)
        }?;
        let delta = (g.broadcast_mul(&self.half)? * self.cfg.perturbation)?;
        (decoded + delta)
            .and_then(|x| x.broadcast_maximum(&self.low_t))
            .and_then(|x| x.broadcast_minimum(&self.high_t))
            .map_err(Error::from)
    }

    fn vae_update(&mut self, obs: &Tensor, act: &Tensor) -> Result<()> {
        let (b, l) = (self.cfg.batch_size, self.latent);
        let sa = Tensor::cat(&[obs, act], 1)?;
        let h = self.encoder.forward(&sa)?;
        let mean = h.narrow(1, 0, l)?;
        // Clamped as in PLAS for numerical stability.
        let log_std = h.narrow(1, l, l).and_then(|x| x.clamp(-4f32, 15f32))?;
        let std = log_std.exp()?;
        let eps: Vec<f32> = (0..b * l)
            .map(|_| StandardNormal.sample(&mut self.state.update_rng))
            .collect();
        let eps = Tensor::from_vec(eps, (b, l), &self.device)?;
        let z = (&mean + (&std * eps)?)?;
        let sz = Tensor::cat(&[obs, &z], 1)?;
        let recon = self.to_bounds(&self.decoder.forward(&sz)?)?;
        let recon_loss = (recon - act)
            .and_then(|d| d.sqr())
            .and_then(|d| d.mean_all())?;
        // KL(N(μ, σ²) ‖ N(0, 1)) = −½ (1 + log σ² − μ² − σ²), averaged over rows and latents.
        let kl = ((log_std * 2.0)? + 1.0)
            .and_then(|x| x - mean.sqr()?)
            .and_then(|x| x - std.sqr()?)
            .and_then(|x| x.mean_all())
            .and_then(|x| x * -0.5)?;
        let loss = (&recon_loss + (&kl * self.cfg.kl_weight)?)?;
        finite_loss(&loss, "PLAS VAE")?;
        self.vae_opt.backward_step(&loss)?;
        let s = &mut self.state.stats;
        s.vae_n += 1;
        s.vae_loss += loss.to_scalar::<f32>()? as f64;
        s.recon_loss += recon_loss.to_scalar::<f32>()? as f64;
        s.kl_loss += kl.to_scalar::<f32>()? as f64;
        self.state.vae_updates += 1;
        Ok(())
    }

    fn policy_update(&mut self) -> Result<()> {
        let t = BatchTensors::new(&self.batch, self.obs_dim, self.act_dim, &self.device)?;
        let (obs, act, next) = (&t.obs, &t.actions, &t.next_obs);

        // Critics: y = r + γ (1 − terminated) (λ min + (1 − λ) max) of Q'(s', π'(s')).
        let perturb_target = self.perturb.as_ref().map(|(_, t)| t);
        let next_a = self
            .policy_action(next, &self.actor_target, perturb_target, true)?
            .detach();
        let next_in = Tensor::cat(&[next, &next_a], 1)?;
        let q_next = self.critics.target(&next_in)?;
        let lambda = self.cfg.lambda;
        let q_soft = ((q_next.min(0)? * lambda)? + (q_next.max(0)? * (1.0 - lambda))?)?;
        let y = t.td_target(q_soft, self.cfg.gamma)?;
        let data_in = Tensor::cat(&[obs, act], 1)?;
        let (q, q_loss) = twin_td_step(
            &self.critics,
            &mut self.critic_opt,
            &data_in,
            &y,
            "PLAS critic",
        )?;

        // Policy: maximise Q1(s, D(s, π(s))) through the frozen decoder and critics.
        let perturb = self.perturb.as_ref().map(|(p, _)| p);
        let pi_a = self.policy_action(obs, &self.actor, perturb, false)?;
        let pi_in = Tensor::cat(&[obs, &pi_a], 1)?;
        let q1 = self
            .critics
            .forward_detached(&pi_in)
            .and_then(|q| Ok(q.get(0)?))?;
        let pi_loss = q1.mean_all().and_then(|x| x.neg())?;
        finite_loss(&pi_loss, "PLAS actor")?;
        self.actor_opt.backward_step(&pi_loss)?;

        self.critics.update_target(self.cfg.tau)?;
        let mut pairs = vec![(&self.actor_target, &self.actor)];
        if let Some((p, t)) = &self.perturb {
            pairs.push((t, p));
        }
        for (target, source) in pairs {
            target
                .params()
                .polyak_from(&source.params(), self.cfg.tau)?;
        }

        let s = &mut self.state.stats;
        s.n += 1;
        s.q_loss += q_loss.to_scalar::<f32>()? as f64;
        s.pi_loss += pi_loss.to_scalar::<f32>()? as f64;
        s.q_mean += q
            .get(0)
            .and_then(|x| x.mean_all())
            .and_then(|x| x.to_scalar::<f32>())? as f64;
        self.state.updates += 1;
        Ok(())
    }
}

impl Learner for PlasAgent {
    fn act_eval(&mut self, obs: &[f64], _new_episode: bool, action: &mut [f32]) -> Result<()> {
        let mut obs32 = std::mem::take(&mut self.obs32);
        for (d, s) in obs32.iter_mut().zip(obs) {
            *d = *s as f32;
        }
        let result = self.policy_batch(&obs32, 1, action);
        self.obs32 = obs32;
        result
    }

    fn report_metrics(&self, out: &mut MetricSink) {
        let s = &self.state.stats;
        let vae = |sum: f64| (s.vae_n > 0).then(|| sum / s.vae_n as f64);
        let avg = |sum: f64| (s.n > 0).then(|| sum / s.n as f64);
        out.put("vae_loss", vae(s.vae_loss))
            .put("recon_loss", vae(s.recon_loss))
            .put("kl_loss", vae(s.kl_loss))
            .put("q_loss", avg(s.q_loss))
            .put("pi_loss", avg(s.pi_loss))
            .put("q_mean", avg(s.q_mean))
            .put("vae_updates", Some(self.state.vae_updates as f64))
            .put("updates", Some(self.state.updates as f64));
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

    fn planning_prior(&mut self) -> Option<&mut dyn PlanningPrior> {
        Some(self)
    }
}

impl OfflineLearner for PlasAgent {
    fn check_data(&self, data: &TransitionData) -> Result<()> {
        super::crr::check_dataset(data, self.obs_dim, &self.low, &self.high)
    }

    fn pretrain_steps(&self) -> usize {
        self.cfg.vae_steps
    }

    fn update(&mut self, data: &TransitionData) -> Result<()> {
        data.sample_into(&mut self.batch, &mut self.state.sample_rng);
        if (self.state.vae_updates as usize) < self.cfg.vae_steps {
            let (b, o, a) = (self.cfg.batch_size, self.obs_dim, self.act_dim);
            let obs = Tensor::from_slice(&self.batch.obs, (b, o), &self.device)?;
            let act = Tensor::from_slice(&self.batch.actions, (b, a), &self.device)?;
            return self.vae_update(&obs, &act);
        }
        self.policy_update()
    }
}

impl PlanningPrior for PlasAgent {
    fn policy_batch(&mut self, obs: &[f32], rows: usize, out: &mut [f32]) -> Result<()> {
        let (o, a, l) = (self.obs_dim, self.act_dim, self.latent);
        if obs.len() != rows * o || out.len() != rows * a {
            return Err(Error::Input(format!(
                "PLAS policy: {} observations and {} outputs for {rows} rows of {o} and {a}",
                obs.len(),
                out.len()
            )));
        }
        let ws = &mut self.policy_ws;
        grow(&mut ws.z, rows * l);
        grow(&mut ws.sz, rows * (o + l));
        self.actor
            .infer(obs, rows, &mut ws.z[..rows * l], &mut ws.ws)?;
        let zmax = self.cfg.max_latent_action as f32;
        for r in 0..rows {
            let row = &mut ws.sz[r * (o + l)..(r + 1) * (o + l)];
            row[..o].copy_from_slice(&obs[r * o..(r + 1) * o]);
            for (d, z) in row[o..].iter_mut().zip(&ws.z[r * l..(r + 1) * l]) {
                *d = zmax * z;
            }
        }
        self.decoder
            .infer(&ws.sz[..rows * (o + l)], rows, out, &mut ws.ws)?;
        for (i, x) in out.iter_mut().enumerate() {
            let j = i % a;
            *x = 0.5 * (self.high[j] - self.low[j]) * *x + 0.5 * (self.high[j] + self.low[j]);
        }
        let Some((p, _)) = &self.perturb else {
            return Ok(());
        };
        grow(&mut ws.sa, rows * (o + a));
        grow(&mut ws.delta, rows * a);
        for r in 0..rows {
            let row = &mut ws.sa[r * (o + a)..(r + 1) * (o + a)];
            row[..o].copy_from_slice(&obs[r * o..(r + 1) * o]);
            row[o..].copy_from_slice(&out[r * a..(r + 1) * a]);
        }
        p.infer(
            &ws.sa[..rows * (o + a)],
            rows,
            &mut ws.delta[..rows * a],
            &mut ws.ws,
        )?;
        let phi = self.cfg.perturbation as f32;
        for (i, (x, g)) in out.iter_mut().zip(&ws.delta).enumerate() {
            let j = i % a;
            let half = 0.5 * (self.high[j] - self.low[j]);
            *x = (*x + phi * half * g).clamp(self.low[j], self.high[j]);
        }
        Ok(())
    }

    fn q_batch(
        &mut self,
        obs: &[f32],
        actions: &[f32],
        rows: usize,
        which: TerminalQ,
        out: &mut [f32],
    ) -> Result<()> {
        CriticValue {
            net: &self.critics,
            ws: &mut self.critic_ws,
        }
        .q(obs, actions, rows, which, out)
    }
}
