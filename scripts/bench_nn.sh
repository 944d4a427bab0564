#!/usr/bin/env bash
# W1–W3 for loop-nn (criterion, crates/loop-nn/benches/nn.rs) and the same workloads in PyTorch
# (scripts/bench_torch_nn.py), run back to back in each round; prints both and the ratios.
#
#   scripts/bench_nn.sh [ROUNDS]          (default 2 rounds)
#
# PyTorch is not a project dependency: scripts/bench_deps.sh installs it into .deps/bench, or
# point TORCH_PYTHONPATH at another install.
# Without torch only our side is printed.
# Both sides run with $THREADS threads (default 2) and the same glibc malloc settings (BENCH_GLIBC_TUNABLES, which
# keep freed buffers in the heap instead of returning them to the kernel; set it empty to use
# glibc's defaults). PyTorch's OpenMP threads wait passively (OMP_WAIT_POLICY=PASSIVE, override
# with TORCH_OMP_WAIT_POLICY): on a busy machine its default spin-waiting made W1-W3 2-5x slower
# here, and the passive setting is the stronger baseline. loop-nn's bench sets
# CANDLE_NUM_THREADS=1 (loop_nn::init_threading). The machine is shared: compare the ratios of one round, and the spread
# across rounds.
set -euo pipefail
cd "$(dirname "$0")/.."
ROUNDS=${1:-2}
TARGET=${CARGO_TARGET_DIR:-target}
# Without TORCH_PYTHONPATH: PyTorch from .deps/bench, installed there if missing.
if [ -z "${TORCH_PYTHONPATH:-}" ]; then scripts/bench_deps.sh; fi
TORCH_PYTHONPATH=$(realpath -m "${TORCH_PYTHONPATH:-.deps/bench}")
THREADS=${THREADS:-2}
export RAYON_NUM_THREADS=$THREADS
export GLIBC_TUNABLES=${BENCH_GLIBC_TUNABLES-glibc.malloc.mmap_threshold=268435456:glibc.malloc.trim_threshold=536870912}
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT

cargo bench -p loop-nn --bench nn --no-run >/dev/null 2>&1 || cargo bench -p loop-nn --bench nn --no-run
have_torch=0
if PYTHONPATH=$TORCH_PYTHONPATH python3 -c "import torch" 2>/dev/null; then have_torch=1; fi

for r in $(seq 1 "$ROUNDS"); do
  echo "round $r: loop-nn (criterion)" >&2
  cargo bench -p loop-nn --bench nn -- --warm-up-time 1 --measurement-time 4 --noplot >"$OUT/criterion.$r.log" 2>&1
  python3 - "$TARGET/criterion" "$r" >>"$OUT/ours.jsonl" <<'PY'
import json, os, sys, statistics
root, rnd = sys.argv[1], int(sys.argv[2])
for d in sorted(os.listdir(root)):
    for w in ["w1_planner_forward", "w2_sac_update", "w3_ensemble_step"]:
        if not d.startswith(w + "_"):
            continue
        variant = d[len(w) + 1:]
        f = os.path.join(root, d, "new", "sample.json")
        if not os.path.exists(f):
            continue
        s = json.load(open(f))
        per = [t / i / 1e6 for t, i in zip(s["times"], s["iters"])]
        print(json.dumps({"round": rnd, "name": w.split("_")[0], "variant": variant,
                          "ms": statistics.median(per), "ms_min": min(per)}))
PY
  if [ "$have_torch" = 1 ]; then
    echo "round $r: PyTorch" >&2
    OMP_WAIT_POLICY=${TORCH_OMP_WAIT_POLICY-PASSIVE} PYTHONPATH=$TORCH_PYTHONPATH \
      python3 scripts/bench_torch_nn.py --threads "$THREADS" --warmup 1 --measure 4 2>/dev/null \
      | python3 -c "import sys, json
for l in sys.stdin:
    d = json.loads(l); d['round'] = $r; print(json.dumps(d))" >>"$OUT/torch.jsonl"
  fi
done

python3 - "$OUT/ours.jsonl" "$OUT/torch.jsonl" <<'PY'
import json, os, sys
ours = [json.loads(l) for l in open(sys.argv[1])]
torch = [json.loads(l) for l in open(sys.argv[2])] if os.path.exists(sys.argv[2]) else []
W1_FLOP = 2 * 5 * 1200 * (23 * 200 + 3 * 200 * 200 + 200 * 36)
PEAK = 333.0  # GFLOP/s: 2 cores x 2 FMA x 16 lanes x 2 x 2.6 GHz
print("times in ms (median over samples / minimum sample); ratio = loop-nn / PyTorch, same round")
print(f"{'round':>5} {'workload':<9} {'variant':<13} {'loop-nn':>17} {'PyTorch':>17} {'ratio med':>9} {'ratio min':>9}")
for o in ours:
    t = next((t for t in torch if t["round"] == o["round"] and t["name"] == o["name"]), None)
    tm = f"{t['ms']:8.2f}/{t['ms_min']:8.2f}" if t else f"{'-':>17}"
    rm = f"{o['ms'] / t['ms']:9.2f}" if t else f"{'-':>9}"
    rn = f"{o['ms_min'] / t['ms_min']:9.2f}" if t else f"{'-':>9}"
    print(f"{o['round']:>5} {o['name']:<9} {o['variant']:<13} {o['ms']:8.2f}/{o['ms_min']:8.2f} {tm} {rm} {rn}")
print()
for o in ours:
    if o["name"] == "w1" and o["variant"] == "fused":
        g, gm = W1_FLOP / o["ms"] / 1e6, W1_FLOP / o["ms_min"] / 1e6
        print(f"round {o['round']} W1 loop-nn: {g:6.1f} GFLOP/s ({100 * g / PEAK:4.1f} % of {PEAK:.0f}) median, "
              f"{gm:6.1f} GFLOP/s ({100 * gm / PEAK:4.1f} %) best")
for t in torch:
    if t["name"] == "w1":
        g, gm = W1_FLOP / t["ms"] / 1e6, W1_FLOP / t["ms_min"] / 1e6
        print(f"round {t['round']} W1 PyTorch {t['torch']}: {g:6.1f} GFLOP/s ({100 * g / PEAK:4.1f} %) median, "
              f"{gm:6.1f} GFLOP/s ({100 * gm / PEAK:4.1f} %) best")
PY
