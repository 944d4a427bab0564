//! The Gaussian actor of on-policy methods (PPO and its Lagrangian variant): an MLP gives the
//! mean, a learned state-independent log-std vector the spread. The action is not squashed; the
//! environment clips it to its bounds, and the log-density is that of the unclipped sample.

use crate::mlp::Mlp;
use crate::params::{Params, var_from};
use crate::{Activation, Error, Result};
use candle_core::{Device, Tensor, Var};
use rand::Rng;

/// ln(2π)/2, the per-dimension constant of the Gaussian log-density.
const HALF_LN_2PI: f64 = 0.918_938_533_204_672_7;

/// `obs -> hidden... -> A` (mean, identity output) and `log_std` `[A]`.
#[derive(Clone, Debug)]
pub struct DiagGaussian {
    net: Mlp,
    log_std: Var,
    act_dim: usize,
}

impl DiagGaussian {
    /// `init_log_std`: the starting log-std of every dimension (OmniSafe's PPO starts at 0).
    pub fn new(
        obs_dim: usize,
        hidden: &[usize],
        act_dim: usize,
        activation: Activation,
        init_log_std: f32,
        device: &Device,
        rng: &mut impl Rng,
    ) -> Result<Self> {
        if act_dim == 0 || !init_log_std.is_finite() {
            return Err(Error::Config(format!(
                "Gaussian actor: need at least one action dimension and a finite initial log-std, got {act_dim} and {init_log_std}"
            )));
        }
        let mut widths = vec![obs_dim];
        widths.extend_from_slice(hidden);
        widths.push(act_dim);
        let net = Mlp::new(&widths, activation, Activation::Identity, device, rng)?;
        let log_std = var_from(vec![init_log_std; act_dim], &[act_dim], device)?;
        Ok(Self {
            net,
            log_std,
            act_dim,
        })
    }

    pub fn net(&self) -> &Mlp {
        &self.net
    }
    pub fn log_std(&self) -> &Var {
        &self.log_std
    }
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }

    /// The mean `[n, A]`, tracked by autograd.
    pub fn mean(&self, obs: &Tensor) -> Result<Tensor> {
        self.net.forward(obs)
    }

    /// `log N(action; mean, exp(log_std)²)` summed over the action dimensions, `[n]`;
    /// differentiable in `mean` and in `log_std`.
    pub fn log_prob(&self, mean: &Tensor, action: &Tensor) -> Result<Tensor> {
        if mean.dims() != action.dims() || mean.dim(1)? != self.act_dim {
            return Err(Error::Config(format!(
                "log_prob: means {:?} and actions {:?} do not fit action dim {}",
                mean.dims(),
                action.dims(),
                self.act_dim
            )));
        }
        let ls = self.log_std.as_tensor();
        let z = (action - mean)?.broadcast_div(&ls.exp()?)?;
        let per_dim = (z.sqr()? * -0.5)?.broadcast_sub(ls)?;
        Ok((per_dim.sum(1)? - self.act_dim as f64 * HALF_LN_2PI)?)
    }

    /// The entropy of the policy (the same in every state), a scalar.
    pub fn entropy(&self) -> Result<Tensor> {
        Ok((self.log_std.as_tensor().sum_all()? + self.act_dim as f64 * (0.5 + HALF_LN_2PI))?)
    }

    /// KL(old ‖ new) per row `[n]` between the old policy (means `old_mean` `[n, A]`, log-std
    /// `old_log_std` `[A]`, constants) and this one with means `new_mean`.
    pub fn kl_from(
        &self,
        old_mean: &Tensor,
        old_log_std: &Tensor,
        new_mean: &Tensor,
    ) -> Result<Tensor> {
        let ls = self.log_std.as_tensor();
        let var_new = (ls * 2.0)?.exp()?;
        let var_old = (old_log_std * 2.0)?.exp()?;
        let sq = (old_mean - new_mean)?.sqr()?.broadcast_add(&var_old)?;
        let ratio = sq.broadcast_div(&(var_new * 2.0)?)?;
        let log_ratio = (ls - old_log_std)?;
        Ok(((ratio.broadcast_add(&log_ratio)? - 0.5)?).sum(1)?)
    }

    /// Names `net.l{i}.weight`, `net.l{i}.bias`, `log_std`.
    pub fn params(&self) -> Params {
        let mut p = self.net.params().prefixed("net");
        p.push("log_std", self.log_std.clone());
        p
    }
}
