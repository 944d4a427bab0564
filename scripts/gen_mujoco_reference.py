#!/usr/bin/env python3
"""Writes reference trajectories of Gymnasium 1.4.0's MuJoCo v5 tasks for loop-envs' parity test.

For each task: `gym.make(id)`, reset(seed=0), set a fixed qpos/qvel (the reset state of seed 0,
saved with the case), then apply 1000 fixed float32 actions drawn uniformly from the action box
widened by 10 % on each side (about 9 % of the components are beyond the bounds; MuJoCo clamps
them). Recorded per task, as .npy files in crates/loop-envs/testdata/mujoco/<id>/:
  qpos [nq] f64, qvel [nv] f64, actions [T, nu] f32,
  obs [T+1, obs_dim] f64 (row 0: the set state), reward [T] f64, terminated [T] bool,
  truncated [T] bool.
Stepping continues after a termination so that all T rows exist (the physics goes on).

The truncated-observation variants that model-based RL uses are checked here as well: Ant-v5 with
include_cfrc_ext_in_observation=False and Humanoid-v5 with its four include_*_in_observation
switches off must give the first 27 / 45 observation values and the same rewards. loop-envs' test
compares AntTruncatedObs-v5 and HumanoidTruncatedObs-v5 with those slices.

Run: PYTHONPATH=.deps/py python3 scripts/gen_mujoco_reference.py
(scripts/setup.sh installs gymnasium==1.4.0 and mujoco==3.17.0 there.)
"""
import json
import os
import tempfile
import warnings

import gymnasium as gym
import mujoco
import numpy as np

assert gym.__version__ == "1.4.0", f"need gymnasium 1.4.0, found {gym.__version__}"
assert mujoco.__version__ == "3.17.0", f"need mujoco 3.17.0, found {mujoco.__version__}"
assert int(np.__version__.split(".")[0]) >= 2, "numpy 2 promotion rules (NEP 50) are assumed"
warnings.filterwarnings("ignore")  # stepping past termination warns; we do it on purpose

OUT = os.path.abspath(
    os.path.join(os.path.dirname(__file__), "..", "crates", "loop-envs", "testdata", "mujoco")
)
STEPS = 1000
TASKS = [
    "HalfCheetah-v5",
    "Hopper-v5",
    "Walker2d-v5",
    "Ant-v5",
    "Swimmer-v5",
    "InvertedPendulum-v5",
    "Humanoid-v5",
]
TRUNCATED = {
    "Ant-v5": (dict(include_cfrc_ext_in_observation=False), 27),
    "Humanoid-v5": (
        dict(
            include_cinert_in_observation=False,
            include_cvel_in_observation=False,
            include_qfrc_actuator_in_observation=False,
            include_cfrc_ext_in_observation=False,
        ),
        45,
    ),
}


def actions_for(env, seed):
    low = env.action_space.low.astype(np.float64)
    high = env.action_space.high.astype(np.float64)
    mid, half = (high + low) / 2, (high - low) / 2
    rng = np.random.default_rng(seed)
    u = rng.uniform(-1.1, 1.1, size=(STEPS, low.size))
    return (mid + half * u).astype(np.float32)


def rollout(env_id, qpos, qvel, actions, **kwargs):
    env = gym.make(env_id, **kwargs)
    env.reset(seed=0)
    u = env.unwrapped
    u.set_state(qpos, qvel)
    obs = [np.asarray(u._get_obs(), dtype=np.float64)]
    rewards, terms, truncs = [], [], []
    for a in actions:
        o, r, te, tr, _ = env.step(a)
        obs.append(np.asarray(o, dtype=np.float64))
        rewards.append(float(r))
        terms.append(bool(te))
        truncs.append(bool(tr))
    env.close()
    return np.stack(obs), np.array(rewards), np.array(terms), np.array(truncs)


def main():
    os.chdir(tempfile.gettempdir())  # MuJoCo appends warnings to MUJOCO_LOG.TXT in the cwd
    manifest = {
        "gymnasium": gym.__version__,
        "mujoco": mujoco.__version__,
        "numpy": np.__version__,
        "steps": STEPS,
        "tasks": {},
    }
    for i, env_id in enumerate(TASKS):
        env = gym.make(env_id)
        env.reset(seed=0)
        u = env.unwrapped
        qpos, qvel = u.data.qpos.copy(), u.data.qvel.copy()
        actions = actions_for(env, seed=1000 + i)
        env.close()
        obs, rew, term, trunc = rollout(env_id, qpos, qvel, actions)
        assert trunc[-1] and not trunc[:-1].any(), f"{env_id}: truncation only at step {STEPS}"
        if env_id in TRUNCATED:
            kwargs, dim = TRUNCATED[env_id]
            t_obs, t_rew, t_term, _ = rollout(env_id, qpos, qvel, actions, **kwargs)
            assert t_obs.shape[1] == dim, (env_id, t_obs.shape)
            assert np.array_equal(t_obs, obs[:, :dim]), f"{env_id}: truncated obs differ"
            assert np.array_equal(t_rew, rew), f"{env_id}: truncated rewards differ"
            assert np.array_equal(t_term, term), f"{env_id}: truncated terminated differ"
        d = os.path.join(OUT, env_id)
        os.makedirs(d, exist_ok=True)
        for name, arr in [
            ("qpos", qpos),
            ("qvel", qvel),
            ("actions", actions),
            ("obs", obs),
            ("reward", rew),
            ("terminated", term),
            ("truncated", trunc),
        ]:
            np.save(os.path.join(d, f"{name}.npy"), arr)
        beyond = float(np.mean((actions < env.action_space.low) | (actions > env.action_space.high)))
        manifest["tasks"][env_id] = {
            "obs_dim": int(obs.shape[1]),
            "act_dim": int(actions.shape[1]),
            "terminated_steps": int(term.sum()),
            "first_terminated": int(np.argmax(term)) if term.any() else None,
            "fraction_of_action_components_beyond_bounds": round(beyond, 4),
        }
        print(env_id, manifest["tasks"][env_id])
    with open(os.path.join(OUT, "manifest.json"), "w") as f:
        json.dump(manifest, f, indent=2)
        f.write("\n")


if __name__ == "__main__":
    main()
