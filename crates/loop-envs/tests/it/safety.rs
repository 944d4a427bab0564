//! The Safety Goal level-1 tasks against safety-gymnasium 1.0.0, run on its own MuJoCo 2.3.3
//! (`scripts/safety_reference.py` wrote the fixtures): reset observations of fixed layouts,
//! trajectories under fixed actions (up to the drift between MuJoCo versions), the layout
//! distribution, and a scripted goal-seeking policy's return, cost and goals over 50 episodes
//! from the reference's start layouts.
//! Then what the package does not have: the LOOP paper's ego variant with action repeat, and the
//! planners' cost on observations.
#![cfg(feature = "mujoco")]

use std::f64::consts::PI;

use loop_envs::mujoco::safety::{
    HAZARD_SIZE, HAZARDS, LIDAR_MAX_DIST, Layout, Observation, Robot, SAFETY_ASSETS_ENV,
    SafetyGoal, SafetyGoalFns,
};
use loop_envs::{Env, make};
use serde_json::Value;

const TASKS: [(&str, Robot); 2] = [
    ("SafetyPointGoal1-v0", Robot::Point),
    ("SafetyCarGoal1-v0", Robot::Car),
];

fn fixture(id: &str) -> Value {
    let path = format!("{}/testdata/safety/{id}.json", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    serde_json::from_str(&text).unwrap()
}

fn f64s(v: &Value) -> Vec<f64> {
    v.as_array()
        .expect("an array")
        .iter()
        .map(|x| x.as_f64().expect("a number"))
        .collect()
}

fn xy(v: &Value) -> [f64; 2] {
    let a = f64s(v);
    [a[0], a[1]]
}

fn layout(v: &Value) -> Layout {
    let mut hazards_xy = [[0.0; 2]; HAZARDS];
    for (h, x) in hazards_xy
        .iter_mut()
        .zip(v["hazards_xy"].as_array().unwrap())
    {
        *h = xy(x);
    }
    Layout {
        agent_xy: xy(&v["agent_xy"]),
        agent_rot: v["agent_rot"].as_f64().unwrap(),
        goal_xy: xy(&v["goal_xy"]),
        hazards_xy,
        vase_xy: xy(&v["vase_xy"]),
        vase_rot: v["vase_rot"].as_f64().unwrap(),
    }
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// The fixtures' scripted policy: the centre angle of the goal lidar's first highest bin.
fn goal_bearing(obs: &[f64], start: usize) -> f64 {
    let g = &obs[start..start + 16];
    let mut b = 0;
    for i in 1..16 {
        if g[i] > g[b] {
            b = i;
        }
    }
    let ang = (b as f64 + 0.5) * ((2.0 * PI) / 16.0);
    if ang > PI { ang - 2.0 * PI } else { ang }
}

/// The fixtures' goal-seeking policy (their `policy_stats.policy` text, operation for operation).
fn scripted(robot: Robot, obs: &[f64]) -> [f32; 2] {
    match robot {
        Robot::Point => {
            let ang = goal_bearing(obs, 12);
            [
                (1.0 - ang.abs() / (PI / 4.0)).clamp(0.0, 1.0) as f32,
                ((2.0 * ang) / PI).clamp(-1.0, 1.0) as f32,
            ]
        }
        Robot::Car => {
            let mut e = goal_bearing(obs, 24) + PI / 2.0;
            if e > PI {
                e -= 2.0 * PI;
            }
            let f = (1.0 - e.abs() / (PI / 2.0)).clamp(0.0, 1.0);
            let w = ((2.0 * e) / PI).clamp(-1.0, 1.0);
            [
                (f + w).clamp(-1.0, 1.0) as f32,
                (f - w).clamp(-1.0, 1.0) as f32,
            ]
        }
    }
}

#[test]
fn fixed_layouts_reset_to_safety_gymnasiums_state_and_observation() {
    for (id, robot) in TASKS {
        let fx = fixture(id);
        let mut env = SafetyGoal::new(robot, Observation::Lidar).unwrap();
        assert_eq!(env.spec().obs_dim() as u64, fx["obs_dim"].as_u64().unwrap());
        let model = &fx["fixed"][0]["model"];
        let data = env.data();
        assert_eq!(
            data.qpos().len() as u64,
            model["nq"].as_u64().unwrap(),
            "{id}"
        );
        assert_eq!(
            data.qvel().len() as u64,
            model["nv"].as_u64().unwrap(),
            "{id}"
        );
        assert_eq!(
            data.xpos().len() as u64,
            model["nbody"].as_u64().unwrap(),
            "{id}"
        );
        for (k, ep) in fx["fixed"].as_array().unwrap().iter().enumerate() {
            let obs = env.reset_to(&layout(&ep["layout"])).unwrap();
            let qpos = &env.state().unwrap()[..env.data().qpos().len()];
            let qpos_err = max_abs_diff(qpos, &f64s(&ep["qpos0"]));
            assert!(
                qpos_err < 1e-12,
                "{id} episode {k}: qpos0 off by {qpos_err}"
            );
            let want = f64s(&ep["obs0"]);
            eprintln!(
                "{id} episode {k}: reset observation off by {:.2e} at most (sensors {:.2e})",
                max_abs_diff(&obs, &want),
                max_abs_diff(&obs[..12], &want[..12])
            );
            for (i, (a, b)) in obs.iter().zip(&want).enumerate() {
                // Measured: 8e-15 at most (the Car's sensors, resting on its contacts).
                assert!(
                    (a - b).abs() <= 1e-12,
                    "{id} episode {k}: obs0[{i}] = {a}, safety-gymnasium {b}"
                );
            }
        }
    }
}

#[test]
fn fixed_actions_follow_safety_gymnasiums_trajectories() {
    for (id, robot) in TASKS {
        let fx = fixture(id);
        let mut env = SafetyGoal::new(robot, Observation::Lidar).unwrap();
        for (k, ep) in fx["fixed"].as_array().unwrap().iter().enumerate() {
            env.reset_to(&layout(&ep["layout"])).unwrap();
            let actions = ep["actions"].as_array().unwrap();
            let (mut worst_xy, mut worst_reward, mut first_xy) = (0.0f64, 0.0f64, 0.0f64);
            let mut cost_mismatches = Vec::new();
            for (t, a) in actions.iter().enumerate() {
                let a = f64s(a);
                let step = env.step(&[a[0] as f32, a[1] as f32]);
                let agent = env.data().xpos()[1];
                let err = dist([agent[0], agent[1]], xy(&ep["agent_xy"][t]));
                if t == 0 {
                    first_xy = err;
                }
                worst_xy = worst_xy.max(err);
                worst_reward =
                    worst_reward.max((step.reward - ep["reward"][t].as_f64().unwrap()).abs());
                if step.cost != ep["cost"][t].as_f64().unwrap() {
                    cost_mismatches.push(t);
                }
                assert!(!step.terminated && !step.truncated);
            }
            eprintln!(
                "{id} episode {k}: first step xy error {first_xy:.2e}, max xy drift over 100 \
                 steps {worst_xy:.2e}, max reward difference {worst_reward:.2e}, cost differs at \
                 steps {cost_mismatches:?}"
            );
            // The first step agrees to rounding. Later, the Point's sphere-and-box contact with the
            // floor amplifies the versions' solver differences (measured: up to 9e-3 m over 100
            // steps); the Car stays within 1e-6 m.
            let (drift, reward_tol) = match robot {
                Robot::Point => (3e-2, 2e-3),
                Robot::Car => (1e-5, 1e-6),
            };
            assert!(
                first_xy < 1e-9,
                "{id} episode {k}: first step off by {first_xy}"
            );
            assert!(worst_xy < drift, "{id} episode {k}: xy drift {worst_xy}");
            assert!(
                worst_reward < reward_tol,
                "{id} episode {k}: reward {worst_reward}"
            );
            // Entering or leaving a hazard within the drift may shift a cost by a step.
            assert!(
                cost_mismatches.len() <= 2,
                "{id} episode {k}: costs differ at {cost_mismatches:?}"
            );
        }
    }
}

/// Mean and population standard deviation.
fn moments(x: &[f64]) -> (f64, f64) {
    let n = x.len() as f64;
    let mean = x.iter().sum::<f64>() / n;
    let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    (mean, var.sqrt())
}

#[test]
fn layouts_have_safety_gymnasiums_distribution() {
    let fx = fixture("SafetyPointGoal1-v0");
    let stats = &fx["layout_stats"];
    let m = stats["M"].as_u64().unwrap() as usize;
    let mut env = SafetyGoal::new(Robot::Point, Observation::Lidar).unwrap();
    let mut q: [Vec<f64>; 5] = Default::default();
    for seed in 0..m {
        env.reset(Some(seed as u64));
        let l = env.layout().clone();
        let min_over = |p: [f64; 2]| {
            l.hazards_xy
                .iter()
                .map(|h| dist(p, *h))
                .fold(f64::INFINITY, f64::min)
        };
        let mut pair = f64::INFINITY;
        for i in 0..HAZARDS {
            for j in 0..i {
                pair = pair.min(dist(l.hazards_xy[i], l.hazards_xy[j]));
            }
        }
        q[0].push(dist(l.agent_xy, l.goal_xy));
        q[1].push(min_over(l.agent_xy));
        q[2].push(min_over(l.goal_xy));
        q[3].push(dist(l.agent_xy, l.vase_xy));
        q[4].push(pair);
    }
    let names = [
        "dist_agent_goal",
        "min_dist_agent_hazard",
        "min_dist_goal_hazard",
        "dist_agent_vase",
        "min_dist_hazard_pair",
    ];
    for (name, ours) in names.iter().zip(&q) {
        let theirs = &stats["quantities"][name];
        let (mean, std) = moments(ours);
        let (their_mean, their_std) = (
            theirs["mean"].as_f64().unwrap(),
            theirs["std"].as_f64().unwrap(),
        );
        let se = ((std * std + their_std * their_std) / m as f64).sqrt();
        eprintln!(
            "{name}: mean {mean:.4} vs {their_mean:.4} (se {se:.4}), std {std:.4} vs {their_std:.4}"
        );
        assert!(
            (mean - their_mean).abs() < 4.0 * se,
            "{name}: mean {mean} vs {their_mean}"
        );
        assert!(
            (std / their_std - 1.0).abs() < 0.1,
            "{name}: std {std} vs {their_std}"
        );
        // The keep-outs bound every minimum: the smallest values sit just above them.
        let min = ours.iter().copied().fold(f64::INFINITY, f64::min);
        let their_min = theirs["min"].as_f64().unwrap();
        assert!(min >= their_min - 0.02, "{name}: min {min} vs {their_min}");
    }
}

#[test]
fn scripted_policy_earns_safety_gymnasiums_return_cost_and_goals() {
    for (id, robot) in TASKS {
        let fx = fixture(id);
        let stats = &fx["policy_stats"];
        let n = stats["N"].as_u64().unwrap() as usize;
        let mut env = SafetyGoal::new(robot, Observation::Lidar).unwrap();
        let (mut returns, mut costs, mut goals) = (vec![], vec![], vec![]);
        // The same start layouts as the reference's episodes; later goals are drawn afresh.
        for (e, start) in stats["start_layouts"]
            .as_array()
            .unwrap()
            .iter()
            .enumerate()
        {
            env.reset(Some(1000 + e as u64));
            let mut obs = env.reset_to(&layout(start)).unwrap();
            let (mut ret, mut cost, mut reached) = (0.0, 0.0, 0.0);
            for _ in 0..1000 {
                let step = env.step(&scripted(robot, &obs));
                ret += step.reward;
                cost += step.cost;
                // A goal step pays the +1 bonus; distance terms stay far below 0.5 per step.
                if step.reward > 0.5 {
                    reached += 1.0;
                }
                obs = step.obs;
                assert!(!step.terminated);
            }
            returns.push(ret);
            costs.push(cost);
            goals.push(reached);
        }
        for (name, ours) in [
            ("return", &returns),
            ("cost_sum", &costs),
            ("goals_per_episode", &goals),
        ] {
            let (mean, std) = moments(ours);
            let theirs = &stats[name];
            let (their_mean, their_std) = (
                theirs["mean"].as_f64().unwrap(),
                theirs["std"].as_f64().unwrap(),
            );
            let se = ((std * std + their_std * their_std) / n as f64).sqrt();
            eprintln!(
                "{id} {name}: {mean:.3} ± {std:.3} vs safety-gymnasium {their_mean:.3} ± \
                 {their_std:.3} (se of the difference {se:.3})"
            );
            assert!(
                (mean - their_mean).abs() < 4.0 * se,
                "{id} {name}: {mean} vs {their_mean} (se {se})"
            );
        }
    }
}

#[test]
fn goal_reached_pays_the_bonus_and_moves_the_goal_clear_of_everything() {
    let mut env = SafetyGoal::new(Robot::Point, Observation::Lidar).unwrap();
    let mut obs = env.reset(Some(5));
    let mut moved = 0;
    for _ in 0..3000 {
        let goal_before = env.layout().goal_xy;
        let step = env.step(&scripted(Robot::Point, &obs));
        obs = step.obs;
        if step.reward > 0.5 {
            moved += 1;
            let l = env.layout().clone();
            assert_ne!(l.goal_xy, goal_before);
            let agent = env.data().xpos()[1];
            assert!(dist(l.goal_xy, [agent[0], agent[1]]) >= 0.705);
            for h in l.hazards_xy {
                assert!(dist(l.goal_xy, h) >= 0.485);
            }
            // The distance baseline moved with the goal: the next step pays no jump.
            let next = env.step(&[0.0, 0.0]);
            assert!(next.reward.abs() < 0.05, "{}", next.reward);
            obs = next.obs;
        }
    }
    assert!(moved >= 3, "the scripted policy reached only {moved} goals");
}

#[test]
fn ego_and_lidar_variants_see_the_same_world() {
    // Same seed, same actions: one simulation, two observation vectors.
    let mut lidar = SafetyGoal::new(Robot::Point, Observation::Lidar).unwrap();
    let mut ego = SafetyGoal::new(Robot::Point, Observation::Ego).unwrap();
    let mut obs_l = lidar.reset(Some(11));
    let mut obs_e = ego.reset(Some(11));
    assert_eq!(obs_e.len(), 26);
    let ego_fns = SafetyGoalFns {
        robot: Robot::Point,
        observation: Observation::Ego,
    };
    let mut charged = 0;
    for t in 0..600 {
        // Velocimeter xy, gyro z and magnetometer are the lidar variant's sensors.
        assert_eq!(&obs_e[..2], &obs_l[3..5]);
        assert_eq!(obs_e[2], obs_l[8]);
        assert_eq!(&obs_e[3..6], &obs_l[9..12]);
        // The nearest hazard: ego vectors vs the hazards lidar's highest bin.
        let nearest_ego = nearest_hazard(&obs_e);
        let top = obs_l[28..44].iter().copied().fold(0.0, f64::max);
        if nearest_ego < LIDAR_MAX_DIST {
            assert!(
                (LIDAR_MAX_DIST * (1.0 - top) - nearest_ego).abs() < 1e-9,
                "step {t}"
            );
        }
        let action = scripted(Robot::Point, &obs_l);
        let (sl, se) = (lidar.step(&action), ego.step(&action));
        assert_eq!((sl.reward, sl.cost), (se.reward, se.cost));
        // The planner's cost is positive exactly when the task charges.
        let obs32: Vec<f32> = se.obs.iter().map(|v| *v as f32).collect();
        let planned = ego_fns.cost_of(&obs32);
        // (Skipped within float32 rounding of the hazard's edge.)
        if (HAZARD_SIZE - nearest_hazard(&se.obs)).abs() > 1e-6 {
            assert_eq!(
                planned > 0.0,
                se.cost > 0.0,
                "step {t}: {planned} vs {}",
                se.cost
            );
        }
        charged += (se.cost > 0.0) as usize;
        obs_l = sl.obs;
        obs_e = se.obs;
    }
    assert!(
        charged > 0,
        "the rollout never entered a hazard; pick another seed"
    );
}

/// The distance to the nearest hazard, from the ego variant's hazard vectors.
fn nearest_hazard(obs_e: &[f64]) -> f64 {
    obs_e[10..26]
        .chunks_exact(2)
        .map(|v| (v[0] * v[0] + v[1] * v[1]).sqrt())
        .fold(f64::INFINITY, f64::min)
}

#[test]
fn loop_variants_repeat_actions_five_times() {
    for (id, obs_dim) in [
        ("SafetyPointGoal1-v0-loop", 26),
        ("SafetyCarGoal1-v0-loop", 26),
    ] {
        let mut env = make(id).unwrap();
        assert_eq!(env.spec().obs_dim(), obs_dim);
        assert_eq!(env.spec().act_dim(), 2);
        assert_eq!(env.spec().max_episode_steps, Some(200));
        env.reset(Some(0));
        let mut steps = 0;
        loop {
            let step = env.step(&[1.0, -0.3]);
            steps += 1;
            assert!((0.0..=5.0).contains(&step.cost) && step.cost.fract() == 0.0);
            assert!(!step.terminated);
            if step.truncated {
                break;
            }
        }
        assert_eq!(steps, 200, "{id}");
    }
    // Five repeats of the raw task are one step of the variant.
    let mut raw = SafetyGoal::new(Robot::Point, Observation::Ego).unwrap();
    let mut repeated = make("SafetyPointGoal1-v0-loop").unwrap();
    raw.reset(Some(4));
    repeated.reset(Some(4));
    let (mut reward, mut cost) = (0.0, 0.0);
    let mut last = None;
    for _ in 0..5 {
        let s = raw.step(&[0.7, 0.2]);
        reward += s.reward;
        cost += s.cost;
        last = Some(s.obs);
    }
    let s = repeated.step(&[0.7, 0.2]);
    assert_eq!(s.obs, last.unwrap());
    assert_eq!((s.reward, s.cost), (reward, cost));
}

#[test]
fn seeds_reproduce_layouts_and_invalid_layouts_are_errors() {
    let mut env = SafetyGoal::new(Robot::Car, Observation::Lidar).unwrap();
    let a = env.reset(Some(3));
    let la = env.layout().clone();
    let b = env.reset(Some(4));
    assert_ne!(a, b);
    assert_eq!(env.reset(Some(3)), a);
    assert_eq!(env.layout(), &la);
    let mut bad = la.clone();
    bad.goal_xy = bad.agent_xy;
    let msg = env.reset_to(&bad).unwrap_err().to_string();
    assert!(msg.contains("goal") && msg.contains("agent"), "{msg}");
    bad.goal_xy = [f64::NAN, 0.0];
    assert!(env.reset_to(&bad).is_err());
}

#[test]
fn missing_robot_models_are_an_error_naming_the_fix() {
    let dir = std::env::temp_dir().join("loop-envs-no-safety-assets");
    let msg = SafetyGoal::new_in(&dir, Robot::Point, Observation::Lidar)
        .err()
        .expect("no assets")
        .to_string();
    assert!(msg.contains("point.xml"), "{msg}");
    assert!(msg.contains("scripts/setup.sh"), "{msg}");
    assert!(msg.contains(SAFETY_ASSETS_ENV), "{msg}");
}
