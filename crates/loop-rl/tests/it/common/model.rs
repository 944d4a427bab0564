//! Shared helpers of the model tests: random-action transitions from a native task and a small
//! ensemble configuration (so the tests take seconds on 2 cores).

#![allow(dead_code)]

use loop_rl::buffer::TransitionData;
use loop_rl::config::ModelConfig;
use rand::Rng;
use rand::SeedableRng;
use rand_pcg::Pcg64;

/// `n` transitions of `id` under uniform-random actions, episodes reset at termination or
/// truncation (seeded from `seed`).
pub fn random_transitions(id: &str, n: usize, seed: u64) -> TransitionData {
    let mut env = loop_envs::make(id).expect("native task");
    let spec = env.spec().clone();
    let (od, ad) = (spec.obs_dim(), spec.act_dim());
    let (lo, hi) = (&spec.action_space.low, &spec.action_space.high);
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut data = TransitionData {
        obs_dim: od,
        act_dim: ad,
        obs: Vec::with_capacity(n * od),
        actions: Vec::with_capacity(n * ad),
        rewards: Vec::with_capacity(n),
        next_obs: Vec::with_capacity(n * od),
        terminated: Vec::with_capacity(n),
    };
    let mut obs = env.reset(Some(seed));
    let mut episode = 0u64;
    while data.len() < n {
        let a: Vec<f32> = (0..ad)
            .map(|j| rng.random_range(lo[j] as f32..=hi[j] as f32))
            .collect();
        let step = env.step(&a);
        data.obs.extend(obs.iter().map(|v| *v as f32));
        data.actions.extend_from_slice(&a);
        data.rewards.push(step.reward as f32);
        data.next_obs.extend(step.obs.iter().map(|v| *v as f32));
        data.terminated.push(step.terminated);
        if step.terminated || step.truncated {
            episode += 1;
            obs = env.reset(Some(seed.wrapping_add(1000 * episode)));
        } else {
            obs = step.obs;
        }
    }
    data
}

/// The §2.3 defaults scaled down for tests: 4 members, 3 elites, two hidden layers of 64.
pub fn small_config() -> ModelConfig {
    ModelConfig {
        ensemble_size: 4,
        elites: 3,
        hidden: vec![64, 64],
        weight_decay: vec![2.5e-5, 5e-5, 1e-4],
        max_epochs: 60,
        ..ModelConfig::default()
    }
}
