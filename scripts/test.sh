#!/usr/bin/env bash
# The whole test suite on a fresh machine: installs what the tests need (scripts/setup.sh), then
# checks formatting, lints with warnings as errors, and runs every test of the workspace.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
cargo fmt --all --check
cargo clippy --workspace --all-targets --locked -- -D warnings
cargo test --workspace --locked
