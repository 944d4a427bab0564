//! `loop-rl model fit` / `model eval` as library calls, on a small random-action Pendulum-v1
//! file with the small test configuration (4 members, 3 elites, 2 × 64, at most 60 epochs).

use crate::common::model::{random_transitions, small_config};
use loop_rl::buffer::TransitionData;
use loop_rl::config::Config;
use loop_rl::io::Npz;
use loop_rl::model::DynamicsModel;
use loop_rl::model::cli::{eval_command, fit_command, open_loop_mse};
use ndarray::{Array1, Array2};

fn config() -> Config {
    let mut c = Config {
        model: small_config(),
        ..Config::default()
    };
    c.run.seed = 4;
    c
}

#[test]
fn fit_then_eval_from_files() {
    let dir = tempfile::tempdir().unwrap();
    let data = random_transitions("Pendulum-v1", 3000, 21);
    let file = dir.path().join("data.npz");
    data.write(&file).unwrap();
    assert_eq!(TransitionData::read(&file).unwrap(), data);
    let out = dir.path().join("model");
    let report = fit_command(&file, &out, &config(), false).unwrap();
    assert_eq!(report.holdout_mse.len(), 4);
    let model = DynamicsModel::load(&out).unwrap();
    assert_eq!(model.elites(), report.elites.as_slice());
    eval_command(&out, &file).unwrap();
    // Open-loop error: chains of 10 exist (200-step episodes) and the error grows with k but
    // stays below the no-change predictor's.
    let (one, base1, s1) = open_loop_mse(&model, &data, 1, 5000).unwrap();
    let (ten, base10, s10) = open_loop_mse(&model, &data, 10, 5000).unwrap();
    assert_eq!(s1, 3000);
    assert_eq!(s10, 3000 - 9 * 15, "15 episodes of 200 steps");
    let e = model.elites()[0];
    assert!(one[e] < ten[e], "{} vs {}", one[e], ten[e]);
    eprintln!(
        "elite {e}: 1-step {} (no change {base1}), 10-step {} (no change {base10})",
        one[e], ten[e]
    );
    assert!(one[e] < 0.1 * base1 && ten[e] < base10);
}

#[test]
fn wrong_array_name_or_shape_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let n = 50;
    let write = |name: &str, with: &dyn Fn(&mut Npz)| {
        let path = dir.path().join(name);
        let mut npz = Npz::create(&path).unwrap();
        with(&mut npz);
        npz.finish().unwrap();
        path
    };
    // `action` instead of `actions`.
    let path = write("name.npz", &|npz| {
        npz.add("obs", &Array2::<f32>::zeros((n, 3))).unwrap();
        npz.add("action", &Array2::<f32>::zeros((n, 1))).unwrap();
        npz.add("rewards", &Array1::<f32>::zeros(n)).unwrap();
        npz.add("next_obs", &Array2::<f32>::zeros((n, 3))).unwrap();
        npz.add("terminated", &Array1::<bool>::from_elem(n, false))
            .unwrap();
    });
    let err = fit_command(&path, &dir.path().join("m"), &config(), false)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("no array `actions`") && err.contains("name.npz"),
        "{err}"
    );
    // next_obs with the wrong width.
    let path = write("shape.npz", &|npz| {
        npz.add("obs", &Array2::<f32>::zeros((n, 3))).unwrap();
        npz.add("actions", &Array2::<f32>::zeros((n, 1))).unwrap();
        npz.add("rewards", &Array1::<f32>::zeros(n)).unwrap();
        npz.add("next_obs", &Array2::<f32>::zeros((n, 4))).unwrap();
        npz.add("terminated", &Array1::<bool>::from_elem(n, false))
            .unwrap();
    });
    let err = TransitionData::read(&path).unwrap_err().to_string();
    assert!(
        err.contains("`next_obs` has shape [50, 4], expected [50, 3]"),
        "{err}"
    );
    // rewards as [N, 1].
    let path = write("rank.npz", &|npz| {
        npz.add("obs", &Array2::<f32>::zeros((n, 3))).unwrap();
        npz.add("actions", &Array2::<f32>::zeros((n, 1))).unwrap();
        npz.add("rewards", &Array2::<f32>::zeros((n, 1))).unwrap();
        npz.add("next_obs", &Array2::<f32>::zeros((n, 3))).unwrap();
        npz.add("terminated", &Array1::<bool>::from_elem(n, false))
            .unwrap();
    });
    let err = TransitionData::read(&path).unwrap_err().to_string();
    assert!(
        err.contains("`rewards`") && err.contains("[N] float32"),
        "{err}"
    );
    // eval of a directory that is not a model.
    let err = eval_command(dir.path(), &path).unwrap_err().to_string();
    assert!(err.contains("model.json"), "{err}");
}
