//! `loop-rl model fit` and `loop-rl model eval` as library functions.

use std::path::Path;

use super::ensemble::{DynamicsModel, Members};
use super::trainer::FitReport;
use crate::buffer::TransitionData;
use crate::config::Config;
use crate::error::{Error, Result};
use crate::seeding::Seeds;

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

/// Checks that `out` may receive a model directory before anything is trained: it does not exist,
/// is an empty directory, or (with `force`) is a model directory (it holds `model.json`). A file,
/// or a directory that holds something else, is never replaced.
pub fn check_model_out(out: &Path, force: bool) -> Result<()> {
    let meta = match std::fs::symlink_metadata(out) {
        Ok(m) => m,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(Error::Input(format!("--out {}: {e}", out.display()))),
    };
    if let Some(reason) = crate::io::missing_reason(out) {
        return Err(Error::Input(format!(
            "--out {} {reason}; choose another --out",
            out.display()
        )));
    }
    if !out.is_dir() {
        return Err(Error::Input(format!(
            "--out {} is a {}, not a model directory; choose another --out",
            out.display(),
            if meta.file_type().is_symlink() {
                "symbolic link to a file"
            } else {
                "file"
            }
        )));
    }
    let empty = std::fs::read_dir(out)
        .map_err(|e| Error::Input(format!("--out {}: {e}", out.display())))?
        .next()
        .is_none();
    if empty {
        return Ok(());
    }
    let is_model = out.join(super::ensemble::META_FILE).is_file();
    match (is_model, force) {
        (true, true) => Ok(()),
        (true, false) => Err(Error::Input(format!(
            "--out {} already holds a model; pass --force to replace it (the old one stays until the new one is completely written), or choose another --out",
            out.display()
        ))),
        (false, _) => Err(Error::Input(format!(
            "--out {} is a directory that holds other files (no {}), not a model directory; choose another --out (--force replaces only model directories)",
            out.display(),
            super::ensemble::META_FILE
        ))),
    }
}

/// `loop-rl model fit`: trains a fresh ensemble (the `model` section of `config`, seed
/// `run.seed`) on every transition of `data` and writes the model directory `out`. Prints the
/// training summary and returns it. The kernels run on rayon's global pool (the binary sizes it
/// from `run.threads`). An existing model directory `out` is refused unless `force` (see
/// [`check_model_out`]), before the data is read; the directory is written beside `out` and
/// then takes its place in one step, so an error (a full disk included) or an interruption never
/// leaves a mix of old and new files.
pub fn fit_command(data: &Path, out: &Path, config: &Config, force: bool) -> Result<FitReport> {
    check_model_out(out, force)?;
    let set = crate::data::read_transitions(data, crate::data::NextObs::Auto)?;
    let seeds = Seeds::new(config.run.seed);
    let cfg = config.model.clone();
    let mut model =
        DynamicsModel::new(&cfg, set.obs_dim, set.act_dim, &mut seeds.rng("model-init"))?;
    // An epoch's line at most every `run.log_every_s`, the first and the last always.
    let mut lines = crate::train::progress::LineThrottle::new(config.run.log_every_s);
    let report =
        model.fit_with_progress(&set.transitions(), &mut seeds.rng("model"), &mut |p| {
            if let Some(line) = lines.offer(p.line()) {
                eprintln!("{line}");
            }
        })?;
    if let Some(line) = lines.flush() {
        eprintln!("{line}");
    }
    crate::io::write_dir_atomic(out, |dir| model.save(dir))?;
    println!(
        "model fit on {}: {} transitions (obs_dim {}, act_dim {}), {} train / {} hold-out rows",
        data.display(),
        set.len(),
        set.obs_dim,
        set.act_dim,
        report.train_rows,
        report.holdout_rows
    );
    let ended = match report.stopped_by.cap_key() {
        None => "early stopping".to_string(),
        Some(key) => format!("the cap {key} (before early stopping)"),
    };
    println!(
        "  {} epochs in {:.2} s ({:.3} s/epoch), last-epoch train NLL {:.4}; ended by {ended}",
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
    let set = crate::data::read_transitions(data, crate::data::NextObs::Auto)?;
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

/// The fitted model in `dir` (`offline.model`) for a task of `obs_dim`/`act_dim`; a model of
/// other dims is an error that says how to fit one on the dataset.
pub fn load_offline_model(dir: &Path, obs_dim: usize, act_dim: usize) -> Result<DynamicsModel> {
    DynamicsModel::load_for(dir, obs_dim, act_dim).map_err(|e| match e {
        e @ Error::ModelDims { .. } => Error::Input(format!(
            "offline.model {e}; fit one on this dataset with `loop-rl model fit --data DATASET --out DIR`"
        )),
        other => other,
    })
}
