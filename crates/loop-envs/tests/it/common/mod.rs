//! Helpers shared by the parity tests.
// Each test binary compiles this module and uses a part of it.
#![allow(dead_code)]

use std::path::PathBuf;

use ndarray_npy::{ReadNpyExt, read_npy};

/// One case's `.npy` files under `testdata/<set>/<case>/`, as the reference scripts write them.
pub struct Fixtures(PathBuf);

impl Fixtures {
    pub fn new(set: &str, case: &str) -> Self {
        Self(
            PathBuf::from(env!("CARGO_MANIFEST_DIR"))
                .join("testdata")
                .join(set)
                .join(case),
        )
    }

    /// `<name>.npy`, panicking with its path when it cannot be read.
    pub fn load<T: ReadNpyExt>(&self, name: &str) -> T {
        let path = self.0.join(format!("{name}.npy"));
        read_npy(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
    }
}

/// Asserts that `ours` has the same bits as `theirs` (the reference named `reference`) at every
/// element, naming the first that differs.
pub fn assert_bits(ours: &[f64], theirs: &[f64], reference: &str, what: &str) {
    assert_eq!(ours.len(), theirs.len(), "{what}: length");
    if let Some(i) = (0..ours.len()).find(|&i| ours[i].to_bits() != theirs[i].to_bits()) {
        panic!(
            "{what}: element {i} is {:e}, {reference} has {:e} (difference {:e})",
            ours[i],
            theirs[i],
            ours[i] - theirs[i]
        );
    }
}
