//! `loop-rl bench plan`: ARC with the paper's Table 3 settings on random networks.
//!
//! H 3, N 100 (+ ⌊βN⌋ = 5 actor candidates), P 4, 5 iterations, β 0.05; the real
//! [`DynamicsModel`] (7 members, 4×200 SiLU, 23 → 2·(17 + 1) for HalfCheetah's 17 + 6 dims) with
//! random weights and a random input normaliser, planned through its 5 elites by
//! [`ModelDynamics`] exactly as training plans; 256×256 actor and twin critic. The first model
//! step is evaluated once per (member, candidate) and sampled once per particle. Beside its
//! GFLOP/s it prints this machine's matmul ceiling, measured in the same run
//! ([`loop_nn::kernels::matmul_ceiling_gflops`]: a 1024² sgemm on the same threads).

use crate::config::{ModelConfig, PlannerConfig};
use crate::error::{Error, Result};
use crate::model::{DynamicsModel, ModelDynamics};
use crate::normalise::Normaliser;
use crate::plan::{
    ActorWorkspace, CriticValue, CriticWorkspace, DeterministicActor, PlanInputs, Planner,
};
use loop_envs::NeverTerminal;
use loop_nn::{Device, TanhGaussian, TwinQ};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use std::time::Instant;

/// Floating-point operations of one planning call (2 per multiply-add of the layers) for
/// `(n, n_act)` = [`Planner::candidates`].
fn flops_per_call(
    cfg: &PlannerConfig,
    (n, n_act): (usize, usize),
    k: usize,
    o: usize,
    a: usize,
    hidden: &[usize],
) -> f64 {
    let mlp = |widths: &[usize]| -> f64 {
        widths.windows(2).map(|w| (w[0] * w[1]) as f64).sum::<f64>() * 2.0
    };
    let mut model = vec![o + a];
    model.extend_from_slice(hidden);
    model.push(2 * (o + 1));
    let critic = [o + a, 256, 256, 1];
    let actor = [o, 256, 256, 2 * a];
    let h = cfg.horizon;
    let rows = (k * n * cfg.particles) as f64;
    // The first model step runs once per (member, candidate): its particles share the input.
    let model_rows = if h > 1 {
        (k * n) as f64 + rows * (h - 2) as f64
    } else {
        0.0
    };
    // terminal_q = q1 (the default): only the first critic runs.
    let iter = model_rows * mlp(&model) + rows * mlp(&critic);
    let propose = (n_act * h) as f64 * mlp(&actor) + (k * n_act * (h - 1)) as f64 * mlp(&model);
    cfg.iterations as f64 * iter + propose
}

/// The largest observation or action dimension `bench plan` accepts (its buffers grow with both).
pub const MAX_ENV_DIM: usize = 4096;

/// Runs the benchmark and prints `hz`, `ms_per_call`, `gflops` (as JSON with `json`).
pub fn bench_plan(obs_dim: usize, act_dim: usize, json: bool) -> Result<()> {
    if obs_dim > MAX_ENV_DIM || act_dim > MAX_ENV_DIM {
        return Err(Error::Input(format!(
            "--env-dims {obs_dim},{act_dim}: each dimension must be at most {MAX_ENV_DIM} (Humanoid's observation has 348)"
        )));
    }
    let cfg = PlannerConfig::default();
    let model_cfg = ModelConfig::default();
    let hidden = model_cfg.hidden.clone();
    let elites = model_cfg.elites;
    let mut init = Pcg64::seed_from_u64(0);
    let mut model = DynamicsModel::new(&model_cfg, obs_dim, act_dim, &mut init)?;
    let d = obs_dim + act_dim;
    model.set_normaliser(Normaliser {
        mean: (0..d).map(|_| init.random_range(-0.1..0.1)).collect(),
        std: (0..d).map(|_| init.random_range(0.5..2.0)).collect(),
    });
    let mut model_ws = model.workspace(0);
    let low = vec![-1.0f32; act_dim];
    let high = vec![1.0f32; act_dim];
    let critic = TwinQ::new(obs_dim + act_dim, &[256, 256], &Device::Cpu, &mut init)?;
    let actor = TanhGaussian::new(obs_dim, &[256, 256], &low, &high, &Device::Cpu, &mut init)?;
    let mut cws = CriticWorkspace::default();
    let mut aws = ActorWorkspace::default();
    let mut planner = Planner::new(&cfg, 0.99, obs_dim, &low, &high)?;
    planner.reserve(elites);
    let mut rng = Pcg64::seed_from_u64(1);
    let obs: Vec<f32> = (0..obs_dim).map(|_| rng.random_range(-1.0..1.0)).collect();
    let (warmup, calls) = (5, 60);
    let mut times = Vec::with_capacity(calls);
    let mut checksum = 0.0f64;
    for i in 0..warmup + calls {
        let t = Instant::now();
        let a = planner.act(PlanInputs {
            obs: &obs,
            explore: true,
            dynamics: &mut ModelDynamics::new(&model, cfg.elites_only, &mut model_ws)?,
            value: &mut CriticValue {
                net: &critic,
                ws: &mut cws,
            },
            actor: &mut DeterministicActor {
                net: &actor,
                low: &low,
                high: &high,
                ws: &mut aws,
            },
            task: &NeverTerminal,
            rng: &mut rng,
        })?;
        let dt = t.elapsed().as_secs_f64();
        checksum += a.iter().map(|&v| v as f64).sum::<f64>();
        if i >= warmup {
            times.push(dt);
        }
    }
    times.sort_by(f64::total_cmp);
    let median = times[times.len() / 2];
    let flops = flops_per_call(
        &cfg,
        planner.candidates(),
        elites,
        obs_dim,
        act_dim,
        &hidden,
    );
    let (hz, ms, gflops) = (1.0 / median, median * 1e3, flops / median / 1e9);
    // The yardstick, measured in the same run (the machines are shared and differ 2x).
    let ceiling = loop_nn::kernels::matmul_ceiling_gflops(1024, 10);
    let (p10, p90) = (
        times[times.len() / 10] * 1e3,
        times[times.len() * 9 / 10] * 1e3,
    );
    if json {
        println!(
            "{}",
            serde_json::json!({
                "bench": "plan",
                "planner": "arc",
                "obs_dim": obs_dim,
                "act_dim": act_dim,
                "horizon": cfg.horizon,
                "population": cfg.population,
                "candidates": planner.candidates().0,
                "particles": cfg.particles,
                "iterations": cfg.iterations,
                "elites": elites,
                "calls": calls,
                "hz": hz,
                "ms_per_call": ms,
                "ms_p10": p10,
                "ms_p90": p90,
                "gflop_per_call": flops / 1e9,
                "gflops": gflops,
                "matmul_ceiling_gflops": ceiling,
                "ceiling_fraction": gflops / ceiling,
                "threads": rayon::current_num_threads(),
                "checksum": checksum,
            })
        );
    } else {
        println!(
            "bench plan: ARC (H {}, N {} + {} actor, P {}, {} iterations, β {}) on {obs_dim}+{act_dim} dims, {elites} elites of 4×200, {} calls",
            cfg.horizon,
            planner.candidates().0 - planner.candidates().1,
            planner.candidates().1,
            cfg.particles,
            cfg.iterations,
            cfg.actor_fraction,
            calls
        );
        println!("hz           {hz:.2}");
        println!("ms_per_call  {ms:.2}  (p10 {p10:.2}, p90 {p90:.2})");
        println!(
            "gflops       {gflops:.1}  ({:.2} GFLOP per call; {:.0} % of this machine's matmul ceiling, {ceiling:.1} GFLOP/s for a 1024² sgemm on {} threads)",
            flops / 1e9,
            100.0 * gflops / ceiling,
            rayon::current_num_threads()
        );
    }
    Ok(())
}
