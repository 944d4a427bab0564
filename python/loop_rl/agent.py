"""``loop_rl.load``: a trained agent in a user's own evaluation loop."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Optional, Union

import gymnasium
import numpy as np

from . import _core
from ._adapter import EnvAdapter
from ._metrics import read_metrics


class DynamicsModel:
    """The agent's learned ensemble of probabilistic dynamics models."""

    def __init__(self, agent: "_core.Agent") -> None:
        self._agent = agent

    def predict(self, obs: Any, action: Any) -> tuple[np.ndarray, np.ndarray]:
        """Per member, the Gaussian of the next observation (and the reward, when the model
        learns it, as the last column): ``(mean, var)``, each ``[members, rows, obs_dim (+1)]``.
        ``obs`` / ``action``: one row or a batch ``[rows, dim]``."""
        return self._agent.predict(obs, action)

    @property
    def elites(self) -> list[int]:
        """The members that plan (the best on held-out data)."""
        return self._agent.elites()


class Agent:
    """A learner restored from a run's latest checkpoint (see :func:`load`)."""

    def __init__(self, core: "_core.Agent") -> None:
        self._core = core
        self.model: Optional[DynamicsModel] = DynamicsModel(core) if core.has_model else None

    def act(self, obs: Any, deterministic: bool = True) -> np.ndarray:
        """The action for one observation: LOOP plans with ARC through the ensemble
        (deterministic: the evaluation planner, as ``eval_return``; else the training planner's
        sampled action). Call :meth:`reset` when an episode starts (plans warm-start)."""
        return self._core.act(obs, deterministic)

    def reset(self) -> None:
        """Starts an episode: the next ``act`` plans without a warm start."""
        self._core.reset()

    def actor(self, obs: Any) -> np.ndarray:
        """The bare prior's deterministic action (no planning), one row or a batch."""
        return self._core.actor(obs)

    def q(self, obs: Any, action: Any, which: Optional[str] = None) -> Union[float, np.ndarray]:
        """The critic's value, one pair or a batch; ``which``: ``"min"``, ``"mean"`` or ``"q1"``
        of the twin critics (default: the planner's ``planner.terminal_q``)."""
        return self._core.q(obs, action, which)

    @property
    def metrics(self) -> dict[str, np.ndarray]:
        """The run's metrics.csv, a numpy array per column."""
        return read_metrics(self._core.run_dir)

    algo = property(lambda self: self._core.algo, doc="The algorithm (run.algo).")
    task = property(lambda self: self._core.task, doc="The task (env.id).")
    step = property(lambda self: self._core.step, doc="Steps of the loaded checkpoint.")
    eval_seed = property(
        lambda self: self._core.eval_seed,
        doc="The seed of the run's evaluation episode k - eval_seed + k (as in training).",
    )
    run_dir = property(lambda self: Path(self._core.run_dir), doc="The run directory.")
    checkpoint = property(lambda self: Path(self._core.checkpoint), doc="The checkpoint loaded.")
    config_toml = property(lambda self: self._core.config_toml, doc="The run's config (TOML).")

    def __repr__(self) -> str:
        return f"<loop_rl.Agent {self.algo} on {self.task} at step {self.step} ({self.run_dir})>"


def load(
    run_dir: Union[str, Path],
    env: Optional[gymnasium.Env] = None,
    *,
    termination_fn: Any = None,
    max_episode_steps: Optional[int] = None,
) -> Agent:
    """The agent of ``run_dir``, from its latest checkpoint. A run that trained on a Python
    environment needs that environment (``env=``) for its spaces and termination function."""
    path = Path(run_dir)
    if not path.exists():
        raise FileNotFoundError(f"run directory {path} does not exist")
    adapter = None
    if env is not None:
        adapter = EnvAdapter(
            env,
            role="env",
            termination_fn=termination_fn,
            max_episode_steps=max_episode_steps,
        )
    return Agent(_core.load(str(path), adapter))
