#!/usr/bin/env bash
# Installs what loop-rl's build, tests and quick start need on a fresh machine, into the project:
# Python packages (Gymnasium and MuJoCo wheels for reference data and the MuJoCo library) under
# .deps/py. Safe to run again: it skips what is already there.
set -euo pipefail
cd "$(dirname "$0")/.."

PY_DIR=.deps/py
PY_PACKAGES=("gymnasium==1.4.0" "mujoco==3.17.0" "numpy>=2")

if ! PYTHONPATH=$PY_DIR python3 -c "import gymnasium, mujoco, numpy; assert gymnasium.__version__ == '1.4.0' and mujoco.__version__ == '3.17.0'" 2>/dev/null; then
  echo "setup: installing ${PY_PACKAGES[*]} into $PY_DIR"
  python3 -m pip install --quiet --disable-pip-version-check --target "$PY_DIR" --upgrade "${PY_PACKAGES[@]}"
fi

for component in rustfmt clippy; do
  if ! cargo "${component/rustfmt/fmt}" --version >/dev/null 2>&1; then
    rustup component add "$component"
  fi
done
