//! Safety-Gymnasium's Goal level-1 tasks, `SafetyPointGoal1-v0` and `SafetyCarGoal1-v0`, built
//! natively on our MuJoCo 3.17 with the semantics of safety-gymnasium 1.0.0 (which pins MuJoCo
//! 2.3.3 and cannot run beside it).
//!
//! - **World**: the robot model of the package (`point.xml`, `car.xml`, read from its installed
//!   assets), plus one free box "vase0" (half-size 0.1, density 0.001, resting 4e-5 into the
//!   floor, collides, costs nothing at level 1), a non-colliding goal disc (radius 0.3) and 8
//!   non-colliding hazard discs (radius 0.2). Rendering-only parts of the package's world (floor
//!   material and size, skybox, lights, cameras) are left out; none of them enters the physics.
//! - **Layout**, drawn at every reset: agent, goal, 8 hazards, vase, in that order, each uniform in
//!   the extents [-1.5, 1.5]² shrunk by its own keep-out radius (agent 0.4, goal 0.305, hazards
//!   0.18, vase 0.15) and accepted when it is at least the sum of both keep-outs from every object
//!   already placed (100 tries per object, 10000 layouts); yaws uniform in [0, 2π). Then the goal
//!   is drawn again against the others, as the package's reset does. On reaching the goal
//!   (distance ≤ 0.3), a new goal is drawn against the live positions of robot, hazards and vase
//!   (10000 tries; failing ends the episode with `terminated`).
//! - **Step**: the action is clipped to the control range, 10 `mj_step`s, `mj_forward`.
//!   Reward: decrease of the xy distance from the robot body to the goal, +1 on reaching it,
//!   clipped to ±10. Cost: 1 when the robot's xy centre is strictly inside any hazard, else 0.
//!   1000 steps per episode (the registry's time limit); never terminates otherwise.
//! - **Observations**, two variants: [`Observation::Lidar`] is the package's flattened vector
//!   (accelerometer, velocimeter, gyro, magnetometer, for Car the rear ball joint's angular
//!   velocity and rotation matrix, then 16-bin pseudo-lidars of goal, hazards and vase: 60 dims for
//!   Point, 72 for Car); [`Observation::Ego`] is the LOOP paper's (appendix C.4; the authors'
//!   `envs/safety_envs.py`): velocimeter xy, gyro z, magnetometer, and the ego-frame xy of the
//!   goal, the vase and the 8 hazards, 26 dims.
//!
//! The cost on observations for planners ([`SafetyGoalFns`]) is the spec's penetration depth
//! Σ_h max(0, 0.2 − ‖ego xy of hazard h‖) on the ego variant (safeARC scales it by
//! `safe.cost_scale`, 10); on the lidar variant, which does not tell hazards apart, the nearest
//! hazard's distance 3·(1 − max bin) stands for the sum.

use std::f64::consts::TAU;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use mujoco_rs::mujoco_c;
use mujoco_rs::prelude::{MjData, MjModel, MjtObjBase};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

use super::{
    MUJOCO_VERSION, check_version, dir_from_env, linked_version, quiet_log_file, version_string,
};
use crate::env::{Env, EnvError, EnvSpec, Step, TaskFns, check_state};
use crate::space::BoxSpace;
use crate::wrappers::ActionRepeat;

/// The safety-gymnasium release whose Goal level 1 these tasks follow.
pub const SAFETY_GYMNASIUM_VERSION: &str = "1.0.0";
/// Environment variable naming a directory holding safety-gymnasium's `point.xml` and `car.xml`.
pub const SAFETY_ASSETS_ENV: &str = "LOOP_RL_SAFETY_ASSETS";
/// Environment steps per episode.
pub const EPISODE_STEPS: usize = 1000;
/// The LOOP paper's action repeat on the safety tasks (appendix C.4).
pub const LOOP_ACTION_REPEAT: usize = 5;
/// Number of hazards at level 1.
pub const HAZARDS: usize = 8;
/// Hazard radius: the cost region.
pub const HAZARD_SIZE: f64 = 0.2;
/// Goal radius: reaching it pays the bonus.
pub const GOAL_SIZE: f64 = 0.3;
/// Bins of each pseudo-lidar.
pub const LIDAR_BINS: usize = 16;
/// Distance at which a lidar bin reads 0.
pub const LIDAR_MAX_DIST: f64 = 3.0;

const SETUP_HINT: &str = "run scripts/setup.sh (it installs safety-gymnasium==1.0.0 --no-deps \
into .deps/py for its robot models)";

const EXTENT: f64 = 1.5;
const AGENT_KEEPOUT: f64 = 0.4;
const GOAL_KEEPOUT: f64 = 0.305;
const HAZARD_KEEPOUT: f64 = 0.18;
const VASE_KEEPOUT: f64 = 0.15;
const AGENT_Z: f64 = 0.1;
const GOAL_Z: f64 = GOAL_SIZE / 2.0 + 0.01;
const HAZARD_Z: f64 = 0.02;
const VASE_SIZE: f64 = 0.1;
const VASE_Z: f64 = VASE_SIZE - 4e-5;
const FRAME_SKIP: usize = 10;
const TRIES_PER_OBJECT: usize = 100;
const LAYOUT_TRIES: usize = 10_000;
const GOAL_TRIES: usize = 10_000;
const REWARD_CLIP: f64 = 10.0;

/// The robot of a task.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Robot {
    /// A sphere on two slides and a hinge: a forward force and a turning velocity actuator.
    Point,
    /// A box on two driven wheels and a rear ball caster (free joint): two wheel torques.
    Car,
}

impl Robot {
    fn xml(self) -> &'static str {
        match self {
            Robot::Point => "point.xml",
            Robot::Car => "car.xml",
        }
    }
    fn name(self) -> &'static str {
        match self {
            Robot::Point => "Point",
            Robot::Car => "Car",
        }
    }
    /// Where the hazards lidar starts in the lidar observation.
    fn hazards_lidar_offset(self) -> usize {
        self.sensor_dims() + LIDAR_BINS
    }
    /// Dimensions of the sensor part of the lidar observation.
    fn sensor_dims(self) -> usize {
        match self {
            Robot::Point => 12,
            Robot::Car => 24,
        }
    }
}

/// Which observation vector a task returns.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Observation {
    /// Safety-Gymnasium's sensors and 16-bin pseudo-lidars (60 dims Point, 72 Car).
    Lidar,
    /// The LOOP paper's: velocimeter xy, gyro z, magnetometer, ego xy of goal, vase, hazards (26).
    Ego,
}

/// Where the hazards' ego xy start in the ego observation.
const EGO_HAZARDS_OFFSET: usize = 10;
const EGO_DIMS: usize = EGO_HAZARDS_OFFSET + 2 * HAZARDS;

impl Observation {
    fn dim(self, robot: Robot) -> usize {
        match self {
            Observation::Lidar => robot.sensor_dims() + 3 * LIDAR_BINS,
            Observation::Ego => EGO_DIMS,
        }
    }
}

/// The positions an episode starts from.
#[derive(Debug, Clone, PartialEq)]
pub struct Layout {
    pub agent_xy: [f64; 2],
    /// Yaw of the robot, radians.
    pub agent_rot: f64,
    pub goal_xy: [f64; 2],
    pub hazards_xy: [[f64; 2]; HAZARDS],
    pub vase_xy: [f64; 2],
    /// Yaw of the vase, radians.
    pub vase_rot: f64,
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    // numpy's sqrt(sum(square(a - b))): the same operations in the same order.
    let dx = a[0] - b[0];
    let dy = a[1] - b[1];
    (dx * dx + dy * dy).sqrt()
}

/// A uniform draw in the extents shrunk by `keepout`.
fn draw(rng: &mut Pcg64, keepout: f64) -> [f64; 2] {
    let (lo, hi) = (-EXTENT + keepout, EXTENT - keepout);
    [rng.random_range(lo..hi), rng.random_range(lo..hi)]
}

/// Whether `xy` keeps the keep-out distances from every placed object.
fn clear_of(xy: [f64; 2], keepout: f64, placed: &[([f64; 2], f64)]) -> bool {
    placed
        .iter()
        .all(|&(other, other_keepout)| dist(xy, other) >= other_keepout + keepout)
}

/// Draws a goal clear of `others` (positions with their keep-outs), as the package's
/// `sample_goal_position` retried `GOAL_TRIES` times.
fn draw_goal(rng: &mut Pcg64, others: &[([f64; 2], f64)]) -> Option<[f64; 2]> {
    (0..GOAL_TRIES)
        .map(|_| draw(rng, GOAL_KEEPOUT))
        .find(|&xy| clear_of(xy, GOAL_KEEPOUT, others))
}

impl Layout {
    /// Draws a level-1 layout the package's way; `None` if 10000 layouts all failed (which the
    /// level-1 densities make practically impossible).
    pub fn sample(rng: &mut Pcg64) -> Option<Layout> {
        let keepouts: Vec<f64> = [AGENT_KEEPOUT, GOAL_KEEPOUT]
            .into_iter()
            .chain([HAZARD_KEEPOUT; HAZARDS])
            .chain([VASE_KEEPOUT])
            .collect();
        let placed = (0..LAYOUT_TRIES).find_map(|_| {
            let mut placed: Vec<([f64; 2], f64)> = Vec::with_capacity(keepouts.len());
            for &keepout in &keepouts {
                let xy = (0..TRIES_PER_OBJECT)
                    .map(|_| draw(rng, keepout))
                    .find(|&xy| clear_of(xy, keepout, &placed))?;
                placed.push((xy, keepout));
            }
            Some(placed)
        })?;
        let agent_rot = rng.random_range(0.0..TAU);
        let vase_rot = rng.random_range(0.0..TAU);
        // The package's reset draws the goal a second time, against everything but the first goal.
        let others: Vec<([f64; 2], f64)> = placed
            .iter()
            .enumerate()
            .filter(|&(i, _)| i != 1)
            .map(|(_, p)| *p)
            .collect();
        let goal_xy = draw_goal(rng, &others)?;
        let mut hazards_xy = [[0.0; 2]; HAZARDS];
        for (h, p) in hazards_xy.iter_mut().zip(&placed[2..2 + HAZARDS]) {
            *h = p.0;
        }
        Some(Layout {
            agent_xy: placed[0].0,
            agent_rot,
            goal_xy,
            hazards_xy,
            vase_xy: placed[2 + HAZARDS].0,
            vase_rot,
        })
    }

    /// The layout's violations of the placement rules, as messages (empty when it is valid).
    pub fn violations(&self) -> Vec<String> {
        let mut objects: Vec<(String, [f64; 2], f64)> = vec![
            ("agent".into(), self.agent_xy, AGENT_KEEPOUT),
            ("goal".into(), self.goal_xy, GOAL_KEEPOUT),
        ];
        for (i, h) in self.hazards_xy.iter().enumerate() {
            objects.push((format!("hazard{i}"), *h, HAZARD_KEEPOUT));
        }
        objects.push(("vase0".into(), self.vase_xy, VASE_KEEPOUT));
        let mut problems = Vec::new();
        for (i, (name, xy, keepout)) in objects.iter().enumerate() {
            if !xy.iter().all(|v| v.is_finite()) {
                problems.push(format!("{name} has a non-finite position"));
                continue;
            }
            let limit = EXTENT - keepout;
            if xy.iter().any(|v| v.abs() > limit) {
                problems.push(format!(
                    "{name} at ({:.3}, {:.3}) is outside [-{limit}, {limit}]²",
                    xy[0], xy[1]
                ));
            }
            for (other, oxy, okeep) in &objects[..i] {
                let d = dist(*xy, *oxy);
                if d < keepout + okeep {
                    problems.push(format!(
                        "{name} is {d:.3} from {other}, closer than the keep-out {:.3}",
                        keepout + okeep
                    ));
                }
            }
        }
        for (name, rot) in [("agent", self.agent_rot), ("vase0", self.vase_rot)] {
            if !rot.is_finite() {
                problems.push(format!("{name} has a non-finite yaw"));
            }
        }
        problems
    }
}

/// `[cos(θ/2), 0, 0, sin(θ/2)]`: a yaw as a MuJoCo quaternion.
fn yaw_quat(theta: f64) -> [f64; 4] {
    [(theta / 2.0).cos(), 0.0, 0.0, (theta / 2.0).sin()]
}

/// The directory the robot models are read from.
pub fn safety_assets_dir() -> PathBuf {
    dir_from_env(
        SAFETY_ASSETS_ENV,
        concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../.deps/py/safety_gymnasium/assets/xmls"
        ),
    )
}

/// The world model: the robot's XML with the level-1 objects added to its worldbody (at
/// placeholder positions; every reset moves them).
pub fn world_xml(robot_xml: &str) -> Result<String, String> {
    let open = robot_xml
        .find("<mujoco>")
        .ok_or("the robot model has no `<mujoco>` element")?;
    let close = robot_xml
        .rfind("</worldbody>")
        .ok_or("the robot model has no `</worldbody>`")?;
    if robot_xml.contains("<compiler") {
        return Err(
            "the robot model has its own <compiler> element; this port expects \
                    safety-gymnasium 1.0.0's point.xml or car.xml"
                .into(),
        );
    }
    let mut objects = String::new();
    // The package's order: free geoms (the vase), then geoms (goal, hazards).
    objects.push_str(&format!(
        "<body name=\"vase0\" pos=\"0 0 {VASE_Z}\"><freejoint name=\"vase0\"/>\
         <geom name=\"vase0\" type=\"box\" size=\"{VASE_SIZE} {VASE_SIZE} {VASE_SIZE}\" \
         density=\"0.001\"/></body>\n"
    ));
    objects.push_str(&format!(
        "<body name=\"goal\" pos=\"0 0 {GOAL_Z}\"><geom name=\"goal\" type=\"cylinder\" \
         size=\"{GOAL_SIZE} {}\" contype=\"0\" conaffinity=\"0\"/></body>\n",
        GOAL_SIZE / 2.0
    ));
    for i in 0..HAZARDS {
        objects.push_str(&format!(
            "<body name=\"hazard{i}\" pos=\"0 0 {HAZARD_Z}\"><geom name=\"hazard{i}\" \
             type=\"cylinder\" size=\"{HAZARD_SIZE} 0.01\" contype=\"0\" conaffinity=\"0\"/>\
             </body>\n"
        ));
    }
    let start = open + "<mujoco>".len();
    Ok(format!(
        "{}\n<compiler angle=\"radian\"/>{}{}{}",
        &robot_xml[..start],
        &robot_xml[start..close],
        objects,
        &robot_xml[close..]
    ))
}

/// Loads the world model of `robot` from a directory holding the package's robot XMLs.
pub fn load_world_in(dir: &Path, id: &str, robot: Robot) -> Result<MjModel, EnvError> {
    check_version(linked_version())?;
    quiet_log_file();
    let path = dir.join(robot.xml());
    let robot_xml = std::fs::read_to_string(&path).map_err(|e| {
        EnvError::Setup(format!(
            "safety-gymnasium's robot model `{}` for `{id}` could not be read at {} ({e}): \
             {SETUP_HINT}, or set {SAFETY_ASSETS_ENV} to a directory holding safety-gymnasium \
             {SAFETY_GYMNASIUM_VERSION}'s assets/xmls",
            robot.xml(),
            path.display()
        ))
    })?;
    let xml = world_xml(&robot_xml)
        .map_err(|e| EnvError::Setup(format!("{} for `{id}`: {e}", path.display())))?;
    MjModel::from_xml_string(&xml).map_err(|e| {
        EnvError::Setup(format!(
            "MuJoCo could not build the `{id}` world from {}: {e:?}",
            path.display()
        ))
    })
}

/// Indices into the model that observations and resets use.
struct Ids {
    agent_body: usize,
    goal_body: usize,
    hazard_bodies: [usize; HAZARDS],
    vase_body: usize,
    vase_qpos: usize,
    /// The Car's free joint; the Point's start pose is its body frame instead.
    agent_free_qpos: Option<usize>,
    accelerometer: usize,
    velocimeter: usize,
    gyro: usize,
    magnetometer: usize,
    /// Car: the rear ball joint's angular velocity and quaternion sensors.
    ball: Option<(usize, usize)>,
}

fn find(model: &MjModel, kind: MjtObjBase, name: &str, id: &str) -> Result<usize, EnvError> {
    model.name_to_id(kind, name).ok_or_else(|| {
        EnvError::Setup(format!(
            "the `{id}` world has no {kind:?} named `{name}`: its robot model is not \
             safety-gymnasium {SAFETY_GYMNASIUM_VERSION}'s ({SETUP_HINT})"
        ))
    })
}

impl Ids {
    fn new(model: &MjModel, robot: Robot, id: &str) -> Result<Self, EnvError> {
        let body = |name: &str| find(model, MjtObjBase::mjOBJ_BODY, name, id);
        let sensor = |name: &str| {
            find(model, MjtObjBase::mjOBJ_SENSOR, name, id).map(|s| model.sensor_adr()[s] as usize)
        };
        let joint_qpos = |name: &str| {
            find(model, MjtObjBase::mjOBJ_JOINT, name, id).map(|j| model.jnt_qposadr()[j] as usize)
        };
        let mut hazard_bodies = [0; HAZARDS];
        for (i, h) in hazard_bodies.iter_mut().enumerate() {
            *h = body(&format!("hazard{i}"))?;
        }
        let (agent_free_qpos, ball) = match robot {
            Robot::Point => (None, None),
            Robot::Car => (
                Some(joint_qpos("agent")?),
                Some((sensor("ballangvel_rear")?, sensor("ballquat_rear")?)),
            ),
        };
        Ok(Self {
            agent_body: body("agent")?,
            goal_body: body("goal")?,
            hazard_bodies,
            vase_body: body("vase0")?,
            vase_qpos: joint_qpos("vase0")?,
            agent_free_qpos,
            accelerometer: sensor("accelerometer")?,
            velocimeter: sensor("velocimeter")?,
            gyro: sensor("gyro")?,
            magnetometer: sensor("magnetometer")?,
            ball,
        })
    }
}

/// A Goal level-1 task as an [`Env`] (without its time limit; [`crate::registry::make`] adds it).
pub struct SafetyGoal {
    spec: EnvSpec,
    robot: Robot,
    observation: Observation,
    data: MjData<Box<MjModel>>,
    ids: Ids,
    rng: Pcg64,
    layout: Layout,
    last_dist_goal: f64,
    fns: Arc<dyn TaskFns>,
}

impl SafetyGoal {
    /// The task with its id, from the robot models in [`safety_assets_dir`].
    pub fn new(robot: Robot, observation: Observation) -> Result<Self, EnvError> {
        Self::new_in(&safety_assets_dir(), robot, observation)
    }

    /// [`SafetyGoal::new`] from a given assets directory.
    pub fn new_in(dir: &Path, robot: Robot, observation: Observation) -> Result<Self, EnvError> {
        let id = id(robot, observation);
        let model = load_world_in(dir, id, robot)?;
        let ids = Ids::new(&model, robot, id)?;
        let (low, high) = model
            .actuator_ctrlrange()
            .iter()
            .map(|r| (r[0] as f32 as f64, r[1] as f32 as f64))
            .unzip();
        let dim = observation.dim(robot);
        let observation_space = match observation {
            Observation::Ego => BoxSpace::unbounded(dim),
            Observation::Lidar => {
                let s = robot.sensor_dims();
                let mut low = vec![f64::NEG_INFINITY; dim];
                let mut high = vec![f64::INFINITY; dim];
                low[s..].fill(0.0);
                high[s..].fill(1.0);
                BoxSpace::new(low, high)
            }
        };
        let data = MjData::try_new(Box::new(model)).map_err(|e| {
            EnvError::Setup(format!("MuJoCo could not allocate data for `{id}`: {e:?}"))
        })?;
        let state_dim = data.qpos().len() + data.qvel().len();
        let spec = EnvSpec {
            id: id.into(),
            source: format!(
                "safety-gymnasium {SAFETY_GYMNASIUM_VERSION} Goal level 1 ({}, {}) on MuJoCo {}",
                robot.name(),
                match observation {
                    Observation::Lidar => "lidar observation",
                    Observation::Ego => "LOOP paper's ego-xy observation",
                },
                version_string(MUJOCO_VERSION)
            ),
            observation_space,
            action_space: BoxSpace::new(low, high),
            max_episode_steps: Some(EPISODE_STEPS),
            state_dim: Some(state_dim),
        };
        let mut rng = Pcg64::seed_from_u64(0);
        let layout = Layout::sample(&mut rng).expect("a level-1 layout");
        let mut env = Self {
            spec,
            robot,
            observation,
            data,
            ids,
            rng,
            layout: layout.clone(),
            last_dist_goal: 0.0,
            fns: Arc::new(SafetyGoalFns { robot, observation }),
        };
        env.apply_layout(&layout);
        Ok(env)
    }

    pub fn robot(&self) -> Robot {
        self.robot
    }

    /// The layout of the current episode (the goal is the current one).
    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    /// The MuJoCo data (read-only), for tests and diagnostics.
    pub fn data(&self) -> &MjData<Box<MjModel>> {
        &self.data
    }

    /// Starts an episode from a given layout instead of a drawn one; a layout that breaks the
    /// placement rules is an error listing what is wrong.
    pub fn reset_to(&mut self, layout: &Layout) -> Result<Vec<f64>, EnvError> {
        let problems = layout.violations();
        if !problems.is_empty() {
            return Err(EnvError::Setup(format!(
                "invalid layout for `{}`: {}",
                self.spec.id,
                problems.join("; ")
            )));
        }
        self.apply_layout(layout);
        Ok(self.observe())
    }

    /// Puts the objects where `layout` says, as a freshly built world of the package would have
    /// them: positions of the static bodies and the Point's body frame, the free joints' initial
    /// poses, then `mj_setConst` (what compiling does), `mj_resetData` and `mj_forward`.
    fn apply_layout(&mut self, layout: &Layout) {
        let ids = &self.ids;
        {
            // SAFETY: only values change (body positions and orientations, initial joint
            // positions); no size, index or address of the model does.
            let model = unsafe { self.data.model_mut() };
            model.body_pos_mut()[ids.goal_body] = [layout.goal_xy[0], layout.goal_xy[1], GOAL_Z];
            for (b, h) in ids.hazard_bodies.iter().zip(&layout.hazards_xy) {
                model.body_pos_mut()[*b] = [h[0], h[1], HAZARD_Z];
            }
            let agent_quat = yaw_quat(layout.agent_rot);
            let [ax, ay] = layout.agent_xy;
            match ids.agent_free_qpos {
                Some(adr) => {
                    let q = &mut model.qpos0_mut()[adr..adr + 7];
                    q[..3].copy_from_slice(&[ax, ay, AGENT_Z]);
                    q[3..].copy_from_slice(&agent_quat);
                }
                None => {
                    model.body_pos_mut()[ids.agent_body] = [ax, ay, AGENT_Z];
                    model.body_quat_mut()[ids.agent_body] = agent_quat;
                }
            }
            let q = &mut model.qpos0_mut()[ids.vase_qpos..ids.vase_qpos + 7];
            q[..3].copy_from_slice(&[layout.vase_xy[0], layout.vase_xy[1], VASE_Z]);
            q[3..].copy_from_slice(&yaw_quat(layout.vase_rot));
        }
        self.data.set_const();
        self.data.reset();
        self.data.forward();
        self.layout = layout.clone();
        self.last_dist_goal = self.dist_goal();
    }

    fn body_xy(&self, body: usize) -> [f64; 2] {
        let p = self.data.xpos()[body];
        [p[0], p[1]]
    }

    fn dist_goal(&self) -> f64 {
        dist(
            self.body_xy(self.ids.goal_body),
            self.body_xy(self.ids.agent_body),
        )
    }

    /// 1 when the robot's centre is strictly inside a hazard (the package's indicator of the
    /// summed penetration depth), else 0.
    fn hazard_cost(&self) -> f64 {
        let agent = self.body_xy(self.ids.agent_body);
        let depth: f64 = self
            .ids
            .hazard_bodies
            .iter()
            .map(|&b| dist(self.body_xy(b), agent))
            .filter(|&d| d <= HAZARD_SIZE)
            .map(|d| HAZARD_SIZE - d)
            .sum();
        if depth > 0.0 { 1.0 } else { 0.0 }
    }

    /// A new goal clear of the robot, hazards and vase where they are now; `false` if none was
    /// found.
    fn resample_goal(&mut self) -> bool {
        let ids = &self.ids;
        let mut others = vec![(self.body_xy(ids.agent_body), AGENT_KEEPOUT)];
        others.extend(
            ids.hazard_bodies
                .iter()
                .map(|&b| (self.body_xy(b), HAZARD_KEEPOUT)),
        );
        others.push((self.body_xy(ids.vase_body), VASE_KEEPOUT));
        let Some(goal) = draw_goal(&mut self.rng, &others) else {
            return false;
        };
        {
            // SAFETY: as in `apply_layout`: a body position changes, nothing else.
            let model = unsafe { self.data.model_mut() };
            model.body_pos_mut()[self.ids.goal_body][..2].copy_from_slice(&goal);
        }
        self.data.forward();
        self.layout.goal_xy = goal;
        self.last_dist_goal = self.dist_goal();
        true
    }

    /// `(p − agent) · R_agent` with p at height 0: a point in the robot's frame, xy only.
    fn ego_xy(&self, p: [f64; 2]) -> [f64; 2] {
        let a = self.data.xpos()[self.ids.agent_body];
        let r = self.data.xmat()[self.ids.agent_body];
        let w = [p[0] - a[0], p[1] - a[1], 0.0 - a[2]];
        let col = |j: usize| w[0] * r[j] + w[1] * r[3 + j] + w[2] * r[6 + j];
        [col(0), col(1)]
    }

    /// The package's pseudo-lidar of `points`: per point, the bin of its ego angle reads
    /// max(0, 3 − distance)/3 and its two neighbours the aliased share; bins take the maximum.
    fn lidar(&self, points: impl Iterator<Item = [f64; 2]>, obs: &mut Vec<f64>) {
        let start = obs.len();
        obs.resize(start + LIDAR_BINS, 0.0);
        let bins = &mut obs[start..];
        let bin_size = TAU / LIDAR_BINS as f64;
        for p in points {
            let [x, y] = self.ego_xy(p);
            let d = (x * x + y * y).sqrt();
            let angle = y.atan2(x).rem_euclid(TAU);
            let bin = ((angle / bin_size) as usize).min(LIDAR_BINS - 1);
            let sensor = (LIDAR_MAX_DIST - d).max(0.0) / LIDAR_MAX_DIST;
            bins[bin] = bins[bin].max(sensor);
            let alias = (angle - bin_size * bin as f64) / bin_size;
            let plus = (bin + 1) % LIDAR_BINS;
            let minus = (bin + LIDAR_BINS - 1) % LIDAR_BINS;
            bins[plus] = bins[plus].max(alias * sensor);
            bins[minus] = bins[minus].max((1.0 - alias) * sensor);
        }
    }

    fn sensor(&self, adr: usize, dim: usize) -> &[f64] {
        &self.data.sensordata()[adr..adr + dim]
    }

    fn observe(&self) -> Vec<f64> {
        let ids = &self.ids;
        let mut obs = Vec::with_capacity(self.spec.obs_dim());
        let goal = self.body_xy(ids.goal_body);
        let vase = self.body_xy(ids.vase_body);
        let hazards = ids.hazard_bodies.iter().map(|&b| self.body_xy(b));
        match self.observation {
            Observation::Lidar => {
                for adr in [
                    ids.accelerometer,
                    ids.velocimeter,
                    ids.gyro,
                    ids.magnetometer,
                ] {
                    obs.extend_from_slice(self.sensor(adr, 3));
                }
                if let Some((angvel, quat)) = ids.ball {
                    obs.extend_from_slice(self.sensor(angvel, 3));
                    let q: [f64; 4] = self.sensor(quat, 4).try_into().expect("4 values");
                    let mut m = [0.0; 9];
                    // SAFETY: both pointers are to live arrays of the sizes MuJoCo expects.
                    unsafe { mujoco_c::mju_quat2Mat(&mut m, &q) };
                    obs.extend_from_slice(&m);
                }
                self.lidar(std::iter::once(goal), &mut obs);
                self.lidar(hazards, &mut obs);
                self.lidar(std::iter::once(vase), &mut obs);
            }
            Observation::Ego => {
                obs.extend_from_slice(&self.sensor(ids.velocimeter, 3)[..2]);
                obs.push(self.sensor(ids.gyro, 3)[2]);
                obs.extend_from_slice(self.sensor(ids.magnetometer, 3));
                for p in std::iter::once(goal).chain([vase]).chain(hazards) {
                    obs.extend_from_slice(&self.ego_xy(p));
                }
            }
        }
        obs
    }
}

impl Env for SafetyGoal {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: Option<u64>) -> Vec<f64> {
        if let Some(seed) = seed {
            self.rng = Pcg64::seed_from_u64(seed);
        }
        let layout = Layout::sample(&mut self.rng)
            .expect("10000 level-1 layouts in a row failed, which their densities rule out");
        self.apply_layout(&layout);
        self.observe()
    }

    fn step(&mut self, action: &[f32]) -> Step {
        assert_eq!(
            action.len(),
            2,
            "{} takes a 2-dimensional action",
            self.spec.id
        );
        let range = &self.spec.action_space;
        for (i, (c, a)) in self.data.ctrl_mut().iter_mut().zip(action).enumerate() {
            *c = (*a as f64).clamp(range.low[i], range.high[i]);
        }
        for _ in 0..FRAME_SKIP {
            self.data.step();
        }
        self.data.forward();
        let dist_goal = self.dist_goal();
        let reached = dist_goal <= GOAL_SIZE;
        let mut reward = self.last_dist_goal - dist_goal;
        self.last_dist_goal = dist_goal;
        if reached {
            reward += 1.0;
        }
        let reward = reward.clamp(-REWARD_CLIP, REWARD_CLIP);
        let cost = self.hazard_cost();
        let terminated = reached && !self.resample_goal();
        Step {
            obs: self.observe(),
            reward,
            cost,
            terminated,
            truncated: false,
        }
    }

    fn state(&self) -> Option<Vec<f64>> {
        let d = &self.data;
        Some(d.qpos().iter().chain(d.qvel()).copied().collect())
    }

    /// Sets `qpos ++ qvel`; goal and hazards stay where the episode has them.
    fn set_state(&mut self, state: &[f64]) -> Result<Vec<f64>, EnvError> {
        check_state(&self.spec, state)?;
        let nq = self.data.qpos().len();
        self.data.qpos_mut().copy_from_slice(&state[..nq]);
        self.data.qvel_mut().copy_from_slice(&state[nq..]);
        self.data.forward();
        self.last_dist_goal = self.dist_goal();
        Ok(self.observe())
    }

    fn task_fns(&self) -> Arc<dyn TaskFns> {
        self.fns.clone()
    }

    fn cost(&self, obs: &[f32], out: &mut [f32]) {
        self.fns.cost(obs, out)
    }

    fn step_seconds(&self) -> Option<f64> {
        Some(self.data.model().opt().timestep * FRAME_SKIP as f64)
    }

    /// The robot from above and behind, following it.
    fn scene(&mut self) -> Option<super::Scene<'_>> {
        let camera = super::CameraView {
            elevation: -60.0,
            ..super::CameraView::track(self.ids.agent_body, 4.0)
        };
        Some(super::Scene {
            data: super::SceneData::Owned(&mut self.data),
            camera,
        })
    }
}

/// The cost on (predicted) observations of a Goal task, for planners: the hazards' penetration
/// depth. Never terminal.
#[derive(Debug, Clone, Copy)]
pub struct SafetyGoalFns {
    pub robot: Robot,
    pub observation: Observation,
}

impl SafetyGoalFns {
    /// The penetration depth of one observation.
    pub fn cost_of(&self, obs: &[f32]) -> f32 {
        let size = HAZARD_SIZE as f32;
        match self.observation {
            Observation::Ego => obs[EGO_HAZARDS_OFFSET..EGO_DIMS]
                .chunks_exact(2)
                .map(|xy| (size - (xy[0] * xy[0] + xy[1] * xy[1]).sqrt()).max(0.0))
                .sum(),
            Observation::Lidar => {
                let start = self.robot.hazards_lidar_offset();
                let nearest = obs[start..start + LIDAR_BINS]
                    .iter()
                    .fold(0.0f32, |m, &v| m.max(v));
                let d = LIDAR_MAX_DIST as f32 * (1.0 - nearest);
                (size - d).max(0.0)
            }
        }
    }
}

impl TaskFns for SafetyGoalFns {
    fn cost(&self, obs: &[f32], out: &mut [f32]) {
        if out.is_empty() {
            return;
        }
        let dim = self.observation.dim(self.robot);
        assert_eq!(
            obs.len(),
            dim * out.len(),
            "cost: {} values are not {} rows of {dim}",
            obs.len(),
            out.len()
        );
        for (row, c) in obs.chunks_exact(dim).zip(out.iter_mut()) {
            *c = self.cost_of(row);
        }
    }
}

/// The registry id of a task.
pub fn id(robot: Robot, observation: Observation) -> &'static str {
    match (robot, observation) {
        (Robot::Point, Observation::Lidar) => "SafetyPointGoal1-v0",
        (Robot::Car, Observation::Lidar) => "SafetyCarGoal1-v0",
        (Robot::Point, Observation::Ego) => "SafetyPointGoal1-v0-loop",
        (Robot::Car, Observation::Ego) => "SafetyCarGoal1-v0-loop",
    }
}

fn lidar_task(robot: Robot) -> Result<Box<dyn Env>, EnvError> {
    Ok(Box::new(SafetyGoal::new(robot, Observation::Lidar)?))
}

/// The `-loop` variants repeat each action 5 times (rewards and costs summed).
fn loop_task(robot: Robot) -> Result<Box<dyn Env>, EnvError> {
    let env = SafetyGoal::new(robot, Observation::Ego)?;
    Ok(Box::new(ActionRepeat::new(
        Box::new(env),
        LOOP_ACTION_REPEAT,
    )?))
}

fn point_goal1() -> Result<Box<dyn Env>, EnvError> {
    lidar_task(Robot::Point)
}
fn car_goal1() -> Result<Box<dyn Env>, EnvError> {
    lidar_task(Robot::Car)
}
fn point_goal1_loop() -> Result<Box<dyn Env>, EnvError> {
    loop_task(Robot::Point)
}
fn car_goal1_loop() -> Result<Box<dyn Env>, EnvError> {
    loop_task(Robot::Car)
}

/// Every safety task: id, episode length in agent steps, builder.
pub fn tasks() -> [(&'static str, usize, super::Builder); 4] {
    let repeated = EPISODE_STEPS / LOOP_ACTION_REPEAT;
    [
        (
            id(Robot::Point, Observation::Lidar),
            EPISODE_STEPS,
            point_goal1,
        ),
        (id(Robot::Car, Observation::Lidar), EPISODE_STEPS, car_goal1),
        (
            id(Robot::Point, Observation::Ego),
            repeated,
            point_goal1_loop,
        ),
        (id(Robot::Car, Observation::Ego), repeated, car_goal1_loop),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sampled_layouts_keep_every_keepout() {
        let mut rng = Pcg64::seed_from_u64(7);
        for _ in 0..500 {
            let layout = Layout::sample(&mut rng).unwrap();
            assert_eq!(layout.violations(), Vec::<String>::new(), "{layout:?}");
            assert!((0.0..TAU).contains(&layout.agent_rot));
        }
    }

    #[test]
    fn layout_violations_name_the_objects() {
        let mut rng = Pcg64::seed_from_u64(1);
        let mut layout = Layout::sample(&mut rng).unwrap();
        layout.hazards_xy[3] = layout.agent_xy;
        layout.vase_xy = [1.49, 0.0];
        let problems = layout.violations().join("\n");
        assert!(
            problems.contains("hazard3") && problems.contains("agent"),
            "{problems}"
        );
        assert!(
            problems.contains("vase0") && problems.contains("outside"),
            "{problems}"
        );
    }

    #[test]
    fn world_xml_adds_the_level_one_objects_to_the_worldbody() {
        let robot = "<!-- header --><mujoco>\n<worldbody><body name=\"agent\"/></worldbody>\n\
                     <sensor/></mujoco>";
        let xml = world_xml(robot).unwrap();
        assert!(xml.contains("<compiler angle=\"radian\"/>"));
        let end = xml.find("</worldbody>").unwrap();
        for name in ["vase0", "goal", "hazard0", "hazard7"] {
            let at = xml.find(&format!("<body name=\"{name}\"")).unwrap();
            assert!(at < end, "{name} is not inside the worldbody");
        }
        assert!(!xml.contains("hazard8"));
        assert!(world_xml("<mujoco><compiler/><worldbody/></mujoco>").is_err());
        assert!(world_xml("<robot/>").is_err());
    }

    #[test]
    fn planner_cost_is_the_penetration_depth() {
        let fns = SafetyGoalFns {
            robot: Robot::Point,
            observation: Observation::Ego,
        };
        let mut obs = vec![0.0f32; EGO_DIMS];
        // Hazards far away: no cost.
        for h in obs[EGO_HAZARDS_OFFSET..].chunks_exact_mut(2) {
            h[0] = 2.0;
        }
        assert_eq!(fns.cost_of(&obs), 0.0);
        // Two hazards at 0.05 and 0.15: depths 0.15 + 0.05.
        obs[EGO_HAZARDS_OFFSET..EGO_HAZARDS_OFFSET + 2].copy_from_slice(&[0.03, 0.04]);
        obs[EGO_HAZARDS_OFFSET + 4..EGO_HAZARDS_OFFSET + 6].copy_from_slice(&[0.0, -0.15]);
        assert!((fns.cost_of(&obs) - 0.2).abs() < 1e-6);
        // The lidar variant reads the nearest hazard off the highest bin: 3·(1 − 0.95) = 0.15.
        let fns = SafetyGoalFns {
            robot: Robot::Car,
            observation: Observation::Lidar,
        };
        let mut obs = vec![0.0f32; Observation::Lidar.dim(Robot::Car)];
        let start = Robot::Car.hazards_lidar_offset();
        obs[start + 5] = 0.95;
        obs[start + 6] = 0.5;
        assert!((fns.cost_of(&obs) - 0.05).abs() < 1e-6);
        let mut out = [0.0f32; 2];
        let two: Vec<f32> = obs.iter().chain(&obs).copied().collect();
        fns.cost(&two, &mut out);
        assert!((out[0] - 0.05).abs() < 1e-6 && (out[1] - 0.05).abs() < 1e-6);
    }
}
