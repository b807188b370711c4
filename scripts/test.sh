#!/usr/bin/env bash
# The whole test suite, from a clean clone: Rust unit/property/end-to-end
# tests (FMU <-> native parity and `tclrl reproduce --quick` included), lints,
# and the fmpy cross-checks in a venv this script creates.
set -euo pipefail
cd "$(dirname "$0")/.."

echo "== python venv with fmpy (scripts/requirements.txt)"
scripts/setup_python.sh

echo "== cargo fmt --check"
cargo fmt --all -- --check

echo "== cargo clippy"
cargo clippy --workspace --all-targets --release -- -D warnings
# The step_overhead bench needs fmi2's bench-internals feature.
cargo clippy -p fmi2 --all-targets --release --features bench-internals -- -D warnings

echo "== cargo test"
cargo test --workspace --release

echo "== fmpy cross-checks"
# `cargo test` built target/release/tclrl for the end-to-end tests; reuse it
# (a separate `cargo build -p tclrl` would rebuild with other features).
PATH="$PWD/.venv/bin:$PATH" .venv/bin/python scripts/crosscheck_fmpy.py --tclrl target/release/tclrl
