#!/usr/bin/env bash
# Installs what only the benchmarks need, PyTorch 2.16.0 and Stable-Baselines3 2.9.2, into
# .deps/bench (never into the tests' .deps/py) unless they import from there already. PyPI's
# torch links its CUDA libraries even on a CPU-only machine (~4.5 GB in all); --no-deps keeps
# gymnasium and numpy the project's. Sourced or run by the scripts/bench_*.sh that compare with
# PyTorch; CI never runs it.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
BENCH=.deps/bench
if ! PYTHONPATH=$BENCH:.deps/py python3 -c "import torch, stable_baselines3" 2>/dev/null; then
  echo "bench: installing torch 2.16.0 and stable-baselines3 2.9.2 into $BENCH (--no-deps: gymnasium and numpy stay the project's)" >&2
  pip=(python3 -m pip install --quiet --disable-pip-version-check --no-deps --target "$BENCH")
  "${pip[@]}" "torch==2.16.0"
  # The CUDA libraries torch 2.16.0 links (its import needs them on a CPU-only machine too).
  "${pip[@]}" "nvidia-cuda-runtime==13.2.86.*" "nvidia-cuda-cupti==13.2.86.*" "nvidia-cuda-nvrtc==13.2.86.*" \
    "nvidia-cufft==12.2.0.57.*" "nvidia-cufile==1.17.1.22.*" "nvidia-cusparse==12.7.10.12.*" \
    "nvidia-nvjitlink>=13.2.86,<14" "nvidia-nvtx==13.2.86.*" nvidia-cublas==13.4.3.11 \
    nvidia-cusolver==12.2.0.11 nvidia-cudnn-cu13==9.28.1.4 nvidia-cusparselt-cu13==0.8.1.post1 \
    nvidia-nccl-cu13==2.32.3 nvidia-nvshmem-cu13==3.8.0
  "${pip[@]}" filelock sympy networkx jinja2 mpmath MarkupSafe cloudpickle "stable-baselines3==2.9.2"
fi
