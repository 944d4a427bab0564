//! The probabilistic dynamics ensemble of LOOP (spec §2.3) and its trainer.
//!
//! - [`DynamicsModel`]: `E` MLPs (SiLU, or ReLU by `model.activation`; one batched GEMM per
//!   layer over `[members, rows, features]`) from standardised `[s, a]` to the mean and the
//!   bounded log-variance of `[Δs, r]`, with the elite members and the prediction API for planners
//!   ([`DynamicsModel::step`], [`DynamicsModel::step_mean`]).
//! - [`DynamicsModel::fit`] (in `trainer.rs`): the whole buffer, a fresh random hold-out, a shuffle
//!   per member, early stopping on the hold-out MSE, warm start, restore-best, elites.
//! - [`ModelDynamics`] (in `planning.rs`): the model as the planner's `plan::Dynamics`.
//! - [`cli`]: `loop-rl model fit` and `loop-rl model eval`.

pub mod cli;
pub mod ensemble;
pub mod imagine;
pub mod planning;
pub mod trainer;

pub use ensemble::{DynamicsModel, Members, PredictWorkspace};
pub use imagine::{Assign, ImagineScratch, PenalisedScratch, imagined_step, penalised_step};
pub use planning::ModelDynamics;
pub use trainer::{EpochProgress, FitReport, FitStop};
