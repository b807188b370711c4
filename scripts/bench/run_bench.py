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
  c. `tclrl reproduce --backend fmu` with 1 and 2 threads;
  d. the importer wrapper's own per-call overhead, in process (criterion
     bench of the fmi2 crate).

Times are taken both as wall time and as CPU time (user + system of the
process or loop); CPU time is much less disturbed by other load.
"""

import argparse
import json
import os
import platform
import resource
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


def timed(cmd):
    """(wall s, CPU s, stdout) of a subprocess: perf_counter around
    fork/exec/wait, and the user + system time the child used (from
    RUSAGE_CHILDREN, which is far less disturbed by other load on the machine
    than wall time)."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if p.returncode != 0:
        raise subprocess.CalledProcessError(p.returncode, cmd, p.stdout, p.stderr)
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    return wall, cpu, p.stdout


def stats(xs):
    return {"best": min(xs), "median": statistics.median(xs), "all": xs}


def spread(xs):
    return statistics.median(xs) - min(xs)


def fmu_facts(fmu):
    with zipfile.ZipFile(fmu) as z:
        md = ET.fromstring(z.read("modelDescription.xml"))
    vr = {v.get("name"): int(v.get("valueReference")) for v in md.iter("ScalarVariable")}
    ident = md.find("CoSimulation").get("modelIdentifier")
    return md.get("guid"), ident, vr


# ---------------------------------------------------------------- section a

def bench_experiment(a, out):
    tools = ("tclrl_fmu", "tclrl_native", "fmugym")
    wall = {k: [] for k in tools}
    cpu = {k: [] for k in tools}
    runs = {k: [] for k in tools}
    for r in range(a.repeats):
        log(f"[a] Q-learning experiment, round {r + 1}/{a.repeats}")
        for backend in ("fmu", "native"):
            d = out / f"train_{backend}_t1"
            cmd = [a.tclrl, "train", "--backend", backend, "--threads", "1", "--quiet",
                   "--seed", str(a.seed), "--out", str(d), *QL_SETS]
            if backend == "fmu":
                cmd += ["--fmu", a.fmu]
            w, c, _ = timed(cmd)
            s = json.loads((d / "summary.json").read_text())
            k = f"tclrl_{backend}"
            wall[k].append(w)
            cpu[k].append(c)
            runs[k].append({
                "in_process_experiment_s": s["wall_time_s"], "episodes": s["episodes"],
                "test_mse_median": s["test"]["median"], "test_mse_mean": s["test"]["mean"]})
        w, c, stdout = timed([a.python, str(HERE / "ql_fmugym.py"), "--fmu", a.fmu, "--seed", str(a.seed)])
        wall["fmugym"].append(w)
        cpu["fmugym"].append(c)
        runs["fmugym"].append(json.loads(stdout))
    return {k: {"wall": stats(wall[k]), "cpu": stats(cpu[k]), "runs": runs[k]} for k in tools}


# ---------------------------------------------------------------- section b

def bench_steps(a, out):
    guid, ident, vr = fmu_facts(a.fmu)
    unzip = Path(tempfile.mkdtemp(prefix="bench-fmu-"))
    n, n0 = a.steps, 200
    res = {"steps": n, "short_steps": n0}
    # in-process loops: tool -> list of (wall s, cpu s) over n steps
    loops = {"c_loop": [], "fmpy": [], "fmugym": []}
    resets = []
    # tclrl processes: kind -> {"short"/"long": list of (wall, cpu)}
    procs = {k: {"short": [], "long": []}
             for k in ("tclrl_simulate_fmu", "tclrl_fmu_simulate", "tclrl_simulate_native")}
    csv = out / "sim.csv"

    def tclrl_cmd(kind, stop):
        if kind == "tclrl_fmu_simulate":
            return [a.tclrl, "fmu", "simulate", a.fmu, "--stop", str(stop), "--step", "1",
                    "--input", "k_in=2", "--out", str(csv)]
        backend = ["--backend", "fmu", "--fmu", a.fmu] if kind == "tclrl_simulate_fmu" else ["--backend", "native"]
        return [a.tclrl, "simulate", *backend, "--stop", str(stop), "--step", "1", "--k", "2", "--out", str(csv)]

    try:
        with zipfile.ZipFile(a.fmu) as z:
            z.extractall(unzip)
        lib = unzip / "binaries" / "linux64" / f"{ident}.so"
        c_cmd = [a.c_loop, str(lib), guid, (unzip / "resources").as_uri(), str(n), "1", "2", "1",
                 str(vr["k_in"]), str(vr["P_total"]), str(vr["P_ref"]), str(vr["v"])]
        for r in range(a.repeats):
            log(f"[b] per-step loops, round {r + 1}/{a.repeats}")
            kv = dict(x.split("=", 1) for x in timed(c_cmd)[2].split())
            loops["c_loop"].append((float(kv["best_s"]), float(kv["best_cpu_s"])))
            res["last_P_total_c_loop"] = float(kv["out0"])
            for kind, sink in procs.items():
                sink["short"].append(timed(tclrl_cmd(kind, n0))[:2])
                sink["long"].append(timed(tclrl_cmd(kind, n))[:2])
                last = csv.read_text().strip().splitlines()[-1].split(",")
                res[f"last_P_total_{kind}"] = float(last[1])
            for tool in ("fmpy", "fmugym"):
                j = json.loads(timed([a.python, str(HERE / "step_python.py"), "--tool", tool,
                                      "--fmu", a.fmu, "--steps", str(n), "--repeats", "1"])[2])
                loops[tool].append((j["best_s"], j["best_cpu_s"]))
                res[f"last_P_total_{tool}"] = j["last_outputs"][0]
            j = json.loads(timed([a.python, str(HERE / "step_python.py"), "--tool", "fmugym-reset",
                                  "--fmu", a.fmu, "--steps", "200", "--repeats", "1"])[2])
            resets.append((j["best_s"] / 200, j["best_cpu_s"] / 200))
    finally:
        shutil.rmtree(unzip, ignore_errors=True)

    for tool, xs in loops.items():
        res[tool] = {}
        for i, clock in enumerate(("wall", "cpu")):
            v = [x[i] for x in xs]
            res[tool][clock] = {"us_per_step_best": 1e6 * min(v) / n,
                                "us_per_step_median": 1e6 * statistics.median(v) / n,
                                "spread_us_per_step": 1e6 * spread(v) / n, "runs_s": v}
    for kind, sink in procs.items():
        res[kind] = {}
        for i, clock in enumerate(("wall", "cpu")):
            short = [x[i] for x in sink["short"]]
            long_ = [x[i] for x in sink["long"]]
            per = lambda f: 1e6 * (f(long_) - f(short)) / (n - n0)  # noqa: E731
            res[kind][clock] = {"us_per_step_best": per(min), "us_per_step_median": per(statistics.median),
                                "spread_us_per_step": 1e6 * (spread(long_) + spread(short)) / (n - n0),
                                "startup_s_best": min(short), "short_runs_s": short, "long_runs_s": long_}
    res["fmugym_reset"] = {clock: {"ms_per_reset_best": 1e3 * min(x[i] for x in resets),
                                   "ms_per_reset_median": 1e3 * statistics.median(x[i] for x in resets)}
                           for i, clock in enumerate(("wall", "cpu"))}
    for clock in ("wall", "cpu"):
        c_us = res["c_loop"][clock]["us_per_step_best"]
        for tool in ("tclrl_simulate_fmu", "tclrl_fmu_simulate", "fmpy", "fmugym"):
            res[tool][clock]["overhead_us_per_step"] = res[tool][clock]["us_per_step_best"] - c_us
        # Resolution of a tool-minus-C difference: how far the median run lies
        # above the best one, for the C loop plus for tclrl's long and short
        # runs (the disturbance a best-of-runs figure may still carry).
        res[f"resolution_{clock}_us_per_step"] = (res["c_loop"][clock]["spread_us_per_step"]
                                                  + res["tclrl_simulate_fmu"][clock]["spread_us_per_step"])
    return res


# ---------------------------------------------------------------- section c

def bench_reproduce(a, out):
    res = {"mode": a.reproduce_mode}
    for threads in (1, 2):
        wall, cpu = [], []
        for r in range(a.reproduce_repeats):
            log(f"[c] tclrl reproduce --threads {threads} ({a.reproduce_mode}), run {r + 1}")
            cmd = [a.tclrl, "reproduce", "--backend", "fmu", "--fmu", a.fmu, "--threads", str(threads),
                   "--quiet", "--out", str(out / f"reproduce_t{threads}")]
            if a.reproduce_mode == "quick":
                cmd.append("--quick")
            try:
                w, c, _ = timed(cmd)
            except subprocess.CalledProcessError as e:
                res["error"] = (e.stderr or e.stdout or "").strip()
                log(f"[c] tclrl reproduce failed: {res['error']}")
                return res
            wall.append(w)
            cpu.append(c)
        res[f"threads_{threads}"] = {"wall": stats(wall), "cpu": stats(cpu)}
    res["speedup_2_threads"] = res["threads_1"]["wall"]["best"] / res["threads_2"]["wall"]["best"]
    return res


# ---------------------------------------------------------------- section d

def bench_criterion(a):
    """The importer's own per-call overhead, in process: the fmi2 crate's
    criterion bench `step_overhead` times `do_step` + `get_real` through the
    safe wrapper and through the raw function pointers on a trivial FMU (one
    Euler update per step), so the difference is the wrapper's cost alone,
    resolved to nanoseconds, which whole-process timing cannot do."""
    log("[d] cargo bench -p fmi2 --features bench-internals --bench step_overhead")
    cmd = ["cargo", "bench", "-p", "fmi2", "--features", "bench-internals", "--bench", "step_overhead", "--",
           "--warm-up-time", "1", "--measurement-time", "3"]
    p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    if p.returncode != 0:
        return {"error": p.stderr.strip()[-2000:]}
    target = Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
    res = {}
    for name in ("wrapper_do_step_get_real", "direct_do_step_get_real"):
        est = json.loads((target / "criterion" / "step_overhead" / name / "new" / "estimates.json").read_text())
        res[name] = {k: est[k]["point_estimate"] for k in ("median", "mean", "slope") if k in est}
    res["wrapper_overhead_ns"] = (res["wrapper_do_step_get_real"]["median"]
                                  - res["direct_do_step_get_real"]["median"])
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
        gw, gc = e["fmugym"]["wall"]["best"], e["fmugym"]["cpu"]["best"]
        lines += ["", "a. Paper's Q-learning experiment, 5 x (100 + 50) episodes x 200 steps, 1 thread, "
                  f"whole process, {e['rounds']} rounds",
                  f"  {'tool':30s} {'wall best':>9s} {'median':>8s} {'CPU best':>9s} "
                  f"{'fmugym/tool (wall)':>19s} {'(CPU)':>7s}"]
        for k, label in (("fmugym", "fmugym + gymnasium + NumPy"), ("tclrl_fmu", "tclrl train --backend fmu"),
                         ("tclrl_native", "tclrl train --backend native")):
            w, c = e[k]["wall"], e[k]["cpu"]
            lines.append(f"  {label:30s} {w['best']:8.3f}s {w['median']:7.3f}s {c['best']:8.3f}s "
                         f"{ratio(gw, w['best']):18.1f}x {ratio(gc, c['best']):6.1f}x")
        lines.append(f"  targets: tclrl fmu >= 5x fmugym (measured {ratio(gw, e['tclrl_fmu']['wall']['best']):.1f}x), "
                     f"native >= 50x fmugym (measured {ratio(gw, e['tclrl_native']['wall']['best']):.1f}x)")
        # Rounds interleave the tools, so round i of each tool saw about the
        # same load: the ratio within a round is a second estimate, less
        # sensitive to which tool happened to get the one quiet round.
        for k, label in (("tclrl_fmu", "fmu"), ("tclrl_native", "native")):
            paired = [ratio(g, t) for g, t in zip(e["fmugym"]["cpu"]["all"], e[k]["cpu"]["all"])]
            lines.append(f"  paired per-round ratios fmugym/tclrl {label} (CPU): median "
                         f"{statistics.median(paired):.1f}x, range {min(paired):.1f}x-{max(paired):.1f}x")
    if "steps" in res:
        s = res["steps"]
        lines += ["", f"b. Per step (1 s, k = 2, 3 outputs read), {s['steps']} steps, best of {s['rounds']} "
                  "rounds; overhead = tool - C loop",
                  f"  {'tool':34s} {'CPU us':>8s} {'overhead':>9s} {'ovh/tclrl':>10s} {'wall us':>8s} {'overhead':>9s}"]
        resol = s["resolution_cpu_us_per_step"]
        tov_raw = s["tclrl_simulate_fmu"]["cpu"]["overhead_us_per_step"]
        # A tclrl overhead below the resolution is not resolved: divide by
        # the resolution instead and print the ratio as a lower bound.
        tov = max(tov_raw, resol)
        bound = ">=" if tov_raw < resol else "  "
        for k, label in (("c_loop", "C loop (dlopen, FMU's own doStep)"),
                         ("tclrl_simulate_fmu", "tclrl simulate --backend fmu"),
                         ("tclrl_fmu_simulate", "tclrl fmu simulate"),
                         ("fmpy", "fmpy FMU2Slave loop"), ("fmugym", "fmugym env.step"),
                         ("tclrl_simulate_native", "tclrl simulate --backend native")):
            c, w = s[k]["cpu"], s[k]["wall"]
            ov = lambda d: f"{d['overhead_us_per_step']:9.3f}" if "overhead_us_per_step" in d else f"{'-':>9s}"  # noqa: E731
            rs = f"{bound}{ratio(c['overhead_us_per_step'], tov):7.0f}x" if k in ("fmpy", "fmugym") else f"{'-':>10s}"
            lines.append(f"  {label:34s} {c['us_per_step_best']:8.3f} {ov(c)} {rs} {w['us_per_step_best']:8.3f} {ov(w)}")
        r = s["fmugym_reset"]
        lines.append(f"  fmugym env.reset() (re-extract + re-instantiate): {r['cpu']['ms_per_reset_best']:.2f} ms CPU, "
                     f"{r['wall']['ms_per_reset_best']:.2f} ms wall")
        if s["rounds"] < 2:
            lines.append("  resolution of tool - C differences: unknown with one round (use --repeats >= 3)")
        else:
            lines.append(f"  resolution of CPU tool - C differences: about {resol:.3f} us/step "
                         f"(wall: {s['resolution_wall_us_per_step']:.3f}); "
                         "ovh/tclrl divides by max(tclrl overhead, resolution)")
    if "reproduce" in res:
        r = res["reproduce"]
        lines += ["", f"c. tclrl reproduce --backend fmu ({r['mode']} mode)"]
        if "error" in r:
            lines.append(f"  failed: {r['error']}")
        else:
            t1, t2 = r["threads_1"], r["threads_2"]
            lines.append(f"  --threads 1: {t1['wall']['best']:.2f} s wall ({t1['cpu']['best']:.2f} s CPU); "
                         f"--threads 2: {t2['wall']['best']:.2f} s wall ({t2['cpu']['best']:.2f} s CPU); "
                         f"speedup {r['speedup_2_threads']:.2f}x")
    if "criterion" in res:
        d = res["criterion"]
        lines += ["", "d. Importer wrapper overhead in process (criterion, fmi2 bench step_overhead, trivial FMU, medians)"]
        if "error" in d:
            lines.append(f"  failed: {d['error']}")
        else:
            lines.append(f"  do_step + get_real via tclrl's fmi2 wrapper {d['wrapper_do_step_get_real']['median']:.1f} ns, "
                         f"via raw function pointers {d['direct_do_step_get_real']['median']:.1f} ns: "
                         f"overhead {d['wrapper_overhead_ns']:.1f} ns per call pair")
            if "steps" in res:
                g = res["steps"]["fmugym"]["cpu"]["overhead_us_per_step"]
                f = res["steps"]["fmpy"]["cpu"]["overhead_us_per_step"]
                w = max(d["wrapper_overhead_ns"], 1e-3) / 1e3
                lines.append(f"  fmugym step overhead / this: {g / w:.0f}x; fmpy loop overhead / this: {f / w:.0f}x")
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
    p.add_argument("--sections", default="a,b,c,d")
    p.add_argument("--reproduce-mode", choices=["full", "quick"], default="full")
    p.add_argument("--reproduce-repeats", type=int, default=1)
    a = p.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    work = out / "work"
    work.mkdir(exist_ok=True)
    # Sections measured now replace those of an earlier run in the same
    # results file; the others are kept (each section carries its own time).
    path = out / "vs_python.json"
    res = json.loads(path.read_text()) if path.exists() else {}
    res.update({"machine": machine(), "fmu": a.fmu})
    sections = set(a.sections.split(","))
    runners = {"a": ("experiment", lambda: bench_experiment(a, work)),
               "b": ("steps", lambda: bench_steps(a, work)),
               "c": ("reproduce", lambda: bench_reproduce(a, work)),
               "d": ("criterion", lambda: bench_criterion(a))}
    for key in "abcd":
        if key in sections:
            name, run = runners[key]
            started = time.strftime("%Y-%m-%d %H:%M:%S")
            res[name] = {**run(), "measured_at": started, "rounds": a.repeats,
                         "load_average_before": os.getloadavg()}
    text = table(res)
    print(text)
    path.write_text(json.dumps(res, indent=2) + "\n")
    (out / "vs_python.txt").write_text(text.lstrip("\n") + "\n")
    log(f"raw results: {path}")


if __name__ == "__main__":
    main()
