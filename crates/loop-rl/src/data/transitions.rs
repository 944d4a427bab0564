//! Transitions `(s, a, r, s', terminated)`: what the dynamics model and the offline learners train
//! on. Read from our `.npz` transitions layout or built from a step-wise dataset
//! ([`super::Dataset::qlearning`]).

use std::path::Path;

use ndarray::{Array1, Array2};

use crate::buffer::TransitionData;
use crate::error::{Error, Result};
use crate::io::{Npz, NpzFile, read_npz};

fn get2(file: &mut NpzFile, name: &str) -> Result<Array2<f32>> {
    get(file, name, "[N, dim] float32")
}

fn get1(file: &mut NpzFile, name: &str) -> Result<Array1<f32>> {
    get(file, name, "[N] float32")
}

/// A float32 or float64 array (converted to f32). A missing array, or one of another dtype or
/// number of dimensions, gets the layout's shapes in its error.
fn get<D: ndarray::Dimension>(
    file: &mut NpzFile,
    name: &str,
    expected: &str,
) -> Result<ndarray::Array<f32, D>> {
    if !file.has(name) {
        return Err(shape_hint(file.no_array(name), name, expected));
    }
    let header = file.header(name)?;
    let float = matches!(header.descr.as_str(), "<f4" | ">f4" | "<f8" | ">f8");
    if !float || D::NDIM.is_some_and(|n| n != header.shape.len()) {
        return Err(shape_hint(
            Error::Input(format!(
                "{}: array `{name}` is {} of shape {}",
                file.path().display(),
                crate::io::dtype_name(&header.descr),
                crate::io::shape_str(&header.shape)
            )),
            name,
            expected,
        ));
    }
    match header.descr.as_str() {
        "<f8" | ">f8" => Ok(file.get::<f64, D>(name)?.mapv(|v| v as f32)),
        _ => file.get::<f32, D>(name),
    }
}

fn shape_hint(e: Error, name: &str, expected: &str) -> Error {
    Error::Input(format!(
        "{e}; `{name}` must be {expected} (a transitions file holds obs [N, obs_dim], actions [N, act_dim], rewards [N], next_obs [N, obs_dim], terminated [N])"
    ))
}

impl TransitionData {
    /// Reads and checks a transitions file; a missing array or a wrong shape names the array and
    /// the shape expected.
    pub fn read(path: &Path) -> Result<Self> {
        let mut file = read_npz(path)?;
        let obs = get2(&mut file, "obs")?;
        let actions = get2(&mut file, "actions")?;
        let rewards = get1(&mut file, "rewards")?;
        let next_obs = get2(&mut file, "next_obs")?;
        let terminated = if file.has("terminated") {
            super::npz::flags(&mut file, "terminated")?
        } else {
            let e = file.no_array("terminated");
            return Err(shape_hint(e, "terminated", "[N] bool, or numbers 0/1"));
        };
        let (n, od) = obs.dim();
        let ad = actions.ncols();
        let expect = |name: &str, found: &[usize], want: &[usize]| -> Result<()> {
            if found != want {
                return Err(Error::Input(format!(
                    "{}: array `{name}` has shape {found:?}, expected {want:?} (N = {n} rows of `obs`)",
                    path.display()
                )));
            }
            Ok(())
        };
        expect("actions", actions.shape(), &[n, ad])?;
        expect("rewards", rewards.shape(), &[n])?;
        expect("next_obs", next_obs.shape(), &[n, od])?;
        expect("terminated", &[terminated.len()], &[n])?;
        if n == 0 || od == 0 || ad == 0 {
            return Err(Error::Input(format!(
                "{}: empty transitions (obs {:?}, actions {:?})",
                path.display(),
                obs.shape(),
                actions.shape()
            )));
        }
        let flat = |a: Array2<f32>| a.as_standard_layout().iter().copied().collect::<Vec<_>>();
        let data = Self {
            obs_dim: od,
            act_dim: ad,
            obs: flat(obs),
            actions: flat(actions),
            rewards: rewards.to_vec(),
            next_obs: flat(next_obs),
            terminated,
        };
        for (name, v, width) in [
            ("obs", &data.obs, od),
            ("actions", &data.actions, ad),
            ("rewards", &data.rewards, 1),
            ("next_obs", &data.next_obs, od),
        ] {
            if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                return Err(Error::Input(format!(
                    "{}: array `{name}` holds a non-finite value ({}) in row {}",
                    path.display(),
                    v[i],
                    i / width
                )));
            }
        }
        Ok(data)
    }

    /// Writes the arrays as float32 (`terminated` as bool), through a temporary file renamed
    /// into place.
    pub fn write(&self, path: &Path) -> Result<()> {
        let n = self.rewards.len();
        let arr2 = |v: &[f32], d: usize| {
            Array2::from_shape_vec((n, d), v.to_vec()).map_err(|e| Error::Input(e.to_string()))
        };
        crate::io::write_file_atomic(path, |tmp| {
            let mut npz = Npz::create(tmp)?;
            npz.add("obs", &arr2(&self.obs, self.obs_dim)?)?;
            npz.add("actions", &arr2(&self.actions, self.act_dim)?)?;
            npz.add("rewards", &Array1::from(self.rewards.clone()))?;
            npz.add("next_obs", &arr2(&self.next_obs, self.obs_dim)?)?;
            npz.add("terminated", &Array1::from(self.terminated.clone()))?;
            npz.finish()
        })
    }
}
