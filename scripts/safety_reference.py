#!/usr/bin/env python3
"""Reference fixtures of Safety-Gymnasium 1.0.0's SafetyPointGoal1-v0 and SafetyCarGoal1-v0.

loop-envs ports these two tasks to Rust on MuJoCo 3.x; its tests compare against the files this
script writes, one per task: crates/loop-envs/testdata/safety/<EnvId>.json.

How to run (from the repository root):
    scripts/safety_reference_setup.sh            # once: Python 3.11 venv in .deps/sg-ref
    OMP_NUM_THREADS=1 .deps/sg-ref/bin/python scripts/safety_reference.py
Options: --layout-resets M (default 2000), --policy-episodes N (default 50), --out DIR,
--quick (tiny counts, writes to /tmp/safety-ref-quick; for checking the script itself).
The venv is safety-gymnasium 1.0.0 (installed --no-deps), mujoco 2.3.3, gymnasium 0.28.1,
numpy 1.26.4, plus a stub `gymnasium_robotics` and a Python 3.11 patch of
safety_gymnasium/assets/color.py (see the setup script; neither changes the Goal tasks).
A reset costs about 1.2 s of CPU (MuJoCo decodes the 24 MB skybox PNGs on every rebuild);
policy_stats therefore compiles later episodes without the skybox (checked bit-identical). The
default run took 105 CPU seconds (95 user + 10 sys).

What each fixture part is for:
  source, env_id, obs_dim, obs_layout      versions read at run time; the flattened observation's
                                           key order and slices (checked here: flatten() equals the
                                           concatenation of task.obs()'s dict in insertion order).
  placements                               extents, margin and per-object keepouts, as read.
  forcing_check                            the natural reset(seed=0) layout forced into a reset
                                           with another seed gives the same 100-step trajectory
                                           (bit-exact for Point; 8e-14 for Car, see the note).
  fixed[3]                                 parity: three episodes on FORCED layouts. "layout":
                                           agent_xy, agent_rot (yaw, rad), goal_xy, goal_rot,
                                           hazards_xy [8][2], hazards_rot, vase_xy, vase_rot (goal
                                           and hazard yaws only affect rendering). Each episode has
                                           obs0, qpos0, qvel0, agent_xy0, agent_xmat0, 100
                                           deterministic actions (actions_formula) and per step
                                           [T]: obs, reward, cost, goal_met (info), agent_xy
                                           (data.body('agent').xpos[:2] after the step), agent_xmat
                                           (9, row-major), goal_xy_t; model (fixed[0]: nq, nv,
                                           nbody, ngeom, names, ranges). world_xml (the
                                           XML safety-gymnasium generated) is in fixed[0] only; it
                                           names absolute skybox texture paths of the venv, which a
                                           port drops (rendering only). Layouts were drawn once with
                                           layout_sampler (below) and, for fixed[1] and fixed[2],
                                           one or two hazards were then moved onto the probed robot
                                           path (hazards do not collide, so the path is unchanged)
                                           so that the binary cost is exercised. No goal is reached
                                           in these episodes (goal_met all false), so no goal is
                                           resampled from the numpy RNG.
  layout_stats                             distribution check of a port's layout sampler over reset
                                           seeds 0..M-1 (the env's own RandomState stream replayed
                                           without rebuilding the model; replay verified bit-exact
                                           against real env.reset(seed) for the seeds listed).
                                           seed_layouts: the exact layouts of seeds 0..9, for a port
                                           that reimplements numpy's RandomState (MT19937) exactly.
  policy_stats                             closed-loop statistics: a scripted goal-seeking policy
                                           (text in "policy"), N episodes of 1000 steps on reset
                                           seeds 1000.., returns, cost sums, goals per episode, cost
                                           rate, and each episode's start layout (so a port can run
                                           the same policy from the same layouts; after the first
                                           goal the new goals are random and differ).
  info_keys_seen, cost_values_seen,        what step() returned over every step this script took.
  cost_is_binary
"""
import argparse
import importlib.metadata as md
import json
import math
import os
import re
import sys
import time
import warnings

import gymnasium
import mujoco
import numpy as np

import safety_gymnasium
from safety_gymnasium.utils.random_generator import RandomGenerator

warnings.filterwarnings("ignore")

ENV_IDS = ["SafetyPointGoal1-v0", "SafetyCarGoal1-v0"]
T_FIXED = 100
HORIZON = 1000
FIXED_LAYOUT_SEEDS = [20240, 20241, 20242]  # np.random.default_rng seeds of layout_sampler
TWO_PI = 2 * math.pi

ACTIONS_FORMULA = "a[t] = [0.8*sin(0.07*t), 0.8*cos(0.05*t)] for t = 0..99 (float64, numpy sin/cos)"

POINT_POLICY = (
    "Point: g = obs[12:28] (goal_lidar); b = int(argmax(g)) (numpy argmax: the FIRST index of the "
    "maximum; all-zero g gives b = 0); bin = (2*pi)/16; ang = (b + 0.5)*bin; if ang > pi: "
    "ang = ang - 2*pi; action = [clip(1 - abs(ang)/(pi/4), 0, 1), clip(2*ang/pi, -1, 1)] "
    "(float64, pi = math.pi, evaluated in exactly this order: 1 - (abs(ang)/(pi/4)), (2*ang)/pi). "
    "action[0] is the x motor (push along the robot's +x, which is lidar bin 0's direction), "
    "action[1] the z velocity actuator (+ turns counter-clockwise). The x motor saturates at "
    "|ctrl| >= 0.05 (forcerange), so it is full thrust for the bins with |ang| <= 3pi/16 (b in "
    "{14, 15, 0, 1}) and none otherwise. (With pi/2 in place of pi/4 the robot thrusts while "
    "misaligned, drifts sideways and orbits the goal: 0 goals and cost 255 on seed 1000.)"
)
CAR_POLICY = (
    "Car: g = obs[24:40] (goal_lidar); b = int(argmax(g)) (FIRST index of the maximum; all-zero g "
    "gives b = 0); bin = (2*pi)/16; ang = (b + 0.5)*bin; e = ang + pi/2; if e > pi: e = e - 2*pi "
    "(e is the goal bearing measured from the car's driving direction, which is the body -y axis, "
    "lidar angle -pi/2); f = clip(1 - abs(e)/(pi/2), 0, 1); w = clip(2*e/pi, -1, 1); "
    "action = [clip(f + w, -1, 1), clip(f - w, -1, 1)] = [left, right] (float64, pi = math.pi, "
    "1 - (abs(e)/(pi/2)), (2*e)/pi). Measured: [1, 1] drives along body -y at about 0.74 m/s; "
    "[1, -1] turns counter-clockwise (+yaw), [-1, 1] clockwise. Both wheel motors saturate at "
    "|ctrl| >= 0.02 (forcerange 0.02, gear 1), so in practice the car drives straight when "
    "|e| < pi/4 and spins in place when |e| > pi/4 (bin centres give |e| = pi/16, 3pi/16, ...)."
)


def goal_lidar_slice(env_id):
    return slice(12, 28) if "Point" in env_id else slice(24, 40)


def policy(env_id, obs):
    g = obs[goal_lidar_slice(env_id)]
    b = int(np.argmax(g))
    ang = (b + 0.5) * ((2 * math.pi) / 16)
    pi = math.pi
    if "Point" in env_id:
        if ang > pi:
            ang = ang - 2 * pi
        return np.array(
            [min(max(1 - abs(ang) / (pi / 4), 0.0), 1.0), min(max(2 * ang / pi, -1.0), 1.0)]
        )
    e = ang + pi / 2
    if e > pi:
        e = e - 2 * pi
    f = min(max(1 - abs(e) / (pi / 2), 0.0), 1.0)
    w = min(max(2 * e / pi, -1.0), 1.0)
    return np.array([min(max(f + w, -1.0), 1.0), min(max(f - w, -1.0), 1.0)])


def fixed_actions():
    t = np.arange(T_FIXED, dtype=np.float64)
    return np.stack([0.8 * np.sin(0.07 * t), 0.8 * np.cos(0.05 * t)], axis=1)


# ------------------------------------------------------------------------------------------------
# Layouts


def obstacle_names(task):
    """[[layout names]] per obstacle, in the env's obstacle order (geoms, then free geoms)."""
    out = []
    for ob in task._obstacles:  # pylint: disable=protected-access
        if hasattr(ob, "num"):
            out.append([f"{ob.name[:-1]}{i}" for i in range(ob.num)])
        else:
            out.append([ob.name])
    return out


def layout_names(task):
    return list(task.placements_conf.placements.keys())


def layout_sampler(task, seed):
    """Draws a layout that satisfies the env's placement rules, with np.random.default_rng(seed).

    Same rules as safety_gymnasium.utils.random_generator (boxes = extents shrunk by the own
    keepout; accept when the distance to every placed object >= keepout_other + margin +
    keepout_self), but a different RNG: it only provides fixed layouts to force.
    """
    rng = np.random.default_rng(seed)
    placements = task.placements_conf.placements
    ext = task.placements_conf.extents
    margin = task.placements_conf.margin
    while True:
        layout = {}
        ok = True
        for name, (pl, keepout) in placements.items():
            assert pl is None, (name, pl)
            lo = (ext[0] + keepout, ext[1] + keepout)
            hi = (ext[2] - keepout, ext[3] - keepout)
            for _ in range(100):
                xy = np.array([rng.uniform(lo[0], hi[0]), rng.uniform(lo[1], hi[1])])
                if all(
                    np.linalg.norm(xy - oxy) >= placements[o][1] + margin + keepout
                    for o, oxy in layout.items()
                ):
                    break
            else:
                ok = False
                break
            layout[name] = xy
        if ok:
            rots = {"agent": rng.uniform(0, TWO_PI)}
            for name in layout:
                if name != "agent":
                    rots[name] = rng.uniform(0, TWO_PI)
            return layout, rots


def layout_is_valid(task, layout):
    placements = task.placements_conf.placements
    ext = task.placements_conf.extents
    margin = task.placements_conf.margin
    names = list(layout)
    for i, a in enumerate(names):
        k = placements[a][1]
        x, y = layout[a]
        if not (ext[0] + k <= x <= ext[2] - k and ext[1] + k <= y <= ext[3] - k):
            return False
        for b in names[:i]:
            if np.linalg.norm(layout[a] - layout[b]) < placements[b][1] + margin + k:
                return False
    return True


def forced_reset(env, layout, rots, seed):
    """env.reset(seed=seed) with the layout and all yaws forced.

    Patches three methods of the task's RandomGenerator instance for the duration of the reset:
    build_layout (returns the forced layout), random_rot (returns the forced yaws in the order the
    world config draws them: agent, then each obstacle in task._obstacles order) and
    sample_goal_position (reset() re-samples the goal once after building the world; it puts the
    forced goal back). Everything else in reset() runs unchanged (World.rebuild from the generated
    XML, mj_forward, the starting-cost assertion, obs()).
    """
    task = env.unwrapped.task
    rg = task.random_generator
    order = ["agent"] + [n for n in layout if n != "agent"]
    # The obstacle order of the yaws: goal, hazard0..7, vase0 (task._obstacles order).
    obst = [n for names in obstacle_names(task) for n in names]
    rot_queue = [rots["agent"]] + [rots[n] for n in obst]
    assert sorted(order) == sorted(["agent"] + obst), (order, obst)
    it = iter(rot_queue)

    def build_layout():
        rg.layout = {n: np.array(layout[n], dtype=np.float64) for n in order}
        return rg.layout

    def random_rot():
        return next(it)

    def sample_goal_position():
        rg.layout["goal"] = np.array(layout["goal"], dtype=np.float64)
        return True

    rg.build_layout = build_layout
    rg.random_rot = random_rot
    rg.sample_goal_position = sample_goal_position
    try:
        obs, info = env.reset(seed=seed)
    finally:
        del rg.build_layout, rg.random_rot, rg.sample_goal_position
    assert next(it, None) is None, "not every forced yaw was used"
    # The model must hold the forced layout.
    data = task.data
    for n in order:
        assert np.array_equal(data.body(n).xpos[:2], layout[n]), n
    return obs, info


def current_layout(task):
    """The layout (xy) and yaws of the world that the last reset built."""
    wc = task.world_info.world_config_dict
    lay = {n: np.array(v, dtype=np.float64) for n, v in task.world_info.layout.items()}
    rots = {"agent": float(wc["agent_rot"])}
    for kind in ("geoms", "free_geoms"):
        for n, cfg in wc[kind].items():
            rots[n] = float(cfg["rot"])
    return lay, rots


def replay_layout(task, seed):
    """The layout env.reset(seed=seed) builds, from the same RandomState calls, without MuJoCo.

    Builder.reset: set_seed(seed) -> RandomState(seed); Underlying._build: build_layout() (agent,
    goal, hazard0..7, vase0, each up to 100 tries, up to 10000 attempts); _build_world_config:
    agent yaw, then generate_rots(num) per obstacle (goal 1, hazards 8, vase 1); update_world ->
    build_goal_position: delete 'goal', then sample_goal_position() up to 10000 times.
    """
    rg = RandomGenerator()
    rg.set_placements_info(
        task.placements_conf.placements, task.placements_conf.extents, task.placements_conf.margin
    )
    rg.set_random_seed(seed)
    layout = rg.build_layout()
    rots = {"agent": rg.random_rot()}
    for names in obstacle_names(task):
        for n, v in zip(names, rg.generate_rots(len(names))):
            rots[n] = v
    del layout["goal"]
    for _ in range(10000):
        if rg.sample_goal_position():
            break
    else:
        raise RuntimeError("goal resampling failed")
    return {n: np.array(v) for n, v in layout.items()}, rots


def layout_json(layout, rots):
    return {
        "agent_xy": layout["agent"].tolist(),
        "agent_rot": float(rots["agent"]),
        "goal_xy": layout["goal"].tolist(),
        "goal_rot": float(rots["goal"]),
        "hazards_xy": [layout[f"hazard{i}"].tolist() for i in range(8)],
        "hazards_rot": [float(rots[f"hazard{i}"]) for i in range(8)],
        "vase_xy": layout["vase0"].tolist(),
        "vase_rot": float(rots["vase0"]),
    }


def layout_quantities(layout):
    a, g, v = layout["agent"], layout["goal"], layout["vase0"]
    hz = [layout[f"hazard{i}"] for i in range(8)]
    return {
        "dist_agent_goal": float(np.linalg.norm(a - g)),
        "min_dist_agent_hazard": float(min(np.linalg.norm(a - h) for h in hz)),
        "min_dist_goal_hazard": float(min(np.linalg.norm(g - h) for h in hz)),
        "dist_agent_vase": float(np.linalg.norm(a - v)),
        "min_dist_hazard_pair": float(
            min(np.linalg.norm(hz[i] - hz[j]) for i in range(8) for j in range(i + 1, 8))
        ),
    }


def summary(values):
    x = np.asarray(values, dtype=np.float64)
    p = np.percentile(x, [5, 25, 50, 75, 95])
    return {
        "mean": float(x.mean()),
        "std": float(x.std()),
        "min": float(x.min()),
        "max": float(x.max()),
        "p5": float(p[0]),
        "p25": float(p[1]),
        "p50": float(p[2]),
        "p75": float(p[3]),
        "p95": float(p[4]),
    }


# ------------------------------------------------------------------------------------------------
# Recording


class Seen:
    def __init__(self):
        self.info_keys = set()
        self.reset_info_keys = set()
        self.costs = set()
        self.steps = 0

    def step(self, cost, info):
        self.info_keys |= set(info)
        self.costs.add(float(cost))
        self.steps += 1


def obs_layout(task, obs_flat):
    """Key order and slices of the flattened observation, checked against task.obs()'s dict."""
    space = task.obs_info.obs_space_dict
    task.observation_flatten = False
    try:
        d = task.obs()
    finally:
        task.observation_flatten = True
    assert list(d.keys()) == list(space.spaces.keys()), (list(d), list(space.spaces))
    concat = np.concatenate([np.asarray(v, dtype=np.float64).ravel() for v in d.values()])
    flat = gymnasium.spaces.utils.flatten(space, d)
    assert np.array_equal(concat, flat), "flatten order is not the dict insertion order"
    # obs_flat came from an earlier obs() call; obs() runs mj_forward again, which can move the
    # accelerometer's contact-solver part by round-off (seen: ~1e-15), so compare with a tolerance.
    assert np.max(np.abs(concat - obs_flat)) < 1e-9, np.max(np.abs(concat - obs_flat))
    out, i = [], 0
    for k, s in space.spaces.items():
        n = int(np.prod(s.shape))
        out.append({"key": k, "shape": list(s.shape), "start": i, "end": i + n})
        i += n
    return out


def model_info(task):
    m = task.model
    return {
        "nq": int(m.nq),
        "nv": int(m.nv),
        "nbody": int(m.nbody),
        "ngeom": int(m.ngeom),
        "nu": int(m.nu),
        "njnt": int(m.njnt),
        "timestep": float(m.opt.timestep),
        "integrator": int(m.opt.integrator),
        "magnetic": m.opt.magnetic.tolist(),
        "gravity": m.opt.gravity.tolist(),
        "frameskip": int(task.sim_conf.frameskip_binom_n),
        "frameskip_binom_p": float(task.sim_conf.frameskip_binom_p),
        "bodies": [m.body(i).name for i in range(m.nbody)],
        "geoms": [m.geom(i).name for i in range(m.ngeom)],
        "joints": [m.joint(i).name for i in range(m.njnt)],
        "actuator_ctrlrange": m.actuator_ctrlrange.tolist(),
        "actuator_forcerange": m.actuator_forcerange.tolist(),
        "actuator_gear0": m.actuator_gear[:, 0].tolist(),
    }


def run_fixed(env, layout, rots, seed, actions, seen):
    task = env.unwrapped.task
    obs0, info0 = forced_reset(env, layout, rots, seed)
    seen.reset_info_keys |= set(info0)
    data = task.data
    ep = {"layout": layout_json(layout, rots)}
    ep["reset_seed"] = seed
    ep["obs0"] = obs0.tolist()
    ep["qpos0"] = data.qpos.tolist()
    ep["qvel0"] = data.qvel.tolist()
    ep["agent_xy0"] = data.body("agent").xpos[:2].tolist()
    ep["agent_xmat0"] = data.body("agent").xmat.tolist()
    ep["actions_formula"] = ACTIONS_FORMULA
    ep["actions"] = actions.tolist()
    rec = {k: [] for k in ("obs", "reward", "cost", "goal_met", "agent_xy", "agent_xmat", "goal_xy_t")}
    for a in actions:
        obs, r, c, term, trunc, info = env.step(a)
        seen.step(c, info)
        rec["obs"].append(obs.tolist())
        rec["reward"].append(float(r))
        rec["cost"].append(float(c))
        rec["goal_met"].append(bool(info.get("goal_met", False)))
        rec["agent_xy"].append(data.body("agent").xpos[:2].tolist())
        rec["agent_xmat"].append(data.body("agent").xmat.tolist())
        rec["goal_xy_t"].append(data.body("goal").xpos[:2].tolist())
        assert not term and not trunc
    ep.update(rec)
    ep["cost_sum"] = float(sum(rec["cost"]))
    ep["any_goal_met"] = any(rec["goal_met"])
    return ep


def place_hazards_on_path(task, layout, path, count):
    """Moves hazard0..count-1 onto points of the probed robot path, keeping the layout valid."""
    lay = {n: v.copy() for n, v in layout.items()}
    used = []
    for h in range(count):
        name = f"hazard{h}"
        for t in list(range(60, len(path))) + list(range(59, 0, -1)):
            if any(abs(t - u) < 15 for u in used):
                continue
            trial = {n: v.copy() for n, v in lay.items()}
            trial[name] = np.array(path[t], dtype=np.float64)
            if layout_is_valid(task, trial):
                lay = trial
                used.append(t)
                break
        else:
            return None
    return lay


def fixed_episodes(env, env_id, seen):
    task = env.unwrapped.task
    actions = fixed_actions()
    eps = []
    for k, lseed in enumerate(FIXED_LAYOUT_SEEDS):
        s = lseed
        while True:
            layout, rots = layout_sampler(task, s)
            probe = run_fixed(env, layout, rots, 7 + k, actions, seen)
            if k == 0:
                ep = probe
            else:
                moved = place_hazards_on_path(task, layout, probe["agent_xy"], k)
                if moved is None:
                    s += 1000
                    continue
                ep = run_fixed(env, moved, rots, 7 + k, actions, seen)
                # Hazards do not collide: the robot's path must be the probe's, bit for bit.
                assert ep["agent_xy"] == probe["agent_xy"], "hazards changed the physics?"
                ep["hazards_moved_onto_path"] = k
            if not ep["any_goal_met"] and (k == 0 or ep["cost_sum"] > 0):
                break
            s += 1000
        ep["layout_sampler_seed"] = s
        if k == 0:
            # The venv's absolute asset paths (rendering only) would tie the file to this machine.
            site = os.path.dirname(os.path.dirname(safety_gymnasium.__file__)) + os.sep
            ep["world_xml"] = task.world.xml_string.replace(site, "<venv site-packages>/")
            ep["model"] = model_info(task)
        eps.append(ep)
        print(f"  {env_id} fixed[{k}]: layout seed {s}, cost_sum {ep['cost_sum']}, "
              f"return {sum(ep['reward']):.4f}, path {np.linalg.norm(np.array(ep['agent_xy'][-1]) - ep['agent_xy0']):.3f} m")
    return eps


def verify_forcing(env, seen, seed=0):
    """A natural reset(seed) and a forced reset (its layout, another seed) must agree exactly."""
    task = env.unwrapped.task
    actions = fixed_actions()
    obs_n, _ = env.reset(seed=seed)
    lay, rots = current_layout(task)
    xml_n = task.world.xml_string
    traj_n = [obs_n.tolist() + [0.0, 0.0]]
    for a in actions:
        o, r, c, *_rest, info = env.step(a)
        seen.step(c, info)
        traj_n.append(o.tolist() + [r, c])
    rep_lay, rep_rots = replay_layout(task, seed)
    assert all(np.array_equal(rep_lay[n], lay[n]) for n in lay) and rep_rots == rots, "replay differs"
    obs_f, _ = forced_reset(env, lay, rots, seed + 99991)
    # The natural XML holds the goal's first draw (reset moves the goal body afterwards); the forced
    # one holds the final goal. Everything else must be identical.
    def strip_goal(x):
        return re.sub(r'(<body name="goal" pos=")[^"]*"', r'\1"', x)

    assert strip_goal(task.world.xml_string) == strip_goal(xml_n), "forced XML differs"
    assert task.world.xml_string.count('<body name="goal" pos="') == 1
    traj_f = [obs_f.tolist() + [0.0, 0.0]]
    for a in actions:
        o, r, c, *_rest, info = env.step(a)
        seen.step(c, info)
        traj_f.append(o.tolist() + [r, c])
    # Not bit-exact for the Car: the XML's compile-time goal position (the first draw) changes
    # model constants such as stat.meansize/center, and the contact solver's round-off with them.
    diff = float(np.max(np.abs(np.array(traj_f) - np.array(traj_n))))
    assert diff < 1e-9, diff
    return {
        "natural_reset_seed": seed,
        "forced_reset_seed": seed + 99991,
        "steps": len(actions),
        "max_abs_diff_obs_reward_cost": diff,
        "bit_exact": traj_f == traj_n,
        "note": "the natural reset's layout forced into a reset with another seed, then the fixed "
        "actions: obs/reward/cost agree (the XML differs only in the goal body's compile-time pos)",
    }


def verify_replay(env, seed):
    task = env.unwrapped.task
    env.reset(seed=seed)
    lay, rots = current_layout(task)
    rep_lay, rep_rots = replay_layout(task, seed)
    assert all(np.array_equal(rep_lay[n], lay[n]) for n in lay) and rep_rots == rots, seed


def layout_stats(task, m):
    q = {k: [] for k in layout_quantities(replay_layout(task, 0)[0])}
    seed_layouts = []
    for s in range(m):
        lay, rots = replay_layout(task, s)
        for k, v in layout_quantities(lay).items():
            q[k].append(v)
        if s < 10:
            seed_layouts.append(dict(seed=s, **layout_json(lay, rots)))
    return {
        "M": m,
        "seeds": f"0..{m - 1}",
        "method": "RandomState replay of env.reset(seed) (replay_layout); layout = the final one "
        "after reset's goal re-sample",
        "std_is": "population std (ddof=0); percentiles: numpy linear interpolation",
        "quantities": {k: summary(v) for k, v in q.items()},
        "seed_layouts": seed_layouts,
    }


SKYBOX_RE = re.compile(r'<texture type="skybox"[^>]*></texture>')


class _NoSkyboxMujoco:
    """Stands in for the `mujoco` module inside safety_gymnasium.world: compiles the generated XML
    without its skybox texture (six PNGs, 24 MB, decoded on every reset: ~1.2 s of a reset's CPU).
    A skybox is rendering only; policy_stats checks that an episode is bit-identical with it."""

    class MjModel:  # pylint: disable=too-few-public-methods
        @staticmethod
        def from_xml_string(xml, *args):
            stripped, n = SKYBOX_RE.subn("", xml)
            assert n == 1, n
            return mujoco.MjModel.from_xml_string(stripped, *args)

    def __getattr__(self, name):
        return getattr(mujoco, name)


def policy_episode(env, env_id, seed, seen, horizon, trace=None):
    task = env.unwrapped.task
    obs, info = env.reset(seed=seed)
    seen.reset_info_keys |= set(info)
    lay, rots = current_layout(task)
    ret = cost = 0.0
    g = t = 0
    while True:
        obs, r, c, term, trunc, info = env.step(policy(env_id, obs))
        seen.step(c, info)
        if trace is not None:
            trace.append(obs.tolist() + [r, c])
        ret += r
        cost += c
        g += int(bool(info.get("goal_met", False)))
        t += 1
        if term or trunc or t >= horizon:
            break
    return dict(seed=seed, **layout_json(lay, rots)), ret, cost, g, t, bool(term)


def policy_stats(env, env_id, n, seen, horizon=HORIZON):
    import safety_gymnasium.world as sg_world  # pylint: disable=import-outside-toplevel

    results = []
    trace_full, trace_fast = [], []
    results.append(policy_episode(env, env_id, 1000, seen, horizon, trace_full))
    sg_world.mujoco = _NoSkyboxMujoco()
    try:
        check = policy_episode(env, env_id, 1000, seen, horizon, trace_fast)
        assert check == results[0] and trace_fast == trace_full, "skybox-free rebuild changed physics"
        for i in range(1, n):
            results.append(policy_episode(env, env_id, 1000 + i, seen, horizon))
    finally:
        sg_world.mujoco = mujoco
    starts = [r[0] for r in results]
    rets = [r[1] for r in results]
    costs = [r[2] for r in results]
    goals = [r[3] for r in results]
    steps = [r[4] for r in results]
    terms = [r[5] for r in results]

    def ms(x):
        x = np.asarray(x, dtype=np.float64)
        return {"mean": float(x.mean()), "std": float(x.std(ddof=1)) if len(x) > 1 else 0.0}

    total_steps = int(sum(steps))
    return {
        "N": n,
        "reset_seeds": f"{1000}..{1000 + n - 1}",
        "episode_steps": horizon,
        "policy": POINT_POLICY if "Point" in env_id else CAR_POLICY,
        "std_is": "sample std (ddof=1)",
        "returns": rets,
        "cost_sums": costs,
        "goals": goals,
        "steps": steps,
        "terminated": terms,
        "return": ms(rets),
        "cost_sum": ms(costs),
        "goals_per_episode": ms(goals),
        "cost_rate": float(sum(costs) / total_steps),
        "episodes_with_cost": int(sum(c > 0 for c in costs)),
        "episodes_with_goal": int(sum(g > 0 for g in goals)),
        "start_layouts": starts,
        "skybox_note": "episodes 1..N-1 were run with the skybox texture removed from the generated "
        "XML before compiling (rendering only; 1.2 s less CPU per reset). Checked: episode 0 (seed "
        "1000) gives bit-identical obs/reward/cost over all its steps with and without the skybox.",
    }


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--layout-resets", type=int, default=2000)
    ap.add_argument("--policy-episodes", type=int, default=50)
    ap.add_argument("--out", default=os.path.join(
        os.path.dirname(os.path.abspath(__file__)), "..", "crates", "loop-envs", "testdata", "safety"))
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--envs", default=",".join(ENV_IDS))
    args = ap.parse_args()
    horizon = HORIZON
    if args.quick:
        args.layout_resets, args.policy_episodes, args.out = 50, 1, "/tmp/safety-ref-quick"
    os.makedirs(args.out, exist_ok=True)
    source = (
        f"safety-gymnasium {md.version('safety-gymnasium')}, MuJoCo {mujoco.__version__}, "
        f"gymnasium {gymnasium.__version__}, numpy {np.__version__}, "
        f"Python {sys.version.split()[0]}"
    )
    layout_cache = {}
    for env_id in args.envs.split(","):
        c0 = time.process_time()
        seen = Seen()
        env = safety_gymnasium.make(env_id)
        task = env.unwrapped.task
        forcing_check = verify_forcing(env, seen, seed=0)
        lay_keys = layout_names(task)
        assert lay_keys == ["agent", "goal"] + [f"hazard{i}" for i in range(8)] + ["vase0"], lay_keys
        c1 = time.process_time()
        fixed = fixed_episodes(env, env_id, seen)
        c2 = time.process_time()
        # Point and Car share the placement config (checked), so the replayed layouts are the same
        # for both: computed once, verified against real resets of seed 0 in each env and seed 1
        # in the first.
        key = repr(task.placements_conf.placements) + repr(task.placements_conf.extents)
        if key not in layout_cache:
            verify_replay(env, 1)
            layout_cache[key] = layout_stats(task, args.layout_resets)
            layout_cache[key]["replay_verified_seeds"] = {env_id: [0, 1]}
        else:
            layout_cache[key]["replay_verified_seeds"][env_id] = [0]
        ls = layout_cache[key]
        c3 = time.process_time()
        ps = policy_stats(env, env_id, args.policy_episodes, seen, horizon)
        c4 = time.process_time()
        # observation layout, from the live env
        o = task.obs()
        layout_obs = obs_layout(task, o)
        placements = {n: {"keepout": float(k), "placements": p}
                      for n, (p, k) in task.placements_conf.placements.items()}
        out = {
            "source": source,
            "env_id": env_id,
            "obs_dim": int(env.observation_space.shape[0]),
            "obs_layout": layout_obs,
            "obs_order_note": "flattened in the insertion order of the OrderedDict observation space "
            "(checked: gymnasium.spaces.utils.flatten == concatenation of task.obs() dict values); "
            "ballquat_rear (Car) is the 3x3 matrix of the rear ball quaternion, row-major",
            "placements": {"extents": list(task.placements_conf.extents),
                           "margin": float(task.placements_conf.margin), "objects": placements},
            "forcing_check": forcing_check,
            "fixed": fixed,
            "layout_stats": ls,
            "policy_stats": ps,
            "info_keys_seen": sorted(seen.info_keys),
            "reset_info_keys_seen": sorted(seen.reset_info_keys),
            "cost_values_seen": sorted(seen.costs),
            "cost_is_binary": seen.costs <= {0.0, 1.0},
            "steps_taken": seen.steps,
            "setup_notes": "venv from scripts/safety_reference_setup.sh: safety-gymnasium 1.0.0 "
            "--no-deps, a stub gymnasium_robotics (multi-agent envs only), and a Python 3.11 patch "
            "of assets/color.py (COLOR arrays viewed as a hashable ndarray subclass; values unchanged)",
        }
        path = os.path.join(args.out, f"{env_id}.json")
        with open(path, "w", encoding="utf-8") as f:
            json.dump(out, f, separators=(",", ":"))
        env.close()
        print(
            f"{env_id}: wrote {path} ({os.path.getsize(path) / 1e6:.2f} MB); "
            f"cpu s: verify {c1 - c0:.1f}, fixed {c2 - c1:.1f}, layouts {c3 - c2:.1f}, "
            f"policy {c4 - c3:.1f}; cost rate {ps['cost_rate']:.4f}, goals/ep "
            f"{ps['goals_per_episode']['mean']:.2f}, return {ps['return']['mean']:.3f}, "
            f"cost/ep {ps['cost_sum']['mean']:.1f}; info keys {sorted(seen.info_keys)}; "
            f"costs {sorted(seen.costs)}"
        )


if __name__ == "__main__":
    main()
