//! The run lifecycle through the `loop-rl` binary (issue 21's principles, issue 20's first item):
//! the offline planner preset whichever way a run is described, nothing written before a run can
//! start, one writer per run directory, checkpoints that belong to their run, non-finite and
//! out-of-range values rejected naming the key, conflicting options, one-line errors.

use crate::common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use loop_rl::data::{Dataset, DatasetMeta};
use loop_rl::{Config, ConfigBuilder};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_loop-rl"))
}

fn run(args: &[&str]) -> Output {
    bin().args(args).output().expect("loop-rl runs")
}

fn ok(out: &Output) -> String {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout.clone()).unwrap()
}

/// Exit status 2, one `error:` line mentioning each needle, no panic.
fn assert_user_error(out: &Output, needles: &[&str]) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "stderr: {stderr}");
    assert!(!stderr.contains("panicked"), "panic: {stderr}");
    let lines: Vec<&str> = stderr
        .lines()
        .filter(|l| !l.starts_with("MuJoCo WARNING") && !l.starts_with("warning:"))
        .collect();
    assert_eq!(lines.len(), 1, "expected one line, got: {stderr}");
    assert!(lines[0].starts_with("error: "), "{stderr}");
    for needle in needles {
        assert!(lines[0].contains(needle), "`{needle}` not in: {stderr}");
    }
}

/// A run that started and then failed: progress lines on stderr, then one `error:` line (the
/// last), exit status 2, no panic.
fn assert_run_error(out: &Output, needles: &[&str]) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "stderr: {stderr}");
    assert!(!stderr.contains("panicked"), "panic: {stderr}");
    assert_eq!(stderr.matches("error:").count(), 1, "{stderr}");
    let last = stderr.lines().last().unwrap_or_default();
    assert!(last.starts_with("error: "), "{stderr}");
    for needle in needles {
        assert!(last.contains(needle), "`{needle}` not in: {stderr}");
    }
}

/// A D4RL-layout `.npz` of `episodes` random Pendulum-shaped episodes of `len` rows (each ending
/// in a timeout), recording `env_id` and `kind`.
fn write_dataset(path: &Path, env_id: &str, kind: &str, episodes: usize, len: usize) {
    let (obs_dim, act_dim) = if env_id.starts_with("Hopper") {
        (11, 3)
    } else {
        (3, 1)
    };
    let n = episodes * len;
    let wave = |i: usize, scale: f32| (i as f32 * 0.37).sin() * scale;
    let data = Dataset {
        obs_dim,
        act_dim,
        observations: (0..n * obs_dim).map(|i| wave(i, 1.0)).collect(),
        actions: (0..n * act_dim).map(|i| wave(i + 7, 0.9)).collect(),
        rewards: (0..n).map(|i| wave(i + 3, 1.0) - 1.0).collect(),
        terminals: vec![false; n],
        timeouts: (0..n).map(|i| (i + 1) % len == 0).collect(),
        next_observations: None,
        meta: DatasetMeta {
            env_id: Some(env_id.into()),
            kind: Some(kind.into()),
            ..Default::default()
        },
    };
    data.write(path).unwrap();
}

/// The planner settings a preset sets (Table 4's keys).
fn planner_of(c: &Config) -> (f64, usize, usize, f64, f64, f64) {
    let p = &c.planner;
    (
        p.actor_fraction,
        p.iterations,
        p.horizon,
        p.temperature,
        p.beta_pess,
        p.actor_noise_std,
    )
}

fn preset(name: &str) -> Config {
    ConfigBuilder::new().preset(name).unwrap().build().unwrap()
}

fn parse(toml: &str) -> Config {
    ConfigBuilder::new()
        .toml_str(toml)
        .unwrap()
        .build()
        .unwrap()
}

#[test]
fn offline_planner_preset_is_the_same_whichever_way_the_run_is_described() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("hopper-medium-v5.npz");
    write_dataset(&data, "Hopper-v5", "medium", 2, 20);
    let d = data.to_str().unwrap();
    let table4 = planner_of(&preset("loop-crr/hopper-medium"));
    let online = planner_of(&Config::default());
    assert_ne!(table4, online);
    let file = |name: &str, text: &str| {
        let p = tmp.path().join(name);
        std::fs::write(&p, text).unwrap();
        p.to_str().unwrap().to_string()
    };
    let algo_file = file("algo.toml", "[run]\nalgo = \"loop-crr\"\n");
    let both_file = file(
        "both.toml",
        &format!("[run]\nalgo = \"loop-crr\"\n[offline]\ndataset = {d:?}\n"),
    );
    let data_file = file("data.toml", &format!("[offline]\ndataset = {d:?}\n"));
    let set_algo = "run.algo=loop-crr".to_string();
    let set_data = format!("offline.dataset={d}");

    // The library, for each way in (flags are what `train --algo/--dataset` pass).
    let flag = |k: &str, v: &str| (k.to_string(), toml::Value::from(v));
    let ways: Vec<(&str, loop_rl::train::Layers)> = vec![
        (
            "flags",
            loop_rl::train::Layers {
                flags: vec![flag("run.algo", "loop-crr"), flag("offline.dataset", d)],
                ..Default::default()
            },
        ),
        (
            "algo in --config, --dataset flag",
            loop_rl::train::Layers {
                file: Some(PathBuf::from(&algo_file)),
                flags: vec![flag("offline.dataset", d)],
                ..Default::default()
            },
        ),
        (
            "--set algo, --dataset flag",
            loop_rl::train::Layers {
                flags: vec![flag("offline.dataset", d)],
                overrides: vec![set_algo.clone()],
                ..Default::default()
            },
        ),
        (
            "dataset in a config file, --algo flag",
            loop_rl::train::Layers {
                file: Some(PathBuf::from(&data_file)),
                flags: vec![flag("run.algo", "loop-crr")],
                ..Default::default()
            },
        ),
        (
            "both in a config file",
            loop_rl::train::Layers {
                file: Some(PathBuf::from(&both_file)),
                ..Default::default()
            },
        ),
        (
            "both by --set",
            loop_rl::train::Layers {
                overrides: vec![set_algo.clone(), set_data.clone()],
                ..Default::default()
            },
        ),
    ];
    for (way, layers) in &ways {
        let r = loop_rl::train::resolve(layers).unwrap();
        assert_eq!(planner_of(&r.config), table4, "{way}");
        assert_eq!(
            r.dataset_preset.as_deref(),
            Some("loop-crr/hopper-medium"),
            "{way}"
        );
        assert_eq!(r.config.env.id, "Hopper-v5", "{way}: the dataset's task");
        assert!(Path::new(&r.config.offline.dataset).is_absolute(), "{way}");
    }

    // `config show` prints the same resolved config, with the note as a TOML comment.
    for args in [
        vec!["--config", &both_file],
        vec!["--config", &data_file, "--set", &set_algo],
        vec!["--set", &set_algo, "--set", &set_data],
    ] {
        let mut full = vec!["config", "show"];
        full.extend(args.iter().map(|s| -> &str { s }));
        let text = ok(&run(&full));
        assert!(
            text.starts_with("# planner preset: loop-crr/hopper-medium"),
            "{text}"
        );
        assert_eq!(planner_of(&parse(&text)), table4, "{args:?}");
    }

    // The layers keep their order: an explicit --preset wins, the file and --set override it.
    let r = loop_rl::train::resolve(&loop_rl::train::Layers {
        preset: Some("arc-offline".into()),
        overrides: vec![set_algo.clone(), set_data.clone()],
        ..Default::default()
    })
    .unwrap();
    assert_eq!(planner_of(&r.config), planner_of(&preset("arc-offline")));
    assert_eq!(r.dataset_preset, None);
    let text = ok(&run(&[
        "config",
        "show",
        "--config",
        &both_file,
        "--set",
        "planner.horizon=7",
    ]));
    assert_eq!(parse(&text).planner.horizon, 7);
    assert_eq!(parse(&text).planner.beta_pess, table4.4);
    // A dataset kind that Table 4 lacks: the generic arc-offline preset.
    let other = tmp.path().join("hopper-mine-v5.npz");
    write_dataset(&other, "Hopper-v5", "mine", 2, 20);
    let text = ok(&run(&[
        "config",
        "show",
        "--set",
        &set_algo,
        "--set",
        &format!("offline.dataset={}", other.display()),
    ]));
    assert!(text.starts_with("# planner preset: arc-offline"), "{text}");
    assert_eq!(
        planner_of(&parse(&text)),
        planner_of(&preset("arc-offline"))
    );
    // Base learners and online algorithms keep the online planner.
    let text = ok(&run(&[
        "config",
        "show",
        "--set",
        "run.algo=crr",
        "--set",
        &set_data,
    ]));
    assert_eq!(planner_of(&parse(&text)), online);

    // MOPO takes its paper's settings for the dataset (hopper-medium: h 5, λ 5, target entropy
    // −3 on Hopper's 3 actions), by flag or by config file, and none for a dataset it never ran.
    for layers in [
        loop_rl::train::Layers {
            flags: vec![flag("run.algo", "mopo"), flag("offline.dataset", d)],
            ..Default::default()
        },
        loop_rl::train::Layers {
            file: Some(PathBuf::from(&data_file)),
            overrides: vec!["run.algo=mopo".into()],
            ..Default::default()
        },
    ] {
        let r = loop_rl::train::resolve(&layers).unwrap();
        assert_eq!(r.dataset_preset.as_deref(), Some("mopo/hopper-medium"));
        let m = &r.config.mopo;
        assert_eq!((m.rollout_length, m.penalty), (5, 5.0));
        assert_eq!(r.config.sac.target_entropy_scale, 1.0);
        assert_eq!(planner_of(&r.config), online, "MOPO does not plan");
    }
    let text = ok(&run(&[
        "config",
        "show",
        "--set",
        "run.algo=mopo",
        "--set",
        &set_data,
    ]));
    assert!(text.starts_with("# preset: mopo/hopper-medium"), "{text}");
    let r = loop_rl::train::resolve(&loop_rl::train::Layers {
        flags: vec![
            flag("run.algo", "mopo"),
            flag("offline.dataset", other.to_str().unwrap()),
        ],
        ..Default::default()
    })
    .unwrap();
    assert_eq!(r.dataset_preset, None);
    assert_eq!(r.config.mopo, loop_rl::config::MopoConfig::default());
}

/// Flags that make a LOOP-CRR run on a Pendulum dataset take a few seconds.
fn tiny_loop_crr<'a>() -> Vec<&'a str> {
    vec![
        "--steps",
        "2",
        "--set",
        "run.eval_every=2",
        "--set",
        "run.eval_episodes=1",
        "--set",
        "run.threads=1",
        "--set",
        "crr.actor_hidden=[16]",
        "--set",
        "crr.critic_hidden=[16]",
        "--set",
        "crr.batch_size=16",
        "--set",
        "model.ensemble_size=2",
        "--set",
        "model.elites=1",
        "--set",
        "model.hidden=[16]",
        "--set",
        "model.weight_decay=[0.0, 0.0]",
        "--set",
        "model.max_epochs=2",
        "--set",
        "planner.population=8",
        "--set",
        "planner.particles=1",
        "--set",
        "planner.cem_elites=4",
    ]
}

#[test]
fn a_loop_offline_run_plans_with_the_offline_preset_from_a_config_file() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("pendulum-medium-v1.npz");
    write_dataset(&data, "Pendulum-v1", "medium", 3, 50);
    let cfg = tmp.path().join("run.toml");
    std::fs::write(
        &cfg,
        format!(
            "[run]\nalgo = \"loop-crr\"\n[offline]\ndataset = {:?}\n",
            data.display()
        ),
    )
    .unwrap();
    let out_dir = tmp.path().join("run");
    let mut args = vec![
        "train",
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        out_dir.to_str().unwrap(),
    ];
    args.extend(tiny_loop_crr());
    let stdout = ok(&run(&args));
    assert!(stdout.contains("planner preset: arc-offline"), "{stdout}");
    let text = std::fs::read_to_string(out_dir.join("config.toml")).unwrap();
    assert_eq!(
        planner_of(&parse(&text)),
        planner_of(&preset("arc-offline"))
    );
}

#[test]
fn a_start_that_cannot_run_writes_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let one_row = tmp.path().join("one-row.npz");
    write_dataset(&one_row, "Pendulum-v1", "medium", 1, 1);
    let timeouts = tmp.path().join("timeouts.npz");
    write_dataset(&timeouts, "Pendulum-v1", "medium", 6, 1);
    let d = tmp.path().join("run");
    let out = d.to_str().unwrap();
    for (algo, data) in [
        ("crr", &one_row),
        ("plas", &timeouts),
        ("loop-crr", &timeouts),
        ("loop-plas", &one_row),
    ] {
        let mut args = vec![
            "train",
            "--algo",
            algo,
            "--dataset",
            data.to_str().unwrap(),
            "--out",
            out,
        ];
        if algo.ends_with("plas") {
            args.extend(["--steps", "600000"]);
        }
        assert_user_error(&run(&args), &["no Q-learning transitions", "rows"]);
        assert!(!d.exists(), "{algo}: a failed start writes nothing");
    }
    // Sizes are checked against their stated bounds before anything is allocated.
    for (sets, needles) in [
        (
            &["sac.batch_size=10000000000"][..],
            &["sac.batch_size", "65536"][..],
        ),
        (
            &["sac.actor_hidden=[1000000]"],
            &["sac.actor_hidden", "8192"],
        ),
        (&["sac.buffer_size=1000000000000"], &["sac.buffer_size"]),
        (&["model.hidden=[4096, 100000]"], &["model.hidden"]),
        (&["ppo_lag.batch_size=100000000"], &["ppo_lag.batch_size"]),
        (
            &["planner.population=100000", "planner.particles=10"],
            &["rows", "planner.particles"],
        ),
    ] {
        let mut args = vec!["train", "--algo", "sac", "--out", out];
        for set in sets {
            args.extend(["--set", set]);
        }
        assert_user_error(&run(&args), needles);
        assert!(!d.exists());
    }
    assert_user_error(
        &run(&["bench", "plan", "--env-dims", "1000000000000,1"]),
        &["--env-dims", "at most 4096"],
    );
}

/// `train --out DIR` with the random agent on Pendulum (fast), more `extra` flags.
fn train_cmd(dir: &Path, extra: &[&str]) -> Command {
    let mut c = bin();
    c.args(["train", "--out", dir.to_str().unwrap()])
        .args(["--set", "run.eval_episodes=1", "--set", "run.threads=1"])
        .args(extra)
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    c
}

fn wait_for(what: &str, mut cond: impl FnMut() -> bool, child: &mut Child) {
    let start = Instant::now();
    while !cond() {
        if let Some(status) = child.try_wait().unwrap() {
            panic!("the run ended ({status}) before {what}");
        }
        assert!(start.elapsed() < Duration::from_secs(120), "no {what}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn latest_step(dir: &Path) -> usize {
    let (_, state) = loop_rl::train::checkpoint::latest(dir).unwrap();
    state.step
}

#[test]
fn one_process_writes_a_run_and_a_killed_ones_lock_does_not_block_its_resume() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path().join("run");
    let ds = d.to_str().unwrap();
    let long = [
        "--steps",
        "100000000",
        "--set",
        "run.checkpoint_every=20000",
        "--set",
        "run.eval_every=10000",
    ];
    let mut a = train_cmd(&d, &long).spawn().unwrap();
    wait_for(
        "a checkpoint",
        || d.join("checkpoints/latest").exists(),
        &mut a,
    );
    // While it runs, nobody else writes the directory.
    let busy = [
        "in use by another loop-rl process",
        &format!("pid {}", a.id()),
    ];
    assert_user_error(&train_cmd(&d, &long).output().unwrap(), &busy);
    assert_user_error(
        &run(&["train", "--resume", ds, "--steps", "200000000"]),
        &busy,
    );
    a.kill().unwrap();
    a.wait().unwrap();
    // The kernel dropped the dead process's lock: the run resumes from its checkpoint.
    let at = latest_step(&d);
    let total = (at + 1000).to_string();
    ok(&run(&["train", "--resume", ds, "--steps", &total]));
    assert_eq!(latest_step(&d), at + 1000);
}

#[test]
fn two_starts_at_the_same_moment_give_one_run() {
    let tmp = tempfile::tempdir().unwrap();
    for k in 0..4 {
        let d = tmp.path().join(format!("run{k}"));
        let args = ["--steps", "300", "--set", "run.eval_every=100"];
        let a = train_cmd(&d, &args).spawn().unwrap();
        let b = train_cmd(&d, &args).spawn().unwrap();
        let outs = [a.wait_with_output().unwrap(), b.wait_with_output().unwrap()];
        let wins = outs.iter().filter(|o| o.status.success()).count();
        assert_eq!(wins, 1, "exactly one of two simultaneous starts trains");
        let lost = outs.iter().find(|o| !o.status.success()).unwrap();
        let err = String::from_utf8_lossy(&lost.stderr);
        assert!(
            err.contains("in use by another loop-rl process")
                || err.contains("already holds a run"),
            "{err}"
        );
        let rows = common::metrics(&d);
        let steps: Vec<f64> = rows.iter().map(|r| r["step"]).collect();
        assert_eq!(steps, [100.0, 200.0, 300.0], "one writer's rows only");
    }
}

#[test]
fn a_run_killed_before_its_first_checkpoint_restarts() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path().join("run");
    let ds = d.to_str().unwrap();
    let long = [
        "--steps",
        "100000000",
        "--set",
        "run.checkpoint_every=100000000",
        "--set",
        "run.eval_every=300",
    ];
    let rows = || {
        std::fs::read_to_string(d.join("metrics.csv"))
            .map(|t| t.lines().count().saturating_sub(1))
            .unwrap_or(0)
    };
    let modified = || {
        std::fs::metadata(d.join("metrics.csv"))
            .and_then(|m| m.modified())
            .ok()
    };
    for _ in 0..2 {
        // The same command, twice: the second start takes over the unstarted run.
        let before = modified();
        let mut a = train_cmd(&d, &long).spawn().unwrap();
        wait_for(
            "an evaluation row",
            || rows() > 0 && modified() != before,
            &mut a,
        );
        a.kill().unwrap();
        a.wait().unwrap();
        assert!(!d.join("checkpoints/latest").exists());
    }
    // Another config into the same directory is still refused.
    assert_user_error(
        &train_cmd(&d, &["--steps", "5"]).output().unwrap(),
        &["already holds a run", "--resume"],
    );
    // --resume starts it from step 0 and gives the uninterrupted run's metrics.
    let out = run(&["train", "--resume", ds, "--steps", "600"]);
    assert!(ok(&out).contains("stopped before its first checkpoint: starting it from step 0"));
    let fresh = tmp.path().join("fresh");
    let status = train_cmd(
        &fresh,
        &[
            "--steps",
            "600",
            "--set",
            "run.checkpoint_every=100000000",
            "--set",
            "run.eval_every=300",
        ],
    )
    .status()
    .unwrap();
    assert!(status.success());
    assert_eq!(common::seeded_metrics(&d), common::seeded_metrics(&fresh));
    // `eval` of a run without a checkpoint says what to do.
    let never = tmp.path().join("never");
    let mut a = train_cmd(&never, &long).spawn().unwrap();
    wait_for("the config", || never.join("config.toml").exists(), &mut a);
    a.kill().unwrap();
    a.wait().unwrap();
    assert_user_error(
        &run(&["eval", "--run", never.to_str().unwrap()]),
        &["has no checkpoint yet", "--resume"],
    );
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let dest = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_dir(&entry.path(), &dest);
        } else {
            std::fs::copy(entry.path(), dest).unwrap();
        }
    }
}

#[test]
fn a_checkpoint_belongs_to_its_run() {
    let tmp = tempfile::tempdir().unwrap();
    let short = |seed: &'static str, algo: &'static str| {
        vec![
            "--steps",
            "400",
            "--seed",
            seed,
            "--algo",
            algo,
            "--set",
            "run.eval_every=200",
            "--set",
            "sac.start_steps=1000",
            "--set",
            "sac.actor_hidden=[8]",
            "--set",
            "sac.critic_hidden=[8]",
        ]
    };
    let make = |name: &str, args: &[&str]| {
        let d = tmp.path().join(name);
        assert!(train_cmd(&d, args).status().unwrap().success());
        d
    };
    let a = make("a", &short("0", "sac"));
    let twin = make("twin", &short("0", "sac"));
    let seed1 = make("seed1", &short("1", "sac"));
    let random = make("random", &short("0", "random"));
    let cases = [
        (&seed1, "seed 1"),
        (&random, "random on Pendulum-v1 with seed 0"),
        (&twin, "another config.toml"),
    ];
    for (other, needle) in cases {
        let victim = tmp.path().join(format!(
            "victim-{}",
            other.file_name().unwrap().to_string_lossy()
        ));
        copy_dir(&a, &victim);
        std::fs::remove_dir_all(victim.join("checkpoints")).unwrap();
        copy_dir(&other.join("checkpoints"), &victim.join("checkpoints"));
        let v = victim.to_str().unwrap();
        assert_user_error(
            &run(&["train", "--resume", v, "--steps", "600"]),
            &["belongs to another run", needle],
        );
        assert_user_error(&run(&["eval", "--run", v]), &["belongs to another run"]);
    }
    // `latest` names a checkpoint directory of this run, nothing else.
    let ad = a.to_str().unwrap();
    let latest = a.join("checkpoints/latest");
    let good = std::fs::read_to_string(&latest).unwrap();
    for bad in ["../../seed1/checkpoints/step-000000400", "/tmp", "step-x"] {
        std::fs::write(&latest, bad).unwrap();
        assert_user_error(
            &run(&["train", "--resume", ad, "--steps", "600"]),
            &["not a checkpoint directory of this run"],
        );
    }
    std::os::unix::fs::symlink(
        seed1.join("checkpoints").join(good.trim()),
        a.join("checkpoints/step-000000999"),
    )
    .unwrap();
    std::fs::write(&latest, "step-000000999").unwrap();
    assert_user_error(
        &run(&["eval", "--run", ad]),
        &["not a checkpoint directory of this run"],
    );
    std::fs::remove_file(a.join("checkpoints/step-000000999")).unwrap();
    std::fs::write(&latest, &good).unwrap();
    ok(&run(&["train", "--resume", ad, "--steps", "600"]));
}

#[test]
fn non_finite_and_out_of_range_values_are_rejected_naming_the_key() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path().join("run");
    let out = d.to_str().unwrap();
    for (set, key) in [
        ("sac.init_log_alpha=nan", "sac.init_log_alpha"),
        ("sac.init_log_alpha=1000", "sac.init_log_alpha"),
        ("sac.target_entropy_scale=nan", "sac.target_entropy_scale"),
        ("safe.cost_threshold=nan", "safe.cost_threshold"),
        ("safe.cost_threshold=-1", "safe.cost_threshold"),
        ("planner.temperature=inf", "planner.temperature"),
        ("sac.actor_lr=-inf", "sac.actor_lr"),
        (
            "model.weight_decay=[0.0, nan, 0.0, 0.0, 0.0]",
            "model.weight_decay",
        ),
        ("ppo_lag.cost_limit=nan", "ppo_lag.cost_limit"),
        ("run.seed=-1", "must be a non-negative integer"),
        ("sac.actor_hidden=[-3]", "sac.actor_hidden"),
    ] {
        assert_user_error(
            &run(&["train", "--algo", "sac", "--out", out, "--set", set]),
            &[key],
        );
        assert!(!d.exists());
    }
    let file = tmp.path().join("c.toml");
    std::fs::write(&file, "[sac]\ninit_log_alpha = nan\n").unwrap();
    assert_user_error(
        &run(&["config", "show", "--config", file.to_str().unwrap()]),
        &["sac.init_log_alpha = NaN is not a finite number"],
    );
}

#[test]
fn a_diverging_learner_stops_naming_the_network_and_writes_no_checkpoint() {
    let tmp = tempfile::tempdir().unwrap();
    // Rewards of 1e30: the critic's squared TD error overflows at the first step.
    let data = tmp.path().join("huge.npz");
    write_dataset(&data, "Pendulum-v1", "medium", 2, 50);
    let mut ds = Dataset::read(&data).unwrap();
    ds.rewards.iter_mut().for_each(|r| *r = 1e30);
    ds.write(&data).unwrap();
    let d = tmp.path().join("run");
    let out = run(&[
        "train",
        "--algo",
        "crr",
        "--dataset",
        data.to_str().unwrap(),
        "--out",
        d.to_str().unwrap(),
        "--steps",
        "10",
        "--set",
        "crr.actor_hidden=[8]",
        "--set",
        "crr.critic_hidden=[8]",
    ]);
    assert_run_error(
        &out,
        &[
            "training stopped at step 1",
            "CRR critic loss is inf",
            "no checkpoint was written",
        ],
    );
    assert!(!d.join("checkpoints/latest").exists());
}

#[test]
fn conflicting_options_are_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("pendulum-medium-v1.npz");
    write_dataset(&data, "Pendulum-v1", "medium", 2, 20);
    let d = tmp.path().join("run");
    let out = d.to_str().unwrap();
    for algo in ["sac", "loop-sac", "random"] {
        assert_user_error(
            &run(&[
                "train",
                "--algo",
                algo,
                "--dataset",
                data.to_str().unwrap(),
                "--out",
                out,
            ]),
            &[
                &format!("run.algo = `{algo}` learns online"),
                "drop --dataset",
            ],
        );
    }
    assert!(!d.exists());
    assert_user_error(&run(&["train", "--no-buffer", "--out", out]), &["--resume"]);
    assert!(!d.exists());
    // report --reach naming a task that no run has.
    assert!(
        train_cmd(&d, &["--steps", "200", "--set", "run.eval_every=100"])
            .status()
            .unwrap()
            .success()
    );
    assert_user_error(
        &run(&[
            "report",
            out,
            "--out",
            tmp.path().join("report").to_str().unwrap(),
            "--reach",
            "Hopper-v5=1000",
        ]),
        &["no run of task `Hopper-v5`", "Pendulum-v1"],
    );
}

#[test]
fn errors_say_what_is_wrong_in_one_line() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path().join("run");
    let ds = d.to_str().unwrap();
    for args in [
        vec!["train", "--seed", "-1", "--out", ds],
        vec!["train", "--seed", "x", "--out", ds],
        vec!["eval", "--run", ds, "--seed", "-1"],
        vec![
            "model", "fit", "--data", "x.npz", "--out", ds, "--seed", "-2",
        ],
    ] {
        assert_user_error(&run(&args), &["must be a non-negative integer"]);
    }
    assert!(!d.exists());
    assert!(
        train_cmd(&d, &["--steps", "200", "--set", "run.eval_every=100"])
            .status()
            .unwrap()
            .success()
    );
    // A run whose config.toml is not valid TOML: one line, naming the file.
    std::fs::write(d.join("config.toml"), "[run\nalgo = \n\"x\"\n").unwrap();
    for args in [
        vec!["train", "--resume", ds, "--steps", "400"],
        vec!["eval", "--run", ds],
    ] {
        assert_user_error(&run(&args), &["config.toml", "not TOML"]);
    }
}

/// Wraps an offline learner and fails its `at`-th update, as a diverging loss does.
struct DivergeAt {
    inner: Box<dyn loop_rl::agents::OfflineLearner>,
    updates: usize,
    at: usize,
}

impl loop_rl::agents::Learner for DivergeAt {
    fn report_metrics(&self, out: &mut loop_rl::agents::MetricSink) {
        self.inner.report_metrics(out)
    }
    fn reset_metrics(&mut self) {
        self.inner.reset_metrics()
    }

    fn act_eval(&mut self, obs: &[f64], new: bool, action: &mut [f32]) -> loop_rl::Result<()> {
        self.inner.act_eval(obs, new, action)
    }

    fn save(&mut self, dir: &Path, with_buffer: bool) -> loop_rl::Result<()> {
        self.inner.save(dir, with_buffer)
    }

    fn load(&mut self, dir: &Path, with_buffer: bool) -> loop_rl::Result<()> {
        self.inner.load(dir, with_buffer)
    }
}

impl loop_rl::agents::OfflineLearner for DivergeAt {
    fn check_data(&self, data: &loop_rl::buffer::TransitionData) -> loop_rl::Result<()> {
        self.inner.check_data(data)
    }

    fn update(&mut self, data: &loop_rl::buffer::TransitionData) -> loop_rl::Result<()> {
        self.updates += 1;
        if self.updates == self.at {
            return Err(loop_rl::Error::Input("the test critic loss is NaN".into()));
        }
        self.inner.update(data)
    }
}

#[test]
fn a_training_error_keeps_the_last_good_checkpoint() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("pendulum-medium-v1.npz");
    write_dataset(&data, "Pendulum-v1", "medium", 2, 50);
    let config = ConfigBuilder::new()
        .set("run.algo=crr")
        .unwrap()
        .set(&format!("offline.dataset={}", data.display()))
        .unwrap()
        .set("run.steps=20")
        .unwrap()
        .set("run.checkpoint_every=5")
        .unwrap()
        .set("run.eval_every=1000")
        .unwrap()
        .set("crr.actor_hidden=[8]")
        .unwrap()
        .set("crr.critic_hidden=[8]")
        .unwrap()
        .build()
        .unwrap();
    let env = loop_rl::train::build_env(&config).unwrap();
    let mut agent = DivergeAt {
        inner: loop_rl::agents::build_offline(&config, env.as_ref()).unwrap(),
        updates: 0,
        at: 7,
    };
    let (transitions, refs) = loop_rl::train::load_dataset(&config).unwrap();
    let dir = tmp.path().join("run");
    let run = loop_rl::train::RunDir::create(&dir, &config, "test").unwrap();
    let stop = std::sync::atomic::AtomicBool::new(false);
    let err = loop_rl::train::train_offline(
        &config,
        &mut agent,
        &transitions,
        refs.as_ref(),
        &run,
        None,
        &stop,
    )
    .err()
    .unwrap()
    .to_string();
    assert!(
        err.starts_with("training stopped at step 7: the test critic loss is NaN")
            && err.contains("the last good checkpoint")
            && err.contains("step-000000005"),
        "{err}"
    );
    assert_eq!(latest_step(&dir), 5);
}
