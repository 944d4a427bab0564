#!/usr/bin/env bash
# Builds the Python package (python/, its extension crates/loop-py) with maturin and installs it
# into the project's Python directory .deps/py, beside Gymnasium and MuJoCo (scripts/setup.sh
# installs those and maturin, then calls this). Use it with PYTHONPATH=.deps/py.
# The wheel is for this machine (its rpath names .deps/mujoco/lib): build it where it runs.
set -euo pipefail
cd "$(dirname "$0")/.."
WHEELS=.deps/wheels
rm -rf "$WHEELS"
(cd python && ../.deps/maturin/bin/maturin build --release --auditwheel skip --quiet -o "../$WHEELS")
python3 -m pip install --quiet --disable-pip-version-check --no-deps --target .deps/py --upgrade "$WHEELS"/loop_rl-*.whl
