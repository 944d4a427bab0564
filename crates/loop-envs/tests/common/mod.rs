//! Helpers shared by the parity tests.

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
