//! One full `DynamicsModel::fit` (spec §2.3, the default config: 7 members, 4 × 200 SiLU, batch
//! 256, hold-out 20 % capped at 5000, patience 5, restore-best) on 50,000 transitions of
//! HalfCheetah dimensions (17 observations, 6 actions; synthetic smooth dynamics with noise, so
//! no simulator is needed), against the same training in PyTorch
//! (`scripts/bench_torch_model_fit.py`) in the same run:
//!
//! - seconds per epoch: a call with exactly 3 epochs (early stopping off);
//! - seconds per call: one call with early stopping (its epoch count printed, since the two
//!   implementations draw different hold-outs and shuffles and may stop at different epochs).
//!
//! `TORCH_PYTHONPATH=/path/to/torch cargo bench -p loop-rl --bench model_fit [-- --rows N
//! --threads T --max-epochs E --quick]` (or PYTHONPATH). `--max-epochs` caps the early-stopping
//! call (default: the config's 100); `--quick` is 5000 rows and 5 epochs. Without an importable
//! torch the PyTorch column is skipped. PyTorch runs with `OMP_WAIT_POLICY=PASSIVE` (override:
//! `TORCH_OMP_WAIT_POLICY`). The W3 workload (one ensemble training step) is benchmarked in
//! loop-nn (`cargo bench -p loop-nn --bench nn`).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;

use loop_rl::buffer::Transitions;
use loop_rl::config::ModelConfig;
use loop_rl::model::{DynamicsModel, FitReport};
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use rand_pcg::Pcg64;

const OBS: usize = 17;
const ACT: usize = 6;

struct Data {
    obs: Vec<f32>,
    actions: Vec<f32>,
    rewards: Vec<f32>,
    next_obs: Vec<f32>,
}

/// `s' = 0.95 s + 0.2 tanh(A s + B a) + 0.01 ε`, `r = tanh(c·s) - 0.1 |a|²`, uniform actions in
/// [-1, 1], episodes of 1000 steps from `s ~ N(0, 0.1²)`.
fn synthetic(n: usize, seed: u64) -> Data {
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut g = |scale: f32, len: usize| -> Vec<f32> {
        (0..len)
            .map(|_| scale * rng.sample::<f32, _>(StandardNormal))
            .collect()
    };
    let a_m = g(1.0 / (OBS as f32).sqrt(), OBS * OBS);
    let b_m = g(1.0 / (ACT as f32).sqrt(), OBS * ACT);
    let c = g(1.0 / (OBS as f32).sqrt(), OBS);
    let mut d = Data {
        obs: Vec::with_capacity(n * OBS),
        actions: Vec::with_capacity(n * ACT),
        rewards: Vec::with_capacity(n),
        next_obs: Vec::with_capacity(n * OBS),
    };
    let mut s = vec![0f32; OBS];
    for t in 0..n {
        if t % 1000 == 0 {
            s.iter_mut()
                .for_each(|v| *v = 0.1 * rng.sample::<f32, _>(StandardNormal));
        }
        let a: Vec<f32> = (0..ACT).map(|_| rng.random_range(-1.0..=1.0)).collect();
        let mut s2 = vec![0f32; OBS];
        for i in 0..OBS {
            let mut z = 0f32;
            for j in 0..OBS {
                z += a_m[i * OBS + j] * s[j];
            }
            for j in 0..ACT {
                z += b_m[i * ACT + j] * a[j];
            }
            s2[i] = 0.95 * s[i] + 0.2 * z.tanh() + 0.01 * rng.sample::<f32, _>(StandardNormal);
        }
        let r = c.iter().zip(&s).map(|(c, s)| c * s).sum::<f32>().tanh()
            - 0.1 * a.iter().map(|v| v * v).sum::<f32>();
        d.obs.extend_from_slice(&s);
        d.actions.extend_from_slice(&a);
        d.rewards.push(r);
        d.next_obs.extend_from_slice(&s2);
        s = s2;
    }
    d
}

fn write_raw(dir: &Path, d: &Data, cfg: &ModelConfig) {
    std::fs::create_dir_all(dir).unwrap();
    for (name, v) in [
        ("obs.f32", &d.obs),
        ("actions.f32", &d.actions),
        ("rewards.f32", &d.rewards),
        ("next_obs.f32", &d.next_obs),
    ] {
        let bytes: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
        std::fs::write(dir.join(name), bytes).unwrap();
    }
    let meta = serde_json::json!({
        "obs_dim": OBS, "act_dim": ACT, "rows": d.rewards.len(),
        "hidden": cfg.hidden, "weight_decay": cfg.weight_decay,
    });
    std::fs::write(dir.join("meta.json"), meta.to_string()).unwrap();
}

fn rust_fit(d: &Data, cfg: &ModelConfig, seed: u64) -> FitReport {
    let t = Transitions {
        obs: &d.obs,
        actions: &d.actions,
        rewards: &d.rewards,
        next_obs: &d.next_obs,
    };
    let mut init = Pcg64::seed_from_u64(seed);
    let mut model = DynamicsModel::new(cfg, OBS, ACT, &mut init).unwrap();
    model.fit(&t, &mut Pcg64::seed_from_u64(seed + 1)).unwrap()
}

fn torch(
    dir: &Path,
    threads: usize,
    fixed_epochs: usize,
    max_epochs: usize,
) -> Option<serde_json::Value> {
    let script =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../scripts/bench_torch_model_fit.py");
    let python = || {
        let mut c = Command::new("python3");
        if let Some(p) = std::env::var_os("TORCH_PYTHONPATH") {
            c.env("PYTHONPATH", p);
        }
        // Passive OpenMP waits: on a busy machine PyTorch's default spinning is slower (the
        // stronger baseline, as in scripts/bench_nn.sh); TORCH_OMP_WAIT_POLICY overrides.
        let policy = std::env::var("TORCH_OMP_WAIT_POLICY").unwrap_or("PASSIVE".into());
        c.env("OMP_WAIT_POLICY", policy);
        c
    };
    let probe = python().args(["-c", "import torch"]).output().ok()?;
    if !probe.status.success() {
        eprintln!(
            "PyTorch not importable (set TORCH_PYTHONPATH or PYTHONPATH to a torch install): skipping the PyTorch column"
        );
        return None;
    }
    let out = python()
        .arg(script)
        .arg("--data")
        .arg(dir)
        .args(["--threads", &threads.to_string()])
        .args(["--fixed-epochs", &fixed_epochs.to_string()])
        .args(["--max-epochs", &max_epochs.to_string()])
        .output()
        .ok()?;
    if !out.status.success() {
        eprintln!(
            "PyTorch run failed:\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        return None;
    }
    let text = String::from_utf8_lossy(&out.stdout);
    serde_json::from_str(text.lines().last()?).ok()
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let threads_arg = args
        .iter()
        .position(|a| a == "--threads")
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(2usize);
    // SAFETY: first thing in main, no other thread exists yet.
    unsafe { loop_nn::init_threading(Some(threads_arg)) };
    let value = |flag: &str| -> Option<usize> {
        args.iter()
            .position(|a| a == flag)
            .and_then(|i| args.get(i + 1))
            .and_then(|v| v.parse().ok())
    };
    let quick = args.iter().any(|a| a == "--quick");
    let rows = value("--rows").unwrap_or(if quick { 5_000 } else { 50_000 });
    let threads = threads_arg;
    let fixed_epochs = 3;
    let base = ModelConfig::default();
    let max_epochs = value("--max-epochs").unwrap_or(if quick { 5 } else { base.max_epochs });

    let data = synthetic(rows, 0);
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../target/bench_model_fit");
    let dir = std::env::var_os("CARGO_TARGET_DIR")
        .map(|t| PathBuf::from(t).join("bench_model_fit"))
        .unwrap_or(dir);
    write_raw(&dir, &data, &base);
    println!(
        "model_fit: {rows} transitions ({OBS} obs, {ACT} actions), {} members x {:?} SiLU, batch {}, {threads} threads",
        base.ensemble_size, base.hidden, base.batch_size
    );

    let (fixed, full) = {
        let fixed_cfg = ModelConfig {
            max_epochs: fixed_epochs,
            patience: usize::MAX,
            ..base.clone()
        };
        let fixed = rust_fit(&data, &fixed_cfg, 1);
        assert_eq!(fixed.epochs, fixed_epochs);
        let full_cfg = ModelConfig {
            max_epochs,
            ..base.clone()
        };
        (fixed, rust_fit(&data, &full_cfg, 1))
    };
    let rust_epoch = fixed.seconds / fixed.epochs as f64;
    let t = torch(&dir, threads, fixed_epochs, max_epochs);
    let get = |k: &str| t.as_ref().and_then(|v| v[k].as_f64());
    let ratio = |a: f64, b: Option<f64>| b.map(|b| format!("{:.2}x", a / b)).unwrap_or("-".into());
    let show = |v: Option<f64>| v.map(|v| format!("{v:.3}")).unwrap_or("-".into());
    let mut out = std::io::stdout().lock();
    writeln!(
        out,
        "{:<34} {:>10} {:>10} {:>12}",
        "", "loop-rl", "PyTorch", "loop-rl/PT"
    )
    .unwrap();
    writeln!(
        out,
        "{:<34} {:>10.3} {:>10} {:>12}",
        format!("s/epoch ({fixed_epochs}-epoch call)"),
        rust_epoch,
        show(get("seconds_per_epoch")),
        ratio(rust_epoch, get("seconds_per_epoch"))
    )
    .unwrap();
    writeln!(
        out,
        "{:<34} {:>10.3} {:>10} {:>12}",
        "s/call (early stopping)",
        full.seconds,
        show(get("fit_seconds")),
        ratio(full.seconds, get("fit_seconds"))
    )
    .unwrap();
    writeln!(
        out,
        "{:<34} {:>10} {:>10} {:>12}",
        "  epochs of that call",
        full.epochs,
        get("fit_epochs")
            .map(|v| format!("{v}"))
            .unwrap_or("-".into()),
        ""
    )
    .unwrap();
    let full_epoch = full.seconds / full.epochs as f64;
    writeln!(
        out,
        "{:<34} {:>10.3} {:>10} {:>12}",
        "  s/epoch of that call",
        full_epoch,
        show(get("fit_seconds_per_epoch")),
        ratio(full_epoch, get("fit_seconds_per_epoch"))
    )
    .unwrap();
    writeln!(
        out,
        "{:<34} {:>10.3e} {:>10} {:>12}",
        "  elite hold-out MSE",
        full.elite_holdout_mse(),
        get("elite_holdout_mse")
            .map(|v| format!("{v:.3e}"))
            .unwrap_or("-".into()),
        ""
    )
    .unwrap();
}
