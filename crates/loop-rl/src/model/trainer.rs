//! Training the ensemble (spec §2.3): the whole buffer, a fresh random hold-out per call, each
//! member its own shuffle, early stopping on the hold-out MSE, warm start, restore-best, elites.

use std::time::Instant;

use loop_nn::{Device, EnsembleFitStep, InferenceWorkspace, Tensor};
use rand::Rng;
use rand::seq::SliceRandom;

use super::ensemble::{DynamicsModel, validate};
use crate::buffer::Transitions;
use crate::error::{Error, Result};
use crate::normalise::Normaliser;
use crate::report::metrics::Row;

/// What one training call did (logged per call).
#[derive(Debug, Clone, PartialEq)]
pub struct FitReport {
    /// Epochs run (each member one pass over the training split; the last one may be partial
    /// when `model.max_updates` ends it).
    pub epochs: usize,
    /// Adam steps taken (minibatches per member).
    pub updates: usize,
    /// Gaussian NLL of the last epoch, mean over its minibatches and over members (the L2 term
    /// excluded; the bounds penalty included when the bounds are learnable).
    pub train_nll: f64,
    /// Hold-out MSE of each member's mean prediction of `[Δs, r]`, mean over rows and target
    /// dimensions, for the weights the model keeps (the best ones with `restore_best`).
    pub holdout_mse: Vec<f64>,
    /// Hold-out MSE per member before this call's first epoch.
    pub initial_holdout_mse: Vec<f64>,
    /// The epoch (0: before training) whose weights each member keeps.
    pub best_epoch: Vec<usize>,
    /// Elites, best first.
    pub elites: Vec<usize>,
    pub train_rows: usize,
    pub holdout_rows: usize,
    /// Wall-clock seconds of the call.
    pub seconds: f64,
    /// What ended the call.
    pub stopped_by: FitStop,
}

/// One finished epoch of a fit, as [`DynamicsModel::fit_with_progress`] reports it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpochProgress<'a> {
    pub epoch: usize,
    /// `model.max_epochs` (0: no cap, early stopping alone ends the fit).
    pub max_epochs: usize,
    /// This epoch's Gaussian NLL (as [`FitReport::train_nll`]).
    pub train_nll: f64,
    /// This epoch's hold-out MSE per member.
    pub holdout_mse: &'a [f64],
    /// Epochs in a row without a member gaining more than `model.improvement`; the fit stops
    /// when this reaches `patience` (`model.patience`).
    pub epochs_without_gain: usize,
    pub patience: usize,
    /// Wall-clock seconds since the fit began.
    pub seconds: f64,
}

impl EpochProgress<'_> {
    /// One line for a log: epoch, train NLL, mean and best member hold-out MSE, patience, time.
    pub fn line(&self) -> String {
        let of = if self.max_epochs > 0 {
            format!("/{}", self.max_epochs)
        } else {
            String::new()
        };
        let n = self.holdout_mse.len().max(1) as f64;
        let mean = self.holdout_mse.iter().sum::<f64>() / n;
        let best = self
            .holdout_mse
            .iter()
            .copied()
            .fold(f64::INFINITY, f64::min);
        format!(
            "model fit: epoch {}{of}  train NLL {:.4}  hold-out MSE mean {mean:.6} best {best:.6}  \
             no gain for {}/{} epochs  {:.2} s/epoch  {:.0} s",
            self.epoch,
            self.train_nll,
            self.epochs_without_gain,
            self.patience,
            self.seconds / self.epoch.max(1) as f64,
            self.seconds
        )
    }
}

/// What ended a fit: the spec's early stopping ("till convergence", appendix C.1), or one of the
/// optional caps (`model.max_epochs`, `model.max_updates`) before it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FitStop {
    /// `model.patience` epochs without a gain above `model.improvement`.
    EarlyStopping,
    /// `model.max_epochs` epochs ran before early stopping.
    EpochCap,
    /// `model.max_updates` Adam steps were spent before early stopping.
    UpdateBudget,
}

impl FitStop {
    /// The config key of the cap that ended the fit, if one did.
    pub fn cap_key(self) -> Option<&'static str> {
        match self {
            FitStop::EarlyStopping => None,
            FitStop::EpochCap => Some("model.max_epochs"),
            FitStop::UpdateBudget => Some("model.max_updates"),
        }
    }
}

impl FitReport {
    /// Mean hold-out MSE of the elites.
    pub fn elite_holdout_mse(&self) -> f64 {
        self.elites
            .iter()
            .map(|&e| self.holdout_mse[e])
            .sum::<f64>()
            / self.elites.len() as f64
    }

    /// As a metrics row: `model/epochs`, `model/updates`, `model/train_nll`, `model/holdout_mse` (elite mean),
    /// `model/holdout_mse_{e}` per member, `model/elite_{k}` (member index of the k-th elite),
    /// `model/seconds`.
    pub fn row(&self) -> Row {
        let mut row = Row::new();
        row.set("model/epochs", self.epochs as f64)
            .set("model/updates", self.updates as f64)
            .set("model/train_nll", self.train_nll)
            .set("model/holdout_mse", self.elite_holdout_mse())
            .set("model/seconds", self.seconds);
        for (e, m) in self.holdout_mse.iter().enumerate() {
            row.set(&format!("model/holdout_mse_{e}"), *m);
        }
        for (k, e) in self.elites.iter().enumerate() {
            row.set(&format!("model/elite_{k}"), *e as f64);
        }
        row
    }
}

impl DynamicsModel {
    /// The fewest transitions a fit accepts: enough for a non-empty hold-out and training split
    /// at `model.holdout_ratio`. Learners wait for this many before their first fit.
    pub fn min_fit_rows(&self) -> usize {
        (1.0 / self.cfg.holdout_ratio).ceil() as usize + 1
    }

    /// One training call (spec §2.3) on every transition in `data`; `rng` draws the hold-out and
    /// the shuffles (e.g. `seeds.rng("model")`, kept across calls). Continues from the current
    /// weights and optimiser state; refits the normaliser on this call's training split.
    pub fn fit<R: Rng + ?Sized>(&mut self, data: &Transitions, rng: &mut R) -> Result<FitReport> {
        self.fit_with_progress(data, rng, &mut |_| {})
    }

    /// [`DynamicsModel::fit`], calling `progress` after every epoch (the fit is the same).
    pub fn fit_with_progress<R: Rng + ?Sized>(
        &mut self,
        data: &Transitions,
        rng: &mut R,
        progress: &mut dyn FnMut(&EpochProgress<'_>),
    ) -> Result<FitReport> {
        let start = Instant::now();
        let cfg = self.cfg.clone();
        validate(&cfg, self.obs_dim, self.act_dim)?;
        let (od, ad) = (self.obs_dim, self.act_dim);
        let n = data.check(od, ad)?;
        let n_hold = ((n as f64 * cfg.holdout_ratio) as usize).min(cfg.max_holdout);
        if n_hold == 0 || n_hold >= n {
            return Err(Error::Input(format!(
                "model training: {n} transitions give {n_hold} hold-out rows (model.holdout_ratio = {}); need at least {} transitions",
                cfg.holdout_ratio,
                self.min_fit_rows()
            )));
        }
        let k = od + ad;
        let d = self.target_dim();
        let e = self.members();

        // A fresh random hold-out.
        let mut perm: Vec<usize> = (0..n).collect();
        perm.shuffle(rng);
        let (hold, train) = perm.split_at(n_hold);
        let raw = data.inputs(od, ad);
        let y = data.targets(od, cfg.learn_reward);
        self.set_normaliser(Normaliser::fit(&raw, k, train));
        let mut x = vec![0f32; n * k];
        self.normalise_into(data.obs, data.actions, &mut x);
        let xh: Vec<f32> = hold
            .iter()
            .flat_map(|&i| x[i * k..(i + 1) * k].iter().copied())
            .collect();
        let yh: Vec<f32> = hold
            .iter()
            .flat_map(|&i| y[i * d..(i + 1) * d].iter().copied())
            .collect();

        if self.opt.is_none() {
            self.opt = Some(self.new_optimizer()?);
        }
        let mut hws = InferenceWorkspace::new();
        let mut hout = vec![0f32; e * n_hold * 2 * d];
        let mut eval = |net: &loop_nn::EnsembleMlp| -> Result<Vec<f64>> {
            holdout_mse(net, &xh, &yh, n_hold, d, &mut hout, &mut hws)
        };

        let initial = eval(&self.net)?;
        // `best`: the lowest hold-out MSE seen per member (its weights are the ones restored);
        // `reference`: the MSE a member must beat by `improvement` to count as progress, which
        // is what early stopping watches. A gain below the threshold ends no patience but is
        // still kept ("keep the best weights seen").
        let mut best = initial.clone();
        let mut reference = initial.clone();
        let mut best_epoch = vec![0usize; e];
        let mut snapshot = if cfg.restore_best {
            Some(self.weights_snapshot()?)
        } else {
            None
        };
        let mut last = initial.clone();
        let mut since = 0usize;
        let mut epochs = 0usize;
        let mut train_nll = f64::NAN;
        let mut order: Vec<Vec<usize>> = vec![train.to_vec(); e];
        let bs = cfg.batch_size.min(train.len());
        let mut xb = vec![0f32; e * bs * k];
        let mut yb = vec![0f32; e * bs * d];
        let mut updates = 0usize;
        let mut step = EnsembleFitStep::with_path(self.fit_path);
        // `model.max_updates` (0: no budget) spent?
        let spent = |updates: usize| cfg.max_updates > 0 && updates >= cfg.max_updates;
        // `model.max_epochs = 0`: no cap, early stopping alone ends the fit (the appendix).
        let mut stopped_by = FitStop::EpochCap;
        for epoch in 1.. {
            if cfg.max_epochs > 0 && epoch > cfg.max_epochs {
                break;
            }
            for o in order.iter_mut() {
                o.shuffle(rng);
            }
            let mut loss_sum = 0f64;
            let mut batches = 0usize;
            for start_row in (0..train.len()).step_by(bs) {
                if spent(updates) {
                    break;
                }
                let rows = bs.min(train.len() - start_row);
                for (m, o) in order.iter().enumerate() {
                    for (r, &i) in o[start_row..start_row + rows].iter().enumerate() {
                        let xo = (m * rows + r) * k;
                        xb[xo..xo + k].copy_from_slice(&x[i * k..(i + 1) * k]);
                        let yo = (m * rows + r) * d;
                        yb[yo..yo + d].copy_from_slice(&y[i * d..(i + 1) * d]);
                    }
                }
                let loss =
                    self.train_step(&mut step, &xb[..e * rows * k], &yb[..e * rows * d], rows)?;
                loss_sum += loss;
                batches += 1;
                updates += 1;
            }
            train_nll = loss_sum / batches as f64 / e as f64;
            epochs = epoch;
            last = eval(&self.net)?;
            let mut lower = Vec::new();
            let mut progressed = false;
            for m in 0..e {
                if last[m] < best[m] {
                    best[m] = last[m];
                    best_epoch[m] = epoch;
                    lower.push(m);
                }
                let gain = if reference[m] > 0.0 {
                    (reference[m] - last[m]) / reference[m]
                } else {
                    0.0
                };
                if gain > cfg.improvement {
                    reference[m] = last[m];
                    progressed = true;
                }
            }
            if !lower.is_empty()
                && let Some(snap) = snapshot.as_mut()
            {
                self.update_snapshot(snap, &lower)?;
            }
            since = if progressed { 0 } else { since + 1 };
            progress(&EpochProgress {
                epoch,
                max_epochs: cfg.max_epochs,
                train_nll,
                holdout_mse: &last,
                epochs_without_gain: since,
                patience: cfg.patience,
                seconds: start.elapsed().as_secs_f64(),
            });
            if since >= cfg.patience {
                stopped_by = FitStop::EarlyStopping;
                break;
            }
            // The update budget is spent: the (possibly partial) epoch was measured above.
            if spent(updates) {
                stopped_by = FitStop::UpdateBudget;
                break;
            }
        }
        let kept = match snapshot {
            Some(snap) => {
                self.restore_snapshot(snap)?;
                // The restored weights are exactly those that scored `best`.
                best.clone()
            }
            None => {
                best_epoch = vec![epochs; e];
                last
            }
        };
        let mut ranked: Vec<usize> = (0..e).collect();
        ranked.sort_by(|&a, &b| kept[a].total_cmp(&kept[b]).then(a.cmp(&b)));
        ranked.truncate(cfg.elites);
        self.elites = ranked.clone();
        self.holdout_mse = kept.clone();
        self.calls += 1;
        self.refresh()?;
        let report = FitReport {
            epochs,
            updates,
            train_nll,
            holdout_mse: kept,
            initial_holdout_mse: initial,
            best_epoch,
            elites: ranked,
            train_rows: train.len(),
            holdout_rows: n_hold,
            seconds: start.elapsed().as_secs_f64(),
            stopped_by,
        };
        if let Some(key) = stopped_by.cap_key() {
            tracing::warn!(
                call = self.calls,
                epochs = report.epochs,
                updates = report.updates,
                "model fit ended by its cap {key} before early stopping (the ensemble may not have converged)"
            );
        }
        tracing::info!(
            call = self.calls,
            epochs = report.epochs,
            train_nll = report.train_nll,
            holdout_mse = ?report.holdout_mse,
            elites = ?report.elites,
            seconds = report.seconds,
            "model trained"
        );
        Ok(report)
    }

    /// One Adam step on a minibatch `[E, rows, in]` (standardised) / `[E, rows, D]`; returns the
    /// loss (NLL summed over members). `step` holds the fused step's buffers across calls.
    fn train_step(
        &mut self,
        step: &mut EnsembleFitStep,
        xb: &[f32],
        yb: &[f32],
        rows: usize,
    ) -> Result<f64> {
        let opt = self.opt.as_mut().expect("optimizer is created by fit");
        let v = step
            .train_step(&self.net, &self.bounds, opt, xb, yb, rows)
            .map_err(Error::Model)? as f64;
        if !v.is_finite() {
            return Err(Error::Input(format!(
                "model training diverged (loss {v}); check the data for non-finite or huge values, or lower model.lr"
            )));
        }
        Ok(v)
    }

    /// Every layer's weights and biases as flat vectors `[w0, b0, w1, b1, ...]`.
    fn weights_snapshot(&self) -> Result<Vec<Vec<f32>>> {
        let mut out = Vec::new();
        for (w, b) in self.net.weights().iter().zip(self.net.biases()) {
            for v in [w, b] {
                out.push(
                    v.as_detached_tensor()
                        .flatten_all()
                        .and_then(|t| t.to_vec1::<f32>())
                        .map_err(|e| Error::Model(e.into()))?,
                );
            }
        }
        Ok(out)
    }

    /// Copies the current weights of `members` into `snap`.
    fn update_snapshot(&self, snap: &mut [Vec<f32>], members: &[usize]) -> Result<()> {
        let now = self.weights_snapshot()?;
        let e = self.members();
        for (s, c) in snap.iter_mut().zip(&now) {
            let per = c.len() / e;
            for &m in members {
                s[m * per..(m + 1) * per].copy_from_slice(&c[m * per..(m + 1) * per]);
            }
        }
        Ok(())
    }

    fn restore_snapshot(&self, snap: Vec<Vec<f32>>) -> Result<()> {
        let vars = self
            .net
            .weights()
            .iter()
            .zip(self.net.biases())
            .flat_map(|(w, b)| [w, b]);
        for (v, s) in vars.zip(snap) {
            let t =
                Tensor::from_vec(s, v.dims(), &Device::Cpu).map_err(|e| Error::Model(e.into()))?;
            v.set(&t).map_err(|e| Error::Model(e.into()))?;
        }
        Ok(())
    }
}

/// Per-member MSE of the mean head against `y` on shared standardised rows `x` `[rows, in]`.
fn holdout_mse(
    net: &loop_nn::EnsembleMlp,
    x: &[f32],
    y: &[f32],
    rows: usize,
    d: usize,
    out: &mut [f32],
    ws: &mut InferenceWorkspace,
) -> Result<Vec<f64>> {
    net.infer(x, rows, true, out, ws).map_err(Error::Model)?;
    let e = net.members();
    let per = rows * 2 * d;
    Ok((0..e)
        .map(|m| {
            let mut s = 0f64;
            for (o, t) in out[m * per..(m + 1) * per]
                .chunks_exact(2 * d)
                .zip(y.chunks_exact(d))
            {
                for j in 0..d {
                    let diff = (o[j] - t[j]) as f64;
                    s += diff * diff;
                }
            }
            s / (rows * d) as f64
        })
        .collect())
}
