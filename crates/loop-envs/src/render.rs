//! Headless frames of MuJoCo tasks: mujoco-rs's offscreen renderer (an EGL context, no display)
//! drawing [`Env::scene`] from the task's camera.
//!
//! EGL is loaded when the first renderer is made: Debian's `libegl1`, `libegl-mesa0` and
//! `libgl1-mesa-dri` (Mesa's software rasteriser) are enough; `scripts/setup.sh` installs them.

use mujoco_rs::prelude::{MjData, MjModel};
use mujoco_rs::renderer::MjRenderer;
use mujoco_rs::wrappers::mj_model::traits::ModelType;
use mujoco_rs::wrappers::mj_visualization::MjvCamera;

use crate::env::{Env, EnvError};
use crate::mujoco::{CameraView, SceneData};

/// One RGB image, rows top to bottom, 3 bytes per pixel.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub width: usize,
    pub height: usize,
    pub rgb: Vec<u8>,
}

impl Frame {
    /// The pixel at column `x`, row `y` (from the top).
    pub fn pixel(&self, x: usize, y: usize) -> [u8; 3] {
        let i = 3 * (y * self.width + x);
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }
}

/// The largest frame MuJoCo's default offscreen buffer holds (`<visual><global offwidth
/// offheight>`, 640 × 480).
pub const MAX_WIDTH: usize = 640;
pub const MAX_HEIGHT: usize = 480;

/// Renders frames of one task at a fixed size; the GL context is made on the first frame.
pub struct Renderer {
    width: usize,
    height: usize,
    inner: Option<MjRenderer>,
}

impl Renderer {
    /// A renderer of `width` × `height` frames (at most 640 × 480, MuJoCo's default offscreen
    /// buffer).
    pub fn new(width: usize, height: usize) -> Result<Self, EnvError> {
        if width == 0 || height == 0 || width > MAX_WIDTH || height > MAX_HEIGHT {
            return Err(EnvError::Setup(format!(
                "frame size {width}x{height} is out of range: width 1..={MAX_WIDTH}, height \
                 1..={MAX_HEIGHT} (MuJoCo's default offscreen buffer)"
            )));
        }
        Ok(Self {
            width,
            height,
            inner: None,
        })
    }

    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// The current state of `env` as seen by its camera.
    pub fn frame(&mut self, env: &mut dyn Env) -> Result<Frame, EnvError> {
        let id = env.spec().id.clone();
        let scene = env.scene().ok_or_else(|| {
            EnvError::Setup(format!(
                "`{id}` cannot be rendered: only the MuJoCo tasks have a scene to draw"
            ))
        })?;
        let camera = scene.camera;
        match scene.data {
            SceneData::Shared(data) => self.draw(&id, data, camera),
            SceneData::Owned(data) => self.draw(&id, data, camera),
        }
    }

    fn draw<M: ModelType>(
        &mut self,
        id: &str,
        data: &mut MjData<M>,
        view: CameraView,
    ) -> Result<Frame, EnvError> {
        let failed = |what: &str, e: &dyn std::fmt::Debug| {
            EnvError::Setup(format!(
                "rendering `{id}` failed ({what}: {e:?}); headless rendering needs EGL with \
                 Mesa: sudo apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri (scripts/setup.sh \
                 does)"
            ))
        };
        if self.inner.is_none() {
            let renderer = MjRenderer::builder()
                .width(self.width as u32)
                .height(self.height as u32)
                .rgb(true)
                .depth(false)
                .build(data.model())
                .map_err(|e| failed("no offscreen context", &e))?;
            self.inner = Some(renderer);
        }
        let renderer = self.inner.as_mut().expect("made above");
        renderer.set_camera(camera(data.model(), view));
        renderer
            .sync_data(data)
            .map_err(|e| failed("scene update", &e))?;
        renderer.render().map_err(|e| failed("draw", &e))?;
        let flat = renderer
            .rgb_flat()
            .ok_or_else(|| failed("read", &"no RGB buffer"))?;
        // mujoco-rs hands the rows over top to bottom already.
        Ok(Frame {
            width: self.width,
            height: self.height,
            rgb: flat.to_vec(),
        })
    }
}

fn camera(model: &MjModel, view: CameraView) -> MjvCamera {
    let mut camera = match view.track_body {
        Some(body) => MjvCamera::new_tracking(body),
        None => MjvCamera::new_free(model),
    };
    camera.distance = view.distance;
    camera.azimuth = view.azimuth;
    camera.elevation = view.elevation;
    for (l, o) in camera.lookat.iter_mut().zip(view.lookat) {
        *l += o;
    }
    camera
}
