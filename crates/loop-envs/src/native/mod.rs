//! Tasks written natively in Rust: Gymnasium 1.4.0's classic-control tasks (its equations exactly)
//! and the authors' RC car of the safe-RL experiments (`drift`).

pub mod drift;
pub mod mountain_car;
pub mod pendulum;
pub mod rk45;

pub use drift::{Drift, DriftObservation};
pub use mountain_car::MountainCarContinuous;
pub use pendulum::Pendulum;
