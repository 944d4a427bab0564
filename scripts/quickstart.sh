#!/usr/bin/env bash
# Trains LOOP-SAC on the default task (Pendulum-v1, 5000 steps; an evaluation of ARC every 1000)
# with progress on the terminal and prints where the results are (metrics, plot, checkpoint).
# Installs what it needs first (scripts/setup.sh). Extra arguments go to `loop-rl train`
# (e.g. --algo sac for the baseline, --steps 5000, --seed 3).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
algo=(--algo loop-sac)
steps=(--steps 5000)
for a in "$@"; do
  case "$a" in
    --algo | --algo=*) algo=() ;;
    --steps | --steps=*) steps=() ;;
  esac
done
# `cargo run` builds first and finds the binary wherever CARGO_TARGET_DIR puts it.
exec cargo run --release --locked -p loop-rl -- train --preset pendulum "${algo[@]}" "${steps[@]}" "$@"
