//! Finite-difference gradient checks of the fused kernels (and the generic path).

use crate::common::*;
use candle_core::{Device, Tensor, Var};
use loop_nn::{Activation, EnsembleMlp, LogVarBounds, Mlp, TanhGaussian, gaussian_nll, init_rng};

/// Central differences of `loss` w.r.t. a few entries of `v`, against autograd.
fn fd_check(what: &str, loss: &dyn Fn() -> Tensor, v: &Var, entries: &[usize], h: f32, tol: f32) {
    let g = loss().backward().unwrap();
    let auto = flat(
        g.get(v.as_tensor())
            .unwrap_or_else(|| panic!("{what}: no gradient")),
    );
    let base = flat(v.as_tensor());
    for &i in entries {
        let eval = |delta: f32| {
            let mut p = base.clone();
            p[i] += delta;
            v.set(&Tensor::from_vec(p, v.shape(), &Device::Cpu).unwrap())
                .unwrap();
            loss().to_scalar::<f32>().unwrap() as f64
        };
        let num = ((eval(h) - eval(-h)) / (2.0 * h as f64)) as f32;
        v.set(&Tensor::from_vec(base.clone(), v.shape(), &Device::Cpu).unwrap())
            .unwrap();
        let err = (num - auto[i]).abs();
        assert!(
            err <= tol * (1.0 + num.abs()),
            "{what}[{i}]: finite difference {num}, autograd {}",
            auto[i]
        );
    }
}

fn both_paths(f: impl Fn()) {
    f();
    generic(&f);
}

#[test]
fn mlp_gradients_match_finite_differences() {
    for act in [Activation::Silu, Activation::Tanh, Activation::Identity] {
        both_paths(|| {
            let mut rng = init_rng(1);
            let net = Mlp::new(&[5, 24, 3], act, Activation::Tanh, &Device::Cpu, &mut rng).unwrap();
            let x = Var::from_tensor(&randn(&[40, 5], 2)).unwrap();
            let r = randn(&[40, 3], 3);
            let loss = || {
                (net.forward(x.as_tensor()).unwrap() * &r)
                    .unwrap()
                    .sum_all()
                    .unwrap()
            };
            fd_check(
                &format!("{act:?} w0"),
                &loss,
                &net.weights()[0],
                &[0, 7, 50, 119],
                1e-2,
                2e-2,
            );
            fd_check(
                &format!("{act:?} b1"),
                &loss,
                &net.biases()[1],
                &[0, 2],
                1e-2,
                2e-2,
            );
            fd_check(&format!("{act:?} x"), &loss, &x, &[0, 13, 199], 1e-2, 2e-2);
        });
    }
}

#[test]
fn ensemble_gradients_match_finite_differences() {
    both_paths(|| {
        let mut rng = init_rng(4);
        let net = EnsembleMlp::new(
            3,
            &[4, 20, 2],
            Activation::Silu,
            Activation::Identity,
            &Device::Cpu,
            &mut rng,
        )
        .unwrap();
        let x = Var::from_tensor(&randn(&[30, 4], 5)).unwrap(); // shared input
        let r = randn(&[3, 30, 2], 6);
        let loss = || {
            (net.forward(x.as_tensor()).unwrap() * &r)
                .unwrap()
                .sum_all()
                .unwrap()
        };
        fd_check(
            "ens w0",
            &loss,
            &net.weights()[0],
            &[0, 81, 239],
            1e-2,
            2e-2,
        );
        fd_check(
            "ens w1",
            &loss,
            &net.weights()[1],
            &[1, 60, 119],
            1e-2,
            2e-2,
        );
        fd_check("ens x", &loss, &x, &[0, 57, 119], 1e-2, 2e-2);
    });
}

#[test]
fn nll_gradients_match_finite_differences() {
    both_paths(|| {
        let bounds = LogVarBounds::new(3, -2.0, 0.5, true, &Device::Cpu).unwrap();
        let out = Var::from_tensor(&randn(&[2, 10, 6], 7)).unwrap();
        let y = randn(&[2, 10, 3], 8);
        let loss = || gaussian_nll(out.as_tensor(), &y, &bounds).unwrap();
        fd_check("nll out", &loss, &out, &[0, 4, 5, 63, 119], 1e-2, 2e-2);
        fd_check(
            "nll bounds",
            &loss,
            bounds.var(),
            &[0, 1, 2, 3, 4, 5],
            1e-2,
            2e-2,
        );
    });
}

#[test]
fn actor_gradients_match_finite_differences() {
    both_paths(|| {
        let mut rng = init_rng(9);
        let actor = TanhGaussian::new(4, &[16], &[-1.0, -1.0], &[1.0, 1.0], &Device::Cpu, &mut rng)
            .unwrap();
        let obs = randn(&[12, 4], 10);
        let eps = randn(&[12, 2], 11);
        let loss = || {
            let s = actor.sample(&obs, &eps).unwrap();
            (s.log_prob.sum_all().unwrap() * 0.1 + s.action.sqr().unwrap().sum_all().unwrap())
                .unwrap()
        };
        fd_check(
            "actor w0",
            &loss,
            &actor.net().weights()[0],
            &[0, 17, 63],
            1e-2,
            2e-2,
        );
        fd_check(
            "actor w1",
            &loss,
            &actor.net().weights()[1],
            &[0, 1, 2, 3, 40, 63],
            1e-2,
            2e-2,
        );
    });
}
