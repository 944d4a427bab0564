//! The integration tests of this crate, as one test binary (one link, one process start);
//! the allocation-counting tests keep binaries of their own, since each installs a global
//! allocator. Shared helpers are in `common`.

mod common;

mod agreement;
mod checkpoint;
mod gradcheck;
mod heads;
mod optim;
