//! Headless frames of MuJoCo tasks: the requested size, a picture (not one flat colour) that
//! changes as the task steps, the same picture for the same state, and a clear error for a task
//! without a scene. Set LOOP_RL_FRAME_DIR to keep the frames as .ppm files for a look.
#![cfg(feature = "render")]

use loop_envs::render::{Frame, Renderer};
use loop_envs::{ActionRepeat, Env, make};

fn keep(frame: &Frame, name: &str) {
    if let Some(dir) = std::env::var_os("LOOP_RL_FRAME_DIR") {
        let mut ppm = format!("P6\n{} {}\n255\n", frame.width, frame.height).into_bytes();
        ppm.extend_from_slice(&frame.rgb);
        std::fs::write(std::path::Path::new(&dir).join(format!("{name}.ppm")), ppm).unwrap();
    }
}

fn distinct_colours(frame: &Frame) -> usize {
    let mut seen: Vec<[u8; 3]> = frame
        .rgb
        .chunks_exact(3)
        .map(|p| [p[0], p[1], p[2]])
        .collect();
    seen.sort_unstable();
    seen.dedup();
    seen.len()
}

/// Frames of `steps` steps of a fixed action pattern: sizes, contents and change between steps.
fn frames_change(id: &str, env: &mut dyn Env, steps: usize) {
    let mut renderer = Renderer::new(160, 120).unwrap();
    env.reset(Some(0));
    let first = renderer.frame(env).unwrap();
    assert_eq!((first.width, first.height), (160, 120), "{id}");
    assert_eq!(first.rgb.len(), 160 * 120 * 3, "{id}");
    assert!(
        distinct_colours(&first) > 50,
        "{id}: a picture, not a flat fill"
    );
    // Drawing the same state again gives the same picture.
    assert_eq!(
        renderer.frame(env).unwrap(),
        first,
        "{id}: same state, same frame"
    );
    let act = env.spec().act_dim();
    let high = env.spec().action_space.high.clone();
    let mut last = first.clone();
    for t in 0..steps {
        let a: Vec<f32> = (0..act)
            .map(|i| {
                if (t / 5 + i) % 2 == 0 {
                    high[i] as f32
                } else {
                    -high[i] as f32
                }
            })
            .collect();
        env.step(&a);
        last = renderer.frame(env).unwrap();
    }
    let changed = first
        .rgb
        .iter()
        .zip(&last.rgb)
        .filter(|(a, b)| a != b)
        .count();
    assert!(
        changed > 100,
        "{id}: {changed} bytes changed over {steps} steps"
    );
    keep(&first, &format!("{id}-first"));
    keep(&last, &format!("{id}-last"));
}

#[test]
fn mujoco_tasks_render_frames_that_move() {
    for (id, steps) in [
        ("HalfCheetah-v5", 30),
        ("Hopper-v5", 20),
        ("PenGoal-v1", 30),
        ("Claw-v1", 10),
    ] {
        let mut env = make(id).unwrap();
        frames_change(id, env.as_mut(), steps);
    }
    let mut safety = ActionRepeat::new(make("SafetyPointGoal1-v0-loop").unwrap(), 1).unwrap();
    frames_change("SafetyPointGoal1-v0-loop", &mut safety, 30);
}

#[test]
fn frame_interval_is_the_tasks_step() {
    assert_eq!(make("HalfCheetah-v5").unwrap().step_seconds(), Some(0.05));
    assert_eq!(make("PenGoal-v1").unwrap().step_seconds(), Some(0.01));
    assert_eq!(make("Claw-v1").unwrap().step_seconds(), Some(40.0 * 0.0025));
    assert_eq!(make("Drift-v0").unwrap().step_seconds(), Some(0.035));
    let repeated = ActionRepeat::new(make("HalfCheetah-v5").unwrap(), 5).unwrap();
    assert!((repeated.step_seconds().unwrap() - 0.25).abs() < 1e-12);
    assert_eq!(make("Pendulum-v1").unwrap().step_seconds(), None);
}

#[test]
fn bad_sizes_and_sceneless_tasks_are_errors() {
    let msg = Renderer::new(0, 10).err().unwrap().to_string();
    assert!(msg.contains("0x10") && msg.contains("640"), "{msg}");
    assert!(Renderer::new(641, 10).is_err());
    let mut renderer = Renderer::new(32, 32).unwrap();
    let mut pendulum = make("Pendulum-v1").unwrap();
    pendulum.reset(Some(0));
    let msg = renderer.frame(pendulum.as_mut()).unwrap_err().to_string();
    assert!(
        msg.contains("Pendulum-v1") && msg.contains("MuJoCo"),
        "{msg}"
    );
}
