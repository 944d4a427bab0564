//! Tasks written natively in Rust, following Gymnasium 1.4.0's equations exactly.

pub mod mountain_car;
pub mod pendulum;

pub use mountain_car::MountainCarContinuous;
pub use pendulum::Pendulum;
