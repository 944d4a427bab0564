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

#[test]
fn compressed_npz_from_numpy_reads_like_the_uncompressed_one() {
    let plain = Dataset::read(&fixtures().join("d4rl.npz")).unwrap();
    let packed = Dataset::read(&fixtures().join("d4rl_compressed.npz")).unwrap();
    assert_eq!(packed, plain);
    let mut npz = read_npz(&fixtures().join("d4rl_compressed.npz")).unwrap();
    let h = npz.header("observations").unwrap();
    assert_eq!(
        (h.descr.as_str(), h.shape.as_slice()),
        ("<f4", &[15, 3][..])
    );
}

fn read_err(path: &Path) -> String {
    Dataset::read(path).unwrap_err().to_string()
}

/// Asserts that `loop-rl dataset info PATH` fails with exit status 2 and one `error:` line
/// holding every needle.
fn cli_error(path: &Path, needles: &[&str]) {
    let out = Command::new(env!("CARGO_BIN_EXE_loop-rl"))
        .args(["dataset", "info"])
        .arg(path)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.contains(" WARN ")).collect();
    assert!(
        lines.len() == 1 && lines[0].starts_with("error: "),
        "one line: {stderr}"
    );
    for needle in needles {
        assert!(lines[0].contains(needle), "`{needle}` not in {stderr}");
    }
}

#[test]
fn flags_other_than_zero_and_one_name_the_array_and_the_row() {
    // The issue's values (NaN, 0.5, 7 in float `terminals`) and a bool byte other than 0/1.
    for ext in ["hdf5", "npz"] {
        for (label, shown) in [("nan", "NaN"), ("0.5", "0.5"), ("7", "7"), ("byte", "7")] {
            let path = fixtures().join(format!("bad_flag_{label}.{ext}"));
            let e = read_err(&path);
            assert!(
                e.contains("`terminals`") && e.contains(&format!("holds {shown} in row 4")),
                "{label}.{ext}: {e}"
            );
        }
    }
    cli_error(
        &fixtures().join("bad_flag_0.5.hdf5"),
        &["`terminals` holds 0.5 in row 4", "must be 0 or 1"],
    );
    // Our own: integer flags, a transitions file's `terminated`, Minari-style names.
    let dir = tempfile::tempdir().unwrap();
    let mut d = Dataset::read(&fixtures().join("d4rl.hdf5")).unwrap();
    d.next_observations = None;
    let mut npz = loop_rl::io::Npz::create(&dir.path().join("int_flags.npz")).unwrap();
    let n = d.len();
    npz.add(
        "observations",
        &Array2::from_shape_vec((n, 3), d.observations.clone()).unwrap(),
    )
    .unwrap();
    npz.add(
        "actions",
        &Array2::from_shape_vec((n, 2), d.actions.clone()).unwrap(),
    )
    .unwrap();
    npz.add("rewards", &ndarray::Array1::from(d.rewards.clone()))
        .unwrap();
    let mut terminals = ndarray::Array1::<i64>::zeros(n);
    npz.add("terminals", &terminals).unwrap();
    terminals[11] = -1;
    npz.add("timeouts", &terminals).unwrap();
    npz.finish().unwrap();
    let e = read_err(&dir.path().join("int_flags.npz"));
    assert!(e.contains("`timeouts` holds -1 in row 11"), "{e}");
    let t = d.qlearning(NextObs::Auto);
    t.write(&dir.path().join("t.npz")).unwrap();
    // A float `terminated` of 2.0 in row 3.
    let mut npz = loop_rl::io::Npz::create(&dir.path().join("t2.npz")).unwrap();
    let m = t.len();
    npz.add(
        "obs",
        &Array2::from_shape_vec((m, 3), t.obs.clone()).unwrap(),
    )
    .unwrap();
    npz.add(
        "actions",
        &Array2::from_shape_vec((m, 2), t.actions.clone()).unwrap(),
    )
    .unwrap();
    npz.add("rewards", &ndarray::Array1::from(t.rewards.clone()))
        .unwrap();
    npz.add(
        "next_obs",
        &Array2::from_shape_vec((m, 3), t.next_obs.clone()).unwrap(),
    )
    .unwrap();
    let mut flags = ndarray::Array1::<f32>::zeros(m);
    flags[3] = 2.0;
    npz.add("terminated", &flags).unwrap();
    npz.finish().unwrap();
    let e = read_transitions(&dir.path().join("t2.npz"), NextObs::Auto)
        .unwrap_err()
        .to_string();
    assert!(e.contains("`terminated` holds 2 in row 3"), "{e}");
    assert_eq!(
        read_transitions(&dir.path().join("t.npz"), NextObs::Auto).unwrap(),
        t
    );
}

#[test]
fn sizes_are_checked_against_the_file_before_allocating() {
    // The issue's file: a few kB of HDF5 whose arrays claim 2e9 rows of unwritten fill values
    // (the kernel killed `dataset info` at 24 GB).
    let fill = fixtures().join("bad_fill.hdf5");
    assert!(std::fs::metadata(&fill).unwrap().len() < 4000);
    let e = read_err(&fill);
    assert!(
        e.contains("`observations` claims shape [2000000000, 3] (24000000000 bytes)")
            && e.contains("stores only 0 bytes"),
        "{e}"
    );
    cli_error(&fill, &["bad_fill.hdf5", "`observations` claims shape"]);
    // Our own: a D4RL-layout HDF5 whose `rewards` alone is unwritten (10^8 rows, 400 MB).
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("unwritten.hdf5");
    {
        let f = hdf5::File::create(&path).unwrap();
        for (name, cols) in [("observations", 3usize), ("actions", 2)] {
            f.new_dataset::<f32>()
                .shape((4, cols))
                .create(name)
                .unwrap()
                .write_raw(&vec![0.5f32; 4 * cols])
                .unwrap();
        }
        f.new_dataset::<f32>()
            .shape(100_000_000)
            .create("rewards")
            .unwrap();
    }
    let e = read_err(&path);
    assert!(
        e.contains("`rewards` claims shape [100000000] (400000000 bytes)"),
        "{e}"
    );
    // An .npz member whose header claims 10^12 rows.
    let npz = dir.path().join("huge.npz");
    let mut d = Dataset::read(&fixtures().join("d4rl.npz")).unwrap();
    d.next_observations = None;
    d.write(&npz).unwrap();
    let mut bytes = std::fs::read(&npz).unwrap();
    let at = bytes
        .windows(b"'shape': (15, 3)".len())
        .position(|w| w == b"'shape': (15, 3)")
        .expect("an uncompressed header");
    bytes[at + 10..at + 12].copy_from_slice(b"99");
    std::fs::write(&npz, &bytes).unwrap();
    let e = read_err(&npz);
    assert!(
        e.contains("array `observations`") && e.contains("claims shape (99, 3)"),
        "{e}"
    );
}

#[test]
fn unreadable_inputs_say_what_they_are_in_one_line() {
    // A filter that libhdf5 lacks is named, with the array (it used to blame `terminals` for
    // any read failure).
    let lzf = fixtures().join("bad_lzf.hdf5");
    let e = read_err(&lzf);
    assert!(
        e.contains("`terminals` is compressed with the lzf filter (HDF5 id 32000)")
            && e.contains("HDF5_PLUGIN_PATH"),
        "{e}"
    );
    cli_error(&lzf, &["lzf filter"]);
    let dir = tempfile::tempdir().unwrap();
    // A symbolic-link loop is not "does not exist".
    let lp = dir.path().join("loop.hdf5");
    std::os::unix::fs::symlink(&lp, &lp).unwrap();
    assert!(
        read_err(&lp).contains("symbolic link loop"),
        "{}",
        read_err(&lp)
    );
    cli_error(&lp, &["loop.hdf5", "symbolic link loop"]);
    let dangling = dir.path().join("gone.npz");
    std::os::unix::fs::symlink(dir.path().join("nowhere.npz"), &dangling).unwrap();
    assert!(read_err(&dangling).contains("dangling symbolic link"));
    // A directory where Minari's data file belongs.
    let fake = dir.path().join("fake-minari");
    std::fs::create_dir_all(fake.join("data/main_data.hdf5")).unwrap();
    cli_error(&fake, &["a directory where an HDF5 file is expected"]);
    cli_error(
        &fake.join("data/main_data.hdf5"),
        &["a directory where an HDF5 file is expected"],
    );
    cli_error(dir.path(), &["not a Minari dataset", "does not exist"]);
    // A malformed Minari metadata.json is an error naming it, not silently ignored.
    let src = fixtures().join(expected()["minari"]["path"].as_str().unwrap());
    let copy = dir.path().join("minari");
    std::fs::create_dir_all(copy.join("data")).unwrap();
    std::fs::copy(
        src.join("data/main_data.hdf5"),
        copy.join("data/main_data.hdf5"),
    )
    .unwrap();
    std::fs::write(copy.join("data/metadata.json"), "{\"env_spec\": ").unwrap();
    let e = read_err(&copy);
    assert!(
        e.contains("metadata.json: not valid JSON") && !e.contains('\n'),
        "{e}"
    );
    cli_error(&copy, &["metadata.json: not valid JSON"]);
    std::fs::write(copy.join("data/metadata.json"), "[1, 2]").unwrap();
    assert!(read_err(&copy).contains("not a JSON object"));
    // Without metadata.json the task id comes from the file's attributes (none here).
    std::fs::remove_file(copy.join("data/metadata.json")).unwrap();
    assert!(Dataset::read(&copy).is_ok());
    // A bad .npy header inside an .npz is one line.
    let npz = dir.path().join("garbled.npz");
    let mut bytes = std::fs::read(fixtures().join("d4rl.npz")).unwrap();
    let at = bytes
        .windows(7)
        .position(|w| w == b"'descr'")
        .expect("an uncompressed header");
    bytes[at] = b'!';
    std::fs::write(&npz, &bytes).unwrap();
    cli_error(&npz, &["garbled.npz", "bad header"]);
}

#[test]
fn a_closed_stdout_ends_dataset_info_quietly() {
    // `loop-rl dataset info FILE | head -1`: the reader goes away before the output is written.
    let mut child = Command::new(env!("CARGO_BIN_EXE_loop-rl"))
        .args(["dataset", "info"])
        .arg(fixtures().join("d4rl.hdf5"))
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
}
