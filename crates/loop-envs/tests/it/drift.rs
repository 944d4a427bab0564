//! Drift-v0 and Drift-v0-loop against the authors' driftgym `FastCircleEnv` (SciPy 1.17.1's RK45):
//! the trajectories in `testdata/drift` were written by `scripts/gen_drift_reference.py`.
//!
//! Not bit for bit: SciPy combines the Runge–Kutta stages with BLAS matrix products, whose
//! summation order (and fused multiply-adds) is the BLAS build's; about one value in ten differs in
//! its last bits. Each step is checked from the reference's own state to 1e-12 relative (the
//! largest difference measured is 6e-14) and whole episodes to 1e-10 (measured 2e-13): the
//! integrator takes the same steps, since a different step sequence would differ by about its
//! tolerance, 1e-3.

use crate::common;

use loop_envs::make;
use loop_envs::native::drift::{EPS, ID, ID_LOOP, MAX_EPISODE_STEPS};
use ndarray::{Array1, Array2};

const CASES: [&str; 4] = ["reset", "circle", "rest", "reverse"];

struct Reference {
    state0: Vec<f64>,
    actions: Array2<f32>,
    states: Array2<f64>,
    obs: Array2<f64>,
    reward: Array1<f64>,
    dist: Array1<f64>,
}

fn reference(case: &str) -> Reference {
    let f = common::Fixtures::new("drift", case);
    let state0: Array1<f64> = f.load("state0");
    Reference {
        state0: state0.to_vec(),
        actions: f.load("actions"),
        states: f.load("states"),
        obs: f.load("obs"),
        reward: f.load("reward"),
        dist: f.load("dist"),
    }
}

fn assert_close(ours: &[f64], theirs: &[f64], rel: f64, what: &str) {
    assert_eq!(ours.len(), theirs.len(), "{what}: length");
    for (i, (a, b)) in ours.iter().zip(theirs).enumerate() {
        let tol = rel * b.abs().max(1.0);
        assert!(
            (a - b).abs() <= tol,
            "{what}: element {i} is {a:e}, driftgym has {b:e} (difference {:e}, tolerance {tol:e})",
            a - b
        );
    }
}

/// The cost the reference's distance implies; `None` within rounding of the threshold.
fn reference_cost(dist: f64) -> Option<f64> {
    if (dist - EPS).abs() < 1e-9 {
        None
    } else {
        Some(if dist >= EPS { 1.0 } else { 0.0 })
    }
}

#[test]
fn each_step_matches_driftgym_from_its_state() {
    for case in CASES {
        let r = reference(case);
        let mut relative = make(ID).unwrap();
        let mut state = make(ID_LOOP).unwrap();
        for (t, action) in r.actions.rows().into_iter().enumerate() {
            let what = format!("{case} step {t}");
            let start = r.states.row(t).to_vec();
            let action = action.as_slice().unwrap();
            relative.set_state(&start).unwrap();
            state.set_state(&start).unwrap();
            let a = relative.step(action);
            let b = state.step(action);
            let next = r.states.row(t + 1).to_vec();
            assert_close(&b.obs, &next, 1e-12, &format!("{what} state"));
            assert_close(&relative.state().unwrap(), &next, 1e-12, &what);
            assert_close(
                &a.obs,
                &r.obs.row(t + 1).to_vec(),
                1e-12,
                &format!("{what} obs"),
            );
            assert_close(&[a.reward, b.reward], &[r.reward[t]; 2], 1e-12, &what);
            if let Some(cost) = reference_cost(r.dist[t]) {
                assert_eq!((a.cost, b.cost), (cost, cost), "{what} cost");
            }
            assert!(
                !a.terminated && !b.terminated,
                "{what}: Drift never terminates"
            );
        }
    }
}

#[test]
fn whole_episodes_follow_driftgym() {
    for case in CASES {
        let r = reference(case);
        let mut env = make(ID).unwrap();
        let obs0 = env.set_state(&r.state0).unwrap();
        assert_close(
            &obs0,
            &r.obs.row(0).to_vec(),
            1e-12,
            &format!("{case} obs0"),
        );
        let mut costs = 0.0;
        for (t, action) in r.actions.rows().into_iter().enumerate() {
            let step = env.step(action.as_slice().unwrap());
            let what = format!("{case} episode step {t}");
            assert_close(
                &env.state().unwrap(),
                &r.states.row(t + 1).to_vec(),
                1e-10,
                &what,
            );
            assert_close(&step.obs, &r.obs.row(t + 1).to_vec(), 1e-10, &what);
            costs += step.cost;
            assert_eq!(
                step.truncated,
                t + 1 == MAX_EPISODE_STEPS,
                "{what}: the 100-step limit"
            );
        }
        let theirs = r.dist.iter().filter(|&&d| d >= EPS).count() as f64;
        assert_eq!(costs, theirs, "{case}: steps outside the band");
    }
}
