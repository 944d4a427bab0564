#!/usr/bin/env bash
# The whole test suite on a fresh machine: installs what the tests need (scripts/setup.sh, which
# also builds the Python package), then checks formatting, lints with warnings as errors, runs
# every test of the workspace, and the Python package's tests (pytest on python/tests, against
# the CLI that `cargo test` built).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
cargo fmt --all --check
cargo clippy --workspace --all-targets --locked -- -D warnings
cargo test --workspace --locked
PYTHONPATH=.deps/py python3 -m pytest -q python/tests
