//! [`Value`] and [`Actor`] for loop-nn's [`TwinQ`] and [`TanhGaussian`], on the allocation-free
//! slice inference path. The workspaces are owned by the caller (the agent keeps one of each and
//! reuses it every step); the adapters borrow the networks and the workspace for one call.

use super::{Actor, Value};
use crate::config::TerminalQ;
use crate::error::{Error, Result};
use candle_core::{Layout, Storage};

/// A read lock on a variable's storage, as `Tensor::storage_and_layout` returns it.
type StorageRef<'a> = std::sync::RwLockReadGuard<'a, Storage>;
use loop_nn::actor::{LOG_STD_MAX, LOG_STD_MIN};
use loop_nn::kernels::{Dims, linear_fwd};
use loop_nn::{EnsembleMlp, InferenceWorkspace, TanhGaussian, TwinQ};
use rand::RngCore;
use rand_distr::{Distribution, StandardNormal};

fn grow(v: &mut Vec<f32>, n: usize) {
    if v.len() < n {
        v.resize(n, 0.0);
    }
}

/// Scratch of [`CriticValue`]: the `[obs, action]` rows, the `[2, rows]` outputs, the layers.
#[derive(Debug, Default)]
pub struct CriticWorkspace {
    x: Vec<f32>,
    out: Vec<f32>,
    infer: InferenceWorkspace,
    /// Ping-pong hidden activations of the Q1-only path.
    h: [Vec<f32>; 2],
}

/// The twin critics as the terminal value: Q1, min(Q1, Q2) or their mean.
pub struct CriticValue<'a> {
    pub net: &'a TwinQ,
    pub ws: &'a mut CriticWorkspace,
}

impl Value for CriticValue<'_> {
    fn q(
        &mut self,
        obs: &[f32],
        actions: &[f32],
        rows: usize,
        which: TerminalQ,
        out: &mut [f32],
    ) -> Result<()> {
        let net = self.net.q_net();
        let d = net.in_dim();
        if rows == 0 || !obs.len().is_multiple_of(rows) || !actions.len().is_multiple_of(rows) {
            return Err(Error::Input("critic: rows do not divide the inputs".into()));
        }
        let (o, a) = (obs.len() / rows, actions.len() / rows);
        if o + a != d || out.len() != rows {
            return Err(Error::Input(format!(
                "critic: input {o}+{a} features (want {d}), out {} (want {rows})",
                out.len()
            )));
        }
        let ws = &mut *self.ws;
        grow(&mut ws.x, rows * d);
        grow(&mut ws.out, 2 * rows);
        let x = &mut ws.x[..rows * d];
        for ((x, s), u) in x
            .chunks_exact_mut(d)
            .zip(obs.chunks_exact(o))
            .zip(actions.chunks_exact(a))
        {
            x[..o].copy_from_slice(s);
            x[o..].copy_from_slice(u);
        }
        if which == TerminalQ::Q1 {
            // Only the first critic: half the work of evaluating both.
            return first_member_forward(net, &ws.x[..rows * d], rows, &mut ws.h, out);
        }
        net.infer(
            &ws.x[..rows * d],
            rows,
            true,
            &mut ws.out[..2 * rows],
            &mut ws.infer,
        )
        .map_err(Error::PlannerNetwork)?;
        let (q1, q2) = ws.out[..2 * rows].split_at(rows);
        match which {
            TerminalQ::Q1 => out.copy_from_slice(q1),
            TerminalQ::Min => {
                for ((y, a), b) in out.iter_mut().zip(q1).zip(q2) {
                    *y = a.min(*b);
                }
            }
            TerminalQ::Mean => {
                for ((y, a), b) in out.iter_mut().zip(q1).zip(q2) {
                    *y = 0.5 * (a + b);
                }
            }
        }
        Ok(())
    }
}

/// Scratch of [`DeterministicActor`].
#[derive(Debug, Default)]
pub struct ActorWorkspace {
    out: Vec<f32>,
    infer: InferenceWorkspace,
}

/// The actor's deterministic action `low + (tanh(mean) + 1)·(high − low)/2`, and samples of its
/// tanh-Gaussian policy ([`Actor::sample`]).
pub struct DeterministicActor<'a> {
    pub net: &'a TanhGaussian,
    pub low: &'a [f32],
    pub high: &'a [f32],
    pub ws: &'a mut ActorWorkspace,
}

impl DeterministicActor<'_> {
    /// The network's raw outputs `[rows, 2A]` (mean, log-std) into `ws.out`, after checking
    /// the shapes (`out_len`: the caller's `[rows, A]` buffer).
    fn raw_outputs(&mut self, obs: &[f32], rows: usize, out_len: usize) -> Result<()> {
        let a = self.net.act_dim();
        let o = self.net.obs_dim();
        if obs.len() != rows * o || out_len != rows * a || self.low.len() != a {
            return Err(Error::Input(format!(
                "actor: obs {} (want {}), out {} (want {}), bounds {} (want {a})",
                obs.len(),
                rows * o,
                out_len,
                rows * a,
                self.low.len()
            )));
        }
        let ws = &mut *self.ws;
        grow(&mut ws.out, rows * 2 * a);
        self.net
            .net()
            .infer(obs, rows, &mut ws.out[..rows * 2 * a], &mut ws.infer)
            .map_err(Error::PlannerNetwork)?;
        Ok(())
    }
}

impl Actor for DeterministicActor<'_> {
    fn act(&mut self, obs: &[f32], rows: usize, out: &mut [f32]) -> Result<()> {
        let a = self.net.act_dim();
        self.raw_outputs(obs, rows, out.len())?;
        for (y, raw) in out.chunks_exact_mut(a).zip(self.ws.out.chunks_exact(2 * a)) {
            for (((y, m), lo), hi) in y.iter_mut().zip(&raw[..a]).zip(self.low).zip(self.high) {
                *y = 0.5 * (hi + lo) + 0.5 * (hi - lo) * m.tanh();
            }
        }
        Ok(())
    }

    /// `low + (tanh(mean + std·z) + 1)·(high − low)/2`, z ~ N(0, 1), log-std clamped to
    /// [LOG_STD_MIN, LOG_STD_MAX] as in [`TanhGaussian`]'s own sampling.
    fn sample(
        &mut self,
        obs: &[f32],
        rows: usize,
        rng: &mut dyn RngCore,
        out: &mut [f32],
    ) -> Result<()> {
        let a = self.net.act_dim();
        self.raw_outputs(obs, rows, out.len())?;
        for (y, raw) in out.chunks_exact_mut(a).zip(self.ws.out.chunks_exact(2 * a)) {
            for j in 0..a {
                let log_std = raw[a + j].clamp(LOG_STD_MIN, LOG_STD_MAX);
                let z: f32 = StandardNormal.sample(&mut *rng);
                let (lo, hi) = (self.low[j], self.high[j]);
                y[j] = 0.5 * (hi + lo) + 0.5 * (hi - lo) * (raw[j] + log_std.exp() * z).tanh();
            }
        }
        Ok(())
    }
}

/// The most layers [`first_member_forward`] reads in place.
const MAX_LAYERS: usize = 16;

/// Member 0 of `net` on shared rows `x` `[rows, in]` → `out` `[rows]` (a one-output network),
/// with the fused kernels reading that member's weights in place: no copy, no allocation once
/// `h` has grown.
fn first_member_forward(
    net: &EnsembleMlp,
    x: &[f32],
    rows: usize,
    h: &mut [Vec<f32>; 2],
    out: &mut [f32],
) -> Result<()> {
    let layers = net.num_layers();
    let widths = net.widths();
    if layers > MAX_LAYERS || widths[layers] != 1 {
        return Err(Error::Input(format!(
            "critic: the Q1 path takes up to {MAX_LAYERS} layers and one output, got widths {widths:?}"
        )));
    }
    let hidden = widths[1..layers].iter().copied().max().unwrap_or(0);
    for v in h.iter_mut() {
        grow(v, rows * hidden);
    }
    // Read locks on every weight and bias for the whole forward (no allocation: fixed arrays).
    let guards_w: [Option<(StorageRef<'_>, &Layout)>; MAX_LAYERS] =
        std::array::from_fn(|i| (i < layers).then(|| net.weights()[i].storage_and_layout()));
    let guards_b: [Option<(StorageRef<'_>, &Layout)>; MAX_LAYERS] =
        std::array::from_fn(|i| (i < layers).then(|| net.biases()[i].storage_and_layout()));
    let [h0, h1] = h;
    let (mut src, mut dst): (&mut Vec<f32>, &mut Vec<f32>) = (h0, h1);
    for i in 0..layers {
        let (k, m) = (widths[i], widths[i + 1]);
        let w = member0(guards_w[i].as_ref(), k * m)?;
        let b = member0(guards_b[i].as_ref(), m)?;
        let d = Dims {
            e: 1,
            n: rows,
            k,
            m,
            shared: true,
        };
        let input: &[f32] = if i == 0 { x } else { &src[..rows * k] };
        if i + 1 == layers {
            linear_fwd(d, net.activation(i), input, w, b, out, None);
        } else {
            linear_fwd(
                d,
                net.activation(i),
                input,
                w,
                b,
                &mut dst[..rows * m],
                None,
            );
            std::mem::swap(&mut src, &mut dst);
        }
    }
    Ok(())
}

/// The first `len` floats of a contiguous f32 CPU variable (member 0 of `[E, ...]`).
fn member0<'g>(guard: Option<&'g (StorageRef<'_>, &Layout)>, len: usize) -> Result<&'g [f32]> {
    let bad = |what: &str| Error::Input(format!("critic: Q1 path needs {what}"));
    let (guard, layout) = guard.ok_or_else(|| bad("a storage guard"))?;
    let (start, end) = layout
        .contiguous_offsets()
        .ok_or_else(|| bad("contiguous weights"))?;
    match &**guard {
        Storage::Cpu(cpu) => {
            let all = cpu.as_slice::<f32>().map_err(|_| bad("f32 weights"))?;
            if end - start < len {
                return Err(bad("a weight of the expected size"));
            }
            Ok(&all[start..start + len])
        }
        _ => Err(bad("CPU weights")),
    }
}
