"""A run's metrics.csv as numpy columns."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np


def read_metrics(run_dir: "str | Path") -> dict[str, np.ndarray]:
    """Every column of ``run_dir/metrics.csv``: numbers as float64 (an empty cell is NaN), tag
    columns (``env``) as strings."""
    path = Path(run_dir) / "metrics.csv"
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist: is {run_dir} a loop-rl run directory?")
    with open(path, newline="") as f:
        rows = [r for r in csv.reader(f) if r and not r[0].startswith("#")]
    if not rows:
        raise ValueError(f"{path} is empty (no header)")
    header, body = rows[0], rows[1:]
    out: dict[str, np.ndarray] = {}
    for j, name in enumerate(header):
        cells = [r[j] if j < len(r) else "" for r in body]
        try:
            out[name] = np.array([float(c) if c != "" else np.nan for c in cells], dtype=np.float64)
        except ValueError:
            out[name] = np.array(cells, dtype=str)
    return out
