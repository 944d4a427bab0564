//! numpy's summation order, so that rewards match Gymnasium bit for bit.
//!
//! `np.sum` over a contiguous float array starts from the additive identity and adds the pairwise
//! sum of the elements: blocks of fewer than 8 are summed left to right; blocks of up to 128 use
//! eight interleaved partial sums combined as a balanced tree, then the remainder left to right;
//! larger blocks split in two at a multiple of 8 below the middle. The accumulator has the array's
//! own type (float32 arrays are summed in float32).

use std::ops::Add;

/// A float type numpy sums in its own precision.
pub trait NpFloat: Copy + Add<Output = Self> {
    const ZERO: Self;
}
impl NpFloat for f32 {
    const ZERO: Self = 0.0;
}
impl NpFloat for f64 {
    const ZERO: Self = 0.0;
}

fn pairwise<T: NpFloat>(x: &[T]) -> T {
    let n = x.len();
    if n < 8 {
        x.iter().fold(T::ZERO, |acc, &v| acc + v)
    } else if n <= 128 {
        let mut r = [T::ZERO; 8];
        r.copy_from_slice(&x[..8]);
        let full = n - n % 8;
        for block in x[8..full].chunks_exact(8) {
            for (acc, &v) in r.iter_mut().zip(block) {
                *acc = *acc + v;
            }
        }
        let tree = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        x[full..].iter().fold(tree, |acc, &v| acc + v)
    } else {
        let half = n / 2;
        let split = half - half % 8;
        pairwise(&x[..split]) + pairwise(&x[split..])
    }
}

/// `np.sum(x)` for a contiguous one-dimensional float array.
pub fn sum<T: NpFloat>(x: &[T]) -> T {
    T::ZERO + pairwise(x)
}

/// `np.sum` of the array whose elements `values` yields in memory order; up to 128 elements are
/// buffered on the stack, longer inputs allocate.
pub fn sum_iter<T: NpFloat>(values: impl ExactSizeIterator<Item = T>) -> T {
    const STACK: usize = 128;
    let n = values.len();
    if n <= STACK {
        let mut buf = [T::ZERO; STACK];
        for (b, v) in buf.iter_mut().zip(values) {
            *b = v;
        }
        sum(&buf[..n])
    } else {
        sum(&values.collect::<Vec<T>>())
    }
}

/// `np.sum(np.square(x))`: squares in `T`, then [`sum`].
pub fn sum_of_squares<T: NpFloat + std::ops::Mul<Output = T>>(x: &[T]) -> T {
    sum_iter(x.iter().map(|&v| v * v))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn short_sums_go_left_to_right() {
        let x = [1.0e8_f32, 1.0, -1.0e8, 1.0];
        // Left to right: (1e8 + 1) rounds to 1e8, so the 1 is lost; the last 1 survives.
        assert_eq!(sum(&x), 1.0);
    }

    #[test]
    fn sixteen_elements_use_eight_partial_sums() {
        // With 8 partial sums, element 0 and 8 share an accumulator; 1e8 + 1 + (-1e8) is lost in
        // f32 in that lane only when added in this order.
        let mut x = [0.0_f32; 16];
        x[0] = 1.0e8;
        x[8] = 1.0;
        x[1] = -1.0e8;
        let lane0 = 1.0e8_f32 + 1.0;
        let expected = (lane0 + -1.0e8) + 0.0;
        assert_eq!(sum(&x), expected);
        // A sequential sum would give (1e8 - 1e8) + 1 = 1.
        let sequential = x.iter().fold(0.0_f32, |a, &v| a + v);
        assert_ne!(sum(&x), sequential);
    }

    #[test]
    fn long_sums_split_at_a_multiple_of_eight() {
        let x: Vec<f64> = (0..300).map(|i| 1.0 / (i as f64 + 1.0)).collect();
        let half = 150 - 150 % 8;
        assert_eq!(sum(&x), pairwise(&x[..half]) + pairwise(&x[half..]));
    }
}
