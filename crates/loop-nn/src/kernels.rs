//! Raw f32 kernels on slices: (ensemble) linear + bias + activation forward and backward on
//! `gemm`, with rows split across the rayon pool (each worker calls `gemm` with
//! `Parallelism::None`), a branch-free vectorisable `exp`, and fused Adam / polyak updates.
//!
//! Layouts (all row-major, contiguous):
//! - `x`: `[E, n, k]`, or `[n, k]` when `shared` (every member reads the same rows);
//! - `w`: `[E, k, m]`; `b`: `[E, m]`; `y`, `z`: `[E, n, m]`.
//!
//! Nothing here allocates except the scratch that `gemm` keeps per thread.

use crate::Activation;
use gemm::Parallelism;

/// Below this many multiply-adds a call runs on the calling thread only.
const PAR_MIN_WORK: usize = 1 << 20;

/// Dimensions of one (ensemble) linear layer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Dims {
    /// Members.
    pub e: usize,
    /// Rows per member.
    pub n: usize,
    /// Input features.
    pub k: usize,
    /// Output features.
    pub m: usize,
    /// The input `[n, k]` is shared by all members.
    pub shared: bool,
}

impl Dims {
    pub fn x_len(&self) -> usize {
        if self.shared {
            self.n * self.k
        } else {
            self.e * self.n * self.k
        }
    }
    pub fn w_len(&self) -> usize {
        self.e * self.k * self.m
    }
    pub fn b_len(&self) -> usize {
        self.e * self.m
    }
    pub fn y_len(&self) -> usize {
        self.e * self.n * self.m
    }
    fn x_member_offset(&self, e: usize) -> usize {
        if self.shared { 0 } else { e * self.n * self.k }
    }
}

/// A vector of `len` floats for a kernel that writes every element before anything reads it
/// (skips the zeroing pass).
pub(crate) fn output_vec(len: usize) -> Vec<f32> {
    let mut v = Vec::with_capacity(len);
    // SAFETY: f32 has no invalid bit patterns, and every caller overwrites all `len` elements
    // before the vector is read.
    #[allow(clippy::uninit_vec)]
    unsafe {
        v.set_len(len)
    };
    v
}

#[derive(Clone, Copy)]
struct SendPtr(*mut f32);
unsafe impl Send for SendPtr {}
unsafe impl Sync for SendPtr {}
impl SendPtr {
    // A method (not field access) so that closures capture the whole Send wrapper.
    fn get(self) -> *mut f32 {
        self.0
    }
}
#[derive(Clone, Copy)]
struct SendConst(*const f32);
unsafe impl Send for SendConst {}
unsafe impl Sync for SendConst {}
impl SendConst {
    fn get(self) -> *const f32 {
        self.0
    }
}

/// Number of workers to use for `work` multiply-adds.
fn workers(work: usize, max_split: usize) -> usize {
    if work < PAR_MIN_WORK {
        1
    } else {
        rayon::current_num_threads().clamp(1, max_split.max(1))
    }
}

/// Runs `f(t, lo, hi)` for `t` in `0..parts` over an even split of `0..len`, in parallel
/// (recursive `rayon::join`, which keeps its jobs on the stack: no allocation).
fn par_ranges<F: Fn(usize, usize, usize) + Sync>(len: usize, parts: usize, f: F) {
    let parts = parts.clamp(1, len.max(1));
    let chunk = len.div_ceil(parts);
    split(0, parts, chunk, len, &f);
}

fn split<F: Fn(usize, usize, usize) + Sync>(t0: usize, t1: usize, chunk: usize, len: usize, f: &F) {
    if t1 - t0 == 1 {
        f(t0, (t0 * chunk).min(len), ((t0 + 1) * chunk).min(len));
        return;
    }
    let mid = t0 + (t1 - t0) / 2;
    rayon::join(
        || split(t0, mid, chunk, len, f),
        || split(mid, t1, chunk, len, f),
    );
}

/// `dst[m x n] (= or +=) lhs[m x k] * rhs[k x n]` with explicit strides (row stride, col stride).
#[allow(clippy::too_many_arguments)]
#[inline]
unsafe fn mm(
    m: usize,
    n: usize,
    k: usize,
    dst: *mut f32,
    dst_rs: usize,
    accumulate: bool,
    lhs: *const f32,
    lhs_rs: usize,
    lhs_cs: usize,
    rhs: *const f32,
    rhs_rs: usize,
    rhs_cs: usize,
) {
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            for r in 0..m {
                unsafe { std::slice::from_raw_parts_mut(dst.add(r * dst_rs), n).fill(0.0) };
            }
        }
        return;
    }
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst,
            1,
            dst_rs as isize,
            accumulate,
            lhs,
            lhs_cs as isize,
            lhs_rs as isize,
            rhs,
            rhs_cs as isize,
            rhs_rs as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            Parallelism::None,
        )
    }
}

/// This machine's matmul ceiling: GFLOP/s of the best of `repeats` square `n`×`n`×`n` sgemms
/// with `gemm` on the rayon pool's threads, the yardstick beside a benchmark's own GFLOP/s.
pub fn matmul_ceiling_gflops(n: usize, repeats: usize) -> f64 {
    let a: Vec<f32> = (0..n * n).map(|i| ((i % 13) as f32 - 6.0) * 0.01).collect();
    let b: Vec<f32> = (0..n * n).map(|i| ((i % 7) as f32 - 3.0) * 0.01).collect();
    let mut c = vec![0f32; n * n];
    let threads = rayon::current_num_threads();
    let mut best = f64::INFINITY;
    for _ in 0..repeats.max(1) + 1 {
        let t = std::time::Instant::now();
        // SAFETY: a, b and c are n x n row-major buffers that live across the call.
        unsafe {
            gemm::gemm(
                n,
                n,
                n,
                c.as_mut_ptr(),
                1,
                n as isize,
                false,
                a.as_ptr(),
                1,
                n as isize,
                b.as_ptr(),
                1,
                n as isize,
                1.0,
                1.0,
                false,
                false,
                false,
                if threads > 1 {
                    Parallelism::Rayon(threads)
                } else {
                    Parallelism::None
                },
            )
        };
        best = best.min(t.elapsed().as_secs_f64());
    }
    std::hint::black_box(&c);
    2.0 * (n * n * n) as f64 / best / 1e9
}

// ---------------------------------------------------------------------------------------------
// Elementwise math: branch-free so that the loops vectorise.

/// `exp(x)` to about 2 ulp for x in [-87, 88]; clamps outside (no inf/NaN from finite input).
#[inline(always)]
pub fn fast_exp(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    let x = x.clamp(-87.0, 88.0);
    // Round x log2(e) to the nearest integer n by adding 1.5 * 2^23 + 127: the low mantissa
    // bits of the sum then hold n + 127, which shifted into the exponent field is 2^n. (No
    // float-to-int conversion, so the loop vectorises.)
    const MAGIC: f32 = 12_582_912.0 + 127.0;
    let t = x * LOG2E + MAGIC;
    let nf = t - MAGIC;
    let r = (x - nf * LN2_HI) - nf * LN2_LO;
    // e^r on [-ln2/2, ln2/2], Taylor/minimax-quality degree-6 polynomial.
    let p = 1.0 / 720.0;
    let p = p * r + 1.0 / 120.0;
    let p = p * r + 1.0 / 24.0;
    let p = p * r + 1.0 / 6.0;
    let p = p * r + 0.5;
    let p = p * r + 1.0;
    let p = p * r + 1.0;
    p * f32::from_bits(t.to_bits() << 23)
}

#[inline(always)]
fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + fast_exp(-x))
}

#[inline(always)]
fn tanh_fast(x: f32) -> f32 {
    let a = x.abs();
    let e = fast_exp(-2.0 * a);
    let t = (1.0 - e) / (1.0 + e);
    t.copysign(x)
}

#[inline(always)]
fn act_fwd(act: Activation, v: f32) -> f32 {
    match act {
        Activation::Identity => v,
        Activation::Relu => v.max(0.0),
        Activation::Silu => v * sigmoid(v),
        Activation::Tanh => tanh_fast(v),
    }
}

/// Bias + activation over `rows` rows of width `m` (row stride `m`). If `z` is given it
/// receives the pre-activation.
#[inline(always)]
fn epilogue_body(act: Activation, y: &mut [f32], z: Option<&mut [f32]>, b: &[f32], m: usize) {
    match act {
        Activation::Identity => epilogue_act(|v| v, y, z, b, m),
        Activation::Relu => epilogue_act(|v: f32| v.max(0.0), y, z, b, m),
        Activation::Silu => epilogue_act(|v| v * sigmoid(v), y, z, b, m),
        Activation::Tanh => epilogue_act(tanh_fast, y, z, b, m),
    }
}

#[inline(always)]
fn epilogue_act(f: impl Fn(f32) -> f32, y: &mut [f32], z: Option<&mut [f32]>, b: &[f32], m: usize) {
    match z {
        Some(z) => {
            for (yr, zr) in y.chunks_exact_mut(m).zip(z.chunks_exact_mut(m)) {
                for ((yv, zv), bv) in yr.iter_mut().zip(zr.iter_mut()).zip(b) {
                    let v = *yv + bv;
                    *zv = v;
                    *yv = f(v);
                }
            }
        }
        None => {
            for yr in y.chunks_exact_mut(m) {
                for (yv, bv) in yr.iter_mut().zip(b) {
                    *yv = f(*yv + bv);
                }
            }
        }
    }
}

/// Activation backward: `dz = dy * act'(.)`, from the output `y` (ReLU, Tanh) or the
/// pre-activation `z` (SiLU).
#[inline(always)]
fn act_bwd_body(act: Activation, dz: &mut [f32], dy: &[f32], y: &[f32], z: &[f32]) {
    match act {
        Activation::Identity => dz.copy_from_slice(dy),
        Activation::Relu => {
            for ((d, g), yv) in dz.iter_mut().zip(dy).zip(y) {
                *d = if *yv > 0.0 { *g } else { 0.0 };
            }
        }
        Activation::Tanh => {
            for ((d, g), yv) in dz.iter_mut().zip(dy).zip(y) {
                *d = g * (1.0 - yv * yv);
            }
        }
        Activation::Silu => {
            for ((d, g), zv) in dz.iter_mut().zip(dy).zip(z) {
                let s = sigmoid(*zv);
                *d = g * (s * (1.0 + zv * (1.0 - s)));
            }
        }
    }
}

macro_rules! multiversion {
    ($name:ident, $body:ident, ($($arg:ident : $ty:ty),*)) => {
        #[allow(clippy::too_many_arguments)]
        fn $name($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx512vl,avx512dq,avx2,fma")]
                #[allow(clippy::too_many_arguments)]
                unsafe fn avx512($($arg: $ty),*) { $body($($arg),*) }
                #[target_feature(enable = "avx2,fma")]
                #[allow(clippy::too_many_arguments)]
                unsafe fn avx2($($arg: $ty),*) { $body($($arg),*) }
                if std::arch::is_x86_feature_detected!("avx512f")
                    && std::arch::is_x86_feature_detected!("avx512vl")
                    && std::arch::is_x86_feature_detected!("avx512dq")
                {
                    return unsafe { avx512($($arg),*) };
                }
                if std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
                {
                    return unsafe { avx2($($arg),*) };
                }
            }
            $body($($arg),*)
        }
    };
}

multiversion!(epilogue, epilogue_body, (act: Activation, y: &mut [f32], z: Option<&mut [f32]>, b: &[f32], m: usize));
multiversion!(act_bwd, act_bwd_body, (act: Activation, dz: &mut [f32], dy: &[f32], y: &[f32], z: &[f32]));

/// Applies the activation elementwise in place (used by tests and the generic fallback).
pub fn activate_in_place(act: Activation, v: &mut [f32]) {
    for x in v.iter_mut() {
        *x = act_fwd(act, *x);
    }
}

// ---------------------------------------------------------------------------------------------
// Linear layers.

/// Forward: `y[e] = act(x[e] w[e] + b[e])`; if `z` is given it receives `x w + b`.
pub fn linear_fwd(
    d: Dims,
    act: Activation,
    x: &[f32],
    w: &[f32],
    b: &[f32],
    y: &mut [f32],
    z: Option<&mut [f32]>,
) {
    assert_eq!(x.len(), d.x_len(), "linear_fwd: x length");
    assert_eq!(w.len(), d.w_len(), "linear_fwd: w length");
    assert_eq!(b.len(), d.b_len(), "linear_fwd: b length");
    assert_eq!(y.len(), d.y_len(), "linear_fwd: y length");
    if let Some(z) = &z {
        assert_eq!(z.len(), d.y_len(), "linear_fwd: z length");
    }
    let yp = SendPtr(y.as_mut_ptr());
    let zp = z.map(|z| SendPtr(z.as_mut_ptr()));
    let xp = SendConst(x.as_ptr());
    let wp = SendConst(w.as_ptr());
    let work = d.e * d.n * d.k * d.m;
    let parts = workers(work, d.n / 16);
    par_ranges(d.n, parts, |_, lo, hi| {
        let rows = hi - lo;
        if rows == 0 {
            return;
        }
        for e in 0..d.e {
            let yo = e * d.n * d.m + lo * d.m;
            unsafe {
                mm(
                    rows,
                    d.m,
                    d.k,
                    yp.get().add(yo),
                    d.m,
                    false,
                    xp.get().add(d.x_member_offset(e) + lo * d.k),
                    d.k,
                    1,
                    wp.get().add(e * d.k * d.m),
                    d.m,
                    1,
                );
                let ys = std::slice::from_raw_parts_mut(yp.get().add(yo), rows * d.m);
                let zs = zp.map(|zp| std::slice::from_raw_parts_mut(zp.get().add(yo), rows * d.m));
                epilogue(act, ys, zs, &b[e * d.m..(e + 1) * d.m], d.m);
            }
        }
    });
}

/// Backward of [`linear_fwd`]. `dz` is scratch of length `y_len` (it receives `dL/dz`).
/// `y` is the forward output; `z` the pre-activation (required for SiLU only). Any of
/// `dx`, `dw`, `db` may be skipped.
#[allow(clippy::too_many_arguments)]
pub fn linear_bwd(
    d: Dims,
    act: Activation,
    x: &[f32],
    w: &[f32],
    y: &[f32],
    z: Option<&[f32]>,
    dy: &[f32],
    dz: &mut [f32],
    dx: Option<&mut [f32]>,
    dw: Option<&mut [f32]>,
    db: Option<&mut [f32]>,
) {
    assert_eq!(x.len(), d.x_len(), "linear_bwd: x length");
    assert_eq!(w.len(), d.w_len(), "linear_bwd: w length");
    assert_eq!(y.len(), d.y_len(), "linear_bwd: y length");
    assert_eq!(dy.len(), d.y_len(), "linear_bwd: dy length");
    assert_eq!(dz.len(), d.y_len(), "linear_bwd: dz length");
    if act == Activation::Silu {
        assert_eq!(
            z.map(|z| z.len()),
            Some(d.y_len()),
            "linear_bwd: SiLU needs z"
        );
    }
    let z = z.unwrap_or(&[]);
    let (n, k, m) = (d.n, d.k, d.m);
    let dzp = SendPtr(dz.as_mut_ptr());
    let dxp = dx.map(|dx| {
        assert_eq!(dx.len(), d.x_len(), "linear_bwd: dx length");
        SendPtr(dx.as_mut_ptr())
    });
    let wp = SendConst(w.as_ptr());

    // Phase 1, rows split: dz = dy * act'(.), then dx = dz w^T for those rows.
    let parts = workers(d.e * n * m * k.max(1), n / 16);
    par_ranges(n, parts, |_, lo, hi| {
        let rows = hi - lo;
        if rows == 0 {
            return;
        }
        for e in 0..d.e {
            let o = e * n * m + lo * m;
            let len = rows * m;
            unsafe {
                let dzs = std::slice::from_raw_parts_mut(dzp.get().add(o), len);
                let zs = if z.is_empty() {
                    &[][..]
                } else {
                    &z[o..o + len]
                };
                act_bwd(act, dzs, &dy[o..o + len], &y[o..o + len], zs);
                if let Some(dxp) = dxp {
                    let (dst, acc) = if d.shared {
                        (dxp.get().add(lo * k), e > 0)
                    } else {
                        (dxp.get().add(e * n * k + lo * k), false)
                    };
                    // dx[rows, k] (+)= dz[rows, m] * w[e]^T (w[e] is [k, m]).
                    mm(
                        rows,
                        k,
                        m,
                        dst,
                        k,
                        acc,
                        dzp.get().add(o),
                        m,
                        1,
                        wp.get().add(e * k * m),
                        1,
                        m,
                    );
                }
            }
        }
    });

    // Phase 2, output split: dw[e] = x[e]^T dz[e]; db[e] = column sums of dz[e].
    let dz: &[f32] = dz;
    if let Some(dw) = dw {
        assert_eq!(dw.len(), d.w_len(), "linear_bwd: dw length");
        let dwp = SendPtr(dw.as_mut_ptr());
        let xp = SendConst(x.as_ptr());
        let dzc = SendConst(dz.as_ptr());
        let split_cols = m >= k;
        let span = if split_cols { m } else { k };
        let parts = workers(d.e * n * m * k, span / 8);
        par_ranges(span, parts, |_, lo, hi| {
            if hi == lo {
                return;
            }
            for e in 0..d.e {
                let xo = d.x_member_offset(e);
                unsafe {
                    if split_cols {
                        // dw[e][:, lo..hi] = x^T [k, n] * dz[:, lo..hi]
                        mm(
                            k,
                            hi - lo,
                            n,
                            dwp.get().add(e * k * m + lo),
                            m,
                            false,
                            xp.get().add(xo),
                            1,
                            k,
                            dzc.get().add(e * n * m + lo),
                            m,
                            1,
                        );
                    } else {
                        // dw[e][lo..hi, :] = x[:, lo..hi]^T * dz
                        mm(
                            hi - lo,
                            m,
                            n,
                            dwp.get().add(e * k * m + lo * m),
                            m,
                            false,
                            xp.get().add(xo + lo),
                            1,
                            k,
                            dzc.get().add(e * n * m),
                            m,
                            1,
                        );
                    }
                }
            }
        });
    }
    if let Some(db) = db {
        assert_eq!(db.len(), d.b_len(), "linear_bwd: db length");
        for e in 0..d.e {
            let dbe = &mut db[e * m..(e + 1) * m];
            dbe.fill(0.0);
            for row in dz[e * n * m..(e + 1) * n * m].chunks_exact(m) {
                for (a, v) in dbe.iter_mut().zip(row) {
                    *a += v;
                }
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Loss heads.

/// `log(1 + exp(x))`, branch-free: `max(x, 0) + log1p(exp(-|x|))`, with `log1p(u)` for
/// `u` in (0, 1] from `2 atanh(u / (2 + u))` as an odd series.
#[inline(always)]
pub fn fast_softplus(x: f32) -> f32 {
    let u = fast_exp(-x.abs());
    let t = u / (2.0 + u);
    let t2 = t * t;
    let p = 1.0 / 13.0;
    let p = p * t2 + 1.0 / 11.0;
    let p = p * t2 + 1.0 / 9.0;
    let p = p * t2 + 1.0 / 7.0;
    let p = p * t2 + 1.0 / 5.0;
    let p = p * t2 + 1.0 / 3.0;
    let p = p * t2 + 1.0;
    x.max(0.0) + 2.0 * t * p
}

#[inline(always)]
fn bounded_logvar(raw: f32, lo: f32, hi: f32) -> (f32, f32, f32) {
    // Returns (lv, a, b) with a = hi - raw and b = lv1 - lo, for the backward pass.
    let a = hi - raw;
    let lv1 = hi - fast_softplus(a);
    let b = lv1 - lo;
    (lo + fast_softplus(b), a, b)
}

#[inline(always)]
fn bound_logvar_body(d: usize, row_len: usize, out: &mut [f32], lo: &[f32], hi: &[f32]) {
    // Each row of `row_len` floats ends with its `d` log-variances.
    for row in out.chunks_exact_mut(row_len) {
        for ((v, &l), &h) in row[row_len - d..].iter_mut().zip(lo).zip(hi) {
            *v = bounded_logvar(*v, l, h).0;
        }
    }
}

multiversion!(bound_logvar_mv, bound_logvar_body, (d: usize, row_len: usize, out: &mut [f32], lo: &[f32], hi: &[f32]));

fn check_bounds(what: &str, lo: &[f32], hi: &[f32]) -> usize {
    let d = lo.len();
    assert!(hi.len() == d && d > 0, "{what}: bounds");
    d
}

/// Bounds the log-variance half of each row of `out` (`[rows, 2D]`: the mean, then the raw
/// log-variance) in place by the double-softplus rule with `lo`/`hi` (`[D]`), as the NLL does;
/// the inference path of a Gaussian head (the planner's model steps).
pub fn bound_logvar_rows(out: &mut [f32], lo: &[f32], hi: &[f32]) {
    let d = check_bounds("bound_logvar_rows", lo, hi);
    assert!(
        out.len().is_multiple_of(2 * d),
        "bound_logvar_rows: rows of 2D"
    );
    bound_logvar_mv(d, 2 * d, out, lo, hi);
}

/// [`bound_logvar_rows`] on raw log-variances alone (`[rows, D]`).
pub fn bound_logvar(raw: &mut [f32], lo: &[f32], hi: &[f32]) {
    let d = check_bounds("bound_logvar", lo, hi);
    assert!(raw.len().is_multiple_of(d), "bound_logvar: rows of D");
    bound_logvar_mv(d, d, raw, lo, hi);
}

/// Per-element `(mu - y)^2 exp(-lv) + lv` of one row into `per` (`[D]`), with `out` holding
/// `mu` then the raw log-variance, bounded by the double-softplus rule with `lo`/`hi` `[D]`.
#[inline(always)]
fn nll_row(o: &[f32], t: &[f32], lo: &[f32], hi: &[f32], per: &mut [f32]) {
    let d = per.len();
    let (mu, raw) = o.split_at(d);
    for (((((p, m), r), y), l), h) in per.iter_mut().zip(mu).zip(raw).zip(t).zip(lo).zip(hi) {
        let (lv, _, _) = bounded_logvar(*r, *l, *h);
        let diff = m - y;
        *p = diff * diff * fast_exp(-lv) + lv;
    }
}

/// Sum of `xs` with 16 independent partial sums (vectorises; f64 across chunks).
#[inline(always)]
fn sum16(xs: &[f32]) -> f64 {
    let mut acc = [0f32; 16];
    let mut chunks = xs.chunks_exact(16);
    for c in &mut chunks {
        for (a, v) in acc.iter_mut().zip(c) {
            *a += v;
        }
    }
    let mut total: f64 = chunks.remainder().iter().map(|&v| v as f64).sum();
    total += acc.iter().map(|&v| v as f64).sum::<f64>();
    total
}

#[inline(always)]
fn nll_fwd_inner(
    d: usize,
    out: &[f32],
    y: &[f32],
    lo: &[f32],
    hi: &[f32],
    per: &mut [f32],
    acc: &mut f64,
) {
    // Rows are processed in blocks so that the per-element pass and the sum both vectorise.
    let rows_per_block = (per.len() / d).max(1);
    let mut total = 0f64;
    for (ob, tb) in out
        .chunks(2 * d * rows_per_block)
        .zip(y.chunks(d * rows_per_block))
    {
        let rows = tb.len() / d;
        for ((o, t), p) in ob
            .chunks_exact(2 * d)
            .zip(tb.chunks_exact(d))
            .zip(per.chunks_exact_mut(d))
        {
            nll_row(o, t, lo, hi, p);
        }
        total += sum16(&per[..rows * d]);
    }
    *acc = total;
}

/// Gradients of `scale *` [`nll_fwd`]'s sum: into `dout` (`[E, n, 2D]`), and accumulated into
/// `dlo`, `dhi` (`[D]`).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn nll_bwd_body(
    d: usize,
    out: &[f32],
    y: &[f32],
    lo: &[f32],
    hi: &[f32],
    scale: f32,
    dout: &mut [f32],
    dlo: &mut [f32],
    dhi: &mut [f32],
) {
    for ((o, t), g) in out
        .chunks_exact(2 * d)
        .zip(y.chunks_exact(d))
        .zip(dout.chunks_exact_mut(2 * d))
    {
        let (mu, raw) = o.split_at(d);
        let (gmu, graw) = g.split_at_mut(d);
        let it = mu.iter().zip(raw).zip(t).zip(lo).zip(hi);
        let gt = gmu
            .iter_mut()
            .zip(graw.iter_mut())
            .zip(dlo.iter_mut())
            .zip(dhi.iter_mut());
        for (((((m, r), y), l), h), (((gm, gr), dl), dh)) in it.zip(gt) {
            let (lv, a, b) = bounded_logvar(*r, *l, *h);
            let inv = fast_exp(-lv);
            let diff = m - y;
            let sa = sigmoid(a);
            let sb = sigmoid(b);
            let dlv = scale * (1.0 - diff * diff * inv);
            *gm = scale * 2.0 * diff * inv;
            *gr = dlv * sb * sa;
            *dh += dlv * sb * (1.0 - sa);
            *dl += dlv * (1.0 - sb);
        }
    }
}

multiversion!(nll_fwd_mv, nll_fwd_inner, (d: usize, out: &[f32], y: &[f32], lo: &[f32], hi: &[f32], per: &mut [f32], acc: &mut f64));
multiversion!(nll_bwd_mv, nll_bwd_body, (d: usize, out: &[f32], y: &[f32], lo: &[f32], hi: &[f32], scale: f32, dout: &mut [f32], dlo: &mut [f32], dhi: &mut [f32]));

/// Sum over `[E, n, D]` of `(mu - y)^2 exp(-lv) + lv` (no averaging), `out` `[E, n, 2D]`.
pub fn nll_fwd(d: usize, out: &[f32], y: &[f32], lo: &[f32], hi: &[f32]) -> f64 {
    assert_eq!(out.len(), 2 * y.len(), "nll: outputs and targets");
    assert!(lo.len() == d && hi.len() == d, "nll: bounds");
    // A small scratch block (a few KiB on the stack).
    let mut per = [0f32; 1024];
    let block = if d <= per.len() {
        (per.len() / d) * d
    } else {
        0
    };
    let mut acc = 0.0;
    if block == 0 {
        let mut v = vec![0f32; d];
        nll_fwd_mv(d, out, y, lo, hi, &mut v, &mut acc);
    } else {
        nll_fwd_mv(d, out, y, lo, hi, &mut per[..block], &mut acc);
    }
    acc
}

/// See [`nll_bwd_body`]; `dlo`/`dhi` are overwritten.
#[allow(clippy::too_many_arguments)]
pub fn nll_bwd(
    d: usize,
    out: &[f32],
    y: &[f32],
    lo: &[f32],
    hi: &[f32],
    scale: f32,
    dout: &mut [f32],
    dlo: &mut [f32],
    dhi: &mut [f32],
) {
    assert_eq!(out.len(), 2 * y.len(), "nll: outputs and targets");
    assert_eq!(out.len(), dout.len(), "nll: gradient length");
    assert!(
        lo.len() == d && hi.len() == d && dlo.len() == d && dhi.len() == d,
        "nll: bounds"
    );
    dlo.fill(0.0);
    dhi.fill(0.0);
    nll_bwd_mv(d, out, y, lo, hi, scale, dout, dlo, dhi);
}

/// Tanh-Gaussian head forward. `out` `[n, 2A]` (mean, raw log-std), `eps` `[n, A]`; writes
/// `res` `[n, A + 1]`: `tanh(mean + exp(ls) eps)` and the log-density of that squashed action,
/// with `ls = clamp(raw, ls_min, ls_max)`.
#[inline(always)]
fn tanh_gauss_fwd_body(
    a: usize,
    out: &[f32],
    eps: &[f32],
    res: &mut [f32],
    ls_min: f32,
    ls_max: f32,
) {
    const HALF_LN_2PI: f32 = 0.918_938_5;
    const LN2: f32 = std::f32::consts::LN_2;
    for ((o, e), r) in out
        .chunks_exact(2 * a)
        .zip(eps.chunks_exact(a))
        .zip(res.chunks_exact_mut(a + 1))
    {
        let (mu, raw) = o.split_at(a);
        let mut lp = 0f32;
        for j in 0..a {
            let ls = raw[j].clamp(ls_min, ls_max);
            let u = mu[j] + fast_exp(ls) * e[j];
            r[j] = tanh_fast(u);
            let corr = 2.0 * (LN2 - u - fast_softplus(-2.0 * u));
            lp += -0.5 * e[j] * e[j] - ls - HALF_LN_2PI - corr;
        }
        r[a] = lp;
    }
}
multiversion!(tanh_gauss_fwd_mv, tanh_gauss_fwd_body, (a: usize, out: &[f32], eps: &[f32], res: &mut [f32], ls_min: f32, ls_max: f32));

/// See [`tanh_gauss_fwd_body`].
pub fn tanh_gauss_fwd(
    a: usize,
    out: &[f32],
    eps: &[f32],
    res: &mut [f32],
    ls_min: f32,
    ls_max: f32,
) {
    assert_eq!(out.len(), 2 * eps.len(), "tanh-gauss: outputs and noise");
    assert_eq!(
        res.len() / (a + 1),
        eps.len() / a,
        "tanh-gauss: result rows"
    );
    tanh_gauss_fwd_mv(a, out, eps, res, ls_min, ls_max);
}

/// Backward of [`tanh_gauss_fwd`] given the forward result `res` and its gradient `dres`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn tanh_gauss_bwd_body(
    a: usize,
    out: &[f32],
    eps: &[f32],
    res: &[f32],
    dres: &[f32],
    dout: &mut [f32],
    ls_min: f32,
    ls_max: f32,
) {
    let rows = out.chunks_exact(2 * a).zip(eps.chunks_exact(a));
    let rs = res.chunks_exact(a + 1).zip(dres.chunks_exact(a + 1));
    for (((o, e), (r, dr)), g) in rows.zip(rs).zip(dout.chunks_exact_mut(2 * a)) {
        let (_, raw) = o.split_at(a);
        let (gmu, gls) = g.split_at_mut(a);
        let dlp = dr[a];
        for j in 0..a {
            let inside = raw[j] >= ls_min && raw[j] <= ls_max;
            let ls = raw[j].clamp(ls_min, ls_max);
            let t = r[j];
            let du = dr[j] * (1.0 - t * t) + dlp * 2.0 * t;
            gmu[j] = du;
            let dls = du * fast_exp(ls) * e[j] - dlp;
            gls[j] = if inside { dls } else { 0.0 };
        }
    }
}
multiversion!(tanh_gauss_bwd_mv, tanh_gauss_bwd_body, (a: usize, out: &[f32], eps: &[f32], res: &[f32], dres: &[f32], dout: &mut [f32], ls_min: f32, ls_max: f32));

/// See [`tanh_gauss_bwd_body`].
#[allow(clippy::too_many_arguments)]
pub fn tanh_gauss_bwd(
    a: usize,
    out: &[f32],
    eps: &[f32],
    res: &[f32],
    dres: &[f32],
    dout: &mut [f32],
    ls_min: f32,
    ls_max: f32,
) {
    assert_eq!(out.len(), dout.len(), "tanh-gauss: gradient length");
    tanh_gauss_bwd_mv(a, out, eps, res, dres, dout, ls_min, ls_max);
}

// ---------------------------------------------------------------------------------------------
// Optimiser and target updates.

/// Hyper-parameters of one Adam step on one tensor (bias corrections precomputed).
#[derive(Clone, Copy, Debug)]
pub struct AdamStep {
    pub lr: f32,
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
    /// L2 added to the gradient (PyTorch `Adam(weight_decay=..)`).
    pub weight_decay: f32,
    /// Decoupled decay (AdamW): `p -= lr * decay * p`.
    pub decoupled_decay: f32,
    /// `1 - beta1^t`.
    pub bc1: f32,
    /// `1 - beta2^t`.
    pub bc2: f32,
}

#[inline(always)]
fn adam_body(s: AdamStep, p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32]) {
    let step = s.lr / s.bc1;
    let inv_sqrt_bc2 = 1.0 / s.bc2.sqrt();
    for (((pi, gi), mi), vi) in p.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
        let gr = gi + s.weight_decay * *pi;
        let mn = s.beta1 * *mi + (1.0 - s.beta1) * gr;
        let vn = s.beta2 * *vi + (1.0 - s.beta2) * gr * gr;
        *mi = mn;
        *vi = vn;
        let denom = vn.sqrt() * inv_sqrt_bc2 + s.eps;
        *pi = *pi * (1.0 - s.lr * s.decoupled_decay) - step * mn / denom;
    }
}
multiversion!(adam_mv, adam_body, (s: AdamStep, p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32]));

/// One Adam step in place over a flat tensor; splits across threads for large tensors.
pub fn adam(s: AdamStep, p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32]) {
    let len = p.len();
    assert!(
        g.len() == len && m.len() == len && v.len() == len,
        "adam: lengths differ"
    );
    const CHUNK: usize = 1 << 15;
    if len < 2 * CHUNK || rayon::current_num_threads() == 1 {
        adam_mv(s, p, g, m, v);
        return;
    }
    use rayon::prelude::*;
    p.par_chunks_mut(CHUNK)
        .zip(g.par_chunks(CHUNK))
        .zip(m.par_chunks_mut(CHUNK))
        .zip(v.par_chunks_mut(CHUNK))
        .for_each(|(((p, g), m), v)| adam_mv(s, p, g, m, v));
}

/// `target = (1 - tau) * target + tau * source`.
pub fn polyak(tau: f32, target: &mut [f32], source: &[f32]) {
    assert_eq!(target.len(), source.len(), "polyak: lengths differ");
    for (t, s) in target.iter_mut().zip(source) {
        *t += tau * (s - *t);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_exp_matches_std() {
        let mut worst = 0f32;
        let mut x = -80.0f32;
        while x < 80.0 {
            let rel = ((fast_exp(x) - x.exp()) / x.exp()).abs();
            worst = worst.max(rel);
            x += 0.0137;
        }
        assert!(worst < 5e-7, "worst relative error {worst}");
        assert!(fast_exp(-1000.0) >= 0.0 && fast_exp(-1000.0) < 1e-37);
        assert!(fast_exp(1000.0).is_finite());
    }

    #[test]
    fn tanh_and_sigmoid_match_std() {
        let mut x = -30.0f32;
        while x < 30.0 {
            assert!((tanh_fast(x) - x.tanh()).abs() < 3e-7, "tanh({x})");
            let s = 1.0 / (1.0 + (-x).exp());
            assert!((sigmoid(x) - s).abs() < 3e-7, "sigmoid({x})");
            x += 0.0173;
        }
    }

    /// The vectorised bounds give the scalar rule's bits and leave the means alone (18 dims: one
    /// full AVX-512 vector and a scalar tail per row); the bounded values lie above lo and at
    /// most softplus(lo − hi) above hi.
    #[test]
    fn bounded_logvar_rows_match_the_scalar_rule() {
        let d = 18;
        let lo: Vec<f32> = (0..d).map(|j| -10.0 + 0.1 * j as f32).collect();
        let hi: Vec<f32> = (0..d).map(|j| 0.5 - 0.05 * j as f32).collect();
        let rows = 7;
        let raw: Vec<f32> = (0..rows * 2 * d)
            .map(|i| ((i * 37 % 101) as f32 - 50.0) * 0.4)
            .collect();
        let mut out = raw.clone();
        bound_logvar_rows(&mut out, &lo, &hi);
        // The `[rows, D]` form gives the same bits as the log-variance halves.
        let mut halves: Vec<f32> = raw.chunks(2 * d).flat_map(|r| r[d..].to_vec()).collect();
        bound_logvar(&mut halves, &lo, &hi);
        for (r, (h, row)) in halves.chunks(d).zip(out.chunks(2 * d)).enumerate() {
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(h), bits(&row[d..]), "row {r}: [rows, D] form");
        }
        for (r, (row, raw_row)) in out.chunks(2 * d).zip(raw.chunks(2 * d)).enumerate() {
            assert_eq!(row[..d], raw_row[..d], "row {r}: the means changed");
            for j in 0..d {
                let scalar =
                    lo[j] + fast_softplus(hi[j] - fast_softplus(hi[j] - raw_row[d + j]) - lo[j]);
                assert_eq!(row[d + j].to_bits(), scalar.to_bits(), "row {r}, dim {j}");
                let above_hi = (lo[j] - hi[j]).exp().ln_1p() + 1e-6;
                assert!(
                    row[d + j] > lo[j] && row[d + j] <= hi[j] + above_hi,
                    "row {r}, dim {j}: {}",
                    row[d + j]
                );
            }
        }
    }
}
