//! CEM (PETS; the ablation of appendix D.5.1): truncated Gaussian candidates as in ARC, no actor
//! candidates, the top-k candidates as elites, momentum on mean and variance.

use super::Planner;

/// μ ← α·μ + (1 − α)·mean(elites), σ² ← α·σ² + (1 − α)·var(elites), α = `momentum`; the elites
/// are the `cem_elites` best candidates (non-finite scores rank last).
pub(super) fn update(p: &mut Planner) {
    let k = p.cfg.cem_elites;
    let key = |s: f64| if s.is_nan() { f64::NEG_INFINITY } else { s };
    let score = &p.score;
    for (i, o) in p.order.iter_mut().enumerate() {
        *o = i;
    }
    if k < p.n_cand {
        p.order
            .select_nth_unstable_by(k - 1, |&x, &y| key(score[y]).total_cmp(&key(score[x])));
    }
    p.weight.fill(0.0);
    let mut best = f64::NEG_INFINITY;
    for &i in &p.order[..k] {
        p.weight[i] = 1.0 / k as f64;
        best = best.max(key(score[i]));
    }
    p.update_stats(best);
    let alpha = p.cfg.momentum as f32;
    p.weighted_update(alpha, alpha);
}

#[cfg(test)]
mod tests {
    use crate::config::{PlannerConfig, PlannerKind};
    use crate::plan::Planner;

    #[test]
    fn the_stats_are_the_elites_mean_and_best_score() {
        let cfg = PlannerConfig {
            kind: PlannerKind::Cem,
            population: 6,
            cem_elites: 3,
            ..PlannerConfig::default()
        };
        let mut p = Planner::new(&cfg, 0.99, 2, &[-1.0], &[1.0]).unwrap();
        // The three best of six, a NaN ranking last: 4, 2.5 and −1.
        p.score
            .copy_from_slice(&[-3.0, 4.0, f64::NAN, 2.5, -1.0, -7.0]);
        super::update(&mut p);
        let s = p.stats();
        assert_eq!(s.best_return, 4.0);
        assert_eq!(s.mean_return, (4.0 + 2.5 - 1.0) / 3.0);
        assert_eq!(p.weight, [0.0, 1.0 / 3.0, 0.0, 1.0 / 3.0, 1.0 / 3.0, 0.0]);
    }
}
