//! Networks for loop-rl on candle (see issue "Networks on candle").
//!
//! Building blocks only: [`Mlp`], [`EnsembleMlp`] (weights `[E, in, out]`, one batched matmul
//! per layer), the [`TanhGaussian`] actor head, the on-policy [`DiagGaussian`] actor, [`TwinQ`]
//! critics with polyak-averaged targets, [`Adam`] with per-group weight decay and
//! [`clip_grad_norm`], the ensemble's [`LogVarBounds`] and Gaussian NLL, and safetensors
//! checkpoints through [`Params`].
//!
//! On a CPU device with f32 tensors, the layers run fused kernels (linear + bias + activation in
//! one pass, forward and backward, registered as candle custom ops so autograd works); anywhere
//! else they run candle's generic ops. A user never picks a kernel; tests and benchmarks can force
//! the generic path on the current thread with [`force_generic`].

pub mod actor;
pub mod critic;
pub mod ensemble;
pub mod fit_step;
pub mod gaussian;
pub mod kernels;
pub mod layers;
pub mod loss;
pub mod mlp;
pub mod ops;
pub mod optim;
pub mod params;

pub use actor::{PolicySample, TanhGaussian};
pub use candle_core::{DType, Device, Tensor, Var};
pub use critic::TwinQ;
pub use ensemble::EnsembleMlp;
pub use fit_step::{EnsembleFitStep, FitPath};
pub use gaussian::DiagGaussian;
pub use layers::{InferenceWorkspace, LayerStack};
pub use loss::{LogVarBounds, gaussian_nll};
pub use mlp::Mlp;
pub use optim::{Adam, AdamConfig, ParamGroup, clip_grad_norm};
pub use params::{Params, init_rng};

use std::cell::Cell;

/// Errors of this crate.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
    /// A checkpoint file that cannot be read (missing, truncated, not safetensors).
    #[error("checkpoint {file}: cannot read it ({reason})")]
    Unreadable { file: String, reason: String },
    /// A checkpoint file that cannot be written (a missing directory, a full disk).
    #[error("checkpoint {file}: cannot write it ({reason})")]
    Unwritable { file: String, reason: String },
    #[error("checkpoint {file}: tensor `{name}` is missing (the file holds: {available})")]
    MissingTensor {
        file: String,
        name: String,
        available: String,
    },
    #[error(
        "checkpoint {file}: tensor `{name}` has shape {found:?}, the network expects {expected:?}"
    )]
    ShapeMismatch {
        file: String,
        name: String,
        expected: Vec<usize>,
        found: Vec<usize>,
    },
    #[error(
        "checkpoint {file}: tensor `{name}` is not a parameter of this network (expected names: {expected})"
    )]
    UnexpectedTensor {
        file: String,
        name: String,
        expected: String,
    },
    #[error(
        "checkpoint {file}: tensor `{name}` has dtype {found:?}, the network expects {expected:?}"
    )]
    DTypeMismatch {
        file: String,
        name: String,
        expected: DType,
        found: DType,
    },
    #[error("invalid configuration: {0}")]
    Config(String),
    #[error("parameter `{name}` holds a non-finite value (training diverged); not writing {file}")]
    NonFinite { file: String, name: String },
}

/// Result of this crate.
pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    /// `e`, an error reading (`write` false) or writing `file`, as an error that names the file,
    /// in one line.
    pub fn at_file(file: &std::path::Path, write: bool, e: impl std::fmt::Display) -> Self {
        let file = file.display().to_string();
        let reason = e
            .to_string()
            .split_whitespace()
            .collect::<Vec<_>>()
            .join(" ");
        if write {
            Self::Unwritable { file, reason }
        } else {
            Self::Unreadable { file, reason }
        }
    }
}

/// Hidden/output activations supported by the layers.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Activation {
    Identity,
    Relu,
    Silu,
    Tanh,
}

impl Activation {
    /// The activation with candle's generic ops.
    pub fn apply_generic(self, z: &Tensor) -> candle_core::Result<Tensor> {
        match self {
            Activation::Identity => Ok(z.clone()),
            Activation::Relu => z.relu(),
            Activation::Silu => z.silu(),
            Activation::Tanh => z.tanh(),
        }
    }
}

/// Sets up threads for the fused kernels; call it first thing in `main`.
///
/// The kernels split rows across rayon's global pool (`threads` workers, default: rayon's own
/// choice, `RAYON_NUM_THREADS` or the core count); with `threads` given, the calling thread is
/// one of them (no hand-off to a pool thread and back for every kernel it starts). candle runs large elementwise ops on a second,
/// spinning pool of its own; on a small machine the two pools fight over the cores (measured:
/// W2 41 ms vs 13 ms, W3 50 ms vs 27 ms on 2 busy cores), so unless `CANDLE_NUM_THREADS` is
/// already set this sets it to 1, which makes candle run those ops on the calling thread.
///
/// # Safety
/// It sets an environment variable: call it before any other thread exists (and before the
/// first candle op).
pub unsafe fn init_threading(threads: Option<usize>) {
    if std::env::var_os("CANDLE_NUM_THREADS").is_none() {
        // SAFETY: the caller guarantees no other thread is running.
        unsafe { std::env::set_var("CANDLE_NUM_THREADS", "1") };
    }
    if let Some(n) = threads {
        // An already built global pool is kept (that is the only possible error).
        let _ = rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .use_current_thread()
            .build_global();
    }
}

thread_local! {
    static FORCE_GENERIC: Cell<bool> = const { Cell::new(false) };
}

/// Forces candle's generic ops (instead of the fused CPU kernels) on the current thread, for
/// tests and benchmarks. Returns the previous setting.
pub fn force_generic(on: bool) -> bool {
    FORCE_GENERIC.with(|f| f.replace(on))
}

/// Whether the current thread is forced onto the generic path.
pub fn generic_forced() -> bool {
    FORCE_GENERIC.with(|f| f.get())
}

/// Whether the fused kernels serve this tensor (CPU, f32, not forced generic).
pub(crate) fn use_fused(t: &Tensor) -> bool {
    !generic_forced() && t.device().is_cpu() && t.dtype() == DType::F32
}
