#!/usr/bin/env bash
# The dynamics ensemble's training, seconds per epoch (default model config: 7 members, 4x200
# SiLU, batch 256, hold-out evaluation included), in one round after another:
#   - `loop-rl bench fit`: this checkout's fused training step and its autograd reference;
#   - the same training in PyTorch (scripts/bench_torch_model_fit.py, on the same data);
#   - with BASE_REV=<commit>, that commit's fit on the same data, built in a git worktree by
#     scripts/bench_base.sh (its `loop-rl bench fit --path fused` if it has one, else its
#     `cargo bench --bench model_fit`, which is what commit 24e1cd6 has).
# and prints each round and the median ratios.
#
#   scripts/bench_fit.sh [ROUNDS] [ROWS] [OBS,ACT]    (default 3 rounds, 50000 rows, 17,6)
#
# PyTorch is not a project dependency: scripts/bench_deps.sh installs it into .deps/bench, or
# point TORCH_PYTHONPATH at another install. $THREADS threads on every side (default 2); PyTorch's OpenMP threads
# wait passively (the stronger baseline on a busy machine). EPOCHS (default 3) per timed fit.
# The machine is shared: compare the ratios within a round and their spread, not absolute times.
set -euo pipefail
cd "$(dirname "$0")/.."
ROUNDS=${1:-3}
ROWS=${2:-50000}
DIMS=${3:-17,6}
EPOCHS=${EPOCHS:-3}
THREADS=${THREADS:-2}
TARGET=${CARGO_TARGET_DIR:-target}
# Without TORCH_PYTHONPATH: PyTorch from .deps/bench, installed there if missing.
if [ -z "${TORCH_PYTHONPATH:-}" ]; then scripts/bench_deps.sh; fi
TORCH_PYTHONPATH=$(realpath -m "${TORCH_PYTHONPATH:-.deps/bench}")
export RAYON_NUM_THREADS=$THREADS

cargo build --release -p loop-rl --bin loop-rl >/dev/null 2>&1 || cargo build --release -p loop-rl --bin loop-rl
BIN="$TARGET/release/loop-rl"
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT
"$BIN" bench fit --rows "$ROWS" --dims "$DIMS" --epochs 1 --path fused --write-data "$OUT/data" >/dev/null

have_torch=0
if PYTHONPATH=$TORCH_PYTHONPATH python3 -c "import torch" 2>/dev/null; then have_torch=1; fi
[ "$have_torch" = 1 ] || echo "PyTorch not importable from TORCH_PYTHONPATH=$TORCH_PYTHONPATH: skipping it" >&2

# The baseline commit's runner: prints its seconds per epoch.
base_cmd=""
if [ -n "${BASE_REV:-}" ]; then
  # The baseline's worktree and loop-rl binary (scripts/bench_base.sh builds both once).
  BIN_BASE=$(scripts/bench_base.sh "$BASE_REV")
  WT=$(realpath "$(dirname "$BIN_BASE")/../..")
  if "$BIN_BASE" bench fit --help >/dev/null 2>&1; then
    base_cmd="base_bench_fit"
  else
    (cd "$WT" && CARGO_TARGET_DIR="$WT/target" cargo bench -p loop-rl --bench model_fit --no-run >/dev/null)
    base_cmd="base_model_fit"
  fi
fi
base_bench_fit() {
  "$BIN_BASE" bench fit --rows "$ROWS" --dims "$DIMS" --epochs "$EPOCHS" --path fused --json \
    | python3 -c "import json, sys; print(json.load(sys.stdin)['fused']['seconds_per_epoch'])"
}
base_model_fit() {
  # Its 3-epoch call; `--max-epochs 1` keeps its early-stopping call short (not reported).
  local bin
  bin=$(ls "$WT"/target/release/deps/model_fit-* | grep -v '\.d$' | head -1)
  [ "$DIMS" = "17,6" ] || { echo "model_fit has fixed 17,6 dims" >&2; exit 2; }
  (cd "$WT" && TORCH_PYTHONPATH=/nonexistent CARGO_TARGET_DIR="$OUT/base" "$bin" --rows "$ROWS" --threads "$THREADS" --max-epochs 1 2>/dev/null) \
    | awk '/^s\/epoch/ {print $(NF-2)}'
}

for r in $(seq 1 "$ROUNDS"); do
  echo "round $r" >&2
  "$BIN" bench fit --rows "$ROWS" --dims "$DIMS" --epochs "$EPOCHS" --json >"$OUT/ours.$r.json"
  if [ "$have_torch" = 1 ]; then
    OMP_WAIT_POLICY=${TORCH_OMP_WAIT_POLICY-PASSIVE} PYTHONPATH=$TORCH_PYTHONPATH \
      python3 scripts/bench_torch_model_fit.py --data "$OUT/data" --threads "$THREADS" \
      --fixed-epochs "$EPOCHS" --max-epochs "$EPOCHS" 2>/dev/null | tail -1 >"$OUT/torch.$r.json"
  fi
  if [ -n "$base_cmd" ]; then "$base_cmd" >"$OUT/base.$r.txt"; fi
done

python3 - "$OUT" "$ROUNDS" "$have_torch" "${BASE_REV:-}" <<'PY'
import json, os, statistics, sys
out, rounds, have_torch, base = sys.argv[1], int(sys.argv[2]), sys.argv[3] == "1", sys.argv[4]
print(f"seconds per epoch; ratios are time ratios within a round")
head = f"{'round':>5} {'fused':>7} {'ref':>7} {'GFLOP/s':>8} {'fused/ref':>9}"
if have_torch: head += f" {'torch':>7} {'fused/torch':>11}"
if base: head += f" {base[:10]:>10} {'fused/base':>10}"
print(head)
ratios = {"ref": [], "torch": [], "base": []}
for r in range(1, rounds + 1):
    o = json.load(open(os.path.join(out, f"ours.{r}.json")))
    f, ref = o["fused"]["seconds_per_epoch"], o["reference"]["seconds_per_epoch"]
    ratios["ref"].append(f / ref)
    line = f"{r:>5} {f:>7.3f} {ref:>7.3f} {o['fused']['gflops']:>8.1f} {f / ref:>9.2f}"
    if have_torch:
        t = json.load(open(os.path.join(out, f"torch.{r}.json")))["seconds_per_epoch"]
        ratios["torch"].append(f / t)
        line += f" {t:>7.3f} {f / t:>11.2f}"
    if base:
        b = float(open(os.path.join(out, f"base.{r}.txt")).read().split()[0])
        ratios["base"].append(f / b)
        line += f" {b:>10.3f} {f / b:>10.2f}"
    print(line)
for k, v in ratios.items():
    if v:
        print(f"fused/{k}: median {statistics.median(v):.2f} (min {min(v):.2f}, max {max(v):.2f}) over {len(v)} rounds")
PY
