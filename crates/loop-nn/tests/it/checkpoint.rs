//! safetensors round trips and clear mismatch errors.

use crate::common::*;
use candle_core::Device;
use loop_nn::{
    Activation, EnsembleMlp, Error, LogVarBounds, Mlp, Params, TanhGaussian, TwinQ, init_rng,
};

fn tmp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("loop-nn-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn snapshot(p: &Params) -> Vec<Vec<f32>> {
    p.vars().iter().map(|v| flat(v.as_tensor())).collect()
}

#[test]
fn every_network_round_trips() {
    let dev = Device::Cpu;
    let mut rng = init_rng(1);
    let mut all = Params::new();
    let mlp = Mlp::new(
        &[3, 8, 2],
        Activation::Relu,
        Activation::Identity,
        &dev,
        &mut rng,
    )
    .unwrap();
    let ens = EnsembleMlp::new(
        5,
        &[4, 6, 6, 4],
        Activation::Silu,
        Activation::Identity,
        &dev,
        &mut rng,
    )
    .unwrap();
    let actor = TanhGaussian::new(3, &[8, 8], &[-1.0], &[1.0], &dev, &mut rng).unwrap();
    let q = TwinQ::new(4, &[8], &dev, &mut rng).unwrap();
    let bounds = LogVarBounds::new(2, -10.0, 0.5, true, &dev).unwrap();
    all.extend_prefixed("mlp", &mlp.params());
    all.extend_prefixed("ensemble", &ens.params());
    all.extend_prefixed("ensemble", &bounds.params());
    all.extend_prefixed("actor", &actor.params());
    all.extend_prefixed("critic", &q.params());
    assert!(all.get("critic.target.l1.weight").is_some());
    assert_eq!(all.get("ensemble.l0.weight").unwrap().dims(), &[5, 4, 6]);
    let path = tmp("all.safetensors");
    all.save(&path).unwrap();
    let saved = snapshot(&all);
    // Scramble, then load back.
    for v in all.vars() {
        v.set(&v.as_tensor().affine(3.0, 1.0).unwrap()).unwrap();
    }
    assert_ne!(snapshot(&all), saved);
    all.load(&path).unwrap();
    assert_eq!(snapshot(&all), saved);
}

#[test]
fn mismatches_name_the_tensor() {
    let dev = Device::Cpu;
    let mut rng = init_rng(2);
    let small = Mlp::new(
        &[3, 8, 2],
        Activation::Relu,
        Activation::Identity,
        &dev,
        &mut rng,
    )
    .unwrap();
    let wide = Mlp::new(
        &[3, 9, 2],
        Activation::Relu,
        Activation::Identity,
        &dev,
        &mut rng,
    )
    .unwrap();
    let deep = Mlp::new(
        &[3, 8, 2, 2],
        Activation::Relu,
        Activation::Identity,
        &dev,
        &mut rng,
    )
    .unwrap();
    let path = tmp("small.safetensors");
    small.params().save(&path).unwrap();
    let before = snapshot(&wide.params());

    match wide.params().load(&path).unwrap_err() {
        Error::ShapeMismatch {
            name,
            expected,
            found,
            ..
        } => {
            assert_eq!(name, "l0.weight");
            assert_eq!(expected, vec![3, 9]);
            assert_eq!(found, vec![3, 8]);
        }
        e => panic!("wrong error: {e}"),
    }
    // Nothing was changed by the failed load.
    assert_eq!(snapshot(&wide.params()), before);

    let e = deep.params().load(&path).unwrap_err();
    assert!(
        matches!(&e, Error::MissingTensor { name, .. } if name == "l2.weight"),
        "{e}"
    );
    assert!(e.to_string().contains("is missing"), "{e}");

    let deep_path = tmp("deep.safetensors");
    deep.params().save(&deep_path).unwrap();
    let e = small.params().load(&deep_path).unwrap_err();
    assert!(
        matches!(&e, Error::UnexpectedTensor { name, .. } if name == "l2.bias"),
        "{e}"
    );
    assert!(e.to_string().contains("`l2.bias`"), "{e}");

    let prefixed = small.params().prefixed("actor");
    let e = prefixed.load(&path).unwrap_err().to_string();
    assert!(
        e.contains("`actor.l0.weight`") && e.contains("l0.weight"),
        "{e}"
    );
}

#[test]
fn copy_from_copies_values_and_checks_shapes() {
    let dev = Device::Cpu;
    let mut rng = init_rng(3);
    let a = EnsembleMlp::new(
        2,
        &[3, 4, 1],
        Activation::Relu,
        Activation::Identity,
        &dev,
        &mut rng,
    )
    .unwrap();
    let b = EnsembleMlp::new(
        2,
        &[3, 4, 1],
        Activation::Relu,
        Activation::Identity,
        &dev,
        &mut rng,
    )
    .unwrap();
    b.params().copy_from(&a.params()).unwrap();
    assert_eq!(snapshot(&a.params()), snapshot(&b.params()));
    let c = EnsembleMlp::new(
        3,
        &[3, 4, 1],
        Activation::Relu,
        Activation::Identity,
        &dev,
        &mut rng,
    )
    .unwrap();
    assert!(c.params().copy_from(&a.params()).is_err());
}

#[test]
fn unreadable_and_unwritable_files_are_named() {
    let dev = Device::Cpu;
    let mut rng = init_rng(4);
    let mlp = Mlp::new(
        &[3, 8, 2],
        Activation::Relu,
        Activation::Identity,
        &dev,
        &mut rng,
    )
    .unwrap();
    let params = mlp.params();
    let mut adam = loop_nn::Adam::plain(params.vars(), loop_nn::AdamConfig::default()).unwrap();
    // A missing file (it used to be "network: No such file or directory").
    let missing = tmp("missing.safetensors");
    for e in [
        params.load(&missing).unwrap_err().to_string(),
        adam.load(&missing).unwrap_err().to_string(),
    ] {
        assert!(
            e.contains(&format!("checkpoint {}: cannot read it", missing.display()))
                && e.contains("No such file"),
            "{e}"
        );
    }
    // A truncated one (it used to be "incomplete metadata, file not fully covered").
    let path = tmp("truncated.safetensors");
    params.save(&path).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    for cut in [0, 5, 9, bytes.len() / 2, bytes.len() - 1] {
        std::fs::write(&path, &bytes[..cut]).unwrap();
        let e = params.load(&path).unwrap_err().to_string();
        assert!(
            e.contains(&path.display().to_string()) && !e.contains('\n'),
            "cut {cut}: {e}"
        );
    }
    // Writing into a directory that does not exist names the file.
    let nowhere = tmp("no-such-dir").join("w.safetensors");
    let e = params.save(&nowhere).unwrap_err().to_string();
    assert!(
        e.contains(&format!(
            "checkpoint {}: cannot write it",
            nowhere.display()
        )),
        "{e}"
    );
    let e = adam.save(&nowhere).unwrap_err().to_string();
    assert!(e.contains("cannot write it"), "{e}");
}
