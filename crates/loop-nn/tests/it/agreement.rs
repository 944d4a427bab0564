//! The fused CPU kernels agree with candle's generic ops in values and gradients.

use crate::common::*;
use candle_core::{Device, Tensor, Var};
use loop_nn::{Activation, EnsembleMlp, Mlp, TanhGaussian, TwinQ, init_rng};

const ACTS: [Activation; 4] = [
    Activation::Identity,
    Activation::Relu,
    Activation::Silu,
    Activation::Tanh,
];

/// Value and gradients (w.r.t. `x` and every parameter) of `sum(f(x) * r)`.
fn value_and_grads(
    f: &dyn Fn(&Tensor) -> Tensor,
    x: &Var,
    params: &[Var],
    r: &Tensor,
) -> (Vec<f32>, Vec<Vec<f32>>) {
    let y = f(x.as_tensor());
    let loss = (&y * r).unwrap().sum_all().unwrap();
    let grads = loss.backward().unwrap();
    let mut gs = vec![flat(grads.get(x.as_tensor()).expect("grad of x"))];
    for p in params {
        gs.push(flat(grads.get(p.as_tensor()).expect("grad of a parameter")));
    }
    (flat(&y), gs)
}

fn check_agreement(what: &str, f: &dyn Fn(&Tensor) -> Tensor, x: &Var, params: &[Var], r: &Tensor) {
    let (yf, gf) = value_and_grads(f, x, params, r);
    let (yg, gg) = generic(|| value_and_grads(f, x, params, r));
    assert_close(&format!("{what} value"), &yf, &yg, 1e-5, 1e-5);
    for (i, (a, b)) in gf.iter().zip(&gg).enumerate() {
        assert_close(&format!("{what} grad #{i}"), a, b, 1e-5, 1e-4);
    }
}

#[test]
fn mlp_fused_matches_generic_for_every_activation() {
    for (i, act) in ACTS.into_iter().enumerate() {
        let mut rng = init_rng(10 + i as u64);
        let net = Mlp::new(&[7, 33, 20, 5], act, act, &Device::Cpu, &mut rng).unwrap();
        // 300 rows: large enough that the rows are split across threads.
        let x = Var::from_tensor(&randn(&[300, 7], 1)).unwrap();
        let r = randn(&[300, 5], 2);
        let f = |x: &Tensor| net.forward(x).unwrap();
        check_agreement(&format!("mlp {act:?}"), &f, &x, &net.params().vars(), &r);
    }
}

#[test]
fn ensemble_fused_matches_generic_per_member_and_shared_input() {
    for (i, act) in ACTS.into_iter().enumerate() {
        let mut rng = init_rng(20 + i as u64);
        let net = EnsembleMlp::new(
            3,
            &[6, 40, 24, 4],
            act,
            Activation::Identity,
            &Device::Cpu,
            &mut rng,
        )
        .unwrap();
        let params = net.params().vars();
        let x = Var::from_tensor(&randn(&[3, 130, 6], 3)).unwrap();
        let r = randn(&[3, 130, 4], 4);
        let f = |x: &Tensor| net.forward(x).unwrap();
        check_agreement(&format!("ensemble {act:?}"), &f, &x, &params, &r);
        let xs = Var::from_tensor(&randn(&[130, 6], 5)).unwrap();
        check_agreement(&format!("ensemble shared {act:?}"), &f, &xs, &params, &r);
    }
}

#[test]
fn ensemble_member_e_computes_slice_e() {
    let mut rng = init_rng(3);
    let net = EnsembleMlp::new(
        4,
        &[5, 16, 3],
        Activation::Silu,
        Activation::Tanh,
        &Device::Cpu,
        &mut rng,
    )
    .unwrap();
    let x = randn(&[4, 9, 5], 6);
    let y = net.forward(&x).unwrap();
    for e in 0..4 {
        // Member e alone, computed by hand with candle's matmul.
        let mut h = x.get(e).unwrap();
        for l in 0..2 {
            let w = net.weights()[l].get(e).unwrap();
            let b = net.biases()[l].get(e).unwrap();
            h = h.matmul(&w).unwrap().broadcast_add(&b).unwrap();
            h = if l == 0 {
                h.silu().unwrap()
            } else {
                h.tanh().unwrap()
            };
        }
        assert_close(
            &format!("member {e}"),
            &flat(&y.get(e).unwrap()),
            &flat(&h),
            1e-5,
            1e-5,
        );
    }
}

#[test]
fn detached_forward_gives_input_gradients_only_and_the_same_values() {
    let mut rng = init_rng(4);
    let net = Mlp::new(
        &[4, 32, 2],
        Activation::Relu,
        Activation::Identity,
        &Device::Cpu,
        &mut rng,
    )
    .unwrap();
    let x = Var::from_tensor(&randn(&[200, 4], 7)).unwrap();
    let r = randn(&[200, 2], 8);
    for generic_path in [false, true] {
        let prev = loop_nn::force_generic(generic_path);
        let y1 = net.forward(x.as_tensor()).unwrap();
        let y2 = net.forward_detached(x.as_tensor()).unwrap();
        assert_close("detached value", &flat(&y2), &flat(&y1), 0.0, 0.0);
        let g1 = (&y1 * &r).unwrap().sum_all().unwrap().backward().unwrap();
        let g2 = (&y2 * &r).unwrap().sum_all().unwrap().backward().unwrap();
        assert_close(
            "detached input grad",
            &flat(g2.get(x.as_tensor()).unwrap()),
            &flat(g1.get(x.as_tensor()).unwrap()),
            1e-6,
            1e-6,
        );
        for p in net.params().vars() {
            assert!(g1.get(p.as_tensor()).is_some());
            assert!(
                g2.get(p.as_tensor()).is_none(),
                "a detached parameter got a gradient"
            );
        }
        loop_nn::force_generic(prev);
    }
}

#[test]
fn tanh_gaussian_head_fused_matches_generic() {
    let mut rng = init_rng(5);
    let actor = TanhGaussian::new(
        9,
        &[64, 64],
        &[-1.0, -2.0, 0.0],
        &[1.0, 2.0, 3.0],
        &Device::Cpu,
        &mut rng,
    )
    .unwrap();
    let obs = Var::from_tensor(&randn(&[150, 9], 9)).unwrap();
    let eps = randn(&[150, 3], 10);
    let ra = randn(&[150, 3], 11);
    let rl = randn(&[150], 12);
    let run = || {
        let s = actor.sample(obs.as_tensor(), &eps).unwrap();
        let loss = ((&s.action * &ra).unwrap().sum_all().unwrap()
            + (&s.log_prob * &rl).unwrap().sum_all().unwrap())
        .unwrap();
        let g = loss.backward().unwrap();
        let mut gs = vec![flat(g.get(obs.as_tensor()).unwrap())];
        for p in actor.params().vars() {
            gs.push(flat(g.get(p.as_tensor()).unwrap()));
        }
        (flat(&s.action), flat(&s.log_prob), gs)
    };
    let (af, lf, gf) = run();
    let (ag, lg, gg) = generic(run);
    assert_close("action", &af, &ag, 1e-5, 1e-5);
    assert_close("log_prob", &lf, &lg, 1e-4, 1e-5);
    for (i, (a, b)) in gf.iter().zip(&gg).enumerate() {
        assert_close(&format!("actor grad #{i}"), a, b, 1e-4, 1e-4);
    }
}

#[test]
fn twin_q_fused_matches_generic() {
    let mut rng = init_rng(6);
    let q = TwinQ::new(11, &[48, 48], &Device::Cpu, &mut rng).unwrap();
    let x = Var::from_tensor(&randn(&[256, 11], 13)).unwrap();
    let r = randn(&[2, 256], 14);
    let f = |x: &Tensor| q.forward(x).unwrap();
    check_agreement("twin q", &f, &x, &q.trainable().vars(), &r);
}
