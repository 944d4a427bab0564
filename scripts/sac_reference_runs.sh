#!/usr/bin/env bash
# The documented SAC runs of the SAC issue: Pendulum-v1 and InvertedPendulum-v5 for 10k steps
# with seeds 0-2, HalfCheetah-v5 for 30k steps with seed 0. Each run uses one thread (as the SB3
# reference figures did); JOBS runs go in parallel. Results: OUT/<task>/sac/<seed>/ with
# metrics.csv and learning_curve.{png,svg}; then `loop-rl`'s metrics are summarised.
#
# usage: scripts/sac_reference_runs.sh [OUT=runs/sac-reference] [JOBS=2]
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-runs/sac-reference}
JOBS=${2:-2}
BIN=${LOOP_RL_BIN:-./target/release/loop-rl}
[ -x "$BIN" ] || { scripts/setup.sh && cargo build --release --locked -p loop-rl; }

runs=()
for seed in 0 1 2; do
  runs+=("Pendulum-v1 pendulum 10000 1000 $seed")
  runs+=("InvertedPendulum-v5 invertedpendulum 10000 1000 $seed")
done
runs+=("HalfCheetah-v5 halfcheetah 30000 2500 0")

run_one() {
  read -r task preset steps every seed <<<"$1"
  dir="$OUT/$task/sac/$seed"
  [ -f "$dir/metrics.csv" ] && { echo "skip $dir (exists)"; return; }
  "$BIN" train --algo sac --preset "$preset" --steps "$steps" --seed "$seed" --out "$dir" \
    --set run.eval_every="$every" --set run.eval_episodes=5 --set run.threads=1 \
    --set run.log_every_s=60 > "$dir.log" 2>&1 || echo "FAILED: $dir (see $dir.log)"
  echo "finished $dir"
}
export -f run_one
export OUT BIN
mkdir -p "$OUT"
printf '%s\n' "${runs[@]}" | xargs -P "$JOBS" -I{} bash -c 'mkdir -p "$OUT/$(echo {} | cut -d" " -f1)/sac"; run_one "{}"'

echo
echo "task,seed,step,eval_return,eval_return_std,env_steps_per_s"
for m in "$OUT"/*/sac/*/metrics.csv; do
  seed=$(basename "$(dirname "$m")")
  awk -F, -v seed="$seed" 'NR==1{for(i=1;i<=NF;i++)h[$i]=i; next} {print $h["env"]","seed","$1","$2","$3","$h["env_steps_per_s"]}' "$m"
done
