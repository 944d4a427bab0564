#!/usr/bin/env bash
# Builds the release `loop-rl` of another commit in a git worktree under target/bench-base/ (once)
# and prints the binary's path, for the benchmarks that compare with a baseline commit:
#
#   BIN_BASE=$(scripts/bench_base.sh 24e1cd6)
set -euo pipefail
cd "$(dirname "$0")/.."
REV=${1:?usage: scripts/bench_base.sh COMMIT}
TARGET=${CARGO_TARGET_DIR:-target}
WT="$TARGET/bench-base/$REV"
if [ ! -d "$WT" ]; then
  git worktree add --detach "$WT" "$REV" >/dev/null
  # The MuJoCo library and the Python side (Gymnasium's MuJoCo assets) are this checkout's.
  mkdir -p "$WT/.deps" && ln -sfn "$PWD/.deps/mujoco" "$WT/.deps/mujoco" && ln -sfn "$PWD/.deps/py" "$WT/.deps/py"
  [ -f .deps/cargo-mujoco.toml ] && cp .deps/cargo-mujoco.toml "$WT/.deps/"
fi
WT=$(realpath "$WT")
(cd "$WT" && CARGO_TARGET_DIR="$WT/target" cargo build --release --locked -p loop-rl --bin loop-rl >&2)
echo "$WT/target/release/loop-rl"
