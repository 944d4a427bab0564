//! An ensemble of MLPs evaluated together: weights `[E, in, out]`, one batched matmul per layer;
//! member `e` computes the rows of slice `e`.

use std::ops::Deref;

use crate::layers::{InferenceWorkspace, LayerStack, check_widths};
use crate::params::{trunc_normal, uniform, var_from};
use crate::{Activation, Error, Result};
use candle_core::{Device, Tensor};
use rand::Rng;

/// `E` independent MLPs with the same widths. Weights `[E, in, out]`, biases `[E, 1, out]`,
/// initialised with a truncated normal of std `1 / (2 sqrt(in))` and zero biases.
#[derive(Clone, Debug)]
pub struct EnsembleMlp {
    members: usize,
    layers: LayerStack,
}

/// The ensemble is its layer stack (widths, activations, weights, forward passes, parameters)
/// with a member axis.
impl Deref for EnsembleMlp {
    type Target = LayerStack;
    fn deref(&self) -> &LayerStack {
        &self.layers
    }
}

impl EnsembleMlp {
    /// Truncated-normal weights (std `1 / (2 sqrt(in))`), zero biases.
    pub fn new(
        members: usize,
        widths: &[usize],
        hidden: Activation,
        output: Activation,
        device: &Device,
        rng: &mut impl Rng,
    ) -> Result<Self> {
        Self::build(members, widths, hidden, output, device, rng, false)
    }

    /// Each member initialised like PyTorch's `nn.Linear` (`U(-1/sqrt(in), 1/sqrt(in))`).
    pub fn new_torch_init(
        members: usize,
        widths: &[usize],
        hidden: Activation,
        output: Activation,
        device: &Device,
        rng: &mut impl Rng,
    ) -> Result<Self> {
        Self::build(members, widths, hidden, output, device, rng, true)
    }

    fn build(
        members: usize,
        widths: &[usize],
        hidden: Activation,
        output: Activation,
        device: &Device,
        rng: &mut impl Rng,
        torch_init: bool,
    ) -> Result<Self> {
        check_widths(widths)?;
        if members == 0 {
            return Err(Error::Config(
                "an ensemble needs at least one member".into(),
            ));
        }
        let mut w = Vec::new();
        let mut b = Vec::new();
        for pair in widths.windows(2) {
            let (k, m) = (pair[0], pair[1]);
            let (wv, bv) = if torch_init {
                let bound = 1.0 / (k as f32).sqrt();
                (
                    uniform(rng, members * k * m, bound),
                    uniform(rng, members * m, bound),
                )
            } else {
                let std = 1.0 / (2.0 * (k as f32).sqrt());
                (
                    trunc_normal(rng, members * k * m, std),
                    vec![0.0; members * m],
                )
            };
            w.push(var_from(wv, &[members, k, m], device)?);
            b.push(var_from(bv, &[members, 1, m], device)?);
        }
        Ok(Self {
            members,
            layers: LayerStack::new(widths, hidden, output, w, b),
        })
    }

    pub fn members(&self) -> usize {
        self.members
    }
    /// Inference on plain slices for the planner: CPU only, no autograd, and no allocation once
    /// `ws` has grown to the largest batch. `x` is `[E, rows, in]`, or `[rows, in]` when
    /// `shared`; `out` is `[E, rows, out]`.
    pub fn infer(
        &self,
        x: &[f32],
        rows: usize,
        shared: bool,
        out: &mut [f32],
        ws: &mut InferenceWorkspace,
    ) -> Result<()> {
        self.layers.infer(self.members, shared, x, rows, out, ws)
    }

    /// A deep copy (new variables with the same values).
    pub fn deep_clone(&self) -> Result<Self> {
        Ok(Self {
            members: self.members,
            layers: self.layers.deep_clone()?,
        })
    }
}

impl InferenceWorkspace {
    /// A workspace already large enough for `rows` rows of `net` (no growth later).
    pub fn for_ensemble(net: &EnsembleMlp, rows: usize) -> Self {
        let hidden = net.widths()[1..net.widths().len() - 1]
            .iter()
            .copied()
            .max()
            .unwrap_or(0);
        Self::with_len(net.members * rows * hidden)
    }
}

/// Checks an ensemble input shape, for callers that build inputs themselves.
pub fn check_ensemble_input(net: &EnsembleMlp, x: &Tensor) -> Result<()> {
    match x.dims() {
        [_, k] | [_, _, k] if *k == net.in_dim() => Ok(()),
        s => Err(Error::Config(format!(
            "ensemble input {s:?}: expected [rows, {}] or [{}, rows, {}]",
            net.in_dim(),
            net.members(),
            net.in_dim()
        ))),
    }
}
