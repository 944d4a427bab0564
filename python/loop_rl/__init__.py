"""loop-rl: LOOP (Learning Off-Policy with Online Planning, CoRL 2021) for Gymnasium users.

>>> import loop_rl, gymnasium
>>> env = gymnasium.make("loop_rl/HalfCheetah-v5")          # our tasks, registered on import
>>> run = loop_rl.train("Pendulum-v1", algo="loop-sac", steps=5000, seed=0)
>>> agent = loop_rl.load(run.run_dir)
>>> agent.act(env.reset(seed=0)[0])
"""

import os as _os

# candle's own elementwise pool fights rayon's for the cores (see loop_nn::init_threading);
# set before the extension starts any thread.
_os.environ.setdefault("CANDLE_NUM_THREADS", "1")

from . import _core  # noqa: E402
from ._adapter import EnvCallError, EnvOutputError  # noqa: E402
from ._metrics import read_metrics  # noqa: E402
from .agent import Agent, DynamicsModel, load  # noqa: E402
from .data import qlearning_dataset, read_dataset, write_dataset  # noqa: E402
from .envs import LoopEnv, register_all, task_ids  # noqa: E402
from .training import RunResult, train  # noqa: E402

__version__ = _core.__version__

register_all()

__all__ = [
    "Agent",
    "DynamicsModel",
    "EnvCallError",
    "EnvOutputError",
    "LoopEnv",
    "RunResult",
    "load",
    "qlearning_dataset",
    "read_dataset",
    "read_metrics",
    "task_ids",
    "train",
    "write_dataset",
]
