//! Named parameters in a fixed order, initialisation, and safetensors checkpoints.

use crate::{Error, Result};
use candle_core::{Device, Tensor, Var};
use rand::Rng;
use rand_distr::{Distribution, Normal, Uniform};
use std::collections::HashMap;
use std::path::Path;

/// A seeded generator for network initialisation.
pub fn init_rng(seed: u64) -> rand_pcg::Pcg64Mcg {
    rand_pcg::Pcg64Mcg::new(seed as u128 | 1 << 64)
}

/// Named variables, in a fixed order (the order of construction).
#[derive(Clone, Default)]
pub struct Params {
    entries: Vec<(String, Var)>,
}

impl std::fmt::Debug for Params {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_list()
            .entries(self.entries.iter().map(|(n, v)| (n, v.dims().to_vec())))
            .finish()
    }
}

impl Params {
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds a variable. Panics on a duplicate name (a programming error).
    pub fn push(&mut self, name: impl Into<String>, var: Var) {
        let name = name.into();
        assert!(
            self.get(&name).is_none(),
            "duplicate parameter name `{name}`"
        );
        self.entries.push((name, var));
    }

    /// Adds all of `other`'s variables with `prefix.` before their names.
    pub fn extend_prefixed(&mut self, prefix: &str, other: &Params) {
        for (n, v) in &other.entries {
            self.push(format!("{prefix}.{n}"), v.clone());
        }
    }

    /// Returns `other` with `prefix.` before every name.
    pub fn prefixed(self, prefix: &str) -> Params {
        let mut p = Params::new();
        p.extend_prefixed(prefix, &self);
        p
    }

    pub fn get(&self, name: &str) -> Option<&Var> {
        self.entries.iter().find(|(n, _)| n == name).map(|(_, v)| v)
    }

    pub fn iter(&self) -> impl Iterator<Item = (&str, &Var)> {
        self.entries.iter().map(|(n, v)| (n.as_str(), v))
    }

    pub fn vars(&self) -> Vec<Var> {
        self.entries.iter().map(|(_, v)| v.clone()).collect()
    }

    pub fn names(&self) -> Vec<&str> {
        self.entries.iter().map(|(n, _)| n.as_str()).collect()
    }

    pub fn len(&self) -> usize {
        self.entries.len()
    }

    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// Total number of scalars.
    pub fn numel(&self) -> usize {
        self.entries.iter().map(|(_, v)| v.elem_count()).sum()
    }

    /// Writes all parameters to a safetensors file; a parameter holding NaN or ±∞ is an error
    /// and nothing is written (a diverged network never replaces a good checkpoint).
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        for (name, var) in &self.entries {
            let values = var
                .as_detached_tensor()
                .to_dtype(candle_core::DType::F64)?
                .flatten_all()?
                .to_vec1::<f64>()?;
            if values.iter().any(|v| !v.is_finite()) {
                return Err(crate::Error::NonFinite {
                    file: path.as_ref().display().to_string(),
                    name: name.clone(),
                });
            }
        }
        let map: HashMap<String, Tensor> = self
            .entries
            .iter()
            .map(|(n, v)| (n.clone(), v.as_detached_tensor()))
            .collect();
        let path = path.as_ref();
        candle_core::safetensors::save(&map, path).map_err(|e| Error::at_file(path, true, e))
    }

    /// Reads a safetensors file into these parameters. Every parameter must be present with the
    /// same shape and dtype and the file must hold nothing else; otherwise nothing is changed and
    /// the error names the tensor.
    pub fn load(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        let file = path.display().to_string();
        let device = self
            .entries
            .first()
            .map(|(_, v)| v.device().clone())
            .unwrap_or(Device::Cpu);
        let map = candle_core::safetensors::load(path, &device)
            .map_err(|e| Error::at_file(path, false, e))?;
        self.load_map(&file, &map)
    }

    /// Like [`Params::load`], from tensors already in memory (`origin` names them in errors).
    pub fn load_map(&self, origin: &str, map: &HashMap<String, Tensor>) -> Result<()> {
        for (name, var) in &self.entries {
            let Some(t) = map.get(name) else {
                let mut available: Vec<&String> = map.keys().collect();
                available.sort();
                return Err(Error::MissingTensor {
                    file: origin.to_string(),
                    name: name.clone(),
                    available: available
                        .iter()
                        .map(|s| s.as_str())
                        .collect::<Vec<_>>()
                        .join(", "),
                });
            };
            if t.dims() != var.dims() {
                return Err(Error::ShapeMismatch {
                    file: origin.to_string(),
                    name: name.clone(),
                    expected: var.dims().to_vec(),
                    found: t.dims().to_vec(),
                });
            }
            if t.dtype() != var.dtype() {
                return Err(Error::DTypeMismatch {
                    file: origin.to_string(),
                    name: name.clone(),
                    expected: var.dtype(),
                    found: t.dtype(),
                });
            }
        }
        let mut extra: Vec<&String> = map.keys().filter(|k| self.get(k).is_none()).collect();
        extra.sort();
        if let Some(name) = extra.first() {
            return Err(Error::UnexpectedTensor {
                file: origin.to_string(),
                name: name.to_string(),
                expected: self.names().join(", "),
            });
        }
        for (name, var) in &self.entries {
            var.set(&map[name])?;
        }
        Ok(())
    }

    /// Copies values from `src` (same names and shapes) into these parameters.
    pub fn copy_from(&self, src: &Params) -> Result<()> {
        if self.len() != src.len() {
            return Err(Error::Config(format!(
                "copy_from: {} parameters, source has {}",
                self.len(),
                src.len()
            )));
        }
        for ((n, dst), (sn, s)) in self.entries.iter().zip(&src.entries) {
            if dst.dims() != s.dims() {
                return Err(Error::ShapeMismatch {
                    file: "copy_from".into(),
                    name: format!("{n} <- {sn}"),
                    expected: dst.dims().to_vec(),
                    found: s.dims().to_vec(),
                });
            }
            dst.set(&s.as_detached_tensor())?;
        }
        Ok(())
    }

    /// `self <- (1 - tau) self + tau src`, variable by variable (a target network following
    /// its source; same order and shapes, as [`Params::copy_from`]).
    pub fn polyak_from(&self, src: &Params, tau: f64) -> Result<()> {
        if self.len() != src.len() {
            return Err(Error::Config(format!(
                "polyak_from: {} parameters, source has {}",
                self.len(),
                src.len()
            )));
        }
        for ((_, dst), (_, s)) in self.entries.iter().zip(&src.entries) {
            crate::optim::polyak_update(dst, s, tau)?;
        }
        Ok(())
    }
}

/// A `Var` from values, with a shape.
pub(crate) fn var_from(values: Vec<f32>, shape: &[usize], device: &Device) -> Result<Var> {
    Ok(Var::from_tensor(
        &Tensor::from_vec(values, shape, &Device::Cpu)?.to_device(device)?,
    )?)
}

/// `U(-bound, bound)` values.
pub(crate) fn uniform(rng: &mut impl Rng, len: usize, bound: f32) -> Vec<f32> {
    if bound == 0.0 {
        return vec![0.0; len];
    }
    let d = Uniform::new_inclusive(-bound, bound).expect("valid bound");
    (0..len).map(|_| d.sample(rng)).collect()
}

/// Normal(0, std) truncated to two standard deviations (redrawn outside).
pub(crate) fn trunc_normal(rng: &mut impl Rng, len: usize, std: f32) -> Vec<f32> {
    let d = Normal::new(0.0f32, 1.0).expect("valid normal");
    (0..len)
        .map(|_| {
            loop {
                let v: f32 = d.sample(rng);
                if v.abs() <= 2.0 {
                    break v * std;
                }
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_non_finite_parameter_is_never_saved() {
        let dir = std::env::temp_dir().join(format!("loop-nn-finite-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("p.safetensors");
        let mut p = Params::new();
        let w = Var::from_vec(vec![1f32, 2.0, 3.0], 3, &Device::Cpu).unwrap();
        p.push("w", w.clone());
        p.save(&path).unwrap();
        let good = std::fs::read(&path).unwrap();
        for bad in [f32::NAN, f32::INFINITY] {
            w.set(&Tensor::from_vec(vec![1f32, bad, 3.0], 3, &Device::Cpu).unwrap())
                .unwrap();
            let err = p.save(&path).unwrap_err().to_string();
            assert!(err.contains("`w`") && err.contains("non-finite"), "{err}");
            assert_eq!(std::fs::read(&path).unwrap(), good, "the good file stays");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
