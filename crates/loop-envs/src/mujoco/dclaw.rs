//! `Claw-v1`: the three-fingered D'Claw turning a three-pronged valve to a goal angle, the
//! LOOP paper's Claw task (appendix C.2: "the Claw-v1 environment from Nagabandi et al. using the
//! original implementation"), with the semantics of PDDM's `DClawTurnEnv`
//! (google-research/pddm, `pddm/envs/dclaw/dclaw_turn_env.py`) on MuJoCo 3.17.0.
//!
//! - **Model**: ROBEL 0.1.2's `dclaw3xh_valve3_v0.xml` and the files it includes (the PyPI wheel
//!   `robel==0.1.2`, installed by `scripts/setup.sh` without its dependencies and never
//!   imported). It compiles to the same model as PDDM's own `dclaw_valve3.xml`: 9 position-servo
//!   joints (gain 2), a 9-joint visual overlay, the valve's hinge (19 qpos), 2.5 ms steps, Newton
//!   solver with 50 iterations and elliptic cones. ROBEL's files put a licence comment before
//!   their XML declaration, which MuJoCo's parser rejects, so the loader inlines the includes
//!   itself ([`load_claw_model_in`]).
//! - **Step** (PDDM's `Robot.step`): the action is clipped to [−1, 1], mapped to the control
//!   range as `mid + a · half_range`, then limited as the hardware is: the joint velocity this
//!   asks for over the 0.1 s step is clipped to ±5 rad/s from the current joint angles, and the
//!   position to ±π/2 (PDDM's float32 bounds); 40 `mj_step`s follow.
//! - **Observation** (21): the 9 joint angles, their 9 velocities, the valve's angle and
//!   velocity, and the goal angle.
//! - **Reward**: with d = |wrap(valve − goal)|, −10·d, plus the bonuses as PDDM's code computes
//!   them: its `bonus_small` and `bonus_big` are one array (`bonus_small = bonus_big = zeros`),
//!   so where d < 0.25 both terms are 1 (+2), and where d < 0.1 both are 10 (+20), not the
//!   +1 and +10 the code reads as. This is the reward the LOOP authors trained on.
//! - **Reset**: `mj_resetData`, the hand at (0, −1, 1.35) per finger at rest, the valve at
//!   U(−π/4, π/4) at rest, the goal ±U(π/2, π) (each sign with probability ½). PDDM draws these
//!   from two NumPy generators; here they come from the task's own seeded stream, and
//!   [`ClawTurn::reset_to`] starts from given values.
//! - **Episode**: 500 steps (PDDM's registration `pddm_dclaw_turn-v0`, which the authors' code
//!   gets from `gym.make`; PDDM's own experiments roll out 40), never terminated.

use std::f64::consts::{FRAC_PI_2, PI};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use mujoco_rs::prelude::{MjData, MjModel, MjtObjBase};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

use super::adroit::euler2quat;
use super::{MUJOCO_VERSION, check_version, dir_from_env, linked_version, quiet_log_file};
use crate::env::{Env, EnvError, EnvSpec, NeverTerminal, Step, TaskFns, check_state};
use crate::space::BoxSpace;

pub const ID: &str = "Claw-v1";
pub const EPISODE_STEPS: usize = 500;
/// The ROBEL release whose D'Claw models the task loads.
pub const ROBEL_VERSION: &str = "0.1.2";
/// Environment variable naming the `robel` package directory (holding `dclaw/assets` and
/// `robel-scenes`).
pub const ROBEL_ASSETS_ENV: &str = "LOOP_RL_ROBEL_ASSETS";
/// The model, inside that directory.
pub const CLAW_XML: &str = "dclaw/assets/dclaw3xh_valve3_v0.xml";
pub const OBS_DIM: usize = 21;
/// Index of the valve angle and of the goal in the observation.
pub const OBS_VALVE: usize = 18;
pub const OBS_GOAL: usize = 20;
/// The hand's joints (actuated), and MuJoCo steps per environment step.
const JOINTS: usize = 9;
const FRAME_SKIP: usize = 40;
/// PDDM's `Robot` limits: positions ±π/2 (stored as float32) and velocities ±5 rad/s.
const POS_BOUND: f64 = FRAC_PI_2 as f32 as f64;
const VEL_BOUND: f64 = 5.0;
/// The hand's starting angles, per finger (base, middle, tip).
const START_POSE: [f64; 3] = [0.0, -1.0, 1.35];

const SETUP_HINT: &str =
    "run scripts/setup.sh (it installs robel==0.1.2's D'Claw models into .deps/py)";

/// The directory the D'Claw models are read from.
pub fn robel_assets_dir() -> PathBuf {
    dir_from_env(
        ROBEL_ASSETS_ENV,
        concat!(env!("CARGO_MANIFEST_DIR"), "/../../.deps/py/robel"),
    )
}

/// A model file's text without the comments and XML declaration before its first element.
fn strip_prologue(text: &str) -> &str {
    let mut rest = text.trim_start();
    loop {
        let end = if rest.starts_with("<!--") {
            rest.find("-->").map(|i| i + 3)
        } else if rest.starts_with("<?") {
            rest.find("?>").map(|i| i + 2)
        } else {
            return rest;
        };
        match end {
            Some(end) => rest = rest[end..].trim_start(),
            None => return rest,
        }
    }
}

/// The value of attribute `name` in one element's text.
fn attribute<'a>(element: &'a str, name: &str) -> Option<&'a str> {
    for quote in ['"', '\''] {
        let key = format!("{name}={quote}");
        if let Some(start) = element.find(&key) {
            let value = &element[start + key.len()..];
            return value.find(quote).map(|end| &value[..end]);
        }
    }
    None
}

fn read(path: &Path) -> Result<String, EnvError> {
    std::fs::read_to_string(path).map_err(|e| {
        EnvError::Setup(format!(
            "cannot read the D'Claw model file {} for `{ID}`: {e} ({SETUP_HINT})",
            path.display()
        ))
    })
}

/// `text` with every `<include file="…"/>` replaced by the body of the file it names (relative to
/// `dir`, as MuJoCo resolves includes), recursively.
fn inline_includes(text: &str, dir: &Path, depth: usize) -> Result<String, EnvError> {
    if depth > 8 {
        return Err(EnvError::Setup(format!(
            "the D'Claw model for `{ID}` nests includes more than 8 deep"
        )));
    }
    let mut out = String::with_capacity(text.len());
    let mut rest = text;
    while let Some(start) = rest.find("<include") {
        out.push_str(&rest[..start]);
        let end = rest[start..]
            .find("/>")
            .map(|e| start + e + 2)
            .ok_or_else(|| {
                EnvError::Setup(format!(
                    "an unclosed <include> in the D'Claw model for `{ID}`"
                ))
            })?;
        let element = &rest[start..end];
        let file = attribute(element, "file").ok_or_else(|| {
            EnvError::Setup(format!(
                "an <include> without a file in the D'Claw model for `{ID}`"
            ))
        })?;
        let included = read(&dir.join(file))?;
        let body = strip_prologue(&included);
        let inner = body
            .strip_prefix("<mujocoinclude")
            .and_then(|b| b.find('>').map(|i| &b[i + 1..]))
            .and_then(|b| b.rfind("</mujocoinclude>").map(|i| &b[..i]))
            .ok_or_else(|| {
                EnvError::Setup(format!(
                    "{} is not a <mujocoinclude> file ({SETUP_HINT})",
                    dir.join(file).display()
                ))
            })?;
        out.push_str(&inline_includes(inner, dir, depth + 1)?);
        rest = &rest[end..];
    }
    out.push_str(rest);
    Ok(out)
}

/// `text` with the relative `meshdir` and `texturedir` of its `<compiler>` elements made absolute
/// against `dir` (a model compiled from a string has no file to resolve them against).
fn absolute_asset_dirs(text: &str, dir: &Path) -> String {
    let mut text = text.to_string();
    for key in ["meshdir", "texturedir"] {
        let pattern = format!("{key}=\"");
        let mut from = 0;
        while let Some(i) = text[from..].find(&pattern) {
            let start = from + i + pattern.len();
            let Some(len) = text[start..].find('"') else {
                break;
            };
            let value = &text[start..start + len];
            let absolute = if Path::new(value).is_absolute() {
                value.to_string()
            } else {
                dir.join(value).display().to_string()
            };
            text.replace_range(start..start + len, &absolute);
            from = start + absolute.len();
        }
    }
    text
}

/// Loads ROBEL's D'Claw valve model from the `robel` package directory `dir`.
pub fn load_claw_model_in(dir: &Path) -> Result<MjModel, EnvError> {
    check_version(linked_version())?;
    quiet_log_file();
    let path = dir.join(CLAW_XML);
    if !path.is_file() {
        return Err(EnvError::Setup(format!(
            "the D'Claw model `{CLAW_XML}` for `{ID}` was not found at {}: {SETUP_HINT}, or set \
             {ROBEL_ASSETS_ENV} to the directory of an installed robel=={ROBEL_VERSION} package",
            path.display()
        )));
    }
    let top_dir = path.parent().expect("a file has a directory");
    let text = read(&path)?;
    let xml = absolute_asset_dirs(
        &inline_includes(strip_prologue(&text), top_dir, 0)?,
        top_dir,
    );
    MjModel::from_xml_string(&xml).map_err(|e| {
        EnvError::Setup(format!(
            "MuJoCo could not load `{}` for `{ID}`: {e:?} ({SETUP_HINT})",
            path.display()
        ))
    })
}

/// The valve task as an [`Env`] (without its time limit; [`crate::registry::make`] adds it).
pub struct ClawTurn {
    spec: EnvSpec,
    data: MjData<Box<MjModel>>,
    target_body: usize,
    valve_body: usize,
    act_mid: [f64; JOINTS],
    act_half_range: [f64; JOINTS],
    step_duration: f64,
    n_frames: usize,
    goal: f64,
    rng: Pcg64,
}

impl ClawTurn {
    /// The task, from the models in [`robel_assets_dir`].
    pub fn new() -> Result<Self, EnvError> {
        Self::new_in(&robel_assets_dir())
    }

    /// [`ClawTurn::new`] from a given `robel` package directory.
    pub fn new_in(dir: &Path) -> Result<Self, EnvError> {
        let model = load_claw_model_in(dir)?;
        let body = |name: &str| {
            model
                .name_to_id(MjtObjBase::mjOBJ_BODY, name)
                .ok_or_else(|| {
                    EnvError::Setup(format!(
                        "the `{ID}` model has no body named `{name}`: it is not robel \
                         {ROBEL_VERSION}'s {CLAW_XML} ({SETUP_HINT})"
                    ))
                })
        };
        let (target_body, valve_body) = (body("target")?, body("valve")?);
        if model.actuator_ctrlrange().len() != JOINTS || model.opt().timestep <= 0.0 {
            return Err(EnvError::Setup(format!(
                "the `{ID}` model does not have the D'Claw's 9 actuators ({SETUP_HINT})"
            )));
        }
        let (act_mid, act_half_range) = super::ctrl_mid_half_range::<JOINTS>(&model);
        let timestep = model.opt().timestep;
        // PDDM's arithmetic: step_duration = frame_skip · timestep, then int(duration / timestep).
        let step_duration = FRAME_SKIP as f64 * timestep;
        let n_frames = (step_duration / timestep) as usize;
        let data = MjData::try_new(Box::new(model)).map_err(|e| {
            EnvError::Setup(format!("MuJoCo could not allocate data for `{ID}`: {e:?}"))
        })?;
        let state_dim = data.qpos().len() + data.qvel().len() + 1;
        let spec = EnvSpec {
            id: ID.into(),
            source: format!(
                "PDDM dclaw_turn_env.py (DClawTurnEnv) on robel {ROBEL_VERSION}'s D'Claw model, \
                 MuJoCo {}",
                super::version_string(MUJOCO_VERSION)
            ),
            observation_space: BoxSpace::unbounded(OBS_DIM),
            action_space: BoxSpace::new(vec![-1.0; JOINTS], vec![1.0; JOINTS]),
            max_episode_steps: Some(EPISODE_STEPS),
            state_dim: Some(state_dim),
        };
        let mut env = Self {
            spec,
            data,
            target_body,
            valve_body,
            act_mid,
            act_half_range,
            step_duration,
            n_frames,
            goal: 0.0,
            rng: Pcg64::seed_from_u64(0),
        };
        env.reset_to(0.0, FRAC_PI_2);
        Ok(env)
    }

    /// Starts an episode with a given valve angle and goal instead of drawn ones.
    pub fn reset_to(&mut self, valve: f64, goal: f64) -> Vec<f64> {
        self.data.reset();
        let nq = self.data.qpos().len();
        let nv = self.data.qvel().len();
        let qpos = self.data.qpos_mut();
        for (j, q) in qpos[..JOINTS].iter_mut().enumerate() {
            *q = START_POSE[j % 3].clamp(-POS_BOUND, POS_BOUND);
        }
        qpos[nq - 1] = valve.clamp(-POS_BOUND, POS_BOUND);
        let qvel = self.data.qvel_mut();
        qvel[..JOINTS].fill(0.0);
        qvel[nv - 1] = 0.0;
        self.set_goal(goal);
        self.data.forward();
        self.observe()
    }

    /// The goal, and the target marker's orientation that shows it (no physical effect).
    fn set_goal(&mut self, goal: f64) {
        self.goal = goal;
        // SAFETY: overwrites one body's orientation in place; no size changes.
        unsafe { self.data.model_mut() }.body_quat_mut()[self.target_body] =
            euler2quat([0.0, 0.0, goal]);
    }

    fn observe(&self) -> Vec<f64> {
        let (qpos, qvel) = (self.data.qpos(), self.data.qvel());
        let mut obs = Vec::with_capacity(OBS_DIM);
        obs.extend_from_slice(&qpos[..JOINTS]);
        obs.extend_from_slice(&qvel[..JOINTS]);
        obs.push(qpos[qpos.len() - 1]);
        obs.push(qvel[qvel.len() - 1]);
        obs.push(self.goal);
        obs
    }
}

/// PDDM's reward for a valve angle and goal (see the module documentation for the bonuses).
pub fn reward(valve: f64, goal: f64) -> f64 {
    let diff = valve - goal;
    let distance = diff.sin().atan2(diff.cos()).abs();
    let bonus = if distance < 0.1 {
        20.0
    } else if distance < 0.25 {
        2.0
    } else {
        0.0
    };
    -10.0 * distance + bonus
}

impl Env for ClawTurn {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: Option<u64>) -> Vec<f64> {
        if let Some(seed) = seed {
            self.rng = Pcg64::seed_from_u64(seed);
        }
        let angle = self.rng.random_range(FRAC_PI_2..PI);
        let goal = if self.rng.random_bool(0.5) {
            angle
        } else {
            -angle
        };
        let valve = self.rng.random_range(-PI / 4.0..PI / 4.0);
        self.reset_to(valve, goal)
    }

    fn step(&mut self, action: &[f32]) -> Step {
        assert_eq!(
            action.len(),
            JOINTS,
            "{ID} takes a {JOINTS}-dimensional action"
        );
        let dt = self.step_duration;
        let mut ctrl = [0.0; JOINTS];
        for (j, c) in ctrl.iter_mut().enumerate() {
            let a = (action[j] as f64).clamp(-1.0, 1.0);
            let desired = self.act_mid[j] + a * self.act_half_range[j];
            let q = self.data.qpos()[j];
            let velocity = ((desired - q) / dt).clamp(-VEL_BOUND, VEL_BOUND);
            *c = (q + velocity * dt).clamp(-POS_BOUND, POS_BOUND);
        }
        self.data.ctrl_mut().copy_from_slice(&ctrl);
        for _ in 0..self.n_frames {
            self.data.step();
        }
        let obs = self.observe();
        Step {
            reward: reward(obs[OBS_VALVE], obs[OBS_GOAL]),
            obs,
            cost: 0.0,
            terminated: false,
            truncated: false,
        }
    }

    /// `qpos ++ qvel ++ [goal]`.
    fn state(&self) -> Option<Vec<f64>> {
        let d = &self.data;
        let mut state: Vec<f64> = d.qpos().iter().chain(d.qvel()).copied().collect();
        state.push(self.goal);
        Some(state)
    }

    fn set_state(&mut self, state: &[f64]) -> Result<Vec<f64>, EnvError> {
        check_state(&self.spec, state)?;
        let nq = self.data.qpos().len();
        let nv = self.data.qvel().len();
        self.data.qpos_mut().copy_from_slice(&state[..nq]);
        self.data.qvel_mut().copy_from_slice(&state[nq..nq + nv]);
        self.set_goal(state[nq + nv]);
        self.data.forward();
        Ok(self.observe())
    }

    fn task_fns(&self) -> Arc<dyn TaskFns> {
        Arc::new(NeverTerminal)
    }

    fn step_seconds(&self) -> Option<f64> {
        Some(self.step_duration)
    }

    /// The claw and valve from PDDM's camera (distance 1, azimuth 140°, elevation −50°).
    fn scene(&mut self) -> Option<super::Scene<'_>> {
        let camera = super::CameraView {
            azimuth: 140.0,
            elevation: -50.0,
            lookat: [0.0, 0.0, 0.1],
            ..super::CameraView::track(self.valve_body, 1.0)
        };
        Some(super::Scene {
            data: super::SceneData::Owned(&mut self.data),
            camera,
        })
    }
}

fn claw() -> Result<Box<dyn Env>, EnvError> {
    Ok(Box::new(ClawTurn::new()?))
}

/// The D'Claw task for the registry: id, episode length and builder.
pub fn tasks() -> [(&'static str, usize, super::Builder); 1] {
    [(ID, EPISODE_STEPS, claw)]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reward_has_the_aliased_bonuses_and_wraps_the_angle() {
        assert_eq!(reward(1.0, 1.0), 20.0);
        assert!((reward(1.0, 1.05) - 19.5).abs() < 1e-12);
        assert!(
            (reward(1.0, 1.2) - 0.0).abs() < 1e-12,
            "{}",
            reward(1.0, 1.2)
        );
        assert!((reward(0.0, 1.0) + 10.0).abs() < 1e-12);
        // 2π apart is the same angle.
        assert!((reward(PI - 0.02, -PI + 0.02) - 19.6).abs() < 1e-9);
    }

    #[test]
    fn prologue_and_includes() {
        let text = "<!-- licence\n -->\n<?xml version=\"1.0\"?>\n<mujoco/>";
        assert_eq!(strip_prologue(text), "<mujoco/>");
        assert_eq!(
            attribute("<include file='a/b.xml'/>", "file"),
            Some("a/b.xml")
        );
        let dir = Path::new("/models/top");
        let xml = absolute_asset_dirs("<compiler meshdir=\"../m\" texturedir=\"/t\"/>", dir);
        assert_eq!(
            xml,
            "<compiler meshdir=\"/models/top/../m\" texturedir=\"/t\"/>"
        );
    }

    #[test]
    fn missing_model_is_an_error_naming_the_fix() {
        let dir = std::env::temp_dir().join("loop-envs-no-robel-assets");
        let msg = ClawTurn::new_in(&dir)
            .err()
            .expect("no model there")
            .to_string();
        assert!(msg.contains(CLAW_XML), "{msg}");
        assert!(msg.contains("scripts/setup.sh"), "{msg}");
        assert!(msg.contains(ROBEL_ASSETS_ENV), "{msg}");
    }
}
