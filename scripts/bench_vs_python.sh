#!/usr/bin/env bash
# tclrl against the Python stack (fmugym + gymnasium + fmpy + NumPy), side by
# side on the same exported feeder FMU. Not part of the test suite (minutes).
#
#   a. the paper's Q-learning experiment, one thread each: tclrl FMU backend,
#      tclrl native backend, fmugym + NumPy tabular Q-learning;
#   b. per-step cost (1 s step at k = 2, 3 outputs read) of the same FMU binary
#      under a plain C loop (dlopen; the FMU's own compute), tclrl, fmpy, fmugym;
#   c. `tclrl reproduce --backend fmu` with --threads 1 and 2;
#   d. the importer wrapper's own per-call overhead, in process (criterion
#      bench `cargo bench -p fmi2 --features bench-internals --bench step_overhead`).
#
# Works from a clean clone: builds tclrl, exports fmus/Feeder.fmu, compiles
# scripts/bench/c_loop.c, creates .venv-bench from scripts/bench/requirements.txt
# (PyPI). Prints a table; raw results go to results/bench/vs_python.{json,txt}.
#
# Usage: scripts/bench_vs_python.sh [--repeats N] [--steps N] [--sections a,b,c,d]
#                                   [--quick-reproduce] [--reproduce-repeats N] [--no-build]
# (defaults: 3 rounds of every timing, 100000 steps per per-step run, full
# reproduce once per thread count; --no-build uses the existing
# target/release/tclrl). On a shared machine the numbers are noisy:
# every timing is repeated and the best (least disturbed) run is reported.
set -euo pipefail
cd "$(dirname "$0")/.."

repeats=3 steps=100000 sections=a,b,c,d reproduce_mode=full reproduce_repeats=1 build=1
while [ $# -gt 0 ]; do
    case "$1" in
        --repeats) repeats=$2; shift 2 ;;
        --steps) steps=$2; shift 2 ;;
        --sections) sections=$2; shift 2 ;;
        --quick-reproduce) reproduce_mode=quick; shift ;;
        --reproduce-repeats) reproduce_repeats=$2; shift 2 ;;
        --no-build) build=0; shift ;;
        -h|--help) sed -n '2,22p' "$0"; exit 0 ;;
        *) echo "unknown argument: $1" >&2; exit 2 ;;
    esac
done

. scripts/bench/prepare_tclrl.sh

echo "== cc -O2 scripts/bench/c_loop.c" >&2
mkdir -p target/bench
cc -O2 -o target/bench/c_loop scripts/bench/c_loop.c -ldl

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

# numpy is only used for scalar work here; unset the OpenBLAS overrides some
# machines set (they only slow numpy down), for this benchmark alone.
env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE \
    .venv-bench/bin/python scripts/bench/run_bench.py \
    --tclrl "$tclrl" --fmu fmus/Feeder.fmu --c-loop target/bench/c_loop \
    --python .venv-bench/bin/python --out results/bench \
    --repeats "$repeats" --steps "$steps" --sections "$sections" \
    --reproduce-mode "$reproduce_mode" --reproduce-repeats "$reproduce_repeats"
