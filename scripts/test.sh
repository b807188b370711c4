#!/usr/bin/env bash
# The whole test suite, from a clean clone: Rust unit/property/end-to-end
# tests (FMU <-> native parity and `tclrl reproduce --quick` included), lints,
# the fmpy cross-checks in a venv this script creates, and the Python
# package (python/, crates/py) built by maturin into that venv and tested
# with pytest.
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

echo "== python package (pip install ./python with maturin) and its tests"
# The same install a user does (python/README.md), into .venv; maturin is
# the venv's (scripts/requirements.txt), so no build isolation is needed.
PATH="$PWD/.venv/bin:$PATH" .venv/bin/python -m pip install --quiet --disable-pip-version-check \
    --no-build-isolation --no-deps --force-reinstall ./python
TCLRL_BIN="$PWD/target/release/tclrl" .venv/bin/python -m pytest -q python/tests
