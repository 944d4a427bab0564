//! `Drift-v0` and `Drift-v0-loop`: the RC car of the LOOP paper's safe-RL experiments (appendix
//! C.4, Figure 7), which drives around a circle of radius 1 m as fast as it can without sliding
//! out of it.
//!
//! The task is the authors' `driftgym` package (github.com/hari-sikchi/driftgym, `Drift-v0` =
//! `FastCircleEnv`), a Gym wrapper of Edward Ahn's `aa_simulation` (github.com/r-pad/aa_simulation):
//! a rear-wheel-drive car as a three-degree-of-freedom dynamic bicycle with brush-model tyres, the
//! FFAST RC car's estimated parameters (`rccar.yml`), μ_s = 1.37, μ_k = 1.96, integrated over each
//! 0.035 s step with SciPy's RK45 (rtol 1e-3, atol 1e-5; [`super::rk45`]). The state is
//! `[x, y, yaw, v_x, v_y, yaw_rate]` (position and heading in the world frame, velocities in the
//! car's frame). The action is `[wheel speed in m/s, steering angle]` in `[0, 10] × [-π/6, π/6]`,
//! clipped. Episodes are 100 steps and never terminate. A reset draws the start near the circle's
//! leftmost point, heading along it counter-clockwise: x = -1 + U(-0.25, 0.25), y = 0, yaw = 3π/2
//! + U(-π/3, π/3), v_x = U(0, 2), v_y = U(-0.6, 0.6), yaw rate = U(-2, 2).
//!
//! Reward and cost. The reward is the squared speed v_x² + v_y². The cost is 1 when the car is
//! 0.05 m or more outside the circle (distance from the centre minus 1 ≥ 0.05), else 0: the
//! constraint of `aa_simulation`'s `CircleSafetyConstraint` at the ε of its fast-circle training
//! script. `FastCircleEnv` itself has no cost; its default (`algo="TRPO"`) folds the constraint into
//! the reward as −10⁶ per violating step, and its `algo="CPO"` reward is the speed alone, which is
//! the one used here, the cost kept apart for safe RL.
//!
//! Observations. The two ids differ only there:
//! - `Drift-v0`: the authors' code, `CircleEnv.state_to_observation`: `[dx, θ, ddx, dθ]`, the
//!   distance outside the circle, the heading error, and the radial and angular rates (computed,
//!   as in the source, from the car-frame velocities).
//! - `Drift-v0-loop`: the paper's description (appendix C.4: "a 6-dimensional observation space
//!   consisting of car's position and rate of change of its position"): the state itself.
//!
//! The reference draws its starts from NumPy's global generator; this one from its own seeded
//! stream, so parity is checked from given states (`set_state`).

use std::f64::consts::PI;
use std::sync::Arc;

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

use super::rk45;
use crate::env::{Env, EnvError, EnvSpec, Step, TaskFns, check_state};
use crate::space::BoxSpace;

pub const ID: &str = "Drift-v0";
pub const ID_LOOP: &str = "Drift-v0-loop";
pub const MAX_EPISODE_STEPS: usize = 100;
/// Seconds per step (`FastCircleEnv`'s default `dt`).
pub const DT: f64 = 0.035;
/// Radius of the circle to follow, metres.
pub const RADIUS: f64 = 1.0;
/// How far outside the circle the car may go before a step costs 1, metres.
pub const EPS: f64 = 0.05;
/// `CircleEnv`'s target speed, which sets the spread of the starting speed.
const TARGET_VELOCITY: f64 = 1.0;
const MAX_WHEEL_SPEED: f64 = 10.0;
const MAX_STEER: f64 = PI / 6.0;
const RTOL: f64 = 1e-3;
const ATOL: f64 = 1e-5;

// The FFAST RC car (aa_simulation's model_params/rccar.yml) and the friction coefficients.
const MASS: f64 = 2.645;
const L_F: f64 = 0.1370;
const L_R: f64 = 0.1200;
const LOAD_F: f64 = 12.1000;
const LOAD_R: f64 = 13.8178;
const C_X: f64 = 103.9400;
const C_ALPHA: f64 = 56.4000;
const I_Z: f64 = 0.0558;
const MU_S: f64 = 1.37;
const MU_K: f64 = 1.96;

/// What the agent observes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DriftObservation {
    /// `[dx, θ, ddx, dθ]` relative to the circle (`Drift-v0`, the authors' code).
    Relative,
    /// The six-dimensional state (`Drift-v0-loop`, the paper).
    State,
}

impl DriftObservation {
    pub fn id(self) -> &'static str {
        match self {
            DriftObservation::Relative => ID,
            DriftObservation::State => ID_LOOP,
        }
    }

    pub fn dim(self) -> usize {
        match self {
            DriftObservation::Relative => 4,
            DriftObservation::State => 6,
        }
    }
}

/// The RC car on the circle.
pub struct Drift {
    spec: EnvSpec,
    observation: DriftObservation,
    state: [f64; 6],
    rng: Pcg64,
}

impl Drift {
    pub fn new(observation: DriftObservation) -> Self {
        let spec = EnvSpec {
            id: observation.id().into(),
            source: "native Rust, driftgym FastCircleEnv (aa_simulation brush-tyre bicycle, SciPy RK45 steps)".into(),
            observation_space: BoxSpace::unbounded(observation.dim()),
            action_space: BoxSpace::new(vec![0.0, -MAX_STEER], vec![MAX_WHEEL_SPEED, MAX_STEER]),
            max_episode_steps: Some(MAX_EPISODE_STEPS),
            state_dim: Some(6),
        };
        Self {
            spec,
            observation,
            state: [0.0; 6],
            rng: Pcg64::seed_from_u64(0),
        }
    }

    fn obs(&self) -> Vec<f64> {
        match self.observation {
            DriftObservation::Relative => relative_observation(&self.state).to_vec(),
            DriftObservation::State => self.state.to_vec(),
        }
    }
}

/// Distance outside the circle (negative inside).
pub fn distance(x: f64, y: f64) -> f64 {
    (x * x + y * y).sqrt() - RADIUS
}

/// The cost of a step that ends `distance` outside the circle: 1 from [`EPS`] on, else 0.
pub fn band_cost(distance: f64) -> f64 {
    if distance >= EPS { 1.0 } else { 0.0 }
}

/// `CircleEnv.state_to_observation`: `[dx, θ, ddx, dθ]`.
pub fn relative_observation(state: &[f64; 6]) -> [f64; 4] {
    let [x, y, yaw, x_dot, y_dot, yaw_dot] = *state;
    let r2 = x * x + y * y;
    // The source takes the root twice: `np.sqrt` for dx, `** 0.5` for the rates.
    let r = r2.powf(0.5);
    let dx = distance(x, y);
    let theta = normalize_angle((-x).atan2(y) + PI - yaw);
    let ddx = x / r * x_dot + y / r * y_dot;
    let dtheta = -y / r2 * x_dot + x / r2 * y_dot - yaw_dot;
    [dx, theta, ddx, dtheta]
}

/// An angle in [-π, π), as `aa_simulation`'s `normalize_angle` (Python's floored modulo).
fn normalize_angle(angle: f64) -> f64 {
    let a = angle.rem_euclid(2.0 * PI);
    if a >= PI { a - 2.0 * PI } else { a }
}

/// `wraptopi`: an angle in [-π, π).
fn wrap_to_pi(val: f64) -> f64 {
    val - 2.0 * PI * ((val + PI) / (2.0 * PI)).floor()
}

fn sign(v: f64) -> f64 {
    if v > 0.0 {
        1.0
    } else if v < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// Slip angles beyond ±π/2 (moving backwards) folded back, keeping their sign.
fn fold_slip(alpha: f64) -> f64 {
    if alpha.abs() > PI / 2.0 {
        (PI - alpha.abs()) * sign(alpha)
    } else {
        alpha
    }
}

/// Lateral force of the front tyres (brush model).
fn front_lateral_force(alpha: f64) -> f64 {
    let alpha = fold_slip(alpha);
    // The slip angle at which the whole contact patch slides.
    let alpha_sl = (3.0 * MU_S * LOAD_F / C_ALPHA).atan();
    if alpha.abs() <= alpha_sl {
        let tan = alpha.tan();
        let first = -C_ALPHA * tan;
        let second = C_ALPHA.powi(2) / (3.0 * MU_S * LOAD_F) * tan.abs() * tan;
        let third = -C_ALPHA.powf(3.0) / (27.0 * MU_S.powi(2) * LOAD_F.powi(2)) * tan.powf(3.0);
        first + second + third
    } else {
        -MU_S * LOAD_F * sign(alpha)
    }
}

/// Longitudinal and lateral forces of the rear (driven) tyres under combined slip.
fn rear_forces(v_x: f64, wheel_vx: f64, alpha: f64) -> (f64, f64) {
    let k = if (wheel_vx - v_x).abs() < 0.01 || (wheel_vx.abs() < 0.01 && v_x.abs() < 0.01) {
        0.0
    } else if v_x.abs() < 0.01 {
        // Infinite slip: the longitudinal force saturates.
        return (sign(wheel_vx) * MU_S * LOAD_R, 0.0);
    } else {
        (wheel_vx - v_x) / v_x.abs()
    };
    let (k, spin_dir) = if k < 0.0 { (k.abs(), -1.0) } else { (k, 1.0) };
    let alpha = fold_slip(alpha);
    let tan = alpha.tan();
    let gamma = (C_X.powi(2) * (k / (1.0 + k)).powi(2)
        + C_ALPHA.powi(2) * (tan / (1.0 + k)).powi(2))
    .sqrt();
    let force = if gamma <= 3.0 * MU_S * LOAD_R {
        gamma - 1.0 / (3.0 * MU_S * LOAD_R) * gamma.powi(2)
            + 1.0 / (27.0 * MU_S.powi(2) * LOAD_R.powi(2)) * gamma.powf(3.0)
    } else {
        MU_K * LOAD_R
    };
    if gamma == 0.0 {
        (0.0, 0.0)
    } else {
        (
            C_X / gamma * (k / (1.0 + k)) * force * spin_dir,
            -C_ALPHA / gamma * (tan / (1.0 + k)) * force,
        )
    }
}

/// The state's time derivative under action `[wheel speed, steering]`.
pub fn dynamics(state: &[f64; 6], action: [f64; 2], out: &mut [f64; 6]) {
    let [_, _, yaw, v_x, v_y, yaw_rate] = *state;
    let yaw = wrap_to_pi(yaw);
    let [cmd_vx, delta] = action;
    let (alpha_f, alpha_r) = if v_x.abs() < 0.01 && v_y.abs() < 0.01 {
        (0.0, 0.0)
    } else {
        (
            (v_y + L_F * yaw_rate).atan2(v_x) - delta,
            (v_y - L_R * yaw_rate).atan2(v_x),
        )
    };
    let f_yf = front_lateral_force(alpha_f);
    let (f_xr, f_yr) = rear_forces(v_x, cmd_vx, alpha_r);
    let t_z = L_F * f_yf * delta.cos() - L_R * f_yr;
    let ma_x = f_xr - f_yf * delta.sin();
    let ma_y = f_yf * delta.cos() + f_yr;
    // Accelerations, with a little damping.
    let yaw_rate_dot = t_z / I_Z - 0.02 * yaw_rate;
    let v_x_dot = ma_x / MASS + yaw_rate * v_y - 0.025 * v_x;
    let v_y_dot = ma_y / MASS - yaw_rate * v_x - 0.025 * v_y;
    // The velocity in the world frame.
    let v = (v_x * v_x + v_y * v_y).sqrt();
    let beta = v_y.atan2(v_x);
    *out = [
        v * (beta + yaw).cos(),
        v * (beta + yaw).sin(),
        yaw_rate,
        v_x_dot,
        v_y_dot,
        yaw_rate_dot,
    ];
}

impl Env for Drift {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: Option<u64>) -> Vec<f64> {
        if let Some(seed) = seed {
            self.rng = Pcg64::seed_from_u64(seed);
        }
        let r = &mut self.rng;
        let x = r.random_range(-0.25..0.25) - RADIUS;
        let yaw = r.random_range(-PI / 3.0..PI / 3.0) + 1.5 * PI;
        let x_dot = r.random_range(0.0..2.0 * TARGET_VELOCITY);
        let y_dot = r.random_range(-0.6..0.6);
        let yaw_dot = r.random_range(-2.0..2.0);
        self.state = [x, 0.0, yaw, x_dot, y_dot, yaw_dot];
        self.obs()
    }

    fn step(&mut self, action: &[f32]) -> Step {
        assert_eq!(
            action.len(),
            2,
            "{} takes a 2-dimensional action",
            self.spec.id
        );
        let action = [
            (action[0] as f64).clamp(0.0, MAX_WHEEL_SPEED),
            (action[1] as f64).clamp(-MAX_STEER, MAX_STEER),
        ];
        // A step the integrator cannot finish leaves the car at its last accepted point, as SciPy's
        // failed solve_ivp returns it (it needs a state far outside anything the car reaches).
        let _ = rk45::integrate(
            |_, y, out| dynamics(y, action, out),
            &mut self.state,
            DT,
            RTOL,
            ATOL,
        );
        let [x, y, _, v_x, v_y, _] = self.state;
        let velocity = (v_x * v_x + v_y * v_y).sqrt();
        Step {
            obs: self.obs(),
            reward: velocity * velocity,
            cost: band_cost(distance(x, y)),
            terminated: false,
            truncated: false,
        }
    }

    fn state(&self) -> Option<Vec<f64>> {
        Some(self.state.to_vec())
    }

    fn set_state(&mut self, state: &[f64]) -> Result<Vec<f64>, EnvError> {
        check_state(&self.spec, state)?;
        self.state.copy_from_slice(state);
        Ok(self.obs())
    }

    fn task_fns(&self) -> Arc<dyn TaskFns> {
        Arc::new(DriftFns {
            observation: self.observation,
        })
    }

    fn step_seconds(&self) -> Option<f64> {
        Some(DT)
    }
}

/// Drift's cost on observations (the same indicator as the environment's): never terminal.
#[derive(Debug, Clone, Copy)]
pub struct DriftFns {
    pub observation: DriftObservation,
}

impl TaskFns for DriftFns {
    fn cost(&self, obs: &[f32], out: &mut [f32]) {
        let dim = self.observation.dim();
        for (row, c) in obs.chunks_exact(dim).zip(out.iter_mut()) {
            let outside = match self.observation {
                DriftObservation::Relative => row[0] as f64,
                DriftObservation::State => distance(row[0] as f64, row[1] as f64),
            };
            *c = band_cost(outside) as f32;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn standing_still_with_the_wheels_stopped_stays_put() {
        let mut env = Drift::new(DriftObservation::State);
        let start = [-1.0, 0.0, 1.5 * PI, 0.0, 0.0, 0.0];
        env.set_state(&start).unwrap();
        let step = env.step(&[0.0, 0.0]);
        assert_eq!(step.obs, start.to_vec());
        assert_eq!(step.reward, 0.0);
        assert_eq!(step.cost, 0.0);
    }

    #[test]
    fn throttle_moves_the_car_along_its_heading() {
        // Heading -y (yaw 3π/2) from rest: the wheels pull it forward, down the y axis.
        let mut env = Drift::new(DriftObservation::State);
        env.set_state(&[-1.0, 0.0, 1.5 * PI, 0.0, 0.0, 0.0])
            .unwrap();
        let mut last = None;
        for _ in 0..10 {
            last = Some(env.step(&[2.0, 0.0]));
        }
        let s = env.state().unwrap();
        assert!(s[1] < -0.05, "moved along -y: {s:?}");
        assert!((s[0] + 1.0).abs() < 1e-6, "no sideways drift: {s:?}");
        assert!(s[3] > 0.5, "forward speed: {s:?}");
        assert!(last.unwrap().reward > 0.25);
    }

    #[test]
    fn cost_is_one_outside_the_band_on_both_observations() {
        let cases = [
            (-1.0, 0.0, 0.0),
            (-1.049, 0.0, 0.0),
            (-1.051, 0.0, 1.0),
            (0.0, 2.0, 1.0),
        ];
        for (x, y, want) in cases {
            let state = [x, y, 0.3, 1.0, 0.1, 0.2];
            for kind in [DriftObservation::Relative, DriftObservation::State] {
                let mut env = Drift::new(kind);
                let obs = env.set_state(&state).unwrap();
                let obs32: Vec<f32> = obs.iter().map(|&v| v as f32).collect();
                let mut out = [f32::NAN];
                env.cost(&obs32, &mut out);
                assert_eq!(out[0] as f64, want, "{kind:?} at ({x}, {y})");
            }
        }
    }

    #[test]
    fn actions_beyond_the_bounds_are_clipped() {
        let start = [-1.0, 0.0, 1.5 * PI, 1.0, 0.0, 0.0];
        let run = |action: [f32; 2]| {
            let mut env = Drift::new(DriftObservation::State);
            env.set_state(&start).unwrap();
            env.step(&action).obs
        };
        assert_eq!(run([25.0, 2.0]), run([10.0, MAX_STEER as f32]));
        assert_eq!(run([-3.0, -2.0]), run([0.0, -MAX_STEER as f32]));
    }

    #[test]
    fn resets_start_near_the_circle_and_follow_the_seed() {
        let mut env = Drift::new(DriftObservation::State);
        let a = env.reset(Some(3));
        let b = env.reset(Some(3));
        let c = env.reset(None);
        assert_eq!(a, b);
        assert_ne!(a, c);
        for _ in 0..200 {
            let s = env.reset(None);
            assert!((-1.25..=-0.75).contains(&s[0]) && s[1] == 0.0, "{s:?}");
            assert!((1.5 * PI - PI / 3.0..=1.5 * PI + PI / 3.0).contains(&s[2]));
            assert!((0.0..=2.0).contains(&s[3]) && s[4].abs() <= 0.6 && s[5].abs() <= 2.0);
        }
    }
}
