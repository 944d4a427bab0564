//! `loop-rl model fit` and `loop-rl model eval` as library functions.

use std::path::Path;

use ndarray::{Array1, Array2, Ix1, Ix2};

use super::ensemble::{DynamicsModel, Members};
use super::trainer::{FitReport, Transitions};
use crate::config::Config;
use crate::error::{Error, Result};
use crate::io::{Npz, read_npz};
use crate::seeding::Seeds;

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

/// Per-member MSE of the mean prediction of `[Δs, r]` (`[Δs]` without a learned reward) on every
/// transition of `data`, mean over rows and target dimensions; and the same MSE of the
/// "no change" predictor (Δs = 0, and r = 0 with a learned reward).
#[allow(clippy::needless_range_loop)]
pub fn one_step_mse(model: &DynamicsModel, data: &TransitionData) -> Result<(Vec<f64>, f64)> {
    let e = model.members();
    let n = data.len();
    let (od, ad) = (data.obs_dim, data.act_dim);
    let d = model.target_dim();
    let mut sums = vec![0f64; e];
    let mut base = 0f64;
    let chunk = 4096;
    let mut ws = model.workspace(chunk.min(n));
    let mut obs = Vec::new();
    let mut act = Vec::new();
    for s in (0..n).step_by(chunk) {
        let rows = chunk.min(n - s);
        obs.clear();
        act.clear();
        for _ in 0..e {
            obs.extend_from_slice(&data.obs[s * od..(s + rows) * od]);
            act.extend_from_slice(&data.actions[s * ad..(s + rows) * ad]);
        }
        let dist = model.predict_distribution(Members::All, &obs, &act, rows, &mut ws)?;
        for m in 0..e {
            for r in 0..rows {
                let i = s + r;
                let o = &dist[(m * rows + r) * 2 * d..][..d];
                for j in 0..od {
                    let t = data.next_obs[i * od + j] - data.obs[i * od + j];
                    sums[m] += ((o[j] - t) as f64).powi(2);
                    if m == 0 {
                        base += (t as f64).powi(2);
                    }
                }
                if d > od {
                    sums[m] += ((o[od] - data.rewards[i]) as f64).powi(2);
                    if m == 0 {
                        base += (data.rewards[i] as f64).powi(2);
                    }
                }
            }
        }
    }
    let denom = (n * d) as f64;
    Ok((sums.into_iter().map(|s| s / denom).collect(), base / denom))
}

/// k-step open-loop error: from each start `i`, every member rolls its mean prediction through
/// the recorded actions `i..i+k` and is compared with the recorded observation after `k` steps.
/// Returns the per-member MSE over starts and observation dimensions, the "no change" MSE
/// (the start observation as the prediction), and the number of starts.
pub fn open_loop_mse(
    model: &DynamicsModel,
    data: &TransitionData,
    k: usize,
    max_starts: usize,
) -> Result<(Vec<f64>, f64, usize)> {
    let starts = data.chain_starts(k, max_starts);
    let e = model.members();
    let (od, ad) = (data.obs_dim, data.act_dim);
    let rows = starts.len();
    if rows == 0 {
        return Ok((vec![f64::NAN; e], f64::NAN, 0));
    }
    let mut ws = model.workspace(rows);
    let mut s = vec![0f32; e * rows * od];
    let mut s2 = vec![0f32; e * rows * od];
    let mut a = vec![0f32; e * rows * ad];
    for m in 0..e {
        for (r, &i) in starts.iter().enumerate() {
            s[(m * rows + r) * od..][..od].copy_from_slice(&data.obs[i * od..(i + 1) * od]);
        }
    }
    for t in 0..k {
        for m in 0..e {
            for (r, &i) in starts.iter().enumerate() {
                let j = i + t;
                a[(m * rows + r) * ad..][..ad].copy_from_slice(&data.actions[j * ad..(j + 1) * ad]);
            }
        }
        model.step_mean(Members::All, &s, &a, rows, &mut s2, None, &mut ws)?;
        std::mem::swap(&mut s, &mut s2);
    }
    let mut mse = vec![0f64; e];
    let mut base = 0f64;
    for (r, &i) in starts.iter().enumerate() {
        let target = &data.next_obs[(i + k - 1) * od..(i + k) * od];
        for m in 0..e {
            let p = &s[(m * rows + r) * od..][..od];
            mse[m] += p
                .iter()
                .zip(target)
                .map(|(p, t)| ((p - t) as f64).powi(2))
                .sum::<f64>();
        }
        base += data.obs[i * od..(i + 1) * od]
            .iter()
            .zip(target)
            .map(|(p, t)| ((p - t) as f64).powi(2))
            .sum::<f64>();
    }
    let denom = (rows * od) as f64;
    Ok((
        mse.into_iter().map(|v| v / denom).collect(),
        base / denom,
        rows,
    ))
}

/// `loop-rl model fit`: trains a fresh ensemble (the `model` section of `config`, seed
/// `run.seed`) on every transition of `data` and writes the model directory `out`. Prints the
/// training summary and returns it. The kernels run on rayon's global pool (the binary sizes it
/// from `run.threads`).
pub fn fit_command(data: &Path, out: &Path, config: &Config) -> Result<FitReport> {
    let set = TransitionData::read(data)?;
    let seeds = Seeds::new(config.run.seed);
    let cfg = config.model.clone();
    let mut model =
        DynamicsModel::new(&cfg, set.obs_dim, set.act_dim, &mut seeds.rng("model-init"))?;
    let report = model.fit(&set.transitions(), &mut seeds.rng("model"))?;
    model.save(out)?;
    println!(
        "model fit on {}: {} transitions (obs_dim {}, act_dim {}), {} train / {} hold-out rows",
        data.display(),
        set.len(),
        set.obs_dim,
        set.act_dim,
        report.train_rows,
        report.holdout_rows
    );
    println!(
        "  {} epochs in {:.2} s ({:.3} s/epoch), last-epoch train NLL {:.4}",
        report.epochs,
        report.seconds,
        report.seconds / report.epochs.max(1) as f64,
        report.train_nll
    );
    println!("  member  hold-out MSE  best epoch  elite");
    for (m, mse) in report.holdout_mse.iter().enumerate() {
        let rank = report.elites.iter().position(|e| *e == m);
        println!(
            "  {m:>6}  {mse:>12.6}  {:>10}  {}",
            report.best_epoch[m],
            rank.map(|r| format!("#{}", r + 1)).unwrap_or_default()
        );
    }
    println!(
        "  elites {:?}, mean elite hold-out MSE {:.6}",
        report.elites,
        report.elite_holdout_mse()
    );
    println!("model directory: {}", out.display());
    Ok(report)
}

/// Horizons of the open-loop error that `model eval` prints.
pub const EVAL_HORIZONS: [usize; 3] = [1, 3, 10];

/// `loop-rl model eval`: the 1-step MSE of `[Δs, r]` per member on every transition of `data`
/// (a hold-out when `data` was not trained on) and the k-step open-loop MSE of the predicted
/// observation for k = 1, 3, 10, each with the "no change" predictor for scale.
pub fn eval_command(model_dir: &Path, data: &Path) -> Result<()> {
    let model = DynamicsModel::load(model_dir)?;
    let set = TransitionData::read(data)?;
    if set.obs_dim != model.obs_dim() || set.act_dim != model.act_dim() {
        return Err(Error::Input(format!(
            "{}: obs_dim {} and act_dim {}, but the model in {} was trained for obs_dim {} and act_dim {}",
            data.display(),
            set.obs_dim,
            set.act_dim,
            model_dir.display(),
            model.obs_dim(),
            model.act_dim()
        )));
    }
    let (mse, base) = one_step_mse(&model, &set)?;
    let target = if model.learns_reward() {
        "[Δs, r]"
    } else {
        "[Δs]"
    };
    println!(
        "model {} ({} members, elites {:?}) on {}: {} transitions",
        model_dir.display(),
        model.members(),
        model.elites(),
        data.display(),
        set.len()
    );
    println!("1-step hold-out MSE of {target} (mean prediction; no-change predictor {base:.6}):");
    println!("  member  MSE           MSE/no-change  elite");
    for (m, v) in mse.iter().enumerate() {
        let rank = model.elites().iter().position(|e| *e == m);
        println!(
            "  {m:>6}  {v:<12.6}  {:<13.4}  {}",
            v / base,
            rank.map(|r| format!("#{}", r + 1)).unwrap_or_default()
        );
    }
    println!(
        "k-step open-loop MSE of the predicted observation (mean prediction through the recorded actions):"
    );
    println!("  k    starts  elite mean    best member   no-change");
    for k in EVAL_HORIZONS {
        let (per, base, starts) = open_loop_mse(&model, &set, k, 5_000)?;
        if starts == 0 {
            println!("  {k:<3}  {starts:>6}  (no {k} consecutive transitions in the file)");
            continue;
        }
        let elite = model.elites().iter().map(|&e| per[e]).sum::<f64>() / model.num_elites() as f64;
        let best = per.iter().copied().fold(f64::INFINITY, f64::min);
        println!("  {k:<3}  {starts:>6}  {elite:<12.6}  {best:<12.6}  {base:.6}");
    }
    Ok(())
}
