#!/usr/bin/env python3
"""Stable-Baselines3's SAC with loop-rl's SAC hyperparameters, timed: env steps per second after
the random warm-up (learning_starts), with one torch thread. Prints one JSON line.

Needs stable-baselines3, torch and gymnasium[mujoco]==1.4.0 on PYTHONPATH (benchmarks only: CI
never installs torch). Run through scripts/bench_sac_speed.sh, which also times loop-rl.
"""
import argparse
import json
import time

import gymnasium as gym
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback


class Clock(BaseCallback):
    def __init__(self, start):
        super().__init__()
        self.start, self.t_start = start, None

    def _on_step(self):
        if self.num_timesteps == self.start:
            self.t_start = time.perf_counter()
        return True


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--env", default="HalfCheetah-v5")
    p.add_argument("--steps", type=int, default=3000)
    p.add_argument("--start", type=int, default=1000)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    env = gym.make(a.env)
    model = SAC(
        "MlpPolicy", env, learning_rate=3e-4, buffer_size=1_000_000, learning_starts=a.start,
        batch_size=256, tau=0.005, gamma=0.99, train_freq=1, gradient_steps=1, ent_coef="auto",
        policy_kwargs=dict(net_arch=[256, 256]), seed=a.seed, device="cpu", verbose=0,
    )
    clock = Clock(a.start)
    model.learn(total_timesteps=a.steps, callback=clock)
    elapsed = time.perf_counter() - clock.t_start
    print(json.dumps({"impl": "sb3", "env": a.env, "threads": a.threads,
                      "steps_timed": a.steps - a.start, "seconds": elapsed,
                      "env_steps_per_s": (a.steps - a.start) / elapsed}))


if __name__ == "__main__":
    main()
