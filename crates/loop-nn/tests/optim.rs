//! Adam (against a direct f64 implementation), weight-decay groups, polyak targets.

mod common;
use candle_core::{Device, Tensor, Var};
use common::*;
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
