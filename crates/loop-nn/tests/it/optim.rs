//! Adam (against a direct f64 implementation), weight-decay groups, polyak targets.

use crate::common::*;
use candle_core::{Device, Tensor, Var};
use loop_nn::{Adam, AdamConfig, ParamGroup, TwinQ, init_rng};

/// Direct Adam in f64 (PyTorch's formulas).
struct RefAdam {
    m: Vec<f64>,
    v: Vec<f64>,
    t: i32,
}
impl RefAdam {
    fn step(&mut self, p: &mut [f64], g: &[f64], c: &AdamConfig, wd: f64) {
        self.t += 1;
        for i in 0..p.len() {
            let (gi, dec) = if c.decoupled {
                (g[i], wd)
            } else {
                (g[i] + wd * p[i], 0.0)
            };
            self.m[i] = c.beta1 * self.m[i] + (1.0 - c.beta1) * gi;
            self.v[i] = c.beta2 * self.v[i] + (1.0 - c.beta2) * gi * gi;
            let mh = self.m[i] / (1.0 - c.beta1.powi(self.t));
            let vh = self.v[i] / (1.0 - c.beta2.powi(self.t));
            p[i] = p[i] * (1.0 - c.lr * dec) - c.lr * mh / (vh.sqrt() + c.eps);
        }
    }
}

fn adam_matches_reference(decoupled: bool) {
    let cfg = AdamConfig {
        lr: 0.05,
        decoupled,
        ..AdamConfig::default()
    };
    // 70_000 entries: the fused path splits it across threads.
    let n = 70_000;
    let init = flat(&randn(&[n], 1));
    let target = flat(&randn(&[n], 2));
    for generic_path in [false, true] {
        let prev = loop_nn::force_generic(generic_path);
        let a =
            Var::from_tensor(&Tensor::from_vec(init.clone(), n, &Device::Cpu).unwrap()).unwrap();
        let b =
            Var::from_tensor(&Tensor::from_vec(init.clone(), n, &Device::Cpu).unwrap()).unwrap();
        let mut opt = Adam::new(
            vec![
                ParamGroup::new(vec![a.clone()], 0.1),
                ParamGroup::new(vec![b.clone()], 0.0),
            ],
            cfg,
        )
        .unwrap();
        let y = Tensor::from_vec(target.clone(), n, &Device::Cpu).unwrap();
        let mut pa: Vec<f64> = init.iter().map(|&v| v as f64).collect();
        let mut pb = pa.clone();
        let (mut ra, mut rb) = (
            RefAdam {
                m: vec![0.0; n],
                v: vec![0.0; n],
                t: 0,
            },
            RefAdam {
                m: vec![0.0; n],
                v: vec![0.0; n],
                t: 0,
            },
        );
        for _ in 0..5 {
            // loss = sum((a - y)^2) + sum((b - y)^2): gradient 2 (p - y).
            let loss = ((a.as_tensor() - &y)
                .unwrap()
                .sqr()
                .unwrap()
                .sum_all()
                .unwrap()
                + (b.as_tensor() - &y)
                    .unwrap()
                    .sqr()
                    .unwrap()
                    .sum_all()
                    .unwrap())
            .unwrap();
            let ga: Vec<f64> = pa
                .iter()
                .zip(&target)
                .map(|(p, y)| 2.0 * (p - *y as f64))
                .collect();
            let gb: Vec<f64> = pb
                .iter()
                .zip(&target)
                .map(|(p, y)| 2.0 * (p - *y as f64))
                .collect();
            opt.backward_step(&loss).unwrap();
            ra.step(&mut pa, &ga, &cfg, 0.1);
            rb.step(&mut pb, &gb, &cfg, 0.0);
        }
        let fa: Vec<f32> = pa.iter().map(|&v| v as f32).collect();
        let fb: Vec<f32> = pb.iter().map(|&v| v as f32).collect();
        assert_close("decayed group", &flat(a.as_tensor()), &fa, 1e-5, 1e-5);
        assert_close("undecayed group", &flat(b.as_tensor()), &fb, 1e-5, 1e-5);
        // The groups really differ.
        let diff: f32 = flat(a.as_tensor())
            .iter()
            .zip(flat(b.as_tensor()))
            .map(|(x, y)| (x - y).abs())
            .sum();
        assert!(diff > 1e-2 * n as f32 * 1e-3, "weight decay had no effect");
        loop_nn::force_generic(prev);
    }
}

#[test]
fn adam_with_l2_decay_groups_matches_reference() {
    adam_matches_reference(false);
}

#[test]
fn adamw_decoupled_decay_matches_reference() {
    adam_matches_reference(true);
}

#[test]
fn decay_applies_only_to_its_group_and_ungraded_vars_stay() {
    let cfg = AdamConfig::with_lr(0.1);
    let w =
        Var::from_tensor(&Tensor::from_vec(vec![1.0f32, -2.0], 2, &Device::Cpu).unwrap()).unwrap();
    let b =
        Var::from_tensor(&Tensor::from_vec(vec![1.0f32, -2.0], 2, &Device::Cpu).unwrap()).unwrap();
    let untouched =
        Var::from_tensor(&Tensor::from_vec(vec![3.0f32], 1, &Device::Cpu).unwrap()).unwrap();
    let mut opt = Adam::new(
        vec![
            ParamGroup::new(vec![w.clone()], 0.5),
            ParamGroup::new(vec![b.clone(), untouched.clone()], 0.0),
        ],
        cfg,
    )
    .unwrap();
    // Zero loss gradient: only decay can move `w`; `b` sees zero gradient and stays.
    // (Written as s - s: candle prunes a multiplication by 0 from the graph.)
    let s = |v: &Var| v.as_tensor().sum_all().unwrap();
    let loss = ((s(&w) - s(&w)).unwrap() + (s(&b) - s(&b)).unwrap()).unwrap();
    opt.backward_step(&loss).unwrap();
    let wv = flat(w.as_tensor());
    // First Adam step moves each decayed entry by lr against the sign of p.
    assert!(
        (wv[0] - 0.9).abs() < 1e-5 && (wv[1] + 1.9).abs() < 1e-5,
        "{wv:?}"
    );
    assert_eq!(flat(b.as_tensor()), vec![1.0, -2.0]);
    assert_eq!(flat(untouched.as_tensor()), vec![3.0]);
    assert!(
        Adam::new(
            vec![
                ParamGroup::new(vec![w.clone()], 0.0),
                ParamGroup::new(vec![w], 0.1)
            ],
            cfg
        )
        .is_err()
    );
}

#[test]
fn polyak_averages_targets_on_both_paths() {
    for generic_path in [false, true] {
        let prev = loop_nn::force_generic(generic_path);
        let mut rng = init_rng(1);
        let q = TwinQ::new(5, &[8], &Device::Cpu, &mut rng).unwrap();
        let t0: Vec<Vec<f32>> = q
            .target_net()
            .params()
            .vars()
            .iter()
            .map(|v| flat(v.as_tensor()))
            .collect();
        // Targets start as copies of the critics.
        for (t, s) in t0.iter().zip(q.q_net().params().vars()) {
            assert_eq!(t, &flat(s.as_tensor()));
        }
        // Move the critics, then average.
        for v in q.q_net().params().vars() {
            v.set(&(v.as_tensor() + 1.0).unwrap()).unwrap();
        }
        q.update_target(0.005).unwrap();
        for (t, (before, s)) in q
            .target_net()
            .params()
            .vars()
            .iter()
            .zip(t0.iter().zip(q.q_net().params().vars()))
        {
            let expect: Vec<f32> = before
                .iter()
                .zip(flat(s.as_tensor()))
                .map(|(b, s)| 0.995 * b + 0.005 * s)
                .collect();
            assert_close("polyak", &flat(t.as_tensor()), &expect, 1e-6, 1e-6);
        }
        loop_nn::force_generic(prev);
    }
}

#[test]
fn clip_grad_norm_scales_to_the_joint_norm_like_pytorch() {
    let dev = Device::Cpu;
    let a = Var::from_tensor(&Tensor::new(&[1.0f32, -2.0, 3.0], &dev).unwrap()).unwrap();
    let b = Var::from_tensor(&Tensor::new(&[[0.5f32, 4.0]], &dev).unwrap()).unwrap();
    let untouched = Var::from_tensor(&Tensor::new(&[7.0f32], &dev).unwrap()).unwrap();
    // loss = Σ a² + Σ 3 b + 2 u: gradients 2a, 3, 2.
    let loss = |clip: f64| {
        let l = ((a.as_tensor().sqr().unwrap().sum_all().unwrap()
            + (b.as_tensor() * 3.0).unwrap().sum_all().unwrap())
        .unwrap()
            + (untouched.as_tensor() * 2.0).unwrap().sum_all().unwrap())
        .unwrap();
        let mut grads = l.backward().unwrap();
        let vars = [a.clone(), b.clone()];
        let norm = loop_nn::clip_grad_norm(&mut grads, &vars, clip).unwrap();
        let ga = flat(grads.get(a.as_tensor()).unwrap());
        let gb = flat(grads.get(b.as_tensor()).unwrap());
        let gu = flat(grads.get(untouched.as_tensor()).unwrap());
        (norm, ga, gb, gu)
    };
    // Joint norm over a and b only: sqrt(4 + 16 + 36 + 9 + 9) = sqrt(74).
    let expected = 74f64.sqrt();
    let (norm, ga, gb, gu) = loss(100.0);
    assert!((norm - expected).abs() < 1e-5, "{norm}");
    assert_eq!(
        ga,
        vec![2.0, -4.0, 6.0],
        "a norm below the limit leaves gradients alone"
    );
    assert_eq!(gb, vec![3.0, 3.0]);
    let (norm, ga, gb, gu2) = loss(2.0);
    assert!((norm - expected).abs() < 1e-5);
    let f = 2.0 / (expected + 1e-6);
    for (g, raw) in ga.iter().zip([2.0, -4.0, 6.0]) {
        assert!((*g as f64 - raw * f).abs() < 1e-6, "{g} vs {}", raw * f);
    }
    for g in &gb {
        assert!((*g as f64 - 3.0 * f).abs() < 1e-6);
    }
    let clipped: f64 = ga.iter().chain(&gb).map(|g| (*g as f64).powi(2)).sum();
    assert!(
        (clipped.sqrt() - 2.0).abs() < 1e-5,
        "clipped norm {}",
        clipped.sqrt()
    );
    // A variable outside the list keeps its gradient.
    assert_eq!(gu, vec![2.0]);
    assert_eq!(gu2, vec![2.0]);
    let mut grads = a.as_tensor().sum_all().unwrap().backward().unwrap();
    assert!(loop_nn::clip_grad_norm(&mut grads, std::slice::from_ref(&a), 0.0).is_err());
}
