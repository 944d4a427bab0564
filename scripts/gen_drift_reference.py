#!/usr/bin/env python3
"""Writes reference trajectories of the authors' Drift-v0 (driftgym's FastCircleEnv, the RC car of
the LOOP paper's safe-RL experiments) for loop-envs' parity test of Drift-v0 and Drift-v0-loop.

driftgym is not on PyPI: clone github.com/hari-sikchi/driftgym (commit 3108e45) and point
DRIFTGYM at it. It imports the old `gym` (gym.Env, gym.spaces.Box and the registry) and matplotlib (for its
renderer, unused here); both are replaced by empty stand-ins, and the absolute path its base class
opens rccar.yml from is redirected into the clone. The environment itself runs unchanged, with
`algo="CPO"` (reward = squared speed; the default "TRPO" subtracts 10^6 on violating steps).

Cases (crates/loop-envs/testdata/drift/<case>/), 100 steps each:
  reset:   the task's own random start (numpy seed 0), actions uniform in [-1, 11] x [-0.7, 0.7]
           (beyond the bounds [0, 10] x [-pi/6, pi/6] in part, which the task clips).
  circle:  from a state on the circle, a steady wheel speed and steering with noise: the car
           circles and slides out of the band at times (cost 1).
  rest:    from rest, wheel speeds around the 0.01 m/s thresholds of the tyre model, then a hard
           start with full steering (the sliding branches).
  reverse: rolling backwards with the wheels stopped (slip angles beyond pi/2).
Actions are float32 values (as loop-rl's policies give them), handed to the task as float64 (as
the authors' training loop does). Recorded per case: state0 [6], actions [T, 2] f32, states
[T+1, 6], obs [T+1, 4] (the task's observation), reward [T], dist [T] (distance outside the
circle; the cost is dist >= 0.05).

Run: DRIFTGYM=/path/to/driftgym PYTHONPATH=/tmp/driftpy python3 scripts/gen_drift_reference.py,
after python3 -m pip install --target /tmp/driftpy numpy scipy pyyaml.
"""
import builtins
import os
import sys
import types

import numpy as np
import scipy

CLONE = os.environ.get("DRIFTGYM")
if not CLONE or not os.path.isdir(os.path.join(CLONE, "driftgym")):
    sys.exit("set DRIFTGYM to a clone of github.com/hari-sikchi/driftgym")
OUT = os.path.abspath(
    os.path.join(os.path.dirname(__file__), "..", "crates", "loop-envs", "testdata", "drift")
)
STEPS = 100

# Stand-ins for what driftgym imports but this script never uses.
gym = types.ModuleType("gym")
gym.Env = object
gym.spaces = types.ModuleType("gym.spaces")
gym.spaces.Box = lambda **kwargs: kwargs
gym.envs = types.ModuleType("gym.envs")
gym.envs.registration = types.ModuleType("gym.envs.registration")
gym.envs.registration.register = lambda **kwargs: None
sys.modules.update({"gym": gym, "gym.spaces": gym.spaces, "gym.envs": gym.envs,
                    "gym.envs.registration": gym.envs.registration})
for name in ["matplotlib", "matplotlib.patches", "matplotlib.pyplot", "matplotlib.transforms"]:
    sys.modules[name] = types.ModuleType(name)
_open = builtins.open


def _redirect(path, *args, **kwargs):
    if isinstance(path, str) and path.endswith("driftgym/envs/model/model_params/rccar.yml"):
        path = os.path.join(CLONE, "driftgym/envs/model/model_params/rccar.yml")
    return _open(path, *args, **kwargs)


builtins.open = _redirect
sys.path.insert(0, CLONE)
from driftgym.envs.circle.fast_circle_env import FastCircleEnv  # noqa: E402


def run(case, env, state0, actions):
    env._state = np.array(state0, dtype=np.float64)
    states, obs, reward, dist = [env._state.copy()], [env.state_to_observation(env._state)], [], []
    for a in actions:
        o, r, _done, info = env.step(a.astype(np.float64))
        states.append(env._state.copy())
        obs.append(o)
        reward.append(r)
        dist.append(info["dist"])
    d = os.path.join(OUT, case)
    os.makedirs(d, exist_ok=True)
    np.save(os.path.join(d, "state0.npy"), np.asarray(state0, dtype=np.float64))
    np.save(os.path.join(d, "actions.npy"), actions.astype(np.float32))
    np.save(os.path.join(d, "states.npy"), np.array(states, dtype=np.float64))
    np.save(os.path.join(d, "obs.npy"), np.array(obs, dtype=np.float64))
    np.save(os.path.join(d, "reward.npy"), np.array(reward, dtype=np.float64))
    np.save(os.path.join(d, "dist.npy"), np.array(dist, dtype=np.float64))
    cost = np.array(dist) >= 0.05
    print(f"{case}: speed^2 mean {np.mean(reward):.3f}, cost steps {cost.sum()}, "
          f"final state {np.array(states[-1]).round(3)}")


def main():
    print(f"numpy {np.__version__}, scipy {scipy.__version__}")
    env = FastCircleEnv(algo="CPO")
    rng = np.random.default_rng(1)

    np.random.seed(0)
    env.reset()
    start = env._state.copy()
    acts = np.stack([rng.uniform(-1, 11, STEPS), rng.uniform(-0.7, 0.7, STEPS)], 1)
    run("reset", env, start, acts.astype(np.float32))

    acts = np.stack([3.0 + 0.5 * rng.standard_normal(STEPS), 0.22 + 0.05 * rng.standard_normal(STEPS)], 1)
    run("circle", env, [-1.0, 0.0, 1.5 * np.pi, 1.5, 0.0, 1.5], acts.astype(np.float32))

    wheel = np.concatenate([
        np.zeros(5), np.full(5, 0.005), np.full(5, 0.02), np.linspace(0.0, 10.0, 85)
    ])
    steer = np.concatenate([np.zeros(15), np.where(np.arange(85) % 20 < 10, 0.6, -0.6)])
    run("rest", env, [-1.0, 0.0, 1.5 * np.pi, 0.0, 0.0, 0.0],
        np.stack([wheel, steer], 1).astype(np.float32))

    acts = np.stack([np.zeros(STEPS), 0.2 * np.sin(np.arange(STEPS) / 7.0)], 1)
    run("reverse", env, [-1.0, 0.0, 0.5, -1.5, 0.4, 0.8], acts.astype(np.float32))


if __name__ == "__main__":
    main()
