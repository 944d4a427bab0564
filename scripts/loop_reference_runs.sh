#!/usr/bin/env bash
# The documented LOOP-SAC runs of the LOOP-SAC issue, next to the SAC ones of
# scripts/sac_reference_runs.sh (same seeds, steps and evaluation schedule): Pendulum-v1 and
# InvertedPendulum-v5 for 10k steps with seeds 0-2, HalfCheetah-v5 for 30k steps with seed 0.
# Each run uses one thread; JOBS runs go in parallel. Results: OUT/<task>/<algo>/<seed>/; then
# `loop-rl report` tabulates returns at 2k/5k/10k steps and the first step reaching -200
# (Pendulum) and 1000 (InvertedPendulum) for every run under OUT (and under SAC_OUT, when given).
#
# usage: scripts/loop_reference_runs.sh [OUT=runs/loop-reference] [JOBS=2] [SAC_OUT]
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-runs/loop-reference}
JOBS=${2:-2}
SAC_OUT=${3:-}
BIN=${LOOP_RL_BIN:-./target/release/loop-rl}
[ -x "$BIN" ] || { scripts/setup.sh && cargo build --release --locked -p loop-rl; }

runs=()
for seed in 0 1 2; do
  runs+=("Pendulum-v1 pendulum 10000 1000 5 $seed")
  # InvertedPendulum episodes last up to 1000 steps, each a planning call: 3 evaluation episodes.
  runs+=("InvertedPendulum-v5 invertedpendulum 10000 1000 3 $seed")
done
runs+=("HalfCheetah-v5 halfcheetah 30000 2500 1 0")

run_one() {
  read -r task preset steps every episodes seed <<<"$1"
  dir="$OUT/$task/loop-sac/$seed"
  [ -f "$dir/metrics.csv" ] && { echo "skip $dir (exists)"; return; }
  mkdir -p "$(dirname "$dir")"
  "$BIN" train --algo loop-sac --preset "$preset" --steps "$steps" --seed "$seed" --out "$dir" \
    --set run.eval_every="$every" --set run.eval_episodes="$episodes" --set run.threads=1 \
    --set run.log_every_s=60 > "$dir.log" 2>&1 || echo "FAILED: $dir (see $dir.log)"
  echo "finished $dir"
}
export -f run_one
export OUT BIN
printf '%s\n' "${runs[@]}" | xargs -P "$JOBS" -I{} bash -c 'run_one "{}"'

"$BIN" report "$OUT" ${SAC_OUT:+"$SAC_OUT"} --out "$OUT/report" --at 2000,5000,10000,20000,30000 \
  --reach Pendulum-v1=-200 --reach InvertedPendulum-v5=1000
