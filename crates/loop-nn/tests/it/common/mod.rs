// Shared helpers for the integration tests (included with `mod common;`).
#![allow(dead_code)]

use candle_core::{Device, Tensor};
use loop_nn::init_rng;
use rand::Rng;

pub fn randn(shape: &[usize], seed: u64) -> Tensor {
    let mut rng = init_rng(seed);
    let n: usize = shape.iter().product();
    let v: Vec<f32> = (0..n)
        .map(|_| rand_distr::Distribution::<f32>::sample(&rand_distr::StandardNormal, &mut rng))
        .collect();
    Tensor::from_vec(v, shape, &Device::Cpu).unwrap()
}

pub fn uniform(shape: &[usize], lo: f32, hi: f32, seed: u64) -> Tensor {
    let mut rng = init_rng(seed);
    let n: usize = shape.iter().product();
    let v: Vec<f32> = (0..n).map(|_| rng.random_range(lo..hi)).collect();
    Tensor::from_vec(v, shape, &Device::Cpu).unwrap()
}

pub fn flat(t: &Tensor) -> Vec<f32> {
    t.flatten_all().unwrap().to_vec1::<f32>().unwrap()
}

/// Asserts `|a - b| <= atol + rtol * max|b|` elementwise.
pub fn assert_close(what: &str, a: &[f32], b: &[f32], atol: f32, rtol: f32) {
    assert_eq!(a.len(), b.len(), "{what}: lengths differ");
    let scale = b.iter().fold(0f32, |m, v| m.max(v.abs()));
    let tol = atol + rtol * scale;
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        assert!(
            (x - y).abs() <= tol,
            "{what}[{i}]: {x} vs {y} (tolerance {tol}, scale {scale})"
        );
    }
}

/// Runs `f` with the generic path forced on this thread, restoring the previous setting.
pub fn generic<R>(f: impl FnOnce() -> R) -> R {
    let prev = loop_nn::force_generic(true);
    let r = f();
    loop_nn::force_generic(prev);
    r
}
