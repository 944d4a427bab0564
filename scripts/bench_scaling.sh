#!/usr/bin/env bash
# Thread scaling of a LOOP-SAC run (Pendulum-v1, STEPS steps, default 2000: random warm-up, fits,
# planning and SAC updates), environment steps per second three ways on this machine:
#   one run at run.threads = 1;
#   two runs side by side at run.threads = 1 each (their summed steps/s);
#   one run at run.threads = 2;
#   with another process keeping one core busy (a shell busy loop), one run at 1 thread and one at
#   2 threads, one after the other;
# then bench plan at 1 and 2 threads. Prints the ratios the performance issue asks for
# (side by side / one >= 1.8, two threads / one >= 1.5, two threads no slower than one when the
# other core is busy). Steps/s are whole-run (steps / wall s).
#
#   scripts/bench_scaling.sh [STEPS]
set -euo pipefail
cd "$(dirname "$0")/.."
STEPS=${1:-2000}
cargo build --release --locked -p loop-rl --bin loop-rl >/dev/null 2>&1 || cargo build --release --locked -p loop-rl --bin loop-rl
BIN=${CARGO_TARGET_DIR:-target}/release/loop-rl
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT

# one NAME THREADS: a run; prints its wall seconds.
one() {
  /usr/bin/time -f "%e" -o "$OUT/$1.time" "$BIN" train --preset pendulum --algo loop-sac --steps "$STEPS" \
    --seed 0 --out "$OUT/$1" --set "run.threads=$2" --set "run.eval_every=$STEPS" --set run.eval_episodes=1 \
    >/dev/null 2>&1
  cat "$OUT/$1.time"
}
t1=$(one single 1)
one left 1 >/dev/null & one right 1 >/dev/null; wait
tl=$(cat "$OUT/left.time"); tr=$(cat "$OUT/right.time")
t2=$(one double 2)
# A busy loop on one core (the scheduler places it), for as long as the two busy runs take.
bash -c 'while :; do :; done' &
busy=$!
trap 'kill $busy 2>/dev/null; rm -rf "$OUT"' EXIT
b1=$(one busy1 1)
b2=$(one busy2 2)
kill $busy
p1=$(RAYON_NUM_THREADS=1 "$BIN" bench plan --json)
p2=$(RAYON_NUM_THREADS=2 "$BIN" bench plan --json)
python3 - "$STEPS" "$t1" "$tl" "$tr" "$t2" "$b1" "$b2" "$p1" "$p2" <<'PY'
import json, sys
steps = int(sys.argv[1])
t1, tl, tr, t2, b1, b2 = map(float, sys.argv[2:8])
p1, p2 = json.loads(sys.argv[8]), json.loads(sys.argv[9])
one, side, two = steps / t1, steps / tl + steps / tr, steps / t2
print(f"LOOP-SAC Pendulum-v1, {steps} steps, env steps/s (whole run)")
print(f"  one run, 1 thread            {one:8.2f}")
print(f"  two runs side by side, 1 each {side:8.2f}   {side / one:.2f}x one run (goal >= 1.8)")
print(f"  one run, 2 threads            {two:8.2f}   {two / one:.2f}x one thread (goal >= 1.5)")
busy1, busy2 = steps / b1, steps / b2
print(f"  the other core busy: 1 thread {busy1:8.2f}, 2 threads {busy2:8.2f}   {busy2 / busy1:.2f}x (goal >= 1)")
print(f"bench plan: 1 thread {p1['hz']:.2f} Hz, 2 threads {p2['hz']:.2f} Hz ({p2['hz'] / p1['hz']:.2f}x); "
      f"{100 * p2['ceiling_fraction']:.0f} % of the 2-thread matmul ceiling ({p2['matmul_ceiling_gflops']:.0f} GFLOP/s)")
PY
