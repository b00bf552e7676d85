#!/usr/bin/env bash
# Builds the Python package (direx-rl) as a wheel, installs it into a fresh virtual
# environment and runs its pytest suite, which compares it with the `direx` binary.
# maturin, numpy and pytest come from PyPI; nothing else is needed beyond CPython 3.9+.
set -euo pipefail
cd "$(dirname "$0")/.."
root="$PWD"
venv="$root/target/python-venv"
wheels="$root/target/wheels"
rm -rf "$venv" "$wheels"
python3 -m venv "$venv"
"$venv/bin/python" -m pip install --quiet --upgrade pip
"$venv/bin/python" -m pip install --quiet "maturin>=1.7,<2" numpy pytest
# The dev profile (the dependencies optimised, as for `cargo test`).
"$venv/bin/maturin" build --quiet --manifest-path python/Cargo.toml --out "$wheels"
"$venv/bin/python" -m pip install --quiet "$wheels"/direx_rl-*.whl
# The binary the tests compare with.
cargo build --quiet --profile test --bin direx
export DIREX_BIN="$root/target/debug/direx"
cd python/tests
"$venv/bin/python" -m pytest -q
