//! Reset of the MuJoCo tasks: Gymnasium's noise distributions around the default pose (uniform on
//! qpos; uniform or normal on qvel), seeding, and the state API's errors.
#![cfg(feature = "mujoco")]

use loop_envs::{EnvError, make};

/// (id, reset_noise_scale, qvel noise is normal)
const TASKS: [(&str, f64, bool); 9] = [
    ("HalfCheetah-v5", 0.1, true),
    ("Hopper-v5", 5e-3, false),
    ("Walker2d-v5", 5e-3, false),
    ("Ant-v5", 0.1, true),
    ("AntTruncatedObs-v5", 0.1, true),
    ("Swimmer-v5", 0.1, false),
    ("InvertedPendulum-v5", 0.01, false),
    ("Humanoid-v5", 1e-2, false),
    ("HumanoidTruncatedObs-v5", 1e-2, false),
];

#[test]
fn reset_noise_has_gymnasiums_distributions() {
    const RESETS: usize = 300;
    for (id, scale, normal) in TASKS {
        let mut env = make(id).unwrap();
        // The default pose: the mean of the resets must sit on it, so estimate it from them.
        let states: Vec<Vec<f64>> = (0..RESETS)
            .map(|i| {
                env.reset(Some(i as u64));
                env.state().unwrap()
            })
            .collect();
        let dim = states[0].len();
        let nv = match id {
            "HalfCheetah-v5" | "Walker2d-v5" => 9,
            "Hopper-v5" => 6,
            "Ant-v5" | "AntTruncatedObs-v5" => 14,
            "Swimmer-v5" => 5,
            "InvertedPendulum-v5" => 2,
            _ => 23,
        };
        let nq = dim - nv;
        // qvel starts from zero: uniform noise stays inside [-scale, scale), normal noise has
        // standard deviation `scale` and exceeds it about a third of the time.
        let qvel: Vec<f64> = states.iter().flat_map(|s| s[nq..].to_vec()).collect();
        let n = qvel.len() as f64;
        let mean = qvel.iter().sum::<f64>() / n;
        let sd = (qvel.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n).sqrt();
        assert!(mean.abs() < 0.1 * scale, "{id}: qvel mean {mean}");
        let beyond = qvel.iter().filter(|v| v.abs() >= scale).count() as f64 / n;
        if normal {
            assert!((sd / scale - 1.0).abs() < 0.05, "{id}: qvel sd {sd}");
            assert!(
                (beyond - 0.3173).abs() < 0.03,
                "{id}: {beyond} beyond scale"
            );
        } else {
            let uniform_sd = scale / 3.0_f64.sqrt();
            assert!((sd / uniform_sd - 1.0).abs() < 0.05, "{id}: qvel sd {sd}");
            assert_eq!(beyond, 0.0, "{id}: uniform qvel noise beyond the scale");
        }
        // qpos: uniform noise of half-width `scale` around the default pose.
        for j in 0..nq {
            let col: Vec<f64> = states.iter().map(|s| s[j]).collect();
            let lo = col.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = col.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            assert!(hi - lo < 2.0 * scale, "{id}: qpos[{j}] spread {}", hi - lo);
            assert!(hi - lo > 1.9 * scale, "{id}: qpos[{j}] spread {}", hi - lo);
        }
    }
}

#[test]
fn reset_is_seeded_and_observes_the_state() {
    for (id, _, _) in TASKS {
        let mut a = make(id).unwrap();
        let mut b = make(id).unwrap();
        assert_eq!(a.reset(Some(3)), b.reset(Some(3)), "{id}: same seed");
        assert_ne!(a.reset(Some(3)), a.reset(Some(4)), "{id}: other seed");
        // Without a seed the stream continues.
        a.reset(Some(5));
        b.reset(Some(5));
        assert_eq!(a.reset(None), b.reset(None), "{id}: continued stream");
        // The reset observation is the observation of the state.
        let obs = a.reset(Some(9));
        let state = a.state().unwrap();
        assert_eq!(
            a.set_state(&state).unwrap(),
            obs,
            "{id}: set_state observes"
        );
        assert_eq!(a.state().unwrap(), state);
        assert_eq!(a.spec().obs_dim(), obs.len());
        assert_eq!(a.spec().state_dim, Some(state.len()));
    }
}

#[test]
fn bad_states_are_errors() {
    for (id, _, _) in TASKS {
        let mut env = make(id).unwrap();
        env.reset(Some(0));
        let mut state = env.state().unwrap();
        match env.set_state(&state[1..]) {
            Err(EnvError::StateShape { expected, got, .. }) => {
                assert_eq!((expected, got), (state.len(), state.len() - 1));
            }
            other => panic!("{id}: short state gave {other:?}"),
        }
        state[0] = f64::NAN;
        assert!(
            matches!(
                env.set_state(&state),
                Err(EnvError::StateNotFinite { index: 0, .. })
            ),
            "{id}: NaN state accepted"
        );
    }
}
