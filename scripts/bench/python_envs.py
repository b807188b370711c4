#!/usr/bin/env python3
"""Driver of scripts/bench_python_envs.sh: tclrl's Python environments
against fmugym on the same FMU binary, in paired rounds (every tool once
per round, in a shuffled order, so a burst of load on the shared machine
hits them alike); per-round ratios and their medians. Standard library
only: the timings run in the two venvs through python_envs_worker.py
(tclrl needs gymnasium 1.x, fmugym 0.2.0 needs gymnasium < 0.30).
"""

import argparse
import json
import os
import random
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
WORKER = HERE / "python_envs_worker.py"

# tool -> (venv, steps)
TOOLS = {
    "tclrl-native": ("tclrl", 100_000),
    "tclrl-fmu": ("tclrl", 20_000),
    "tclrl-vec1": ("tclrl", 20_000),
    "tclrl-vec2": ("tclrl", 20_000),
    "tclrl-step-times": ("tclrl", 20_000),
    "tclrl-vec1-native": ("tclrl", 100_000),
    "tclrl-vec2-native": ("tclrl", 100_000),
    "tclrl-reset": ("tclrl", 20_000),
    "fmugym": ("fmugym", 20_000),
    "fmugym-reset": ("fmugym", 300),
    # Two tclrl-vec1 processes at once: what the machine gives two
    # independent threads in this round (no synchronisation), the ceiling
    # of the VectorEnv speed-up on a shared machine.
    "two-processes": ("tclrl", 20_000),
}


def run(python, tool, fmu, steps):
    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE")}
    if tool == "two-processes":
        args = [python, str(WORKER), "--tool", "tclrl-vec1", "--fmu", fmu, "--steps", str(steps)]
        procs = [subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
                 for _ in range(2)]
        outs = [p.communicate() for p in procs]
        if any(p.returncode != 0 for p in procs):
            sys.exit(f"{tool} failed:\n{outs[0][1]}{outs[1][1]}")
        each = [json.loads(o.strip().splitlines()[-1]) for o, _ in outs]
        return {"steps_per_s": sum(e["steps_per_s"] for e in each)}
    out = subprocess.run(
        [python, str(WORKER), "--tool", tool, "--fmu", fmu, "--steps", str(steps)],
        capture_output=True, text=True, env=env,
    )
    if out.returncode != 0:
        sys.exit(f"{tool} failed:\n{out.stderr}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def ratios(r):
    """The per-round figures the targets are about."""
    single_fmu = 1e6 / r["tclrl-fmu"]["us_per_step"]
    single_native = 1e6 / r["tclrl-native"]["us_per_step"]
    return {
        "fmu_vs_fmugym": r["fmugym"]["us_per_step"] / r["tclrl-fmu"]["us_per_step"],
        "native_vs_fmugym": r["fmugym"]["us_per_step"] / r["tclrl-native"]["us_per_step"],
        "overhead_native_us": r["tclrl-native"]["us_per_step"] - r["tclrl-native"]["rust_us_per_step"],
        "overhead_fmu_us": r["tclrl-fmu"]["us_per_step"] - r["tclrl-fmu"]["rust_us_per_step"],
        "vec2_vs_vec1_fmu": r["tclrl-vec2"]["steps_per_s"] / r["tclrl-vec1"]["steps_per_s"],
        "two_processes_vs_vec1_fmu": r["two-processes"]["steps_per_s"] / r["tclrl-vec1"]["steps_per_s"],
        # A synchronous step of two waits for the slower one: the speed-up
        # no hand-off, however cheap, can exceed on this FMU's step times.
        "sync_ceiling_vec2_fmu": r["tclrl-step-times"]["sync_ceiling_2"],
        "vec2_vs_feederenv_fmu": r["tclrl-vec2"]["steps_per_s"] / single_fmu,
        "vec2_vs_vec1_native": r["tclrl-vec2-native"]["steps_per_s"] / r["tclrl-vec1-native"]["steps_per_s"],
        "vec2_vs_feederenv_native": r["tclrl-vec2-native"]["steps_per_s"] / single_native,
        "reset_vs_fmugym": r["fmugym-reset"]["us_per_reset"] / r["tclrl-reset"]["us_per_reset"],
    }


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tclrl-python", required=True, help="python of the venv with tclrl installed")
    p.add_argument("--fmugym-python", required=True, help="python of the venv with fmugym")
    p.add_argument("--fmu", required=True)
    p.add_argument("--rounds", type=int, default=15)
    p.add_argument("--out", required=True)
    a = p.parse_args()
    pythons = {"tclrl": a.tclrl_python, "fmugym": a.fmugym_python}
    rounds = []
    for i in range(a.rounds):
        order = list(TOOLS)
        random.Random(i).shuffle(order)
        r = {"load_before": os.getloadavg()[0]}
        for tool in order:
            venv, steps = TOOLS[tool]
            r[tool] = run(pythons[venv], tool, a.fmu, steps)
        r["ratios"] = ratios(r)
        rounds.append(r)
        print(f"round {i + 1}/{a.rounds} (load {r['load_before']:.1f}): "
              + ", ".join(f"{k} {v:.2f}" for k, v in r["ratios"].items()), file=sys.stderr, flush=True)
    keys = list(rounds[0]["ratios"])
    summary = {}
    for k in keys:
        xs = [r["ratios"][k] for r in rounds]
        summary[k] = {"median": statistics.median(xs), "min": min(xs), "max": max(xs)}
    for tool in TOOLS:
        for field in rounds[0][tool]:
            if isinstance(rounds[0][tool][field], float):
                summary[f"{tool}.{field}"] = {"median": statistics.median(r[tool][field] for r in rounds)}
    loads = [r["load_before"] for r in rounds]
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "python_envs.json").write_text(json.dumps(
        {"time": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()), "rounds": rounds,
         "summary": summary, "load": [min(loads), max(loads)]}, indent=1))
    print(f"{a.rounds} paired rounds, load average {min(loads):.1f}-{max(loads):.1f} (2 cores)")
    print(f"{'figure':28} {'median':>10} {'min':>10} {'max':>10}")
    for k in keys:
        s = summary[k]
        print(f"{k:28} {s['median']:10.3f} {s['min']:10.3f} {s['max']:10.3f}")
    print()
    for k, s in summary.items():
        if "." in k:
            print(f"{k:48} {s['median']:12.3f}")


if __name__ == "__main__":
    main()
