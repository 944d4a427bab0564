//! Environments across the binding, both ways: our tasks stepped from Python ([`NativeEnv`],
//! behind `loop_rl.envs.LoopEnv`), and a user's `gymnasium.Env` stepped from Rust ([`PyEnvs`],
//! through the validating adapter `loop_rl._adapter.EnvAdapter`).
//!
//! A Python environment cannot fail inside the loop's infallible calls, so every failure (an
//! exception, an output the adapter rejects, a termination function that raised) is kept in a
//! [`FailureSlot`] and surfaces as an `EnvError::Foreign` at the next fallible step; the binding
//! then raises it with the step the run stopped at.

use std::sync::{Arc, Mutex};

use numpy::{
    PyArray1, PyArray2, PyArray3, PyArrayMethods, PyReadonlyArray1, PyUntypedArrayMethods,
};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use loop_envs::{BoxSpace, Env, EnvError, EnvSpec, Step, TaskFns, TimeLimit};
use loop_rl::error::Result as LoopResult;
use loop_rl::train::{EnvRole, EnvSource};

use crate::errors::IntoPy;

/// The first Python failure of a run: the exception and its one-line text.
pub struct Failure {
    pub err: PyErr,
    pub text: String,
}

/// Where the Python side of a run keeps its first failure.
#[derive(Clone, Default)]
pub struct FailureSlot(Arc<Mutex<Option<Failure>>>);

impl FailureSlot {
    /// Records `err` (the first failure wins) and returns its text.
    pub fn record(&self, py: Python<'_>, err: PyErr) -> String {
        let text = err
            .value(py)
            .str()
            .map(|s| s.to_string())
            .unwrap_or_else(|_| "a Python exception".into());
        let mut slot = self.0.lock().unwrap_or_else(|p| p.into_inner());
        if slot.is_none() {
            *slot = Some(Failure {
                err,
                text: text.clone(),
            });
        }
        text
    }

    /// The text of the recorded failure, if there is one.
    pub fn text(&self) -> Option<String> {
        let slot = self.0.lock().unwrap_or_else(|p| p.into_inner());
        slot.as_ref().map(|f| f.text.clone())
    }

    pub fn take(&self) -> Option<Failure> {
        self.0.lock().unwrap_or_else(|p| p.into_inner()).take()
    }
}

/// A registered task, stepped from Python (`loop_rl.envs.LoopEnv`): without its time limit,
/// which Gymnasium's `TimeLimit` adds from the registration.
#[pyclass(unsendable, module = "loop_rl._core")]
pub struct NativeEnv {
    env: Box<dyn Env>,
    renderer: Option<loop_envs::render::Renderer>,
}

#[pymethods]
impl NativeEnv {
    #[new]
    fn new(id: &str) -> PyResult<Self> {
        Ok(Self {
            env: loop_envs::make_raw(id).py_err()?,
            renderer: None,
        })
    }

    /// Starts an episode (`None`: continue the task's random stream); the first observation.
    #[pyo3(signature = (seed=None))]
    fn reset<'py>(&mut self, py: Python<'py>, seed: Option<u64>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_vec(py, self.env.reset(seed))
    }

    /// One step: `(obs, reward, cost, terminated, truncated)`.
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: PyReadonlyArray1<'py, f32>,
    ) -> PyResult<(Bound<'py, PyArray1<f64>>, f64, f64, bool, bool)> {
        let action = action.as_slice()?;
        let act_dim = self.env.spec().act_dim();
        if action.len() != act_dim {
            return Err(PyValueError::new_err(format!(
                "the action has {} values, {} takes {act_dim}",
                action.len(),
                self.env.spec().id
            )));
        }
        if let Some(i) = action.iter().position(|v| !v.is_finite()) {
            return Err(PyValueError::new_err(format!(
                "the action holds a non-finite value ({}) at index {i}; every value must be finite",
                action[i]
            )));
        }
        let Step {
            obs,
            reward,
            cost,
            terminated,
            truncated,
        } = self.env.step(action);
        Ok((
            PyArray1::from_vec(py, obs),
            reward,
            cost,
            terminated,
            truncated,
        ))
    }

    /// The physical state (MuJoCo tasks: `qpos ++ qvel`), or `None`.
    fn state<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        self.env.state().map(|s| PyArray1::from_vec(py, s))
    }

    /// Sets the physical state; the observation of that state.
    fn set_state<'py>(
        &mut self,
        py: Python<'py>,
        state: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let state = state.as_slice()?;
        loop_envs::check_state(self.env.spec(), state).py_err()?;
        Ok(PyArray1::from_vec(py, self.env.set_state(state).py_err()?))
    }

    /// The current state as an RGB image `[height, width, 3]` (MuJoCo tasks).
    fn render<'py>(
        &mut self,
        py: Python<'py>,
        width: usize,
        height: usize,
    ) -> PyResult<Bound<'py, PyArray3<u8>>> {
        if self
            .renderer
            .as_ref()
            .is_none_or(|r| r.size() != (width, height))
        {
            self.renderer = Some(loop_envs::render::Renderer::new(width, height).py_err()?);
        }
        let renderer = self.renderer.as_mut().expect("made above");
        let frame = renderer.frame(self.env.as_mut()).py_err()?;
        PyArray1::from_vec(py, frame.rgb).reshape([frame.height, frame.width, 3])
    }
}

/// A registered task's spec, for the Gymnasium registration: dimensions, bounds, episode length,
/// whether it has a cost, the state length and the seconds per step.
#[pyfunction]
pub fn task_info<'py>(py: Python<'py>, id: &str) -> PyResult<Bound<'py, PyDict>> {
    let entry = loop_envs::registry::entry(id).py_err()?;
    let mut env = (entry.build)().py_err()?;
    let renderable = env.scene().is_some();
    let spec = env.spec();
    let info = PyDict::new(py);
    info.set_item("id", entry.id)?;
    info.set_item("source", &spec.source)?;
    info.set_item("obs_low", spec.observation_space.low.clone())?;
    info.set_item("obs_high", spec.observation_space.high.clone())?;
    info.set_item("action_low", spec.action_space.low.clone())?;
    info.set_item("action_high", spec.action_space.high.clone())?;
    info.set_item("max_episode_steps", entry.max_episode_steps)?;
    info.set_item("cost", entry.cost)?;
    info.set_item("state_dim", spec.state_dim)?;
    info.set_item("step_seconds", env.step_seconds())?;
    info.set_item("renderable", renderable)?;
    Ok(info)
}

/// Every registered task as `(id, max_episode_steps, has_cost)`, in `loop-rl env list`'s order
/// (nothing is built: MuJoCo models load when an environment is made).
#[pyfunction]
pub fn tasks() -> Vec<(&'static str, usize, bool)> {
    loop_envs::registry::entries()
        .into_iter()
        .map(|e| (e.id, e.max_episode_steps, e.cost))
        .collect()
}

/// What the adapter reports of its environment, read once with the GIL held.
struct AdapterSpec {
    spec: EnvSpec,
    /// The Python env truncates by itself (Gymnasium's `TimeLimit`).
    own_time_limit: bool,
    has_cost: bool,
    /// A task of ours behind `loop_rl.envs.LoopEnv`: its termination and cost functions.
    native_task: Option<String>,
    user_fns: bool,
}

fn read_adapter(adapter: &Bound<'_, PyAny>) -> PyResult<AdapterSpec> {
    let get = |name: &str| adapter.getattr(name);
    let max_episode_steps: Option<usize> = get("max_episode_steps")?.extract()?;
    let spec = EnvSpec {
        id: get("name")?.extract()?,
        source: get("source")?.extract()?,
        observation_space: BoxSpace::new(get("obs_low")?.extract()?, get("obs_high")?.extract()?),
        action_space: BoxSpace::new(
            get("action_low")?.extract()?,
            get("action_high")?.extract()?,
        ),
        max_episode_steps,
        state_dim: None,
    };
    Ok(AdapterSpec {
        spec,
        own_time_limit: get("own_time_limit")?.extract()?,
        has_cost: get("has_cost")?.extract()?,
        native_task: get("native_task")?.extract()?,
        user_fns: get("has_task_fns")?.extract()?,
    })
}

/// A user's Python environment as a run's [`EnvSource`]: one adapter for training, one for
/// evaluation.
pub struct PyEnvs {
    training: Py<PyAny>,
    evaluation: Py<PyAny>,
    spec: AdapterSpec,
    task_fns: Arc<dyn TaskFns>,
    failure: FailureSlot,
}

impl PyEnvs {
    pub fn new(
        training: &Bound<'_, PyAny>,
        evaluation: &Bound<'_, PyAny>,
        failure: FailureSlot,
    ) -> PyResult<Self> {
        let spec = read_adapter(training)?;
        let eval_spec = read_adapter(evaluation)?;
        if eval_spec.spec.obs_dim() != spec.spec.obs_dim()
            || eval_spec.spec.action_space != spec.spec.action_space
        {
            return Err(PyValueError::new_err(
                "eval_env has other observation or action spaces than env: evaluate on an instance of the same environment",
            ));
        }
        let task_fns: Arc<dyn TaskFns> = match (&spec.native_task, spec.user_fns) {
            (_, true) => Arc::new(PyTaskFns {
                adapter: training.clone().unbind(),
                obs_dim: spec.spec.obs_dim(),
                failure: failure.clone(),
            }),
            (Some(id), false) => loop_envs::make_raw(id).py_err()?.task_fns(),
            (None, false) => Arc::new(loop_envs::NeverTerminal),
        };
        Ok(Self {
            training: training.clone().unbind(),
            evaluation: evaluation.clone().unbind(),
            spec,
            task_fns,
            failure,
        })
    }
}

impl EnvSource for PyEnvs {
    fn make(&self, role: EnvRole) -> LoopResult<Box<dyn Env>> {
        let adapter = Python::attach(|py| match role {
            EnvRole::Training => self.training.clone_ref(py),
            EnvRole::Evaluation => self.evaluation.clone_ref(py),
        });
        let env = PyEnv {
            adapter,
            spec: self.spec.spec.clone(),
            task_fns: self.task_fns.clone(),
            failure: self.failure.clone(),
        };
        // A Python env without a time limit of its own gets ours (`max_episode_steps=`).
        Ok(match self.spec.spec.max_episode_steps {
            Some(limit) if !self.spec.own_time_limit => {
                Box::new(TimeLimit::new(Box::new(env), limit))
            }
            _ => Box::new(env),
        })
    }
    fn has_cost(&self) -> bool {
        self.spec.has_cost
    }
}

/// One Python environment instance behind the [`Env`] trait.
struct PyEnv {
    adapter: Py<PyAny>,
    spec: EnvSpec,
    task_fns: Arc<dyn TaskFns>,
    failure: FailureSlot,
}

impl PyEnv {
    /// A failure recorded since the last call (a termination function that raised while the
    /// learner planned) stops the run before the environment is stepped again.
    fn earlier_failure(&self) -> Result<(), EnvError> {
        match self.failure.text() {
            Some(text) => Err(EnvError::Foreign(text)),
            None => Ok(()),
        }
    }
}

impl Env for PyEnv {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: Option<u64>) -> Vec<f64> {
        self.try_reset(seed)
            .unwrap_or_else(|e| panic!("a Python environment's reset failed: {e}"))
    }

    fn step(&mut self, action: &[f32]) -> Step {
        self.try_step(action)
            .unwrap_or_else(|e| panic!("a Python environment's step failed: {e}"))
    }

    fn try_reset(&mut self, seed: Option<u64>) -> Result<Vec<f64>, EnvError> {
        self.earlier_failure()?;
        Python::attach(|py| {
            let out = self
                .adapter
                .bind(py)
                .call_method1("reset", (seed,))
                .and_then(|obs| Ok(obs.extract::<PyReadonlyArray1<f64>>()?.as_slice()?.to_vec()));
            out.map_err(|e| EnvError::Foreign(self.failure.record(py, e)))
        })
    }

    fn try_step(&mut self, action: &[f32]) -> Result<Step, EnvError> {
        self.earlier_failure()?;
        Python::attach(|py| {
            let action = PyArray1::from_slice(py, action);
            let out = self
                .adapter
                .bind(py)
                .call_method1("step", (action,))
                .and_then(|out| {
                    let (obs, reward, cost, terminated, truncated): (
                        PyReadonlyArray1<f64>,
                        f64,
                        f64,
                        bool,
                        bool,
                    ) = out.extract()?;
                    Ok(Step {
                        obs: obs.as_slice()?.to_vec(),
                        reward,
                        cost,
                        terminated,
                        truncated,
                    })
                });
            out.map_err(|e| EnvError::Foreign(self.failure.record(py, e)))
        })
    }

    fn task_fns(&self) -> Arc<dyn TaskFns> {
        self.task_fns.clone()
    }
}

/// A user's `termination_fn` and `cost_fn`, called through the adapter once per planning step on
/// the whole batch of predicted observations.
struct PyTaskFns {
    adapter: Py<PyAny>,
    obs_dim: usize,
    failure: FailureSlot,
}

impl PyTaskFns {
    /// Calls `adapter.<method>(obs [rows, obs_dim])` and hands the returned vector to `fill`;
    /// a failure is recorded (the run stops at its next step) and leaves `fallback` done.
    fn call<T: numpy::Element + Copy>(
        &self,
        method: &str,
        obs: &[f32],
        out: &mut [T],
        fallback: T,
    ) {
        Python::attach(|py| {
            let result = PyArray1::from_slice(py, obs)
                .reshape([out.len(), self.obs_dim])
                .and_then(|batch: Bound<'_, PyArray2<f32>>| {
                    let values = self.adapter.bind(py).call_method1(method, (batch,))?;
                    let values: PyReadonlyArray1<T> = values.extract()?;
                    if values.len() != out.len() {
                        return Err(PyValueError::new_err(format!(
                            "{method} returned {} values for {} observations",
                            values.len(),
                            out.len()
                        )));
                    }
                    out.copy_from_slice(values.as_slice()?);
                    Ok(())
                });
            if let Err(e) = result {
                self.failure.record(py, e);
                out.fill(fallback);
            }
        })
    }
}

impl TaskFns for PyTaskFns {
    fn is_terminal(&self, obs: &[f32], out: &mut [bool]) {
        self.call("is_terminal", obs, out, false);
    }
    fn cost(&self, obs: &[f32], out: &mut [f32]) {
        self.call("cost", obs, out, 0.0);
    }
}
