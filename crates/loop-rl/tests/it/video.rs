//! Videos from the binary: `env render` and `eval --video` write GIFs with one frame per step
//! (every k-th when the task is faster than 50 steps per second), of the requested size, frames
//! that change as the task moves, PNG stills; bad names and sceneless tasks are one-line errors.

use std::path::Path;
use std::process::{Command, Output};

use ndarray::Array2;
use ndarray_npy::write_npy;

fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_loop-rl"))
        .args(args)
        .output()
        .expect("loop-rl runs")
}

fn ok(out: &Output) -> String {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "stderr: {stderr}");
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn user_error(out: &Output, needle: &str) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "stderr: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(stderr.contains(needle), "`{needle}` not in: {stderr}");
}

/// The frames of a GIF as (width, height, RGBA bytes, delay in ms).
fn gif_frames(path: &Path) -> Vec<(u32, u32, Vec<u8>, u32)> {
    let file = std::io::BufReader::new(std::fs::File::open(path).unwrap());
    let mut options = gif::DecodeOptions::new();
    options.set_color_output(gif::ColorOutput::RGBA);
    let mut decoder = options.read_info(file).unwrap();
    let mut frames = Vec::new();
    while let Some(f) = decoder.read_next_frame().unwrap() {
        // Every frame covers the whole canvas.
        assert_eq!((f.left, f.top), (0, 0));
        frames.push((
            f.width as u32,
            f.height as u32,
            f.buffer.to_vec(),
            f.delay as u32 * 10,
        ));
    }
    frames
}

/// Width and height of a PNG file.
fn png_size(path: &Path) -> (u32, u32) {
    let file = std::io::BufReader::new(std::fs::File::open(path).unwrap());
    let info = png::Decoder::new(file).read_info().unwrap();
    (info.info().width, info.info().height)
}

/// `loop-rl env render` of `actions` on `env` into `out`, at `width` × `height`.
fn render(env: &str, actions: &Path, out: &Path, width: usize, height: usize) -> Output {
    let (w, h) = (width.to_string(), height.to_string());
    run(&[
        "env",
        "render",
        "--env",
        env,
        "--actions",
        actions.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--width",
        &w,
        "--height",
        &h,
    ])
}

/// Alternating bang-bang actions, so the body moves.
fn actions(steps: usize, dim: usize, high: f32) -> Array2<f32> {
    Array2::from_shape_fn((steps, dim), |(t, i)| {
        if (t / 4 + i) % 2 == 0 { high } else { -high }
    })
}

#[test]
fn env_render_writes_one_frame_per_step_at_the_tasks_rate() {
    let dir = tempfile::tempdir().unwrap();
    let acts = dir.path().join("a.npy");
    write_npy(&acts, &actions(24, 6, 1.0)).unwrap();
    let gif = dir.path().join("cheetah.gif");
    let text = ok(&render("HalfCheetah-v5", &acts, &gif, 64, 48));
    assert!(text.contains("25 frames at 20.0000 fps"), "{text}");
    let frames = gif_frames(&gif);
    assert_eq!(frames.len(), 25, "the reset frame and one per step");
    for (w, h, rgba, delay) in &frames {
        assert_eq!((*w, *h, rgba.len()), (64, 48, 64 * 48 * 4));
        assert_eq!(*delay, 50, "HalfCheetah steps 0.05 s");
    }
    let changed = frames.windows(2).filter(|p| p[0].2 != p[1].2).count();
    assert!(changed >= 20, "{changed} of 24 consecutive frames differ");
    // The last frame carries the caption band: its bottom rows are dark, the first frame's are
    // the floor.
    let bottom_mean = |rgba: &[u8]| {
        let row = 47 * 64 * 4;
        rgba[row..].chunks(4).map(|p| p[0] as f64).sum::<f64>() / 64.0
    };
    assert!(bottom_mean(&frames[24].2) < bottom_mean(&frames[0].2) - 20.0);

    // PenGoal-v1 runs at 100 steps per second: a GIF keeps every second frame.
    let acts = dir.path().join("pen.npy");
    write_npy(&acts, &actions(10, 24, 0.5)).unwrap();
    let gif = dir.path().join("pen.gif");
    let text = ok(&render("PenGoal-v1", &acts, &gif, 40, 30));
    assert!(text.contains("6 frames at 50.0000 fps"), "{text}");
    let frames = gif_frames(&gif);
    assert_eq!(frames.len(), 6);
    assert!(frames.iter().all(|f| f.3 == 20));

    // A still: the last frame.
    let png = dir.path().join("pen.png");
    ok(&render("PenGoal-v1", &acts, &png, 40, 30));
    assert_eq!(png_size(&png), (40, 30));
}

#[test]
fn env_render_rejects_bad_input_with_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let acts = dir.path().join("a.npy");
    write_npy(&acts, &actions(3, 6, 1.0)).unwrap();
    let a = acts.to_str().unwrap();
    let out = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    user_error(
        &run(&[
            "env",
            "render",
            "--env",
            "HalfCheetah-v5",
            "--actions",
            a,
            "--out",
            &out("v.avi"),
        ]),
        ".gif, .mp4",
    );
    user_error(
        &run(&[
            "env",
            "render",
            "--env",
            "Hopper-v5",
            "--actions",
            a,
            "--out",
            &out("v.gif"),
        ]),
        "3-dimensional actions",
    );
    let one = dir.path().join("one.npy");
    write_npy(&one, &actions(3, 1, 1.0)).unwrap();
    user_error(
        &run(&[
            "env",
            "render",
            "--env",
            "Pendulum-v1",
            "--actions",
            one.to_str().unwrap(),
            "--out",
            &out("p.gif"),
        ]),
        "only the MuJoCo tasks",
    );
    user_error(
        &run(&[
            "env",
            "render",
            "--env",
            "HalfCheetah-v5",
            "--actions",
            a,
            "--out",
            &out("v.gif"),
            "--width",
            "2000",
        ]),
        "width 1..=640",
    );
    assert!(!dir.path().join("v.gif").exists() && !dir.path().join("p.gif").exists());
}

#[test]
fn eval_records_the_first_episode_of_a_trained_run() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("run");
    ok(&run(&[
        "train",
        "--algo",
        "sac",
        "--env",
        "Hopper-v5",
        "--steps",
        "300",
        "--seed",
        "1",
        "--out",
        run_dir.to_str().unwrap(),
        "--set",
        "sac.start_steps=200",
        "--set",
        "run.eval_every=300",
        "--set",
        "run.eval_episodes=1",
        "--set",
        "run.threads=1",
    ]));
    let gif = dir.path().join("hopper.gif");
    let text = ok(&run(&[
        "eval",
        "--run",
        run_dir.to_str().unwrap(),
        "--episodes",
        "1",
        "--video",
        gif.to_str().unwrap(),
        "--video-steps",
        "12",
        "--width",
        "48",
        "--height",
        "48",
    ]));
    let line = text
        .lines()
        .find(|l| l.starts_with("video: "))
        .expect(&text);
    // Hopper steps 0.008 s (125 per second): the GIF keeps every third frame, at 41.67 fps.
    assert!(
        line.contains("fps 41.6667") || line.contains("at 41.6667 fps"),
        "{line}"
    );
    let steps: usize = line
        .split("episode of ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|n| n.parse().ok())
        .expect(line);
    assert!((1..=12).contains(&steps), "{line}");
    let frames = gif_frames(&gif);
    assert_eq!(frames.len(), steps.div_ceil(3) + 1, "{line}");
    assert!(frames.iter().all(|f| (f.0, f.1) == (48, 48)));
    user_error(
        &run(&[
            "eval",
            "--run",
            run_dir.to_str().unwrap(),
            "--video",
            dir.path().join("x.webm").to_str().unwrap(),
        ]),
        ".gif, .mp4",
    );
}
