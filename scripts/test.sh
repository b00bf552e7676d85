#!/usr/bin/env bash
# The whole test suite: the Rust workspace's tests, then the Python package's.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test --workspace
bash python/test.sh
