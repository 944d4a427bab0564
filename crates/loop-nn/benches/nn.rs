//! W1–W3 (see `scripts/bench_nn.sh`, which runs the same workloads in PyTorch and prints the
//! ratios). Each workload runs on the fused path (`*/fused`, what users get) and on candle's
//! generic ops (`*/generic`, for reference).

use candle_core::{Device, Tensor, Var};
use criterion::{Criterion, criterion_group};
use loop_nn::{
    Activation, Adam, AdamConfig, EnsembleMlp, InferenceWorkspace, LogVarBounds, ParamGroup,
    TanhGaussian, TwinQ, force_generic, gaussian_nll, init_rng,
};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use std::hint::black_box;

fn randn(rng: &mut impl Rng, shape: &[usize]) -> Tensor {
    let n: usize = shape.iter().product();
    let v: Vec<f32> = (0..n).map(|_| StandardNormal.sample(rng)).collect();
    Tensor::from_vec(v, shape, &Device::Cpu).unwrap()
}

/// W1: planner forward, 5 members x 1200 rows, 23 -> 4 x 200 SiLU -> 36, no gradients.
fn w1(c: &mut Criterion) {
    let mut rng = init_rng(1);
    let widths = [23, 200, 200, 200, 200, 36];
    let net = EnsembleMlp::new(
        5,
        &widths,
        Activation::Silu,
        Activation::Identity,
        &Device::Cpu,
        &mut rng,
    )
    .unwrap();
    let rows = 1200;
    let x = randn(&mut rng, &[5, rows, 23]);
    let xs = x.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    let mut out = vec![0f32; 5 * rows * 36];
    let mut ws = InferenceWorkspace::for_ensemble(&net, rows);
    c.bench_function("w1_planner_forward/fused", |b| {
        b.iter(|| {
            net.infer(black_box(&xs), rows, false, &mut out, &mut ws)
                .unwrap();
            black_box(&out);
        })
    });
    c.bench_function("w1_planner_forward/tensor_fused", |b| {
        b.iter(|| black_box(net.forward_detached(black_box(&x)).unwrap()))
    });
    c.bench_function("w1_planner_forward/generic", |b| {
        let prev = force_generic(true);
        b.iter(|| black_box(net.forward_detached(black_box(&x)).unwrap()));
        force_generic(prev);
    });
}

struct Sac {
    actor: TanhGaussian,
    critic: TwinQ,
    log_alpha: Var,
    actor_opt: Adam,
    critic_opt: Adam,
    alpha_opt: Adam,
    target_entropy: f64,
}

struct Batch {
    obs: Tensor,
    act: Tensor,
    rew: Tensor,
    next_obs: Tensor,
    done: Tensor,
}

impl Sac {
    fn new(obs_dim: usize, act_dim: usize, rng: &mut impl Rng) -> Self {
        let dev = Device::Cpu;
        let lo = vec![-1.0; act_dim];
        let hi = vec![1.0; act_dim];
        let actor = TanhGaussian::new(obs_dim, &[256, 256], &lo, &hi, &dev, rng).unwrap();
        let critic = TwinQ::new(obs_dim + act_dim, &[256, 256], &dev, rng).unwrap();
        let log_alpha =
            Var::from_tensor(&Tensor::zeros((), candle_core::DType::F32, &dev).unwrap()).unwrap();
        let cfg = AdamConfig::with_lr(3e-4);
        Self {
            actor_opt: Adam::plain(actor.params().vars(), cfg).unwrap(),
            critic_opt: Adam::plain(critic.trainable().vars(), cfg).unwrap(),
            alpha_opt: Adam::plain(vec![log_alpha.clone()], cfg).unwrap(),
            actor,
            critic,
            log_alpha,
            target_entropy: -(act_dim as f64),
        }
    }

    /// One SAC update: critics (twin, targets), actor, temperature, polyak.
    fn update(&mut self, b: &Batch, rng: &mut impl Rng) {
        let n = b.obs.dim(0).unwrap();
        let gamma = 0.99;
        let alpha = self.log_alpha.as_detached_tensor().exp().unwrap();
        // Critic.
        let eps = self.actor.noise(n, &Device::Cpu, rng).unwrap();
        let next = self.actor.sample_detached(&b.next_obs, &eps).unwrap();
        let next_in = Tensor::cat(&[&b.next_obs, &next.action], 1).unwrap();
        let tq = self.critic.min_target(&next_in).unwrap();
        let soft = (tq - next.log_prob.broadcast_mul(&alpha).unwrap()).unwrap();
        let not_done = (1.0 - &b.done).unwrap();
        let y = (&b.rew + (soft * not_done).unwrap() * gamma)
            .unwrap()
            .detach();
        let q = self
            .critic
            .forward(&Tensor::cat(&[&b.obs, &b.act], 1).unwrap())
            .unwrap();
        let loss_q = (q
            .broadcast_sub(&y)
            .unwrap()
            .sqr()
            .unwrap()
            .sum_all()
            .unwrap()
            / n as f64)
            .unwrap();
        self.critic_opt.backward_step(&loss_q).unwrap();
        // Actor.
        let eps = self.actor.noise(n, &Device::Cpu, rng).unwrap();
        let s = self.actor.sample(&b.obs, &eps).unwrap();
        let qpi = self
            .critic
            .min_detached(&Tensor::cat(&[&b.obs, &s.action], 1).unwrap())
            .unwrap();
        let loss_pi = (s.log_prob.broadcast_mul(&alpha).unwrap() - qpi)
            .unwrap()
            .mean_all()
            .unwrap();
        self.actor_opt.backward_step(&loss_pi).unwrap();
        // Temperature.
        let lp = (s.log_prob.detach() + self.target_entropy).unwrap();
        let loss_a = lp
            .broadcast_mul(self.log_alpha.as_tensor())
            .unwrap()
            .mean_all()
            .unwrap()
            .neg()
            .unwrap();
        self.alpha_opt.backward_step(&loss_a).unwrap();
        self.critic.update_target(0.005).unwrap();
    }
}

/// W2: one SAC update at batch 256 (actor 17 -> 256 -> 256 -> 6+6, twin critics 23 -> 256 ->
/// 256 -> 1 with targets, automatic temperature, Adam steps, polyak).
fn w2(c: &mut Criterion) {
    for (name, generic) in [
        ("w2_sac_update/fused", false),
        ("w2_sac_update/generic", true),
    ] {
        let prev = force_generic(generic);
        let mut rng = init_rng(2);
        let mut sac = Sac::new(17, 6, &mut rng);
        let n = 256;
        let batch = Batch {
            obs: randn(&mut rng, &[n, 17]),
            act: randn(&mut rng, &[n, 6]).tanh().unwrap(),
            rew: randn(&mut rng, &[n]),
            next_obs: randn(&mut rng, &[n, 17]),
            done: Tensor::zeros(n, candle_core::DType::F32, &Device::Cpu).unwrap(),
        };
        c.bench_function(name, |bch| bch.iter(|| sac.update(&batch, &mut rng)));
        force_generic(prev);
    }
}

/// W3: one ensemble training step, W1's network with 256 rows per member, Gaussian NLL with
/// bounded log-variance, per-layer weight decay, backward, Adam.
fn w3(c: &mut Criterion) {
    for (name, generic) in [
        ("w3_ensemble_step/fused", false),
        ("w3_ensemble_step/generic", true),
    ] {
        let prev = force_generic(generic);
        let mut rng = init_rng(3);
        let widths = [23, 200, 200, 200, 200, 36];
        let net = EnsembleMlp::new(
            5,
            &widths,
            Activation::Silu,
            Activation::Identity,
            &Device::Cpu,
            &mut rng,
        )
        .unwrap();
        let bounds = LogVarBounds::fixed_default(18, &Device::Cpu).unwrap();
        let decays = [2.5e-5, 5e-5, 7.5e-5, 7.5e-5, 1e-4];
        let mut groups: Vec<ParamGroup> = net
            .weights()
            .iter()
            .zip(decays)
            .map(|(w, d)| ParamGroup::new(vec![w.clone()], d))
            .collect();
        groups.push(ParamGroup::new(net.biases().to_vec(), 0.0));
        let mut opt = Adam::new(groups, AdamConfig::with_lr(1e-3)).unwrap();
        let x = randn(&mut rng, &[5, 256, 23]);
        let y = randn(&mut rng, &[5, 256, 18]);
        c.bench_function(name, |b| {
            b.iter(|| {
                let out = net.forward(&x).unwrap();
                let loss = gaussian_nll(&out, &y, &bounds).unwrap();
                opt.backward_step(&loss).unwrap();
            })
        });
        force_generic(prev);
    }
}

criterion_group!(benches, w1, w2, w3);

fn main() {
    // SAFETY: first thing in main, no other thread exists yet.
    unsafe { loop_nn::init_threading(None) };
    benches();
    Criterion::default().configure_from_args().final_summary();
}
