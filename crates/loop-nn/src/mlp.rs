//! A multi-layer perceptron with any widths.

use std::ops::Deref;

use crate::layers::{InferenceWorkspace, LayerStack, check_widths};
use crate::params::{uniform, var_from};
use crate::{Activation, Result};
use candle_core::Device;
use rand::Rng;

/// `widths[0] -> widths[1] -> ... -> widths[L]`, `hidden` after every layer but the last,
/// `output` after the last. Weights are stored `[in, out]` (`y = x W + b`), initialised like
/// PyTorch's `nn.Linear` (weights and biases `U(-1/sqrt(in), 1/sqrt(in))`).
#[derive(Clone, Debug)]
pub struct Mlp {
    layers: LayerStack,
}

/// The MLP is its layer stack (widths, activations, weights, forward passes, parameters).
impl Deref for Mlp {
    type Target = LayerStack;
    fn deref(&self) -> &LayerStack {
        &self.layers
    }
}

impl Mlp {
    pub fn new(
        widths: &[usize],
        hidden: Activation,
        output: Activation,
        device: &Device,
        rng: &mut impl Rng,
    ) -> Result<Self> {
        check_widths(widths)?;
        let mut w = Vec::new();
        let mut b = Vec::new();
        for pair in widths.windows(2) {
            let (k, m) = (pair[0], pair[1]);
            let bound = 1.0 / (k as f32).sqrt();
            w.push(var_from(uniform(rng, k * m, bound), &[k, m], device)?);
            b.push(var_from(uniform(rng, m, bound), &[m], device)?);
        }
        Ok(Self {
            layers: LayerStack::new(widths, hidden, output, w, b),
        })
    }

    /// Inference on plain slices (CPU only, no autograd, no allocation once `ws` has grown):
    /// `x` is `[rows, in]`, `out` is `[rows, out]`.
    pub fn infer(
        &self,
        x: &[f32],
        rows: usize,
        out: &mut [f32],
        ws: &mut InferenceWorkspace,
    ) -> Result<()> {
        self.layers.infer(1, true, x, rows, out, ws)
    }

    /// A deep copy (new variables with the same values).
    pub fn deep_clone(&self) -> Result<Self> {
        Ok(Self {
            layers: self.layers.deep_clone()?,
        })
    }
}
