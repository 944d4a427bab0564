#!/usr/bin/env bash
# Trains SAC on the default task (Pendulum-v1, 10k steps) with progress on the terminal and prints
# where the results are (metrics, plot, checkpoint).
# Installs what it needs first (scripts/setup.sh). Extra arguments go to `loop-rl train`.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
cargo build --release --locked -p loop-rl
exec ./target/release/loop-rl train --preset pendulum --algo sac "$@"
