//! Interrupting a run and resuming it from its checkpoint gives the same metrics as a run that was
//! never interrupted (wall-clock columns aside).

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};

use loop_rl::agents::{self, Agent, Transition};
use loop_rl::report::Row;
use loop_rl::train::{Resume, RunDir, build_env, checkpoint, train_online};
use loop_rl::{Config, ConfigBuilder};

/// Wraps an agent and raises the stop flag when the loop reaches `stop_at`.
struct StopAt<'a> {
    inner: Box<dyn Agent>,
    stop_at: usize,
    flag: &'a AtomicBool,
}

impl Agent for StopAt<'_> {
    fn metric_columns(&self) -> Vec<&'static str> {
        self.inner.metric_columns()
    }
    fn act(&mut self, obs: &[f64], step: usize, action: &mut [f32]) -> loop_rl::Result<()> {
        if step + 1 == self.stop_at {
            self.flag.store(true, Ordering::SeqCst);
        }
        self.inner.act(obs, step, action)
    }
    fn act_eval(&mut self, obs: &[f64], action: &mut [f32]) -> loop_rl::Result<()> {
        self.inner.act_eval(obs, action)
    }
    fn observe(&mut self, t: &Transition<'_>) -> loop_rl::Result<()> {
        self.inner.observe(t)
    }
    fn take_metrics(&mut self) -> Row {
        self.inner.take_metrics()
    }
    fn save(&self, dir: &Path, with_buffer: bool) -> loop_rl::Result<()> {
        self.inner.save(dir, with_buffer)
    }
    fn load(&mut self, dir: &Path, with_buffer: bool) -> loop_rl::Result<()> {
        self.inner.load(dir, with_buffer)
    }
}

/// metrics.csv without the wall-clock columns.
pub fn seeded_metrics(dir: &Path) -> Vec<String> {
    let csv = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let keep: Vec<usize> = (0..header.len())
        .filter(|i| !loop_rl::train::online::WALL_CLOCK_COLUMNS.contains(&header[*i]))
        .collect();
    lines
        .map(|l| {
            let cells: Vec<&str> = l.split(',').collect();
            keep.iter().map(|i| cells[*i]).collect::<Vec<_>>().join(",")
        })
        .collect()
}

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
    let spec = build_env(&cfg).unwrap().spec().clone();
    let never = AtomicBool::new(false);

    let full = RunDir::create(&tmp.path().join("full"), &cfg, "test").unwrap();
    let mut agent = agents::build(&cfg, &spec).unwrap();
    let s = train_online(&cfg, agent.as_mut(), &full, None, &never).unwrap();
    assert!(!s.interrupted && s.steps == 3000);

    let cut = RunDir::create(&tmp.path().join("cut"), &cfg, "test").unwrap();
    let flag = AtomicBool::new(false);
    let mut agent = StopAt {
        inner: agents::build(&cfg, &spec).unwrap(),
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
    let mut agent = agents::build(&cfg, &spec).unwrap();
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
