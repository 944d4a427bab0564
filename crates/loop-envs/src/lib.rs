//! Environments for loop-rl: the [`Env`] trait (Gymnasium semantics, `terminated` and `truncated`
//! apart), box spaces, the [`TimeLimit`] and [`ActionRepeat`] wrappers, batched termination and
//! cost functions on observations ([`TaskFns`]) for planners, native tasks, and a registry
//! ([`registry::make`]).

pub mod env;
#[cfg(feature = "mujoco")]
pub mod mujoco;
pub mod native;
pub mod registry;
#[cfg(feature = "render")]
pub mod render;
pub mod space;
pub mod wrappers;

pub use env::{Env, EnvError, EnvSpec, NeverTerminal, Step, TaskFns, check_state};
pub use registry::{make, make_raw};
pub use space::BoxSpace;
pub use wrappers::{ActionRepeat, TimeLimit};
