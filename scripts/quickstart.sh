#!/usr/bin/env bash
# Trains on the default task with progress on the terminal and prints where the results are.
# Installs what it needs first (scripts/setup.sh). Extra arguments go to `loop-rl train`.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
cargo build --release --locked -p loop-rl
exec ./target/release/loop-rl train --preset pendulum "$@"
