#!/usr/bin/env python3
"""One timing of scripts/bench_python_envs.sh, in process; prints JSON.

--tool tclrl-native | tclrl-fmu   tclrl.FeederEnv: random-action env.step
        loop (actions drawn beforehand), resets at episode ends excluded
        from the time; then the same loop in Rust (tclrl._core.rust_step_loop,
        same spec, same actions) for the simulator's own step and the
        environment's bookkeeping, so the difference is the Python side.
--tool tclrl-vec1 | tclrl-vec2    tclrl.VectorEnv over the FMU with 1 or 2
        sub-environments: steps per second summed over sub-environments
        (autoresets included, as a VectorEnv user pays them).
--tool tclrl-vec2-native          the same over the native feeder.
--tool tclrl-step-times           tclrl.VectorEnv(1) over the FMU, each
        vector step timed on its own: the mean step, and the mean of the
        larger of two steps drawn independently from those times, i.e. what
        a synchronous vector step of two sub-environments costs with a free
        hand-off; their ratio is the ceiling of VectorEnv(2)'s speed-up.
--tool tclrl-reset                tclrl.FeederEnv(fmu).reset() per call.
--tool fmugym                     fmugym's env (fmugym_feeder.py) on the same
        FMU, the same random actions, one long episode (fmugym's own resets
        are measured by --tool fmugym-reset).
--tool fmugym-reset               fmugym env.reset() per call.

Wall time (perf_counter) and CPU time (process_time) of the timed part.
"""

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))


def actions(n, n_actions=5, seed=0, width=None):
    rng = np.random.default_rng(seed)
    if width is None:
        return rng.integers(0, n_actions, n).tolist()
    return rng.integers(0, n_actions, (n, width))


def tclrl_step_loop(backend, fmu, n):
    import tclrl

    env = tclrl.FeederEnv(backend=backend, fmu=fmu if backend == "fmu" else None)
    acts = actions(n)
    env.reset(seed=0)
    step = env.step
    wall = cpu = 0.0
    i = 0
    while i < n:
        t0, c0 = time.perf_counter(), time.process_time()
        while i < n:
            _, _, terminated, truncated, _ = step(acts[i])
            i += 1
            if terminated or truncated:
                break
        wall += time.perf_counter() - t0
        cpu += time.process_time() - c0
        env.reset()
    c0 = time.process_time()
    rust_s, rust_n = tclrl._core.rust_step_loop(env.tclrl_spec, acts, n, 0)
    rust_cpu = time.process_time() - c0
    env.close()
    return {
        "us_per_step": 1e6 * wall / n,
        "cpu_us_per_step": 1e6 * cpu / n,
        "rust_us_per_step": 1e6 * rust_s / rust_n,
        "rust_cpu_us_per_step_with_resets": 1e6 * rust_cpu / rust_n,
    }


def tclrl_vector(backend, fmu, width, n):
    import tclrl

    spec = tclrl.feeder_spec(backend, fmu=fmu if backend == "fmu" else None)
    venv = tclrl.VectorEnv(spec, width)
    acts = actions(n, width=width)
    venv.reset(seed=0)
    step = venv.step
    t0, c0 = time.perf_counter(), time.process_time()
    for a in acts:
        step(a)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    venv.close()
    return {"steps_per_s": width * n / wall, "us_per_vector_step": 1e6 * wall / n, "cpu_us_per_vector_step": 1e6 * cpu / n}


def tclrl_step_times(fmu, n):
    import tclrl

    venv = tclrl.VectorEnv(tclrl.feeder_spec("fmu", fmu=fmu), 1)
    acts = actions(n, width=1)
    venv.reset(seed=0)
    step, clock = venv.step, time.perf_counter
    times = np.empty(n)
    for i, a in enumerate(acts):
        t = clock()
        step(a)
        times[i] = clock() - t
    venv.close()
    rng = np.random.default_rng(1)
    larger = np.maximum(times[rng.permutation(n)], times[rng.permutation(n)])
    return {
        "mean_us": 1e6 * times.mean(),
        "p10_us": 1e6 * np.percentile(times, 10),
        "p90_us": 1e6 * np.percentile(times, 90),
        "mean_of_larger_of_two_us": 1e6 * larger.mean(),
        "sync_ceiling_2": 2 * times.mean() / larger.mean(),
    }


def tclrl_reset(fmu, n):
    import tclrl

    env = tclrl.FeederEnv(backend="fmu", fmu=fmu)
    env.reset(seed=0)
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(n):
        env.reset()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    env.close()
    return {"us_per_reset": 1e6 * wall / n, "cpu_us_per_reset": 1e6 * cpu / n}


def fmugym_loop(fmu, n):
    from fmugym_feeder import FeederEnv, feeder_config

    env = FeederEnv(feeder_config(fmu, stop_time=float(n) + 1.0, stochastic=True))
    acts = actions(n)
    env.reset(seed=0)
    t0, c0 = time.perf_counter(), time.process_time()
    for a in acts:
        env.step(a)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    env.close()
    return {"us_per_step": 1e6 * wall / n, "cpu_us_per_step": 1e6 * cpu / n}


def fmugym_reset(fmu, n):
    from fmugym_feeder import FeederEnv, feeder_config

    env = FeederEnv(feeder_config(fmu))
    env.reset(seed=0)
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(n):
        env.reset()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    env.close()
    return {"us_per_reset": 1e6 * wall / n, "cpu_us_per_reset": 1e6 * cpu / n}


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tool", required=True)
    p.add_argument("--fmu", required=True)
    p.add_argument("--steps", type=int, default=20000)
    a = p.parse_args()
    t = a.tool
    if t in ("tclrl-native", "tclrl-fmu"):
        r = tclrl_step_loop(t.split("-")[1], a.fmu, a.steps)
    elif t == "tclrl-vec1":
        r = tclrl_vector("fmu", a.fmu, 1, a.steps)
    elif t == "tclrl-vec2":
        r = tclrl_vector("fmu", a.fmu, 2, a.steps)
    elif t == "tclrl-vec1-native":
        r = tclrl_vector("native", a.fmu, 1, a.steps)
    elif t == "tclrl-vec2-native":
        r = tclrl_vector("native", a.fmu, 2, a.steps)
    elif t == "tclrl-step-times":
        r = tclrl_step_times(a.fmu, a.steps)
    elif t == "tclrl-reset":
        r = tclrl_reset(a.fmu, a.steps)
    elif t == "fmugym":
        r = fmugym_loop(a.fmu, a.steps)
    elif t == "fmugym-reset":
        r = fmugym_reset(a.fmu, a.steps)
    else:
        sys.exit(f"unknown tool {t}")
    print(json.dumps({"tool": t, "steps": a.steps, **r}))


if __name__ == "__main__":
    main()
