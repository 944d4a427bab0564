//! The planner's adapters for loop-nn's critic and actor agree with the networks' own forward.

use loop_nn::{Device, TanhGaussian, Tensor, TwinQ};
use loop_rl::config::TerminalQ;
use loop_rl::plan::{
    Actor, ActorWorkspace, CriticValue, CriticWorkspace, DeterministicActor, Value,
};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

#[test]
fn critic_adapter_matches_the_twin_critics() {
    let (o, a, rows) = (5, 3, 37);
    let mut rng = Pcg64::seed_from_u64(0);
    let twin = TwinQ::new(o + a, &[32, 32], &Device::Cpu, &mut rng).unwrap();
    let obs: Vec<f32> = (0..rows * o).map(|_| rng.random_range(-1.0..1.0)).collect();
    let act: Vec<f32> = (0..rows * a).map(|_| rng.random_range(-1.0..1.0)).collect();
    let x: Vec<f32> = obs
        .chunks_exact(o)
        .zip(act.chunks_exact(a))
        .flat_map(|(s, u)| s.iter().chain(u).copied().collect::<Vec<_>>())
        .collect();
    let x = Tensor::from_vec(x, (rows, o + a), &Device::Cpu).unwrap();
    let q = twin.forward_detached(&x).unwrap().to_vec2::<f32>().unwrap();
    let mut ws = CriticWorkspace::default();
    for which in [TerminalQ::Q1, TerminalQ::Min, TerminalQ::Mean] {
        let mut out = vec![0.0f32; rows];
        CriticValue {
            net: &twin,
            ws: &mut ws,
        }
        .q(&obs, &act, rows, which, &mut out)
        .unwrap();
        for r in 0..rows {
            let want = match which {
                TerminalQ::Q1 => q[0][r],
                TerminalQ::Min => q[0][r].min(q[1][r]),
                TerminalQ::Mean => 0.5 * (q[0][r] + q[1][r]),
            };
            assert!(
                (out[r] - want).abs() <= 1e-5 * (1.0 + want.abs()),
                "{which:?} row {r}: {} vs {want}",
                out[r]
            );
        }
    }
}

#[test]
fn actor_adapter_is_the_deterministic_action() {
    let (o, rows) = (4, 23);
    let (low, high) = ([-1.0f32, 0.0], [1.0f32, 3.0]);
    let mut rng = Pcg64::seed_from_u64(1);
    let pi = TanhGaussian::new(o, &[32, 32], &low, &high, &Device::Cpu, &mut rng).unwrap();
    let obs: Vec<f32> = (0..rows * o).map(|_| rng.random_range(-1.0..1.0)).collect();
    let want = pi
        .deterministic(&Tensor::from_vec(obs.clone(), (rows, o), &Device::Cpu).unwrap())
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1::<f32>()
        .unwrap();
    let mut ws = ActorWorkspace::default();
    let mut out = vec![0.0f32; rows * 2];
    DeterministicActor {
        net: &pi,
        low: &low,
        high: &high,
        ws: &mut ws,
    }
    .act(&obs, rows, &mut out)
    .unwrap();
    for (i, (x, y)) in out.iter().zip(&want).enumerate() {
        assert!((x - y).abs() <= 1e-5, "entry {i}: {x} vs {y}");
    }
}
