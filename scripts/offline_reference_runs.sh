#!/usr/bin/env bash
# The documented offline runs of the offline-LOOP issue: for HalfCheetah-v5 and Hopper-v5, the
# D4RL-style datasets made by `loop-rl dataset make` from our own 100k-step SAC (100k rows per
# behaviour policy), one ensemble per dataset (`model fit`, shared by both learners through
# offline.model), LOOP-CRR and LOOP-PLAS with their Table 4 preset (each run evaluates the base
# learner and LOOP on the same 5 episodes), the β_pess = 0 ablation of Table 6 (a one-point
# `offline sweep` per run, on the run's own evaluation episodes), and Table 5 (`offline table`).
# Budgets are this machine's (2 cores), far below the papers' 1M gradient steps: CRR 15k steps,
# PLAS 10k VAE + 15k policy steps, ensembles capped at 40 epochs. Each job uses one thread; JOBS
# jobs run in parallel.
#
# usage: scripts/offline_reference_runs.sh [OUT=runs/offline-reference] [JOBS=2] [SEEDS="0"]
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-runs/offline-reference}
JOBS=${2:-2}
SEEDS=${3:-0}
BIN=${LOOP_RL_BIN:-./target/release/loop-rl}
[ -x "$BIN" ] || { scripts/setup.sh && cargo build --release --locked -p loop-rl; }
KINDS="random medium medium-replay medium-expert"
one=(--set run.threads=1)

for task in HalfCheetah-v5 Hopper-v5; do
  dir="$OUT/datasets/${task,,}"
  [ -f "$dir/${task%%-*}-medium-expert-v5.hdf5" ] ||
    "$BIN" dataset make --env "$task" --kind all --size 100000 --sac-steps 100000 --eval-every 5000 \
      --out "$dir" "${one[@]}"
done

jobs=()
for task in halfcheetah hopper; do
  for kind in $KINDS; do
    jobs+=("fit $task $kind")
  done
done
fit_one() {
  read -r _ task kind <<<"$1"
  data="$OUT/datasets/$task-v5/$task-$kind-v5.hdf5"
  model="$OUT/models/$task-$kind-v5"
  [ -f "$model.done" ] && return
  mkdir -p "$OUT/models"
  "$BIN" model fit --data "$data" --out "$model" --seed 0 --set run.threads=1 \
    --set model.max_epochs=40 > "$model.log" 2>&1 && touch "$model.done"
}
train_one() {
  read -r task kind algo seed <<<"$1"
  data="$OUT/datasets/$task-v5/$task-$kind-v5.hdf5"
  run="$OUT/runs/$task-$kind/$algo/$seed"
  [ -f "$run/metrics.csv" ] && return
  mkdir -p "$(dirname "$run")"
  if [ "$algo" = loop-crr ]; then steps=15000; extra=(); else
    steps=25000; extra=(--set plas.vae_steps=10000); fi
  "$BIN" train --algo "$algo" --dataset "$data" --seed "$seed" --steps "$steps" --out "$run" \
    --set offline.model="$OUT/models/$task-$kind-v5" --set run.eval_every=5000 \
    --set run.checkpoint_every=5000 --set run.eval_episodes=5 --set run.threads=1 \
    "${extra[@]}" > "$run.log" 2>&1 || echo "FAILED: $run (see $run.log)"
  # Table 6: the same run re-planned with β_pess = 0.
  h=$(grep -m1 '^horizon = ' "$run/config.toml" | cut -d' ' -f3)
  t=$(grep -m1 '^temperature = ' "$run/config.toml" | cut -d' ' -f3)
  s=$(grep -m1 '^actor_noise_std = ' "$run/config.toml" | cut -d' ' -f3)
  "$BIN" offline sweep "$run" --horizon "$h" --inv-eta "$(python3 -c "print(1.0/$t)")" \
    --beta-pess 0 --sigma "$s" --episodes 1 --out "$run/ablation-b0" > "$run/ablation-b0.log" 2>&1
}
export -f fit_one train_one
export OUT BIN
printf '%s\n' "${jobs[@]}" | xargs -P "$JOBS" -I{} bash -c 'fit_one "{}"'
runs=()
for seed in $SEEDS; do
  for task in halfcheetah hopper; do
    for kind in $KINDS; do
      for algo in loop-crr loop-plas; do runs+=("$task $kind $algo $seed"); done
    done
  done
done
printf '%s\n' "${runs[@]}" | xargs -P "$JOBS" -I{} bash -c 'train_one "{}"'

"$BIN" offline table "$OUT/runs" --out "$OUT/report"
for md in "$OUT"/runs/*/*/*/ablation-b0/sweep.md; do
  echo "$md: $(grep -m1 '^Best setting' "$md")"
done
