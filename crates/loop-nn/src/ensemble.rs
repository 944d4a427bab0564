//! An ensemble of MLPs evaluated together: weights `[E, in, out]`, one batched matmul per layer;
//! member `e` computes the rows of slice `e`.

use crate::kernels::{self, Dims};
use crate::mlp::check_widths;
use crate::ops::{self, with_slice};
use crate::params::{Params, trunc_normal, uniform, var_from};
use crate::{Activation, Error, Result};
use candle_core::{Device, Tensor, Var};
use rand::Rng;

/// `E` independent MLPs with the same widths. Weights `[E, in, out]`, biases `[E, 1, out]`,
/// initialised with a truncated normal of std `1 / (2 sqrt(in))` and zero biases.
#[derive(Clone, Debug)]
pub struct EnsembleMlp {
    members: usize,
    widths: Vec<usize>,
    hidden: Activation,
    output: Activation,
    w: Vec<Var>,
    b: Vec<Var>,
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
            widths: widths.to_vec(),
            hidden,
            output,
            w,
            b,
        })
    }

    pub fn members(&self) -> usize {
        self.members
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
    /// Layer weights `[E, in, out]`, first to last (e.g. for per-layer weight decay groups).
    pub fn weights(&self) -> &[Var] {
        &self.w
    }
    /// Layer biases `[E, 1, out]`, first to last.
    pub fn biases(&self) -> &[Var] {
        &self.b
    }

    /// `[E, rows, in]` (member `e` reads slice `e`) or `[rows, in]` (every member reads the same
    /// rows) `-> [E, rows, out]`, tracked by autograd.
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

    /// Like [`EnsembleMlp::forward`] with the parameters treated as constants.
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
        infer_stack(
            self.members,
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

    /// Names `l{i}.weight` (`[E, in, out]`) and `l{i}.bias` (`[E, 1, out]`).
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
            members: self.members,
            widths: self.widths.clone(),
            hidden: self.hidden,
            output: self.output,
            w: self.w.iter().map(copy).collect::<Result<_>>()?,
            b: self.b.iter().map(copy).collect::<Result<_>>()?,
        })
    }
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

    /// A workspace already large enough for `rows` rows of `net` (no growth later).
    pub fn for_ensemble(net: &EnsembleMlp, rows: usize) -> Self {
        let hidden = net.widths[1..net.widths.len() - 1]
            .iter()
            .copied()
            .max()
            .unwrap_or(0);
        let len = net.members * rows * hidden;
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
pub(crate) fn infer_stack(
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

/// Checks an ensemble input shape, for callers that build inputs themselves.
pub fn check_ensemble_input(net: &EnsembleMlp, x: &Tensor) -> Result<()> {
    match x.dims() {
        [_, k] | [_, _, k] if *k == net.in_dim() => Ok(()),
        s => Err(Error::Config(format!(
            "ensemble input {s:?}: expected [rows, {}] or [{}, rows, {}]",
            net.in_dim(),
            net.members,
            net.in_dim()
        ))),
    }
}
