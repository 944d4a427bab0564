//! loop-rl's errors as Python exceptions, each with the CLI's one-line message: an unknown name
//! (config key, preset, task) is a `KeyError`, a missing file a `FileNotFoundError`, anything
//! else the user can fix a `ValueError`.

use pyo3::PyErr;
use pyo3::exceptions::{PyFileNotFoundError, PyKeyError, PyValueError};

use loop_rl::config::ConfigError;
use loop_rl::error::Error;

/// The Python exception for a loop-rl error.
pub fn to_py(e: Error) -> PyErr {
    let text = e.to_string();
    match &e {
        Error::Config(ConfigError::UnknownKey { .. } | ConfigError::UnknownPreset { .. })
        | Error::Env(loop_envs::EnvError::UnknownId { .. })
        | Error::MissingColumn { .. } => PyKeyError::new_err(text),
        Error::Io { source, .. } if source.kind() == std::io::ErrorKind::NotFound => {
            PyFileNotFoundError::new_err(text)
        }
        Error::Input(m) if m.contains("does not exist") => PyFileNotFoundError::new_err(text),
        _ => PyValueError::new_err(text),
    }
}

/// `?` on loop-rl results inside binding functions.
pub trait IntoPy<T> {
    fn py_err(self) -> Result<T, PyErr>;
}

impl<T, E: Into<Error>> IntoPy<T> for Result<T, E> {
    fn py_err(self) -> Result<T, PyErr> {
        self.map_err(|e| to_py(e.into()))
    }
}
