#!/usr/bin/env bash
# The Python bindings' benchmark (python/benches/bindings.py): env steps/s of loop-rl's SAC and
# LOOP-SAC on Gymnasium's Python HalfCheetah-v5 through the bindings vs the native task, and
# Stable-Baselines3's SAC on the same env, each in a fresh process, in one run. Benchmarks only:
# PyTorch (PyPI's build, with the CUDA libraries it links even on CPU: ~4.5 GB) and SB3 go into
# .deps/bench, never into the tests' .deps/py. Extra arguments go to bindings.py (--repeats N,
# --only sac|loop-sac, --python-env loop_rl/HalfCheetah-v5).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
scripts/bench_deps.sh
BENCH=.deps/bench
PYTHONPATH=.deps/py exec python3 -W ignore python/benches/bindings.py --sb3 "$BENCH" "$@"
