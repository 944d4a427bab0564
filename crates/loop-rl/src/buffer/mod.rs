//! Where experience lives between the environment and the learners: the sample types that flow
//! through the loop ([`Transition`], [`Transitions`], [`TransitionData`], [`Batch`]), the replay
//! buffer of the off-policy learners and the on-policy rollout with its advantage estimates.

mod replay;
mod rollout;
mod sample;

pub use replay::{Batch, ReplayBuffer};
pub use rollout::{Rollout, SegmentEnd, gae};
pub use sample::{Transition, TransitionData, Transitions};
