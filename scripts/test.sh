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

echo "== cargo test, linted by clippy while it builds"
# Clippy runs inside the test build: cargo applies RUSTC_WORKSPACE_WRAPPER
# to the workspace's own crates only, and clippy-driver compiles them like
# rustc while it lints (what `cargo clippy` does over `cargo check`). The
# workspace is then compiled once for both; a separate `cargo clippy
# --release` checks every dependency again, about 3 minutes of a clean CI
# run. Same lints and levels as `cargo clippy --workspace --all-targets
# --release -- -D warnings`, for every target `cargo test` builds and the
# Python module (the benches are left to that command: building them here
# costs 2.5 minutes). The wrapper is part of cargo's fingerprint, so it
# stays set for maturin's build below, which then reuses these artifacts.
clippy_driver=$(rustup which clippy-driver 2>/dev/null || command -v clippy-driver)
export RUSTC_WORKSPACE_WRAPPER="$clippy_driver" CLIPPY_ARGS="-Dwarnings"
cargo test --workspace --release

echo "== the Python module's build reuses the test build"
# Fails, naming the features to add to crates/py/Cargo.toml, when maturin
# would compile the workspace a second time.
python3 scripts/check_shared_build.py

echo "== fmpy cross-checks"
# `cargo test` built target/release/tclrl for the end-to-end tests; reuse it
# (a separate `cargo build -p tclrl` would rebuild with other features).
PATH="$PWD/.venv/bin:$PATH" .venv/bin/python scripts/crosscheck_fmpy.py --tclrl target/release/tclrl

echo "== python package (pip install ./python with maturin) and its tests"
# The same install a user does (python/README.md), into .venv; maturin is
# the venv's (scripts/requirements.txt), so no build isolation is needed.
PATH="$PWD/.venv/bin:$PATH" .venv/bin/python -m pip install --quiet --disable-pip-version-check \
    --no-build-isolation --no-deps --force-reinstall ./python
unset RUSTC_WORKSPACE_WRAPPER CLIPPY_ARGS
TCLRL_BIN="$PWD/target/release/tclrl" .venv/bin/python -m pytest -q python/tests
