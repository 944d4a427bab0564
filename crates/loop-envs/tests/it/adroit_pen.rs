//! AdroitHandPen-v1 and PenGoal-v1 against gymnasium-robotics 1.4.2 on MuJoCo 3.17.0, bit for bit:
//! the trajectories in `testdata/adroit` were written by `scripts/gen_adroit_reference.py` (a reset
//! with a given goal, then 200 fixed float32 actions, some beyond the bounds). Observation and
//! reward must have the same bits at every step; PenGoal-v1 must end its episode exactly when the
//! pen drops, AdroitHandPen-v1 never.
#![cfg(feature = "mujoco")]

use crate::common;

use loop_envs::Env;
use loop_envs::make;
use loop_envs::mujoco::adroit::{
    AdroitPen, OBS_DIM, OBS_PEN_HEIGHT, PEN_GOAL_EPISODE_STEPS, PenTask,
};
use ndarray::{Array1, Array2};

struct Reference {
    goal: [f64; 4],
    actions: Array2<f32>,
    obs: Array2<f64>,
    reward: Array1<f64>,
    dropped: Array1<bool>,
}

fn reference(case: &str) -> Reference {
    let f = common::Fixtures::new("adroit", case);
    let goal: Array1<f64> = f.load("goal_quat");
    Reference {
        goal: goal.to_vec().try_into().unwrap(),
        actions: f.load("actions"),
        obs: f.load("obs"),
        reward: f.load("reward"),
        dropped: f.load("dropped"),
    }
}

fn assert_bits(ours: &[f64], theirs: &[f64], what: &str) {
    common::assert_bits(ours, theirs, "gymnasium-robotics", what);
}

fn replay(task: PenTask, case: &str) {
    let r = reference(case);
    assert_eq!(r.actions.nrows(), 200, "{case}: 200 steps");
    let mut env = AdroitPen::new(task).unwrap();
    let obs0 = env.reset_to_goal(r.goal);
    let row = |t: usize| r.obs.row(t).to_vec();
    assert_bits(
        &obs0,
        &row(0),
        &format!("{} {case} obs after reset", task.id),
    );
    for (t, action) in r.actions.rows().into_iter().enumerate() {
        let step = env.step(action.as_slice().unwrap());
        let what = format!("{} {case} step {t}", task.id);
        assert_bits(&step.obs, &row(t + 1), &format!("{what} obs"));
        assert_bits(&[step.reward], &[r.reward[t]], &format!("{what} reward"));
        assert_eq!(
            step.terminated,
            task.drop_terminates && r.dropped[t],
            "{what}: terminated"
        );
        assert!(!step.truncated, "{what}: truncated");
        // The planners' termination function agrees with the task on the observation.
        let obs32: Vec<f32> = step.obs.iter().map(|&v| v as f32).collect();
        let mut terminal = [false];
        env.task_fns().is_terminal(&obs32, &mut terminal);
        assert_eq!(terminal[0], step.terminated, "{what}: is_terminal");
    }
}

#[test]
fn adroit_pen_matches_gymnasium_robotics_bit_for_bit() {
    for case in ["uniform", "aligned"] {
        replay(PenTask::ADROIT_PEN, case);
    }
}

#[test]
fn pen_goal_has_the_same_physics_and_ends_when_the_pen_drops() {
    for case in ["uniform", "aligned"] {
        let r = reference(case);
        assert!(r.dropped.iter().any(|&d| d), "{case}: the pen drops");
        assert!(r.dropped.iter().any(|&d| !d), "{case}: the pen is held");
        replay(PenTask::PEN_GOAL, case);
    }
    // The aligned case earns both orientation bonuses, so the reward's branches are all checked.
    let r = reference("aligned");
    assert!(r.reward.iter().any(|&v| v > 50.0));
    assert!(r.reward.iter().any(|&v| v > 5.0 && v < 50.0));
}

#[test]
fn set_state_restores_pose_velocity_and_goal() {
    let r = reference("aligned");
    let mut env = AdroitPen::new(PenTask::PEN_GOAL).unwrap();
    env.reset_to_goal(r.goal);
    for action in r.actions.rows().into_iter().take(50) {
        env.step(action.as_slice().unwrap());
    }
    let state = env.state().unwrap();
    assert_eq!(state.len(), 64, "qpos 30, qvel 30, goal quaternion 4");
    // Another episode with another drawn goal, which set_state must overwrite.
    let mut other = AdroitPen::new(PenTask::PEN_GOAL).unwrap();
    other.reset(Some(9));
    assert_ne!(other.goal(), r.goal);
    let obs = other.set_state(&state).unwrap();
    assert_bits(&other.state().unwrap(), &state, "state after set_state");
    assert_eq!(other.goal(), r.goal);
    // The parts of the observation that the state gives directly: the hand's joint angles and
    // the pen's velocities. (Body positions after a step come from the last substep's
    // kinematics, before its integration, so they differ from mj_forward's.)
    let row = r.obs.row(50).to_vec();
    for range in [0..24, 27..33] {
        assert_bits(
            &obs[range.clone()],
            &row[range.clone()],
            &format!("obs {range:?} after set_state"),
        );
    }
    // The target's orientation: the episode's length scale stays (as set_env_state keeps it),
    // so it can differ from the reference in the last bit only.
    for i in 36..39 {
        assert!(
            (obs[i] - row[i]).abs() < 1e-12,
            "obs {i}: {} vs {}",
            obs[i],
            row[i]
        );
    }
    let bad = other.set_state(&state[..60]).unwrap_err().to_string();
    assert!(bad.contains("64 values"), "{bad}");
}

#[test]
fn registry_builds_both_tasks_with_their_episodes_and_goals() {
    let mut pen = make("AdroitHandPen-v1").unwrap();
    assert_eq!(pen.spec().obs_dim(), OBS_DIM);
    assert_eq!(pen.spec().act_dim(), 24);
    assert_eq!(pen.spec().max_episode_steps, Some(200));
    assert!(pen.spec().action_space.low.iter().all(|&v| v == -1.0));
    let mut goal = make("PenGoal-v1").unwrap();
    assert_eq!(goal.spec().max_episode_steps, Some(PEN_GOAL_EPISODE_STEPS));
    // The target orientation (observation 36..39) of PenGoal-v1 stays near roll = pitch = 0.7;
    // AdroitHandPen-v1's spreads over [−1, 1]².
    let spread = |env: &mut Box<dyn Env>| {
        let targets: Vec<Vec<f64>> = (0..40)
            .map(|s| env.reset(Some(s))[36..39].to_vec())
            .collect();
        let mean: Vec<f64> = (0..3)
            .map(|i| targets.iter().map(|t| t[i]).sum::<f64>() / 40.0)
            .collect();
        targets
            .iter()
            .map(|t| (0..3).map(|i| (t[i] - mean[i]).powi(2)).sum::<f64>())
            .sum::<f64>()
            / 40.0
    };
    let narrow = spread(&mut goal);
    let wide = spread(&mut pen);
    assert!(
        narrow * 10.0 < wide,
        "PenGoal spread {narrow}, AdroitHandPen {wide}"
    );
    // The same seed gives the same episode; the pen starts in the hand.
    let a = goal.reset(Some(5));
    let b = goal.reset(Some(5));
    assert_eq!(a, b);
    assert!(a[OBS_PEN_HEIGHT] > 0.2);
    // PenGoal's time limit truncates at 100 steps while the pen is held.
    goal.reset(Some(5));
    let zero = [0.0f32; 24];
    for t in 1..=PEN_GOAL_EPISODE_STEPS {
        let step = goal.step(&zero);
        assert!(!step.terminated, "held pen at step {t}");
        assert_eq!(step.truncated, t == PEN_GOAL_EPISODE_STEPS, "step {t}");
    }
}
