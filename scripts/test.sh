#!/usr/bin/env bash
# The whole test suite: the Rust workspace's tests, then the Python package's.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test --workspace
# The rollout without run-time instruction-set dispatch must give the same results.
cargo test -p direx-policies --features baseline-only --test dmp
bash python/test.sh
