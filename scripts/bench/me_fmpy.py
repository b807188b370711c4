#!/usr/bin/env python3
"""fmpy's per-communication-step cost on the first-order fixture (the model
of `cargo bench -p me-driver --bench step_cost`): Model Exchange with
CVode (rtol 1e-6) and Co-Simulation, x0 = 0, u = 1, steps of 0.01 s.

Per step = (time of a 2N-step run - time of an N-step run) / N (N = --steps,
default 10,000), the median of paired rounds, so extraction, loading and
instantiation cancel; N is large enough that the difference (0.05-0.3 s)
stands well above this machine's noise (with N = 1000 single rounds ranged
from -40 to +60 us per step).

    .venv/bin/python scripts/bench/me_fmpy.py [--rounds 7] [--steps 10000]
"""

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path

from fmpy import simulate_fmu

ROOT = Path(__file__).resolve().parents[2]
FIXTURES = ROOT / "crates" / "fmi2" / "tests" / "fixtures"


def build(work):
    so = work / "first_order.so"
    subprocess.run([os.environ.get("CC", "cc"), "-O2", "-shared", "-fPIC", "-DFIXTURE_ALL_SYMBOLS", "-o", str(so),
                    str(FIXTURES / "first_order.c"), "-lm"], check=True)
    fmu = work / "first_order.fmu"
    with zipfile.ZipFile(fmu, "w") as z:
        z.write(FIXTURES / "first_order.xml", "modelDescription.xml")
        z.write(so, "binaries/linux64/first_order.so")
    return fmu


def run(fmu, fmi_type, stop):
    t0 = time.perf_counter()
    simulate_fmu(str(fmu), fmi_type=fmi_type, solver="CVode", relative_tolerance=1e-6, stop_time=stop,
                 output_interval=0.01, start_values={"x0": 0.0, "u": 1.0}, record_events=False, output=["x"])
    return time.perf_counter() - t0


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--steps", type=int, default=10_000)
    args = ap.parse_args()
    n = args.steps
    stop = n * 0.01
    with tempfile.TemporaryDirectory() as tmp:
        fmu = build(Path(tmp))
        for fmi_type in ["ModelExchange", "CoSimulation"]:
            run(fmu, fmi_type, stop)  # warm-up
            per_step = []
            for _ in range(args.rounds):
                short = run(fmu, fmi_type, stop)
                long = run(fmu, fmi_type, 2 * stop)
                per_step.append((long - short) / n)
            print(f"fmpy {fmi_type}: {statistics.median(per_step) * 1e6:.2f} us per step "
                  f"(median of {args.rounds} paired rounds of {n} and {2 * n} steps; min {min(per_step) * 1e6:.2f}, "
                  f"max {max(per_step) * 1e6:.2f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
