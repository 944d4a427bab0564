//! The run lifecycle through the `loop-rl` binary: the offline planner preset whichever way a
//! run is described (issue 20's first item).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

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
            r.planner_preset.as_deref(),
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
    assert_eq!(r.planner_preset, None);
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
