"""Shared fixtures: the loop-rl CLI (for parity with `loop-rl env rollout`) and short configs."""

import os
import shutil
import warnings
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]

# Runs short enough for a test: evaluations of one episode, an early start of learning.
QUICK = {"run.eval_every": 200, "run.eval_episodes": 1, "sac.start_steps": 100}


def pytest_configure(config):
    # MuJoCo's XML compiler warns about Gymnasium's own models; not ours to fix.
    warnings.filterwarnings("ignore", message=".*settotalmass.*")


@pytest.fixture(scope="session")
def cli() -> Path:
    """The `loop-rl` binary: $LOOP_RL_BIN, else the workspace's debug or release build."""
    if os.environ.get("LOOP_RL_BIN"):
        return Path(os.environ["LOOP_RL_BIN"])
    for profile in ("debug", "release"):
        path = REPO / "target" / profile / "loop-rl"
        if path.is_file():
            return path
    found = shutil.which("loop-rl")
    if found:
        return Path(found)
    pytest.fail("no loop-rl binary: run `cargo build` first or set LOOP_RL_BIN")
