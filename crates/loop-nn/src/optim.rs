//! Adam with per-group weight decay, and polyak target updates.

use crate::ops::with_slice;
use crate::{Error, Result, use_fused};
use candle_core::backprop::GradStore;
use candle_core::{CpuStorage, InplaceOp1, InplaceOp2, Layout, Tensor, Var, bail};
use std::cell::RefCell;

// Adam::save / Adam::load (checkpoints), kept apart from the update arithmetic.
#[path = "optim_state.rs"]
mod state;

/// Adam's hyper-parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdamConfig {
    pub lr: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    /// Decoupled decay (AdamW) instead of PyTorch `Adam`'s L2-on-the-gradient decay.
    pub decoupled: bool,
}

impl Default for AdamConfig {
    fn default() -> Self {
        Self {
            lr: 1e-3,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            decoupled: false,
        }
    }
}

impl AdamConfig {
    pub fn with_lr(lr: f64) -> Self {
        Self {
            lr,
            ..Self::default()
        }
    }
}

/// Variables that share a weight decay.
#[derive(Clone, Debug)]
pub struct ParamGroup {
    pub vars: Vec<Var>,
    pub weight_decay: f64,
}

impl ParamGroup {
    pub fn new(vars: Vec<Var>, weight_decay: f64) -> Self {
        Self { vars, weight_decay }
    }
}

enum Moments {
    /// CPU f32: moments as plain vectors, updated with the parameter in one fused pass.
    Cpu { m: Vec<f32>, v: Vec<f32> },
    /// Anywhere else: candle tensors.
    Tensor { m: Tensor, v: Tensor },
}

struct Slot {
    var: Var,
    decay: f64,
    state: Option<Moments>,
}

/// Adam (PyTorch semantics: bias-corrected moments, `eps` added to the corrected root;
/// `weight_decay` adds `decay * p` to the gradient unless `decoupled`). Variables without a
/// gradient in a step are left untouched and their moments do not advance.
pub struct Adam {
    cfg: AdamConfig,
    slots: Vec<Slot>,
    steps: u64,
}

impl Adam {
    pub fn new(groups: Vec<ParamGroup>, cfg: AdamConfig) -> Result<Self> {
        let mut slots: Vec<Slot> = Vec::new();
        for g in groups {
            if g.weight_decay.is_nan() || g.weight_decay < 0.0 {
                return Err(Error::Config(format!(
                    "weight decay must be >= 0, got {}",
                    g.weight_decay
                )));
            }
            for var in g.vars {
                if slots.iter().any(|s| s.var.id() == var.id()) {
                    return Err(Error::Config(
                        "a variable appears in two parameter groups".into(),
                    ));
                }
                slots.push(Slot {
                    var,
                    decay: g.weight_decay,
                    state: None,
                });
            }
        }
        Ok(Self {
            cfg,
            slots,
            steps: 0,
        })
    }

    /// One group without weight decay.
    pub fn plain(vars: Vec<Var>, cfg: AdamConfig) -> Result<Self> {
        Self::new(vec![ParamGroup::new(vars, 0.0)], cfg)
    }

    pub fn config(&self) -> &AdamConfig {
        &self.cfg
    }
    pub fn set_lr(&mut self, lr: f64) {
        self.cfg.lr = lr;
    }
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// `loss.backward()` then [`Adam::step`].
    pub fn backward_step(&mut self, loss: &Tensor) -> Result<()> {
        let grads = loss.backward()?;
        self.step(&grads)
    }

    /// One step with the gradients in `grads`.
    pub fn step(&mut self, grads: &GradStore) -> Result<()> {
        self.steps += 1;
        let t = self.steps as i32;
        let c = self.cfg;
        for slot in &mut self.slots {
            let Some(g) = grads.get(slot.var.as_tensor()) else {
                continue;
            };
            let fused = use_fused(slot.var.as_tensor())
                && !matches!(slot.state, Some(Moments::Tensor { .. }));
            if fused {
                let g = g.contiguous()?;
                with_slice(&g, "gradient", |gs| update_fused(slot, c, t, gs))??;
            } else {
                update_generic(slot, c, t, g)?;
            }
        }
        Ok(())
    }

    /// One step with gradients given as plain slices, `(variable, gradient)` in any order, for
    /// callers that compute gradients without autograd (e.g. [`crate::EnsembleFitStep`]). The
    /// same arithmetic as [`Adam::step`] on the fused path; CPU f32 variables only. Variables of
    /// this optimiser that are not listed are left untouched.
    pub fn step_slices(&mut self, grads: &[(&Var, &[f32])]) -> Result<()> {
        for (var, g) in grads {
            if !use_fused(var.as_tensor()) {
                return Err(Error::Config(
                    "Adam::step_slices needs CPU f32 variables (use Adam::step elsewhere)".into(),
                ));
            }
            if g.len() != var.elem_count() {
                return Err(Error::Config(format!(
                    "Adam::step_slices: a gradient of {} values for a variable of shape {:?}",
                    g.len(),
                    var.dims()
                )));
            }
        }
        self.steps += 1;
        let t = self.steps as i32;
        let c = self.cfg;
        for slot in &mut self.slots {
            let Some((_, g)) = grads.iter().find(|(v, _)| v.id() == slot.var.id()) else {
                continue;
            };
            if matches!(slot.state, Some(Moments::Tensor { .. })) {
                return Err(Error::Config(
                    "Adam: a variable moved between the fused and the generic path".into(),
                ));
            }
            update_fused(slot, c, t, g)?;
        }
        Ok(())
    }
}

/// `(L2 decay added to the gradient, decoupled decay)` of a slot.
fn decays(c: AdamConfig, slot: &Slot) -> (f64, f64) {
    if c.decoupled {
        (0.0, slot.decay)
    } else {
        (slot.decay, 0.0)
    }
}

/// Step `t` of one CPU f32 slot with gradient `g`: moments as plain vectors, one fused pass.
fn update_fused(slot: &mut Slot, c: AdamConfig, t: i32, g: &[f32]) -> Result<()> {
    let (wd, dwd) = decays(c, slot);
    let n = slot.var.elem_count();
    let Moments::Cpu { m, v } = slot.state.get_or_insert_with(|| Moments::Cpu {
        m: vec![0.0; n],
        v: vec![0.0; n],
    }) else {
        unreachable!("the callers route tensor moments to update_generic")
    };
    let step = crate::kernels::AdamStep {
        lr: c.lr as f32,
        beta1: c.beta1 as f32,
        beta2: c.beta2 as f32,
        eps: c.eps as f32,
        weight_decay: wd as f32,
        decoupled_decay: dwd as f32,
        bc1: (1.0 - c.beta1.powi(t)) as f32,
        bc2: (1.0 - c.beta2.powi(t)) as f32,
    };
    slot.var.as_tensor().inplace_op1(&AdamOp {
        step,
        g,
        m: RefCell::new(m),
        v: RefCell::new(v),
    })?;
    Ok(())
}

/// Step `t` of one slot with candle's generic ops (CUDA, other dtypes).
fn update_generic(slot: &mut Slot, c: AdamConfig, t: i32, g: &Tensor) -> Result<()> {
    let (wd, dwd) = decays(c, slot);
    let bc1 = 1.0 - c.beta1.powi(t);
    let bc2 = 1.0 - c.beta2.powi(t);
    let p = slot.var.as_tensor();
    let state = slot.state.get_or_insert_with(|| Moments::Tensor {
        m: p.zeros_like().expect("zeros"),
        v: p.zeros_like().expect("zeros"),
    });
    let Moments::Tensor { m, v } = state else {
        return Err(Error::Config(
            "Adam: a variable moved between the fused and the generic path".into(),
        ));
    };
    let p = p.detach();
    let g = if wd > 0.0 {
        (g + (&p * wd)?)?
    } else {
        g.clone()
    };
    let m_new = ((&*m * c.beta1)? + (&g * (1.0 - c.beta1))?)?;
    let v_new = ((&*v * c.beta2)? + (g.sqr()? * (1.0 - c.beta2))?)?;
    let denom = ((v_new.sqrt()? / bc2.sqrt())? + c.eps)?;
    let upd = ((&m_new / denom)? * (c.lr / bc1))?;
    let p_dec = if dwd > 0.0 {
        (&p * (1.0 - c.lr * dwd))?
    } else {
        p
    };
    slot.var.set(&(p_dec - upd)?)?;
    *m = m_new;
    *v = v_new;
    Ok(())
}

struct AdamOp<'a> {
    step: crate::kernels::AdamStep,
    g: &'a [f32],
    m: RefCell<&'a mut Vec<f32>>,
    v: RefCell<&'a mut Vec<f32>>,
}

impl InplaceOp1 for AdamOp<'_> {
    fn name(&self) -> &'static str {
        "loop-nn-adam"
    }
    fn cpu_fwd(&self, storage: &mut CpuStorage, layout: &Layout) -> candle_core::Result<()> {
        let CpuStorage::F32(p) = storage else {
            bail!("adam: parameter is not f32")
        };
        let Some((a, b)) = layout.contiguous_offsets() else {
            bail!("adam: parameter is not contiguous")
        };
        let mut m = self.m.borrow_mut();
        let mut v = self.v.borrow_mut();
        crate::kernels::adam(
            self.step,
            &mut p[a..b],
            self.g,
            m.as_mut_slice(),
            v.as_mut_slice(),
        );
        Ok(())
    }
}

struct PolyakOp {
    tau: f32,
}

impl InplaceOp2 for PolyakOp {
    fn name(&self) -> &'static str {
        "loop-nn-polyak"
    }
    fn cpu_fwd(
        &self,
        dst: &mut CpuStorage,
        dl: &Layout,
        src: &CpuStorage,
        sl: &Layout,
    ) -> candle_core::Result<()> {
        let (CpuStorage::F32(t), CpuStorage::F32(s)) = (dst, src) else {
            bail!("polyak: not f32")
        };
        let (Some((a, b)), Some((c, d))) = (dl.contiguous_offsets(), sl.contiguous_offsets())
        else {
            bail!("polyak: not contiguous")
        };
        crate::kernels::polyak(self.tau, &mut t[a..b], &s[c..d]);
        Ok(())
    }
}

/// Scales the gradients of `vars` in `grads` so that their joint L2 norm is at most `max_norm`,
/// with PyTorch's `clip_grad_norm_` rule: every gradient times `max_norm / (norm + 1e-6)` when
/// that factor is below 1. Variables without a gradient are skipped. Returns the norm before
/// clipping.
pub fn clip_grad_norm(grads: &mut GradStore, vars: &[Var], max_norm: f64) -> Result<f64> {
    if !(max_norm.is_finite() && max_norm > 0.0) {
        return Err(Error::Config(format!(
            "max gradient norm must be a positive number, got {max_norm}"
        )));
    }
    let mut sq = 0.0f64;
    for var in vars {
        if let Some(g) = grads.get(var.as_tensor()) {
            sq += g
                .to_dtype(candle_core::DType::F64)?
                .sqr()?
                .sum_all()?
                .to_scalar::<f64>()?;
        }
    }
    let norm = sq.sqrt();
    let factor = max_norm / (norm + 1e-6);
    if factor < 1.0 {
        for var in vars {
            if let Some(g) = grads.get(var.as_tensor()) {
                let scaled = (g * factor)?;
                grads.insert(var.as_tensor(), scaled);
            }
        }
    }
    Ok(norm)
}

/// `target <- (1 - tau) target + tau source`, in place.
pub fn polyak_update(target: &Var, source: &Var, tau: f64) -> Result<()> {
    if target.dims() != source.dims() {
        return Err(Error::Config(format!(
            "polyak: target {:?} and source {:?} differ",
            target.dims(),
            source.dims()
        )));
    }
    if use_fused(target.as_tensor()) {
        target
            .as_tensor()
            .inplace_op2(source.as_tensor(), &PolyakOp { tau: tau as f32 })?;
    } else {
        let t = target.as_detached_tensor();
        let s = source.as_detached_tensor();
        target.set(&((&t * (1.0 - tau))? + (&s * tau)?)?)?;
    }
    Ok(())
}
