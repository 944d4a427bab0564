//! ARC (Algorithm 3): actor candidates, truncated Gaussian candidates with PETS-style
//! bound-constrained variance, exp((R − max R)/η) weights and variance momentum.

use super::{Actor, Dynamics, Planner};
use crate::config::{ActorCandidates, ActorNoise};
use crate::error::{Error, Result};
use rand::{Rng, RngCore};
use rand_distr::{Distribution, StandardNormal};

/// Step 3: fills the Gaussian candidates `cand[n_actor..]` with μ + σ̃·z, z ~ N(0, 1) truncated
/// at ±2, σ̃² = min(σ², ((μ − lo)/2)², ((hi − μ)/2)²) (PETS), then clipped to the bounds.
/// (CEM samples the same way, with no actor candidates.)
pub(super) fn sample(p: &mut Planner, rng: &mut impl Rng) {
    let a = p.act_dim;
    let ha = p.cfg.horizon * a;
    let Planner {
        cand,
        mean,
        var,
        low,
        high,
        n_actor,
        ..
    } = p;
    for row in cand[*n_actor * ha..].chunks_exact_mut(ha) {
        for (i, x) in row.iter_mut().enumerate() {
            let j = i % a;
            let (m, lo, hi) = (mean[i], low[j], high[j]);
            let bound = ((m - lo) * 0.5).min((hi - m) * 0.5).max(0.0);
            let std = var[i].min(bound * bound).max(0.0).sqrt();
            *x = (m + std * truncated_normal(rng)).clamp(lo, hi);
        }
    }
}

/// N(0, 1) conditioned on |z| ≤ 2 (rejection; accepts 95 %).
pub(super) fn truncated_normal(rng: &mut impl Rng) -> f32 {
    loop {
        let z: f32 = StandardNormal.sample(rng);
        if z.abs() <= 2.0 {
            return z;
        }
    }
}

/// Step 6: w ∝ exp((R − max R)/η) over all candidates; μ ← mm·μ + (1 − mm)·μ_new,
/// σ² ← α·σ² + (1 − α)·σ²_new.
pub(super) fn update(p: &mut Planner) {
    p.softmax_weights();
    p.weighted_update(p.cfg.mean_momentum as f32, p.cfg.momentum as f32);
}

/// safeARC's step 6 (Algorithm 4): C = each candidate's worst-case cost. With at least m
/// candidates of C < d0, w ∝ exp((R − max R)/η) over those and 0 elsewhere; otherwise
/// w ∝ exp(−(C − min C)/η) over all. Then the mean and variance update of ARC.
pub(super) fn safe_update(p: &mut Planner) {
    let safe = p.safe.clone().expect("safe_update without safety settings");
    let eta = p.cfg.temperature;
    let cost = p.scorer.worst_cost();
    let is_safe = |c: f64| c < safe.cost_threshold;
    let n_safe = cost.iter().filter(|&&c| is_safe(c)).count();
    let fallback = n_safe < safe.min_safe;
    // Non-finite scores or costs get no weight; if nothing is left, the weights are uniform.
    let usable = |i: usize| cost[i].is_finite() && (fallback || p.score[i].is_finite());
    let mut best = f64::NEG_INFINITY;
    let mut lowest = f64::INFINITY;
    for (i, &c) in cost.iter().enumerate() {
        if usable(i) && (fallback || is_safe(c)) {
            best = best.max(p.score[i]);
            lowest = lowest.min(c);
        }
    }
    let mut sum = 0.0;
    for (i, &c) in cost.iter().enumerate() {
        p.weight[i] = if !usable(i) {
            0.0
        } else if fallback {
            (-(c - lowest) / eta).exp()
        } else if is_safe(c) {
            ((p.score[i] - best) / eta).exp()
        } else {
            0.0
        };
        sum += p.weight[i];
    }
    if sum > 0.0 {
        for w in p.weight.iter_mut() {
            *w /= sum;
        }
    } else {
        p.weight.fill(1.0 / p.n_cand as f64);
    }
    let planned_cost = p
        .weight
        .iter()
        .zip(cost)
        .filter(|(w, _)| **w > 0.0)
        .map(|(w, c)| w * c)
        .sum();
    p.update_stats(best);
    p.stats.safe_candidates = n_safe;
    p.stats.cost_fallback = fallback;
    p.stats.planned_cost = planned_cost;
    p.weighted_update(p.cfg.mean_momentum as f32, p.cfg.momentum as f32);
}

/// Step 2: ⌊β·N⌋ action sequences from the deterministic actor rolled through the model, each
/// row through a random member per step, with sampled noise; offline ARC adds N(0, σ²) to the
/// actions, after the rollout (`sequence`) or to each action before it is rolled (`rollout`).
#[derive(Debug, Default)]
pub(super) struct ActorRollout {
    /// `[K, n, O]`: the actor rows replicated into every member slice.
    obs: Vec<f32>,
    next: Vec<f32>,
    /// `[K, n, A]`.
    act: Vec<f32>,
    reward: Vec<f32>,
    /// `[n, O]`, `[n, A]`: the current state and action of each actor row.
    state: Vec<f32>,
    action: Vec<f32>,
}

impl ActorRollout {
    pub(super) fn reserve(&mut self, k: usize, n: usize, o: usize, a: usize) {
        let grow = |v: &mut Vec<f32>, len: usize| {
            if v.len() < len {
                v.resize(len, 0.0);
            }
        };
        grow(&mut self.obs, k * n * o);
        grow(&mut self.next, k * n * o);
        grow(&mut self.act, k * n * a);
        grow(&mut self.reward, k * n);
        grow(&mut self.state, n * o);
        grow(&mut self.action, n * a);
    }

    /// Writes `n` sequences `[n, H, A]` into `out`. With `ActorCandidates::OneDeterministic`
    /// row 0 follows the deterministic actor and rows 1.. each sample the stochastic actor at
    /// every step of their own rollout.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn propose<D: Dynamics + ?Sized, A: Actor + ?Sized>(
        &mut self,
        s0: &[f32],
        n: usize,
        h: usize,
        (noise_std, noise_at): (f32, ActorNoise),
        candidates: ActorCandidates,
        (low, high): (&[f32], &[f32]),
        dynamics: &mut D,
        actor: &mut A,
        rng: &mut dyn RngCore,
        out: &mut [f32],
    ) -> Result<()> {
        let (o, a, k) = (s0.len(), low.len(), dynamics.members());
        if out.len() != n * h * a {
            return Err(Error::Input("actor candidates: wrong buffer length".into()));
        }
        self.reserve(k, n, o, a);
        let state = &mut self.state[..n * o];
        let action = &mut self.action[..n * a];
        for row in state.chunks_exact_mut(o) {
            row.copy_from_slice(s0);
        }
        for t in 0..h {
            match candidates {
                ActorCandidates::Deterministic => actor.act(state, n, action)?,
                ActorCandidates::OneDeterministic => {
                    actor.act(&state[..o], 1, &mut action[..a])?;
                    if n > 1 {
                        actor.sample(&state[o..], n - 1, &mut *rng, &mut action[a..])?;
                    }
                }
            }
            if noise_std > 0.0 && noise_at == ActorNoise::Rollout {
                for (i, x) in action.iter_mut().enumerate() {
                    let z: f32 = StandardNormal.sample(&mut *rng);
                    *x = (*x + noise_std * z).clamp(low[i % a], high[i % a]);
                }
            }
            for (r, act) in action.chunks_exact(a).enumerate() {
                out[(r * h + t) * a..(r * h + t + 1) * a].copy_from_slice(act);
            }
            if t + 1 == h {
                break;
            }
            let (obs, act) = (&mut self.obs[..k * n * o], &mut self.act[..k * n * a]);
            for m in 0..k {
                obs[m * n * o..(m + 1) * n * o].copy_from_slice(state);
                act[m * n * a..(m + 1) * n * a].copy_from_slice(action);
            }
            let next = &mut self.next[..k * n * o];
            dynamics.step(obs, act, n, rng, next, &mut self.reward[..k * n])?;
            for r in 0..n {
                let m = rng.random_range(0..k);
                let src = &next[(m * n + r) * o..(m * n + r + 1) * o];
                state[r * o..(r + 1) * o].copy_from_slice(src);
            }
        }
        if noise_std > 0.0 && noise_at == ActorNoise::Sequence {
            for (i, x) in out.iter_mut().enumerate() {
                let z: f32 = StandardNormal.sample(&mut *rng);
                *x = (*x + noise_std * z).clamp(low[i % a], high[i % a]);
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// One member, s' = s + a, no reward: the actor's rollout is easy to follow by hand.
    struct Integrator;

    impl Dynamics for Integrator {
        fn obs_dim(&self) -> usize {
            1
        }
        fn act_dim(&self) -> usize {
            1
        }
        fn members(&self) -> usize {
            1
        }
        fn step(
            &mut self,
            obs: &[f32],
            actions: &[f32],
            _rows: usize,
            _rng: &mut dyn RngCore,
            next_obs: &mut [f32],
            reward: &mut [f32],
        ) -> Result<()> {
            for ((n, s), a) in next_obs.iter_mut().zip(obs).zip(actions) {
                *n = s + a;
            }
            reward.fill(0.0);
            Ok(())
        }
    }

    /// a = −s: from s0 = 1 the noise-free actions are −1 then 0.
    struct Brake;

    impl Actor for Brake {
        fn act(&mut self, obs: &[f32], _rows: usize, out: &mut [f32]) -> Result<()> {
            for (a, s) in out.iter_mut().zip(obs) {
                *a = -s;
            }
            Ok(())
        }
    }

    /// Brake's mean, and a "sample" of +3 so the two can be told apart.
    struct BrakeOrThree;

    impl Actor for BrakeOrThree {
        fn act(&mut self, obs: &[f32], rows: usize, out: &mut [f32]) -> Result<()> {
            Brake.act(obs, rows, out)
        }
        fn sample(
            &mut self,
            _: &[f32],
            _: usize,
            _: &mut dyn RngCore,
            out: &mut [f32],
        ) -> Result<()> {
            out.fill(3.0);
            Ok(())
        }
    }

    /// Issue 20 item 4: the authors' safeARC draws one actor candidate from the deterministic
    /// actor and the rest from the stochastic one, each in its own rollout.
    #[test]
    fn one_deterministic_candidate_the_rest_sampled() {
        let (n, h) = (5, 3);
        let propose = |candidates| {
            let mut out = vec![0f32; n * h];
            ActorRollout::default()
                .propose(
                    &[1.0],
                    n,
                    h,
                    (0.0, ActorNoise::Sequence),
                    candidates,
                    (&[-5.0], &[5.0]),
                    &mut Integrator,
                    &mut BrakeOrThree,
                    &mut rand_pcg::Pcg64::seed_from_u64(0),
                    &mut out,
                )
                .unwrap();
            out
        };
        let mixed = propose(ActorCandidates::OneDeterministic);
        // Row 0 brakes from s0 = 1: −1, then 0, 0; rows 1.. always take the sample.
        assert_eq!(&mixed[..h], &[-1.0, 0.0, 0.0]);
        assert!(mixed[h..].iter().all(|&a| a == 3.0), "{mixed:?}");
        let det = propose(ActorCandidates::Deterministic);
        for row in det.chunks_exact(h) {
            assert_eq!(row, &[-1.0, 0.0, 0.0]);
        }
    }

    /// (mean of step 0, mean of step 1, var of step 1, correlation of steps 0 and 1).
    fn actor_moments(noise_at: ActorNoise) -> (f64, f64, f64, f64) {
        let (n, sigma) = (20_000, 0.2f32);
        let mut out = vec![0f32; n * 2];
        let mut rng = rand_pcg::Pcg64::seed_from_u64(7);
        ActorRollout::default()
            .propose(
                &[1.0],
                n,
                2,
                (sigma, noise_at),
                ActorCandidates::Deterministic,
                (&[-5.0], &[5.0]),
                &mut Integrator,
                &mut Brake,
                &mut rng,
                &mut out,
            )
            .unwrap();
        let col = |t: usize| out.iter().skip(t).step_by(2).map(|&v| v as f64);
        let mean = |t: usize| col(t).sum::<f64>() / n as f64;
        let (m0, m1) = (mean(0), mean(1));
        let cov = |s: usize, t: usize| {
            col(s)
                .zip(col(t))
                .map(|(x, y)| (x - mean(s)) * (y - mean(t)))
                .sum::<f64>()
                / n as f64
        };
        let corr = cov(0, 1) / (cov(0, 0) * cov(1, 1)).sqrt();
        (m0, m1, cov(1, 1), corr)
    }

    #[test]
    fn sequence_noise_perturbs_the_noise_free_actor_rollout() {
        let (m0, m1, v1, corr) = actor_moments(ActorNoise::Sequence);
        assert!((m0 + 1.0).abs() < 0.01 && m1.abs() < 0.01, "{m0} {m1}");
        // Independent N(0, σ²) on each action of the noise-free sequence (−1, 0).
        assert!((v1 - 0.04).abs() < 0.003, "{v1}");
        assert!(corr.abs() < 0.03, "{corr}");
    }

    #[test]
    fn rollout_noise_is_fed_back_through_the_model() {
        let (m0, m1, v1, corr) = actor_moments(ActorNoise::Rollout);
        assert!((m0 + 1.0).abs() < 0.01 && m1.abs() < 0.01, "{m0} {m1}");
        // a1 = −(s0 + a0) + n1 = −n0 + n1: twice the variance, correlation −1/√2 with a0.
        assert!((v1 - 0.08).abs() < 0.005, "{v1}");
        assert!(
            (corr + std::f64::consts::FRAC_1_SQRT_2).abs() < 0.03,
            "{corr}"
        );
    }
}
