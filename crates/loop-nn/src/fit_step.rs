//! One training step of a Gaussian ensemble (forward, NLL, backward, Adam) on flat buffers,
//! without autograd: the dynamics model's fit runs this step tens of thousands of times, and
//! candle's autograd allocates every activation and gradient and adds each gradient to a zero
//! tensor. [`EnsembleFitStep::step`] calls the same kernels in the same order as the library
//! path ([`EnsembleFitStep::step_reference`]: `forward`, [`gaussian_nll`], `backward`,
//! [`Adam::step`]), so the two give identical bits; the tests check it.

use crate::kernels::{self, Dims};
use crate::loss::gaussian_nll;
use crate::ops::with_slice;
use crate::{Activation, Adam, EnsembleMlp, Error, LogVarBounds, Result, Tensor, use_fused};
use candle_core::Var;

/// Which implementation [`EnsembleFitStep::train_step`] runs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum FitPath {
    /// The fused step where it is available (CPU f32), the reference elsewhere.
    #[default]
    Fused,
    /// Always the library path (candle autograd), e.g. as a benchmark's baseline.
    Reference,
}

/// The buffers of [`EnsembleFitStep::step`]; they grow to the largest minibatch and are then
/// reused (no allocation per step).
#[derive(Debug, Default)]
pub struct EnsembleFitStep {
    path: FitPath,
    /// Output of every layer `[E, rows, width]`.
    acts: Vec<Vec<f32>>,
    /// Pre-activation of every SiLU layer (empty for the others).
    pre: Vec<Vec<f32>>,
    /// Gradient of the current layer's output, and of its input (ping-pong).
    grad_out: Vec<f32>,
    grad_in: Vec<f32>,
    /// `dL/dz` scratch of the layer being differentiated.
    dz: Vec<f32>,
    /// Per-layer weight and bias gradients.
    dw: Vec<Vec<f32>>,
    db: Vec<Vec<f32>>,
    /// Gradient of the `[2, D]` log-variance bounds (when learnable).
    dbounds: Vec<f32>,
}

impl EnsembleFitStep {
    pub fn new() -> Self {
        Self::default()
    }

    /// A step that runs `path`.
    pub fn with_path(path: FitPath) -> Self {
        Self {
            path,
            ..Self::default()
        }
    }

    /// Whether [`EnsembleFitStep::step`] serves this network (CPU f32 weights, fused kernels not
    /// turned off); [`EnsembleFitStep::train_step`] falls back to the reference otherwise.
    pub fn available(net: &EnsembleMlp) -> bool {
        net.weights()
            .iter()
            .chain(net.biases())
            .all(|v| use_fused(v.as_tensor()))
    }

    /// One Adam step on the Gaussian NLL of `net`'s outputs for `x` `[E, rows, in]` against `y`
    /// `[E, rows, D]` (member `e` reads slice `e`), with [`gaussian_nll`]'s loss and `opt` over
    /// the network's (and the learnable bounds') variables. Returns the loss before the step.
    /// The fused path where [`EnsembleFitStep::available`] (unless made with
    /// [`FitPath::Reference`]), the reference elsewhere.
    pub fn train_step(
        &mut self,
        net: &EnsembleMlp,
        bounds: &LogVarBounds,
        opt: &mut Adam,
        x: &[f32],
        y: &[f32],
        rows: usize,
    ) -> Result<f32> {
        if self.path == FitPath::Fused && Self::available(net) {
            self.step(net, bounds, opt, x, y, rows)
        } else {
            Self::step_reference(net, bounds, opt, x, y, rows)
        }
    }

    /// The library path: candle tensors and autograd (any device).
    pub fn step_reference(
        net: &EnsembleMlp,
        bounds: &LogVarBounds,
        opt: &mut Adam,
        x: &[f32],
        y: &[f32],
        rows: usize,
    ) -> Result<f32> {
        let (e, k, d) = check(net, bounds, x, y, rows)?;
        let device = net.weights()[0].device().clone();
        let x = Tensor::from_slice(x, (e, rows, k), &device)?;
        let y = Tensor::from_slice(y, (e, rows, d), &device)?;
        let out = net.forward(&x)?;
        let loss = gaussian_nll(&out, &y, bounds)?;
        let value = loss.to_dtype(candle_core::DType::F32)?.to_scalar::<f32>()?;
        opt.backward_step(&loss)?;
        Ok(value)
    }

    /// The fused path: kernels on flat buffers, CPU f32 only.
    pub fn step(
        &mut self,
        net: &EnsembleMlp,
        bounds: &LogVarBounds,
        opt: &mut Adam,
        x: &[f32],
        y: &[f32],
        rows: usize,
    ) -> Result<f32> {
        let (e, _, d) = check(net, bounds, x, y, rows)?;
        if !Self::available(net) || !use_fused(bounds.var().as_tensor()) {
            return Err(Error::Config(
                "the fused ensemble step needs CPU f32 tensors (use train_step)".into(),
            ));
        }
        let widths = net.widths();
        let layers = net.num_layers();
        self.grow(e, rows, widths, net);

        // Forward, keeping every layer's output (and SiLU's pre-activation) for the backward.
        for i in 0..layers {
            let dims = Dims {
                e,
                n: rows,
                k: widths[i],
                m: widths[i + 1],
                shared: false,
            };
            let act = net.activation(i);
            let (before, rest) = self.acts.split_at_mut(i);
            let input: &[f32] = if i == 0 {
                x
            } else {
                &before[i - 1][..dims.x_len()]
            };
            let output = &mut rest[0][..dims.y_len()];
            let pre = (act == Activation::Silu).then(|| &mut self.pre[i][..dims.y_len()]);
            with_slice(net.weights()[i].as_tensor(), "weight", |w| {
                with_slice(net.biases()[i].as_tensor(), "bias", |b| {
                    kernels::linear_fwd(dims, act, input, w, b, output, pre)
                })
            })??;
        }

        // Loss and its gradient: as `gaussian_nll` (the fused op, then the bounds penalty).
        let out = &self.acts[layers - 1][..e * rows * 2 * d];
        let scale = 1.0 / (rows * d) as f32;
        let grad_out = &mut self.grad_out[..out.len()];
        let (dlo, dhi) = self.dbounds.split_at_mut(d);
        let sum = with_slice(bounds.var().as_tensor(), "log-variance bounds", |b| {
            let (lo, hi) = b.split_at(d);
            let sum = kernels::nll_fwd(d, out, y, lo, hi);
            // The backward of a scalar loss starts from a gradient of 1 (so: `scale`).
            kernels::nll_bwd(d, out, y, lo, hi, scale, grad_out, dlo, dhi);
            sum
        })?;
        let mut value = (sum * scale as f64) as f32;
        if let Some(p) = bounds.penalty()? {
            value += p.to_scalar::<f32>()?;
            // d/dmin of -c·sum(min) and d/dmax of +c·sum(max).
            let c = crate::loss::BOUNDS_PENALTY as f32;
            dlo.iter_mut().for_each(|g| *g += -c);
            dhi.iter_mut().for_each(|g| *g += c);
        }

        // Backward, last layer first; the first layer's input needs no gradient.
        for i in (0..layers).rev() {
            let dims = Dims {
                e,
                n: rows,
                k: widths[i],
                m: widths[i + 1],
                shared: false,
            };
            let act = net.activation(i);
            let input: &[f32] = if i == 0 {
                x
            } else {
                &self.acts[i - 1][..dims.x_len()]
            };
            let output = &self.acts[i][..dims.y_len()];
            let pre = (act == Activation::Silu).then(|| &self.pre[i][..dims.y_len()]);
            let dy = &self.grad_out[..dims.y_len()];
            let dz = &mut self.dz[..dims.y_len()];
            let dx = (i > 0).then(|| &mut self.grad_in[..dims.x_len()]);
            let dw = &mut self.dw[i][..];
            let db = &mut self.db[i][..];
            with_slice(net.weights()[i].as_tensor(), "weight", |w| {
                kernels::linear_bwd(
                    dims,
                    act,
                    input,
                    w,
                    output,
                    pre,
                    dy,
                    dz,
                    dx,
                    Some(dw),
                    Some(db),
                )
            })?;
            std::mem::swap(&mut self.grad_out, &mut self.grad_in);
        }

        let mut grads: Vec<(&Var, &[f32])> = Vec::with_capacity(2 * layers + 1);
        for i in 0..layers {
            grads.push((&net.weights()[i], &self.dw[i]));
            grads.push((&net.biases()[i], &self.db[i]));
        }
        if bounds.learnable() {
            grads.push((bounds.var(), &self.dbounds));
        }
        opt.step_slices(&grads)?;
        Ok(value)
    }

    fn grow(&mut self, e: usize, rows: usize, widths: &[usize], net: &EnsembleMlp) {
        let layers = widths.len() - 1;
        let max_width = widths.iter().copied().max().unwrap_or(0);
        let fit = |v: &mut Vec<f32>, len: usize| {
            if v.len() < len {
                v.resize(len, 0.0);
            }
        };
        self.acts.resize_with(layers, Vec::new);
        self.pre.resize_with(layers, Vec::new);
        self.dw.resize_with(layers, Vec::new);
        self.db.resize_with(layers, Vec::new);
        for i in 0..layers {
            let len = e * rows * widths[i + 1];
            fit(&mut self.acts[i], len);
            if net.activation(i) == Activation::Silu {
                fit(&mut self.pre[i], len);
            }
            // Exact lengths: Adam takes the whole slice.
            self.dw[i].resize(e * widths[i] * widths[i + 1], 0.0);
            self.db[i].resize(e * widths[i + 1], 0.0);
        }
        fit(&mut self.grad_out, e * rows * max_width);
        fit(&mut self.grad_in, e * rows * max_width);
        fit(&mut self.dz, e * rows * max_width);
        let d = widths[layers] / 2;
        self.dbounds.resize(2 * d, 0.0);
    }
}

/// `(members, inputs, target dimension)` after checking the shapes.
fn check(
    net: &EnsembleMlp,
    bounds: &LogVarBounds,
    x: &[f32],
    y: &[f32],
    rows: usize,
) -> Result<(usize, usize, usize)> {
    let (e, k, d) = (net.members(), net.in_dim(), bounds.dim());
    if net.out_dim() != 2 * d {
        return Err(Error::Config(format!(
            "ensemble fit step: the network has {} outputs, the bounds need 2 x {d} (mean, log-variance)",
            net.out_dim()
        )));
    }
    if rows == 0 || x.len() != e * rows * k || y.len() != e * rows * d {
        return Err(Error::Config(format!(
            "ensemble fit step: inputs of {} and targets of {} values, expected [{e}, {rows}, {k}] and [{e}, {rows}, {d}] with rows > 0",
            x.len(),
            y.len()
        )));
    }
    Ok((e, k, d))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{AdamConfig, ParamGroup, init_rng};
    use candle_core::Device;
    use rand::Rng;

    fn setup(seed: u64, learnable: bool, hidden: Activation) -> (EnsembleMlp, LogVarBounds, Adam) {
        let mut rng = init_rng(seed);
        let net = EnsembleMlp::new(
            3,
            &[5, 16, 16, 8],
            hidden,
            Activation::Identity,
            &Device::Cpu,
            &mut rng,
        )
        .unwrap();
        let bounds = LogVarBounds::new(4, -10.0, 0.5, learnable, &Device::Cpu).unwrap();
        let mut groups: Vec<ParamGroup> = net
            .weights()
            .iter()
            .zip([2.5e-5, 5e-5, 1e-4])
            .map(|(w, d)| ParamGroup::new(vec![w.clone()], d))
            .collect();
        let mut free = net.biases().to_vec();
        free.extend(bounds.trainable());
        groups.push(ParamGroup::new(free, 0.0));
        let opt = Adam::new(groups, AdamConfig::with_lr(3e-3)).unwrap();
        (net, bounds, opt)
    }

    fn values(net: &EnsembleMlp, bounds: &LogVarBounds) -> Vec<Vec<f32>> {
        net.weights()
            .iter()
            .chain(net.biases())
            .chain([bounds.var()])
            .map(|v| {
                v.as_tensor()
                    .flatten_all()
                    .unwrap()
                    .to_vec1::<f32>()
                    .unwrap()
            })
            .collect()
    }

    fn batch(rng: &mut impl Rng, len: usize) -> Vec<f32> {
        (0..len).map(|_| rng.random_range(-2.0f32..2.0)).collect()
    }

    /// The fused step and the autograd reference give the same bits: losses, every parameter
    /// and (through the next steps) Adam's moments, over steps of two batch sizes.
    #[test]
    fn fused_step_equals_the_autograd_reference_bit_for_bit() {
        for (learnable, hidden) in [
            (false, Activation::Silu),
            (true, Activation::Silu),
            (false, Activation::Relu),
        ] {
            let (net_a, bounds_a, mut opt_a) = setup(7, learnable, hidden);
            let (net_b, bounds_b, mut opt_b) = setup(7, learnable, hidden);
            let mut fused = EnsembleFitStep::new();
            let mut rng = init_rng(11);
            for step in 0..12 {
                let rows = if step % 3 == 2 { 5 } else { 9 };
                let x = batch(&mut rng, 3 * rows * 5);
                let y = batch(&mut rng, 3 * rows * 4);
                let la = fused
                    .step(&net_a, &bounds_a, &mut opt_a, &x, &y, rows)
                    .unwrap();
                let lb =
                    EnsembleFitStep::step_reference(&net_b, &bounds_b, &mut opt_b, &x, &y, rows)
                        .unwrap();
                assert_eq!(la.to_bits(), lb.to_bits(), "loss at step {step}");
                assert_eq!(
                    values(&net_a, &bounds_a),
                    values(&net_b, &bounds_b),
                    "parameters after step {step} (learnable bounds {learnable}, {hidden:?})"
                );
            }
            assert_eq!(opt_a.steps(), 12);
            let moved = values(&net_a, &bounds_a).last().unwrap()[0] != -10.0;
            assert_eq!(moved, learnable, "the bounds move exactly when learnable");
        }
    }

    #[test]
    fn wrong_shapes_are_errors() {
        let (net, bounds, mut opt) = setup(1, false, Activation::Silu);
        let mut fused = EnsembleFitStep::new();
        let err = fused
            .step(&net, &bounds, &mut opt, &[0.0; 10], &[0.0; 12], 1)
            .unwrap_err()
            .to_string();
        assert!(err.contains("expected [3, 1, 5]"), "{err}");
        assert_eq!(opt.steps(), 0);
    }
}
