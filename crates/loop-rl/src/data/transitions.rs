//! Transitions `(s, a, r, s', terminated)`: what the dynamics model and the offline learners train
//! on. Read from our `.npz` transitions layout or built from a step-wise dataset
//! ([`super::Dataset::qlearning`]).

use std::path::Path;

use ndarray::{Array1, Array2, Ix1, Ix2};

use crate::error::{Error, Result};
use crate::io::{Npz, read_npz};
use crate::model::Transitions;

/// Transitions read from (or written to) an `.npz` file with arrays `obs` `[N, obs_dim]`,
/// `actions` `[N, act_dim]`, `rewards` `[N]`, `next_obs` `[N, obs_dim]` and `terminated` `[N]`
/// (float32 or float64; `terminated` also bool).
#[derive(Debug, Clone, PartialEq)]
pub struct TransitionData {
    pub obs_dim: usize,
    pub act_dim: usize,
    pub obs: Vec<f32>,
    pub actions: Vec<f32>,
    pub rewards: Vec<f32>,
    pub next_obs: Vec<f32>,
    pub terminated: Vec<bool>,
}

fn get2(file: &mut crate::io::NpzFile, path: &Path, name: &str) -> Result<Array2<f32>> {
    match file.get::<f32, Ix2>(name) {
        Ok(a) => Ok(a),
        Err(e32) => match file.get::<f64, Ix2>(name) {
            Ok(a) => Ok(a.mapv(|v| v as f32)),
            Err(_) => Err(shape_hint(e32, path, name, "[N, dim] float32")),
        },
    }
}

fn get1(file: &mut crate::io::NpzFile, path: &Path, name: &str) -> Result<Array1<f32>> {
    match file.get::<f32, Ix1>(name) {
        Ok(a) => Ok(a),
        Err(e32) => match file.get::<f64, Ix1>(name) {
            Ok(a) => Ok(a.mapv(|v| v as f32)),
            Err(_) => match file.get::<bool, Ix1>(name) {
                Ok(a) => Ok(a.mapv(|v| f32::from(u8::from(v)))),
                Err(_) => Err(shape_hint(e32, path, name, "[N] float32")),
            },
        },
    }
}

fn shape_hint(e: Error, path: &Path, name: &str, expected: &str) -> Error {
    let _ = path;
    Error::Input(format!(
        "{e}; `{name}` must be {expected} (a transitions file holds obs [N, obs_dim], actions [N, act_dim], rewards [N], next_obs [N, obs_dim], terminated [N])"
    ))
}

impl TransitionData {
    /// Reads and checks a transitions file; a missing array or a wrong shape names the array and
    /// the shape expected.
    pub fn read(path: &Path) -> Result<Self> {
        let mut file = read_npz(path)?;
        let obs = get2(&mut file, path, "obs")?;
        let actions = get2(&mut file, path, "actions")?;
        let rewards = get1(&mut file, path, "rewards")?;
        let next_obs = get2(&mut file, path, "next_obs")?;
        let terminated = get1(&mut file, path, "terminated")?;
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
        expect("terminated", terminated.shape(), &[n])?;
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
            terminated: terminated.iter().map(|t| *t != 0.0).collect(),
        };
        for (name, v) in [
            ("obs", &data.obs),
            ("actions", &data.actions),
            ("rewards", &data.rewards),
            ("next_obs", &data.next_obs),
        ] {
            if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                return Err(Error::Input(format!(
                    "{}: array `{name}` holds a non-finite value at flat index {i}",
                    path.display()
                )));
            }
        }
        Ok(data)
    }

    /// Writes the arrays as float32 (`terminated` as bool).
    pub fn write(&self, path: &Path) -> Result<()> {
        let n = self.rewards.len();
        let arr2 = |v: &[f32], d: usize| {
            Array2::from_shape_vec((n, d), v.to_vec()).map_err(|e| Error::Input(e.to_string()))
        };
        let mut npz = Npz::create(path)?;
        npz.add("obs", &arr2(&self.obs, self.obs_dim)?)?;
        npz.add("actions", &arr2(&self.actions, self.act_dim)?)?;
        npz.add("rewards", &Array1::from(self.rewards.clone()))?;
        npz.add("next_obs", &arr2(&self.next_obs, self.obs_dim)?)?;
        npz.add("terminated", &Array1::from(self.terminated.clone()))?;
        npz.finish()
    }

    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    /// Fills `batch` with a uniform minibatch (with replacement): the offline learners' sampler.
    pub fn sample_into(&self, batch: &mut crate::buffer::Batch, rng: &mut impl rand::Rng) {
        let (o, a, n) = (self.obs_dim, self.act_dim, self.len());
        for i in 0..batch.size {
            let k = rng.random_range(0..n);
            batch.obs[i * o..(i + 1) * o].copy_from_slice(&self.obs[k * o..(k + 1) * o]);
            batch.actions[i * a..(i + 1) * a].copy_from_slice(&self.actions[k * a..(k + 1) * a]);
            batch.rewards[i] = self.rewards[k];
            batch.next_obs[i * o..(i + 1) * o].copy_from_slice(&self.next_obs[k * o..(k + 1) * o]);
            batch.terminated[i] = if self.terminated[k] { 1.0 } else { 0.0 };
        }
    }

    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    pub fn transitions(&self) -> Transitions<'_> {
        Transitions {
            obs: &self.obs,
            actions: &self.actions,
            rewards: &self.rewards,
            next_obs: &self.next_obs,
        }
    }

    /// Starts `i` of `k` consecutive transitions `i..i+k` of one episode (each `next_obs` equal
    /// to the following `obs`, no termination before the last), at most `cap`, evenly spaced.
    pub fn chain_starts(&self, k: usize, cap: usize) -> Vec<usize> {
        let n = self.len();
        let od = self.obs_dim;
        // link[j]: transition j continues into j + 1.
        let link: Vec<bool> = (0..n.saturating_sub(1))
            .map(|j| {
                !self.terminated[j]
                    && self.next_obs[j * od..(j + 1) * od] == self.obs[(j + 1) * od..(j + 2) * od]
            })
            .collect();
        let mut starts = Vec::new();
        let mut run = 0usize; // transitions in the current chain ending at i
        for i in 0..n {
            run = if i > 0 && link[i - 1] { run + 1 } else { 1 };
            if run >= k {
                starts.push(i + 1 - k);
            }
        }
        if starts.len() > cap {
            let step = starts.len() as f64 / cap as f64;
            starts = (0..cap)
                .map(|j| starts[(j as f64 * step) as usize])
                .collect();
        }
        starts
    }
}
