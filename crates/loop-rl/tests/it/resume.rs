//! Interrupting a run and resuming it from its checkpoint gives the same metrics as a run that was
//! never interrupted (wall-clock columns aside).

use std::sync::atomic::AtomicBool;

use crate::common::{StopAt, seeded_metrics};
use loop_rl::agents;
use loop_rl::train::{Resume, RunDir, build_env, checkpoint, train_online};
use loop_rl::{Config, ConfigBuilder};

fn config(env: &str) -> Config {
    ConfigBuilder::new()
        .toml_str(&format!(
            "[env]\nid = \"{env}\"\n[run]\nsteps = 3000\neval_every = 500\neval_episodes = 2\ncheckpoint_every = 1000\n"
        ))
        .unwrap()
        .build()
        .unwrap()
}

fn check_resume_equality(env: &str, stop_at: usize) {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = config(env);
    let env = build_env(&cfg).unwrap();
    let never = AtomicBool::new(false);

    let full = RunDir::create(&tmp.path().join("full"), &cfg, "test").unwrap();
    let mut agent = agents::build(&cfg, env.as_ref()).unwrap();
    let s = train_online(&cfg, agent.as_mut(), &full, None, &never).unwrap();
    assert!(!s.interrupted && s.steps == 3000);

    let cut = RunDir::create(&tmp.path().join("cut"), &cfg, "test").unwrap();
    let flag = AtomicBool::new(false);
    let mut agent = StopAt {
        inner: agents::build(&cfg, env.as_ref()).unwrap(),
        stop_at,
        flag: &flag,
    };
    let s = train_online(&cfg, &mut agent, &cut, None, &flag).unwrap();
    assert!(s.interrupted);
    assert_eq!(s.steps, stop_at);
    let (ckpt, state) = checkpoint::latest(&cut.path).unwrap();
    assert_eq!(state.step, stop_at);
    assert!(
        !state.episode_actions.is_empty(),
        "the cut falls inside an episode"
    );
    // Only the latest checkpoint is kept.
    let dirs = std::fs::read_dir(cut.checkpoints())
        .unwrap()
        .filter(|e| e.as_ref().unwrap().path().is_dir())
        .count();
    assert_eq!(dirs, 1);

    // A fresh agent, as a new process would build it.
    let mut agent = agents::build(&cfg, env.as_ref()).unwrap();
    let resume = Resume {
        checkpoint: ckpt,
        state,
        with_buffer: true,
    };
    let s = train_online(&cfg, agent.as_mut(), &cut, Some(resume), &never).unwrap();
    assert!(!s.interrupted && s.steps == 3000);
    let (a, b) = (seeded_metrics(&full.path), seeded_metrics(&cut.path));
    assert_eq!(a.len(), 6);
    assert_eq!(a, b, "resumed run differs from the uninterrupted one");
}

#[test]
fn resume_mid_episode_reproduces_the_uninterrupted_run() {
    // 1234 is inside a Pendulum episode (200 steps) and after the first checkpoint at 1000.
    check_resume_equality("Pendulum-v1", 1234);
    // MountainCar episodes end by reaching the goal or at 999 steps.
    check_resume_equality("MountainCarContinuous-v0", 1777);
}
