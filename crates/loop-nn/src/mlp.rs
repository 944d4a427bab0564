//! A multi-layer perceptron with any widths.

use crate::ensemble::{InferenceWorkspace, infer_stack};
use crate::params::{Params, uniform, var_from};
use crate::{Activation, Result, ops};
use candle_core::{Device, Tensor, Var};
use rand::Rng;

/// `widths[0] -> widths[1] -> ... -> widths[L]`, `hidden` after every layer but the last,
/// `output` after the last. Weights are stored `[in, out]` (`y = x W + b`), initialised like
/// PyTorch's `nn.Linear` (weights and biases `U(-1/sqrt(in), 1/sqrt(in))`).
#[derive(Clone, Debug)]
pub struct Mlp {
    widths: Vec<usize>,
    hidden: Activation,
    output: Activation,
    w: Vec<Var>,
    b: Vec<Var>,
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
            widths: widths.to_vec(),
            hidden,
            output,
            w,
            b,
        })
    }

    pub fn widths(&self) -> &[usize] {
        &self.widths
    }
    pub fn in_dim(&self) -> usize {
        self.widths[0]
    }
    pub fn out_dim(&self) -> usize {
        *self.widths.last().expect("widths")
    }
    pub fn num_layers(&self) -> usize {
        self.w.len()
    }
    /// The activation after layer `i`.
    pub fn activation(&self, i: usize) -> Activation {
        if i + 1 == self.w.len() {
            self.output
        } else {
            self.hidden
        }
    }
    /// Layer weights `[in, out]`, first to last.
    pub fn weights(&self) -> &[Var] {
        &self.w
    }
    /// Layer biases `[out]`, first to last.
    pub fn biases(&self) -> &[Var] {
        &self.b
    }

    /// `[rows, in] -> [rows, out]`, tracked by autograd.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let mut h = x.clone();
        for i in 0..self.w.len() {
            h = ops::linear(
                &h,
                self.w[i].as_tensor(),
                self.b[i].as_tensor(),
                self.activation(i),
            )?;
        }
        Ok(h)
    }

    /// Like [`Mlp::forward`] with the parameters treated as constants: gradients still flow to
    /// `x` but not to the parameters (and nothing is computed for them).
    pub fn forward_detached(&self, x: &Tensor) -> Result<Tensor> {
        let mut h = x.clone();
        for i in 0..self.w.len() {
            h = ops::linear(
                &h,
                &self.w[i].as_detached_tensor(),
                &self.b[i].as_detached_tensor(),
                self.activation(i),
            )?;
        }
        Ok(h)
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
        let acts = (self.hidden, self.output);
        infer_stack(
            1,
            true,
            &self.widths,
            acts,
            &self.w,
            &self.b,
            x,
            rows,
            out,
            ws,
        )
    }

    /// Names `l{i}.weight` (`[in, out]`) and `l{i}.bias` (`[out]`).
    pub fn params(&self) -> Params {
        let mut p = Params::new();
        for i in 0..self.w.len() {
            p.push(format!("l{i}.weight"), self.w[i].clone());
            p.push(format!("l{i}.bias"), self.b[i].clone());
        }
        p
    }

    /// A deep copy (new variables with the same values).
    pub fn deep_clone(&self) -> Result<Self> {
        let copy =
            |v: &Var| -> Result<Var> { Ok(Var::from_tensor(&v.as_detached_tensor().copy()?)?) };
        Ok(Self {
            widths: self.widths.clone(),
            hidden: self.hidden,
            output: self.output,
            w: self.w.iter().map(copy).collect::<Result<_>>()?,
            b: self.b.iter().map(copy).collect::<Result<_>>()?,
        })
    }
}

pub(crate) fn check_widths(widths: &[usize]) -> Result<()> {
    if widths.len() < 2 || widths.contains(&0) {
        return Err(crate::Error::Config(format!(
            "an MLP needs at least an input and an output width, all non-zero; got {widths:?}"
        )));
    }
    Ok(())
}
