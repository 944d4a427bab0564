//! [`Value`] and [`Actor`] for loop-nn's [`TwinQ`] and [`TanhGaussian`], on the allocation-free
//! slice inference path. The workspaces are owned by the caller (the agent keeps one of each and
//! reuses it every step); the adapters borrow the networks and the workspace for one call.

use super::{Actor, Value};
use crate::config::TerminalQ;
use crate::error::{Error, Result};
use loop_nn::{InferenceWorkspace, TanhGaussian, TwinQ};

fn nn(e: loop_nn::Error) -> Error {
    Error::Input(format!("planner networks: {e}"))
}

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
        for ((x, s), u) in ws.x[..rows * d]
            .chunks_exact_mut(d)
            .zip(obs.chunks_exact(o))
            .zip(actions.chunks_exact(a))
        {
            x[..o].copy_from_slice(s);
            x[o..].copy_from_slice(u);
        }
        net.infer(
            &ws.x[..rows * d],
            rows,
            true,
            &mut ws.out[..2 * rows],
            &mut ws.infer,
        )
        .map_err(nn)?;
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

/// The actor's deterministic action `low + (tanh(mean) + 1)·(high − low)/2`.
pub struct DeterministicActor<'a> {
    pub net: &'a TanhGaussian,
    pub low: &'a [f32],
    pub high: &'a [f32],
    pub ws: &'a mut ActorWorkspace,
}

impl Actor for DeterministicActor<'_> {
    fn act(&mut self, obs: &[f32], rows: usize, out: &mut [f32]) -> Result<()> {
        let a = self.net.act_dim();
        let o = self.net.obs_dim();
        if obs.len() != rows * o || out.len() != rows * a || self.low.len() != a {
            return Err(Error::Input(format!(
                "actor: obs {} (want {}), out {} (want {}), bounds {} (want {a})",
                obs.len(),
                rows * o,
                out.len(),
                rows * a,
                self.low.len()
            )));
        }
        let ws = &mut *self.ws;
        grow(&mut ws.out, rows * 2 * a);
        self.net
            .net()
            .infer(obs, rows, &mut ws.out[..rows * 2 * a], &mut ws.infer)
            .map_err(nn)?;
        for (y, raw) in out.chunks_exact_mut(a).zip(ws.out.chunks_exact(2 * a)) {
            for (((y, m), lo), hi) in y.iter_mut().zip(&raw[..a]).zip(self.low).zip(self.high) {
                *y = 0.5 * (hi + lo) + 0.5 * (hi - lo) * m.tanh();
            }
        }
        Ok(())
    }
}
