//! The actor head, the log-variance bounds and the Gaussian NLL against direct computations.

use crate::common::*;
use candle_core::{Device, Tensor};
use loop_nn::{LogVarBounds, TanhGaussian, gaussian_nll, init_rng};

fn softplus(x: f64) -> f64 {
    x.max(0.0) + (-x.abs()).exp().ln_1p()
}

#[test]
fn tanh_log_prob_matches_direct_computation() {
    let low = [-2.0f32, 0.0];
    let high = [2.0f32, 1.0];
    let mut rng = init_rng(1);
    let actor = TanhGaussian::new(3, &[32], &low, &high, &Device::Cpu, &mut rng).unwrap();
    let obs = randn(&[64, 3], 2);
    let eps = randn(&[64, 2], 3);
    for generic_path in [false, true] {
        let prev = loop_nn::force_generic(generic_path);
        let s = actor.sample(&obs, &eps).unwrap();
        let (mean, ls) = actor.mean_log_std(&obs).unwrap();
        let (mean, ls, e) = (flat(&mean), flat(&ls), flat(&eps));
        let (lp, act, unit) = (flat(&s.log_prob), flat(&s.action), flat(&s.unit_action));
        #[allow(clippy::needless_range_loop)]
        for r in 0..64 {
            let mut direct = 0f64;
            for j in 0..2 {
                let i = r * 2 + j;
                let (mu, sd) = (mean[i] as f64, (ls[i] as f64).exp());
                let u = mu + sd * e[i] as f64;
                // log N(u; mu, sd) - log(1 - tanh(u)^2), straight from the definitions.
                let z = (u - mu) / sd;
                direct += -0.5 * z * z - sd.ln() - 0.5 * (2.0 * std::f64::consts::PI).ln();
                direct -= (1.0 - u.tanh().powi(2)).ln();
                assert!((unit[i] as f64 - u.tanh()).abs() < 1e-5);
                let scaled =
                    u.tanh() * 0.5 * (high[j] - low[j]) as f64 + 0.5 * (high[j] + low[j]) as f64;
                assert!((act[i] as f64 - scaled).abs() < 1e-5, "scaled action");
                assert!(act[i] >= low[j] && act[i] <= high[j]);
            }
            assert!(
                (lp[r] as f64 - direct).abs() < 1e-3 * (1.0 + direct.abs()),
                "row {r}: log-prob {} vs direct {direct} (generic: {generic_path})",
                lp[r]
            );
        }
        loop_nn::force_generic(prev);
    }
}

#[test]
fn tanh_log_prob_stays_finite_where_the_naive_formula_fails() {
    // |u| = 30: 1 - tanh(u)^2 is 0 in f32, the exact form is not.
    let mut rng = init_rng(2);
    let actor = TanhGaussian::new(1, &[4], &[-1.0], &[1.0], &Device::Cpu, &mut rng).unwrap();
    let out = Tensor::from_vec(vec![30.0f32, -20.0, -30.0, -20.0], (2, 2), &Device::Cpu).unwrap();
    let eps = Tensor::zeros((2, 1), candle_core::DType::F32, &Device::Cpu).unwrap();
    for generic_path in [false, true] {
        let prev = loop_nn::force_generic(generic_path);
        let lp = flat(&actor.head(&out, &eps).unwrap().log_prob);
        // log N(mu; mu, e^-20) + 2 (|u| - log 2 + softplus(-2|u|))
        let expect = 20.0 - 0.5 * (2.0 * std::f64::consts::PI).ln()
            + 2.0 * (30.0 - std::f64::consts::LN_2 + softplus(-60.0));
        for v in lp {
            assert!(((v as f64) - expect).abs() < 1e-3, "{v} vs {expect}");
        }
        loop_nn::force_generic(prev);
    }
}

#[test]
fn log_std_is_clamped_and_deterministic_action_is_tanh_mean() {
    let mut rng = init_rng(3);
    let actor = TanhGaussian::new(1, &[4], &[0.0], &[4.0], &Device::Cpu, &mut rng).unwrap();
    // Raw log-std 5 -> 2, -40 -> -20.
    let out = Tensor::from_vec(vec![0.3f32, 5.0, 0.3, -40.0], (2, 2), &Device::Cpu).unwrap();
    let eps = Tensor::from_vec(vec![1.0f32, 1.0], (2, 1), &Device::Cpu).unwrap();
    for generic_path in [false, true] {
        let prev = loop_nn::force_generic(generic_path);
        let unit = flat(&actor.head(&out, &eps).unwrap().unit_action);
        assert!((unit[0] as f64 - (0.3 + 2f64.exp()).tanh()).abs() < 1e-5);
        assert!((unit[1] as f64 - (0.3 + (-20f64).exp()).tanh()).abs() < 1e-6);
        loop_nn::force_generic(prev);
    }
    let obs = randn(&[5, 1], 4);
    let det = flat(&actor.deterministic(&obs).unwrap());
    let (mean, _) = actor.mean_log_std(&obs).unwrap();
    for (d, m) in det.iter().zip(flat(&mean)) {
        assert!((d - (m.tanh() * 2.0 + 2.0)).abs() < 1e-6);
    }
}

#[test]
fn double_softplus_bounds_and_nll_match_direct_computation() {
    let (lo, hi) = (-10.0f64, 0.5f64);
    let bounds = LogVarBounds::fixed_default(2, &Device::Cpu).unwrap();
    let out = (randn(&[3, 7, 4], 5) * 6.0).unwrap();
    let y = randn(&[3, 7, 2], 6);
    let o = flat(&out);
    let t = flat(&y);
    let mut direct = 0f64;
    let mut lvs = Vec::new();
    for e in 0..3 {
        let mut member = 0f64;
        for r in 0..7 {
            for j in 0..2 {
                let base = (e * 7 + r) * 4;
                let mu = o[base + j] as f64;
                let raw = o[base + 2 + j] as f64;
                let lv = hi - softplus(hi - raw);
                let lv = lo + softplus(lv - lo);
                // The rule is soft at the top: min + softplus(max - min) exceeds max by ~e^-(max-min).
                assert!(lv > lo && lv < hi + 1e-4);
                lvs.push(lv as f32);
                let d = mu - t[(e * 7 + r) * 2 + j] as f64;
                member += d * d * (-lv).exp() + lv;
            }
        }
        direct += member / 14.0;
    }
    let applied = flat(&bounds.apply(&out.narrow(2, 2, 2).unwrap()).unwrap());
    assert_close("bounded logvar", &applied, &lvs, 1e-5, 1e-6);
    let mut raw: Vec<f32> = flat(&out.narrow(2, 2, 2).unwrap().contiguous().unwrap());
    bounds.apply_slice(&mut raw).unwrap();
    assert_close("bounded logvar (slice)", &raw, &lvs, 1e-5, 1e-6);
    // On whole output rows: means untouched, log-variances bounded.
    let mut rows = o.clone();
    bounds.apply_to_outputs(&mut rows).unwrap();
    for (r, (got, orig)) in rows.chunks_exact(4).zip(o.chunks_exact(4)).enumerate() {
        assert_eq!(&got[..2], &orig[..2], "means changed");
        assert_close(
            "bounded logvar (rows)",
            &got[2..],
            &lvs[r * 2..r * 2 + 2],
            1e-5,
            1e-6,
        );
    }
    assert!(bounds.apply_to_outputs(&mut rows[..3]).is_err());
    assert!(bounds.apply_slice(&mut raw[..3]).is_err());
    // The slice and whole-row forms are one rule: the same bits.
    for (r, (got, bounded)) in rows.chunks_exact(4).zip(raw.chunks_exact(2)).enumerate() {
        assert_eq!(got[2].to_bits(), bounded[0].to_bits(), "row {r}");
        assert_eq!(got[3].to_bits(), bounded[1].to_bits(), "row {r}");
    }
    for generic_path in [false, true] {
        let prev = loop_nn::force_generic(generic_path);
        let nll = gaussian_nll(&out, &y, &bounds)
            .unwrap()
            .to_scalar::<f32>()
            .unwrap() as f64;
        assert!(
            (nll - direct).abs() < 1e-4 * (1.0 + direct.abs()),
            "nll {nll} vs {direct}"
        );
        loop_nn::force_generic(prev);
    }
}

#[test]
fn nll_fused_matches_generic_with_learnable_bounds_and_shared_targets() {
    let bounds = LogVarBounds::new(5, -3.0, 1.0, true, &Device::Cpu).unwrap();
    let out = candle_core::Var::from_tensor(&(randn(&[4, 50, 10], 7) * 3.0).unwrap()).unwrap();
    let y = randn(&[50, 5], 8);
    let run = || {
        let l = gaussian_nll(out.as_tensor(), &y, &bounds).unwrap();
        let g = l.backward().unwrap();
        (
            l.to_scalar::<f32>().unwrap(),
            flat(g.get(out.as_tensor()).unwrap()),
            flat(g.get(bounds.var().as_tensor()).unwrap()),
        )
    };
    let (lf, gof, gbf) = run();
    let (lg, gog, gbg) = generic(run);
    assert!((lf - lg).abs() < 1e-4 * (1.0 + lg.abs()), "{lf} vs {lg}");
    assert_close("dnll/dout", &gof, &gog, 1e-6, 1e-4);
    assert_close("dnll/dbounds", &gbf, &gbg, 1e-5, 1e-4);
}

#[test]
fn shape_errors_are_reported() {
    let bounds = LogVarBounds::fixed_default(2, &Device::Cpu).unwrap();
    let out = randn(&[3, 7, 5], 1);
    let y = randn(&[3, 7, 2], 2);
    let e = gaussian_nll(&out, &y, &bounds).unwrap_err().to_string();
    assert!(e.contains("5 features"), "{e}");
    assert!(LogVarBounds::new(2, 1.0, 0.0, false, &Device::Cpu).is_err());
    let mut rng = init_rng(1);
    assert!(TanhGaussian::new(2, &[4], &[1.0], &[0.0], &Device::Cpu, &mut rng).is_err());
}

#[test]
fn log_prob_of_a_sampled_action_is_the_samples_log_prob() {
    // Moderate log-stds keep tanh(u) away from ±1, where atanh loses precision in f32.
    let low = [-2.0f32, 0.0];
    let high = [2.0f32, 1.0];
    let mut rng = init_rng(4);
    let actor = TanhGaussian::new(3, &[32], &low, &high, &Device::Cpu, &mut rng).unwrap();
    let obs = randn(&[64, 3], 5);
    let eps = (randn(&[64, 2], 6) * 0.5).unwrap();
    let s = actor.sample(&obs, &eps).unwrap();
    let lp = flat(&actor.log_prob_of(&obs, &s.action.detach()).unwrap());
    let expected = flat(&s.log_prob);
    for (r, (a, b)) in lp.iter().zip(&expected).enumerate() {
        assert!(
            (a - b).abs() < 2e-3 * (1.0 + b.abs()),
            "row {r}: log_prob_of {a} vs the sample's {b}"
        );
    }
    // Actions on the bounds stay finite.
    let edge = Tensor::from_vec(vec![-2.0f32, 1.0], (1, 2), &Device::Cpu).unwrap();
    let lp = flat(
        &actor
            .log_prob_of(&obs.narrow(0, 0, 1).unwrap(), &edge)
            .unwrap(),
    );
    assert!(lp[0].is_finite(), "{lp:?}");
}

#[test]
fn diag_gaussian_log_prob_entropy_and_kl_match_closed_forms() {
    use loop_nn::{Activation, DiagGaussian};
    let mut rng = init_rng(4);
    let new =
        DiagGaussian::new(3, &[16], 2, Activation::Tanh, -0.3, &Device::Cpu, &mut rng).unwrap();
    let obs = randn(&[32, 3], 5);
    let act = randn(&[32, 2], 6);
    let mean_t = new.mean(&obs).unwrap();
    let lp = flat(&new.log_prob(&mean_t, &act).unwrap());
    let (mean, a) = (flat(&mean_t), flat(&act));
    let sd = (-0.3f64).exp();
    let ln2pi = (2.0 * std::f64::consts::PI).ln();
    for r in 0..32 {
        let direct: f64 = (0..2)
            .map(|j| {
                let z = (a[r * 2 + j] as f64 - mean[r * 2 + j] as f64) / sd;
                -0.5 * z * z - sd.ln() - 0.5 * ln2pi
            })
            .sum();
        assert!(
            (lp[r] as f64 - direct).abs() < 1e-5,
            "row {r}: {} vs {direct}",
            lp[r]
        );
    }
    let h = new.entropy().unwrap().to_scalar::<f32>().unwrap() as f64;
    assert!((h - 2.0 * (0.5 + 0.5 * ln2pi + sd.ln())).abs() < 1e-5);
    // KL(old ‖ new) for diagonal Gaussians, with an old policy of other means and spreads.
    let old_mean = randn(&[32, 2], 7);
    let old_ls = Tensor::new(&[0.2f32, -0.5], &Device::Cpu).unwrap();
    let kl = flat(&new.kl_from(&old_mean, &old_ls, &mean_t).unwrap());
    let om = flat(&old_mean);
    for r in 0..32 {
        let direct: f64 = [0.2f64, -0.5]
            .iter()
            .enumerate()
            .map(|(j, ls_o)| {
                let (so, mo, mn) = (ls_o.exp(), om[r * 2 + j] as f64, mean[r * 2 + j] as f64);
                (sd / so).ln() + (so * so + (mo - mn).powi(2)) / (2.0 * sd * sd) - 0.5
            })
            .sum();
        assert!(
            (kl[r] as f64 - direct).abs() < 1e-4,
            "row {r}: {} vs {direct}",
            kl[r]
        );
    }
    // The KL of a policy with itself is zero, and log_std gets a gradient from log_prob.
    let ls = new.log_std().as_tensor().detach();
    let self_kl = flat(&new.kl_from(&mean_t.detach(), &ls, &mean_t).unwrap());
    assert!(self_kl.iter().all(|k| k.abs() < 1e-6));
    let grads = new
        .log_prob(&mean_t, &act)
        .unwrap()
        .sum_all()
        .unwrap()
        .backward()
        .unwrap();
    assert!(grads.get(new.log_std().as_tensor()).is_some());
    assert_eq!(new.params().names().last(), Some(&"log_std"));
}
