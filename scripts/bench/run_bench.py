#!/usr/bin/env python3
"""Driver of scripts/bench_vs_python.sh: runs every timing, interleaving the
tools round by round (so a burst of load on the shared machine hits them
alike), keeps best and median, prints a table and writes the raw results as
JSON. Standard library only; the Python-stack timings run in the bench venv
through the scripts beside this file.

Sections:
  a. the paper's Q-learning experiment end to end, one thread each:
     tclrl --backend fmu, tclrl --backend native, fmugym stack;
  b. per-step cost of one 1 s step at k = 2 with 3 outputs read, same FMU
     binary: C loop (the FMU's own compute), tclrl importer, fmpy, fmugym;
  c. `tclrl reproduce --backend fmu` with 1 and 2 threads.
"""

import argparse
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
QL_SETS = ["--set", "competing.enabled=false", "--set", "baseline=false"]


def log(msg):
    print(msg, file=sys.stderr, flush=True)


def timed(cmd, **kw):
    """Wall time of a subprocess (perf_counter around fork/exec/wait)."""
    t0 = time.perf_counter()
    p = subprocess.run(cmd, check=True, capture_output=True, text=True, **kw)
    return time.perf_counter() - t0, p.stdout


def stats(xs):
    return {"best": min(xs), "median": statistics.median(xs), "all": xs}


def fmu_facts(fmu):
    with zipfile.ZipFile(fmu) as z:
        md = ET.fromstring(z.read("modelDescription.xml"))
    vr = {v.get("name"): int(v.get("valueReference")) for v in md.iter("ScalarVariable")}
    ident = md.find("CoSimulation").get("modelIdentifier")
    return md.get("guid"), ident, vr


# ---------------------------------------------------------------- section a

def bench_experiment(a, out):
    rows = {"tclrl_fmu": [], "tclrl_native": [], "fmugym": []}
    extra = {"tclrl_fmu": [], "tclrl_native": [], "fmugym": []}
    for r in range(a.repeats):
        log(f"[a] Q-learning experiment, round {r + 1}/{a.repeats}")
        for backend in ("fmu", "native"):
            d = out / f"train_{backend}_t1"
            cmd = [a.tclrl, "train", "--backend", backend, "--threads", "1", "--quiet",
                   "--seed", str(a.seed), "--out", str(d), *QL_SETS]
            if backend == "fmu":
                cmd += ["--fmu", a.fmu]
            t, _ = timed(cmd)
            s = json.loads((d / "summary.json").read_text())
            rows[f"tclrl_{backend}"].append(t)
            extra[f"tclrl_{backend}"].append({
                "in_process_experiment_s": s["wall_time_s"], "episodes": s["episodes"],
                "test_mse_median": s["test"]["median"], "test_mse_mean": s["test"]["mean"]})
        t, stdout = timed([a.python, str(HERE / "ql_fmugym.py"), "--fmu", a.fmu,
                           "--seed", str(a.seed)])
        rows["fmugym"].append(t)
        extra["fmugym"].append(json.loads(stdout))
    return {k: {**stats(v), "runs": extra[k]} for k, v in rows.items()}


# ---------------------------------------------------------------- section b

def bench_steps(a, out):
    guid, ident, vr = fmu_facts(a.fmu)
    unzip = Path(tempfile.mkdtemp(prefix="bench-fmu-"))
    n, n0 = a.steps, 200
    res = {"steps": n, "short_steps": n0}
    c_runs, fmpy_runs, gym_runs, reset_runs = [], [], [], []
    tool_runs = {"tclrl_simulate_fmu": ([], []), "tclrl_fmu_simulate": ([], []),
                 "tclrl_simulate_native": ([], [])}
    try:
        with zipfile.ZipFile(a.fmu) as z:
            z.extractall(unzip)
        lib = unzip / "binaries" / "linux64" / f"{ident}.so"
        c_cmd = [a.c_loop, str(lib), guid, (unzip / "resources").as_uri(), str(n), "1", "2", "1",
                 str(vr["k_in"]), str(vr["P_total"]), str(vr["P_ref"]), str(vr["v"])]
        csv = out / "sim.csv"

        def tclrl_cmd(kind, stop):
            if kind == "tclrl_simulate_fmu":
                return [a.tclrl, "simulate", "--backend", "fmu", "--fmu", a.fmu, "--stop", str(stop),
                        "--step", "1", "--k", "2", "--out", str(csv)]
            if kind == "tclrl_simulate_native":
                return [a.tclrl, "simulate", "--backend", "native", "--stop", str(stop),
                        "--step", "1", "--k", "2", "--out", str(csv)]
            return [a.tclrl, "fmu", "simulate", a.fmu, "--stop", str(stop), "--step", "1",
                    "--input", "k_in=2", "--out", str(csv)]

        for r in range(a.repeats):
            log(f"[b] per-step loops, round {r + 1}/{a.repeats}")
            _, so = timed(c_cmd)
            kv = dict(x.split("=", 1) for x in so.split())
            c_runs.append(float(kv["best_s"]))
            res["c_loop_last_P_total"] = float(kv["out0"])
            for kind, (short, long_) in tool_runs.items():
                short.append(timed(tclrl_cmd(kind, n0))[0])
                long_.append(timed(tclrl_cmd(kind, n))[0])
                if kind == "tclrl_simulate_fmu":
                    last = csv.read_text().strip().splitlines()[-1].split(",")
                    res["tclrl_last_P_total"] = float(last[1])
            for tool, sink in (("fmpy", fmpy_runs), ("fmugym", gym_runs)):
                _, so = timed([a.python, str(HERE / "step_python.py"), "--tool", tool,
                               "--fmu", a.fmu, "--steps", str(n), "--repeats", "1"])
                j = json.loads(so)
                sink.append(j["best_s"])
                res[f"{tool}_last_P_total"] = j["last_outputs"][0]
            _, so = timed([a.python, str(HERE / "step_python.py"), "--tool", "fmugym-reset",
                           "--fmu", a.fmu, "--steps", "200", "--repeats", "1"])
            reset_runs.append(json.loads(so)["best_s"] / 200)
    finally:
        shutil.rmtree(unzip, ignore_errors=True)

    us = lambda s: 1e6 * s / n  # noqa: E731
    c_us = us(min(c_runs))
    res["c_loop"] = {"us_per_step_best": c_us, "us_per_step_median": us(statistics.median(c_runs)),
                     "runs_s": c_runs}
    for kind, (short, long_) in tool_runs.items():
        best = 1e6 * (min(long_) - min(short)) / (n - n0)
        med = 1e6 * (statistics.median(long_) - statistics.median(short)) / (n - n0)
        res[kind] = {"us_per_step_best": best, "us_per_step_median": med,
                     "startup_s_best": min(short), "short_runs_s": short, "long_runs_s": long_}
    for tool, runs in (("fmpy", fmpy_runs), ("fmugym", gym_runs)):
        res[tool] = {"us_per_step_best": us(min(runs)), "us_per_step_median": us(statistics.median(runs)),
                     "runs_s": runs}
    res["fmugym_reset"] = {"ms_per_reset_best": 1e3 * min(reset_runs),
                           "ms_per_reset_median": 1e3 * statistics.median(reset_runs)}
    # Resolution of the tool-minus-C difference: spread of the C loop itself
    # plus that of the tclrl long/short runs.
    res["resolution_us_per_step"] = (us(statistics.median(c_runs)) - c_us) + (
        1e6 * (statistics.median(tool_runs["tclrl_simulate_fmu"][1])
               - min(tool_runs["tclrl_simulate_fmu"][1])) / (n - n0))
    for tool in ("tclrl_simulate_fmu", "tclrl_fmu_simulate", "fmpy", "fmugym"):
        res[tool]["overhead_us_per_step"] = res[tool]["us_per_step_best"] - c_us
    return res


# ---------------------------------------------------------------- section c

def bench_reproduce(a, out):
    res = {"mode": a.reproduce_mode}
    for threads in (1, 2):
        ts = []
        for r in range(a.reproduce_repeats):
            log(f"[c] tclrl reproduce --threads {threads} ({a.reproduce_mode}), run {r + 1}")
            cmd = [a.tclrl, "reproduce", "--backend", "fmu", "--fmu", a.fmu, "--threads", str(threads),
                   "--quiet", "--out", str(out / f"reproduce_t{threads}")]
            if a.reproduce_mode == "quick":
                cmd.append("--quick")
            try:
                ts.append(timed(cmd)[0])
            except subprocess.CalledProcessError as e:
                res["error"] = (e.stderr or e.stdout or "").strip()
                log(f"[c] tclrl reproduce failed: {res['error']}")
                return res
        res[f"threads_{threads}"] = stats(ts)
    res["speedup_2_threads"] = res["threads_1"]["best"] / res["threads_2"]["best"]
    return res


# ---------------------------------------------------------------- report

def machine():
    def sh(cmd):
        try:
            return subprocess.run(cmd, shell=True, capture_output=True, text=True).stdout.strip()
        except OSError:
            return ""
    return {
        "nproc": os.cpu_count(),
        "cpu": sh("grep -m1 'model name' /proc/cpuinfo | cut -d: -f2").strip(),
        "memory": sh("free -h | awk '/Mem:/ {print $2}'"),
        "os": sh(". /etc/os-release && echo $PRETTY_NAME") + ", kernel " + platform.release(),
        "rustc": sh("rustc --version"),
        "cc": sh("cc --version | head -1"),
        "python": platform.python_version(),
        "load_average_at_start": os.getloadavg(),
    }


def ratio(x, y):
    return x / y if y > 0 else float("inf")


def table(res):
    lines = []
    if "experiment" in res:
        e = res["experiment"]
        g, f, n = e["fmugym"]["best"], e["tclrl_fmu"]["best"], e["tclrl_native"]["best"]
        lines += ["", "a. Paper's Q-learning experiment, 5 x (100 + 50) episodes x 200 steps, 1 thread "
                  "(wall time of the whole process; best of runs, median in brackets)",
                  f"  {'tool':34s} {'best s':>9s} {'median s':>9s} {'fmugym/tool':>12s}"]
        for k, label in (("fmugym", "fmugym + gymnasium + NumPy"), ("tclrl_fmu", "tclrl train --backend fmu"),
                         ("tclrl_native", "tclrl train --backend native")):
            lines.append(f"  {label:34s} {e[k]['best']:9.3f} {e[k]['median']:9.3f} {ratio(g, e[k]['best']):12.1f}x")
        lines.append(f"  tclrl fmu vs fmugym: {ratio(g, f):.1f}x (target >= 5x); "
                     f"native vs fmugym: {ratio(g, n):.1f}x (target >= 50x)")
    if "steps" in res:
        s = res["steps"]
        c = s["c_loop"]["us_per_step_best"]
        lines += ["", f"b. Per step (1 s, k = 2, 3 outputs read), {s['steps']} steps, best of runs; "
                  "overhead = tool - C loop",
                  f"  {'tool':34s} {'us/step':>9s} {'overhead':>9s} {'ovh/tclrl':>10s}"]
        tov = s["tclrl_simulate_fmu"]["overhead_us_per_step"]
        for k, label in (("c_loop", "C loop (dlopen, FMU's own doStep)"),
                         ("tclrl_simulate_fmu", "tclrl simulate --backend fmu"),
                         ("tclrl_fmu_simulate", "tclrl fmu simulate"),
                         ("fmpy", "fmpy FMU2Slave loop"), ("fmugym", "fmugym env.step")):
            us = s[k]["us_per_step_best"]
            ov = s[k].get("overhead_us_per_step")
            ovs = f"{ov:9.3f}" if ov is not None else f"{'-':>9s}"
            rs = f"{ratio(ov, tov):9.0f}x" if ov is not None and k not in ("tclrl_simulate_fmu",) else f"{'-':>10s}"
            lines.append(f"  {label:34s} {us:9.3f} {ovs} {rs}")
        lines.append(f"  {'tclrl simulate --backend native':34s} {s['tclrl_simulate_native']['us_per_step_best']:9.3f}")
        lines.append(f"  fmugym reset (re-extract + re-instantiate): {s['fmugym_reset']['ms_per_reset_best']:.2f} ms")
        lines.append(f"  resolution of tool - C differences: about {s['resolution_us_per_step']:.3f} us/step")
    if "reproduce" in res:
        r = res["reproduce"]
        lines += ["", f"c. tclrl reproduce --backend fmu ({r['mode']})"]
        if "error" in r:
            lines.append(f"  failed: {r['error']}")
        else:
            lines.append(f"  --threads 1: {r['threads_1']['best']:.2f} s, --threads 2: {r['threads_2']['best']:.2f} s, "
                         f"speedup {r['speedup_2_threads']:.2f}x")
    return "\n".join(lines)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tclrl", required=True)
    p.add_argument("--fmu", required=True)
    p.add_argument("--c-loop", required=True)
    p.add_argument("--python", default=sys.executable, help="Python of the bench venv")
    p.add_argument("--out", required=True, help="results directory")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--steps", type=int, default=100000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--sections", default="a,b,c")
    p.add_argument("--reproduce-mode", choices=["full", "quick"], default="full")
    p.add_argument("--reproduce-repeats", type=int, default=1)
    a = p.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    work = out / "work"
    work.mkdir(exist_ok=True)
    res = {"machine": machine(), "fmu": a.fmu, "started": time.strftime("%Y-%m-%d %H:%M:%S"),
           "repeats": a.repeats}
    sections = set(a.sections.split(","))
    if "a" in sections:
        res["experiment"] = bench_experiment(a, work)
    if "b" in sections:
        res["steps"] = bench_steps(a, work)
    if "c" in sections:
        res["reproduce"] = bench_reproduce(a, work)
    text = table(res)
    print(text)
    (out / "vs_python.json").write_text(json.dumps(res, indent=2) + "\n")
    (out / "vs_python.txt").write_text(text.lstrip("\n") + "\n")
    log(f"raw results: {out / 'vs_python.json'}")


if __name__ == "__main__":
    main()
