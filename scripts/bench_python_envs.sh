#!/usr/bin/env bash
# tclrl's Python environments (tclrl.FeederEnv native and FMU,
# tclrl.VectorEnv with 1 and 2 sub-environments) against fmugym on the same
# exported feeder FMU: random-action env.step loops, env.reset, and the
# Python-side overhead (env.step minus the same loop run in Rust), and, as
# the ceiling of VectorEnv's speed-up on a shared machine, two independent
# single-environment processes at once, in paired rounds. Not part of the
# test suite (about 4 minutes).
#
# Works from a clean clone: builds tclrl and exports fmus/Feeder.fmu
# (scripts/bench/prepare_tclrl.sh), installs the package into .venv
# (scripts/setup_python.sh + pip install ./python) and fmugym into
# .venv-bench (scripts/bench/requirements.txt, as bench_vs_python.sh does).
# Prints the medians of the per-round ratios; raw results in
# results/bench/python_envs.json.
#
# Usage: scripts/bench_python_envs.sh [--rounds N] [--no-build]
set -euo pipefail
cd "$(dirname "$0")/.."

rounds=15 build=1
while [ $# -gt 0 ]; do
    case "$1" in
        --rounds) rounds=$2; shift 2 ;;
        --no-build) build=0; shift ;;
        -h|--help) sed -n '2,18p' "$0"; exit 0 ;;
        *) echo "unknown argument: $1" >&2; exit 2 ;;
    esac
done

. scripts/bench/prepare_tclrl.sh

echo "== .venv with the tclrl package" >&2
scripts/setup_python.sh
if [ "$build" = 1 ] || ! .venv/bin/python -c "import tclrl" 2>/dev/null; then
    PATH="$PWD/.venv/bin:$PATH" .venv/bin/python -m pip install --quiet --disable-pip-version-check \
        --no-build-isolation --no-deps --force-reinstall ./python >&2
fi

echo "== .venv-bench (scripts/bench/requirements.txt)" >&2
if [ ! -x .venv-bench/bin/python ]; then
    python3 -m venv .venv-bench
fi
stamp=.venv-bench/.requirements.sha256
want=$(sha256sum scripts/bench/requirements.txt | cut -d' ' -f1)
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
    .venv-bench/bin/python -m pip install --quiet --disable-pip-version-check \
        -r scripts/bench/requirements.txt >&2
    echo "$want" > "$stamp"
fi

python3 scripts/bench/python_envs.py --tclrl-python .venv/bin/python \
    --fmugym-python .venv-bench/bin/python --fmu "$PWD/fmus/Feeder.fmu" \
    --rounds "$rounds" --out results/bench
