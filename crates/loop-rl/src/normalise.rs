//! Input standardisation, in one place for every learner: [`Normaliser`] is fitted on a batch (the
//! dynamics ensemble's inputs, on each fit's training split); [`RunningNormaliser`] updates as
//! observations arrive (PPO-Lagrangian's observations, OmniSafe's semantics).

use serde::{Deserialize, Serialize};

/// Input standardisation `(x - mean) / std`, fitted on the training split of each training call.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Normaliser {
    pub mean: Vec<f32>,
    pub std: Vec<f32>,
}

impl Normaliser {
    /// The identity (mean 0, std 1).
    pub fn identity(dim: usize) -> Self {
        Self {
            mean: vec![0.0; dim],
            std: vec![1.0; dim],
        }
    }

    /// Per-column mean and standard deviation (population) of `rows` rows of `x` `[rows, dim]`
    /// chosen by `index`, accumulated in f64. A standard deviation below 1e-12 becomes 1 (a
    /// constant input is passed through centred).
    pub fn fit(x: &[f32], dim: usize, index: &[usize]) -> Self {
        let n = index.len().max(1) as f64;
        let mut mean = vec![0f64; dim];
        for &i in index {
            for (m, v) in mean.iter_mut().zip(&x[i * dim..(i + 1) * dim]) {
                *m += *v as f64;
            }
        }
        mean.iter_mut().for_each(|m| *m /= n);
        let mut var = vec![0f64; dim];
        for &i in index {
            for ((s, v), m) in var.iter_mut().zip(&x[i * dim..(i + 1) * dim]).zip(&mean) {
                let d = *v as f64 - m;
                *s += d * d;
            }
        }
        let std = var
            .iter()
            .map(|s| {
                let sd = (s / n).sqrt();
                if sd < 1e-12 { 1.0 } else { sd as f32 }
            })
            .collect();
        Self {
            mean: mean.into_iter().map(|m| m as f32).collect(),
            std,
        }
    }

    pub fn dim(&self) -> usize {
        self.mean.len()
    }
}

/// Running observation statistics with OmniSafe's semantics: the first observation is passed
/// through unchanged, later ones are `(x − mean) / max(std, 0.01)` with the sample std.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunningNormaliser {
    count: u64,
    mean: Vec<f64>,
    sumsq: Vec<f64>,
}

impl RunningNormaliser {
    pub fn new(dim: usize) -> Self {
        Self {
            count: 0,
            mean: vec![0.0; dim],
            sumsq: vec![0.0; dim],
        }
    }

    /// Adds `x` to the statistics.
    pub fn push(&mut self, x: &[f64]) {
        self.count += 1;
        if self.count == 1 {
            self.mean.copy_from_slice(x);
            return;
        }
        let n = self.count as f64;
        for ((m, s), v) in self.mean.iter_mut().zip(&mut self.sumsq).zip(x) {
            let old = *m;
            *m += (v - old) / n;
            *s += (v - old) * (v - *m);
        }
    }

    /// `x` normalised with the statistics so far, into `out`.
    pub fn normalize(&self, x: &[f64], out: &mut [f32]) {
        if self.count <= 1 {
            for (o, v) in out.iter_mut().zip(x) {
                *o = *v as f32;
            }
            return;
        }
        let n1 = (self.count - 1) as f64;
        for (((o, v), m), s) in out.iter_mut().zip(x).zip(&self.mean).zip(&self.sumsq) {
            let std = (s / n1).sqrt().max(1e-2);
            *o = ((v - m) / std) as f32;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normalizer_matches_sample_statistics_with_a_floor() {
        let mut n = RunningNormaliser::new(2);
        let mut out = [0f32; 2];
        n.push(&[3.0, 1.0]);
        n.normalize(&[3.0, 1.0], &mut out);
        assert_eq!(out, [3.0, 1.0], "one sample: passed through");
        for x in [[1.0, 1.0], [5.0, 1.0], [7.0, 1.0]] {
            n.push(&x);
        }
        n.normalize(&[4.0, 2.0], &mut out);
        // Column 0: mean 4, sample std sqrt(20/3); column 1: constant, std floored at 0.01.
        assert!(out[0].abs() < 1e-6);
        assert!((out[1] - 100.0).abs() < 1e-3, "{}", out[1]);
        n.normalize(&[4.0 + (20.0f64 / 3.0).sqrt(), 1.0], &mut out);
        assert!((out[0] - 1.0).abs() < 1e-5 && out[1].abs() < 1e-6);
    }
}
