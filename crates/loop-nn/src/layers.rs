//! A stack of dense layers with activations: what an [`crate::Mlp`] and an
//! [`crate::EnsembleMlp`] (weights with a leading member axis) both are, with their shared
//! forward passes, parameter names and slice inference.

use crate::kernels::{self, Dims};
use crate::ops::{self, with_slice};
use crate::params::Params;
use crate::{Activation, Error, Result};
use candle_core::{Tensor, Var};

/// `widths[0] -> widths[1] -> ... -> widths[L]`, `hidden` after every layer but the last,
/// `output` after the last; weights `[in, out]` or `[E, in, out]`, biases `[out]` or `[E, 1, out]`.
#[derive(Clone, Debug)]
pub struct LayerStack {
    widths: Vec<usize>,
    hidden: Activation,
    output: Activation,
    w: Vec<Var>,
    b: Vec<Var>,
}

impl LayerStack {
    pub(crate) fn new(
        widths: &[usize],
        hidden: Activation,
        output: Activation,
        w: Vec<Var>,
        b: Vec<Var>,
    ) -> Self {
        Self {
            widths: widths.to_vec(),
            hidden,
            output,
            w,
            b,
        }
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
    /// Layer weights, first to last (e.g. for per-layer weight decay groups).
    pub fn weights(&self) -> &[Var] {
        &self.w
    }
    /// Layer biases, first to last.
    pub fn biases(&self) -> &[Var] {
        &self.b
    }

    /// The layers applied to `x`, tracked by autograd.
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

    /// Like [`LayerStack::forward`] with the parameters treated as constants: gradients still
    /// flow to `x` but not to the parameters (and nothing is computed for them).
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

    /// Names `l{i}.weight` and `l{i}.bias`.
    pub fn params(&self) -> Params {
        let mut p = Params::new();
        for i in 0..self.w.len() {
            p.push(format!("l{i}.weight"), self.w[i].clone());
            p.push(format!("l{i}.bias"), self.b[i].clone());
        }
        p
    }

    /// A deep copy (new variables with the same values).
    pub(crate) fn deep_clone(&self) -> Result<Self> {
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

    /// Slice inference of `e` stacks (`e = 1`: weights without a member axis).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn infer(
        &self,
        e: usize,
        shared: bool,
        x: &[f32],
        rows: usize,
        out: &mut [f32],
        ws: &mut InferenceWorkspace,
    ) -> Result<()> {
        infer_stack(
            e,
            shared,
            &self.widths,
            (self.hidden, self.output),
            &self.w,
            &self.b,
            x,
            rows,
            out,
            ws,
        )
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

/// Two ping-pong buffers for slice inference; they grow on first use and are then reused.
#[derive(Default, Debug)]
pub struct InferenceWorkspace {
    a: Vec<f32>,
    b: Vec<f32>,
}

impl InferenceWorkspace {
    pub fn new() -> Self {
        Self::default()
    }

    /// Both buffers already `len` floats long.
    pub(crate) fn with_len(len: usize) -> Self {
        Self {
            a: vec![0.0; len],
            b: vec![0.0; len],
        }
    }

    /// Capacity in floats of each buffer.
    pub fn capacity(&self) -> usize {
        self.a.len().min(self.b.len())
    }
}

#[allow(clippy::too_many_arguments)]
fn infer_stack(
    e: usize,
    shared: bool,
    widths: &[usize],
    (hidden, output): (Activation, Activation),
    w: &[Var],
    b: &[Var],
    x: &[f32],
    rows: usize,
    out: &mut [f32],
    ws: &mut InferenceWorkspace,
) -> Result<()> {
    let in_len = if shared {
        rows * widths[0]
    } else {
        e * rows * widths[0]
    };
    let out_len = e * rows * widths[widths.len() - 1];
    if x.len() != in_len {
        return Err(Error::Config(format!(
            "infer: input has {} floats, expected {in_len} ({}{rows} rows x {} features)",
            x.len(),
            if shared {
                String::new()
            } else {
                format!("{e} members x ")
            },
            widths[0]
        )));
    }
    if out.len() != out_len {
        return Err(Error::Config(format!(
            "infer: output has {} floats, expected {out_len}",
            out.len()
        )));
    }
    if !w[0].device().is_cpu() {
        return Err(Error::Config(
            "infer runs on CPU tensors only; use forward".into(),
        ));
    }
    let hidden_max = widths[1..widths.len() - 1]
        .iter()
        .copied()
        .max()
        .unwrap_or(0);
    let need = e * rows * hidden_max;
    if ws.a.len() < need {
        ws.a.resize(need, 0.0);
    }
    if ws.b.len() < need {
        ws.b.resize(need, 0.0);
    }
    let layers = w.len();
    let InferenceWorkspace { a, b: bb } = ws;
    let (mut src, mut dst): (&mut Vec<f32>, &mut Vec<f32>) = (a, bb);
    for i in 0..layers {
        let d = Dims {
            e,
            n: rows,
            k: widths[i],
            m: widths[i + 1],
            shared: shared && i == 0,
        };
        let act = if i + 1 == layers { output } else { hidden };
        with_slice(&w[i], "weight", |ws_| {
            with_slice(&b[i], "bias", |bs| {
                let input: &[f32] = if i == 0 { x } else { &src[..d.x_len()] };
                if i + 1 == layers {
                    kernels::linear_fwd(d, act, input, ws_, bs, out, None);
                } else {
                    kernels::linear_fwd(d, act, input, ws_, bs, &mut dst[..d.y_len()], None);
                }
            })
        })??;
        std::mem::swap(&mut src, &mut dst);
    }
    Ok(())
}
