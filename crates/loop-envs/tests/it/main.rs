//! The integration tests of this crate, as one test binary (one link, one process start);
//! the allocation-counting tests keep binaries of their own, since each installs a global
//! allocator. Shared helpers are in `common`.

mod common;

mod adroit_pen;
mod api;
mod claw;
mod drift;
mod mujoco_parity;
mod mujoco_reset;
mod mujoco_termination;
mod native_parity;
mod render;
mod safety;
mod swimmer_fixed;
