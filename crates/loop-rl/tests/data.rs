//! Offline datasets: files written by h5py, numpy and Minari (scripts/write_dataset_fixtures.py,
//! run here with the packages scripts/setup.sh installs) read back; D4RL's qlearning_dataset
//! rules reproduced; our HDF5 files read by h5py; clear errors for broken files.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use loop_rl::data::{Dataset, DatasetMeta, NextObs, read_transitions};
use loop_rl::io::read_npz;
use ndarray::{Array2, Ix1, Ix2};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn python() -> Command {
    let mut cmd = Command::new("python3");
    cmd.env("PYTHONPATH", root().join(".deps/py"));
    cmd
}

/// The fixtures, written once per test binary.
fn fixtures() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let out = python()
            .arg(root().join("scripts/write_dataset_fixtures.py"))
            .arg(dir.path())
            .output()
            .expect("python3 runs");
        assert!(
            out.status.success(),
            "write_dataset_fixtures.py failed (run scripts/setup.sh): {}",
            String::from_utf8_lossy(&out.stderr)
        );
        dir
    })
    .path()
}

fn expected() -> serde_json::Value {
    let text = std::fs::read_to_string(fixtures().join("expected.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

fn expected_arrays(prefix: &str) -> (Vec<f32>, Vec<f32>, Vec<f32>, Vec<bool>) {
    let mut npz = read_npz(&fixtures().join("expected.npz")).unwrap();
    let mut floats = |name: &str| -> Vec<f32> {
        let name = format!("{prefix}_{name}");
        match npz.get::<f32, Ix2>(&name) {
            Ok(a) => a.iter().copied().collect(),
            Err(_) => npz
                .get::<f64, Ix2>(&name)
                .unwrap()
                .iter()
                .map(|&v| v as f32)
                .collect(),
        }
    };
    let obs = floats("obs");
    let next = floats("next_obs");
    let rewards = npz
        .get::<f32, Ix1>(&format!("{prefix}_rewards"))
        .unwrap()
        .to_vec();
    let terminated = npz
        .get::<bool, Ix1>(&format!("{prefix}_terminated"))
        .unwrap()
        .to_vec();
    (obs, next, rewards, terminated)
}

/// Equal vectors; on failure, names the first differing index instead of printing both.
fn same<T: PartialEq + std::fmt::Debug>(ours: &[T], theirs: &[T], what: &str) {
    assert_eq!(ours.len(), theirs.len(), "{what}: lengths");
    if let Some(i) = (0..ours.len()).find(|&i| ours[i] != theirs[i]) {
        panic!("{what}: index {i}: {:?} vs {:?}", ours[i], theirs[i]);
    }
}

fn returns_close(ours: &[f64], theirs: &serde_json::Value) {
    let theirs: Vec<f64> = theirs
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(ours.len(), theirs.len());
    for (a, b) in ours.iter().zip(&theirs) {
        assert!((a - b).abs() < 1e-5, "return {a} vs {b}");
    }
}

#[test]
fn d4rl_hdf5_from_h5py_reads_with_its_episodes_and_qlearning_transitions() {
    let exp = expected();
    let d = Dataset::read(&fixtures().join("d4rl.hdf5")).unwrap();
    assert_eq!((d.len(), d.obs_dim, d.act_dim), (15, 3, 2));
    assert!(d.next_observations.is_some());
    assert_eq!(d.episodes().len(), 3);
    returns_close(&d.episode_returns(), &exp["d4rl.hdf5"]["returns"]);

    // Shifted next observations: D4RL's qlearning_dataset exactly.
    let q = d.qlearning(NextObs::Shifted);
    let (obs, next, rewards, terminated) = expected_arrays("d4rl");
    same(&q.obs, &obs, "obs");
    same(&q.next_obs, &next, "next_obs");
    same(&q.rewards, &rewards, "rewards");
    same(&q.terminated, &terminated, "terminated");
    // The default takes the file's next_observations: equal except at the terminal row, whose
    // shifted successor is the next episode's first observation.
    let auto = d.qlearning(NextObs::Auto);
    let t = auto.terminated.iter().position(|&t| t).unwrap();
    for i in 0..auto.len() {
        let (a, s) = (
            &auto.next_obs[i * 3..i * 3 + 3],
            &q.next_obs[i * 3..i * 3 + 3],
        );
        assert_eq!(a == s, i != t, "row {i}");
    }
    assert_eq!(
        &auto.next_obs[t * 3..t * 3 + 3],
        &d.next_observations.as_ref().unwrap()[t * 3..t * 3 + 3]
    );
}

#[test]
fn legacy_d4rl_without_timeouts_cuts_episodes_every_1000_steps() {
    let exp = expected();
    let d = Dataset::read(&fixtures().join("d4rl_legacy.hdf5")).unwrap();
    assert_eq!(d.len(), 1601);
    // float32 terminals, and the timeout D4RL's counter puts at row 1399 (row 401 counts as step
    // 1 after the terminal row).
    assert!(d.terminals[400]);
    assert!(d.timeouts[1399]);
    assert_eq!(d.timeouts.iter().filter(|&&t| t).count(), 1);
    let q = d.qlearning(NextObs::Auto);
    assert_eq!(
        q.len() as u64,
        exp["d4rl_legacy.hdf5"]["transitions"].as_u64().unwrap()
    );
    let (obs, next, rewards, terminated) = expected_arrays("legacy");
    same(&q.obs, &obs, "obs");
    same(&q.next_obs, &next, "next_obs");
    same(&q.rewards, &rewards, "rewards");
    same(&q.terminated, &terminated, "terminated");
}

#[test]
fn numpy_npz_in_the_d4rl_layout_reads_like_the_hdf5() {
    let h5 = Dataset::read(&fixtures().join("d4rl.hdf5")).unwrap();
    let npz = Dataset::read(&fixtures().join("d4rl.npz")).unwrap();
    assert_eq!(npz.observations, h5.observations);
    assert_eq!(npz.actions, h5.actions);
    assert_eq!(npz.rewards, h5.rewards);
    assert_eq!(npz.terminals, h5.terminals);
    assert_eq!(npz.timeouts, h5.timeouts);
    assert!(npz.next_observations.is_none());
    assert_eq!(
        npz.qlearning(NextObs::Auto),
        h5.qlearning(NextObs::Shifted),
        "without next_observations, auto is D4RL's shifted rule"
    );
}

#[test]
fn minari_dataset_reads_as_d4rl_rows() {
    let exp = &expected()["minari"];
    let dir = fixtures().join(exp["path"].as_str().unwrap());
    let d = Dataset::read(&dir).unwrap();
    assert_eq!(d.len() as u64, exp["rows"].as_u64().unwrap());
    assert_eq!((d.obs_dim, d.act_dim), (3, 1));
    assert_eq!(d.meta.env_id.as_deref(), Some("Pendulum-v1"));
    assert_eq!(d.episodes().len(), 3);
    returns_close(&d.episode_returns(), &exp["returns"]);
    // Episode 0: rows are observations[0..T], next_observations observations[1..T+1].
    let mut npz = read_npz(&fixtures().join("minari_episode0.npz")).unwrap();
    let o: Array2<f32> = npz.get("observations").unwrap();
    let a: Array2<f32> = npz.get("actions").unwrap();
    let t = a.nrows();
    let o: Vec<f32> = o.iter().copied().collect();
    assert_eq!(&d.observations[..t * 3], &o[..t * 3]);
    assert_eq!(&d.next_observations.as_ref().unwrap()[..t * 3], &o[3..]);
    assert_eq!(&d.actions[..t], a.as_slice().unwrap());
    // Episode ends: truncation, termination, truncation.
    assert!(d.timeouts[t - 1]);
    assert!(d.terminals[t + 2]);
    // The file inside the directory reads the same.
    let inner = Dataset::read(&dir.join("data/main_data.hdf5")).unwrap();
    assert_eq!(inner, d);
}

#[test]
fn broken_files_name_the_problem() {
    let err = |name: &str| {
        Dataset::read(&fixtures().join(name))
            .unwrap_err()
            .to_string()
    };
    let e = err("bad_missing.hdf5");
    assert!(e.contains("no array `actions`"), "{e}");
    let e = err("bad_lengths.hdf5");
    assert!(e.contains("`rewards`") || e.contains("rows"), "{e}");
    assert!(e.contains("14") && e.contains("15"), "{e}");
    let e = err("bad_nan.hdf5");
    assert!(
        e.contains("`observations`") && e.contains("non-finite") && e.contains("row 3"),
        "{e}"
    );
    let e = err("does_not_exist.hdf5");
    assert!(e.contains("does not exist"), "{e}");
    let e = err("expected.json");
    assert!(e.contains("not a dataset this tool reads"), "{e}");
    // A transitions .npz is not a step-wise dataset, and says which command reads it.
    let e = err("expected.npz");
    assert!(e.contains("observations"), "{e}");
}

fn sample_dataset() -> Dataset {
    let mut d = Dataset::read(&fixtures().join("d4rl.hdf5")).unwrap();
    d.meta = DatasetMeta {
        env_id: Some("HalfCheetah-v5".into()),
        kind: Some("medium".into()),
        seed: Some(3),
        ref_min_score: Some(-280.5),
        ref_max_score: Some(11000.25),
        policy_returns: [("medium".to_string(), 4100.5)].into_iter().collect(),
        policy_steps: [("medium".to_string(), 60000)].into_iter().collect(),
        size: Some(15),
        source: Some("test".into()),
    };
    d
}

#[test]
fn our_hdf5_and_npz_round_trip_with_metadata() {
    let d = sample_dataset();
    let dir = tempfile::tempdir().unwrap();
    for name in ["out.hdf5", "out.npz"] {
        let path = dir.path().join(name);
        d.write(&path).unwrap();
        assert_eq!(Dataset::read(&path).unwrap(), d, "{name}");
    }
    let mut files: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    files.sort();
    assert_eq!(
        files,
        ["out.hdf5", "out.npz"],
        "temporary files are renamed into place"
    );
    let e = d
        .write(&dir.path().join("out.csv"))
        .unwrap_err()
        .to_string();
    assert!(e.contains(".hdf5") && e.contains(".npz"), "{e}");
    let refs = d.reference_scores().unwrap();
    assert_eq!((refs.min, refs.max), (-280.5, 11000.25));
}

#[test]
fn h5py_reads_our_hdf5_in_the_d4rl_layout() {
    let d = sample_dataset();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ours.hdf5");
    d.write(&path).unwrap();
    let script = r#"
import json, sys, h5py
f = h5py.File(sys.argv[1], "r")
out = {k: [str(f[k].dtype), list(f[k].shape)] for k in f.keys()}
out["attrs"] = {k: (v if isinstance(v, str) else float(v)) for k, v in f.attrs.items()}
out["terminals_sum"] = int(f["terminals"][:].sum())
out["reward0"] = float(f["rewards"][0])
print(json.dumps(out))
"#;
    let out = python().arg("-c").arg(script).arg(&path).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["observations"], serde_json::json!(["float32", [15, 3]]));
    assert_eq!(
        v["next_observations"],
        serde_json::json!(["float32", [15, 3]])
    );
    assert_eq!(v["actions"], serde_json::json!(["float32", [15, 2]]));
    assert_eq!(v["rewards"], serde_json::json!(["float32", [15]]));
    assert_eq!(v["terminals"], serde_json::json!(["bool", [15]]));
    assert_eq!(v["timeouts"], serde_json::json!(["bool", [15]]));
    assert_eq!(v["terminals_sum"], 1);
    assert_eq!(v["reward0"].as_f64().unwrap() as f32, d.rewards[0]);
    let attrs = &v["attrs"];
    assert_eq!(attrs["env_id"], "HalfCheetah-v5");
    assert_eq!(attrs["kind"], "medium");
    assert_eq!(attrs["ref_min_score"], -280.5);
    let meta: DatasetMeta =
        serde_json::from_str(attrs["loop_rl_metadata"].as_str().unwrap()).unwrap();
    assert_eq!(meta, d.meta);
}

#[test]
fn read_transitions_accepts_datasets_and_the_transitions_layout() {
    let d = Dataset::read(&fixtures().join("d4rl.hdf5")).unwrap();
    let from_file = read_transitions(&fixtures().join("d4rl.hdf5"), NextObs::Auto).unwrap();
    assert_eq!(from_file, d.qlearning(NextObs::Auto));
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("transitions.npz");
    from_file.write(&path).unwrap();
    assert_eq!(read_transitions(&path, NextObs::Auto).unwrap(), from_file);
}
