//! Behaviour of the environment API: wrappers, registry errors, state checks, reset ranges.

use std::sync::Arc;

use loop_envs::{
    ActionRepeat, BoxSpace, Env, EnvError, EnvSpec, NeverTerminal, Step, TaskFns, TimeLimit, make,
    make_raw, registry,
};

/// A task whose reward is the step index and cost is 0.5; it terminates at step `end`.
struct Counter {
    spec: EnvSpec,
    t: usize,
    end: usize,
}

impl Counter {
    fn new(end: usize) -> Self {
        Self {
            spec: EnvSpec {
                id: "Counter-v0".into(),
                source: "test".into(),
                observation_space: BoxSpace::unbounded(1),
                action_space: BoxSpace::uniform(1, -1.0, 1.0),
                max_episode_steps: None,
                state_dim: None,
            },
            t: 0,
            end,
        }
    }
}

impl Env for Counter {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }
    fn reset(&mut self, _seed: Option<u64>) -> Vec<f64> {
        self.t = 0;
        vec![0.0]
    }
    fn step(&mut self, _action: &[f32]) -> Step {
        self.t += 1;
        Step {
            obs: vec![self.t as f64],
            reward: self.t as f64,
            cost: 0.5,
            terminated: self.t >= self.end,
            truncated: false,
        }
    }
    fn task_fns(&self) -> Arc<dyn TaskFns> {
        Arc::new(NeverTerminal)
    }
}

#[test]
fn time_limit_truncates_and_never_terminates() {
    let mut env = TimeLimit::new(Box::new(Counter::new(usize::MAX)), 3);
    env.reset(None);
    let flags: Vec<(bool, bool)> = (0..4)
        .map(|_| {
            let s = env.step(&[0.0]);
            (s.terminated, s.truncated)
        })
        .collect();
    assert_eq!(
        flags,
        vec![(false, false), (false, false), (false, true), (false, true)]
    );
    env.reset(None);
    assert!(!env.step(&[0.0]).truncated, "reset restarts the count");
}

#[test]
fn time_limit_passes_termination_through() {
    let mut env = TimeLimit::new(Box::new(Counter::new(2)), 10);
    env.reset(None);
    env.step(&[0.0]);
    let s = env.step(&[0.0]);
    assert!(s.terminated && !s.truncated);
}

#[test]
fn action_repeat_sums_reward_and_cost_and_stops_at_termination() {
    let mut env = ActionRepeat::new(Box::new(Counter::new(5)), 3).unwrap();
    env.reset(None);
    let s = env.step(&[0.0]);
    assert_eq!((s.reward, s.cost, s.obs[0]), (1.0 + 2.0 + 3.0, 1.5, 3.0));
    let s = env.step(&[0.0]);
    // Steps 4 and 5; the episode ends at 5, so the third repeat does not run.
    assert_eq!((s.reward, s.cost, s.obs[0]), (4.0 + 5.0, 1.0, 5.0));
    assert!(s.terminated);
}

#[test]
fn action_repeat_shortens_the_episode_length() {
    let env = ActionRepeat::new(make("MountainCarContinuous-v0").unwrap(), 5).unwrap();
    assert_eq!(env.spec().max_episode_steps, Some(200));
    assert!(ActionRepeat::new(make("Pendulum-v1").unwrap(), 0).is_err());
}

#[test]
fn unknown_id_lists_the_known_ids() {
    let err = make("Pendulum-v0").err().expect("unknown id must fail");
    let msg = err.to_string();
    assert!(matches!(err, EnvError::UnknownId { .. }));
    for id in registry::ids() {
        assert!(msg.contains(id), "`{msg}` should list {id}");
    }
}

#[test]
fn registered_specs_are_consistent() {
    for entry in registry::entries() {
        let env = make(entry.id).unwrap();
        let spec = env.spec();
        assert_eq!(spec.id, entry.id);
        assert_eq!(spec.max_episode_steps, Some(entry.max_episode_steps));
        assert!(spec.action_space.is_bounded(), "{}", entry.id);
        assert!(make_raw(entry.id).unwrap().spec().obs_dim() == spec.obs_dim());
    }
    assert_eq!(
        make("Pendulum-v1").unwrap().spec().max_episode_steps,
        Some(200)
    );
    assert_eq!(
        make("MountainCarContinuous-v0")
            .unwrap()
            .spec()
            .max_episode_steps,
        Some(999)
    );
}

#[test]
fn bad_states_are_errors() {
    let mut env = make("Pendulum-v1").unwrap();
    assert!(matches!(
        env.set_state(&[0.0, 0.0, 0.0]),
        Err(EnvError::StateShape {
            expected: 2,
            got: 3,
            ..
        })
    ));
    assert!(matches!(
        env.set_state(&[f64::NAN, 0.0]),
        Err(EnvError::StateNotFinite { index: 0, .. })
    ));
    let mut counter = Counter::new(1);
    assert!(matches!(
        counter.set_state(&[0.0]),
        Err(EnvError::StateUnsupported { .. })
    ));
}

#[test]
fn set_state_round_trips() {
    for id in ["Pendulum-v1", "MountainCarContinuous-v0"] {
        let mut env = make(id).unwrap();
        env.reset(Some(3));
        env.set_state(&[-0.5, 0.01]).unwrap();
        assert_eq!(env.state().unwrap(), vec![-0.5, 0.01], "{id}");
    }
}

#[test]
fn resets_follow_gymnasium_ranges_and_seeds() {
    let mut pendulum = make("Pendulum-v1").unwrap();
    let mut car = make("MountainCarContinuous-v0").unwrap();
    let (mut th_min, mut th_max) = (f64::MAX, f64::MIN);
    for seed in 0..500 {
        pendulum.reset(Some(seed));
        let s = pendulum.state().unwrap();
        assert!(s[0].abs() <= std::f64::consts::PI && s[1].abs() <= 1.0);
        th_min = th_min.min(s[0]);
        th_max = th_max.max(s[0]);
        car.reset(Some(seed));
        let c = car.state().unwrap();
        assert!((-0.6..=-0.4).contains(&c[0]) && c[1] == 0.0);
    }
    // The whole range is used, not a corner of it.
    assert!(th_min < -3.0 && th_max > 3.0);
    let a = pendulum.reset(Some(7));
    pendulum.reset(Some(8));
    assert_eq!(pendulum.reset(Some(7)), a, "same seed, same start");
    assert_ne!(pendulum.reset(None), a, "no seed continues the stream");
}

#[test]
fn mountain_car_termination_function() {
    let fns = make("MountainCarContinuous-v0").unwrap().task_fns();
    let obs = [0.45f32, 0.0, 0.44, 0.05, 0.5, -0.01, 0.6, 0.07];
    let mut done = [false; 4];
    fns.is_terminal(&obs, &mut done);
    assert_eq!(done, [true, false, false, true]);
    let mut cost = [1.0f32; 4];
    fns.cost(&obs, &mut cost);
    assert_eq!(cost, [0.0; 4]);
}
