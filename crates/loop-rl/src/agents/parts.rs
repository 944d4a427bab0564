//! A learner's checkpoint, declared once as a list of parts that [`save_parts`] and
//! [`load_parts`] both walk, so that what is saved and what is restored cannot drift apart.

use std::path::Path;

use loop_nn::{Adam, Params};
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::error::Result;
use crate::io::{read_json, write_json};

/// One file of a checkpoint, by its name in the checkpoint directory.
pub(crate) enum Part<'a> {
    /// Network parameters (safetensors). `Params` holds the networks' own variables, so loading
    /// writes into the networks.
    Params(&'static str, Params),
    /// An optimiser's moments and step count (safetensors).
    Optimiser(&'static str, &'a mut Adam),
    /// Serialisable state (JSON): counters, random streams, running sums.
    Json(&'static str, &'a mut dyn JsonPart),
}

/// A value saved as JSON and restored in place.
pub(crate) trait JsonPart {
    fn write(&self, path: &Path) -> Result<()>;
    fn read(&mut self, path: &Path) -> Result<()>;
}

impl<T: Serialize + DeserializeOwned> JsonPart for T {
    fn write(&self, path: &Path) -> Result<()> {
        write_json(path, self)
    }
    fn read(&mut self, path: &Path) -> Result<()> {
        *self = read_json(path)?;
        Ok(())
    }
}

/// Writes every part into `dir`, in order.
pub(crate) fn save_parts(dir: &Path, parts: Vec<Part<'_>>) -> Result<()> {
    for part in parts {
        match part {
            Part::Params(file, params) => params.save(dir.join(file))?,
            Part::Optimiser(file, opt) => opt.save(dir.join(file))?,
            Part::Json(file, value) => value.write(&dir.join(file))?,
        }
    }
    Ok(())
}

/// Restores every part from `dir`, in the same order.
pub(crate) fn load_parts(dir: &Path, parts: Vec<Part<'_>>) -> Result<()> {
    for part in parts {
        match part {
            Part::Params(file, params) => params.load(dir.join(file))?,
            Part::Optimiser(file, opt) => opt.load(dir.join(file))?,
            Part::Json(file, value) => value.read(&dir.join(file))?,
        }
    }
    Ok(())
}
