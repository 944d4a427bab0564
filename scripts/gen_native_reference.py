#!/usr/bin/env python3
"""Writes reference trajectories of Gymnasium 1.4.0's native tasks for loop-envs' parity test.

For each case: reset, set the physical state, apply a fixed action sequence (some actions beyond the
action bounds), and record obs [T+1, obs_dim] f64, reward [T] f64, terminated [T] bool and
truncated [T] bool. Stepping continues after a termination so that all T rows exist.

Run: PYTHONPATH=.deps/py python3 scripts/gen_native_reference.py
(scripts/setup.sh installs gymnasium==1.4.0 there.)
"""
import os
import warnings

import gymnasium as gym
import numpy as np

assert gym.__version__ == "1.4.0", f"need gymnasium 1.4.0, found {gym.__version__}"
warnings.filterwarnings("ignore")  # stepping past termination warns; we do it on purpose
OUT = os.path.join(os.path.dirname(__file__), "..", "crates", "loop-envs", "testdata", "native")


def rollout(env_id, state, actions):
    env = gym.make(env_id)
    env.reset(seed=0)
    env.unwrapped.state = np.array(state, dtype=np.float64)
    u = env.unwrapped
    # The observation of the set state, as reset() would return it (both tasks observe float32).
    first = u._get_obs() if hasattr(u, "_get_obs") else np.array(u.state, dtype=np.float32)
    obs = [np.asarray(first, dtype=np.float64)]
    rewards, terms, truncs = [], [], []
    for a in actions:
        o, r, te, tr, _ = env.step(a)
        obs.append(np.asarray(o, dtype=np.float64))
        rewards.append(float(r))
        terms.append(bool(te))
        truncs.append(bool(tr))
    return np.stack(obs), np.array(rewards), np.array(terms), np.array(truncs)


def write(env_id, name, state, actions):
    obs, rew, term, trunc = rollout(env_id, state, actions)
    d = os.path.join(OUT, env_id)
    os.makedirs(d, exist_ok=True)
    np.save(os.path.join(d, f"{name}_state.npy"), np.asarray(state, dtype=np.float64))
    np.save(os.path.join(d, f"{name}_actions.npy"), actions.astype(np.float32))
    np.save(os.path.join(d, f"{name}_obs.npy"), obs)
    np.save(os.path.join(d, f"{name}_reward.npy"), rew)
    np.save(os.path.join(d, f"{name}_terminated.npy"), term)
    np.save(os.path.join(d, f"{name}_truncated.npy"), trunc)
    print(f"{env_id} {name}: T={len(actions)} return={rew.sum():.4f} "
          f"terminated={int(term.sum())} truncated={int(trunc.sum())}")


def mountain_car_swing(start, steps, rng):
    """Closed-loop energy pumping recorded as a fixed action sequence: reaches the goal."""
    env = gym.make("MountainCarContinuous-v0")
    env.reset(seed=0)
    env.unwrapped.state = np.array(start, dtype=np.float64)
    actions = []
    vel = start[1]
    for t in range(steps):
        mag = 1.1 if t % 7 == 0 else rng.uniform(0.5, 1.0)  # every 7th action 10 % beyond bounds
        a = np.array([mag if vel >= 0 else -mag], dtype=np.float32)
        o, *_ = env.step(a)
        vel = o[1]
        actions.append(a)
    return np.stack(actions)


def main():
    rng = np.random.default_rng(20261212)
    # Pendulum-v1: 250 steps so that the 200-step time limit shows in `truncated`.
    for k, state in enumerate([[np.pi, 0.0], [0.3, -1.5], [-2.9, 7.5]]):
        actions = rng.uniform(-2.4, 2.4, size=(250, 1)).astype(np.float32)  # 20 % past the bounds
        write("Pendulum-v1", f"case{k}", state, actions)
    # MountainCarContinuous-v0: random actions, and one sequence that reaches the goal (reward
    # +100, terminated) and then keeps stepping past the 999-step limit.
    write("MountainCarContinuous-v0", "case0", [-0.5, 0.0],
          rng.uniform(-1.3, 1.3, size=(300, 1)).astype(np.float32))
    write("MountainCarContinuous-v0", "case1", [-1.2, -0.03],
          rng.uniform(-1.1, 1.1, size=(250, 1)).astype(np.float32))
    write("MountainCarContinuous-v0", "case2", [-0.55, 0.0], mountain_car_swing([-0.55, 0.0], 1010, rng))


if __name__ == "__main__":
    main()
