//! `loop-rl bench plan`: ARC with the paper's Table 3 settings on random networks.
//!
//! H 3, N 100, P 4, 5 iterations, β 0.05; a dynamics ensemble of 7 members of which the 5 elites
//! are computed (23 → 4×200 SiLU → 2·(17 + 1) for HalfCheetah's 17 + 6 dims), 256×256 actor and
//! twin critic. The dynamics here has the real model's arithmetic: standardised `[s, a]`, one
//! batched forward over `[elites, rows, features]`, the double-softplus log-variance bounds, a
//! sample mean + exp(½·logvar)·ε, Δs added to s, the last output as the reward. It implements
//! [`Dynamics::step_particles`]: the first step is evaluated once per (member, candidate) and
//! sampled once per particle.

use crate::config::PlannerConfig;
use crate::error::{Error, Result};
use crate::plan::{
    ActorWorkspace, CriticValue, CriticWorkspace, DeterministicActor, Dynamics, Planner,
};
use loop_envs::NeverTerminal;
use loop_nn::kernels::{fast_exp, fast_softplus};
use loop_nn::{Activation, Device, EnsembleMlp, InferenceWorkspace, TanhGaussian, TwinQ};
use rand::{Rng, RngCore, SeedableRng};
use rand_distr::{Distribution, StandardNormal};
use rand_pcg::Pcg64;
use std::time::Instant;

fn nn(e: loop_nn::Error) -> Error {
    Error::Input(format!("bench plan: {e}"))
}

/// A random probabilistic ensemble (the elites only) with the real model's step arithmetic.
pub struct RandomEnsemble {
    net: EnsembleMlp,
    obs_dim: usize,
    act_dim: usize,
    in_mean: Vec<f32>,
    in_inv_std: Vec<f32>,
    x: Vec<f32>,
    out: Vec<f32>,
    ws: InferenceWorkspace,
}

impl RandomEnsemble {
    pub fn new(
        elites: usize,
        obs_dim: usize,
        act_dim: usize,
        hidden: &[usize],
        rng: &mut impl Rng,
    ) -> Result<Self> {
        let d = obs_dim + act_dim;
        let mut widths = vec![d];
        widths.extend_from_slice(hidden);
        widths.push(2 * (obs_dim + 1));
        let net = EnsembleMlp::new(
            elites,
            &widths,
            Activation::Silu,
            Activation::Identity,
            &Device::Cpu,
            rng,
        )
        .map_err(nn)?;
        Ok(Self {
            net,
            obs_dim,
            act_dim,
            in_mean: (0..d).map(|_| rng.random_range(-0.1..0.1)).collect(),
            in_inv_std: (0..d).map(|_| rng.random_range(0.5..2.0)).collect(),
            x: Vec::new(),
            out: Vec::new(),
            ws: InferenceWorkspace::new(),
        })
    }
}

impl RandomEnsemble {
    /// The bounded outputs `[K, rows, 2·(O + 1)]` for standardised `[s, a]` rows.
    fn predict(&mut self, obs: &[f32], actions: &[f32], rows: usize) -> Result<()> {
        let (o, a, k) = (self.obs_dim, self.act_dim, self.net.members());
        let (d, od) = (o + a, 2 * (o + 1));
        let n = k * rows;
        if self.x.len() < n * d {
            self.x.resize(n * d, 0.0);
        }
        if self.out.len() < n * od {
            self.out.resize(n * od, 0.0);
        }
        let (x, out) = (&mut self.x[..n * d], &mut self.out[..n * od]);
        for ((xr, s), u) in x
            .chunks_exact_mut(d)
            .zip(obs.chunks_exact(o))
            .zip(actions.chunks_exact(a))
        {
            let input = s.iter().chain(u);
            for (((x, v), m), is) in xr
                .iter_mut()
                .zip(input)
                .zip(&self.in_mean)
                .zip(&self.in_inv_std)
            {
                *x = (v - m) * is;
            }
        }
        self.net
            .infer(x, rows, false, out, &mut self.ws)
            .map_err(nn)?;
        // The real model's double-softplus bounds (lo = −10, hi = 0.5).
        let h = o + 1;
        for row in out.chunks_exact_mut(od) {
            for v in &mut row[h..] {
                let lv = LV_HI - fast_softplus(LV_HI - *v);
                *v = LV_LO + fast_softplus(lv - LV_LO);
            }
        }
        Ok(())
    }

    /// One sample `s + mean + exp(½·logvar)·ε` of output row `y` for state `s`.
    fn sample(&self, y: &[f32], s: &[f32], rng: &mut dyn RngCore, next: &mut [f32]) -> f32 {
        let o = self.obs_dim;
        let (mean, lv) = y.split_at(o + 1);
        for (((x, sj), m), l) in next.iter_mut().zip(s).zip(mean).zip(lv) {
            let eps: f32 = StandardNormal.sample(&mut *rng);
            *x = sj + m + fast_exp(0.5 * l) * eps;
        }
        let eps: f32 = StandardNormal.sample(&mut *rng);
        mean[o] + fast_exp(0.5 * lv[o]) * eps
    }
}

const LV_LO: f32 = -10.0;
const LV_HI: f32 = 0.5;

impl Dynamics for RandomEnsemble {
    fn obs_dim(&self) -> usize {
        self.obs_dim
    }
    fn act_dim(&self) -> usize {
        self.act_dim
    }
    fn members(&self) -> usize {
        self.net.members()
    }
    fn step(
        &mut self,
        obs: &[f32],
        actions: &[f32],
        rows: usize,
        rng: &mut dyn RngCore,
        next_obs: &mut [f32],
        reward: &mut [f32],
    ) -> Result<()> {
        self.predict(obs, actions, rows)?;
        let (o, od) = (self.obs_dim, 2 * (self.obs_dim + 1));
        let n = self.net.members() * rows;
        let out = std::mem::take(&mut self.out);
        for (i, ((y, s), nx)) in out[..n * od]
            .chunks_exact(od)
            .zip(obs.chunks_exact(o))
            .zip(next_obs.chunks_exact_mut(o))
            .enumerate()
        {
            reward[i] = self.sample(y, s, rng, nx);
        }
        self.out = out;
        Ok(())
    }
    fn step_particles(
        &mut self,
        obs: &[f32],
        actions: &[f32],
        rows: usize,
        particles: usize,
        rng: &mut dyn RngCore,
        next_obs: &mut [f32],
        reward: &mut [f32],
    ) -> Result<bool> {
        self.predict(obs, actions, rows)?;
        let (o, od) = (self.obs_dim, 2 * (self.obs_dim + 1));
        let n = self.net.members() * rows;
        let out = std::mem::take(&mut self.out);
        for (i, (y, s)) in out[..n * od]
            .chunks_exact(od)
            .zip(obs.chunks_exact(o))
            .enumerate()
        {
            for q in 0..particles {
                let r = i * particles + q;
                reward[r] = self.sample(y, s, rng, &mut next_obs[r * o..(r + 1) * o]);
            }
        }
        self.out = out;
        Ok(true)
    }
}

/// Floating-point operations of one planning call (2 per multiply-add of the layers).
fn flops_per_call(cfg: &PlannerConfig, k: usize, o: usize, a: usize, hidden: &[usize]) -> f64 {
    let mlp = |widths: &[usize]| -> f64 {
        widths.windows(2).map(|w| (w[0] * w[1]) as f64).sum::<f64>() * 2.0
    };
    let mut model = vec![o + a];
    model.extend_from_slice(hidden);
    model.push(2 * (o + 1));
    let critic = [o + a, 256, 256, 1];
    let actor = [o, 256, 256, 2 * a];
    let n = cfg.population;
    let n_act = (cfg.actor_fraction * n as f64).floor() as usize;
    let h = cfg.horizon;
    let rows = (k * n * cfg.particles) as f64;
    // The first model step runs once per (member, candidate): its particles share the input.
    let model_rows = if h > 1 {
        (k * n) as f64 + rows * (h - 2) as f64
    } else {
        0.0
    };
    // terminal_q = q1 (the default): only the first critic runs.
    let iter = model_rows * mlp(&model) + rows * mlp(&critic);
    let propose = (n_act * h) as f64 * mlp(&actor) + (k * n_act * (h - 1)) as f64 * mlp(&model);
    cfg.iterations as f64 * iter + propose
}

/// Runs the benchmark and prints `hz`, `ms_per_call`, `gflops` (as JSON with `json`).
pub fn bench_plan(obs_dim: usize, act_dim: usize, json: bool) -> Result<()> {
    let cfg = PlannerConfig::default();
    let hidden = [200, 200, 200, 200];
    let elites = 5;
    let mut init = Pcg64::seed_from_u64(0);
    let mut dynamics = RandomEnsemble::new(elites, obs_dim, act_dim, &hidden, &mut init)?;
    let low = vec![-1.0f32; act_dim];
    let high = vec![1.0f32; act_dim];
    let critic = TwinQ::new(obs_dim + act_dim, &[256, 256], &Device::Cpu, &mut init).map_err(nn)?;
    let actor = TanhGaussian::new(obs_dim, &[256, 256], &low, &high, &Device::Cpu, &mut init)
        .map_err(nn)?;
    let mut cws = CriticWorkspace::default();
    let mut aws = ActorWorkspace::default();
    let mut planner = Planner::new(&cfg, 0.99, obs_dim, &low, &high)?;
    planner.reserve(elites);
    let mut rng = Pcg64::seed_from_u64(1);
    let obs: Vec<f32> = (0..obs_dim).map(|_| rng.random_range(-1.0..1.0)).collect();
    let (warmup, calls) = (5, 60);
    let mut times = Vec::with_capacity(calls);
    let mut checksum = 0.0f64;
    for i in 0..warmup + calls {
        let t = Instant::now();
        let a = planner.act(
            &obs,
            true,
            &mut dynamics,
            &mut CriticValue {
                net: &critic,
                ws: &mut cws,
            },
            &mut DeterministicActor {
                net: &actor,
                low: &low,
                high: &high,
                ws: &mut aws,
            },
            &NeverTerminal,
            &mut rng,
        )?;
        let dt = t.elapsed().as_secs_f64();
        checksum += a.iter().map(|&v| v as f64).sum::<f64>();
        if i >= warmup {
            times.push(dt);
        }
    }
    times.sort_by(f64::total_cmp);
    let median = times[times.len() / 2];
    let flops = flops_per_call(&cfg, elites, obs_dim, act_dim, &hidden);
    let (hz, ms, gflops) = (1.0 / median, median * 1e3, flops / median / 1e9);
    let (p10, p90) = (
        times[times.len() / 10] * 1e3,
        times[times.len() * 9 / 10] * 1e3,
    );
    if json {
        println!(
            "{}",
            serde_json::json!({
                "bench": "plan",
                "planner": "arc",
                "obs_dim": obs_dim,
                "act_dim": act_dim,
                "horizon": cfg.horizon,
                "population": cfg.population,
                "particles": cfg.particles,
                "iterations": cfg.iterations,
                "elites": elites,
                "calls": calls,
                "hz": hz,
                "ms_per_call": ms,
                "ms_p10": p10,
                "ms_p90": p90,
                "gflop_per_call": flops / 1e9,
                "gflops": gflops,
                "threads": rayon::current_num_threads(),
                "checksum": checksum,
            })
        );
    } else {
        println!(
            "bench plan: ARC (H {}, N {}, P {}, {} iterations, β {}) on {obs_dim}+{act_dim} dims, {elites} elites of 4×200, {} calls",
            cfg.horizon, cfg.population, cfg.particles, cfg.iterations, cfg.actor_fraction, calls
        );
        println!("hz           {hz:.2}");
        println!("ms_per_call  {ms:.2}  (p10 {p10:.2}, p90 {p90:.2})");
        println!(
            "gflops       {gflops:.1}  ({:.2} GFLOP per call)",
            flops / 1e9
        );
    }
    Ok(())
}
