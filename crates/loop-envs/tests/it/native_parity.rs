//! Native tasks against Gymnasium 1.4.0: the reference trajectories in `testdata/native` were
//! written by `scripts/gen_native_reference.py` (set state, fixed actions, some beyond the bounds).

use std::path::PathBuf;

use loop_envs::make;
use ndarray::{Array1, Array2};
use ndarray_npy::read_npy;

fn case_dir(id: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("testdata/native")
        .join(id)
}

/// `tol` bounds |ours − Gymnasium| for obs and reward. The issue asks for 1e-6; we hold tighter
/// bounds so that any drift in the arithmetic shows: MountainCar is bit-exact, Pendulum differs by
/// a few ulps because numpy's float64 `sin` (SIMD on AVX-512) is not libm's.
fn check_case(id: &str, case: &str, tol: f64) {
    let dir = case_dir(id);
    let load = |what: &str| dir.join(format!("{case}_{what}.npy"));
    let state: Array1<f64> = read_npy(load("state")).unwrap();
    let actions: Array2<f32> = read_npy(load("actions")).unwrap();
    let obs_ref: Array2<f64> = read_npy(load("obs")).unwrap();
    let reward_ref: Array1<f64> = read_npy(load("reward")).unwrap();
    let term_ref: Array1<bool> = read_npy(load("terminated")).unwrap();
    let trunc_ref: Array1<bool> = read_npy(load("truncated")).unwrap();
    assert!(
        actions.nrows() >= 200,
        "reference cases have at least 200 steps"
    );

    let mut env = make(id).unwrap();
    env.reset(Some(0));
    let obs0 = env.set_state(state.as_slice().unwrap()).unwrap();
    assert_close(&obs0, obs_ref.row(0).as_slice().unwrap(), id, case, 0, tol);
    for (t, action) in actions.rows().into_iter().enumerate() {
        let step = env.step(action.as_slice().unwrap());
        assert_close(
            &step.obs,
            obs_ref.row(t + 1).as_slice().unwrap(),
            id,
            case,
            t + 1,
            tol,
        );
        let dr = (step.reward - reward_ref[t]).abs();
        assert!(
            dr <= tol,
            "{id} {case} step {t}: reward {} vs Gymnasium {}",
            step.reward,
            reward_ref[t]
        );
        assert_eq!(
            step.terminated, term_ref[t],
            "{id} {case} step {t}: terminated"
        );
        assert_eq!(
            step.truncated, trunc_ref[t],
            "{id} {case} step {t}: truncated"
        );
    }
    // The termination function on observations agrees with the environment's own flag.
    let fns = env.task_fns();
    let rows = obs_ref.nrows() - 1;
    let obs32: Vec<f32> = obs_ref
        .slice(ndarray::s![1.., ..])
        .iter()
        .map(|v| *v as f32)
        .collect();
    let mut done = vec![false; rows];
    fns.is_terminal(&obs32, &mut done);
    assert_eq!(
        done,
        term_ref.to_vec(),
        "{id} {case}: is_terminal vs terminated"
    );
}

fn assert_close(ours: &[f64], reference: &[f64], id: &str, case: &str, t: usize, tol: f64) {
    assert_eq!(
        ours.len(),
        reference.len(),
        "{id} {case} row {t}: obs length"
    );
    for (i, (a, b)) in ours.iter().zip(reference).enumerate() {
        assert!(
            (a - b).abs() <= tol,
            "{id} {case} row {t} obs[{i}]: {a} vs Gymnasium {b}"
        );
    }
}

#[test]
fn pendulum_matches_gymnasium() {
    for case in ["case0", "case1", "case2"] {
        check_case("Pendulum-v1", case, 1e-9);
    }
}

#[test]
fn mountain_car_continuous_matches_gymnasium() {
    for case in ["case0", "case1", "case2"] {
        check_case("MountainCarContinuous-v0", case, 0.0);
    }
}

#[test]
fn mountain_car_reference_reaches_the_goal() {
    // Guards the test data itself: the goal case exercises the +100 reward and `terminated`.
    let term: Array1<bool> =
        read_npy(case_dir("MountainCarContinuous-v0").join("case2_terminated.npy")).unwrap();
    assert!(term.iter().any(|t| *t));
}
