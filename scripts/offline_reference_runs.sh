#!/usr/bin/env bash
# The documented offline runs of the offline-LOOP issue: for HalfCheetah-v5 and Hopper-v5, the
# D4RL-style datasets made by `loop-rl dataset make` from our own 100k-step SAC (100k rows per
# behaviour policy), one ensemble per dataset (`model fit`, shared by both learners through
# offline.model), LOOP-CRR and LOOP-PLAS with their Table 4 preset (each run evaluates the base
# learner and LOOP on the same 5 episodes), the β_pess = 0 ablation of Table 6 (a one-point
# `offline sweep` per run, on the run's own evaluation episodes), and Table 5 (`offline table`).
# Budgets are this machine's (2 cores), far below the papers' 1M gradient steps: CRR 15k steps,
# PLAS 10k VAE + 15k policy steps, ensembles capped at 40 epochs (the exceptions are below). Each
# job uses one thread; JOBS jobs run in parallel. Run it again after an interruption: finished
# steps are kept (`<run>.done`), an interrupted run resumes from its last checkpoint.
#
# Each finished run is also re-planned under both pessimism statistics (issue 20 item 12): its
# Table 4 point with planner.pessimism = member-variance and particle-std, at Table 4's 1/η and at
# 1/η / 28 (the authors' scorer divides its pessimistic returns by E·P = 28), 5 validation
# episodes each (`offline sweep ... --out RUN/pessimism`).
#
# usage: scripts/offline_reference_runs.sh [OUT=runs/offline-reference] [JOBS=2] [SEEDS="0"]
# TASKS="halfcheetah hopper" and KINDS="random medium medium-replay medium-expert" (environment
# variables) choose a part of the table, for machines that cannot run all of it in one go.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-runs/offline-reference}
JOBS=${2:-2}
SEEDS=${3:-0}
BIN=${LOOP_RL_BIN:-./target/release/loop-rl}
[ -x "$BIN" ] || { scripts/setup.sh && cargo build --release --locked -p loop-rl; }
KINDS=${KINDS:-random medium medium-replay medium-expert}
TASKS=${TASKS:-halfcheetah hopper}
declare -A ENV_IDS=([halfcheetah]=HalfCheetah-v5 [hopper]=Hopper-v5)

# The two tasks' datasets side by side (an interrupted SAC source run resumes).
make_one() {
  task=$1
  dir="$OUT/datasets/${task,,}"
  [ -f "$dir.done" ] && return
  mkdir -p "$dir"
  "$BIN" dataset make --env "$task" --kind all --size 100000 --sac-steps 100000 --eval-every 5000 \
    --out "$dir" --set run.threads=1 >> "$dir.log" 2>&1 && touch "$dir.done" ||
    echo "FAILED: dataset make $task (see $dir.log)"
}
jobs=()
for task in $TASKS; do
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
  # The documented runs' epoch caps: 40, halfcheetah-medium 100, hopper-medium-expert 20.
  case "$task-$kind" in halfcheetah-medium) epochs=100 ;; hopper-medium-expert) epochs=20 ;;
    *) epochs=40 ;; esac
  "$BIN" model fit --data "$data" --out "$model" --seed 0 --set run.threads=1 \
    --set model.max_epochs=$epochs > "$model.log" 2>&1 && touch "$model.done" ||
    echo "FAILED: model fit $model (see $model.log)"
}
train_one() {
  read -r task kind algo seed <<<"$1"
  data="$OUT/datasets/$task-v5/$task-$kind-v5.hdf5"
  run="$OUT/runs/$task-$kind/$algo/$seed"
  [ -f "$run.done" ] && return
  mkdir -p "$(dirname "$run")"
  # CRR 15k gradient steps (halfcheetah-medium 20k), PLAS 10k VAE + 15k policy steps.
  if [ "$algo" = loop-crr ]; then steps=15000; extra=()
    [ "$task-$kind" = halfcheetah-medium ] && steps=20000
  else
    steps=25000; extra=(--set plas.vae_steps=10000); fi
  if [ -f "$run.trained" ]; then :
  elif compgen -G "$run/checkpoints/step-*" > /dev/null; then
    # Interrupted: continue from its last checkpoint (exact).
    "$BIN" train --resume "$run" >> "$run.log" 2>&1 && touch "$run.trained" ||
      { echo "FAILED: $run (see $run.log)"; return; }
  else
    rm -rf "$run"
    "$BIN" train --algo "$algo" --dataset "$data" --seed "$seed" --steps "$steps" --out "$run" \
      --set offline.model="$OUT/models/$task-$kind-v5" --set run.eval_every=5000 \
      --set run.checkpoint_every=5000 --set run.eval_episodes=5 --set run.threads=1 \
      "${extra[@]}" > "$run.log" 2>&1 && touch "$run.trained" ||
      { echo "FAILED: $run (see $run.log)"; return; }
  fi
  # Table 6: the same run re-planned with β_pess = 0 (the sweep resumes its own points).
  h=$(grep -m1 '^horizon = ' "$run/config.toml" | cut -d' ' -f3)
  t=$(grep -m1 '^temperature = ' "$run/config.toml" | cut -d' ' -f3)
  s=$(grep -m1 '^actor_noise_std = ' "$run/config.toml" | cut -d' ' -f3)
  "$BIN" offline sweep "$run" --horizon "$h" --inv-eta "$(python3 -c "print(1.0/$t)")" \
    --beta-pess 0 --sigma "$s" --episodes 1 --out "$run/ablation-b0" >> "$run/ablation-b0.log" 2>&1 ||
    { echo "FAILED: ablation of $run (see $run/ablation-b0.log)"; return; }
  # Issue 20 item 12: both pessimism statistics at the preset's point (and at 1/η / 28).
  b=$(grep -m1 '^beta_pess = ' "$run/config.toml" | cut -d' ' -f3)
  "$BIN" offline sweep "$run" --horizon "$h" \
    --inv-eta "$(python3 -c "print(1.0/$t)"),$(python3 -c "print(1.0/$t/28)")" --beta-pess "$b" \
    --sigma "$s" --pessimism member-variance,particle-std --episodes 5 --out "$run/pessimism" \
    >> "$run/pessimism.log" 2>&1 && touch "$run.done" ||
    echo "FAILED: pessimism sweep of $run (see $run/pessimism.log)"
}
export -f make_one fit_one train_one
export OUT BIN
for task in $TASKS; do echo "${ENV_IDS[$task]}"; done | xargs -P "$JOBS" -I{} bash -c 'make_one "{}"'
printf '%s\n' "${jobs[@]}" | xargs -P "$JOBS" -I{} bash -c 'fit_one "{}"'
runs=()
for seed in $SEEDS; do
  for task in $TASKS; do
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
