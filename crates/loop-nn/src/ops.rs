//! Candle custom ops around the fused kernels, with backward, plus the generic (candle ops)
//! reference of the same computation. [`linear`] chooses between them.

use crate::kernels::{self, Dims};
use crate::{Activation, use_fused};
use candle_core::backend::BackendStorage;
use candle_core::{CpuStorage, CustomOp3, DType, Layout, Result, Shape, Tensor, bail};
use std::sync::Mutex;

/// Borrow a contiguous f32 slice out of a CPU storage.
pub(crate) fn cpu_slice<'a>(s: &'a CpuStorage, l: &Layout, what: &str) -> Result<&'a [f32]> {
    let data = match s {
        CpuStorage::F32(v) => v.as_slice(),
        _ => bail!("{what}: the fused kernels need f32, got {:?}", s.dtype()),
    };
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&data[a..b]),
        None => bail!("{what}: the fused kernels need a contiguous tensor"),
    }
}

/// Runs `f` on the contiguous f32 data of a CPU tensor.
pub(crate) fn with_slice<R>(t: &Tensor, what: &str, f: impl FnOnce(&[f32]) -> R) -> Result<R> {
    let (st, l) = t.storage_and_layout();
    match &*st {
        candle_core::Storage::Cpu(s) => Ok(f(cpu_slice(s, l, what)?)),
        _ => bail!("{what}: not a CPU tensor"),
    }
}

/// `act(x w + b)` for one layer or an ensemble of layers.
///
/// Shapes: `x` `[n, k]` or `[E, n, k]`; `w` `[k, m]` (then `b` is `[m]`) or `[E, k, m]` (then
/// `b` is `[E, 1, m]` or `[E, m]`). A 2-D `x` with a 3-D `w` is shared by every member. The
/// output is `[n, m]` for a 2-D `w` and `[E, n, m]` otherwise.
pub fn linear(x: &Tensor, w: &Tensor, b: &Tensor, act: Activation) -> Result<Tensor> {
    let d = dims(x, w, b)?;
    if use_fused(x) && w.dtype() == DType::F32 && b.dtype() == DType::F32 {
        fused_linear(x, w, b, act, d)
    } else {
        generic_linear(x, w, b, act, d)
    }
}

fn dims(x: &Tensor, w: &Tensor, b: &Tensor) -> Result<Dims> {
    let (e, k, m) = match w.dims() {
        [k, m] => (1, *k, *m),
        [e, k, m] => (*e, *k, *m),
        s => bail!("linear: weight must be [in, out] or [E, in, out], got {s:?}"),
    };
    let (shared, n, xk) = match x.dims() {
        [n, xk] => (true, *n, *xk),
        [xe, n, xk] if w.rank() == 3 && *xe == e => (false, *n, *xk),
        s => bail!(
            "linear: input {s:?} does not fit weight {:?} (expected [rows, {k}] or [{e}, rows, {k}])",
            w.dims()
        ),
    };
    if xk != k {
        bail!(
            "linear: input has {xk} features, weight {:?} expects {k}",
            w.dims()
        );
    }
    if b.elem_count() != e * m {
        bail!(
            "linear: bias {:?} does not fit weight {:?}",
            b.dims(),
            w.dims()
        );
    }
    Ok(Dims { e, n, k, m, shared })
}

fn out_shape(d: Dims, w: &Tensor) -> Shape {
    if w.rank() == 2 {
        Shape::from((d.n, d.m))
    } else {
        Shape::from((d.e, d.n, d.m))
    }
}

/// candle's generic ops (also the CUDA path).
pub fn generic_linear(
    x: &Tensor,
    w: &Tensor,
    b: &Tensor,
    act: Activation,
    d: Dims,
) -> Result<Tensor> {
    let z = if w.rank() == 2 {
        x.matmul(w)?.broadcast_add(b)?
    } else {
        let xe = if d.shared {
            x.unsqueeze(0)?
                .broadcast_as((d.e, d.n, d.k))?
                .contiguous()?
        } else {
            x.contiguous()?
        };
        xe.matmul(w)?.broadcast_add(&b.reshape((d.e, 1, d.m))?)?
    };
    act.apply_generic(&z)
}

fn fused_linear(x: &Tensor, w: &Tensor, b: &Tensor, act: Activation, d: Dims) -> Result<Tensor> {
    let x = x.contiguous()?;
    let w = w.contiguous()?;
    let b = b.contiguous()?;
    let needs_grad = x.track_op() || w.track_op() || b.track_op();
    let op = FusedLinear {
        act,
        d,
        save_z: needs_grad && act == Activation::Silu,
        z: Mutex::new(Vec::new()),
        out_shape: out_shape(d, &w),
    };
    if needs_grad {
        x.apply_op3(&w, &b, op)
    } else {
        x.apply_op3_no_bwd(&w, &b, &op)
    }
}

struct FusedLinear {
    act: Activation,
    d: Dims,
    save_z: bool,
    z: Mutex<Vec<f32>>,
    out_shape: Shape,
}

impl CustomOp3 for FusedLinear {
    fn name(&self) -> &'static str {
        "loop-nn-fused-linear"
    }

    fn cpu_fwd(
        &self,
        xs: &CpuStorage,
        xl: &Layout,
        ws: &CpuStorage,
        wl: &Layout,
        bs: &CpuStorage,
        bl: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let x = cpu_slice(xs, xl, "linear input")?;
        let w = cpu_slice(ws, wl, "linear weight")?;
        let b = cpu_slice(bs, bl, "linear bias")?;
        let mut y = kernels::output_vec(self.d.y_len());
        if self.save_z {
            let mut z = self.z.lock().expect("z lock");
            z.resize(self.d.y_len(), 0.0);
            kernels::linear_fwd(self.d, self.act, x, w, b, &mut y, Some(&mut z));
        } else {
            kernels::linear_fwd(self.d, self.act, x, w, b, &mut y, None);
        }
        Ok((CpuStorage::F32(y), self.out_shape.clone()))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        b: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let d = self.d;
        let grad = grad.contiguous()?;
        let (want_x, want_w, want_b) = (x.track_op(), w.track_op(), b.track_op());
        let mut dx = want_x.then(|| kernels::output_vec(d.x_len()));
        let mut dw = want_w.then(|| kernels::output_vec(d.w_len()));
        let mut db = want_b.then(|| vec![0f32; d.b_len()]);
        let mut dz = kernels::output_vec(d.y_len());
        let z = self.z.lock().expect("z lock");
        if self.act == Activation::Silu && z.len() != d.y_len() {
            bail!("fused linear backward: pre-activation was not saved");
        }
        with_slice(x, "linear input", |xs| {
            with_slice(w, "linear weight", |ws| {
                with_slice(res, "linear output", |ys| {
                    with_slice(&grad, "linear output grad", |gs| {
                        kernels::linear_bwd(
                            d,
                            self.act,
                            xs,
                            ws,
                            ys,
                            (!z.is_empty()).then_some(&z[..]),
                            gs,
                            &mut dz,
                            dx.as_deref_mut(),
                            dw.as_deref_mut(),
                            db.as_deref_mut(),
                        )
                    })
                })
            })
        })????;
        let dev = x.device();
        let dx = dx
            .map(|v| Tensor::from_vec(v, x.shape(), dev))
            .transpose()?;
        let dw = dw
            .map(|v| Tensor::from_vec(v, w.shape(), dev))
            .transpose()?;
        let db = db
            .map(|v| Tensor::from_vec(v, b.shape(), dev))
            .transpose()?;
        Ok((dx, dw, db))
    }
}

/// Fused Gaussian NLL: `sum(per-element NLL) / per_member` as a scalar, see
/// [`crate::gaussian_nll`]. `target` must already have the shape `[E, n, D]`.
pub(crate) fn fused_gaussian_nll(
    out: &Tensor,
    target: &Tensor,
    bounds: &Tensor,
    per_member: usize,
) -> Result<Tensor> {
    let out = out.contiguous()?;
    let target = target.contiguous()?;
    let bounds = bounds.contiguous()?;
    let op = FusedNll {
        d: bounds.dim(1)?,
        scale: 1.0 / per_member as f32,
    };
    if out.track_op() || target.track_op() || bounds.track_op() {
        out.apply_op3(&target, &bounds, op)
    } else {
        out.apply_op3_no_bwd(&target, &bounds, &op)
    }
}

struct FusedNll {
    d: usize,
    scale: f32,
}

impl CustomOp3 for FusedNll {
    fn name(&self) -> &'static str {
        "loop-nn-fused-gaussian-nll"
    }

    fn cpu_fwd(
        &self,
        os: &CpuStorage,
        ol: &Layout,
        ts: &CpuStorage,
        tl: &Layout,
        bs: &CpuStorage,
        bl: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let o = cpu_slice(os, ol, "nll outputs")?;
        let t = cpu_slice(ts, tl, "nll targets")?;
        let b = cpu_slice(bs, bl, "nll bounds")?;
        let (lo, hi) = b.split_at(self.d);
        let sum = kernels::nll_fwd(self.d, o, t, lo, hi);
        Ok((
            CpuStorage::F32(vec![(sum * self.scale as f64) as f32]),
            Shape::from(()),
        ))
    }

    fn bwd(
        &self,
        out: &Tensor,
        target: &Tensor,
        bounds: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let g = grad.to_dtype(DType::F32)?.to_vec0::<f32>()?;
        let d = self.d;
        let mut dout = vec![0f32; out.elem_count()];
        let mut db = vec![0f32; 2 * d];
        with_slice(out, "nll outputs", |o| {
            with_slice(target, "nll targets", |t| {
                with_slice(bounds, "nll bounds", |b| {
                    let (lo, hi) = b.split_at(d);
                    let (dlo, dhi) = db.split_at_mut(d);
                    kernels::nll_bwd(d, o, t, lo, hi, g * self.scale, &mut dout, dlo, dhi);
                })
            })
        })???;
        let dev = out.device();
        let dtarget = if target.track_op() {
            // d/dy = -d/dmu.
            let mut dt = Vec::with_capacity(dout.len() / 2);
            for r in dout.chunks_exact(2 * d) {
                dt.extend(r[..d].iter().map(|v| -v));
            }
            Some(Tensor::from_vec(dt, target.shape(), dev)?)
        } else {
            None
        };
        let dbounds = if bounds.track_op() {
            Some(Tensor::from_vec(db, bounds.shape(), dev)?)
        } else {
            None
        };
        Ok((
            Some(Tensor::from_vec(dout, out.shape(), dev)?),
            dtarget,
            dbounds,
        ))
    }
}

/// Fused tanh-Gaussian head: `out` `[n, 2A]`, `eps` `[n, A]` -> `[n, A + 1]` (squashed unit
/// action, log-density), see [`crate::TanhGaussian`].
pub(crate) fn fused_tanh_gauss(
    out: &Tensor,
    eps: &Tensor,
    ls_min: f32,
    ls_max: f32,
) -> Result<Tensor> {
    let out = out.contiguous()?;
    let eps = eps.contiguous()?;
    let (n, a) = eps.dims2()?;
    let op = FusedTanhGauss {
        a,
        n,
        ls_min,
        ls_max,
    };
    if out.track_op() {
        out.apply_op2(&eps, op)
    } else {
        out.apply_op2_no_bwd(&eps, &op)
    }
}

struct FusedTanhGauss {
    a: usize,
    n: usize,
    ls_min: f32,
    ls_max: f32,
}

impl candle_core::CustomOp2 for FusedTanhGauss {
    fn name(&self) -> &'static str {
        "loop-nn-fused-tanh-gaussian"
    }

    fn cpu_fwd(
        &self,
        os: &CpuStorage,
        ol: &Layout,
        es: &CpuStorage,
        el: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let o = cpu_slice(os, ol, "actor outputs")?;
        let e = cpu_slice(es, el, "actor noise")?;
        let mut res = vec![0f32; self.n * (self.a + 1)];
        kernels::tanh_gauss_fwd(self.a, o, e, &mut res, self.ls_min, self.ls_max);
        Ok((CpuStorage::F32(res), Shape::from((self.n, self.a + 1))))
    }

    fn bwd(
        &self,
        out: &Tensor,
        eps: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let grad = grad.contiguous()?;
        let mut dout = vec![0f32; out.elem_count()];
        with_slice(out, "actor outputs", |o| {
            with_slice(eps, "actor noise", |e| {
                with_slice(res, "actor result", |r| {
                    with_slice(&grad, "actor result grad", |g| {
                        kernels::tanh_gauss_bwd(
                            self.a,
                            o,
                            e,
                            r,
                            g,
                            &mut dout,
                            self.ls_min,
                            self.ls_max,
                        )
                    })
                })
            })
        })????;
        Ok((
            Some(Tensor::from_vec(dout, out.shape(), out.device())?),
            None,
        ))
    }
}
