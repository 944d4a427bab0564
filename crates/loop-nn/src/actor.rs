//! The tanh-squashed Gaussian actor head.

use crate::mlp::Mlp;
use crate::params::Params;
use crate::{Activation, Error, Result, ops, use_fused};
use candle_core::{D, Device, Tensor};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

/// Log-std clamp of the actor head.
pub const LOG_STD_MIN: f32 = -20.0;
pub const LOG_STD_MAX: f32 = 2.0;

/// An MLP `obs -> hidden... -> 2A` (ReLU) giving the mean and log-std of a Gaussian over the
/// pre-squash action `u`; the action is `tanh(u)` scaled affinely to `[low, high]`.
#[derive(Clone, Debug)]
pub struct TanhGaussian {
    net: Mlp,
    act_dim: usize,
    scale: Tensor,
    offset: Tensor,
}

/// A reparameterised sample.
#[derive(Clone, Debug)]
pub struct PolicySample {
    /// `[n, A]`, in the action bounds.
    pub action: Tensor,
    /// `[n, A]`, `tanh(u)` in (-1, 1).
    pub unit_action: Tensor,
    /// `[n]`: log-density of the squashed unit action, `log N(u) - sum log(1 - tanh(u)^2)`, the
    /// Jacobian term computed exactly as `2 (log 2 - u - softplus(-2u))`. The constant
    /// `sum log(scale)` of the affine map to the bounds is not included.
    pub log_prob: Tensor,
}

impl TanhGaussian {
    pub fn new(
        obs_dim: usize,
        hidden: &[usize],
        low: &[f32],
        high: &[f32],
        device: &Device,
        rng: &mut impl Rng,
    ) -> Result<Self> {
        let act_dim = low.len();
        if act_dim == 0 || high.len() != act_dim {
            return Err(Error::Config(format!(
                "action bounds: low has {} entries, high {}",
                low.len(),
                high.len()
            )));
        }
        if let Some(j) = (0..act_dim).find(|&j| {
            low[j].partial_cmp(&high[j]) != Some(std::cmp::Ordering::Less)
                || !low[j].is_finite()
                || !high[j].is_finite()
        }) {
            return Err(Error::Config(format!(
                "action bound {j}: need finite low < high, got [{}, {}]",
                low[j], high[j]
            )));
        }
        let mut widths = vec![obs_dim];
        widths.extend_from_slice(hidden);
        widths.push(2 * act_dim);
        let net = Mlp::new(&widths, Activation::Relu, Activation::Identity, device, rng)?;
        let scale: Vec<f32> = (0..act_dim).map(|j| 0.5 * (high[j] - low[j])).collect();
        let offset: Vec<f32> = (0..act_dim).map(|j| 0.5 * (high[j] + low[j])).collect();
        Ok(Self {
            net,
            act_dim,
            scale: Tensor::from_vec(scale, act_dim, device)?,
            offset: Tensor::from_vec(offset, act_dim, device)?,
        })
    }

    pub fn net(&self) -> &Mlp {
        &self.net
    }
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }
    pub fn obs_dim(&self) -> usize {
        self.net.in_dim()
    }

    /// Mean `[n, A]` and clamped log-std `[n, A]`.
    pub fn mean_log_std(&self, obs: &Tensor) -> Result<(Tensor, Tensor)> {
        let out = self.net.forward(obs)?;
        let mean = out.narrow(D::Minus1, 0, self.act_dim)?;
        let ls = out
            .narrow(D::Minus1, self.act_dim, self.act_dim)?
            .clamp(LOG_STD_MIN, LOG_STD_MAX)?;
        Ok((mean, ls))
    }

    /// Reparameterised sample with standard-normal noise `eps` `[n, A]` given by the caller.
    pub fn sample(&self, obs: &Tensor, eps: &Tensor) -> Result<PolicySample> {
        let out = self.net.forward(obs)?;
        self.head(&out, eps)
    }

    /// Like [`TanhGaussian::sample`] with the network's parameters treated as constants.
    pub fn sample_detached(&self, obs: &Tensor, eps: &Tensor) -> Result<PolicySample> {
        let out = self.net.forward_detached(obs)?;
        self.head(&out, eps)
    }

    /// Draws the noise from `rng`, then [`TanhGaussian::sample`].
    pub fn sample_rng(&self, obs: &Tensor, rng: &mut impl Rng) -> Result<PolicySample> {
        let eps = self.noise(obs.dim(0)?, obs.device(), rng)?;
        self.sample(obs, &eps)
    }

    /// Standard-normal noise `[n, A]` from `rng`.
    pub fn noise(&self, n: usize, device: &Device, rng: &mut impl Rng) -> Result<Tensor> {
        let v: Vec<f32> = (0..n * self.act_dim)
            .map(|_| StandardNormal.sample(rng))
            .collect();
        Ok(Tensor::from_vec(v, (n, self.act_dim), device)?)
    }

    /// The head on raw network outputs `[n, 2A]`.
    pub fn head(&self, out: &Tensor, eps: &Tensor) -> Result<PolicySample> {
        let a = self.act_dim;
        let (n, ea) = eps.dims2()?;
        if ea != a || out.dims() != [n, 2 * a] {
            return Err(Error::Config(format!(
                "actor head: outputs {:?} and noise {:?} do not fit action dim {a}",
                out.dims(),
                eps.dims()
            )));
        }
        let (unit, log_prob) = if use_fused(out) {
            let r = ops::fused_tanh_gauss(out, eps, LOG_STD_MIN, LOG_STD_MAX)?;
            (r.narrow(1, 0, a)?, r.narrow(1, a, 1)?.squeeze(1)?)
        } else {
            let mean = out.narrow(1, 0, a)?;
            let ls = out.narrow(1, a, a)?.clamp(LOG_STD_MIN, LOG_STD_MAX)?;
            let u = (&mean + (ls.exp()? * eps)?)?;
            let unit = u.tanh()?;
            let gauss = ((eps.sqr()? * -0.5)? - &ls)?;
            let gauss = (gauss.sum(1)? - (a as f64 * 0.5 * (2.0 * std::f64::consts::PI).ln()))?;
            let sp = crate::loss::softplus(&(&u * -2.0)?)?;
            let corr = (((u.neg()? - sp)? + std::f64::consts::LN_2)? * 2.0)?;
            (unit, (gauss - corr.sum(1)?)?)
        };
        let action = unit
            .broadcast_mul(&self.scale)?
            .broadcast_add(&self.offset)?;
        Ok(PolicySample {
            action,
            unit_action: unit,
            log_prob,
        })
    }

    /// Log-density `[n]` of given actions `[n, A]` (in the bounds) under the policy at `obs`, in
    /// the same convention as [`PolicySample::log_prob`] (density of the unit action, without the
    /// constant `sum log(scale)`). Actions on the bounds are pulled `1e-6` inside, where `atanh`
    /// is finite. Differentiable in the network's parameters: behaviour cloning and advantage-
    /// weighted regression (CRR) maximise it.
    pub fn log_prob_of(&self, obs: &Tensor, action: &Tensor) -> Result<Tensor> {
        let a = self.act_dim;
        let (n, ea) = action.dims2()?;
        if ea != a || obs.dim(0)? != n {
            return Err(Error::Config(format!(
                "log_prob_of: observations {:?} and actions {:?} do not fit action dim {a}",
                obs.dims(),
                action.dims()
            )));
        }
        let limit = 1.0 - 1e-6;
        let unit = action
            .broadcast_sub(&self.offset)?
            .broadcast_div(&self.scale)?
            .clamp(-limit, limit)?
            .detach();
        // atanh(x) = 0.5 ln((1 + x) / (1 - x))
        let u = ((((&unit + 1.0)? / ((&unit * -1.0)? + 1.0)?)?.log()?) * 0.5)?;
        let (mean, ls) = self.mean_log_std(obs)?;
        let z = ((&u - &mean)? / ls.exp()?)?;
        let gauss = ((z.sqr()? * -0.5)? - &ls)?;
        let gauss = (gauss.sum(1)? - (a as f64 * 0.5 * (2.0 * std::f64::consts::PI).ln()))?;
        let sp = crate::loss::softplus(&(&u * -2.0)?)?;
        let corr = (((u.neg()? - sp)? + std::f64::consts::LN_2)? * 2.0)?;
        Ok((gauss - corr.sum(1)?)?)
    }

    /// The deterministic action `tanh(mean)`, scaled to the bounds.
    pub fn deterministic(&self, obs: &Tensor) -> Result<Tensor> {
        let out = self.net.forward_detached(&obs.detach())?;
        let mean = out.narrow(1, 0, self.act_dim)?;
        Ok(mean
            .tanh()?
            .broadcast_mul(&self.scale)?
            .broadcast_add(&self.offset)?)
    }

    /// Names `net.l{i}.weight`, `net.l{i}.bias`.
    pub fn params(&self) -> Params {
        self.net.params().prefixed("net")
    }
}
