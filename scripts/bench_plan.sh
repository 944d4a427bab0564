#!/usr/bin/env bash
# `loop-rl bench plan` (ARC, Table 3 settings, random networks) and the same planner arithmetic in
# PyTorch (scripts/bench_torch_plan.py), back to back in each round; prints both, the ratio, and
# our GFLOP/s beside this machine's matmul ceiling (a 1024^2 sgemm, measured by the same run).
#
#   scripts/bench_plan.sh [ROUNDS] [OBS,ACT]      (default 3 rounds, 17,6 = HalfCheetah)
#
# With BASE_REV=<commit> (built by scripts/bench_base.sh) or BIN_BASE=<loop-rl binary>, that
# binary's `bench plan` runs in each round too, and its time ratio is printed.
#
# PyTorch is not a project dependency: scripts/bench_deps.sh installs it into .deps/bench, or
# point TORCH_PYTHONPATH at another install. Both sides run with $THREADS threads (default 2) and the same glibc malloc settings as scripts/bench_nn.sh;
# PyTorch's OpenMP threads wait passively (OMP_WAIT_POLICY=PASSIVE), the stronger baseline on a
# busy machine. The machine is shared: compare the ratio within a round and its spread across
# rounds, not absolute numbers across runs.
set -euo pipefail
cd "$(dirname "$0")/.."
ROUNDS=${1:-3}
DIMS=${2:-17,6}
TARGET=${CARGO_TARGET_DIR:-target}
# Without TORCH_PYTHONPATH: PyTorch from .deps/bench, installed there if missing.
if [ -z "${TORCH_PYTHONPATH:-}" ]; then scripts/bench_deps.sh; fi
TORCH_PYTHONPATH=$(realpath -m "${TORCH_PYTHONPATH:-.deps/bench}")
THREADS=${THREADS:-2}
export RAYON_NUM_THREADS=$THREADS
export GLIBC_TUNABLES=${BENCH_GLIBC_TUNABLES-glibc.malloc.mmap_threshold=268435456:glibc.malloc.trim_threshold=536870912}

cargo build --release -p loop-rl --bin loop-rl >/dev/null 2>&1 || cargo build --release -p loop-rl --bin loop-rl
BIN="$TARGET/release/loop-rl"
have_torch=0
if PYTHONPATH=$TORCH_PYTHONPATH python3 -c "import torch" 2>/dev/null; then have_torch=1; fi

if [ -n "${BASE_REV:-}" ] && [ -z "${BIN_BASE:-}" ]; then BIN_BASE=$(scripts/bench_base.sh "$BASE_REV"); fi
BIN_BASE=${BIN_BASE:-}
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT
for r in $(seq 1 "$ROUNDS"); do
  "$BIN" bench plan --env-dims "$DIMS" --json >"$OUT/ours.$r.json"
  if [ -n "$BIN_BASE" ]; then "$BIN_BASE" bench plan --env-dims "$DIMS" --json >"$OUT/base.$r.json"; fi
  if [ "$have_torch" = 1 ]; then
    (cd "$OUT" && OMP_WAIT_POLICY=${TORCH_OMP_WAIT_POLICY-PASSIVE} PYTHONPATH=$TORCH_PYTHONPATH \
      python3 "$OLDPWD/scripts/bench_torch_plan.py" --env-dims "$DIMS" --threads "$THREADS" \
      2>/dev/null >"$OUT/torch.$r.json")
  fi
done

python3 - "$OUT" "$ROUNDS" "$have_torch" "$BIN_BASE" <<'PY'
import json, os, statistics, sys
out, rounds, have_torch, base = sys.argv[1], int(sys.argv[2]), sys.argv[3] == "1", sys.argv[4]
ratios, base_ratios = [], []
print(f"{'round':>5} {'ours hz':>8} {'ours ms':>8} {'GFLOP/s':>8} {'ceiling':>8} {'% ceil':>6} {'torch hz':>9} {'torch ms':>9} {'ours/torch time':>16}")
for r in range(1, rounds + 1):
    o = json.load(open(os.path.join(out, f"ours.{r}.json")))
    line = (f"{r:>5} {o['hz']:>8.2f} {o['ms_per_call']:>8.1f} {o['gflops']:>8.1f}"
            f" {o['matmul_ceiling_gflops']:>8.1f} {100 * o['ceiling_fraction']:>6.0f}")
    if have_torch:
        t = json.load(open(os.path.join(out, f"torch.{r}.json")))
        ratio = o["ms_per_call"] / t["ms_per_call"]
        ratios.append(ratio)
        line += f" {t['hz']:>9.2f} {t['ms_per_call']:>9.1f} {ratio:>16.2f}"
    if base:
        b = json.load(open(os.path.join(out, f"base.{r}.json")))
        base_ratios.append(o["ms_per_call"] / b["ms_per_call"])
        line += f"   base {b['ms_per_call']:.1f} ms, ours/base {base_ratios[-1]:.2f}"
    print(line)
if ratios:
    print(f"ours/torch time: median {statistics.median(ratios):.2f} (min {min(ratios):.2f}, max {max(ratios):.2f}) over {len(ratios)} rounds")
if base_ratios:
    print(f"ours/base time: median {statistics.median(base_ratios):.2f} (min {min(base_ratios):.2f}, max {max(base_ratios):.2f})")
fr = [json.load(open(os.path.join(out, f"ours.{r}.json")))["ceiling_fraction"] for r in range(1, rounds + 1)]
print(f"share of the matmul ceiling: median {100 * statistics.median(fr):.0f} % (min {100 * min(fr):.0f} %, max {100 * max(fr):.0f} %)")
PY
