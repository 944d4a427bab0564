//! `SwimmerFixed-v5`, the LOOP authors' fixed swimmer: Gymnasium's Swimmer-v5 dynamics and
//! observations, with the forward reward measured at the swimmer's front tip.
#![cfg(feature = "mujoco")]

use loop_envs::make;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

/// The front tip's x from the state `qpos ++ qvel` (qpos = x, y, root angle, two joints).
fn tip_x(state: &[f64]) -> f64 {
    state[0] + 1.5 * state[2].cos()
}

#[test]
fn fixed_swimmer_moves_like_swimmer_and_pays_the_tips_velocity() {
    let mut fixed = make("SwimmerFixed-v5").unwrap();
    let mut plain = make("Swimmer-v5").unwrap();
    assert_eq!(fixed.spec().obs_dim(), 8);
    assert_eq!(fixed.spec().act_dim(), 2);
    let dt = 0.04; // 4 frames of 0.01 s
    let mut rng = Pcg64::seed_from_u64(5);
    let (mut differ, mut steps) = (0, 0);
    for episode in 0..3u64 {
        assert_eq!(fixed.reset(Some(episode)), plain.reset(Some(episode)));
        let mut before = fixed.state().unwrap();
        for _ in 0..200 {
            let a: Vec<f32> = (0..2).map(|_| rng.random_range(-1.0..=1.0)).collect();
            let f = fixed.step(&a);
            let p = plain.step(&a);
            // The same simulation, bit for bit.
            assert_eq!(f.obs, p.obs);
            assert_eq!((f.terminated, f.truncated), (p.terminated, p.truncated));
            let after = fixed.state().unwrap();
            let ctrl = 1e-4_f32 * a.iter().map(|x| x * x).sum::<f32>();
            let want = (tip_x(&after) - tip_x(&before)) / dt - ctrl as f64;
            assert!(
                (f.reward - want).abs() < 1e-9,
                "reward {} vs tip velocity {want}",
                f.reward
            );
            // Gymnasium's reward is the root's velocity: it differs while the body turns.
            let root = (after[0] - before[0]) / dt - ctrl as f64;
            assert!((p.reward - root).abs() < 1e-9);
            differ += usize::from((f.reward - p.reward).abs() > 1e-6);
            steps += 1;
            before = after;
        }
    }
    assert!(differ > steps / 2, "{differ} of {steps} rewards differ");
}
