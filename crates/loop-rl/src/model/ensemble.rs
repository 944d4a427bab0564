//! The ensemble itself: input normaliser, network, log-variance bounds, elites, prediction, and
//! the saved model directory.

use std::path::Path;

use loop_nn::kernels::{bound_logvar_rows, fast_exp};
use loop_nn::{
    Activation, Adam, AdamConfig, Device, EnsembleMlp, FitPath, InferenceWorkspace, LogVarBounds,
    ParamGroup, Params, Tensor, init_rng,
};
use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::config::{ModelActivation, ModelConfig};
use crate::error::{Error, IoContext, Result};
use crate::normalise::Normaliser;

/// Which members a mean prediction computes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Members {
    /// Every trained member, in member order (`[E, rows, ·]`).
    All,
    /// The elites only, in the order of [`DynamicsModel::elites`] (`[K, rows, ·]`).
    Elites,
}

/// Scratch buffers of the prediction API. Make one per caller (e.g. with
/// [`DynamicsModel::workspace`] for the largest batch) and reuse it: once it has grown to the
/// largest batch, predicting allocates nothing.
#[derive(Debug, Default)]
pub struct PredictWorkspace {
    x: Vec<f32>,
    out: Vec<f32>,
    infer: InferenceWorkspace,
    /// The planner's N(0, 1) draws of one sampled step (see `ModelDynamics`).
    pub(crate) noise: Vec<f32>,
}

impl PredictWorkspace {
    pub fn new() -> Self {
        Self::default()
    }
}

/// The probabilistic dynamics ensemble (spec §2.3).
///
/// Inputs `[s, a]` are standardised; the network outputs, per member, the mean and the raw
/// log-variance of the targets `[Δs, r]` (`[Δs]` without a learned reward); the log-variance is
/// soft-clamped by the double-softplus rule between the bounds. Predictions add the mean `Δs`
/// to `s`.
pub struct DynamicsModel {
    pub(crate) cfg: ModelConfig,
    pub(crate) obs_dim: usize,
    pub(crate) act_dim: usize,
    pub(crate) net: EnsembleMlp,
    pub(crate) bounds: LogVarBounds,
    pub(crate) norm: Normaliser,
    /// Reciprocal of `norm.std` (kept in step with it).
    inv_std: Vec<f32>,
    pub(crate) elites: Vec<usize>,
    /// A copy of the elite members' weights, so that planning computes elites only.
    elite_net: EnsembleMlp,
    /// The log-variance bounds as plain values (kept in step with `bounds`).
    lo: Vec<f32>,
    hi: Vec<f32>,
    pub(crate) holdout_mse: Vec<f64>,
    /// Adam state, kept across training calls (warm start); created by the first `fit`.
    pub(crate) opt: Option<Adam>,
    /// Training calls so far.
    pub(crate) calls: u64,
    /// The implementation of the training step (the fused one unless a benchmark asks).
    pub(crate) fit_path: FitPath,
}

impl std::fmt::Debug for DynamicsModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DynamicsModel")
            .field("obs_dim", &self.obs_dim)
            .field("act_dim", &self.act_dim)
            .field("members", &self.cfg.ensemble_size)
            .field("widths", &self.net.widths())
            .field("elites", &self.elites)
            .finish()
    }
}

/// Fewest rows worth splitting across threads (below, a block runs on the calling thread).
const PAR_MIN_ROWS: usize = 512;

/// Rows per block when `rows` rows are worth splitting into one block per thread of the rayon
/// pool (at least [`PAR_MIN_ROWS`] rows and more than one thread), else `None`.
pub(crate) fn rows_per_block(rows: usize) -> Option<usize> {
    let threads = rayon::current_num_threads();
    (threads > 1 && rows >= PAR_MIN_ROWS).then(|| rows.div_ceil(threads))
}

/// `f(first_row, block)` over consecutive blocks of whole rows (`row_len` floats each) of `data`,
/// one block per thread of the rayon pool once there are [`PAR_MIN_ROWS`] rows. Each row is
/// seen once by the same code, so the result does not depend on the split.
pub(crate) fn for_row_blocks(
    data: &mut [f32],
    row_len: usize,
    f: impl Fn(usize, &mut [f32]) + Sync + Send,
) {
    let rows = data.len() / row_len.max(1);
    let Some(per) = rows_per_block(rows) else {
        f(0, data);
        return;
    };
    use rayon::prelude::*;
    data.par_chunks_mut(per * row_len)
        .enumerate()
        .for_each(|(i, block)| f(i * per, block));
}

/// Checks the §2.3 hyperparameters that the model and trainer rely on. (The negated comparisons
/// reject NaN too.)
#[allow(clippy::neg_cmp_op_on_partial_ord)]
pub(crate) fn validate(cfg: &ModelConfig, obs_dim: usize, act_dim: usize) -> Result<()> {
    let bad = |m: String| Err(Error::Input(format!("model config: {m}")));
    if obs_dim == 0 || act_dim == 0 {
        return bad(format!(
            "observation and action dimensions must be positive, got {obs_dim} and {act_dim}"
        ));
    }
    if cfg.ensemble_size == 0 {
        return bad("model.ensemble_size must be at least 1".into());
    }
    if cfg.elites == 0 || cfg.elites > cfg.ensemble_size {
        return bad(format!(
            "model.elites must be in 1..={} (model.ensemble_size), got {}",
            cfg.ensemble_size, cfg.elites
        ));
    }
    if cfg.hidden.is_empty() || cfg.hidden.contains(&0) {
        return bad(format!(
            "model.hidden must list positive widths, got {:?}",
            cfg.hidden
        ));
    }
    if cfg.weight_decay.len() != cfg.hidden.len() + 1 {
        return bad(format!(
            "model.weight_decay needs one value per layer ({} hidden + 1 output = {}), got {}",
            cfg.hidden.len(),
            cfg.hidden.len() + 1,
            cfg.weight_decay.len()
        ));
    }
    if cfg.weight_decay.iter().any(|w| !(*w >= 0.0)) {
        return bad(format!(
            "model.weight_decay must be >= 0, got {:?}",
            cfg.weight_decay
        ));
    }
    if !(cfg.logvar_min < cfg.logvar_max) {
        return bad(format!(
            "model.logvar_min ({}) must be below model.logvar_max ({})",
            cfg.logvar_min, cfg.logvar_max
        ));
    }
    if !(cfg.lr > 0.0) || cfg.batch_size == 0 {
        return bad(format!(
            "model.lr must be > 0 and model.batch_size >= 1, got {} and {}",
            cfg.lr, cfg.batch_size
        ));
    }
    if !(cfg.holdout_ratio > 0.0 && cfg.holdout_ratio < 1.0) || cfg.max_holdout == 0 {
        return bad(format!(
            "model.holdout_ratio must be in (0, 1) and model.max_holdout >= 1, got {} and {}",
            cfg.holdout_ratio, cfg.max_holdout
        ));
    }
    if cfg.patience == 0 || !(cfg.improvement >= 0.0) {
        return bad(format!(
            "model.patience must be >= 1 and model.improvement >= 0, got {} and {}",
            cfg.patience, cfg.improvement
        ));
    }
    if cfg.max_epochs == 0 && cfg.max_updates == 0 && cfg.improvement == 0.0 {
        return bad(
            "model.improvement = 0 with no cap (model.max_epochs = 0, model.max_updates = 0) may never stop: set model.improvement > 0 (e.g. 0.01) or a cap"
                .into(),
        );
    }
    Ok(())
}

impl DynamicsModel {
    /// Adam over the model's parameters: one group per layer's weights with that layer's L2 decay
    /// (coupled, i.e. the gradient of `decay/2 · ‖W‖²`), the biases and the learnable bounds without.
    pub(crate) fn new_optimizer(&self) -> Result<Adam> {
        let cfg = &self.cfg;
        let mut groups: Vec<ParamGroup> = self
            .net
            .weights()
            .iter()
            .zip(&cfg.weight_decay)
            .map(|(w, wd)| ParamGroup::new(vec![w.clone()], *wd))
            .collect();
        let mut free = self.net.biases().to_vec();
        free.extend(self.bounds.trainable());
        groups.push(ParamGroup::new(free, 0.0));
        Adam::new(groups, AdamConfig::with_lr(cfg.lr)).map_err(Error::Model)
    }

    /// A fresh ensemble for `obs_dim` observations and `act_dim` actions; `rng` initialises the
    /// weights (e.g. `seeds.rng("model")`). Elites start as the first `cfg.elites` members and the
    /// normaliser as the identity until the first [`DynamicsModel::fit`].
    pub fn new(
        cfg: &ModelConfig,
        obs_dim: usize,
        act_dim: usize,
        rng: &mut impl Rng,
    ) -> Result<Self> {
        validate(cfg, obs_dim, act_dim)?;
        let out_dim = obs_dim + usize::from(cfg.learn_reward);
        let mut widths = vec![obs_dim + act_dim];
        widths.extend_from_slice(&cfg.hidden);
        widths.push(2 * out_dim);
        let device = Device::Cpu;
        let hidden = match cfg.activation {
            ModelActivation::Silu => Activation::Silu,
            ModelActivation::Relu => Activation::Relu,
        };
        let net = EnsembleMlp::new(
            cfg.ensemble_size,
            &widths,
            hidden,
            Activation::Identity,
            &device,
            rng,
        )
        .map_err(Error::Model)?;
        let bounds = LogVarBounds::new(
            out_dim,
            cfg.logvar_min as f32,
            cfg.logvar_max as f32,
            cfg.learn_logvar_bounds,
            &device,
        )
        .map_err(Error::Model)?;
        let elites: Vec<usize> = (0..cfg.elites).collect();
        let elite_net = build_elite_net(&net, &elites)?;
        let norm = Normaliser::identity(obs_dim + act_dim);
        let mut m = Self {
            cfg: cfg.clone(),
            obs_dim,
            act_dim,
            inv_std: vec![1.0; norm.dim()],
            norm,
            net,
            bounds,
            elites,
            elite_net,
            lo: Vec::new(),
            hi: Vec::new(),
            holdout_mse: Vec::new(),
            opt: None,
            calls: 0,
            fit_path: FitPath::Fused,
        };
        m.refresh_bounds()?;
        Ok(m)
    }

    pub fn config(&self) -> &ModelConfig {
        &self.cfg
    }
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }
    /// Whether the reward is a model output (otherwise callers use the task's reward function).
    pub fn learns_reward(&self) -> bool {
        self.cfg.learn_reward
    }
    /// Target dimension: `obs_dim` (+1 with a learned reward).
    pub fn target_dim(&self) -> usize {
        self.obs_dim + usize::from(self.cfg.learn_reward)
    }
    /// Trained members `E`.
    pub fn members(&self) -> usize {
        self.cfg.ensemble_size
    }
    /// The elite members (indices into `0..E`), best hold-out MSE first.
    pub fn elites(&self) -> &[usize] {
        &self.elites
    }
    pub fn num_elites(&self) -> usize {
        self.elites.len()
    }
    /// Hold-out MSE per member from the last training call (empty before the first).
    pub fn holdout_mse(&self) -> &[f64] {
        &self.holdout_mse
    }
    pub fn normaliser(&self) -> &Normaliser {
        &self.norm
    }
    /// The network (all members).
    pub fn network(&self) -> &EnsembleMlp {
        &self.net
    }
    pub fn logvar_bounds(&self) -> &LogVarBounds {
        &self.bounds
    }
    /// Training calls so far.
    pub fn training_calls(&self) -> u64 {
        self.calls
    }

    /// Which implementation of the training step [`DynamicsModel::fit`] runs: the fused one
    /// (the default) or the autograd reference, which computes the same bits more slowly (for
    /// benchmarks and tests).
    pub fn set_fit_path(&mut self, path: FitPath) {
        self.fit_path = path;
    }

    /// A workspace already large enough for `rows` rows per member (so even the first call
    /// allocates nothing).
    pub fn workspace(&self, rows: usize) -> PredictWorkspace {
        let e = self.members();
        PredictWorkspace {
            x: vec![0.0; e * rows * self.net.in_dim()],
            out: vec![0.0; e * rows * self.net.out_dim()],
            infer: InferenceWorkspace::for_ensemble(&self.net, rows),
            noise: Vec::new(),
        }
    }

    pub(crate) fn set_normaliser(&mut self, norm: Normaliser) {
        self.inv_std = norm.std.iter().map(|s| 1.0 / s).collect();
        self.norm = norm;
    }

    /// Sets the elites (and rebuilds the elite copy of their weights).
    pub fn set_elites(&mut self, elites: Vec<usize>) -> Result<()> {
        let e = self.members();
        if elites.is_empty() || elites.iter().any(|&i| i >= e) {
            return Err(Error::Input(format!(
                "elites {elites:?}: need at least one member index below {e}"
            )));
        }
        let mut seen = elites.clone();
        seen.sort_unstable();
        seen.dedup();
        if seen.len() != elites.len() {
            return Err(Error::Input(format!(
                "elites {elites:?}: an index appears twice"
            )));
        }
        self.elite_net = build_elite_net(&self.net, &elites)?;
        self.elites = elites;
        Ok(())
    }

    /// Re-reads the weights into the elite copy and the bounds into plain values (after the
    /// weights changed: training, loading).
    pub(crate) fn refresh(&mut self) -> Result<()> {
        self.elite_net = build_elite_net(&self.net, &self.elites)?;
        self.refresh_bounds()
    }

    fn refresh_bounds(&mut self) -> Result<()> {
        let b = self
            .bounds
            .var()
            .as_detached_tensor()
            .flatten_all()
            .and_then(|t| t.to_vec1::<f32>())
            .map_err(|e| Error::Model(e.into()))?;
        let d = self.bounds.dim();
        self.lo = b[..d].to_vec();
        self.hi = b[d..].to_vec();
        Ok(())
    }

    /// Standardised inputs `[s, a]` for `n` rows into `x` `[n, in]`.
    pub(crate) fn normalise_into(&self, obs: &[f32], actions: &[f32], x: &mut [f32]) {
        let (od, ad) = (self.obs_dim, self.act_dim);
        let k = od + ad;
        let (mean, inv) = (&self.norm.mean, &self.inv_std);
        for ((row, s), a) in x
            .chunks_exact_mut(k)
            .zip(obs.chunks_exact(od))
            .zip(actions.chunks_exact(ad))
        {
            for j in 0..od {
                row[j] = (s[j] - mean[j]) * inv[j];
            }
            for j in 0..ad {
                row[od + j] = (a[j] - mean[od + j]) * inv[od + j];
            }
        }
    }

    /// The predictive distribution of the targets `[Δs, r]` on slices: `obs` `[M, rows, obs_dim]`
    /// and `actions` `[M, rows, act_dim]` (member `m` reads slice `m`; `M` = E for
    /// [`Members::All`], K for [`Members::Elites`]); returns `[M, rows, 2D]` holding, per row, the
    /// `D` means then the `D` bounded log-variances. The slice lives in `ws`. Fused kernels,
    /// no autograd, no allocation once `ws` is warm.
    pub fn predict_distribution<'w>(
        &self,
        members: Members,
        obs: &[f32],
        actions: &[f32],
        rows: usize,
        ws: &'w mut PredictWorkspace,
    ) -> Result<&'w [f32]> {
        let (net, m) = match members {
            Members::All => (&self.net, self.members()),
            Members::Elites => (&self.elite_net, self.elites.len()),
        };
        let (od, ad) = (self.obs_dim, self.act_dim);
        if obs.len() != m * rows * od || actions.len() != m * rows * ad {
            return Err(Error::Input(format!(
                "model prediction: obs has {} values and actions {}, expected [{m} members x {rows} rows x {od}] = {} and [{m} x {rows} x {ad}] = {}",
                obs.len(),
                actions.len(),
                m * rows * od,
                m * rows * ad
            )));
        }
        let in_len = m * rows * (od + ad);
        let d = self.target_dim();
        let out_len = m * rows * 2 * d;
        if ws.x.len() < in_len {
            ws.x.resize(in_len, 0.0);
        }
        if ws.out.len() < out_len {
            ws.out.resize(out_len, 0.0);
        }
        let k = od + ad;
        for_row_blocks(&mut ws.x[..in_len], k, |first, block| {
            let n = block.len() / k;
            self.normalise_into(
                &obs[first * od..(first + n) * od],
                &actions[first * ad..(first + n) * ad],
                block,
            );
        });
        net.infer(
            &ws.x[..in_len],
            rows,
            false,
            &mut ws.out[..out_len],
            &mut ws.infer,
        )
        .map_err(Error::Model)?;
        let (lo, hi) = (&self.lo[..d], &self.hi[..d]);
        // loop-nn's kernel runs the bounds on the CPU's widest vectors: as scalar code they were
        // a tenth of a planning call.
        for_row_blocks(&mut ws.out[..out_len], 2 * d, |_, block| {
            bound_logvar_rows(block, lo, hi)
        });
        Ok(&ws.out[..out_len])
    }

    /// One sampled step for planners (TS-∞): elites only. `obs` is `[K, rows, obs_dim]` and
    /// `actions` `[K, rows, act_dim]` with K = [`DynamicsModel::num_elites`]: row `r` of slice `k`
    /// is propagated by elite `elites()[k]` (keep a row in its slice for the whole horizon).
    /// Writes `next_obs` `[K, rows, obs_dim]` = `s + Δs` and, with a learned reward, `reward`
    /// `[K, rows]`, each drawn from the member's Gaussian with N(0, 1) noise from `rng`.
    /// `reward` must be `None` when the model does not learn the reward.
    #[allow(clippy::too_many_arguments)]
    pub fn step<R: Rng + ?Sized>(
        &self,
        obs: &[f32],
        actions: &[f32],
        rows: usize,
        rng: &mut R,
        next_obs: &mut [f32],
        reward: Option<&mut [f32]>,
        ws: &mut PredictWorkspace,
    ) -> Result<()> {
        self.step_impl(
            Members::Elites,
            obs,
            actions,
            rows,
            Some(rng),
            next_obs,
            reward,
            ws,
        )
    }

    /// The mean prediction (no noise) of every member or of the elites: `obs` `[M, rows,
    /// obs_dim]`, `actions` `[M, rows, act_dim]` → `next_obs` `[M, rows, obs_dim]`, `reward`
    /// `[M, rows]` (with a learned reward), member `m` reading and writing slice `m`.
    #[allow(clippy::too_many_arguments)]
    pub fn step_mean(
        &self,
        members: Members,
        obs: &[f32],
        actions: &[f32],
        rows: usize,
        next_obs: &mut [f32],
        reward: Option<&mut [f32]>,
        ws: &mut PredictWorkspace,
    ) -> Result<()> {
        self.step_impl::<rand_pcg::Pcg64>(members, obs, actions, rows, None, next_obs, reward, ws)
    }

    #[allow(clippy::too_many_arguments)]
    fn step_impl<R: Rng + ?Sized>(
        &self,
        members: Members,
        obs: &[f32],
        actions: &[f32],
        rows: usize,
        mut rng: Option<&mut R>,
        next_obs: &mut [f32],
        reward: Option<&mut [f32]>,
        ws: &mut PredictWorkspace,
    ) -> Result<()> {
        let od = self.obs_dim;
        if next_obs.len() != obs.len() {
            return Err(Error::Input(format!(
                "model prediction: next_obs has {} values, obs has {}; they must match",
                next_obs.len(),
                obs.len()
            )));
        }
        let total_rows = obs.len() / od.max(1);
        match (&reward, self.cfg.learn_reward) {
            (Some(r), true) if r.len() != total_rows => {
                return Err(Error::Input(format!(
                    "model prediction: reward has {} values, expected one per row ({total_rows})",
                    r.len()
                )));
            }
            (Some(_), false) => {
                return Err(Error::Input(
                    "model prediction: this model does not learn the reward (model.learn_reward = false); pass no reward buffer and use the task's reward function".into(),
                ));
            }
            _ => {}
        }
        let d = self.target_dim();
        let dist = self.predict_distribution(members, obs, actions, rows, ws)?;
        let mut reward = reward;
        for (i, ((o, s), ns)) in dist
            .chunks_exact(2 * d)
            .zip(obs.chunks_exact(od))
            .zip(next_obs.chunks_exact_mut(od))
            .enumerate()
        {
            let (mean, lv) = o.split_at(d);
            match rng.as_deref_mut() {
                Some(rng) => {
                    for j in 0..od {
                        let eps: f32 = rng.sample(StandardNormal);
                        ns[j] = s[j] + mean[j] + fast_exp(0.5 * lv[j]) * eps;
                    }
                    if let Some(r) = reward.as_deref_mut() {
                        let eps: f32 = rng.sample(StandardNormal);
                        r[i] = mean[od] + fast_exp(0.5 * lv[od]) * eps;
                    }
                }
                None => {
                    for j in 0..od {
                        ns[j] = s[j] + mean[j];
                    }
                    if let Some(r) = reward.as_deref_mut() {
                        r[i] = mean[od];
                    }
                }
            }
        }
        Ok(())
    }

    /// The same distribution as [`DynamicsModel::predict_distribution`] for all members through
    /// candle tensor ops (the generic path when [`loop_nn::force_generic`] is on): `inputs` raw
    /// `[s, a]` rows `[E, rows, in]` or `[rows, in]` (shared) → `[E, rows, 2D]`.
    pub fn distribution_tensor(&self, inputs: &Tensor) -> Result<Tensor> {
        let f = || -> loop_nn::Result<Tensor> {
            let k = self.net.in_dim();
            let mean = Tensor::from_slice(&self.norm.mean, k, &Device::Cpu)?;
            let inv = Tensor::from_slice(&self.inv_std, k, &Device::Cpu)?;
            let x = inputs.broadcast_sub(&mean)?.broadcast_mul(&inv)?;
            let out = self.net.forward_detached(&x)?;
            let d = self.target_dim();
            let rank = out.rank();
            let mu = out.narrow(rank - 1, 0, d)?;
            let lv = self.bounds.apply(&out.narrow(rank - 1, d, d)?)?;
            Ok(Tensor::cat(&[&mu, &lv], rank - 1)?)
        };
        f().map_err(Error::Model)
    }

    /// All parameters by name: the network (`net.l{i}.weight`, `net.l{i}.bias`) and
    /// `logvar_bounds`.
    pub fn params(&self) -> Params {
        let mut p = self.net.params().prefixed("net");
        p.extend_prefixed("bounds", &self.bounds.params());
        p
    }

    /// Writes the model directory: `weights.safetensors`, `model.json` (dimensions, config,
    /// normaliser, elites, hold-out MSE) and, after training, `optimizer.safetensors`.
    pub fn save(&self, dir: &Path) -> Result<()> {
        std::fs::create_dir_all(dir).at(dir)?;
        self.params()
            .save(dir.join(WEIGHTS_FILE))
            .map_err(|e| at_file(&dir.join(WEIGHTS_FILE), e))?;
        if let Some(opt) = &self.opt {
            opt.save(dir.join(OPTIMIZER_FILE))
                .map_err(|e| at_file(&dir.join(OPTIMIZER_FILE), e))?;
        }
        let meta = ModelMeta {
            format: FORMAT.into(),
            version: VERSION,
            obs_dim: self.obs_dim,
            act_dim: self.act_dim,
            config: self.cfg.clone(),
            normaliser: self.norm.clone(),
            elites: self.elites.clone(),
            holdout_mse: self.holdout_mse.clone(),
            training_calls: self.calls,
        };
        let path = dir.join(META_FILE);
        let text = serde_json::to_string_pretty(&meta)
            .map_err(|e| Error::Input(format!("{}: {e}", path.display())))?;
        std::fs::write(&path, text + "\n").at(&path)?;
        Ok(())
    }

    /// Loads a model directory written by [`DynamicsModel::save`] (the optimiser state too, when
    /// present, so training continues warm).
    /// [`DynamicsModel::load`], checked to be a model of `obs_dim` observations and `act_dim`
    /// actions.
    pub fn load_for(dir: &Path, obs_dim: usize, act_dim: usize) -> Result<Self> {
        let model = Self::load(dir)?;
        if (model.obs_dim, model.act_dim) != (obs_dim, act_dim) {
            return Err(Error::ModelDims {
                dir: dir.to_path_buf(),
                model_obs: model.obs_dim,
                model_act: model.act_dim,
                obs_dim,
                act_dim,
            });
        }
        Ok(model)
    }

    pub fn load(dir: &Path) -> Result<Self> {
        let path = dir.join(META_FILE);
        if !dir.is_dir() {
            return Err(Error::Input(format!(
                "{}: not a model directory (write one with `loop-rl model fit --out DIR`)",
                dir.display()
            )));
        }
        let text = std::fs::read_to_string(&path).at(&path)?;
        let meta: ModelMeta = serde_json::from_str(&text).map_err(|e| {
            Error::Input(format!(
                "{}: not a loop-rl model file ({e})",
                path.display()
            ))
        })?;
        if meta.format != FORMAT || meta.version != VERSION {
            return Err(Error::Input(format!(
                "{}: format `{}` version {}, this build reads `{FORMAT}` version {VERSION}",
                path.display(),
                meta.format,
                meta.version
            )));
        }
        check_network_size(&meta, &path, &dir.join(WEIGHTS_FILE))?;
        let in_dim = meta.obs_dim + meta.act_dim;
        if meta.normaliser.mean.len() != in_dim || meta.normaliser.std.len() != in_dim {
            return Err(Error::Input(format!(
                "{}: the normaliser has {} means and {} stds, expected {in_dim} (obs_dim + act_dim)",
                path.display(),
                meta.normaliser.mean.len(),
                meta.normaliser.std.len()
            )));
        }
        let mut model = Self::new(&meta.config, meta.obs_dim, meta.act_dim, &mut init_rng(0))?;
        let wpath = dir.join(WEIGHTS_FILE);
        model
            .params()
            .load(&wpath)
            .map_err(|e| at_file(&wpath, e))?;
        model.set_normaliser(meta.normaliser);
        if !meta.holdout_mse.is_empty() && meta.holdout_mse.len() != model.members() {
            return Err(Error::Input(format!(
                "{}: holdout_mse has {} values for {} members",
                path.display(),
                meta.holdout_mse.len(),
                model.members()
            )));
        }
        model.holdout_mse = meta.holdout_mse;
        model.calls = meta.training_calls;
        model.set_elites(meta.elites)?;
        model.refresh()?;
        let opath = dir.join(OPTIMIZER_FILE);
        if opath.exists() {
            let mut opt = model.new_optimizer()?;
            opt.load(&opath).map_err(|e| at_file(&opath, e))?;
            model.opt = Some(opt);
        }
        Ok(model)
    }
}

/// A loop-nn error about `path`, naming the file once (loop-nn's checkpoint errors already do).
fn at_file(path: &Path, e: loop_nn::Error) -> Error {
    let (file, text) = (path.display().to_string(), e.to_string());
    if text.contains(&file) {
        Error::Input(text)
    } else {
        Error::Input(format!("{file}: {text}"))
    }
}

/// The network that `model.json` (`path`) describes must fit in its weights file (`weights`,
/// float32 values) before it is allocated: a corrupt model.json claiming 10^12 parameters (or a
/// truncated weights file) is an error, not an aborted process.
fn check_network_size(meta: &ModelMeta, path: &Path, weights: &Path) -> Result<()> {
    let Ok(stored) = std::fs::metadata(weights).map(|m| m.len()) else {
        return Ok(()); // reading the weights names the problem
    };
    let out = meta
        .obs_dim
        .checked_add(usize::from(meta.config.learn_reward))
        .and_then(|d| d.checked_mul(2));
    let widths: Option<Vec<usize>> = std::iter::once(meta.obs_dim.checked_add(meta.act_dim))
        .chain(meta.config.hidden.iter().map(|&h| Some(h)))
        .chain(std::iter::once(out))
        .collect();
    let bytes = widths.and_then(|w| {
        w.windows(2)
            .try_fold(0u64, |sum, l| {
                (l[0] as u64)
                    .checked_add(1)?
                    .checked_mul(l[1] as u64)
                    .and_then(|n| sum.checked_add(n))
            })?
            .checked_mul(meta.config.ensemble_size as u64)?
            .checked_mul(4)
    });
    match bytes {
        Some(b) if b <= stored => Ok(()),
        _ => Err(Error::Input(format!(
            "{}: describes {} members of hidden widths {:?} (obs_dim {}, act_dim {}), {} of float32 weights, but {} holds {stored} bytes: the weights file is truncated or model.json is corrupt",
            path.display(),
            meta.config.ensemble_size,
            meta.config.hidden,
            meta.obs_dim,
            meta.act_dim,
            bytes.map_or("more bytes than a 64-bit size can count".to_string(), |b| {
                format!("{b} bytes")
            }),
            weights.display()
        ))),
    }
}

const FORMAT: &str = "loop-rl-dynamics-ensemble";
const VERSION: u32 = 1;
/// Weights of a saved model directory.
pub const WEIGHTS_FILE: &str = "weights.safetensors";
/// Dimensions, config, normaliser and elites of a saved model directory.
pub const META_FILE: &str = "model.json";
/// Adam state of a saved model directory.
pub const OPTIMIZER_FILE: &str = "optimizer.safetensors";

#[derive(Serialize, Deserialize)]
struct ModelMeta {
    format: String,
    version: u32,
    obs_dim: usize,
    act_dim: usize,
    config: ModelConfig,
    normaliser: Normaliser,
    elites: Vec<usize>,
    holdout_mse: Vec<f64>,
    training_calls: u64,
}

/// An ensemble holding copies of members `elites` of `net`, in that order.
fn build_elite_net(net: &EnsembleMlp, elites: &[usize]) -> Result<EnsembleMlp> {
    let f = || -> loop_nn::Result<EnsembleMlp> {
        let acts = (net.activation(0), net.activation(net.num_layers() - 1));
        let copy = EnsembleMlp::new(
            elites.len(),
            net.widths(),
            acts.0,
            acts.1,
            &Device::Cpu,
            &mut init_rng(0),
        )?;
        let idx: Vec<u32> = elites.iter().map(|&i| i as u32).collect();
        let idx = Tensor::from_vec(idx, elites.len(), &Device::Cpu)?;
        let pairs = net
            .weights()
            .iter()
            .zip(copy.weights())
            .chain(net.biases().iter().zip(copy.biases()));
        for (src, dst) in pairs {
            dst.set(&src.as_detached_tensor().index_select(&idx, 0)?)?;
        }
        Ok(copy)
    };
    f().map_err(Error::Model)
}
