//! Box spaces: per-dimension closed intervals, as Gymnasium's `spaces.Box`.

/// A box `[low_i, high_i]` per dimension. Bounds may be infinite (observation spaces).
#[derive(Debug, Clone, PartialEq)]
pub struct BoxSpace {
    pub low: Vec<f64>,
    pub high: Vec<f64>,
}

impl BoxSpace {
    /// A box from explicit bounds; `low` and `high` must have the same length.
    pub fn new(low: Vec<f64>, high: Vec<f64>) -> Self {
        assert_eq!(low.len(), high.len(), "BoxSpace bounds differ in length");
        Self { low, high }
    }

    /// The same interval `[low, high]` in each of `dim` dimensions.
    pub fn uniform(dim: usize, low: f64, high: f64) -> Self {
        Self::new(vec![low; dim], vec![high; dim])
    }

    /// The unbounded box of `dim` dimensions.
    pub fn unbounded(dim: usize) -> Self {
        Self::uniform(dim, f64::NEG_INFINITY, f64::INFINITY)
    }

    pub fn dim(&self) -> usize {
        self.low.len()
    }

    /// Whether every bound is finite (an action space must be, for planners and random policies).
    pub fn is_bounded(&self) -> bool {
        self.low.iter().chain(&self.high).all(|v| v.is_finite())
    }

    pub fn contains(&self, x: &[f64]) -> bool {
        x.len() == self.dim()
            && x.iter()
                .zip(self.low.iter().zip(&self.high))
                .all(|(v, (lo, hi))| *v >= *lo && *v <= *hi)
    }

    /// The bounds as `(low, high)` in f32, the precision the networks and planners work in.
    pub fn bounds_f32(&self) -> (Vec<f32>, Vec<f32>) {
        let to_f32 = |v: &[f64]| v.iter().map(|x| *x as f32).collect();
        (to_f32(&self.low), to_f32(&self.high))
    }

    /// Clips `x` into the box in place.
    pub fn clip(&self, x: &mut [f32]) {
        for (v, (lo, hi)) in x.iter_mut().zip(self.low.iter().zip(&self.high)) {
            *v = v.clamp(*lo as f32, *hi as f32);
        }
    }
}
