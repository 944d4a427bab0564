"""The checks between a user's Gymnasium environment and the Rust loop.

Rust steps the environment through an :class:`EnvAdapter`, which calls the environment (and the
user's ``termination_fn`` / ``cost_fn``) and checks every output before Rust sees it: a wrong
shape, dtype or a non-finite value, a non-bool flag, or an exception stops the run with an
error that names what was wrong (Rust adds the step and the checkpoint that is kept).
"""

from __future__ import annotations

import numbers
from typing import Any, Callable, Optional

import gymnasium
import numpy as np


class EnvOutputError(ValueError):
    """An environment (or a user function) returned something loop-rl cannot learn from."""


class EnvCallError(RuntimeError):
    """An environment (or a user function) raised; the original exception is the cause."""


def _box(space: Any, what: str, need_bounds: bool) -> gymnasium.spaces.Box:
    if not isinstance(space, gymnasium.spaces.Box) or len(space.shape) != 1:
        raise ValueError(
            f"loop-rl needs a 1-D gymnasium.spaces.Box {what} space, the environment has {space!r}; "
            + (
                "wrap it in gymnasium.wrappers.FlattenObservation"
                if what == "observation"
                else "use a continuous (Box) action space of shape (n,)"
            )
        )
    if not np.issubdtype(space.dtype, np.floating):
        raise ValueError(f"the {what} space has dtype {space.dtype}; loop-rl needs a float Box")
    if need_bounds and not (np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))):
        raise ValueError(
            f"the action space {space!r} has infinite bounds; planners and the tanh-squashed actor "
            "need finite ones (wrap it in gymnasium.wrappers.RescaleAction or clip it)"
        )
    return space


def _env_name(env: gymnasium.Env) -> str:
    if env.spec is not None:
        return env.spec.id
    return type(env.unwrapped).__name__


class EnvAdapter:
    """One environment instance as Rust sees it (see the module's docstring)."""

    def __init__(
        self,
        env: gymnasium.Env,
        *,
        role: str,
        termination_fn: Optional[Callable[[np.ndarray], Any]] = None,
        cost_fn: Optional[Callable[[np.ndarray], Any]] = None,
        max_episode_steps: Optional[int] = None,
    ) -> None:
        if not isinstance(env, gymnasium.Env):
            raise TypeError(
                f"{role}: expected a gymnasium.Env (or a task id string), got {type(env).__name__}"
            )
        from .envs import LoopEnv

        self.env = env
        self.role = role
        obs_space = _box(env.observation_space, "observation", need_bounds=False)
        act_space = _box(env.action_space, "action", need_bounds=True)
        self.obs_shape = obs_space.shape
        self.obs_dtype = obs_space.dtype
        self.obs_low = [float(v) for v in obs_space.low]
        self.obs_high = [float(v) for v in obs_space.high]
        self.action_low = [float(v) for v in act_space.low]
        self.action_high = [float(v) for v in act_space.high]
        self.termination_fn = termination_fn
        self.cost_fn = cost_fn
        for fn, name in ((termination_fn, "termination_fn"), (cost_fn, "cost_fn")):
            if fn is not None and not callable(fn):
                raise TypeError(f"{name} must be callable (obs_batch -> array), got {fn!r}")
        own = env.spec.max_episode_steps if env.spec is not None else None
        if own is not None and max_episode_steps is not None and own != max_episode_steps:
            raise ValueError(
                f"max_episode_steps={max_episode_steps}, but the environment already truncates at "
                f"{own} (its TimeLimit): drop max_episode_steps or make the env with "
                f"max_episode_steps={max_episode_steps}"
            )
        self.own_time_limit = own is not None
        self.max_episode_steps = own if own is not None else max_episode_steps
        if self.max_episode_steps is None:
            raise ValueError(
                f"{_env_name(env)} has no time limit (env.spec.max_episode_steps is None): pass "
                "max_episode_steps=N, or make it with gymnasium.make(..., max_episode_steps=N); "
                "evaluation needs episodes that end"
            )
        unwrapped = env.unwrapped
        self.native_task = unwrapped.task_id if isinstance(unwrapped, LoopEnv) else None
        native_cost = isinstance(unwrapped, LoopEnv) and unwrapped.has_cost
        self.has_cost = cost_fn is not None or native_cost
        self.has_task_fns = termination_fn is not None or cost_fn is not None
        self.name = "python:" + _env_name(env)
        self.source = (
            f"gymnasium {gymnasium.__version__}: "
            f"{type(unwrapped).__module__}.{type(unwrapped).__qualname__}"
        )

    def _call(self, what: str, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except Exception as e:  # the user's code: reported with its type, kept as the cause
            raise EnvCallError(f"{self.role} {what} raised {type(e).__name__}: {e}") from e

    def _obs(self, obs: Any, what: str) -> np.ndarray:
        shape, dtype = self.obs_shape, self.obs_dtype
        if not isinstance(obs, np.ndarray):
            raise EnvOutputError(
                f"{self.role} {what} returned an observation of type {type(obs).__name__}; "
                f"return a numpy array of shape {shape} and dtype {dtype} (the observation space)"
            )
        if obs.shape != shape:
            raise EnvOutputError(
                f"{self.role} {what} returned an observation of shape {obs.shape}; the "
                f"observation space has shape {shape}"
            )
        if obs.dtype != dtype:
            raise EnvOutputError(
                f"{self.role} {what} returned an observation of dtype {obs.dtype}; the "
                f"observation space has dtype {dtype} (cast it, or declare the space's dtype)"
            )
        bad = ~np.isfinite(obs)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise EnvOutputError(
                f"{self.role} {what} returned a non-finite observation ({obs[i]} at index {i})"
            )
        return np.ascontiguousarray(obs, dtype=np.float64)

    def reset(self, seed: Optional[int]) -> np.ndarray:
        out = self._call(f"env.reset(seed={seed})", self.env.reset, seed=seed)
        if not isinstance(out, tuple) or len(out) != 2:
            raise EnvOutputError(
                f"{self.role} env.reset must return (obs, info) (Gymnasium's API), got "
                f"{type(out).__name__}"
            )
        return self._obs(out[0], "env.reset")

    def step(self, action: np.ndarray) -> tuple:
        out = self._call("env.step", self.env.step, action)
        if not isinstance(out, tuple) or len(out) != 5:
            raise EnvOutputError(
                f"{self.role} env.step must return (obs, reward, terminated, truncated, info) "
                f"(Gymnasium's API), got {type(out).__name__}"
                + (f" of {len(out)} items" if isinstance(out, tuple) else "")
            )
        obs, reward, terminated, truncated, info = out
        obs = self._obs(obs, "env.step")
        if isinstance(reward, (bool, np.bool_)) or not isinstance(reward, numbers.Real):
            raise EnvOutputError(
                f"{self.role} env.step returned a reward of type {type(reward).__name__}; "
                "it must be a real number"
            )
        reward = float(reward)
        if not np.isfinite(reward):
            raise EnvOutputError(f"{self.role} env.step returned a non-finite reward ({reward})")
        for flag, name in ((terminated, "terminated"), (truncated, "truncated")):
            if not isinstance(flag, (bool, np.bool_)):
                raise EnvOutputError(
                    f"{self.role} env.step returned {name}={flag!r} of type "
                    f"{type(flag).__name__}; it must be a bool (Gymnasium keeps terminated and "
                    "truncated apart)"
                )
        cost = 0.0
        if isinstance(info, dict) and "cost" in info:
            cost = info["cost"]
            if isinstance(cost, (bool, np.bool_)) or not isinstance(cost, numbers.Real):
                raise EnvOutputError(
                    f"{self.role} env.step's info['cost'] is of type {type(cost).__name__}; it "
                    "must be a real number"
                )
            cost = float(cost)
            if not np.isfinite(cost):
                raise EnvOutputError(f"{self.role} env.step's info['cost'] is not finite ({cost})")
        elif self.cost_fn is not None:
            cost = float(self.cost(obs[None, :].astype(np.float32))[0])
        return obs, reward, cost, bool(terminated), bool(truncated)

    def _batch_fn(
        self, fn: Optional[Callable], name: str, obs: np.ndarray, dtype: type
    ) -> np.ndarray:
        rows = obs.shape[0]
        if fn is None:
            return np.zeros(rows, dtype=dtype)
        out = np.asarray(self._call(name, fn, obs))
        if out.shape != (rows,):
            raise EnvOutputError(
                f"{name} returned an array of shape {out.shape} for {rows} observations; it "
                f"must return shape ({rows},)"
            )
        if dtype is np.bool_ and out.dtype != np.bool_:
            raise EnvOutputError(f"{name} returned dtype {out.dtype}; it must return a bool array")
        if dtype is np.float32:
            if not np.issubdtype(out.dtype, np.number) or out.dtype == np.bool_:
                raise EnvOutputError(f"{name} returned dtype {out.dtype}; it must return floats")
            out = out.astype(np.float32)
            if not np.all(np.isfinite(out)):
                raise EnvOutputError(f"{name} returned a non-finite cost")
        return np.ascontiguousarray(out, dtype=dtype)

    def is_terminal(self, obs: np.ndarray) -> np.ndarray:
        """``termination_fn`` on a batch of predicted observations ``[rows, obs_dim]``."""
        return self._batch_fn(self.termination_fn, "termination_fn", obs, np.bool_)

    def cost(self, obs: np.ndarray) -> np.ndarray:
        """``cost_fn`` on a batch of predicted observations ``[rows, obs_dim]``."""
        return self._batch_fn(self.cost_fn, "cost_fn", obs, np.float32)
