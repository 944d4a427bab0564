#!/usr/bin/env bash
# Creates the Python 3.11 virtual environment that scripts/safety_reference.py runs in: the
# reference Safety-Gymnasium 1.0.0 (SafetyPointGoal1-v0, SafetyCarGoal1-v0) on MuJoCo 2.3.3 and
# Gymnasium 0.28.1, which is what the wheel pins.
#
# Usage: scripts/safety_reference_setup.sh [VENV_DIR]   (default .deps/sg-ref, relative to the repo root)
#
# Why not `pip install safety-gymnasium==1.0.0`: the wheel also pins pygame==2.1.0 (no cp311 wheel,
# its sdist does not build here) and gymnasium-robotics==1.2.2 (which pulls in PettingZoo, Jinja2
# and the maze/multi-agent envs). Neither is used by the single-agent navigation tasks, so the wheel
# is installed with --no-deps, next to exact pins of what the Goal tasks do need:
#   * mujoco==2.3.3 and its deps (absl-py, glfw, PyOpenGL; glfw is imported by the agents at import
#     time but only initialised for on-screen rendering), numpy<2 (mujoco 2.3.3 is built on numpy 1.x);
#   * gymnasium==0.28.1 and its deps (jax-jumpy, cloudpickle, typing-extensions, Farama-Notifications);
#   * xmltodict, PyYAML, imageio (+ pillow).
# pygame is never imported by the package. gymnasium_robotics IS imported at `import safety_gymnasium`
# time (safety_gymnasium/__init__.py -> tasks/safe_multi_agent/safe_mujoco_multi.py does
# `from gymnasium_robotics.envs.multiagent_mujoco.mujoco_multi import MultiAgentMujocoEnv` and
# subclasses it). The workaround is a stub package `gymnasium_robotics` written into the venv's
# site-packages, whose MultiAgentMujocoEnv raises if anyone instantiates it (only the multi-agent
# `make_ma` envs would). Nothing in the Goal tasks touches it.
# A second workaround is a source patch: the wheel does not import on Python 3.11 at all (its asset
# dataclasses use numpy arrays as field defaults, which 3.11's dataclasses reject as unhashable:
# "ValueError: mutable default <class 'numpy.ndarray'> for field color is not allowed"). The patch
# appended to safety_gymnasium/assets/color.py is explained below; it changes no value.
#
# Safe to run again: it skips the install when the venv already imports everything at the pinned
# versions.
set -euo pipefail
cd "$(dirname "$0")/.."

VENV=${1:-.deps/sg-ref}
PYTHON=${PYTHON:-python3.11}
# SG_WHEEL_DIR may name a directory of already downloaded wheels; otherwise pip fetches from PyPI.
WHEEL_DIR=${SG_WHEEL_DIR:-}

SG_PKG="safety-gymnasium==1.0.0"
PINNED=(
  "mujoco==2.3.3"
  "absl-py==2.5.1"
  "glfw==2.11.0"
  "PyOpenGL==3.1.10"
  "numpy==1.26.4"
  "gymnasium==0.28.1"
  "jax-jumpy==1.0.0"
  "cloudpickle==3.1.3"
  "typing_extensions==4.16.0"
  "Farama-Notifications==0.0.6"
  "xmltodict==1.1.1"
  "PyYAML==6.0.4"
  "imageio==2.38.2"
  "pillow==13.0.0"
)

CHECK='
import importlib.metadata as md
import safety_gymnasium, mujoco, gymnasium, numpy
assert md.version("safety-gymnasium") == "1.0.0", md.version("safety-gymnasium")
assert mujoco.__version__ == "2.3.3", mujoco.__version__
assert gymnasium.__version__ == "0.28.1", gymnasium.__version__
assert numpy.__version__ == "1.26.4", numpy.__version__
'

if [ -x "$VENV/bin/python" ] && "$VENV/bin/python" -c "$CHECK" 2>/dev/null; then
  echo "safety_reference_setup: $VENV is already set up"
  exit 0
fi

if [ ! -x "$VENV/bin/python" ]; then
  echo "safety_reference_setup: creating $VENV with $PYTHON"
  "$PYTHON" -m venv "$VENV"
fi
"$VENV/bin/python" -c 'import sys; assert sys.version_info[:2] == (3, 11), sys.version' \
  || { echo "safety_reference_setup: $VENV is not Python 3.11" >&2; exit 1; }

FIND_LINKS=()
if [ -n "$WHEEL_DIR" ] && [ -d "$WHEEL_DIR" ]; then FIND_LINKS=(--find-links "$WHEEL_DIR"); fi
PIP=("$VENV/bin/python" -m pip install --quiet --disable-pip-version-check "${FIND_LINKS[@]}")

echo "safety_reference_setup: installing ${PINNED[*]}"
"${PIP[@]}" "${PINNED[@]}"
echo "safety_reference_setup: installing $SG_PKG --no-deps"
"${PIP[@]}" --no-deps "$SG_PKG"

# Stub for gymnasium_robotics (see the header).
SITE=$("$VENV/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')
STUB="$SITE/gymnasium_robotics"
if [ ! -f "$STUB/STUB" ]; then
  echo "safety_reference_setup: writing the gymnasium_robotics stub into $STUB"
  mkdir -p "$STUB/envs/multiagent_mujoco"
  echo "Stub written by loop-rl scripts/safety_reference_setup.sh; not the real gymnasium-robotics." > "$STUB/STUB"
  printf '"""Stub (loop-rl scripts/safety_reference_setup.sh): only lets `import safety_gymnasium` work."""\n' > "$STUB/__init__.py"
  printf '' > "$STUB/envs/__init__.py"
  printf '' > "$STUB/envs/multiagent_mujoco/__init__.py"
  cat > "$STUB/envs/multiagent_mujoco/mujoco_multi.py" <<'EOF'
"""Stub (loop-rl scripts/safety_reference_setup.sh) for gymnasium_robotics' multi-agent MuJoCo env.

safety_gymnasium 1.0.0 subclasses this at import time; its single-agent tasks never instantiate it.
"""


class MultiAgentMujocoEnv:
    def __init__(self, *args, **kwargs):
        raise ImportError("gymnasium_robotics is stubbed in this venv (multi-agent envs are unavailable)")
EOF
fi

# Python 3.11 patch (see the header): dataclasses in 3.11 reject field defaults whose class is
# unhashable, and numpy arrays are; safety_gymnasium/assets/color.py's COLOR values are used as
# dataclass defaults (`color: np.array = COLOR['goal']`, ...). The patch views each COLOR array as
# an ndarray subclass that has object identity hashing. Values, dtype and arithmetic are unchanged,
# and common_utils.convert() turns it back into a plain array (np.asarray) when writing the XML.
COLOR_PY="$SITE/safety_gymnasium/assets/color.py"
if ! grep -q "loop-rl py311 patch" "$COLOR_PY"; then
  echo "safety_reference_setup: patching $COLOR_PY for Python 3.11 dataclasses"
  cat >> "$COLOR_PY" <<'EOF'


# loop-rl py311 patch (scripts/safety_reference_setup.sh): Python >= 3.11 dataclasses refuse
# unhashable defaults; give the COLOR arrays identity hashing. Values are unchanged.
class _HashableArray(np.ndarray):
    __hash__ = object.__hash__


COLOR = {_k: _v.view(_HashableArray) for _k, _v in COLOR.items()}
EOF
fi

"$VENV/bin/python" -c "$CHECK
import safety_gymnasium
env = safety_gymnasium.make('SafetyPointGoal1-v0')
env.reset(seed=0)
env.close()
print('safety_reference_setup: ok:', md.version('safety-gymnasium'), 'mujoco', mujoco.__version__, 'gymnasium', gymnasium.__version__)
"
