#!/usr/bin/env bash
# Overhead of the general environment path (issue 9): the paper's Q-learning
# experiment (tclrl train, 5 x (100 + 50) episodes, competing approach and
# baseline off, --threads 1) on both backends, the current tclrl against a
# reference binary built from the code before the change, in paired,
# interleaved rounds (the order within a round alternates). Prints per-round
# ratios new/old of wall and CPU time and their medians.
#
# Usage: scripts/bench_general_path.sh OLD_TCLRL [--rounds N] [--no-build] [--old-fmu FMU]
# (the reference binary: `git worktree add /tmp/old c18c0e8 && cargo build
#  --release -p tclrl` there). --old-fmu: the feeder FMU for the old binary
# when the model's variable names changed since (issue 14 named them
# `tcl[i].x`; export modelica/TCLGrid.mo of c18c0e8 with the old binary).
# Raw results: results/bench/general_path.txt
set -euo pipefail
cd "$(dirname "$0")/.."
old=${1:?usage: $0 OLD_TCLRL [--rounds N] [--no-build]}
shift
rounds=10 build=1 old_fmu=fmus/Feeder.fmu
while [ $# -gt 0 ]; do
    case "$1" in
        --rounds) rounds=$2; shift 2 ;;
        --no-build) build=0; shift ;;
        --old-fmu) old_fmu=$2; shift 2 ;;
        *) echo "unknown argument: $1" >&2; exit 2 ;;
    esac
done
. scripts/bench/prepare_tclrl.sh
new=$tclrl
mkdir -p results/bench
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
raw=results/bench/general_path.txt
python3 - "$old" "$new" "$rounds" "$work" "$raw" "$old_fmu" <<'PY'
import resource, statistics, subprocess, sys, time, filecmp
old, new, rounds, work, raw, old_fmu = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4], sys.argv[5], sys.argv[6]
def run(which, backend):
    bin_ = old if which == "old" else new
    fmu = old_fmu if which == "old" else "fmus/Feeder.fmu"
    extra = ["--fmu", fmu] if backend == "fmu" else []
    cmd = [bin_, "train", "--backend", backend, *extra, "--threads", "1", "--quiet",
           "--out", f"{work}/{which}_{backend}", "--set", "competing.enabled=false", "--set", "baseline=false"]
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN); t0 = time.perf_counter()
    subprocess.run(cmd, check=True)
    t1 = time.perf_counter(); r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    return t1 - t0, cpu
rows = []
with open(raw, "w") as f:
    f.write(f"# round backend which wall_s cpu_s ({time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime())}, load {open('/proc/loadavg').read().split()[:3]})\n")
    for r in range(1, rounds + 1):
        for backend in ("native", "fmu"):
            order = ("old", "new") if r % 2 == 0 else ("new", "old")
            for which in order:
                wall, cpu = run(which, backend)
                rows.append((r, backend, which, wall, cpu))
                f.write(f"{r} {backend} {which} {wall:.4f} {cpu:.4f}\n")
for backend in ("native", "fmu"):
    assert filecmp.cmp(f"{work}/old_{backend}/episodes.csv", f"{work}/new_{backend}/episodes.csv", shallow=False), backend
print("episodes.csv bit-identical on both backends")
for backend in ("native", "fmu"):
    for col, name in ((3, "wall"), (4, "cpu")):
        ratios, olds, news = [], [], []
        for r in range(1, rounds + 1):
            o = [x[col] for x in rows if x[0] == r and x[1] == backend and x[2] == "old"][0]
            n = [x[col] for x in rows if x[0] == r and x[1] == backend and x[2] == "new"][0]
            ratios.append(n / o); olds.append(o); news.append(n)
        print(f"{backend:6} {name:4}: median of per-round new/old {statistics.median(ratios):.3f} over {rounds} rounds "
              f"(min {min(ratios):.3f}, max {max(ratios):.3f}); medians old {statistics.median(olds):.3f} s, new {statistics.median(news):.3f} s")
PY
