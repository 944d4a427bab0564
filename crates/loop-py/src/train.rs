//! `loop_rl.train`'s Rust half: the run is described, checked and started by the library's
//! setup code (the CLI's `train::start_new` / `start_resume` / `run`), on our registry's task or
//! on a user's Python environment, with the GIL released while Rust works.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};

use loop_rl::error::{Error, Result as LoopResult};
use loop_rl::report::Row;
use loop_rl::train::{self as lt, EnvSource, Layers, RegistryEnvs, RunHooks, run_dir};

use crate::envs::{FailureSlot, PyEnvs};
use crate::errors::{IntoPy, to_py};

/// A stop request that a Python signal handler raises (Ctrl-C): the loop stops at the next step
/// boundary and checkpoints.
#[pyclass(module = "loop_rl._core")]
#[derive(Default)]
pub struct StopToken(Arc<AtomicBool>);

#[pymethods]
impl StopToken {
    #[new]
    fn new() -> Self {
        Self::default()
    }
    fn request(&self) {
        self.0.store(true, Ordering::SeqCst);
    }
    fn requested(&self) -> bool {
        self.0.load(Ordering::SeqCst)
    }
}

/// A Python value as a config value: bool, int, float, str, or a list of them.
fn to_toml(value: &Bound<'_, PyAny>, key: &str) -> PyResult<toml::Value> {
    if value.is_instance_of::<PyBool>() {
        return Ok(toml::Value::Boolean(value.extract()?));
    }
    if value.is_instance_of::<PyInt>() {
        return Ok(toml::Value::Integer(value.extract().map_err(|_| {
            PyTypeError::new_err(format!(
                "config[{key:?}]: the integer does not fit in 64 bits"
            ))
        })?));
    }
    if value.is_instance_of::<PyFloat>() {
        return Ok(toml::Value::Float(value.extract()?));
    }
    if value.is_instance_of::<PyString>() {
        return Ok(toml::Value::String(value.extract()?));
    }
    if value.is_instance_of::<PyList>() || value.is_instance_of::<PyTuple>() {
        let items: Vec<Bound<'_, PyAny>> = value.extract()?;
        return Ok(toml::Value::Array(
            items
                .iter()
                .map(|v| to_toml(v, key))
                .collect::<PyResult<_>>()?,
        ));
    }
    // numpy scalars and other numbers: through Python's own conversions.
    if let Ok(i) = value
        .call_method0("__index__")
        .and_then(|v| v.extract::<i64>())
    {
        return Ok(toml::Value::Integer(i));
    }
    if let Ok(f) = value
        .call_method0("__float__")
        .and_then(|v| v.extract::<f64>())
    {
        return Ok(toml::Value::Float(f));
    }
    Err(PyTypeError::new_err(format!(
        "config[{key:?}] is a {}: a config value is a bool, int, float, str or a list of them",
        value.get_type().name()?
    )))
}

/// The loop's hooks on the Python side: Ctrl-C through Python's own signal handling, progress
/// and evaluation callbacks, each Python call at most every `poll` (evaluations always).
struct PyHooks {
    callbacks: Py<PyAny>,
    stop: Arc<AtomicBool>,
    failure: FailureSlot,
    last_poll: Instant,
    poll: Duration,
}

impl PyHooks {
    fn python(&self, f: impl for<'py> FnOnce(Python<'py>) -> PyResult<()>) -> LoopResult<()> {
        Python::attach(|py| {
            f(py).map_err(|e| {
                let text = self.failure.record(py, e);
                Error::Input(format!("a Python callback raised: {text}"))
            })
        })
    }
}

impl RunHooks for PyHooks {
    fn step_boundary(&mut self, step: usize) -> LoopResult<bool> {
        if self.stop.load(Ordering::SeqCst) {
            return Ok(true);
        }
        if self.last_poll.elapsed() >= self.poll {
            self.last_poll = Instant::now();
            let callbacks = &self.callbacks;
            // Runs Python's signal handlers (ours raises the stop token on Ctrl-C); they run on
            // the main thread only, which is the one training.
            self.python(|py| {
                py.check_signals()?;
                callbacks.bind(py).call_method1("progress", (step,))?;
                Ok(())
            })?;
        }
        Ok(self.stop.load(Ordering::SeqCst))
    }

    fn evaluated(&mut self, step: usize, row: &Row) -> LoopResult<()> {
        let callbacks = &self.callbacks;
        self.python(|py| {
            let metrics = PyDict::new(py);
            for (name, value) in row.values() {
                metrics.set_item(name, value)?;
            }
            callbacks
                .bind(py)
                .call_method1("evaluated", (step, metrics))?;
            Ok(())
        })
    }

    fn prints_progress(&self) -> bool {
        false
    }
}

/// The environments of a run: the registry's task, or the user's through the two adapters.
fn env_source(
    config: &loop_rl::config::Config,
    adapters: Option<&(Bound<'_, PyAny>, Bound<'_, PyAny>)>,
    failure: &FailureSlot,
) -> PyResult<Box<dyn EnvSource>> {
    Ok(match adapters {
        Some((training, evaluation)) => {
            Box::new(PyEnvs::new(training, evaluation, failure.clone())?)
        }
        None => Box::new(RegistryEnvs::of(config)),
    })
}

/// Trains one run and returns its summary; see `loop_rl.train` for the arguments.
#[pyfunction]
#[pyo3(signature = (*, flags, preset, config_file, out, resume, steps, with_buffer, adapters, callbacks, stop, poll_s))]
#[allow(clippy::too_many_arguments)]
pub fn train<'py>(
    py: Python<'py>,
    flags: Vec<(String, Bound<'py, PyAny>)>,
    preset: Option<String>,
    config_file: Option<PathBuf>,
    out: Option<PathBuf>,
    resume: Option<PathBuf>,
    steps: Option<usize>,
    with_buffer: bool,
    adapters: Option<(Bound<'py, PyAny>, Bound<'py, PyAny>)>,
    callbacks: Bound<'py, PyAny>,
    stop: PyRef<'py, StopToken>,
    poll_s: f64,
) -> PyResult<Bound<'py, PyDict>> {
    let failure = FailureSlot::default();
    // A new run checks and trains on one source; a resumed one makes its source from the run's
    // own config (once to check it, once to train).
    let (start, envs) = match &resume {
        Some(dir) => {
            let adapters = adapters.as_ref();
            let start = lt::start_resume_with(dir, steps, with_buffer, &|config| {
                env_source(config, adapters, &failure).map_err(|e| Error::Input(e.to_string()))
            })
            .py_err()?;
            let envs = env_source(&start.config, adapters, &failure)?;
            (start, envs)
        }
        None => {
            let mut toml_flags = Vec::with_capacity(flags.len());
            for (key, value) in &flags {
                toml_flags.push((key.clone(), to_toml(value, key)?));
            }
            let layers = Layers {
                preset,
                file: config_file,
                flags: toml_flags,
                overrides: Vec::new(),
            };
            let config = lt::resolve(&layers).py_err()?.config;
            let out = out.unwrap_or_else(|| run_dir::default_path(&config));
            let envs = env_source(&config, adapters.as_ref(), &failure)?;
            (
                lt::start_new_with(config, &out, envs.as_ref()).py_err()?,
                envs,
            )
        }
    };
    let note = start.note.clone();
    let first_step = start.resume.as_ref().map_or(0, |r| r.state.step);
    callbacks.call_method1("begin", (first_step, start.config.run.steps))?;
    // The first run of the process sizes the thread pool (rayon's is global and built once);
    // the calling thread is one of its workers (no hand-off per kernel).
    let _ = rayon::ThreadPoolBuilder::new()
        .num_threads(start.config.run.threads)
        .use_current_thread()
        .build_global();
    let log = std::fs::File::create(start.run.log_file()).map_err(|e| {
        to_py(Error::Input(format!(
            "{}: {e}",
            start.run.log_file().display()
        )))
    })?;
    let mut hooks = PyHooks {
        callbacks: callbacks.clone().unbind(),
        stop: stop.0.clone(),
        failure: failure.clone(),
        last_poll: Instant::now(),
        poll: Duration::from_secs_f64(poll_s),
    };
    let result = py.detach(move || {
        let subscriber = tracing_subscriber::fmt()
            .with_writer(std::sync::Mutex::new(log))
            .with_ansi(false)
            .with_target(false)
            .finish();
        tracing::subscriber::with_default(subscriber, || {
            lt::run_with(start, envs.as_ref(), &mut hooks)
        })
    });
    let finished = match result {
        Ok(finished) => finished,
        Err(e) => return Err(python_failure(py, e, &failure)),
    };
    // The CLI's learning-curve plot; a missing font costs the plot, not the run.
    let plot_error = loop_rl::report::plot::plot_run(
        &finished.run.path,
        &finished.task,
        finished.config.run.algo.as_str(),
        finished.config.run.seed,
    )
    .err()
    .map(|e| e.to_string());
    let s = &finished.summary;
    let summary = PyDict::new(py);
    summary.set_item("run_dir", finished.run.path.clone())?;
    summary.set_item("task", &finished.task)?;
    summary.set_item("algo", finished.config.run.algo.as_str())?;
    summary.set_item("seed", finished.config.run.seed)?;
    summary.set_item("steps", s.steps)?;
    summary.set_item("interrupted", s.interrupted)?;
    summary.set_item("final_eval_return", s.final_eval_return)?;
    summary.set_item("final_eval_std", s.final_eval_std)?;
    summary.set_item("checkpoint", s.checkpoint.clone())?;
    summary.set_item("threads", rayon::current_num_threads())?;
    summary.set_item("note", note)?;
    summary.set_item("plot_error", plot_error)?;
    Ok(summary)
}

/// The exception for a run that stopped on an error: a Python failure keeps its type (the
/// adapter's `ValueError` for a bad output, `RuntimeError` for an environment or callback that
/// raised) and its cause, with the loop's message (the step, the checkpoint kept).
fn python_failure(py: Python<'_>, e: Error, failure: &FailureSlot) -> PyErr {
    let Some(recorded) = failure.take() else {
        return to_py(e);
    };
    let text = e.to_string();
    let kind = recorded.err.get_type(py);
    match kind.call1((text,)) {
        Ok(value) => {
            let err = PyErr::from_value(value);
            err.set_cause(py, recorded.err.cause(py).or(Some(recorded.err)));
            err
        }
        Err(_) => to_py(e),
    }
}
