//! Twin Q critics with polyak-averaged targets.

use crate::ensemble::EnsembleMlp;
use crate::params::Params;
use crate::{Activation, Result};
use candle_core::{Device, Tensor};
use rand::Rng;

/// Two Q networks `[obs, action] -> hidden... -> 1` (ReLU), evaluated together as a 2-member
/// ensemble on shared input rows (one batched matmul per layer), and their polyak targets.
#[derive(Clone, Debug)]
pub struct TwinQ {
    q: EnsembleMlp,
    target: EnsembleMlp,
}

impl TwinQ {
    /// `in_dim` is `obs_dim + act_dim`. Layers are initialised like PyTorch's `nn.Linear`.
    pub fn new(
        in_dim: usize,
        hidden: &[usize],
        device: &Device,
        rng: &mut impl Rng,
    ) -> Result<Self> {
        let mut widths = vec![in_dim];
        widths.extend_from_slice(hidden);
        widths.push(1);
        let q = EnsembleMlp::new_torch_init(
            2,
            &widths,
            Activation::Relu,
            Activation::Identity,
            device,
            rng,
        )?;
        let target = q.deep_clone()?;
        Ok(Self { q, target })
    }

    pub fn q_net(&self) -> &EnsembleMlp {
        &self.q
    }
    pub fn target_net(&self) -> &EnsembleMlp {
        &self.target
    }

    /// `[n, in] -> [2, n]`, tracked.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        Ok(self.q.forward(x)?.squeeze(2)?)
    }

    /// `[n, in] -> [2, n]` with the critic parameters as constants (gradients reach `x` only,
    /// e.g. for the actor loss).
    pub fn forward_detached(&self, x: &Tensor) -> Result<Tensor> {
        Ok(self.q.forward_detached(x)?.squeeze(2)?)
    }

    /// `min(Q1, Q2)` `[n]` with constant parameters.
    pub fn min_detached(&self, x: &Tensor) -> Result<Tensor> {
        Ok(self.forward_detached(x)?.min(0)?)
    }

    /// Target values `[2, n]`, no gradients at all.
    pub fn target(&self, x: &Tensor) -> Result<Tensor> {
        Ok(self.target.forward_detached(&x.detach())?.squeeze(2)?)
    }

    /// `min(Q1', Q2')` `[n]` of the targets, no gradients.
    pub fn min_target(&self, x: &Tensor) -> Result<Tensor> {
        Ok(self.target(x)?.min(0)?)
    }

    /// `target <- (1 - tau) target + tau q`.
    pub fn update_target(&self, tau: f64) -> Result<()> {
        self.target.params().polyak_from(&self.q.params(), tau)
    }

    /// The trainable parameters (the online critics).
    pub fn trainable(&self) -> Params {
        self.q.params()
    }

    /// Names `q.l{i}.weight|bias` and `target.l{i}.weight|bias` (weights `[2, in, out]`).
    pub fn params(&self) -> Params {
        let mut p = self.q.params().prefixed("q");
        p.extend_prefixed("target", &self.target.params());
        p
    }
}
