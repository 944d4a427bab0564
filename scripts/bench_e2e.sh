#!/usr/bin/env bash
# Whole-run speed, this checkout against a baseline commit (BASE_REV, default 24e1cd6: main when
# the performance issue was filed), one after the other on this machine:
#
#   quickstart  LOOP-SAC on Pendulum-v1, 5000 steps, the quick start's command (build excluded):
#               wall seconds, peak memory, the last evaluation return.
#   cheetah50k  LOOP-SAC on HalfCheetah-v5 at a 50k-step buffer with the spec's uncapped refits:
#               50,000 uniform-random steps, one refit to convergence on those 50k transitions
#               (model.train_every = 50000 puts it there and nowhere else), then 1000 steps of
#               planning and SAC updates. Steps per second at a 50k buffer with a refit every 250
#               steps (the spec's K_m) = 1 / (seconds per planning step + refit seconds / 250).
#   memory100k  peak memory of a LOOP-SAC HalfCheetah-v5 run holding 100k steps (this checkout
#               only; the goal is absolute): 100,000 uniform-random steps, one refit on all of them
#               (capped at 5 epochs: an epoch's buffers are the same at any epoch count), 1000
#               steps of planning and SAC, one evaluation episode, checkpoints with the buffer.
#
#   scripts/bench_e2e.sh [quickstart] [cheetah50k] [memory100k]      (default the first two)
#
# Each run's directory stays under $OUT (default target/bench-e2e) for a look at metrics.csv.
# THREADS (default: every core) is run.threads. The machine is shared: read the ratios.
set -euo pipefail
cd "$(dirname "$0")/.."
WHAT=${*:-quickstart cheetah50k}
BASE_REV=${BASE_REV:-24e1cd6}
THREADS=${THREADS:-$(nproc)}
OUT=${OUT:-target/bench-e2e}
mkdir -p "$OUT"
cargo build --release --locked -p loop-rl --bin loop-rl >/dev/null 2>&1 || cargo build --release --locked -p loop-rl --bin loop-rl
BIN_NEW=$(realpath "${CARGO_TARGET_DIR:-target}/release/loop-rl")
case " $WHAT " in *" quickstart "*|*" cheetah50k "*) BIN_BASE=${BIN_BASE:-$(scripts/bench_base.sh "$BASE_REV")} ;; esac

# run NAME BIN ARGS...: one `loop-rl train` with peak memory; prints "wall_s max_rss_kib".
run() {
  local name=$1 bin=$2
  shift 2
  rm -rf "${OUT:?}/$name"
  /usr/bin/time -f "%e %M" -o "$OUT/$name.time" "$bin" train --out "$OUT/$name" --set "run.threads=$THREADS" "$@" \
    >"$OUT/$name.log" 2>&1
  cat "$OUT/$name.time"
}

for w in $WHAT; do
  case $w in
    quickstart)
      for side in new base; do
        bin=$BIN_NEW; [ $side = base ] && bin=$BIN_BASE
        echo "quickstart $side: $(run "quickstart-$side" "$bin" --preset pendulum --algo loop-sac --steps 5000 --seed 0)" >&2
      done
      ;;
    cheetah50k)
      for side in new base; do
        bin=$BIN_NEW; [ $side = base ] && bin=$BIN_BASE
        echo "cheetah50k $side: $(run "cheetah50k-$side" "$bin" --env HalfCheetah-v5 --algo loop-sac --steps 51000 --seed 0 \
          --set sac.start_steps=50000 --set model.train_every=50000 --set run.eval_every=50000 --set run.eval_episodes=1)" >&2
      done
      ;;
    memory100k)
      echo "memory100k new: $(run memory100k-new "$BIN_NEW" --env HalfCheetah-v5 --algo loop-sac --steps 101000 --seed 0 \
        --set sac.start_steps=100000 --set model.train_every=100000 --set model.max_epochs=5 \
        --set run.eval_every=101000 --set run.eval_episodes=1)" >&2
      ;;
    *) echo "unknown benchmark $w (quickstart, cheetah50k, memory100k)" >&2; exit 2 ;;
  esac
done

python3 - "$OUT" "$WHAT" "$BASE_REV" <<'PY'
import csv, os, sys
out, what, base = sys.argv[1], sys.argv[2].split(), sys.argv[3]
def rows(name):
    with open(os.path.join(out, name, "metrics.csv")) as f:
        return list(csv.DictReader(f))
def timing(name):
    wall, rss = open(os.path.join(out, name + ".time")).read().split()[-2:]
    return float(wall), int(rss) / 1024
if {"quickstart", "cheetah50k"} & set(what):
    print(f"{'':<44} {'this':>10} {base[:10]:>10} {'this/base':>10}")
def line(label, a, b, fmt="{:>10.1f}"):
    print(f"{label:<44} {fmt.format(a)} {fmt.format(b)} {a / b:>10.2f}")
if "quickstart" in what:
    (wn, mn), (wb, mb) = timing("quickstart-new"), timing("quickstart-base")
    rn, rb = rows("quickstart-new"), rows("quickstart-base")
    line("quickstart wall s (LOOP-SAC Pendulum, 5000)", wn, wb)
    line("  peak memory MiB", mn, mb)
    print(f"{'  last eval_return':<44} {float(rn[-1]['eval_return']):>10.1f} {float(rb[-1]['eval_return']):>10.1f}")
    for col in ["plan_ms", "model_ms", "sac_ms"]:
        a = sum(float(r[col]) for r in rn if r.get(col)) / len(rn)
        b = sum(float(r[col]) for r in rb if r.get(col)) / len(rb)
        line(f"  {col} (mean over evaluation windows)", a, b, "{:>10.2f}")
if "cheetah50k" in what:
    def cheetah(name):
        r = rows(name)
        first, last = r[0], r[-1]
        fit_s = float(first["model_ms"]) * float(first["step"]) / 1e3
        step_s = 1.0 / float(last["env_steps_per_s"])
        return fit_s, float(first["model_epochs"]), step_s, 1.0 / (step_s + fit_s / 250.0), timing(name)[1]
    n, b = cheetah("cheetah50k-new"), cheetah("cheetah50k-base")
    line("cheetah 50k: refit on 50k rows, s", n[0], b[0])
    print(f"{'  its epochs (early stopping)':<44} {n[1]:>10.0f} {b[1]:>10.0f}")
    line("  ms per planning step (plan+SAC+env)", 1e3 * n[2], 1e3 * b[2], "{:>10.1f}")
    line("  env steps/s at a 50k buffer, refit/250", n[3], b[3], "{:>10.3f}")
    print(f"{'  this/base speed':<44} {n[3] / b[3]:>10.2f}x")
    line("  peak memory MiB", n[4], b[4])
if "memory100k" in what:
    wall, mib = timing("memory100k-new")
    print(f"{'memory100k: peak memory MiB (100k buffer)':<44} {mib:>10.1f}   ({wall:.0f} s wall)")
PY
