"""loop-rl's tasks as Gymnasium environments: ``gymnasium.make("loop_rl/HalfCheetah-v5")``.

Each task of ``loop-rl env list`` is registered under the ``loop_rl`` namespace with its episode
length (Gymnasium's ``TimeLimit`` truncates it). The physics run in Rust (MuJoCo through
mujoco-rs, or the native tasks), so a trajectory here equals ``loop-rl env rollout`` bit for bit.
"""

from __future__ import annotations

from typing import Any, Optional

import gymnasium
import numpy as np

from . import _core

NAMESPACE = "loop_rl"


class LoopEnv(gymnasium.Env):
    """A registered loop-rl task (observations float64, actions float32, as in Gymnasium).

    ``info["cost"]`` carries the safety cost of each step on tasks with a constraint.
    ``render_mode="rgb_array"`` renders MuJoCo tasks headless (EGL), ``width`` x ``height``.
    """

    metadata: dict = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(
        self,
        task_id: str,
        render_mode: Optional[str] = None,
        width: int = 480,
        height: int = 480,
    ) -> None:
        info = _core.task_info(task_id)
        self.task_id = task_id
        self.has_cost = bool(info["cost"])
        self._native = _core.NativeEnv(task_id)
        self.observation_space = gymnasium.spaces.Box(
            low=np.asarray(info["obs_low"], dtype=np.float64),
            high=np.asarray(info["obs_high"], dtype=np.float64),
            dtype=np.float64,
        )
        self.action_space = gymnasium.spaces.Box(
            low=np.asarray(info["action_low"], dtype=np.float32),
            high=np.asarray(info["action_high"], dtype=np.float32),
            dtype=np.float32,
        )
        # Only the MuJoCo tasks have a scene to draw.
        self.metadata = {
            "render_modes": ["rgb_array"] if info["renderable"] else [],
            "render_fps": 1.0 / info["step_seconds"] if info["step_seconds"] else 30,
        }
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode={render_mode!r}: {task_id} renders "
                + ("'rgb_array' frames only" if info["renderable"] else "no frames (no MuJoCo scene)")
            )
        self.render_mode = render_mode
        self.width, self.height = width, height

    def reset(
        self, *, seed: Optional[int] = None, options: Optional[dict] = None
    ) -> tuple[np.ndarray, dict]:
        if seed is not None and not 0 <= seed < 2**64:
            raise ValueError(f"seed={seed}: a seed is an integer in [0, 2**64)")
        super().reset(seed=seed)
        return self._native.reset(seed), {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        a = np.ascontiguousarray(action, dtype=np.float32)
        if a.shape != self.action_space.shape:
            raise ValueError(
                f"action of shape {a.shape}; {self.task_id} takes shape {self.action_space.shape}"
            )
        obs, reward, cost, terminated, truncated = self._native.step(a)
        info = {"cost": cost} if self.has_cost else {}
        return obs, reward, terminated, truncated, info

    def render(self) -> Optional[np.ndarray]:
        if self.render_mode == "rgb_array":
            return self._native.render(self.width, self.height)
        return None

    def state(self) -> Optional[np.ndarray]:
        """The physical state (MuJoCo tasks: ``qpos ++ qvel``), or None."""
        return self._native.state()

    def set_state(self, state: Any) -> np.ndarray:
        """Sets the physical state; returns the observation of that state."""
        return self._native.set_state(np.ascontiguousarray(state, dtype=np.float64))


def task_ids() -> list[str]:
    """Every loop-rl task id (without the namespace), in ``loop-rl env list``'s order."""
    return [task for task, _, _ in _core.tasks()]


def register_all() -> None:
    """Registers every task as ``loop_rl/<id>`` (idempotent)."""
    for task, max_steps, _ in _core.tasks():
        env_id = f"{NAMESPACE}/{task}"
        if env_id in gymnasium.registry:
            continue
        gymnasium.register(
            id=env_id,
            entry_point="loop_rl.envs:LoopEnv",
            kwargs={"task_id": task},
            max_episode_steps=max_steps,
        )
