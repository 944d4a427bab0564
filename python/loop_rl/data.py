"""Offline datasets as D4RL's dicts of numpy arrays."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Optional, Union

import numpy as np

from . import _core

_CAST = {
    "observations": np.float32,
    "actions": np.float32,
    "rewards": np.float32,
    "next_observations": np.float32,
    "terminals": np.bool_,
    "timeouts": np.bool_,
}


def _existing(path: Union[str, Path]) -> str:
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"dataset {p} does not exist")
    return str(p)


def _cast(data: Mapping[str, Any]) -> dict:
    return {
        k: np.ascontiguousarray(np.asarray(v).astype(_CAST[k], copy=False))
        for k, v in data.items()
        if k in _CAST
    }


def read_dataset(path: Union[str, Path]) -> dict[str, np.ndarray]:
    """D4RL's dict (observations, actions, rewards, terminals, timeouts and, when the file has
    them, next_observations) from a D4RL .hdf5/.h5 file, a Minari dataset directory or .npz."""
    return _core.read_dataset(_existing(path))


def dataset_meta(path: Union[str, Path]) -> dict:
    """The dataset's metadata: task, kind, reference scores, provenance."""
    return _core.dataset_meta(_existing(path))


def qlearning_dataset(
    dataset: Union[str, Path, Mapping[str, Any]], next_obs: str = "auto"
) -> dict[str, np.ndarray]:
    """Q-learning transitions by the CLI's rule, as D4RL's ``qlearning_dataset``: every row but
    the last and the timeout rows; ``next_obs="auto"`` takes the file's next_observations when
    it has them, ``"shifted"`` the next row's observation."""
    if isinstance(dataset, Mapping):
        return _core.qlearning_dataset(_cast(dataset), next_obs)
    return _core.qlearning_dataset(_existing(dataset), next_obs)


def write_dataset(
    data: Mapping[str, Any],
    path: Union[str, Path],
    env_id: Optional[str] = None,
    kind: Optional[str] = None,
) -> None:
    """Writes D4RL's dict as .hdf5/.h5 (D4RL's layout) or .npz, recording the task and kind."""
    _core.write_dataset(_cast(data), str(path), env_id, kind)
