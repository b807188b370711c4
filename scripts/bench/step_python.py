#!/usr/bin/env python3
"""Per-step cost of the Python tools on the feeder FMU: one 1 s
communication step at k_in = 2 with the 3 outputs read, deterministic feeder
(all u = 0), from t = 0 — the same trajectory as scripts/bench/c_loop.c and
`tclrl simulate --backend fmu --k 2`.

--tool fmpy:    fmpy's FMU2Slave: instantiate, setupExperiment, initialise,
                then loop setReal([k_in], [k]); doStep; getReal([3 outputs]).
--tool fmugym:  the fmugym env of fmugym_feeder.py: reset() once, then loop
                env.step(index of k = 2) (fmugym's setReal, doStep, one
                getReal per output, float32 observation, reward).
--tool fmugym-reset: cost of one fmugym env.reset() (re-extract +
                re-instantiate), per call.

Only the loop is timed, in wall and in CPU time (process_time); best and
median of --repeats fresh runs. Prints JSON.
"""

import argparse
import json
import shutil
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))


def fmpy_loop(fmu, n, k, repeats):
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(fmu)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    vr_k, outs = vr["k_in"], [vr["P_total"], vr["P_ref"], vr["v"]]
    unzip = extract(fmu)
    times, last = [], None
    try:
        for _ in range(repeats):
            s = FMU2Slave(guid=md.guid, unzipDirectory=unzip,
                          modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bench")
            s.instantiate()
            s.setupExperiment(startTime=0.0)
            s.enterInitializationMode()
            s.exitInitializationMode()
            t = 0.0
            t0, c0 = time.perf_counter(), time.process_time()
            for i in range(n):
                s.setReal([vr_k], [k])
                s.doStep(currentCommunicationPoint=t, communicationStepSize=1.0)
                last = s.getReal(outs)
                t = (i + 1) * 1.0
            times.append((time.perf_counter() - t0, time.process_time() - c0))
            s.terminate()
            s.freeInstance()
    finally:
        shutil.rmtree(unzip, ignore_errors=True)
    return times, last


def fmugym_loop(fmu, n, k, repeats):
    from fmugym_feeder import ACTIONS, FeederEnv, feeder_config

    env = FeederEnv(feeder_config(fmu, stop_time=float(n) + 1.0, stochastic=False))
    a = ACTIONS.index(k)
    times, last = [], None
    for _ in range(repeats):
        env.reset(seed=0)
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(n):
            last, _, _, _, _ = env.step(a)
        times.append((time.perf_counter() - t0, time.process_time() - c0))
    env.close()
    return times, [float(x) for x in last]


def fmugym_reset(fmu, n, repeats):
    from fmugym_feeder import FeederEnv, feeder_config

    env = FeederEnv(feeder_config(fmu))
    env.reset(seed=0)
    times = []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(n):
            env.reset()
        times.append((time.perf_counter() - t0, time.process_time() - c0))
    env.close()
    return times


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tool", choices=["fmpy", "fmugym", "fmugym-reset"], required=True)
    p.add_argument("--fmu", required=True)
    p.add_argument("--steps", type=int, default=20000)
    p.add_argument("--k", type=float, default=2.0)
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args()
    last = None
    if args.tool == "fmpy":
        times, last = fmpy_loop(args.fmu, args.steps, args.k, args.repeats)
    elif args.tool == "fmugym":
        times, last = fmugym_loop(args.fmu, args.steps, args.k, args.repeats)
    else:
        times = fmugym_reset(args.fmu, args.steps, args.repeats)
    wall = [w for w, _ in times]
    best, med = min(wall), statistics.median(wall)
    print(json.dumps({
        "tool": args.tool,
        "calls": args.steps,
        "best_s": best,
        "median_s": med,
        "best_cpu_s": min(c for _, c in times),
        "us_per_call_best": 1e6 * best / args.steps,
        "us_per_call_median": 1e6 * med / args.steps,
        "last_outputs": last,
    }))


if __name__ == "__main__":
    main()
