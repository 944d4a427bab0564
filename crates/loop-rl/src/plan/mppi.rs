//! MPPI: a Gaussian prior N(μ, σ²) around the previous solution with the fixed initial variance
//! (hi − lo)²/16, no actor candidates, exp((R − max R)/η) weights on the mean only.

use super::Planner;
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

/// All candidates μ + σ·z, z ~ N(0, 1), clipped to the bounds.
pub(super) fn sample(p: &mut Planner, rng: &mut impl Rng) {
    let a = p.act_dim;
    let ha = p.cfg.horizon * a;
    let Planner {
        cand,
        mean,
        var,
        low,
        high,
        ..
    } = p;
    for row in cand.chunks_exact_mut(ha) {
        for (i, x) in row.iter_mut().enumerate() {
            let z: f32 = StandardNormal.sample(rng);
            *x = (mean[i] + var[i].sqrt() * z).clamp(low[i % a], high[i % a]);
        }
    }
}

/// μ ← mm·μ + (1 − mm)·Σ w a; the variance stays the prior's.
pub(super) fn update(p: &mut Planner) {
    p.softmax_weights();
    p.weighted_update(p.cfg.mean_momentum as f32, 1.0);
}
