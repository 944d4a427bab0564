#!/usr/bin/env python3
"""Env-step throughput of Gymnasium 1.4.0's MuJoCo v5 tasks, for loop-envs' `env_step` benchmark.

Each round: `env.reset(seed=0)`, set the reference state (qpos, qvel) of
crates/loop-envs/testdata/mujoco/<id>/, then step its 1000 recorded float32 actions through
`gym.make(id, disable_env_checker=True)` (TimeLimit + OrderEnforcing). The time of the steps is
measured (not the reset); the physics is the same that loop-envs computes bit for bit.

Prints one JSON object: {"task": id, "steps": n, "steps_per_s": [per round]}.

Run: PYTHONPATH=.deps/py python3 scripts/bench_gymnasium_step.py --task Hopper-v5 --rounds 5
"""
import argparse
import json
import os
import time
import warnings

import gymnasium as gym
import numpy as np

warnings.filterwarnings("ignore")  # stepping past termination warns; both sides do it
DATA = os.path.abspath(
    os.path.join(os.path.dirname(__file__), "..", "crates", "loop-envs", "testdata", "mujoco")
)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--task", required=True)
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    d = os.path.join(DATA, args.task)
    qpos = np.load(os.path.join(d, "qpos.npy"))
    qvel = np.load(os.path.join(d, "qvel.npy"))
    actions = np.load(os.path.join(d, "actions.npy"))
    rows = list(actions)  # one float32 array per step, as a policy would hand them over
    env = gym.make(args.task, disable_env_checker=True)
    rates = []
    for _ in range(args.rounds + 1):  # the first round warms up
        env.reset(seed=0)
        env.unwrapped.set_state(qpos, qvel)
        start = time.perf_counter()
        for a in rows:
            env.step(a)
        rates.append(len(rows) / (time.perf_counter() - start))
    env.close()
    print(json.dumps({"task": args.task, "steps": len(rows), "steps_per_s": rates[1:]}))


if __name__ == "__main__":
    main()
