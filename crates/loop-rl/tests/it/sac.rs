//! SAC learns, and a resumed SAC run reproduces the uninterrupted one (networks, optimisers,
//! random streams and replay buffer restored).

use crate::common;

use std::sync::atomic::AtomicBool;

use loop_rl::agents;
use loop_rl::train::{Resume, RunDir, build_env, checkpoint, train_online};
use loop_rl::{Config, ConfigBuilder};

fn config(toml: &str) -> Config {
    ConfigBuilder::new()
        .toml_str(toml)
        .unwrap()
        .build()
        .unwrap()
}

#[test]
fn sac_clearly_improves_pendulum() {
    // The default SAC (256×256 networks, batch 256, 1000 random steps) for 5000 steps, seed 1.
    // A uniform-random policy scores about −1200 on Pendulum-v1; on this budget SAC swings up.
    let cfg = config(
        "[env]\nid = \"Pendulum-v1\"\n[run]\nalgo = \"sac\"\nseed = 1\nsteps = 5000\neval_every = 1000\neval_episodes = 5\ncheckpoint_every = 5000\n",
    );
    let tmp = tempfile::tempdir().unwrap();
    let run = RunDir::create(&tmp.path().join("sac"), &cfg, "test").unwrap();
    let env = build_env(&cfg).unwrap();
    let mut agent = agents::build(&cfg, env.as_ref()).unwrap();
    let summary = train_online(&cfg, agent.as_mut(), &run, None, &AtomicBool::new(false)).unwrap();
    let rows = common::metrics(&run.path);
    let first = rows[0]["eval_return"];
    let last = summary.final_eval_return.unwrap();
    assert!(
        first < -900.0,
        "the first evaluation (before learning) is poor: {first}"
    );
    assert!(
        last > -400.0,
        "SAC should swing the pendulum up within 5000 steps: {last}"
    );
    assert!(
        rows.last().unwrap()["updates"] >= 3900.0,
        "one update per step after start_steps"
    );
    assert!(
        rows.last().unwrap()["alpha"] < 1.0,
        "the temperature is learned"
    );
}

#[test]
fn sac_resume_reproduces_the_uninterrupted_run() {
    let cfg = config(
        "[env]\nid = \"Pendulum-v1\"\n[run]\nalgo = \"sac\"\nseed = 5\nsteps = 700\neval_every = 200\neval_episodes = 1\ncheckpoint_every = 300\n[sac]\nactor_hidden = [32, 32]\ncritic_hidden = [32, 32]\nbatch_size = 32\nstart_steps = 100\n",
    );
    let tmp = tempfile::tempdir().unwrap();
    let env = build_env(&cfg).unwrap();
    let never = AtomicBool::new(false);

    let full = RunDir::create(&tmp.path().join("full"), &cfg, "test").unwrap();
    let mut agent = agents::build(&cfg, env.as_ref()).unwrap();
    train_online(&cfg, agent.as_mut(), &full, None, &never).unwrap();

    let cut = RunDir::create(&tmp.path().join("cut"), &cfg, "test").unwrap();
    let flag = AtomicBool::new(false);
    let mut agent = common::StopAt {
        inner: agents::build(&cfg, env.as_ref()).unwrap(),
        stop_at: 450,
        flag: &flag,
    };
    assert!(
        train_online(&cfg, &mut agent, &cut, None, &flag)
            .unwrap()
            .interrupted
    );
    let (ckpt, state) = checkpoint::latest(&cut.path).unwrap();
    assert_eq!(state.step, 450);
    let nobuf = tmp.path().join("nobuf");
    copy_dir(&cut.path, &nobuf);
    let mut agent = agents::build(&cfg, env.as_ref()).unwrap();
    let resume = Resume {
        checkpoint: ckpt.clone(),
        state: state.clone(),
        with_buffer: true,
    };
    train_online(&cfg, agent.as_mut(), &cut, Some(resume), &never).unwrap();
    let (a, b) = (
        common::seeded_metrics(&full.path),
        common::seeded_metrics(&cut.path),
    );
    assert_eq!(a.len(), 4);
    assert_eq!(a, b, "resumed SAC differs from the uninterrupted run");

    // Without the buffer the run continues from the same checkpoint, as a different run.
    let (ckpt, state) = checkpoint::latest(&nobuf).unwrap();
    let run = RunDir::open(&nobuf).unwrap().0;
    let mut agent = agents::build(&cfg, env.as_ref()).unwrap();
    let resume = Resume {
        checkpoint: ckpt,
        state,
        with_buffer: false,
    };
    let s = train_online(&cfg, agent.as_mut(), &run, Some(resume), &never).unwrap();
    assert_eq!(s.steps, 700);
    let c = common::seeded_metrics(&nobuf);
    assert_eq!(c[..2], a[..2], "rows before the checkpoint are kept");
    assert_ne!(c[2..], a[2..], "an empty buffer changes what follows");
}

fn copy_dir(from: &std::path::Path, to: &std::path::Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let dest = to.join(entry.file_name());
        if entry.path().is_dir() {
            copy_dir(&entry.path(), &dest);
        } else {
            std::fs::copy(entry.path(), dest).unwrap();
        }
    }
}

#[test]
fn a_fixed_temperature_stays_fixed_through_updates() {
    // The safety presets run with `sac.learn_alpha = false`: α must stay exp(init_log_alpha)
    // while critics and actor learn; with the default rule the same updates move it.
    use loop_rl::agents::SacAgent;
    use loop_rl::buffer::Transition;
    use loop_rl::config::SacConfig;
    let space = loop_envs::BoxSpace::uniform(2, -1.0, 1.0);
    let alpha_after = |learn: bool| {
        let cfg = SacConfig {
            actor_hidden: vec![16, 16],
            critic_hidden: vec![16, 16],
            batch_size: 32,
            learn_alpha: learn,
            init_log_alpha: -6.9,
            ..SacConfig::default()
        };
        let mut agent = SacAgent::new(&cfg, 3, &space, &loop_rl::Seeds::new(3)).unwrap();
        for i in 0..64 {
            let x = i as f64 / 64.0;
            let obs = [x, -x, 0.5];
            let next = [x + 0.01, -x, 0.5];
            agent.store(&Transition {
                obs: &obs,
                action: &[x as f32, 0.0],
                reward: x,
                cost: 0.0,
                next_obs: &next,
                terminated: false,
                truncated: false,
            });
        }
        for _ in 0..50 {
            agent.update().unwrap();
        }
        agent.alpha()
    };
    let fixed = f64::from(-6.9f32).exp();
    let kept = alpha_after(false);
    assert_eq!(kept, fixed, "a fixed α is not stepped");
    let learned = alpha_after(true);
    assert!(
        (learned - fixed).abs() > 1e-3 * fixed,
        "a learned α moves in 50 updates: {learned} vs {fixed}"
    );
}
