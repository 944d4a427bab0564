//! The Adroit hand's pen task: `AdroitHandPen-v1` with the semantics of gymnasium-robotics 1.4.2's
//! `adroit_pen.py`, and `PenGoal-v1`, the LOOP paper's variant (appendix C.2), on MuJoCo 3.17.0.
//!
//! - **Model**: gymnasium-robotics' `adroit_pen.xml` (read from its installed assets; the package
//!   is installed without its dependencies and never imported), with the actuator gains that the
//!   task sets after loading: position servos of gain 10 on the two wrist joints and 1 on the 22
//!   finger joints (`gainprm[:3]`, `biasprm[:3]` = `[k, 0, 0]`, `[0, −k, 0]`).
//! - **Step**: the action is clipped to [−1, 1] (float32), mapped to the control range as
//!   `mid + a · half_range` in float64, then 5 `mj_step`s and `mj_rnePostConstraint`, as
//!   Gymnasium's `MujocoEnv` steps.
//! - **Observation** (45): the 24 hand joint angles, the pen's position, its 6 velocities, its
//!   orientation (top − bottom site, divided by the pen's length), the target's orientation, the
//!   pen's offset from the target position and the orientation difference.
//! - **Reward** (dense): −‖pen − target position‖ + ⟨pen orientation, target orientation⟩, +10 when
//!   the distance is under 0.075 and the similarity over 0.9, +50 more over 0.95, −5 when the pen's
//!   height is under 0.075 (dropped). Dot products and norms of 3-vectors sum left to right, as
//!   numpy's BLAS `ddot` does for three elements.
//! - **Reset**: `mj_resetData`, the target body's orientation set from Euler angles (roll, pitch,
//!   0) by gymnasium-robotics' `euler2quat`, the model's default pose with zero velocities, then
//!   the pen's and target's lengths.
//!
//! The two tasks differ only in the goal and the episode:
//!
//! | id | goal (roll, pitch) | episode | terminated |
//! |---|---|---|---|
//! | `AdroitHandPen-v1` | U(−1, 1) each | 200 steps | never (gymnasium-robotics) |
//! | `PenGoal-v1` | 0.7 + 0.1·N(0, 1) each (the appendix's [0.7, 0.7] + N(0, 0.1), 0.1 read as the standard deviation) | 100 steps | when the pen is dropped (height < 0.075) |
//!
//! `PenGoal-v1` keeps the episode length and drop termination of the environment that the
//! appendix names as its original (vikashplus/mj_envs' `pen-v0`, whose physics, observation and
//! reward gymnasium-robotics' v1 reproduces; the authors' training code reads its
//! `goal_achieved`). The goal of an episode is drawn from the task's own seeded generator, as the
//! other tasks' reset noise is.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use mujoco_rs::prelude::{MjData, MjModel, MjtObjBase};
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use rand_pcg::Pcg64;

use super::{
    MUJOCO_VERSION, check_version, dir_from_env, linked_version, quiet_log_file, rows,
    version_string,
};
use crate::env::{Env, EnvError, EnvSpec, Step, TaskFns, check_state};
use crate::space::BoxSpace;

/// The gymnasium-robotics release whose `AdroitHandPen-v1` these tasks follow.
pub const GYMNASIUM_ROBOTICS_VERSION: &str = "1.4.2";
/// Environment variable naming a directory holding gymnasium-robotics' `adroit_hand` assets.
pub const ROBOTICS_ASSETS_ENV: &str = "LOOP_RL_ROBOTICS_ASSETS";
/// The model file, inside the `adroit_hand` assets directory.
pub const PEN_XML: &str = "adroit_pen.xml";
/// Registry ids.
pub const ADROIT_PEN_ID: &str = "AdroitHandPen-v1";
pub const PEN_GOAL_ID: &str = "PenGoal-v1";
/// Episode lengths: gymnasium-robotics' registration, and mj_envs' `pen-v0`.
pub const ADROIT_PEN_EPISODE_STEPS: usize = 200;
pub const PEN_GOAL_EPISODE_STEPS: usize = 100;
/// Observation size.
pub const OBS_DIM: usize = 45;
/// Index of the pen's height in the observation (its position is at 24..27).
pub const OBS_PEN_HEIGHT: usize = 26;
/// Below this height the pen counts as dropped.
pub const DROP_HEIGHT: f64 = 0.075;
/// Within this distance of the target position the orientation bonuses apply.
pub const GOAL_DISTANCE: f64 = 0.075;
/// The PenGoal-v1 goal distribution: mean and standard deviation of roll and pitch.
pub const PEN_GOAL_MEAN: f64 = 0.7;
pub const PEN_GOAL_STD: f64 = 0.1;

const FRAME_SKIP: usize = 5;
const ACTUATORS: usize = 24;

const SETUP_HINT: &str = "run scripts/setup.sh (it installs gymnasium-robotics==1.4.2's models into \
.deps/py)";

/// The directory the Adroit models are read from.
pub fn robotics_assets_dir() -> PathBuf {
    dir_from_env(
        ROBOTICS_ASSETS_ENV,
        concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../.deps/py/gymnasium_robotics/envs/assets/adroit_hand"
        ),
    )
}

/// How a task draws the target orientation at reset, as (roll, pitch) Euler angles.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PenGoals {
    /// Each angle uniform in [−1, 1] (`AdroitHandPen-v1`).
    Uniform,
    /// Each angle `mean + std · N(0, 1)` (`PenGoal-v1`).
    Normal { mean: f64, std: f64 },
}

impl PenGoals {
    fn draw(&self, rng: &mut Pcg64) -> [f64; 2] {
        match *self {
            PenGoals::Uniform => [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)],
            PenGoals::Normal { mean, std } => {
                let z: [f64; 2] = [rng.sample(StandardNormal), rng.sample(StandardNormal)];
                [mean + std * z[0], mean + std * z[1]]
            }
        }
    }
}

/// One of the pen tasks: its id, goal distribution, episode length and termination.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PenTask {
    pub id: &'static str,
    pub goals: PenGoals,
    pub episode_steps: usize,
    /// Whether dropping the pen ends the episode (`terminated`).
    pub drop_terminates: bool,
}

impl PenTask {
    pub const ADROIT_PEN: PenTask = PenTask {
        id: ADROIT_PEN_ID,
        goals: PenGoals::Uniform,
        episode_steps: ADROIT_PEN_EPISODE_STEPS,
        drop_terminates: false,
    };
    pub const PEN_GOAL: PenTask = PenTask {
        id: PEN_GOAL_ID,
        goals: PenGoals::Normal {
            mean: PEN_GOAL_MEAN,
            std: PEN_GOAL_STD,
        },
        episode_steps: PEN_GOAL_EPISODE_STEPS,
        drop_terminates: true,
    };
}

/// gymnasium-robotics' `euler2quat` for (roll, pitch, yaw), as MuJoCo's `[w, x, y, z]`.
pub fn euler2quat(euler: [f64; 3]) -> [f64; 4] {
    let (ai, aj, ak) = (euler[2] / 2.0, -euler[1] / 2.0, euler[0] / 2.0);
    let (si, sj, sk) = (ai.sin(), aj.sin(), ak.sin());
    let (ci, cj, ck) = (ai.cos(), aj.cos(), ak.cos());
    let (cc, cs) = (ci * ck, ci * sk);
    let (sc, ss) = (si * ck, si * sk);
    [
        cj * cc + sj * ss,
        cj * cs - sj * sc,
        -(cj * ss + sj * cc),
        cj * sc - sj * cs,
    ]
}

/// Dot product of two 3-vectors, summed left to right.
fn dot3(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn sub3(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// Indices into the model.
struct Ids {
    target_body: usize,
    pen_body: usize,
    eps_ball_site: usize,
    pen_top: usize,
    pen_bottom: usize,
    target_top: usize,
    target_bottom: usize,
}

fn find(model: &MjModel, kind: MjtObjBase, name: &str, id: &str) -> Result<usize, EnvError> {
    model.name_to_id(kind, name).ok_or_else(|| {
        EnvError::Setup(format!(
            "the `{id}` model has no {kind:?} named `{name}`: it is not gymnasium-robotics \
             {GYMNASIUM_ROBOTICS_VERSION}'s {PEN_XML} ({SETUP_HINT})"
        ))
    })
}

/// Loads `adroit_pen.xml` from `dir` and sets the task's actuator gains.
pub fn load_pen_model_in(dir: &Path, id: &str) -> Result<MjModel, EnvError> {
    check_version(linked_version())?;
    quiet_log_file();
    let path = dir.join(PEN_XML);
    if !path.is_file() {
        return Err(EnvError::Setup(format!(
            "MuJoCo model `{PEN_XML}` for `{id}` not found at {}: {SETUP_HINT}, or set \
             {ROBOTICS_ASSETS_ENV} to a directory holding gymnasium-robotics \
             {GYMNASIUM_ROBOTICS_VERSION}'s envs/assets/adroit_hand",
            path.display()
        )));
    }
    let mut model = MjModel::from_xml(&path).map_err(|e| {
        EnvError::Setup(format!(
            "MuJoCo could not load `{}` for `{id}`: {e:?}",
            path.display()
        ))
    })?;
    let actuator = |name: &str| find(&model, MjtObjBase::mjOBJ_ACTUATOR, name, id);
    let wrist = actuator("A_WRJ1")?..=actuator("A_WRJ0")?;
    let fingers = actuator("A_FFJ3")?..=actuator("A_THJ0")?;
    if model.actuator_ctrlrange().len() != ACTUATORS || fingers.clone().count() != 22 {
        return Err(EnvError::Setup(format!(
            "`{}` for `{id}` does not have the Adroit hand's 24 actuators in order ({SETUP_HINT})",
            path.display()
        )));
    }
    for (range, k) in [(wrist, 10.0), (fingers, 1.0)] {
        for a in range {
            // SAFETY: writes parameters of existing actuators in place; no size changes.
            unsafe {
                model.actuator_gainprm_mut()[a][..3].copy_from_slice(&[k, 0.0, 0.0]);
                model.actuator_biasprm_mut()[a][..3].copy_from_slice(&[0.0, -k, 0.0]);
            }
        }
    }
    Ok(model)
}

/// A pen task as an [`Env`] (without its time limit; [`crate::registry::make`] adds it).
pub struct AdroitPen {
    spec: EnvSpec,
    task: PenTask,
    data: MjData<Box<MjModel>>,
    ids: Ids,
    rng: Pcg64,
    init_qpos: Vec<f64>,
    act_mid: [f64; ACTUATORS],
    act_half_range: [f64; ACTUATORS],
    pen_length: f64,
    target_length: f64,
    fns: Arc<dyn TaskFns>,
}

impl AdroitPen {
    /// The task, from the model in [`robotics_assets_dir`].
    pub fn new(task: PenTask) -> Result<Self, EnvError> {
        Self::new_in(&robotics_assets_dir(), task)
    }

    /// [`AdroitPen::new`] from a given assets directory.
    pub fn new_in(dir: &Path, task: PenTask) -> Result<Self, EnvError> {
        let model = load_pen_model_in(dir, task.id)?;
        let body = |name: &str| find(&model, MjtObjBase::mjOBJ_BODY, name, task.id);
        let site = |name: &str| find(&model, MjtObjBase::mjOBJ_SITE, name, task.id);
        let ids = Ids {
            target_body: body("target")?,
            pen_body: body("Object")?,
            eps_ball_site: site("eps_ball")?,
            pen_top: site("object_top")?,
            pen_bottom: site("object_bottom")?,
            target_top: site("target_top")?,
            target_bottom: site("target_bottom")?,
        };
        let (act_mid, act_half_range) = super::ctrl_mid_half_range::<ACTUATORS>(&model);
        let data = MjData::try_new(Box::new(model)).map_err(|e| {
            EnvError::Setup(format!(
                "MuJoCo could not allocate data for `{}`: {e:?}",
                task.id
            ))
        })?;
        let init_qpos = data.qpos().to_vec();
        let state_dim = data.qpos().len() + data.qvel().len() + 4;
        let spec = EnvSpec {
            id: task.id.into(),
            source: format!(
                "gymnasium-robotics {GYMNASIUM_ROBOTICS_VERSION} adroit_pen.py ({}) on MuJoCo {}",
                if task == PenTask::ADROIT_PEN {
                    "AdroitHandPen-v1"
                } else {
                    "LOOP's PenGoal-v1: narrowed goals, mj_envs pen-v0's episode and drop termination"
                },
                version_string(MUJOCO_VERSION)
            ),
            observation_space: BoxSpace::unbounded(OBS_DIM),
            action_space: BoxSpace::new(vec![-1.0; ACTUATORS], vec![1.0; ACTUATORS]),
            max_episode_steps: Some(task.episode_steps),
            state_dim: Some(state_dim),
        };
        let mut env = Self {
            spec,
            task,
            data,
            ids,
            rng: Pcg64::seed_from_u64(0),
            init_qpos,
            act_mid,
            act_half_range,
            pen_length: 1.0,
            target_length: 1.0,
            fns: Arc::new(PenFns {
                drop_terminates: task.drop_terminates,
            }),
        };
        env.reset_to_goal(euler2quat([0.0, 0.0, 0.0]));
        Ok(env)
    }

    pub fn task(&self) -> PenTask {
        self.task
    }

    /// The MuJoCo data (read-only), for tests and diagnostics.
    pub fn data(&self) -> &MjData<Box<MjModel>> {
        &self.data
    }

    /// The target orientation of the current episode (`[w, x, y, z]`).
    pub fn goal(&self) -> [f64; 4] {
        self.data.model().body_quat()[self.ids.target_body]
    }

    /// Starts an episode with a given target orientation instead of a drawn one: reset, the
    /// target's quaternion, the default pose at rest, then the lengths that scale orientations.
    pub fn reset_to_goal(&mut self, quat: [f64; 4]) -> Vec<f64> {
        self.data.reset();
        // SAFETY: overwrites one body's orientation in place; no size changes.
        unsafe { self.data.model_mut() }.body_quat_mut()[self.ids.target_body] = quat;
        let nv = self.data.qvel().len();
        self.data.qpos_mut().copy_from_slice(&self.init_qpos);
        self.data.qvel_mut().copy_from_slice(&vec![0.0; nv]);
        self.data.forward();
        let length = |d: [f64; 3]| dot3(d, d).sqrt();
        self.pen_length = length(self.site_diff(self.ids.pen_top, self.ids.pen_bottom));
        self.target_length = length(self.site_diff(self.ids.target_top, self.ids.target_bottom));
        self.observe()
    }

    fn site_diff(&self, top: usize, bottom: usize) -> [f64; 3] {
        let s = self.data.site_xpos();
        sub3(s[top], s[bottom])
    }

    fn orientations(&self) -> ([f64; 3], [f64; 3]) {
        let p = self.site_diff(self.ids.pen_top, self.ids.pen_bottom);
        let t = self.site_diff(self.ids.target_top, self.ids.target_bottom);
        (
            p.map(|v| v / self.pen_length),
            t.map(|v| v / self.target_length),
        )
    }

    fn observe(&self) -> Vec<f64> {
        let d = &self.data;
        let qpos = d.qpos();
        let qvel = d.qvel();
        let pen = d.xpos()[self.ids.pen_body];
        let target = d.site_xpos()[self.ids.eps_ball_site];
        let (pen_orien, target_orien) = self.orientations();
        let mut obs = Vec::with_capacity(OBS_DIM);
        obs.extend_from_slice(&qpos[..qpos.len() - 6]);
        obs.extend_from_slice(&pen);
        obs.extend_from_slice(&qvel[qvel.len() - 6..]);
        obs.extend_from_slice(&pen_orien);
        obs.extend_from_slice(&target_orien);
        obs.extend_from_slice(&sub3(pen, target));
        obs.extend_from_slice(&sub3(pen_orien, target_orien));
        obs
    }

    fn reward(&self) -> (f64, bool) {
        let pen = self.data.xpos()[self.ids.pen_body];
        let target = self.data.site_xpos()[self.ids.eps_ball_site];
        let offset = sub3(pen, target);
        let distance = dot3(offset, offset).sqrt();
        let (pen_orien, target_orien) = self.orientations();
        let similarity = dot3(pen_orien, target_orien);
        let mut reward = -distance + similarity;
        if distance < GOAL_DISTANCE && similarity > 0.9 {
            reward += 10.0;
        }
        if distance < GOAL_DISTANCE && similarity > 0.95 {
            reward += 50.0;
        }
        let dropped = pen[2] < DROP_HEIGHT;
        if dropped {
            reward -= 5.0;
        }
        (reward, dropped)
    }
}

impl Env for AdroitPen {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: Option<u64>) -> Vec<f64> {
        if let Some(seed) = seed {
            self.rng = Pcg64::seed_from_u64(seed);
        }
        let [roll, pitch] = self.task.goals.draw(&mut self.rng);
        self.reset_to_goal(euler2quat([roll, pitch, 0.0]))
    }

    fn step(&mut self, action: &[f32]) -> Step {
        assert_eq!(
            action.len(),
            ACTUATORS,
            "{} takes a {ACTUATORS}-dimensional action",
            self.spec.id
        );
        for (i, (c, a)) in self.data.ctrl_mut().iter_mut().zip(action).enumerate() {
            let a = a.clamp(-1.0, 1.0) as f64;
            *c = self.act_mid[i] + a * self.act_half_range[i];
        }
        for _ in 0..FRAME_SKIP {
            self.data.step();
        }
        self.data.rne_post_constraint();
        let (reward, dropped) = self.reward();
        Step {
            obs: self.observe(),
            reward,
            cost: 0.0,
            terminated: dropped && self.task.drop_terminates,
            truncated: false,
        }
    }

    /// `qpos ++ qvel ++` the target's quaternion (gymnasium-robotics' `get_env_state`).
    fn state(&self) -> Option<Vec<f64>> {
        let d = &self.data;
        let mut state: Vec<f64> = d.qpos().iter().chain(d.qvel()).copied().collect();
        state.extend_from_slice(&self.goal());
        Some(state)
    }

    /// Sets `qpos ++ qvel ++ target quaternion` and runs `mj_forward`; the lengths that scale the
    /// orientations stay the episode's (gymnasium-robotics' `set_env_state`).
    fn set_state(&mut self, state: &[f64]) -> Result<Vec<f64>, EnvError> {
        check_state(&self.spec, state)?;
        let nq = self.data.qpos().len();
        let nv = self.data.qvel().len();
        let quat: [f64; 4] = state[nq + nv..].try_into().expect("checked length");
        // SAFETY: overwrites one body's orientation in place; no size changes.
        unsafe { self.data.model_mut() }.body_quat_mut()[self.ids.target_body] = quat;
        self.data.qpos_mut().copy_from_slice(&state[..nq]);
        self.data.qvel_mut().copy_from_slice(&state[nq..nq + nv]);
        self.data.forward();
        Ok(self.observe())
    }

    fn task_fns(&self) -> Arc<dyn TaskFns> {
        self.fns.clone()
    }

    fn is_terminal(&self, obs: &[f32], out: &mut [bool]) {
        self.fns.is_terminal(obs, out)
    }

    fn step_seconds(&self) -> Option<f64> {
        Some(self.data.model().opt().timestep * FRAME_SKIP as f64)
    }

    /// The hand and pen from gymnasium-robotics' azimuth (−45°), following the pen.
    fn scene(&mut self) -> Option<super::Scene<'_>> {
        let camera = super::CameraView {
            azimuth: -45.0,
            elevation: -30.0,
            ..super::CameraView::track(self.ids.pen_body, 0.8)
        };
        Some(super::Scene {
            data: super::SceneData::Owned(&mut self.data),
            camera,
        })
    }
}

/// The pen tasks' termination on observations: the pen's height (observation 26) under 0.075
/// when dropping ends the episode (`PenGoal-v1`), else never.
#[derive(Debug, Clone, Copy)]
pub struct PenFns {
    pub drop_terminates: bool,
}

impl TaskFns for PenFns {
    fn is_terminal(&self, obs: &[f32], out: &mut [bool]) {
        if self.drop_terminates {
            rows(obs, out, |o| o[OBS_PEN_HEIGHT] < DROP_HEIGHT as f32)
        } else {
            out.fill(false)
        }
    }
}

fn adroit_pen() -> Result<Box<dyn Env>, EnvError> {
    Ok(Box::new(AdroitPen::new(PenTask::ADROIT_PEN)?))
}

fn pen_goal() -> Result<Box<dyn Env>, EnvError> {
    Ok(Box::new(AdroitPen::new(PenTask::PEN_GOAL)?))
}

/// The pen tasks for the registry: id, episode length and builder.
pub fn tasks() -> [(&'static str, usize, super::Builder); 2] {
    [
        (ADROIT_PEN_ID, ADROIT_PEN_EPISODE_STEPS, adroit_pen),
        (PEN_GOAL_ID, PEN_GOAL_EPISODE_STEPS, pen_goal),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn euler2quat_is_a_unit_rotation_about_the_named_axes() {
        let q = euler2quat([0.0, 0.0, 0.0]);
        assert_eq!(q, [1.0, 0.0, 0.0, 0.0]);
        let q = euler2quat([0.3, -0.5, 0.0]);
        let norm: f64 = q.iter().map(|v| v * v).sum();
        assert!((norm - 1.0).abs() < 1e-15, "{q:?}");
        // A pure roll is a rotation about x: only w and x are non-zero.
        let q = euler2quat([0.4, 0.0, 0.0]);
        assert!((q[0] - 0.2f64.cos()).abs() < 1e-15 && (q[1] - 0.2f64.sin()).abs() < 1e-15);
        assert_eq!((q[2], q[3]), (0.0, 0.0));
    }

    #[test]
    fn goals_follow_their_distribution() {
        let mut rng = Pcg64::seed_from_u64(3);
        let n = 20_000;
        let draws: Vec<[f64; 2]> = (0..n)
            .map(|_| PenTask::PEN_GOAL.goals.draw(&mut rng))
            .collect();
        for axis in 0..2 {
            let mean = draws.iter().map(|d| d[axis]).sum::<f64>() / n as f64;
            let var = draws.iter().map(|d| (d[axis] - mean).powi(2)).sum::<f64>() / n as f64;
            assert!((mean - 0.7).abs() < 0.005, "mean {mean}");
            assert!((var.sqrt() - 0.1).abs() < 0.005, "std {}", var.sqrt());
        }
        let uniform: Vec<[f64; 2]> = (0..n)
            .map(|_| PenTask::ADROIT_PEN.goals.draw(&mut rng))
            .collect();
        assert!(uniform.iter().flatten().all(|v| (-1.0..1.0).contains(v)));
        let mean = uniform.iter().flatten().sum::<f64>() / (2 * n) as f64;
        assert!(mean.abs() < 0.02, "mean {mean}");
    }

    #[test]
    fn drop_termination_reads_the_pen_height() {
        let mut obs = vec![0.0f32; 2 * OBS_DIM];
        obs[OBS_PEN_HEIGHT] = 0.07;
        obs[OBS_DIM + OBS_PEN_HEIGHT] = 0.2;
        let mut out = [true; 2];
        PenFns {
            drop_terminates: true,
        }
        .is_terminal(&obs, &mut out);
        assert_eq!(out, [true, false]);
        PenFns {
            drop_terminates: false,
        }
        .is_terminal(&obs, &mut out);
        assert_eq!(out, [false, false]);
    }

    #[test]
    fn missing_model_is_an_error_naming_the_fix() {
        let dir = std::env::temp_dir().join("loop-envs-no-robotics-assets");
        let msg = AdroitPen::new_in(&dir, PenTask::PEN_GOAL)
            .err()
            .expect("no model there")
            .to_string();
        assert!(msg.contains(PEN_XML), "{msg}");
        assert!(msg.contains("scripts/setup.sh"), "{msg}");
        assert!(msg.contains(ROBOTICS_ASSETS_ENV), "{msg}");
    }
}
