"""Stable-Baselines3 SAC throughput on Gymnasium's HalfCheetah-v5 (CPU, one torch thread).

Measures environment steps per second of SB3's SAC while it trains, as an outside reference
for loop-rl's own SAC. Only the steps after ``--warmup`` are timed; the default warmup is
``learning_starts + 500``, so the timed window holds nothing but steps that are each followed
by a gradient update (no uniform-random start phase, no first-update overheads).

How to run (``scripts/bench_python.sh`` installs PyTorch and stable-baselines3 into .deps/bench
and runs this from ``bindings.py``; gymnasium 1.4.0, mujoco and numpy are the project's own, in
.deps/py)::

    PYTHONPATH=.deps/bench:.deps/py python3 python/benches/sb3_sac.py --steps 3000

It prints one JSON line, e.g.::

    {"impl": "sb3-sac", "env": "HalfCheetah-v5", "steps_timed": 1500, "seconds": ...,
     "env_steps_per_s": ..., "torch": "...", "sb3": "...", "threads": 1, ...}

Hyperparameters mirror ``SacConfig::default()`` in crates/loop-rl/src/config/sections.rs:

=================================  =========================================================
loop-rl ``SacConfig`` field        SB3 ``SAC(...)`` argument
=================================  =========================================================
actor_hidden = [256, 256]          policy_kwargs.net_arch["pi"] = [256, 256] (ReLU, SB3's
                                   default activation for SAC)
critic_hidden = [256, 256]         policy_kwargs.net_arch["qf"] = [256, 256], n_critics = 2
                                   (loop-rl's twin critics)
actor_lr = critic_lr = alpha_lr    learning_rate = 3e-4 (SB3 uses one rate for the actor,
  = 3e-4                           critic and entropy-coefficient Adam optimisers)
batch_size = 256                   batch_size = 256
buffer_size = 1_000_000            buffer_size = 1_000_000
gamma = 0.99                       gamma = 0.99
tau = 0.005                        tau = 0.005
start_steps = 1_000                learning_starts = 1_000 (uniform-random actions and no
                                   updates before it, as in loop-rl's SacAgent)
updates_per_step = 1.0             train_freq = 1, gradient_steps = 1
learn_alpha = true,                ent_coef = "auto" (learned, initial value 1.0, i.e.
  init_log_alpha = 0.0             log alpha = 0)
target_entropy_scale = 1.0         target_entropy = "auto" (= -|A|)
=================================  =========================================================

Options: ``--steps N`` total environment steps (default 3000), ``--warmup N`` steps left out
of the timing (default learning_starts + 500 = 1500), ``--seed S`` (default 0).
"""

import argparse
import json
import os
import sys
import time

# One thread everywhere: set before numpy / torch load their thread pools.
for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import gymnasium as gym  # noqa: E402
import torch  # noqa: E402
import stable_baselines3  # noqa: E402
from stable_baselines3 import SAC  # noqa: E402
from stable_baselines3.common.callbacks import BaseCallback  # noqa: E402

ENV_ID = "HalfCheetah-v5"

# loop-rl SacConfig::default() (crates/loop-rl/src/config/sections.rs).
HIDDEN = [256, 256]  # actor_hidden, critic_hidden
LEARNING_RATE = 3e-4  # actor_lr, critic_lr, alpha_lr
BATCH_SIZE = 256  # batch_size
BUFFER_SIZE = 1_000_000  # buffer_size
GAMMA = 0.99  # gamma
TAU = 0.005  # tau
LEARNING_STARTS = 1_000  # start_steps
GRADIENT_STEPS = 1  # updates_per_step = 1.0


class StepTimer(BaseCallback):
    """Stamps time.perf_counter() at the env step numbered ``start`` and at ``end``.

    SB3 calls ``_on_step`` right after each environment step, before that step's gradient
    update, so the window (start, end] holds exactly ``end - start`` environment steps and
    ``end - start`` gradient updates (those of steps start .. end-1).
    """

    def __init__(self, start: int, end: int):
        super().__init__(verbose=0)
        self.start = start
        self.end = end
        self.t_start = None
        self.t_end = None

    def _on_step(self) -> bool:
        n = self.num_timesteps
        if n == self.start:
            self.t_start = time.perf_counter()
        if n == self.end:
            self.t_end = time.perf_counter()
        return True


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=3000, help="total environment steps")
    parser.add_argument(
        "--warmup",
        type=int,
        default=LEARNING_STARTS + 500,
        help="steps excluded from the timing (default learning_starts + 500)",
    )
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if not 0 < args.warmup < args.steps:
        parser.error("need 0 < --warmup < --steps")
    if args.warmup < LEARNING_STARTS:
        print(
            f"warning: --warmup {args.warmup} < learning_starts {LEARNING_STARTS}: the timing "
            "includes random-action steps without updates",
            file=sys.stderr,
        )

    torch.set_num_threads(1)
    try:
        torch.set_num_interop_threads(1)
    except RuntimeError:
        pass  # already set

    env = gym.make(ENV_ID)
    model = SAC(
        "MlpPolicy",
        env,
        learning_rate=LEARNING_RATE,
        buffer_size=BUFFER_SIZE,
        learning_starts=LEARNING_STARTS,
        batch_size=BATCH_SIZE,
        tau=TAU,
        gamma=GAMMA,
        train_freq=1,
        gradient_steps=GRADIENT_STEPS,
        ent_coef="auto",
        target_entropy="auto",
        policy_kwargs=dict(
            net_arch=dict(pi=list(HIDDEN), qf=list(HIDDEN)),
            activation_fn=torch.nn.ReLU,
            n_critics=2,
        ),
        seed=args.seed,
        device="cpu",
        verbose=0,
    )

    timer = StepTimer(args.warmup, args.steps)
    model.learn(total_timesteps=args.steps, callback=timer, progress_bar=False)
    env.close()
    if timer.t_start is None or timer.t_end is None:
        print("error: the timer missed its steps", file=sys.stderr)
        return 1

    steps_timed = args.steps - args.warmup
    seconds = timer.t_end - timer.t_start
    import mujoco
    import numpy

    print(
        json.dumps(
            {
                "impl": "sb3-sac",
                "env": ENV_ID,
                "steps_timed": steps_timed,
                "seconds": round(seconds, 4),
                "env_steps_per_s": round(steps_timed / seconds, 2),
                "torch": torch.__version__,
                "sb3": stable_baselines3.__version__,
                "threads": torch.get_num_threads(),
                "warmup": args.warmup,
                "steps": args.steps,
                "seed": args.seed,
                "gymnasium": gym.__version__,
                "mujoco": mujoco.__version__,
                "numpy": numpy.__version__,
                "python": sys.version.split()[0],
            }
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
