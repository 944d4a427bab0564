//! The ensemble's log-variance bounds (double-softplus rule) and Gaussian NLL.

use crate::params::{Params, var_from};
use crate::{Error, Result};
use candle_core::{D, Device, Tensor, Var};

/// Soft bounds on a predicted log-variance:
/// `lv = max - softplus(max - raw)`, then `lv = min + softplus(lv - min)`.
/// The bounds are one `[2, dim]` variable (row 0 the minimum, row 1 the maximum), fixed
/// (default `(-10, 0.5)`) or learnable.
#[derive(Clone, Debug)]
pub struct LogVarBounds {
    bounds: Var,
    dim: usize,
    learnable: bool,
}

/// The penalty weight on learnable bounds: `+ c * (sum(max) - sum(min))`.
pub const BOUNDS_PENALTY: f64 = 0.01;

impl LogVarBounds {
    pub fn new(dim: usize, min: f32, max: f32, learnable: bool, device: &Device) -> Result<Self> {
        if min >= max || dim == 0 {
            return Err(Error::Config(format!(
                "log-variance bounds need min < max and dim > 0, got ({min}, {max}), dim {dim}"
            )));
        }
        let mut v = vec![min; dim];
        v.extend(std::iter::repeat_n(max, dim));
        Ok(Self {
            bounds: var_from(v, &[2, dim], device)?,
            dim,
            learnable,
        })
    }

    /// Fixed bounds `(-10, 0.5)`.
    pub fn fixed_default(dim: usize, device: &Device) -> Result<Self> {
        Self::new(dim, -10.0, 0.5, false, device)
    }

    pub fn learnable(&self) -> bool {
        self.learnable
    }
    pub fn dim(&self) -> usize {
        self.dim
    }
    /// The `[2, dim]` variable (row 0 minimum, row 1 maximum).
    pub fn var(&self) -> &Var {
        &self.bounds
    }

    /// The bounds as a tensor: tracked when learnable, a constant otherwise.
    pub fn tensor(&self) -> Tensor {
        if self.learnable {
            self.bounds.as_tensor().clone()
        } else {
            self.bounds.as_detached_tensor()
        }
    }

    /// Bounded log-variance from raw outputs `[..., dim]` (generic candle ops).
    pub fn apply(&self, raw: &Tensor) -> Result<Tensor> {
        let t = self.tensor();
        let (min, max) = (t.get(0)?, t.get(1)?);
        let lv = max.broadcast_sub(&softplus(&max.broadcast_sub(raw)?)?)?;
        Ok(min.broadcast_add(&softplus(&lv.broadcast_sub(&min)?)?)?)
    }

    /// In place on plain slices `[rows, dim]` (for inference; no allocation), with the
    /// vectorised rule of [`crate::kernels::bound_logvar`] (the fused NLL's arithmetic).
    pub fn apply_slice(&self, raw: &mut [f32]) -> Result<()> {
        let d = self.dim;
        if !raw.len().is_multiple_of(d) {
            return Err(Error::Config(format!(
                "apply_slice: {} floats is not a whole number of rows of {d}",
                raw.len()
            )));
        }
        crate::ops::with_slice(self.bounds.as_tensor(), "log-variance bounds", |b| {
            let (mn, mx) = b.split_at(d);
            crate::kernels::bound_logvar(raw, mn, mx);
        })?;
        Ok(())
    }

    /// In place on raw ensemble outputs `[rows, 2 * dim]` (mean, then raw log-variance, as
    /// [`crate::EnsembleMlp::infer`] writes them): bounds the log-variance half of every row and
    /// leaves the means alone, as the planner's model step does
    /// ([`crate::kernels::bound_logvar_rows`]). No allocation.
    pub fn apply_to_outputs(&self, out: &mut [f32]) -> Result<()> {
        let d = self.dim;
        if !out.len().is_multiple_of(2 * d) {
            return Err(Error::Config(format!(
                "apply_to_outputs: {} floats is not a whole number of rows of 2 x {d}",
                out.len()
            )));
        }
        crate::ops::with_slice(self.bounds.as_tensor(), "log-variance bounds", |b| {
            let (mn, mx) = b.split_at(d);
            crate::kernels::bound_logvar_rows(out, mn, mx);
        })?;
        Ok(())
    }

    /// `BOUNDS_PENALTY * (sum(max) - sum(min))` when learnable, else `None`.
    pub fn penalty(&self) -> Result<Option<Tensor>> {
        if !self.learnable {
            return Ok(None);
        }
        let t = self.bounds.as_tensor();
        let p = (t.get(1)?.sum_all()? - t.get(0)?.sum_all()?)?;
        Ok(Some((p * BOUNDS_PENALTY)?))
    }

    /// `logvar_bounds` (saved whether learnable or not).
    pub fn params(&self) -> Params {
        let mut p = Params::new();
        p.push("logvar_bounds", self.bounds.clone());
        p
    }

    /// The learnable variables (empty when fixed), for an optimiser group.
    pub fn trainable(&self) -> Vec<Var> {
        if self.learnable {
            vec![self.bounds.clone()]
        } else {
            Vec::new()
        }
    }
}

/// `log(1 + exp(x))`, stable for large |x|.
pub fn softplus(x: &Tensor) -> Result<Tensor> {
    let tail = (x.abs()?.neg()?.exp()? + 1.0)?.log()?;
    Ok((x.relu()? + tail)?)
}

/// Gaussian NLL of an ensemble's outputs `[E, n, 2D]` (mean, raw log-variance) against targets
/// `[E, n, D]` (or `[n, D]` shared): for each member the mean over rows and dims of
/// `(mean - y)^2 exp(-lv) + lv`, summed over members, plus the bounds penalty when learnable.
/// (Constants and the factor 1/2 of the textbook NLL are dropped, as in the reference code.)
pub fn gaussian_nll(out: &Tensor, target: &Tensor, bounds: &LogVarBounds) -> Result<Tensor> {
    let (e, n, two_d) = out.dims3()?;
    let d = bounds.dim();
    if two_d != 2 * d {
        return Err(Error::Config(format!(
            "gaussian_nll: outputs have {two_d} features, expected 2 x {d} (mean, log-variance)"
        )));
    }
    let target = match target.dims() {
        [tn, td] if *tn == n && *td == d => target.unsqueeze(0)?.broadcast_as((e, n, d))?,
        [te, tn, td] if *te == e && *tn == n && *td == d => target.clone(),
        s => {
            return Err(Error::Config(format!(
                "gaussian_nll: targets {s:?} do not fit outputs {:?}",
                out.dims()
            )));
        }
    };
    if crate::use_fused(out) {
        let loss = crate::ops::fused_gaussian_nll(out, &target, &bounds.tensor(), n * d)?;
        return Ok(match bounds.penalty()? {
            Some(p) => (loss + p)?,
            None => loss,
        });
    }
    let mean = out.narrow(D::Minus1, 0, d)?;
    let lv = bounds.apply(&out.narrow(D::Minus1, d, d)?)?;
    let diff = (mean - target)?;
    let per = ((diff.sqr()? * lv.neg()?.exp()?)? + &lv)?;
    let loss = (per.sum_all()? / (n * d) as f64)?;
    Ok(match bounds.penalty()? {
        Some(p) => (loss + p)?,
        None => loss,
    })
}
