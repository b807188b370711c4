#!/usr/bin/env bash
# Wall time of the paper's Q-learning experiment (5 repeats x (100 training +
# 50 greedy test episodes), 200 steps of 1 s, stochastic init, the competing
# approach and the k = 0 baseline off) on both backends with 2 threads:
#   tclrl train --backend fmu|native --threads 2 --quiet
# Targets: < 3 s on the FMU backend, < 0.5 s native. Not part of the test suite.
#
# Works from a clean clone (builds tclrl, exports fmus/Feeder.fmu). Every
# timing is repeated (default 5 runs) and best and median are printed, since
# a shared machine makes single runs noisy; the raw times go to
# results/bench/experiment.txt.
#
# Usage: scripts/bench_experiment.sh [--runs N] [--threads N] [--no-build]
set -euo pipefail
cd "$(dirname "$0")/.."

runs=5 threads=2 build=1
while [ $# -gt 0 ]; do
    case "$1" in
        --runs) runs=$2; shift 2 ;;
        --threads) threads=$2; shift 2 ;;
        --no-build) build=0; shift ;;
        -h|--help) sed -n '2,13p' "$0"; exit 0 ;;
        *) echo "unknown argument: $1" >&2; exit 2 ;;
    esac
done

. scripts/bench/prepare_tclrl.sh
mkdir -p results/bench

work=results/bench/experiment_runs
mkdir -p "$work"
raw=results/bench/experiment.txt
{
    echo "# tclrl train (paper's Q-learning experiment, competing/baseline off), --threads $threads"
    echo "# $(date -u +%Y-%m-%dT%H:%M:%SZ), nproc $(nproc), load average $(cut -d' ' -f1-3 /proc/loadavg)"
    echo "# backend run wall_s"
} > "$raw"

now() { date +%s.%N; }
for r in $(seq 1 "$runs"); do
    for backend in fmu native; do
        extra=()
        [ "$backend" = fmu ] && extra=(--fmu fmus/Feeder.fmu)
        t0=$(now)
        "$tclrl" train --backend "$backend" "${extra[@]}" --threads "$threads" --quiet \
            --out "$work/$backend" --set competing.enabled=false --set baseline=false
        t1=$(now)
        echo "$backend $r $(awk -v a="$t0" -v b="$t1" 'BEGIN { printf "%.6f", b - a }')" >> "$raw"
    done
done

summary() { # backend target
    grep "^$1 " "$raw" | awk '{print $3}' | sort -g | awk -v b="$1" -v target="$2" '
        { t[NR] = $1 }
        END {
            med = (NR % 2) ? t[(NR + 1) / 2] : (t[NR / 2] + t[NR / 2 + 1]) / 2
            printf "  %-7s best %7.3f s  median %7.3f s  (%d runs; target < %s s: %s)\n",
                b, t[1], med, NR, target, (t[1] < target ? "met" : "NOT met")
        }'
}
echo
echo "Paper's Q-learning experiment (5 x (100 + 50) episodes x 200 steps), tclrl train --threads $threads"
summary fmu 3 | tee -a "$raw"
summary native 0.5 | tee -a "$raw"
echo "raw times: $raw"
