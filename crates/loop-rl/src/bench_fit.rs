//! `loop-rl bench fit`: the dynamics ensemble's training (spec §2.3, the default config: 7
//! members, 4×200 SiLU, batch 256, hold-out 20 % capped at 5000, evaluated after every epoch) on
//! synthetic transitions, timed per epoch for the fused training step and for the autograd
//! reference in the same invocation.
//!
//! The data are smooth random dynamics with noise (no simulator needed):
//! `s' = 0.95 s + 0.2 tanh(A s + B a) + 0.01 ε`, `r = tanh(c·s) - 0.1 |a|²`, uniform actions in
//! [-1, 1], episodes of 1000 steps from `s ~ N(0, 0.1²)`. `--write-data DIR` writes them as raw
//! float32 files for the PyTorch side (`scripts/bench_torch_model_fit.py`).

use std::path::Path;
use std::time::Instant;

use loop_nn::FitPath;
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use rand_pcg::Pcg64;

use crate::buffer::TransitionData;
use crate::config::ModelConfig;
use crate::error::{Error, IoContext, Result};
use crate::model::DynamicsModel;

/// `n` transitions of the module's dynamics, drawn from `seed` (none terminal).
pub fn synthetic_transitions(
    n: usize,
    obs_dim: usize,
    act_dim: usize,
    seed: u64,
) -> TransitionData {
    let (o, a) = (obs_dim, act_dim);
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut g = |scale: f32, len: usize| -> Vec<f32> {
        (0..len)
            .map(|_| scale * rng.sample::<f32, _>(StandardNormal))
            .collect()
    };
    let a_m = g(1.0 / (o as f32).sqrt(), o * o);
    let b_m = g(1.0 / (a as f32).sqrt(), o * a);
    let c = g(1.0 / (o as f32).sqrt(), o);
    let mut d = TransitionData {
        obs_dim,
        act_dim,
        obs: Vec::with_capacity(n * o),
        actions: Vec::with_capacity(n * a),
        rewards: Vec::with_capacity(n),
        next_obs: Vec::with_capacity(n * o),
        terminated: vec![false; n],
    };
    let mut s = vec![0f32; o];
    let mut act = vec![0f32; a];
    let mut s2 = vec![0f32; o];
    for t in 0..n {
        if t % 1000 == 0 {
            s.iter_mut()
                .for_each(|v| *v = 0.1 * rng.sample::<f32, _>(StandardNormal));
        }
        act.iter_mut()
            .for_each(|v| *v = rng.random_range(-1.0..=1.0));
        for i in 0..o {
            let mut z = 0f32;
            for j in 0..o {
                z += a_m[i * o + j] * s[j];
            }
            for j in 0..a {
                z += b_m[i * a + j] * act[j];
            }
            s2[i] = 0.95 * s[i] + 0.2 * z.tanh() + 0.01 * rng.sample::<f32, _>(StandardNormal);
        }
        let r = c.iter().zip(&s).map(|(c, s)| c * s).sum::<f32>().tanh()
            - 0.1 * act.iter().map(|v| v * v).sum::<f32>();
        d.obs.extend_from_slice(&s);
        d.actions.extend_from_slice(&act);
        d.rewards.push(r);
        d.next_obs.extend_from_slice(&s2);
        std::mem::swap(&mut s, &mut s2);
    }
    d
}

/// `data` as raw little-endian float32 files `obs.f32`, `actions.f32`, `rewards.f32`,
/// `next_obs.f32` and `meta.json` (dims, rows, the model's widths and decays) in `dir`, for
/// `scripts/bench_torch_model_fit.py`.
pub fn write_raw(data: &TransitionData, dir: &Path, cfg: &ModelConfig) -> Result<()> {
    std::fs::create_dir_all(dir).at(dir)?;
    for (name, v) in [
        ("obs.f32", &data.obs),
        ("actions.f32", &data.actions),
        ("rewards.f32", &data.rewards),
        ("next_obs.f32", &data.next_obs),
    ] {
        let bytes: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
        let path = dir.join(name);
        std::fs::write(&path, bytes).at(&path)?;
    }
    let meta = serde_json::json!({
        "obs_dim": data.obs_dim, "act_dim": data.act_dim, "rows": data.rewards.len(),
        "hidden": cfg.hidden, "weight_decay": cfg.weight_decay,
    });
    let path = dir.join("meta.json");
    std::fs::write(&path, meta.to_string()).at(&path)?;
    Ok(())
}

/// What `bench fit` measures.
#[derive(Debug, Clone)]
pub struct BenchFitOptions {
    pub rows: usize,
    pub obs_dim: usize,
    pub act_dim: usize,
    /// Epochs per timed call (early stopping off).
    pub epochs: usize,
    /// Timed calls per path (the median is reported); each starts from fresh weights.
    pub repeats: usize,
    /// The paths to time, in order.
    pub paths: Vec<FitPath>,
}

/// One path's timing.
#[derive(Debug, Clone)]
pub struct PathTiming {
    pub path: FitPath,
    /// Median over the repeats of a call's seconds per epoch (hold-out evaluation included).
    pub seconds_per_epoch: f64,
    /// Every repeat's seconds per epoch.
    pub samples: Vec<f64>,
    /// Training arithmetic per second (forward, backward and hold-out passes; 2 per multiply-add).
    pub gflops: f64,
    /// The elite hold-out MSE after the first call (equal across paths: same bits).
    pub elite_holdout_mse: f64,
}

/// Floating-point operations of one epoch: per member, forward + weight gradients on every
/// training row and input gradients below the first layer, and a forward pass over the hold-out.
pub fn flops_per_epoch(
    cfg: &ModelConfig,
    obs_dim: usize,
    act_dim: usize,
    train_rows: usize,
    holdout_rows: usize,
) -> f64 {
    let d = obs_dim + usize::from(cfg.learn_reward);
    let mut widths = vec![obs_dim + act_dim];
    widths.extend_from_slice(&cfg.hidden);
    widths.push(2 * d);
    let layer: Vec<f64> = widths
        .windows(2)
        .map(|w| 2.0 * (w[0] * w[1]) as f64)
        .collect();
    let forward: f64 = layer.iter().sum();
    let input_grads: f64 = layer[1..].iter().sum();
    let e = cfg.ensemble_size as f64;
    e * (train_rows as f64 * (2.0 * forward + input_grads) + holdout_rows as f64 * forward)
}

/// Times `epochs`-epoch fits on the same data and seeds for each path.
pub fn bench_fit(opts: &BenchFitOptions) -> Result<Vec<PathTiming>> {
    if opts.epochs == 0 || opts.repeats == 0 || opts.rows < 10 {
        return Err(Error::Input(format!(
            "bench fit: --epochs and --repeats must be at least 1 and --rows at least 10, got {}, {} and {}",
            opts.epochs, opts.repeats, opts.rows
        )));
    }
    let data = synthetic_transitions(opts.rows, opts.obs_dim, opts.act_dim, 0);
    let cfg = ModelConfig {
        max_epochs: opts.epochs,
        patience: usize::MAX,
        ..ModelConfig::default()
    };
    let mut out = Vec::new();
    for &path in &opts.paths {
        let mut samples = Vec::with_capacity(opts.repeats);
        let mut mse = f64::NAN;
        let mut flops = 0.0;
        for r in 0..opts.repeats {
            let mut model = DynamicsModel::new(
                &cfg,
                opts.obs_dim,
                opts.act_dim,
                &mut Pcg64::seed_from_u64(1),
            )?;
            model.set_fit_path(path);
            let t = Instant::now();
            let report = model.fit(&data.transitions(), &mut Pcg64::seed_from_u64(2))?;
            let seconds = t.elapsed().as_secs_f64();
            samples.push(seconds / report.epochs as f64);
            if r == 0 {
                mse = report.elite_holdout_mse();
                flops = flops_per_epoch(
                    &cfg,
                    opts.obs_dim,
                    opts.act_dim,
                    report.train_rows,
                    report.holdout_rows,
                );
            }
        }
        let mut sorted = samples.clone();
        sorted.sort_by(f64::total_cmp);
        let median = sorted[sorted.len() / 2];
        out.push(PathTiming {
            path,
            seconds_per_epoch: median,
            samples,
            gflops: flops / median / 1e9,
            elite_holdout_mse: mse,
        });
    }
    Ok(out)
}

/// The name of a path in the bench's output.
pub fn path_name(path: FitPath) -> &'static str {
    match path {
        FitPath::Fused => "fused",
        FitPath::Reference => "reference",
    }
}
