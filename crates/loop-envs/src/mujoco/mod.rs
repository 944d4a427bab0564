//! MuJoCo locomotion tasks with the semantics of Gymnasium 1.4.0's `*_v5.py` environments, on
//! MuJoCo 3.17.0 through `mujoco-rs` 7.0.0.
//!
//! Every task steps the same way Gymnasium's `MujocoEnv` does: the action (float32) is written,
//! unclipped, into `ctrl` (MuJoCo clamps it through `ctrlrange`), `mj_step` runs `frame_skip` times,
//! then `mj_rnePostConstraint` fills `cfrc_ext`. A reset is `mj_resetData`, a noisy `qpos`/`qvel`
//! around the model's default pose, and `mj_forward`. Rewards follow numpy's arithmetic exactly,
//! including float32 control costs with numpy's pairwise summation (see [`numpy`]), so that
//! observations, rewards and `terminated` match Gymnasium bit for bit on the same state and actions.
//! Reset noise has Gymnasium's distributions but comes from our own seeded generator.
//!
//! The XML models are read from Gymnasium 1.4.0's installed assets (`scripts/setup.sh` puts them
//! under `.deps/py`); `LOOP_RL_MUJOCO_ASSETS` names another directory.

pub mod adroit;
mod ant;
pub mod dclaw;
mod humanoid;
mod inverted_pendulum;
mod locomotion;
pub mod numpy;
pub mod safety;

use std::marker::PhantomData;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Once};

use mujoco_rs::mujoco_c;
use mujoco_rs::prelude::{
    MjData, MjLogMessage, MjModel, MjtLogLevel, MjtLogTopic, log_config, set_log_config,
    set_log_handler,
};
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use rand_pcg::Pcg64;

use crate::env::{Env, EnvError, EnvSpec, Step, TaskFns, check_state};
use crate::space::BoxSpace;

pub use ant::{Ant, AntTerminal, AntTruncatedObs};
pub use humanoid::{Humanoid, HumanoidTerminal, HumanoidTruncatedObs};
pub use inverted_pendulum::{InvertedPendulum, InvertedPendulumTerminal};
pub use locomotion::{
    HalfCheetah, Hopper, HopperTerminal, Swimmer, SwimmerFixed, Walker2d, Walker2dTerminal,
};

/// The MuJoCo version that mujoco-rs 7.0.0's bindings were generated for, as `mj_version()`.
pub const MUJOCO_VERSION: i32 = mujoco_c::mjVERSION_HEADER as i32;
/// The Gymnasium release whose v5 task definitions and XML models these tasks follow.
pub const GYMNASIUM_VERSION: &str = "1.4.0";
/// Environment variable naming a directory of Gymnasium's MuJoCo XML assets.
pub const ASSETS_ENV: &str = "LOOP_RL_MUJOCO_ASSETS";
/// Episode length of every v5 locomotion task (truncation, not termination).
pub const MAX_EPISODE_STEPS: usize = 1000;

const SETUP_HINT: &str = "run scripts/setup.sh (it installs gymnasium==1.4.0 and mujoco==3.17.0 \
into .deps/py and links .deps/mujoco/lib) and rebuild";

/// Renders a MuJoCo version number (`3017000`) as `3.17.0`.
fn version_string(v: i32) -> String {
    format!("{}.{}.{}", v / 1_000_000, (v / 1000) % 1000, v % 1000)
}

/// Checks a linked MuJoCo version number against the one the bindings expect.
pub fn check_version(linked: i32) -> Result<(), EnvError> {
    if linked == MUJOCO_VERSION {
        Ok(())
    } else {
        Err(EnvError::Setup(format!(
            "the MuJoCo library loaded at run time is version {}, but loop-envs (mujoco-rs 7.0.0) \
             needs exactly {}: {SETUP_HINT}, so that the binary links \
             .deps/mujoco/lib/libmujoco.so.{}",
            version_string(linked),
            version_string(MUJOCO_VERSION),
            version_string(MUJOCO_VERSION),
        )))
    }
}

/// The version number of the MuJoCo library this process has loaded.
pub fn linked_version() -> i32 {
    // SAFETY: `mj_version` only returns a constant of the loaded library.
    unsafe { mujoco_c::mj_version() }
}

/// The directory the XML models are read from.
pub fn assets_dir() -> PathBuf {
    dir_from_env(
        ASSETS_ENV,
        concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../.deps/py/gymnasium/envs/mujoco/assets"
        ),
    )
}

/// The directory that environment variable `var` names, or `default` when it is unset or empty.
pub(crate) fn dir_from_env(var: &str, default: &str) -> PathBuf {
    match std::env::var_os(var) {
        Some(dir) if !dir.is_empty() => PathBuf::from(dir),
        _ => PathBuf::from(default),
    }
}

/// Loads a Gymnasium model by file name, after checking the MuJoCo version (mujoco-rs would
/// otherwise panic inside the load).
pub fn load_model(id: &str, xml: &str) -> Result<Arc<MjModel>, EnvError> {
    load_model_in(&assets_dir(), id, xml)
}

/// [`load_model`] from a given assets directory.
pub fn load_model_in(dir: &Path, id: &str, xml: &str) -> Result<Arc<MjModel>, EnvError> {
    check_version(linked_version())?;
    quiet_log_file();
    let path = dir.join(xml);
    if !path.is_file() {
        return Err(EnvError::Setup(format!(
            "MuJoCo model `{xml}` for `{id}` not found at {}: {SETUP_HINT} (the models come with \
             gymnasium=={GYMNASIUM_VERSION}), or set {ASSETS_ENV} to a directory holding \
             Gymnasium {GYMNASIUM_VERSION}'s MuJoCo assets",
            path.display()
        )));
    }
    MjModel::from_xml(&path).map(Arc::new).map_err(|e| {
        EnvError::Setup(format!(
            "MuJoCo could not load `{}` for `{id}`: {e:?}",
            path.display()
        ))
    })
}

/// MuJoCo's default log handler appends every warning (e.g. half_cheetah.xml's deprecated
/// `settotalmass`) to `MUJOCO_LOG.TXT` in the working directory; we keep the console message only.
/// Done once, before this crate loads its first model.
fn quiet_log_file() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        let config = log_config().with_logto_file(false);
        // SAFETY: runs once, before this crate has created any MuJoCo object, while every other
        // thread that wants one waits on the `Once`.
        unsafe { set_log_config(config) };
    });
}

/// Makes MuJoCo print each distinct warning once per process, on stderr, instead of at every
/// model load: a run loads its task's model for every environment it makes (training,
/// evaluation, datasets), and half_cheetah.xml's deprecated `settotalmass` would otherwise
/// repeat each time. Errors print as before (and end the process, as MuJoCo requires); info
/// messages print only when untopiced, as MuJoCo's own handler does.
///
/// For programs that own the process (the CLI). A library loaded into another program (the
/// Python bindings, beside the `mujoco` package's own handlers) leaves MuJoCo's handler alone.
///
/// # Safety
/// Call before any other thread exists or anything has used MuJoCo (first thing in `main`).
pub unsafe fn print_each_warning_once() {
    // SAFETY: the caller guarantees that no other thread uses MuJoCo yet.
    unsafe { set_log_handler(print_once) };
}

/// The messages [`print_once`] has printed (level and text).
static PRINTED: std::sync::Mutex<std::collections::BTreeSet<String>> =
    std::sync::Mutex::new(std::collections::BTreeSet::new());

/// The log handler of [`print_each_warning_once`]. Runs across MuJoCo's FFI boundary, where a
/// panic aborts: nothing here unwraps.
fn print_once(message: &MjLogMessage) {
    let label = match message.level() {
        MjtLogLevel::mjLOG_DEBUG => return,
        MjtLogLevel::mjLOG_INFO if message.topic() != MjtLogTopic::mjTOPIC_NONE => return,
        MjtLogLevel::mjLOG_INFO => "INFO",
        MjtLogLevel::mjLOG_WARNING => "WARNING",
        MjtLogLevel::mjLOG_ERROR => "ERROR",
    };
    let mut text = format!("MuJoCo {label}: {}", message.subject());
    if let Some(body) = message.body().filter(|b| !b.is_empty()) {
        text.push('\n');
        text.push_str(body);
    }
    let first = PRINTED
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
        .insert(text.clone());
    if first || message.level() == MjtLogLevel::mjLOG_ERROR {
        use std::io::Write as _;
        // Not eprintln!, which panics when stderr is closed.
        let _ = writeln!(std::io::stderr(), "{text}");
    }
}

/// A MuJoCo model and its data, stepped as Gymnasium's `MujocoEnv` steps them.
pub struct Sim {
    data: MjData<Arc<MjModel>>,
    frame_skip: usize,
    dt: f64,
    init_qpos: Vec<f64>,
    init_qvel: Vec<f64>,
}

impl Sim {
    fn new(id: &str, xml: &str, frame_skip: usize) -> Result<Self, EnvError> {
        let model = load_model(id, xml)?;
        let data = MjData::try_new(model).map_err(|e| {
            EnvError::Setup(format!("MuJoCo could not allocate data for `{id}`: {e:?}"))
        })?;
        let dt = data.model().opt().timestep * frame_skip as f64;
        let init_qpos = data.qpos().to_vec();
        let init_qvel = data.qvel().to_vec();
        Ok(Self {
            data,
            frame_skip,
            dt,
            init_qpos,
            init_qvel,
        })
    }

    /// Seconds per environment step: `timestep * frame_skip`.
    pub fn dt(&self) -> f64 {
        self.dt
    }
    pub fn data(&self) -> &MjData<Arc<MjModel>> {
        &self.data
    }
    pub fn model(&self) -> &MjModel {
        self.data.model()
    }
    pub fn nq(&self) -> usize {
        self.init_qpos.len()
    }
    pub fn nv(&self) -> usize {
        self.init_qvel.len()
    }
    pub fn nu(&self) -> usize {
        self.data.ctrl().len()
    }

    /// Writes the action into `ctrl` (widened to f64, not clipped), steps `frame_skip` times and
    /// computes the post-constraint quantities (`cfrc_ext`).
    fn do_simulation(&mut self, action: &[f32]) {
        for (c, a) in self.data.ctrl_mut().iter_mut().zip(action) {
            *c = *a as f64;
        }
        for _ in 0..self.frame_skip {
            self.data.step();
        }
        self.data.rne_post_constraint();
    }

    /// Gymnasium's `set_state`: writes `qpos` and `qvel`, then `mj_forward`.
    fn set_qpos_qvel(&mut self, qpos: &[f64], qvel: &[f64]) {
        self.data.qpos_mut().copy_from_slice(qpos);
        self.data.qvel_mut().copy_from_slice(qvel);
        self.data.forward();
    }
}

/// Where a video's camera looks from: tracking a body (MuJoCo's tracking camera, which follows
/// it), or free around the model's centre (`lookat` added to it). Angles in degrees.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraView {
    /// The body to follow; `None` for a free camera.
    pub track_body: Option<usize>,
    pub distance: f64,
    pub azimuth: f64,
    pub elevation: f64,
    /// Offset of the point looked at (from the tracked body, or from the model's centre).
    pub lookat: [f64; 3],
}

impl CameraView {
    /// A side view following `body` at `distance`.
    pub const fn track(body: usize, distance: f64) -> Self {
        Self {
            track_body: Some(body),
            distance,
            azimuth: 90.0,
            elevation: -20.0,
            lookat: [0.0; 3],
        }
    }
    /// A fixed view of the model's centre.
    pub const fn free(distance: f64, azimuth: f64, elevation: f64) -> Self {
        Self {
            track_body: None,
            distance,
            azimuth,
            elevation,
            lookat: [0.0; 3],
        }
    }
}

/// A task's MuJoCo data, whichever way it owns its model.
pub enum SceneData<'a> {
    Shared(&'a mut MjData<Arc<MjModel>>),
    Owned(&'a mut MjData<Box<MjModel>>),
}

/// What [`crate::render::Renderer`] draws: the current MuJoCo state and the task's camera.
pub struct Scene<'a> {
    pub data: SceneData<'a>,
    pub camera: CameraView,
}

/// How a task perturbs the default pose at reset (`scale` is Gymnasium's `reset_noise_scale`).
#[derive(Debug, Clone, Copy)]
pub enum ResetNoise {
    /// `qpos + U(-scale, scale)`, `qvel + U(-scale, scale)`.
    Uniform(f64),
    /// `qpos + U(-scale, scale)`, `qvel + scale * N(0, 1)`.
    UniformNormal(f64),
}

/// What distinguishes one task: its model, observation, reward and termination. Implemented by
/// zero-sized marker types; [`MujocoEnv`] does the rest.
pub trait Task: Send + 'static {
    const ID: &'static str;
    const XML: &'static str;
    const FRAME_SKIP: usize;
    const NOISE: ResetNoise;
    /// The Python file whose semantics the task follows, for [`EnvSpec::source`].
    const SOURCE: &'static str;
    /// The camera of its videos (default: a side view following the root body).
    const CAMERA: CameraView = CameraView::track(1, 4.0);
    /// The position whose finite difference over a step is the forward velocity.
    fn position(sim: &Sim) -> [f64; 2];
    /// Appends the observation of the current state to `obs` (which is empty).
    fn observe(sim: &Sim, obs: &mut Vec<f64>);
    /// Reward and `terminated` after a step; `velocity` is `(after - before) / dt` of
    /// [`Task::position`], `obs` the new observation.
    fn outcome(sim: &Sim, velocity: [f64; 2], action: &[f32], obs: &[f64]) -> (f64, bool);
    fn task_fns() -> Arc<dyn TaskFns>;
}

/// A MuJoCo task as an [`Env`].
pub struct MujocoEnv<T: Task> {
    spec: EnvSpec,
    sim: Sim,
    rng: Pcg64,
    fns: Arc<dyn TaskFns>,
    task: PhantomData<T>,
}

impl<T: Task> MujocoEnv<T> {
    pub(crate) fn new() -> Result<Self, EnvError> {
        let sim = Sim::new(T::ID, T::XML, T::FRAME_SKIP)?;
        let mut obs = Vec::new();
        T::observe(&sim, &mut obs);
        let (low, high) = sim
            .model()
            .actuator_ctrlrange()
            .iter()
            .map(|r| (r[0] as f32 as f64, r[1] as f32 as f64))
            .unzip();
        let spec = EnvSpec {
            id: T::ID.into(),
            source: format!(
                "Gymnasium {GYMNASIUM_VERSION} {} on MuJoCo {}",
                T::SOURCE,
                version_string(MUJOCO_VERSION)
            ),
            observation_space: BoxSpace::unbounded(obs.len()),
            action_space: BoxSpace::new(low, high),
            max_episode_steps: Some(MAX_EPISODE_STEPS),
            state_dim: Some(sim.nq() + sim.nv()),
        };
        Ok(Self {
            spec,
            sim,
            rng: Pcg64::seed_from_u64(0),
            fns: T::task_fns(),
            task: PhantomData,
        })
    }

    pub(crate) fn boxed() -> Result<Box<dyn Env>, EnvError> {
        Ok(Box::new(Self::new()?))
    }

    /// The simulator (read-only), e.g. for tests and diagnostics.
    pub fn sim(&self) -> &Sim {
        &self.sim
    }

    fn obs(&self) -> Vec<f64> {
        let mut obs = Vec::with_capacity(self.spec.obs_dim());
        T::observe(&self.sim, &mut obs);
        obs
    }
}

impl<T: Task> Env for MujocoEnv<T> {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: Option<u64>) -> Vec<f64> {
        if let Some(seed) = seed {
            self.rng = Pcg64::seed_from_u64(seed);
        }
        self.sim.data.reset();
        let (scale, normal_qvel) = match T::NOISE {
            ResetNoise::Uniform(s) => (s, false),
            ResetNoise::UniformNormal(s) => (s, true),
        };
        let qpos: Vec<f64> = self
            .sim
            .init_qpos
            .iter()
            .map(|q| q + self.rng.random_range(-scale..scale))
            .collect();
        let qvel: Vec<f64> = self
            .sim
            .init_qvel
            .iter()
            .map(|v| {
                if normal_qvel {
                    let z: f64 = self.rng.sample(StandardNormal);
                    v + scale * z
                } else {
                    v + self.rng.random_range(-scale..scale)
                }
            })
            .collect();
        self.sim.set_qpos_qvel(&qpos, &qvel);
        self.obs()
    }

    fn step(&mut self, action: &[f32]) -> Step {
        assert_eq!(
            action.len(),
            self.sim.nu(),
            "{} takes a {}-dimensional action",
            T::ID,
            self.sim.nu()
        );
        let before = T::position(&self.sim);
        self.sim.do_simulation(action);
        let after = T::position(&self.sim);
        let dt = self.sim.dt;
        let velocity = [(after[0] - before[0]) / dt, (after[1] - before[1]) / dt];
        let obs = self.obs();
        let (reward, terminated) = T::outcome(&self.sim, velocity, action, &obs);
        Step {
            obs,
            reward,
            cost: 0.0,
            terminated,
            truncated: false,
        }
    }

    fn state(&self) -> Option<Vec<f64>> {
        let d = &self.sim.data;
        Some(d.qpos().iter().chain(d.qvel()).copied().collect())
    }

    fn set_state(&mut self, state: &[f64]) -> Result<Vec<f64>, EnvError> {
        check_state(&self.spec, state)?;
        let (qpos, qvel) = state.split_at(self.sim.nq());
        self.sim.set_qpos_qvel(qpos, qvel);
        Ok(self.obs())
    }

    fn task_fns(&self) -> Arc<dyn TaskFns> {
        self.fns.clone()
    }

    fn is_terminal(&self, obs: &[f32], out: &mut [bool]) {
        self.fns.is_terminal(obs, out)
    }

    fn cost(&self, obs: &[f32], out: &mut [f32]) {
        self.fns.cost(obs, out)
    }

    fn step_seconds(&self) -> Option<f64> {
        Some(self.sim.dt)
    }

    fn scene(&mut self) -> Option<Scene<'_>> {
        Some(Scene {
            data: SceneData::Shared(&mut self.sim.data),
            camera: T::CAMERA,
        })
    }
}

/// Builders for the registry, one per task id.
pub fn half_cheetah() -> Result<Box<dyn Env>, EnvError> {
    MujocoEnv::<HalfCheetah>::boxed()
}
pub fn hopper() -> Result<Box<dyn Env>, EnvError> {
    MujocoEnv::<Hopper>::boxed()
}
pub fn walker2d() -> Result<Box<dyn Env>, EnvError> {
    MujocoEnv::<Walker2d>::boxed()
}
pub fn ant() -> Result<Box<dyn Env>, EnvError> {
    MujocoEnv::<Ant>::boxed()
}
pub fn ant_truncated_obs() -> Result<Box<dyn Env>, EnvError> {
    MujocoEnv::<AntTruncatedObs>::boxed()
}
pub fn swimmer() -> Result<Box<dyn Env>, EnvError> {
    MujocoEnv::<Swimmer>::boxed()
}
pub fn swimmer_fixed() -> Result<Box<dyn Env>, EnvError> {
    MujocoEnv::<SwimmerFixed>::boxed()
}
pub fn inverted_pendulum() -> Result<Box<dyn Env>, EnvError> {
    MujocoEnv::<InvertedPendulum>::boxed()
}
pub fn humanoid() -> Result<Box<dyn Env>, EnvError> {
    MujocoEnv::<Humanoid>::boxed()
}
pub fn humanoid_truncated_obs() -> Result<Box<dyn Env>, EnvError> {
    MujocoEnv::<HumanoidTruncatedObs>::boxed()
}

/// Builds a task without wrappers.
pub type Builder = fn() -> Result<Box<dyn Env>, EnvError>;

/// Every MuJoCo task: id and builder, in listing order.
pub fn tasks() -> [(&'static str, Builder); 10] {
    [
        (HalfCheetah::ID, half_cheetah),
        (Hopper::ID, hopper),
        (Walker2d::ID, walker2d),
        (Ant::ID, ant),
        (AntTruncatedObs::ID, ant_truncated_obs),
        (Swimmer::ID, swimmer),
        (SwimmerFixed::ID, swimmer_fixed),
        (InvertedPendulum::ID, inverted_pendulum),
        (Humanoid::ID, humanoid),
        (HumanoidTruncatedObs::ID, humanoid_truncated_obs),
    ]
}

/// Mid-point and half-width of each actuator's control range, the affine map `mid + a · half`
/// of actions in [−1, 1] that the Adroit and D'Claw tasks use. The model must have exactly `N`
/// actuators (the callers check it first).
pub(crate) fn ctrl_mid_half_range<const N: usize>(model: &MjModel) -> ([f64; N], [f64; N]) {
    let mut mid = [0.0; N];
    let mut half = [0.0; N];
    for (i, r) in model.actuator_ctrlrange().iter().enumerate() {
        mid[i] = (r[0] + r[1]) / 2.0;
        half[i] = 0.5 * (r[1] - r[0]);
    }
    (mid, half)
}

/// Applies a per-row predicate to a batch of observations (`out.len()` rows).
pub(crate) fn rows(obs: &[f32], out: &mut [bool], f: impl Fn(&[f32]) -> bool) {
    if out.is_empty() {
        return;
    }
    let dim = obs.len() / out.len();
    assert_eq!(
        dim * out.len(),
        obs.len(),
        "is_terminal: {} values do not split into {} rows",
        obs.len(),
        out.len()
    );
    for (row, o) in obs.chunks_exact(dim).zip(out.iter_mut()) {
        *o = f(row);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn version_mismatch_is_an_error_naming_the_fix() {
        assert!(check_version(MUJOCO_VERSION).is_ok());
        let msg = check_version(3_016_001).unwrap_err().to_string();
        assert!(msg.contains("3.16.1"), "{msg}");
        assert!(msg.contains("3.17.0"), "{msg}");
        assert!(msg.contains("scripts/setup.sh"), "{msg}");
    }

    #[test]
    fn missing_model_file_is_an_error_naming_the_fix() {
        let dir = std::env::temp_dir().join("loop-envs-no-mujoco-assets");
        let msg = load_model_in(&dir, "Hopper-v5", "hopper.xml")
            .unwrap_err()
            .to_string();
        assert!(msg.contains("hopper.xml"), "{msg}");
        assert!(msg.contains("scripts/setup.sh"), "{msg}");
        assert!(msg.contains(ASSETS_ENV), "{msg}");
    }

    #[test]
    fn linked_library_is_the_expected_version() {
        assert_eq!(linked_version(), 3_017_000);
    }
}
