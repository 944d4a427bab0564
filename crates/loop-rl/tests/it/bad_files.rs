//! Generated bad files (issue 21, principles 1 and 8): valid `.npy`, `.npz` (numpy's `savez` and
//! `savez_compressed`, and ours) and HDF5 files (h5py's, Minari's and ours) cut short at many
//! lengths and with their headers mutated (shapes that claim more than the file holds, wrong
//! dtypes, header lengths, zip sizes and offsets, bytes of HDF5 metadata). Every case is read in
//! process by the reader its command uses; each must fail with one line naming the file (or, for
//! a mutation that leaves a valid file, succeed), never panic or abort. A sample of the cases also
//! runs through the binary (`env rollout`, `dataset info`, `model fit --data`): exit status 2,
//! exactly one `error:` line on stderr, and nothing written.

use std::panic::AssertUnwindSafe;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use loop_rl::data::{Dataset, NextObs, read_transitions};
use loop_rl::io::read_npy;
use ndarray::{Array1, Array2, Ix1, Ix2};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// numpy's and h5py's files (scripts/write_dataset_fixtures.py).
fn python_fixtures(dir: &Path) {
    let out = Command::new("python3")
        .env("PYTHONPATH", root().join(".deps/py"))
        .arg(root().join("scripts/write_dataset_fixtures.py"))
        .arg(dir)
        .output()
        .expect("python3 runs");
    assert!(
        out.status.success(),
        "write_dataset_fixtures.py failed (run scripts/setup.sh): {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Which reader (and which command) a file goes to.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Target {
    /// `env rollout --actions`: float32 [T, 1].
    Actions,
    /// `env rollout --init-state`: float64 [2] (Pendulum-v1).
    State,
    /// `model fit --data`: transitions or a dataset.
    Transitions,
    /// `dataset info` (and `train --dataset`, `model fit --data`).
    Dataset,
}

fn read_in_process(target: Target, path: &Path) -> Result<(), String> {
    let r = match target {
        Target::Actions => read_npy::<f32, Ix2>(path, "float32 ('<f4')").map(|_| ()),
        Target::State => read_npy::<f64, Ix1>(path, "float64 ('<f8')").map(|_| ()),
        Target::Transitions => read_transitions(path, NextObs::Auto).map(|_| ()),
        Target::Dataset => Dataset::read(path).map(|_| ()),
    };
    r.map_err(|e| e.to_string())
}

/// A generated case: the bytes, the name it is written under, and whether it must fail (a
/// truncation or a size that lies always must; a flipped byte may leave a valid file).
struct Case {
    label: String,
    file_name: String,
    bytes: Vec<u8>,
    target: Target,
    must_fail: bool,
}

fn find_all(hay: &[u8], needle: &[u8]) -> Vec<usize> {
    (0..hay.len().saturating_sub(needle.len() - 1))
        .filter(|&i| &hay[i..i + needle.len()] == needle)
        .collect()
}

/// Lengths to cut a file of `len` bytes at: every byte of its first `dense`, then evenly spaced.
fn cut_points(len: usize, dense: usize, spread: usize) -> Vec<usize> {
    let mut cuts: Vec<usize> = (0..dense.min(len)).collect();
    cuts.extend((1..=spread).map(|k| k * len / (spread + 1)));
    cuts.push(len - 1);
    cuts.sort();
    cuts.dedup();
    cuts.retain(|&c| c < len);
    cuts
}

fn truncations(
    cases: &mut Vec<Case>,
    name: &str,
    bytes: &[u8],
    target: Target,
    dense: usize,
    spread: usize,
) {
    for cut in cut_points(bytes.len(), dense, spread) {
        cases.push(Case {
            label: format!("{name} cut at {cut} of {} bytes", bytes.len()),
            file_name: name.to_string(),
            bytes: bytes[..cut].to_vec(),
            target,
            must_fail: true,
        });
    }
}

/// An `.npy` header's dictionary replaced (the header re-padded, the data kept).
fn with_dict(npy: &[u8], dict: &str) -> Vec<u8> {
    let header_len = u16::from_le_bytes([npy[8], npy[9]]) as usize;
    let data = &npy[10 + header_len..];
    let mut header = dict.as_bytes().to_vec();
    while !(10 + header.len() + 1).is_multiple_of(64) {
        header.push(b' ');
    }
    header.push(b'\n');
    let mut out = npy[..8].to_vec();
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(&header);
    out.extend_from_slice(data);
    out
}

/// Header mutations of a valid `.npy` whose dtype is `descr` and shape `shape`: each claims
/// something the file does not hold, so each must fail.
fn npy_mutations(cases: &mut Vec<Case>, name: &str, npy: &[u8], target: Target, descr: &str) {
    let dict = |descr: &str, fortran: &str, shape: &str| {
        format!("{{'descr': '{descr}', 'fortran_order': {fortran}, 'shape': {shape}, }}")
    };
    let shapes = [
        "(1000000000000, 1)",
        "(1000000000000,)",
        "(18446744073709551615, 4)",
        "(4294967296, 4294967296)",
        "(21, 1)",
        "(19, 1)",
        "(0, 1)",
        "(0,)",
        "()",
        "(2, 10, 2)",
        "(-1, 1)",
        "(1.5, 1)",
        "'big'",
    ];
    let mut push = |label: String, bytes: Vec<u8>| {
        cases.push(Case {
            label: format!("{name}: {label}"),
            file_name: name.to_string(),
            bytes,
            target,
            must_fail: true,
        })
    };
    for shape in shapes {
        push(
            format!("shape {shape}"),
            with_dict(npy, &dict(descr, "False", shape)),
        );
    }
    for other in ["<f2", "<c16", ">f8", "|b1", "<U3", "|O", "<m8"] {
        if other != descr {
            push(
                format!("descr {other}"),
                with_dict(npy, &dict(other, "False", "(20, 1)")),
            );
        }
    }
    push(
        "structured dtype".into(),
        with_dict(
            npy,
            "{'descr': [('a', '<f4')], 'fortran_order': False, 'shape': (20,), }",
        ),
    );
    for garbage in [
        "{'descr': '<f4', 'fortran_order': False}",
        "{'descr': '<f4', 'fortran_order': 7, 'shape': (20, 1), }",
        "{'descr': '<f4', 'fortran_order': False, 'shape': (20, 1), 'extra': 1}",
        "[1, 2, 3]",
        "{'descr': '<f4', 'fortran_order': False, 'shape': (20, 1",
        "",
        "\u{00e9}\u{00e9}",
    ] {
        push(format!("header `{garbage}`"), with_dict(npy, garbage));
    }
    for len in [0u16, 1, 9, 0x7fff, 0xffff] {
        let mut b = npy.to_vec();
        b[8..10].copy_from_slice(&len.to_le_bytes());
        push(format!("header length {len}"), b);
    }
    // Version 2.0 reads a 4-byte length: the old 2-byte one and two bytes of the dictionary.
    for (major, minor) in [(2u8, 0u8), (3, 0), (9, 9), (0, 0)] {
        let mut b = npy.to_vec();
        b[6] = major;
        b[7] = minor;
        push(format!("version {major}.{minor}"), b);
    }
    for i in 0..6 {
        let mut b = npy.to_vec();
        b[i] ^= 0x20;
        push(format!("magic byte {i} flipped"), b);
    }
}

/// Mutations of the zip structure of an `.npz`: the sizes and offsets of its central directory
/// and end record, and the shape digits inside each member's `.npy` header.
fn npz_mutations(cases: &mut Vec<Case>, name: &str, npz: &[u8], target: Target) {
    let mut push = |label: String, bytes: Vec<u8>, must_fail: bool| {
        cases.push(Case {
            label: format!("{name}: {label}"),
            file_name: name.to_string(),
            bytes,
            target,
            must_fail,
        })
    };
    let put32 =
        |b: &mut Vec<u8>, at: usize, v: u32| b[at..at + 4].copy_from_slice(&v.to_le_bytes());
    for (k, cd) in find_all(npz, b"PK\x01\x02").into_iter().enumerate() {
        // compressed size (+20), uncompressed size (+24), local header offset (+42).
        for (field, at) in [("compressed size", 20), ("size", 24), ("offset", 42)] {
            for v in [0u32, 1, 0x7fff_ffff, 0xffff_fffe] {
                let mut b = npz.to_vec();
                put32(&mut b, cd + at, v);
                push(format!("member {k}: {field} {v:#x}"), b, false);
            }
        }
    }
    if let Some(&end) = find_all(npz, b"PK\x05\x06").last() {
        // entries on this disk (+8), entries (+10), directory size (+12), directory offset (+16).
        for (field, at, v) in [
            ("entries", 8usize, 0xffffu32),
            ("entries", 10, 0xffff),
            ("directory size", 12, 0x7fff_ffff),
            ("directory size", 12, 0),
            ("directory offset", 16, 0x7fff_ffff),
            ("directory offset", 16, 7),
        ] {
            let mut b = npz.to_vec();
            if at == 8 || at == 10 {
                b[end + at..end + at + 2].copy_from_slice(&(v as u16).to_le_bytes());
            } else {
                put32(&mut b, end + at, v);
            }
            push(format!("end record: {field} {v:#x}"), b, false);
        }
    }
    // Stored members' headers are visible: claim more rows (same number of digits, so the zip
    // structure still parses; the member's size or its checksum then disagrees).
    for (k, at) in find_all(npz, b"'shape': (").into_iter().enumerate() {
        let start = at + b"'shape': (".len();
        let digits = npz[start..]
            .iter()
            .take_while(|c| c.is_ascii_digit())
            .count();
        if digits == 0 {
            continue;
        }
        let mut b = npz.to_vec();
        b[start..start + digits].fill(b'9');
        push(format!("member {k}: shape claims 9…9 rows"), b, true);
    }
}

/// Byte mutations of an HDF5 file's metadata (superblock, object headers, heaps, B-trees): a
/// mutation may leave a readable file, so these need not fail.
fn hdf5_mutations(cases: &mut Vec<Case>, name: &str, h5: &[u8], target: Target, count: usize) {
    let meta_end = h5.len().min(2048);
    for k in 0..count {
        let at = (k * 131 + 7) % meta_end;
        for (how, f) in [
            ("0xff", (|_| 0xff) as fn(u8) -> u8),
            ("+1", |b: u8| b.wrapping_add(1)),
        ] {
            let mut b = h5.to_vec();
            b[at] = f(b[at]);
            if b == h5 {
                continue;
            }
            cases.push(Case {
                label: format!("{name}: byte {at} set {how}"),
                file_name: name.to_string(),
                bytes: b,
                target,
                must_fail: false,
            });
        }
    }
}

/// Dataspace mutations of an HDF5 file whose 2-D arrays have `rows` rows: every place where
/// `rows` and a column count follow each other as 64-bit little-endian numbers (a dataspace's
/// dimensions, or its maximum dimensions, which may change nothing) is made to claim 2e9 or 1e15
/// rows. Where the dimensions change, the read must fail before allocating (checked below).
fn hdf5_dims_mutations(cases: &mut Vec<Case>, name: &str, h5: &[u8], target: Target, rows: u64) {
    for cols in [2u64, 3] {
        let mut pattern = rows.to_le_bytes().to_vec();
        pattern.extend_from_slice(&cols.to_le_bytes());
        for at in find_all(h5, &pattern) {
            for claim in [2_000_000_000u64, 1_000_000_000_000_000] {
                let mut b = h5.to_vec();
                b[at..at + 8].copy_from_slice(&claim.to_le_bytes());
                cases.push(Case {
                    label: format!("{name}: dimensions at {at} claim [{claim}, {cols}]"),
                    file_name: name.to_string(),
                    bytes: b,
                    target,
                    must_fail: false,
                });
            }
        }
    }
}

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_loop-rl"))
}

/// Exit status 2 and exactly one line on stderr, `error: …` (tracing warnings aside), no panic.
fn assert_one_error_line(out: &Output, label: &str) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{label}: {stderr}");
    assert!(!stderr.contains("panicked"), "{label}: {stderr}");
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.contains(" WARN ")).collect();
    assert!(
        lines.len() == 1 && lines[0].starts_with("error: "),
        "{label}: expected one `error:` line, got: {stderr}"
    );
}

/// The names in `dir`, sorted.
fn listing(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

/// Runs a failing case through the binary: the command its file belongs to.
fn spawn_case(case: &Case, path: &Path, good_state: &Path, good_actions: &Path, work: &Path) {
    let before = listing(work);
    let out_npz = work.join("rollout-out.npz");
    let out_model = work.join("model-out");
    let p = path.to_str().unwrap();
    let runs: Vec<Vec<String>> = match case.target {
        Target::Actions | Target::State => {
            let (state, actions) = if case.target == Target::Actions {
                (good_state, path)
            } else {
                (path, good_actions)
            };
            vec![
                [
                    "env",
                    "rollout",
                    "--env",
                    "Pendulum-v1",
                    "--init-state",
                    state.to_str().unwrap(),
                    "--actions",
                    actions.to_str().unwrap(),
                    "--out",
                    out_npz.to_str().unwrap(),
                ]
                .map(String::from)
                .to_vec(),
            ]
        }
        Target::Transitions => vec![
            [
                "model",
                "fit",
                "--data",
                p,
                "--out",
                out_model.to_str().unwrap(),
            ]
            .map(String::from)
            .to_vec(),
        ],
        Target::Dataset => vec![
            ["dataset", "info", p].map(String::from).to_vec(),
            [
                "model",
                "fit",
                "--data",
                p,
                "--out",
                out_model.to_str().unwrap(),
            ]
            .map(String::from)
            .to_vec(),
        ],
    };
    for args in runs {
        let out = bin().args(&args).output().expect("loop-rl runs");
        assert_one_error_line(&out, &format!("{} ({})", case.label, args[..2].join(" ")));
    }
    assert_eq!(listing(work), before, "{}: nothing is written", case.label);
}

#[test]
fn generated_bad_files_are_one_line_errors_never_panics() {
    let dir = tempfile::tempdir().unwrap();
    let fx = dir.path().join("fixtures");
    python_fixtures(&fx);
    let work = dir.path().join("work");
    std::fs::create_dir(&work).unwrap();

    // Valid seeds.
    let seeds = dir.path().join("seeds");
    std::fs::create_dir(&seeds).unwrap();
    let actions = seeds.join("actions.npy");
    ndarray_npy::write_npy(&actions, &Array2::<f32>::from_elem((20, 1), 0.5)).unwrap();
    let state = seeds.join("state.npy");
    ndarray_npy::write_npy(&state, &Array1::from(vec![0.1f64, -0.2])).unwrap();
    let transitions = seeds.join("transitions.npz");
    Dataset::read(&fx.join("d4rl.hdf5"))
        .unwrap()
        .qlearning(NextObs::Auto)
        .write(&transitions)
        .unwrap();
    let ours_hdf5 = seeds.join("ours.hdf5");
    let ours_npz = seeds.join("ours.npz");
    let d = Dataset::read(&fx.join("d4rl.hdf5")).unwrap();
    d.write(&ours_hdf5).unwrap();
    d.write(&ours_npz).unwrap();
    let minari = fx.join("minari-root/pendulum/fixture-v0/data/main_data.hdf5");
    let files: Vec<(&str, PathBuf, Target)> = vec![
        ("actions.npy", actions.clone(), Target::Actions),
        ("state.npy", state.clone(), Target::State),
        ("transitions.npz", transitions, Target::Transitions),
        ("numpy.npz", fx.join("d4rl.npz"), Target::Dataset),
        (
            "compressed.npz",
            fx.join("d4rl_compressed.npz"),
            Target::Dataset,
        ),
        ("ours.npz", ours_npz, Target::Dataset),
        ("h5py.hdf5", fx.join("d4rl.hdf5"), Target::Dataset),
        ("ours.hdf5", ours_hdf5, Target::Dataset),
        ("main_data.hdf5", minari, Target::Dataset),
    ];
    for (name, path, target) in &files {
        assert_eq!(
            read_in_process(*target, path),
            Ok(()),
            "{name} is a valid seed"
        );
    }

    let mut cases = Vec::new();
    for (name, path, target) in &files {
        let bytes = std::fs::read(path).unwrap();
        match path.extension().and_then(|e| e.to_str()) {
            Some("npy") => {
                truncations(&mut cases, name, &bytes, *target, 140, 12);
                let descr = if *target == Target::State {
                    "<f8"
                } else {
                    "<f4"
                };
                npy_mutations(&mut cases, name, &bytes, *target, descr);
            }
            Some("npz") => {
                truncations(&mut cases, name, &bytes, *target, 0, 30);
                npz_mutations(&mut cases, name, &bytes, *target);
            }
            _ => {
                truncations(&mut cases, name, &bytes, *target, 0, 30);
                hdf5_mutations(&mut cases, name, &bytes, *target, 20);
                if *name != "main_data.hdf5" {
                    let before = cases.len();
                    hdf5_dims_mutations(&mut cases, name, &bytes, *target, 15);
                    assert!(cases.len() > before, "{name}: no dataspace found");
                }
            }
        }
    }

    let mut failed = 0;
    let mut spawned = 0;
    let mut dims_refused = 0;
    for (i, case) in cases.iter().enumerate() {
        let case_dir = dir.path().join(format!("case-{i}"));
        std::fs::create_dir(&case_dir).unwrap();
        let path = case_dir.join(&case.file_name);
        std::fs::write(&path, &case.bytes).unwrap();
        let result =
            std::panic::catch_unwind(AssertUnwindSafe(|| read_in_process(case.target, &path)))
                .unwrap_or_else(|_| panic!("{}: the reader panicked", case.label));
        match result {
            Ok(()) => assert!(!case.must_fail, "{}: read as valid", case.label),
            Err(e) => {
                failed += 1;
                if case.label.contains("dimensions at") && e.contains("claims shape") {
                    dims_refused += 1;
                }
                assert!(
                    !e.contains('\n') && !e.trim().is_empty(),
                    "{}: not one line: {e}",
                    case.label
                );
                assert!(
                    e.contains(&case.file_name),
                    "{}: the error does not name the file: {e}",
                    case.label
                );
                // Every ninth failing case also runs through the binary.
                if failed % 9 == 1 {
                    spawn_case(case, &path, &state, &actions, &work);
                    spawned += 1;
                }
            }
        }
        std::fs::remove_dir_all(&case_dir).unwrap();
    }
    eprintln!(
        "{} generated cases: {failed} rejected with a one-line error ({dims_refused} HDF5 dimensions claiming 2e9 rows or more), {} read as valid files; {spawned} run through the binary",
        cases.len(),
        cases.len() - failed
    );
    assert!(cases.len() >= 400, "{} cases", cases.len());
    assert!(
        dims_refused >= 4,
        "HDF5 dimensions that claim 2e9 rows are refused by the size check ({dims_refused})"
    );
    assert!(spawned >= 30, "{spawned} spawned");
}

#[test]
fn a_model_json_claiming_a_network_larger_than_its_weights_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let n = 300;
    let f = |i: usize, k: usize| ((i * 7 + k * 3) as f32 * 0.37).sin();
    let data = loop_rl::buffer::TransitionData {
        obs_dim: 3,
        act_dim: 1,
        obs: (0..n * 3).map(|j| f(j / 3, j % 3)).collect(),
        actions: (0..n).map(|i| f(i, 9)).collect(),
        rewards: (0..n).map(|i| f(i, 11)).collect(),
        next_obs: (0..n * 3).map(|j| f(j / 3 + 1, j % 3)).collect(),
        terminated: vec![false; n],
    };
    let file = dir.path().join("t.npz");
    data.write(&file).unwrap();
    let model = dir.path().join("model");
    let out = bin()
        .args(["model", "fit", "--data", file.to_str().unwrap(), "--out"])
        .arg(&model)
        .args([
            "--set",
            "model.ensemble_size=3",
            "--set",
            "model.elites=2",
            "--set",
            "model.hidden=[16, 16]",
            "--set",
            "model.weight_decay=[1e-5, 1e-5, 1e-5]",
            "--set",
            "model.max_epochs=2",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let json_path = model.join("model.json");
    let good: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json_path).unwrap()).unwrap();
    let eval = || {
        bin()
            .args(["model", "eval", "--model"])
            .arg(&model)
            .args(["--data", file.to_str().unwrap()])
            .output()
            .unwrap()
    };
    assert!(eval().status.success());
    for (key, value) in [
        ("hidden", serde_json::json!([1_000_000, 1_000_000])),
        ("hidden", serde_json::json!([u64::MAX, 16])),
        ("ensemble_size", serde_json::json!(1_000_000_000u64)),
    ] {
        let mut v = good.clone();
        v["config"][key] = value.clone();
        std::fs::write(&json_path, v.to_string()).unwrap();
        let out = eval();
        assert_one_error_line(&out, &format!("model.json with {key} = {value}"));
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains("or model.json is corrupt"), "{stderr}");
    }
}
