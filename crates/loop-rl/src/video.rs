//! Videos of episodes: one frame per environment step from [`loop_envs::render`], played at the
//! task's own rate (1 / [`Env::step_seconds`]), the episode's return (and cost, on tasks with one)
//! written on the last frame. Formats by the file's extension:
//!
//! - `.gif`: encoded here (the `gif` crate); browsers hold a GIF frame at least 20 ms, so a task
//!   faster than 50 steps per second keeps every k-th frame (the smallest k that slows it to 50).
//! - `.mp4`: H.264 by `ffmpeg` from `PATH` (Debian's `ffmpeg`), every frame.
//! - `.png`: the last frame only, as a still.
//!
//! Frames stream to the encoder as they are drawn; the file appears only once complete.

use std::io::Write;
use std::path::Path;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::{Arc, Mutex};

use loop_envs::Env;
use loop_envs::render::{Frame, Renderer};
use ndarray::Array2;
use plotters::prelude::*;

use crate::error::{Error, Result};
use crate::io::write_file_atomic;
use crate::rollout::check_actions;

/// Default frame size of `--video` (within MuJoCo's default 640 × 480 offscreen buffer).
pub const DEFAULT_WIDTH: usize = 480;
pub const DEFAULT_HEIGHT: usize = 360;
/// The fastest frame rate a GIF plays faithfully.
pub const GIF_MAX_FPS: f64 = 50.0;

/// The video formats, from a file name's extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VideoFormat {
    Gif,
    Mp4,
    Png,
}

impl VideoFormat {
    pub fn from_path(path: &Path) -> Result<Self> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        match ext.as_deref() {
            Some("gif") => Ok(Self::Gif),
            Some("mp4") => Ok(Self::Mp4),
            Some("png") => Ok(Self::Png),
            _ => Err(Error::Input(format!(
                "{}: name the video .gif, .mp4 (needs ffmpeg) or .png (the last frame)",
                path.display()
            ))),
        }
    }
}

/// What a recorded episode was.
#[derive(Debug, Clone, PartialEq)]
pub struct Recorded {
    pub steps: usize,
    pub episode_return: f64,
    pub episode_cost: f64,
    /// Frames written (the first shows the reset state).
    pub frames: usize,
    /// Frames per second of the file.
    pub fps: f64,
}

/// Receives the frames of one episode.
trait Sink {
    fn push(&mut self, frame: &Frame) -> Result<()>;
    fn finish(self: Box<Self>) -> Result<()>;
}

/// The GIF file, shared with the encoder: the encoder writes its trailer when dropped, and the
/// flush after that must still report a full disk.
#[derive(Clone)]
struct SharedFile(Arc<Mutex<std::io::BufWriter<std::fs::File>>>);

impl Write for SharedFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.lock().expect("not poisoned").write(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.0.lock().expect("not poisoned").flush()
    }
}

struct GifSink {
    encoder: gif::Encoder<SharedFile>,
    file: SharedFile,
    /// Centiseconds per frame (GIF's unit).
    delay_cs: u16,
}

/// NeuQuant's sampling factor for the palette of each frame (1 best and slowest, 30 fastest).
const GIF_QUANTIZER_SPEED: i32 = 20;

impl Sink for GifSink {
    fn push(&mut self, frame: &Frame) -> Result<()> {
        let mut f = gif::Frame::from_rgb_speed(
            frame.width as u16,
            frame.height as u16,
            &frame.rgb,
            GIF_QUANTIZER_SPEED,
        );
        f.delay = self.delay_cs;
        self.encoder
            .write_frame(&f)
            .map_err(|e| Error::Input(format!("GIF encoding failed: {e}")))
    }
    fn finish(self: Box<Self>) -> Result<()> {
        let GifSink {
            encoder, mut file, ..
        } = *self;
        // Writes the trailer; the flush after it must still report a full disk.
        encoder
            .into_inner()
            .map_err(|e| Error::Input(format!("GIF: {e}")))?;
        file.flush().map_err(|e| Error::Input(format!("GIF: {e}")))
    }
}

struct FfmpegSink {
    child: Child,
    stdin: Option<ChildStdin>,
}

impl Sink for FfmpegSink {
    fn push(&mut self, frame: &Frame) -> Result<()> {
        let stdin = self.stdin.as_mut().expect("open until finish");
        stdin
            .write_all(&frame.rgb)
            .map_err(|e| Error::Input(format!("ffmpeg stopped reading frames: {e}")))
    }
    fn finish(mut self: Box<Self>) -> Result<()> {
        drop(self.stdin.take());
        let out = self
            .child
            .wait_with_output()
            .map_err(|e| Error::Input(format!("ffmpeg: {e}")))?;
        if out.status.success() {
            Ok(())
        } else {
            Err(Error::Input(format!(
                "ffmpeg failed ({}): {}",
                out.status,
                String::from_utf8_lossy(&out.stderr).trim()
            )))
        }
    }
}

struct PngSink {
    path: std::path::PathBuf,
    last: Option<Frame>,
}

impl Sink for PngSink {
    fn push(&mut self, frame: &Frame) -> Result<()> {
        self.last = Some(frame.clone());
        Ok(())
    }
    fn finish(self: Box<Self>) -> Result<()> {
        let f = self.last.expect("at least the reset frame");
        write_png(&self.path, &f.rgb, f.width as u32, f.height as u32)
    }
}

fn open_sink(
    format: VideoFormat,
    tmp: &Path,
    size: (usize, usize),
    fps: f64,
) -> Result<Box<dyn Sink>> {
    Ok(match format {
        VideoFormat::Gif => {
            let file = std::fs::File::create(tmp)
                .map_err(|e| Error::Input(format!("{}: {e}", tmp.display())))?;
            let file = SharedFile(Arc::new(Mutex::new(std::io::BufWriter::new(file))));
            let gif_err = |e: gif::EncodingError| Error::Input(format!("GIF: {e}"));
            let mut encoder = gif::Encoder::new(file.clone(), size.0 as u16, size.1 as u16, &[])
                .map_err(gif_err)?;
            encoder.set_repeat(gif::Repeat::Infinite).map_err(gif_err)?;
            Box::new(GifSink {
                encoder,
                file,
                delay_cs: (100.0 / fps).round() as u16,
            })
        }
        VideoFormat::Mp4 => {
            let mut child = Command::new("ffmpeg")
                .args(["-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s"])
                .arg(format!("{}x{}", size.0, size.1))
                .arg("-framerate")
                .arg(format!("{fps}"))
                .args(["-i", "-", "-pix_fmt", "yuv420p", "-vcodec", "libx264", "-f", "mp4"])
                .arg(tmp)
                .stdin(Stdio::piped())
                .stdout(Stdio::null())
                .stderr(Stdio::piped())
                .spawn()
                .map_err(|e| {
                    Error::Input(format!(
                        "writing .mp4 needs ffmpeg on PATH ({e}): sudo apt-get install ffmpeg, or name the video .gif"
                    ))
                })?;
            let stdin = child.stdin.take();
            Box::new(FfmpegSink { child, stdin })
        }
        VideoFormat::Png => Box::new(PngSink {
            path: tmp.to_path_buf(),
            last: None,
        }),
    })
}

/// `rgb` (`width` × `height` × 3 bytes) as an 8-bit RGB PNG file at `path`.
pub(crate) fn write_png(path: &Path, rgb: &[u8], width: u32, height: u32) -> Result<()> {
    let png_err = |e: png::EncodingError| Error::Input(format!("{}: PNG: {e}", path.display()));
    let file = std::fs::File::create(path)
        .map_err(|e| Error::Input(format!("{}: {e}", path.display())))?;
    let mut w = std::io::BufWriter::new(file);
    let mut enc = png::Encoder::new(&mut w, width, height);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut writer = enc.write_header().map_err(png_err)?;
    writer.write_image_data(rgb).map_err(png_err)?;
    writer.finish().map_err(png_err)?;
    w.flush()
        .map_err(|e| Error::Input(format!("{}: {e}", path.display())))
}

/// Writes `text` in a dark band along the frame's bottom edge.
pub fn caption(frame: &mut Frame, text: &str) -> Result<()> {
    crate::report::plot::ensure_font()?;
    let (w, h) = (frame.width as u32, frame.height as u32);
    let size = (h as f64 / 16.0).max(10.0);
    let band = (size * 1.6) as i32;
    let root = BitMapBackend::with_buffer(&mut frame.rgb, (w, h)).into_drawing_area();
    let draw = |e: DrawingAreaErrorKind<_>| Error::Input(format!("caption: {e}"));
    root.draw(&Rectangle::new(
        [(0, h as i32 - band), (w as i32, h as i32)],
        RGBColor(20, 20, 20).mix(0.75).filled(),
    ))
    .map_err(draw)?;
    root.draw(&Text::new(
        text.to_string(),
        ((size * 0.5) as i32, h as i32 - band + (size * 0.3) as i32),
        ("sans-serif", size).into_font().color(&WHITE),
    ))
    .map_err(draw)?;
    root.present().map_err(draw)?;
    Ok(())
}

/// A policy for [`record_policy`] behind a box, for callers that pick one of several agents.
pub type BoxedPolicy<'a> = Box<dyn FnMut(&[f64], bool, &mut [f32]) -> Result<()> + 'a>;

/// Steps of the episode: the policy's choice, or a fixed action sequence.
enum Driver<'a, P> {
    Policy(P),
    Actions(&'a Array2<f32>),
}

/// Records one episode of `policy(obs, new_episode, action)` from a reset with `seed` into `path`,
/// its first `max_steps` steps when given.
pub fn record_policy(
    env: &mut dyn Env,
    renderer: &mut Renderer,
    seed: u64,
    max_steps: Option<usize>,
    path: &Path,
    policy: impl FnMut(&[f64], bool, &mut [f32]) -> Result<()>,
) -> Result<Recorded> {
    let obs = env.reset(Some(seed));
    record(env, renderer, obs, path, max_steps, Driver::Policy(policy))
}

/// Records `actions` (rows of [T, act_dim]) from a reset with `seed`, or from `init_state` when
/// given, into `path`; steps on past a termination, as `env rollout` does.
pub fn record_actions(
    env: &mut dyn Env,
    renderer: &mut Renderer,
    seed: u64,
    init_state: Option<&[f64]>,
    actions: &Array2<f32>,
    path: &Path,
) -> Result<Recorded> {
    check_actions(&env.spec().id, env.spec().act_dim(), actions)?;
    let mut obs = env.reset(Some(seed));
    if let Some(state) = init_state {
        obs = env.set_state(state)?;
    }
    record(
        env,
        renderer,
        obs,
        path,
        None,
        Driver::<fn(&[f64], bool, &mut [f32]) -> Result<()>>::Actions(actions),
    )
}

fn record<P: FnMut(&[f64], bool, &mut [f32]) -> Result<()>>(
    env: &mut dyn Env,
    renderer: &mut Renderer,
    mut obs: Vec<f64>,
    path: &Path,
    max_steps: Option<usize>,
    mut driver: Driver<'_, P>,
) -> Result<Recorded> {
    let format = VideoFormat::from_path(path)?;
    let id = env.spec().id.clone();
    // The reset state's frame first: a task without a scene fails here, naming why.
    let mut held = renderer.frame(env)?;
    let seconds = env
        .step_seconds()
        .ok_or_else(|| Error::Input(format!("`{id}` has no clock to set a video's frame rate")))?;
    let task_fps = 1.0 / seconds;
    let every = if format == VideoFormat::Gif && task_fps > GIF_MAX_FPS {
        (task_fps / GIF_MAX_FPS).ceil() as usize
    } else {
        1
    };
    let fps = task_fps / every as f64;
    let limit = env.spec().max_episode_steps;
    let has_cost = loop_envs::registry::has_cost(&id);
    let mut action = vec![0f32; env.spec().act_dim()];
    let size = renderer.size();
    let mut result = Recorded {
        steps: 0,
        episode_return: 0.0,
        episode_cost: 0.0,
        frames: 0,
        fps,
    };
    write_file_atomic(path, |tmp| {
        let mut sink = open_sink(format, tmp, size, fps)?;
        loop {
            let more = match &mut driver {
                Driver::Policy(policy) => {
                    policy(&obs, result.steps == 0, &mut action)?;
                    true
                }
                Driver::Actions(actions) if result.steps < actions.nrows() => {
                    let row = actions.row(result.steps);
                    action.iter_mut().zip(row).for_each(|(a, v)| *a = *v);
                    true
                }
                Driver::Actions(_) => false,
            };
            if !more {
                break;
            }
            let step = env.step(&action);
            result.steps += 1;
            result.episode_return += step.reward;
            result.episode_cost += step.cost;
            // The frame before this step is final now: hand it over (every k-th for GIFs).
            if (result.steps - 1).is_multiple_of(every) {
                sink.push(&held)?;
                result.frames += 1;
            }
            held = renderer.frame(env)?;
            let over =
                step.terminated || step.truncated || limit.is_some_and(|l| result.steps >= l);
            if (over && matches!(driver, Driver::Policy(_)))
                || max_steps.is_some_and(|m| result.steps >= m)
            {
                break;
            }
            obs = step.obs;
        }
        let mut text = format!(
            "{id}  return {:.1}  ({} steps)",
            result.episode_return, result.steps
        );
        if has_cost {
            text.push_str(&format!("  cost {:.1}", result.episode_cost));
        }
        caption(&mut held, &text)?;
        sink.push(&held)?;
        result.frames += 1;
        sink.finish()
    })?;
    Ok(result)
}
