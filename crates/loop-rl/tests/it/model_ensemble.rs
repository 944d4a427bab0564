//! The dynamics ensemble (spec §2.3) on random-action Pendulum-v1 transitions, with the small
//! test configuration of `model_common` (4 members, 3 elites, 2 × 64 SiLU; every other value the
//! §2.3 default): accuracy against "no change", calibration of the predicted variances, fused
//! against generic paths, determinism, warm start, restore-best, save/load and bad input.

use crate::common::model::{random_transitions, small_config};
use loop_nn::{Device, Tensor, force_generic};
use loop_rl::Seeds;
use loop_rl::buffer::TransitionData;
use loop_rl::config::ModelConfig;
use loop_rl::model::cli::one_step_mse;
use loop_rl::model::{DynamicsModel, FitReport, FitStop, Members};
use rand::SeedableRng;
use rand_pcg::Pcg64;

const TASK: &str = "Pendulum-v1";

/// A new model fitted once on `data` with the streams of `seed`, and that fit's report.
fn fit_with_report(
    data: &TransitionData,
    cfg: &loop_rl::config::ModelConfig,
    seed: u64,
) -> (DynamicsModel, FitReport) {
    let seeds = Seeds::new(seed);
    let mut model =
        DynamicsModel::new(cfg, data.obs_dim, data.act_dim, &mut seeds.rng("init")).unwrap();
    let report = model
        .fit(&data.transitions(), &mut seeds.rng("model"))
        .unwrap();
    (model, report)
}

fn fit(data: &TransitionData, cfg: &loop_rl::config::ModelConfig, seed: u64) -> DynamicsModel {
    fit_with_report(data, cfg, seed).0
}

/// Elite-mean 1-step MSE of the predicted next observation, the no-change MSE, and the variance
/// of the standardised errors `(target - mean) / sigma` over rows, target dims and elites.
fn accuracy_and_calibration(model: &DynamicsModel, test: &TransitionData) -> (f64, f64, f64) {
    let k = model.num_elites();
    let n = test.len();
    let (od, ad) = (test.obs_dim, test.act_dim);
    let d = model.target_dim();
    let obs: Vec<f32> = (0..k).flat_map(|_| test.obs.iter().copied()).collect();
    let act: Vec<f32> = (0..k).flat_map(|_| test.actions.iter().copied()).collect();
    let mut ws = model.workspace(n);
    let dist = model
        .predict_distribution(Members::Elites, &obs, &act, n, &mut ws)
        .unwrap();
    let (mut mse, mut base, mut z2, mut count) = (0f64, 0f64, 0f64, 0usize);
    for m in 0..k {
        for i in 0..n {
            let o = &dist[(m * n + i) * 2 * d..][..2 * d];
            for j in 0..d {
                let t = if j < od {
                    test.next_obs[i * od + j] - test.obs[i * od + j]
                } else {
                    test.rewards[i]
                };
                let err = (t - o[j]) as f64;
                if j < od {
                    mse += err * err;
                    base += (t as f64).powi(2);
                }
                z2 += err * err / (o[d + j] as f64).exp();
                count += 1;
            }
        }
    }
    let _ = ad;
    let cells = (k * n * od) as f64;
    (mse / cells, base / cells, z2 / count as f64)
}

#[test]
fn ensemble_beats_no_change_and_predicts_calibrated_variances() {
    let train = random_transitions(TASK, 4000, 1);
    let test = random_transitions(TASK, 2000, 99);
    let cfg = small_config();
    let seeds = Seeds::new(3);
    let mut model =
        DynamicsModel::new(&cfg, train.obs_dim, train.act_dim, &mut seeds.rng("init")).unwrap();
    let report = model
        .fit(&train.transitions(), &mut seeds.rng("model"))
        .unwrap();
    eprintln!("fit report: {report:?}");
    assert_eq!(report.holdout_rows, 800, "20 % of 4000 rows");
    assert_eq!(report.train_rows, 3200);
    assert_eq!(report.elites.len(), 3);
    // Early stopping ends the call before the cap (measured: 24 of 60 epochs).
    assert!(report.epochs < cfg.max_epochs, "{} epochs", report.epochs);
    // Elites are the members with the lowest hold-out MSE, best first.
    let mut ranked: Vec<usize> = (0..4).collect();
    ranked.sort_by(|a, b| report.holdout_mse[*a].total_cmp(&report.holdout_mse[*b]));
    assert_eq!(report.elites, ranked[..3]);
    assert_eq!(model.elites(), report.elites.as_slice());

    let (mse, base, zvar) = accuracy_and_calibration(&model, &test);
    let ratio = mse / base;
    eprintln!(
        "fresh test set: elite 1-step MSE of s' {mse:.3e}, no-change {base:.3e}, ratio {ratio:.4}; variance of standardised errors {zvar:.3}"
    );
    // Stated: the 1-step error of s' is below 5 % of the no-change predictor's (measured 3.7 %
    // with these seeds and 2 threads).
    assert!(ratio < 0.05, "MSE ratio model / no-change = {ratio}");
    // Stated band: standardised errors (all targets, elites) have variance within [0.6, 1.6]
    // (measured 0.88).
    assert!(
        (0.6..=1.6).contains(&zvar),
        "variance of standardised errors {zvar}"
    );

    // The CLI's one-step MSE on the same data agrees with the report's order of magnitude.
    let (per, no_change) = one_step_mse(&model, &test).unwrap();
    assert!(
        per.iter().all(|m| *m < 0.05 * no_change),
        "{per:?} vs {no_change}"
    );
}

#[test]
fn fused_and_generic_paths_agree() {
    let data = random_transitions(TASK, 1500, 2);
    let mut cfg = small_config();
    cfg.max_epochs = 2;
    cfg.patience = 10;
    let model = fit(&data, &cfg, 5);

    // Prediction: fused slice path against candle's generic tensor ops.
    let n = 300;
    let e = model.members();
    let (od, ad) = (data.obs_dim, data.act_dim);
    let obs: Vec<f32> = (0..e)
        .flat_map(|_| data.obs[..n * od].iter().copied())
        .collect();
    let act: Vec<f32> = (0..e)
        .flat_map(|_| data.actions[..n * ad].iter().copied())
        .collect();
    let mut ws = model.workspace(n);
    let fused = model
        .predict_distribution(Members::All, &obs, &act, n, &mut ws)
        .unwrap()
        .to_vec();
    let raw: Vec<f32> = (0..n)
        .flat_map(|i| {
            data.obs[i * od..(i + 1) * od]
                .iter()
                .chain(&data.actions[i * ad..(i + 1) * ad])
                .copied()
                .collect::<Vec<_>>()
        })
        .collect();
    let x = Tensor::from_vec(raw, (n, od + ad), &Device::Cpu).unwrap();
    let prev = force_generic(true);
    let generic = model.distribution_tensor(&x).unwrap();
    force_generic(prev);
    let generic: Vec<f32> = generic.flatten_all().unwrap().to_vec1().unwrap();
    let worst = fused
        .iter()
        .zip(&generic)
        .map(|(a, b)| (a - b).abs() / (1.0 + b.abs()))
        .fold(0f32, f32::max);
    assert!(
        worst < 1e-4,
        "prediction: fused vs generic differ by {worst}"
    );

    // Training: two epochs on the fused kernels and on the generic ops, same seeds.
    let fused_model = fit(&data, &cfg, 7);
    let prev = force_generic(true);
    let generic_model = fit(&data, &cfg, 7);
    force_generic(prev);
    for (a, b) in fused_model
        .holdout_mse()
        .iter()
        .zip(generic_model.holdout_mse())
    {
        let rel = (a - b).abs() / b;
        assert!(rel < 1e-2, "hold-out MSE fused {a} vs generic {b}");
    }
}

fn flat_params(model: &DynamicsModel) -> Vec<f32> {
    model
        .params()
        .iter()
        .flat_map(|(_, v)| {
            v.as_detached_tensor()
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap()
        })
        .collect()
}

#[test]
fn same_seed_same_model() {
    let data = random_transitions(TASK, 1500, 4);
    let mut cfg = small_config();
    cfg.max_epochs = 5;
    let a = fit(&data, &cfg, 11);
    let b = fit(&data, &cfg, 11);
    let c = fit(&data, &cfg, 12);
    assert_eq!(flat_params(&a), flat_params(&b), "same seed, same weights");
    assert_eq!(a.holdout_mse(), b.holdout_mse());
    assert_eq!(a.elites(), b.elites());
    assert_eq!(a.normaliser(), b.normaliser());
    assert_ne!(
        flat_params(&a),
        flat_params(&c),
        "another seed, other weights"
    );
}

/// `fit_with_progress` reports every epoch once, in order, with the last one's numbers being the
/// report's, and fits exactly what `fit` fits; the patience count ends where early stopping did.
#[test]
fn fit_progress_reports_each_epoch_and_changes_nothing() {
    let data = random_transitions(TASK, 1500, 4);
    let cfg = small_config();
    let (plain_model, plain) = fit_with_report(&data, &cfg, 11);
    let seeds = Seeds::new(11);
    let mut model =
        DynamicsModel::new(&cfg, data.obs_dim, data.act_dim, &mut seeds.rng("init")).unwrap();
    let mut seen = Vec::new();
    let report = model
        .fit_with_progress(&data.transitions(), &mut seeds.rng("model"), &mut |p| {
            assert_eq!(p.holdout_mse.len(), cfg.ensemble_size);
            assert!(
                p.line()
                    .starts_with(&format!("model fit: epoch {}/", p.epoch))
            );
            seen.push((p.epoch, p.train_nll, p.epochs_without_gain, p.patience));
        })
        .unwrap();
    assert_eq!(
        report,
        FitReport {
            seconds: report.seconds,
            ..plain.clone()
        }
    );
    assert_eq!(flat_params(&model), flat_params(&plain_model));
    let epochs: Vec<usize> = seen.iter().map(|s| s.0).collect();
    assert_eq!(epochs, (1..=report.epochs).collect::<Vec<_>>());
    let last = seen.last().unwrap();
    assert_eq!(last.1, report.train_nll);
    match report.stopped_by {
        FitStop::EarlyStopping => assert_eq!(last.2, cfg.patience),
        _ => assert!(last.2 < cfg.patience),
    }
}

#[test]
fn warm_start_restore_best_and_early_stopping() {
    let data = random_transitions(TASK, 2000, 6);
    let cfg = small_config();
    let seeds = Seeds::new(8);
    let mut model =
        DynamicsModel::new(&cfg, data.obs_dim, data.act_dim, &mut seeds.rng("init")).unwrap();
    let mut rng = seeds.rng("model");
    let first = model.fit(&data.transitions(), &mut rng).unwrap();
    let second = model.fit(&data.transitions(), &mut rng).unwrap();
    eprintln!("first: {first:?}\nsecond: {second:?}");
    assert_eq!(model.training_calls(), 2);
    // Warm start: the second call starts from the first call's weights (a fresh hold-out, so
    // not the same numbers, but at least 20 times better than the untrained start; measured 33×).
    for m in 0..4 {
        assert!(
            second.initial_holdout_mse[m] < 0.05 * first.initial_holdout_mse[m],
            "member {m}: second call starts at {} vs first {}",
            second.initial_holdout_mse[m],
            first.initial_holdout_mse[m]
        );
        // Restore-best: the kept weights are never worse than where the call started.
        assert!(second.holdout_mse[m] <= second.initial_holdout_mse[m]);
        assert!(second.best_epoch[m] <= second.epochs);
    }
    // Early stopping: the warm call stops after `patience` epochs without a 1 % gain.
    assert!(
        second.epochs < cfg.max_epochs,
        "early stopping by patience ({} epochs)",
        second.epochs
    );
    // It ran `patience` epochs past its last 1 % gain; the kept weights are from that epoch or
    // later (a smaller gain is kept too).
    let last_best = *second.best_epoch.iter().max().unwrap();
    assert!(second.epochs <= last_best + cfg.patience, "{second:?}");
    assert!(second.epochs >= cfg.patience);

    // Without restore-best (the authors' code) the last epoch's weights are kept.
    let mut cfg2 = cfg.clone();
    cfg2.restore_best = false;
    cfg2.max_epochs = 8;
    let (_, r) = fit_with_report(&data, &cfg2, 9);
    assert!(r.best_epoch.iter().all(|e| *e == r.epochs));
}

/// Restore-best keeps the lowest hold-out MSE seen, not only gains above the early-stopping
/// threshold: with a threshold no epoch can reach, the fit stops after `patience` epochs and
/// still keeps the better weights those epochs found (it used to fall back to its start).
#[test]
fn restore_best_keeps_gains_below_the_early_stopping_threshold() {
    let data = random_transitions(TASK, 2000, 6);
    let mut cfg = small_config();
    cfg.improvement = 1.0;
    let (_, r) = fit_with_report(&data, &cfg, 8);
    assert_eq!(r.epochs, cfg.patience, "{r:?}");
    for m in 0..4 {
        assert!(
            r.holdout_mse[m] < r.initial_holdout_mse[m],
            "member {m}: kept {} vs start {}",
            r.holdout_mse[m],
            r.initial_holdout_mse[m]
        );
        assert!(r.best_epoch[m] >= 1, "{r:?}");
    }
}

/// `model.max_updates` bounds a fit's Adam steps whatever the data size: the last epoch is cut
/// short, measured on the hold-out like a full one, and the call ends there.
#[test]
fn update_budget_ends_a_fit_mid_epoch() {
    let data = random_transitions(TASK, 2000, 6);
    let mut cfg = small_config();
    // 1600 training rows / 256 = 7 minibatches per epoch: 20 updates = 2 epochs + 6 of the third.
    cfg.max_updates = 20;
    let (_, capped) = fit_with_report(&data, &cfg, 8);
    assert_eq!((capped.updates, capped.epochs), (20, 3), "{capped:?}");
    for m in 0..4 {
        assert!(capped.holdout_mse[m] < capped.initial_holdout_mse[m]);
        assert!(capped.best_epoch[m] <= 3);
    }
    // Without the budget the same call runs whole epochs until early stopping.
    cfg.max_updates = 0;
    let (_, full) = fit_with_report(&data, &cfg, 8);
    assert_eq!(full.updates, 7 * full.epochs);
    assert!(full.epochs > 3, "{full:?}");
    assert!(full.elite_holdout_mse() < capped.elite_holdout_mse());
}

#[test]
fn step_samples_member_gaussians_elites_only() {
    let data = random_transitions(TASK, 1500, 10);
    let mut cfg = small_config();
    cfg.max_epochs = 10;
    let model = fit(&data, &cfg, 13);
    let k = model.num_elites();
    let (od, ad) = (data.obs_dim, data.act_dim);
    let rows = 4;
    // Layout [K, rows, ·]: every slice the same 4 transitions.
    let obs: Vec<f32> = (0..k)
        .flat_map(|_| data.obs[..rows * od].iter().copied())
        .collect();
    let act: Vec<f32> = (0..k)
        .flat_map(|_| data.actions[..rows * ad].iter().copied())
        .collect();
    let mut ws = model.workspace(rows);
    let mut mean_obs = vec![0f32; obs.len()];
    let mut mean_r = vec![0f32; k * rows];
    model
        .step_mean(
            Members::Elites,
            &obs,
            &act,
            rows,
            &mut mean_obs,
            Some(&mut mean_r),
            &mut ws,
        )
        .unwrap();
    // The elite slice k is member elites()[k] of the full ensemble.
    let e = model.members();
    let all_obs: Vec<f32> = (0..e)
        .flat_map(|_| data.obs[..rows * od].iter().copied())
        .collect();
    let all_act: Vec<f32> = (0..e)
        .flat_map(|_| data.actions[..rows * ad].iter().copied())
        .collect();
    let mut all_next = vec![0f32; all_obs.len()];
    model
        .step_mean(
            Members::All,
            &all_obs,
            &all_act,
            rows,
            &mut all_next,
            None::<&mut [f32]>,
            &mut ws,
        )
        .unwrap();
    for (slot, &member) in model.elites().iter().enumerate() {
        let a = &mean_obs[slot * rows * od..(slot + 1) * rows * od];
        let b = &all_next[member * rows * od..(member + 1) * rows * od];
        for (x, y) in a.iter().zip(b) {
            assert!((x - y).abs() < 1e-5, "elite slot {slot} vs member {member}");
        }
    }
    // Sampling: the sample mean and variance over many draws match the Gaussian.
    let dist = model
        .predict_distribution(Members::Elites, &obs, &act, rows, &mut ws)
        .unwrap()
        .to_vec();
    let d = model.target_dim();
    let mut rng = Pcg64::seed_from_u64(17);
    let draws = 4000;
    let mut next = vec![0f32; obs.len()];
    let mut rew = vec![0f32; k * rows];
    let mut sum = vec![0f64; k * rows * d];
    let mut sq = vec![0f64; k * rows * d];
    for _ in 0..draws {
        model
            .step(
                &obs,
                &act,
                rows,
                &mut rng,
                &mut next,
                Some(&mut rew),
                &mut ws,
            )
            .unwrap();
        for r in 0..k * rows {
            for j in 0..d {
                let v = if j < od {
                    (next[r * od + j] - obs[r * od + j]) as f64
                } else {
                    rew[r] as f64
                };
                sum[r * d + j] += v;
                sq[r * d + j] += v * v;
            }
        }
    }
    for r in 0..k * rows {
        for j in 0..d {
            let mu = dist[r * 2 * d + j] as f64;
            let var = (dist[r * 2 * d + d + j] as f64).exp();
            let m = sum[r * d + j] / draws as f64;
            let v = sq[r * d + j] / draws as f64 - m * m;
            // 5 standard errors of the mean; ±15 % on the variance (4000 draws: SE ≈ 2.2 %).
            assert!(
                (m - mu).abs() < 5.0 * (var / draws as f64).sqrt(),
                "row {r} dim {j}: mean {m} vs {mu}"
            );
            assert!(
                (v / var - 1.0).abs() < 0.15,
                "row {r} dim {j}: var {v} vs {var}"
            );
        }
    }
    // Same rng seed, same samples; the reward buffer is optional.
    let mut a = vec![0f32; obs.len()];
    let mut b = vec![0f32; obs.len()];
    for out in [&mut a, &mut b] {
        model
            .step(
                &obs,
                &act,
                rows,
                &mut Pcg64::seed_from_u64(1),
                out,
                None,
                &mut ws,
            )
            .unwrap();
    }
    assert_eq!(a, b);
}

#[test]
fn bad_input_is_a_clear_error() {
    let data = random_transitions(TASK, 100, 12);
    let cfg = small_config();
    let mut model = DynamicsModel::new(
        &cfg,
        data.obs_dim,
        data.act_dim,
        &mut Pcg64::seed_from_u64(0),
    )
    .unwrap();
    let mut ws = model.workspace(4);
    let mut next = vec![0f32; 10];
    // Wrong obs length for [K = 3, rows = 4, obs_dim = 3].
    let err = model
        .step(
            &[0.0; 10],
            &[0.0; 12],
            4,
            &mut Pcg64::seed_from_u64(0),
            &mut next,
            None,
            &mut ws,
        )
        .unwrap_err()
        .to_string();
    assert!(err.contains("expected [3 members x 4 rows x 3]"), "{err}");
    // Too few transitions for a hold-out.
    let tiny = loop_rl::buffer::Transitions {
        obs: &data.obs[..3 * 3],
        actions: &data.actions[..3],
        rewards: &data.rewards[..3],
        next_obs: &data.next_obs[..3 * 3],
    };
    let err = model
        .fit(&tiny, &mut Pcg64::seed_from_u64(0))
        .unwrap_err()
        .to_string();
    assert!(err.contains("hold-out"), "{err}");
    // Mismatched lengths name the array.
    let bad = loop_rl::buffer::Transitions {
        obs: &data.obs[..30],
        actions: &data.actions[..9],
        rewards: &data.rewards[..10],
        next_obs: &data.next_obs[..30],
    };
    let err = model
        .fit(&bad, &mut Pcg64::seed_from_u64(0))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("`actions`") && err.contains("[10, 1]"),
        "{err}"
    );
    // Config errors.
    let mut c = cfg.clone();
    c.elites = 9;
    let err = DynamicsModel::new(&c, 3, 1, &mut Pcg64::seed_from_u64(0))
        .unwrap_err()
        .to_string();
    assert!(err.contains("model.elites"), "{err}");
    c = cfg.clone();
    c.weight_decay = vec![1e-4];
    let err = DynamicsModel::new(&c, 3, 1, &mut Pcg64::seed_from_u64(0))
        .unwrap_err()
        .to_string();
    assert!(err.contains("model.weight_decay"), "{err}");
}

#[test]
fn save_and_load_round_trip() {
    let data = random_transitions(TASK, 1000, 14);
    let mut cfg = small_config();
    cfg.max_epochs = 3;
    cfg.learn_logvar_bounds = true;
    let model = fit(&data, &cfg, 15);
    let dir = tempfile::tempdir().unwrap();
    model.save(dir.path()).unwrap();
    let loaded = DynamicsModel::load(dir.path()).unwrap();
    assert_eq!(flat_params(&model), flat_params(&loaded));
    assert_eq!(model.elites(), loaded.elites());
    assert_eq!(model.normaliser(), loaded.normaliser());
    // (model.json is parsed by serde_json, whose default float parser may miss the last bit.)
    for (x, y) in model.holdout_mse().iter().zip(loaded.holdout_mse()) {
        assert!((x - y).abs() <= 1e-12 * x.abs());
    }
    assert_eq!(model.config(), loaded.config());
    let (a, _) = one_step_mse(&model, &data).unwrap();
    let (b, _) = one_step_mse(&loaded, &data).unwrap();
    assert_eq!(a, b, "same weights, same predictions");
    // Training continues from the saved optimiser state.
    let mut loaded = loaded;
    loaded
        .fit(&data.transitions(), &mut Pcg64::seed_from_u64(3))
        .unwrap();
    assert_eq!(loaded.training_calls(), 2);

    // A missing directory and a corrupt weights file are clear errors.
    let err = DynamicsModel::load(&dir.path().join("nope"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("not a model directory"), "{err}");
    std::fs::write(dir.path().join("weights.safetensors"), b"garbage").unwrap();
    let err = DynamicsModel::load(dir.path()).unwrap_err().to_string();
    assert!(err.contains("weights.safetensors"), "{err}");
}

/// `model.activation = relu` (appendix D.7's model): a ReLU ensemble learns the dynamics as the
/// SiLU one does, predicts differently from the same seed (the switch reaches the network), and
/// keeps its activation through save and load; a model saved before the switch existed loads as
/// SiLU.
#[test]
fn a_relu_ensemble_learns_and_round_trips() {
    let train = random_transitions(TASK, 3000, 21);
    let test = random_transitions(TASK, 1000, 22);
    let mut cfg = small_config();
    cfg.activation = loop_rl::config::ModelActivation::Relu;
    let relu = fit(&train, &cfg, 4);
    let (mse, base, _) = accuracy_and_calibration(&relu, &test);
    assert!(
        mse < 0.1 * base,
        "ReLU ensemble MSE {mse} vs no-change {base}"
    );
    let silu = fit(&train, &small_config(), 4);
    let (a, _) = one_step_mse(&relu, &test).unwrap();
    let (b, _) = one_step_mse(&silu, &test).unwrap();
    assert_ne!(a, b);

    let dir = tempfile::tempdir().unwrap();
    relu.save(dir.path()).unwrap();
    let loaded = DynamicsModel::load(dir.path()).unwrap();
    assert_eq!(loaded.config().activation, cfg.activation);
    assert_eq!(one_step_mse(&loaded, &test).unwrap().0, a);
    // A model.json without the key: the SiLU network it was.
    silu.save(dir.path()).unwrap();
    let meta = dir.path().join("model.json");
    let mut json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&meta).unwrap()).unwrap();
    json["config"]
        .as_object_mut()
        .unwrap()
        .remove("activation")
        .expect("the config records its activation");
    std::fs::write(&meta, json.to_string()).unwrap();
    let old = DynamicsModel::load(dir.path()).unwrap();
    assert_eq!(
        old.config().activation,
        loop_rl::config::ModelActivation::Silu
    );
    assert_eq!(one_step_mse(&old, &test).unwrap().0, b);
}

/// Issue 20 item 7: by default no epoch cap ends a fit (the appendix trains "till convergence"),
/// and a fit that a cap ends, not early stopping, says so.
#[test]
fn fits_stop_by_early_stopping_unless_a_cap_ends_them() {
    assert_eq!(
        ModelConfig::default().max_epochs,
        0,
        "no epoch cap by default"
    );
    let data = random_transitions(TASK, 2000, 6);
    let mut cfg = small_config();
    cfg.max_epochs = 0;
    let (_, free) = fit_with_report(&data, &cfg, 8);
    assert_eq!(free.stopped_by, FitStop::EarlyStopping, "{free:?}");
    assert!(free.epochs > 2, "{free:?}");
    cfg.max_epochs = 2;
    let (_, capped) = fit_with_report(&data, &cfg, 8);
    assert_eq!((capped.epochs, capped.stopped_by), (2, FitStop::EpochCap));
    assert_eq!(capped.stopped_by.cap_key(), Some("model.max_epochs"));
    cfg.max_epochs = 0;
    cfg.max_updates = 3;
    let (_, budget) = fit_with_report(&data, &cfg, 8);
    assert_eq!(budget.stopped_by, FitStop::UpdateBudget, "{budget:?}");
    // No cap and no threshold could train forever: refused.
    cfg.max_updates = 0;
    cfg.improvement = 0.0;
    let err = DynamicsModel::new(&cfg, 3, 1, &mut Seeds::new(0).rng("init"))
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(err.contains("may never stop"), "{err}");
}
