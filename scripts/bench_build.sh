#!/usr/bin/env bash
# Fresh-clone release build time of commits, one after the other on this machine: each commit is
# cloned into a temporary directory with an empty target directory and built with
# `cargo build --release --locked -p loop-rl --bin loop-rl` (crates already downloaded: the
# registry cache is shared, so the network is not measured). Prints seconds per commit and the
# ratio of each to the first; the `cargo --timings` report of each stays in its clone.
#
#   scripts/bench_build.sh 24e1cd6 HEAD          (default: 24e1cd6 and HEAD)
#
# Run it on an idle machine: a build uses every core.
set -euo pipefail
cd "$(dirname "$0")/.."
REVS=("$@")
[ ${#REVS[@]} -gt 0 ] || REVS=(24e1cd6 HEAD)
[ -f .deps/cargo-mujoco.toml ] || scripts/setup.sh
ROOT=$(mktemp -d "${TMPDIR:-/tmp}/loop-rl-build.XXXXXX")
echo "clones under $ROOT" >&2
declare -a SECS
for rev in "${REVS[@]}"; do
  sha=$(git rev-parse --short "$rev")
  dir="$ROOT/$sha"
  git clone -q --no-checkout . "$dir"
  git -C "$dir" checkout -q --detach "$sha"
  # The MuJoCo library and its rpath fragment are this checkout's (scripts/setup.sh made them).
  mkdir -p "$dir/.deps" && ln -sfn "$PWD/.deps/mujoco" "$dir/.deps/mujoco"
  cp .deps/cargo-mujoco.toml "$dir/.deps/"
  (cd "$dir" && cargo fetch --locked -q)
  start=$(date +%s.%N)
  (cd "$dir" && env -u CARGO_TARGET_DIR cargo build --release --locked -p loop-rl --bin loop-rl --timings \
    >"$dir/build.log" 2>&1) || { tail -20 "$dir/build.log" >&2; exit 1; }
  end=$(date +%s.%N)
  SECS+=("$(python3 -c "print(f'{$end - $start:.1f}')")")
  echo "$rev ($sha): ${SECS[-1]} s" >&2
done
printf '%-12s %10s %8s\n' commit seconds ratio
for i in "${!REVS[@]}"; do
  python3 -c "print(f'{\"${REVS[$i]}\":<12} {${SECS[$i]}:>10.1f} {${SECS[$i]} / ${SECS[0]}:>8.2f}')"
done
