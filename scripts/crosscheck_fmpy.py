#!/usr/bin/env python3
"""Cross-check tclrl against fmpy on the same FMU binaries.

Run by scripts/test.sh inside the project venv (fmpy from scripts/requirements.txt):

1. `tclrl fmu simulate` and fmpy's `simulate_fmu` give the same outputs (to
   1e-9 relative) on an FMU from another "tool" (the importer's hand-written C
   fixture) and on the exported feeder FMU.
2. For a seeded schedule of k_in values changing every second, the feeder FMU
   gives the same trajectory under fmpy (input signal) and under
   `tclrl fmu simulate --input-file` (to 1e-9).
3. `fmpy.validation.validate_fmu` finds no problem in the exported FMU
   (and in the tap changer variant `TCLGrid.TapFeeder`, which also gives
   the same trajectory for the k_in schedule of check 2 under both).
4. The FMU compiled from its own `sources/` by fmpy's source-code support
   gives the same trajectory as the shipped binary.
5. On the fixture: `--start-values` (== fmpy's start_values), an output
   interval different from the step (fmpy run at the step, its rows at the
   output interval kept), `--input-file --interpolate` (== fmpy's
   interpolated continuous input), and a variant that ends the simulation
   itself at t = 0.95 (fmi2Discard + fmi2Terminated: both stop there and
   record a last row at the last successful time).
6. Model Exchange: `tclrl fmu simulate --interface me` (our BDF, diffsol)
   against fmpy's ME simulation (`fmi_type="ModelExchange"`, CVode, events
   not recorded as extra rows) on the me-driver test models (exponential
   decay, bouncing ball, stair of time events, stiff linear system with
   stiffness ratio 1e6, a model that requests termination), on the
   first-order fixture and on the exported feeder (its ModelExchange
   interface, with the seeded k_in schedule of check 2), all at
   relative tolerance 1e-9: max relative difference within RTOL_ME
   (RTOL_ME_FEEDER for the feeder, see there).

Exits non-zero with a message naming the failed check.
"""

import argparse
import csv
import os
import random
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

import numpy as np
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu

ROOT = Path(__file__).resolve().parent.parent
FIXTURES = ROOT / "crates" / "fmi2" / "tests" / "fixtures"
ME_FIXTURES = ROOT / "crates" / "me-driver" / "tests" / "fixtures"
RTOL = 1e-9
# Two different integrators (diffsol's BDF, SUNDIALS' CVode) at relative
# tolerance 1e-9 each: their results agree to about that, not to the bit.
ME_SOLVER_RTOL = 1e-9
RTOL_ME = 1e-6
# The feeder with k_in changing every second (20 thermostats, ~100 events):
# fmpy's ModelExchange result itself differs from its own CoSimulation one
# (and from the native model) by up to ~4.4e-6 relative, tclrl's by ~4e-7,
# so the two ME runs are compared to this bound.
RTOL_ME_FEEDER = 1e-5
# (model identifier, stop time, output interval, outputs compared)
ME_MODELS = [
    ("decay", 5.0, 0.1, ["x"]),
    ("bouncing_ball", 2.0, 0.01, ["h", "v", "bounces"]),
    ("stair", 10.0, 0.1, ["x", "counter"]),
    ("stiff", 2.0, 0.01, ["x1", "x2"]),
    # The step event comes after an integrator step of each solver's own
    # choosing: only its count is compared (below), not when.
    ("terminate", 1.0, 0.01, ["x"]),
]
CHECKS = []


def check(name, ok, detail=""):
    CHECKS.append((name, ok))
    print(f"[{'ok' if ok else 'FAIL'}] {name}{': ' + detail if detail else ''}", flush=True)


def read_csv(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header, data = rows[0], np.array([[float(x) for x in r] for r in rows[1:]])
    return {name: data[:, i] for i, name in enumerate(header)}


def max_rel_diff(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.shape != b.shape:
        return float("inf")
    return float(np.max(np.abs(a - b) / np.maximum(1.0, np.maximum(np.abs(a), np.abs(b)))))


def tclrl_simulate(tclrl, fmu, stop, step, out, extra=()):
    cmd = [tclrl, "fmu", "simulate", str(fmu), "--stop", str(stop), "--step", str(step), "--out", str(out), *extra]
    subprocess.run(cmd, check=True)
    return read_csv(out)


def compare(name, fmpy_result, ours, outputs):
    worst = 0.0
    if len(fmpy_result["time"]) != len(ours["time"]):
        check(name, False, f"{len(fmpy_result['time'])} fmpy rows vs {len(ours['time'])} tclrl rows")
        return
    worst = max_rel_diff(fmpy_result["time"], ours["time"])
    for o in outputs:
        worst = max(worst, max_rel_diff(fmpy_result[o], ours[o]))
    check(name, worst <= RTOL, f"max relative difference {worst:.3e} over {len(ours['time'])} rows, outputs {', '.join(outputs)}")


def build_fixture_fmu(work, name="first_order", defines=()):
    """Package the importer's first-order C fixture as an FMU, as its tests do."""
    source = FIXTURES / "first_order.c"
    description = FIXTURES / "first_order.xml"
    if not source.exists() or not description.exists():
        check("fixture FMU present", False, f"missing {source} or {description}")
        return None
    md_text = description.read_text()
    identifier = read_identifier(md_text)
    so = work / f"{name}.so"
    cc = os.environ.get("CC", "cc")
    subprocess.run([cc, "-O2", "-shared", "-fPIC", "-DFIXTURE_ALL_SYMBOLS", *defines, "-o", str(so), str(source), "-lm"],
                   check=True)
    fmu = work / f"{name}.fmu"
    with zipfile.ZipFile(fmu, "w") as z:
        z.writestr("modelDescription.xml", md_text)
        z.write(so, f"binaries/linux64/{identifier}.so")
        z.write(source, "sources/first_order.c")
    return fmu


def read_identifier(md_text):
    import re

    m = re.search(r'<CoSimulation\s[^>]*modelIdentifier="([^"]+)"', md_text)
    if not m:
        raise SystemExit("fixture modelDescription.xml has no CoSimulation modelIdentifier")
    return m.group(1)


def outputs_of(fmu):
    md = read_model_description(str(fmu))
    return [v.name for v in md.modelVariables if v.causality == "output"]


def check_plain_simulation(tclrl, fmu, label, stop, step, work):
    outputs = outputs_of(fmu)
    ref = simulate_fmu(str(fmu), fmi_type="CoSimulation", stop_time=stop, output_interval=step, output=outputs)
    ours = tclrl_simulate(tclrl, fmu, stop, step, work / f"{label}.csv")
    compare(f"{label}: tclrl fmu simulate == fmpy simulate_fmu", ref, ours, outputs)


def check_fixture_options(tclrl, fixture, work):
    """--start-values, --output-interval != --step, --input-file --interpolate."""
    outputs = outputs_of(fixture)
    start = {"k": 0.7, "x0": 2.0, "gain": 3.0}
    ref = simulate_fmu(str(fixture), fmi_type="CoSimulation", stop_time=5.0, output_interval=0.1,
                       start_values=start, output=outputs)
    ours = tclrl_simulate(tclrl, fixture, 5.0, 0.1, work / "start_values.csv",
                          ["--start-values", *[f"{k}={v}" for k, v in start.items()]])
    compare("fixture: --start-values k=0.7 x0=2 gain=3, tclrl == fmpy start_values", ref, ours, outputs)

    # fmpy steps at its output interval; run it at the step and keep every
    # 5th row, which is what tclrl --step 0.1 --output-interval 0.5 records.
    ref = simulate_fmu(str(fixture), fmi_type="CoSimulation", stop_time=5.0, output_interval=0.1, output=outputs)
    keep = np.isclose(np.mod(ref["time"] + 1e-9, 0.5), 0.0, atol=1e-6)
    sub = {name: ref[name][keep] for name in ["time", *outputs]}
    ours = tclrl_simulate(tclrl, fixture, 5.0, 0.1, work / "interval.csv", ["--output-interval", "0.5"])
    compare("fixture: --step 0.1 --output-interval 0.5, tclrl == fmpy's rows at 0.5", sub, ours, outputs)

    # fmpy interpolates continuous Real inputs; tclrl does with --interpolate.
    ramp = [(0.0, 0.0), (1.3, 2.0), (2.0, -1.0), (5.0, 0.5)]
    table = work / "ramp.csv"
    with open(table, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time", "u"])
        w.writerows(ramp)
    signal = np.array(ramp, dtype=[("time", np.float64), ("u", np.float64)])
    ref = simulate_fmu(str(fixture), fmi_type="CoSimulation", stop_time=5.0, output_interval=0.1,
                       input=signal, output=outputs)
    ours = tclrl_simulate(tclrl, fixture, 5.0, 0.1, work / "ramp_out.csv",
                          ["--input-file", str(table), "--interpolate"])
    compare("fixture: --input-file --interpolate (ramp on u), tclrl == fmpy input", ref, ours, outputs)


def build_me_fmu(work, identifier):
    """One model of crates/me-driver/tests/fixtures/me_models.c as an ME FMU."""
    source = ME_FIXTURES / "me_models.c"
    so = work / f"{identifier}.so"
    cc = os.environ.get("CC", "cc")
    subprocess.run([cc, "-O2", "-shared", "-fPIC", f"-DMODEL_{identifier.upper()}", "-o", str(so), str(source), "-lm"],
                   check=True)
    fmu = work / f"{identifier}.fmu"
    with zipfile.ZipFile(fmu, "w") as z:
        z.write(ME_FIXTURES / f"{identifier}.xml", "modelDescription.xml")
        z.write(so, f"binaries/linux64/{identifier}.so")
        z.write(source, "sources/me_models.c")
    return fmu


def check_model_exchange(tclrl, fixture, work):
    """tclrl fmu simulate --interface me == fmpy's ModelExchange + CVode."""
    cases = [(build_me_fmu(work, ident), ident, stop, step, outputs) for ident, stop, step, outputs in ME_MODELS]
    if fixture is not None:
        cases.append((fixture, "first_order", 5.0, 0.1, ["x", "y"]))
    for fmu, label, stop, step, outputs in cases:
        ref = simulate_fmu(str(fmu), fmi_type="ModelExchange", solver="CVode", stop_time=stop,
                           output_interval=step, relative_tolerance=ME_SOLVER_RTOL, record_events=False,
                           output=outputs)
        ours = tclrl_simulate(tclrl, fmu, stop, step, work / f"me_{label}.csv",
                              ["--interface", "me", "--relative-tolerance", str(ME_SOLVER_RTOL),
                               "--output-variables", ",".join(outputs)])
        n = min(len(ref["time"]), len(ours["time"]))
        same_rows = len(ref["time"]) == len(ours["time"])
        if label == "terminate":
            # Both stop at x = x_end = 0.5; fmpy's ME loop records no row at
            # the termination time (its last is the grid point before), tclrl
            # records one there, as for a CS FMU that terminates.
            full = simulate_fmu(str(fmu), fmi_type="ModelExchange", solver="CVode", stop_time=stop,
                                output_interval=step, relative_tolerance=ME_SOLVER_RTOL, record_events=False,
                                output=["x", "step_events"])
            check("ME terminate: both stop at x_end = 0.5 after one step event",
                  abs(ours["time"][-1] - 0.5) < 1e-9 and 0.5 - step - 1e-9 <= ref["time"][-1] <= 0.5
                  and full["step_events"][-1] == 1
                  and tclrl_last_step_events(tclrl, fmu, stop, step, work / "me_terminate_steps.csv") == 1,
                  f"tclrl last row at t = {ours['time'][-1]!r}, fmpy last row at t = {ref['time'][-1]!r}, "
                  f"one step event each")
            # tclrl's extra rows: the grid point 0.5 and the termination
            # just after it (the event is located on the far side of x = 0.5).
            same_rows = len(ours["time"]) - len(ref["time"]) in (1, 2)
        worst = max_rel_diff(ref["time"][:n], ours["time"][:n])
        for o in outputs:
            worst = max(worst, max_rel_diff(ref[o][:n], ours[o][:n]))
        check(f"ME {label}: tclrl --interface me (BDF) == fmpy ModelExchange (CVode)",
              same_rows and worst <= RTOL_ME,
              f"max relative difference {worst:.3e} (tolerance {RTOL_ME:g}) over {n} rows "
              f"({len(ref['time'])} fmpy, {len(ours['time'])} tclrl), outputs {', '.join(outputs)}")


def tclrl_last_step_events(tclrl, fmu, stop, step, path):
    """The last step_events value of a tclrl ME run of the terminate model."""
    ours = tclrl_simulate(tclrl, fmu, stop, step, path, ["--interface", "me", "--relative-tolerance",
                                                          str(ME_SOLVER_RTOL), "--output-variables", "step_events"])
    return ours["step_events"][-1]


def check_self_termination(tclrl, work):
    """An FMU that ends the simulation itself at t = 0.95."""
    fmu = build_fixture_fmu(work, "terminates", ["-DFIXTURE_TERMINATE_AT=0.95"])
    outputs = outputs_of(fmu)
    ref = simulate_fmu(str(fmu), fmi_type="CoSimulation", stop_time=2.0, output_interval=0.1, output=outputs)
    ours = tclrl_simulate(tclrl, fmu, 2.0, 0.1, work / "terminates.csv")
    compare("self-terminating fixture (fmi2Discard + fmi2Terminated at 0.95), tclrl == fmpy", ref, ours, outputs)
    last = float(ours["time"][-1])
    check("self-terminating fixture: last row at the last successful time", abs(last - 0.95) < 1e-12,
          f"tclrl last time {last}, fmpy last time {float(ref['time'][-1])}")


def k_schedule(seed, stop):
    rng = random.Random(seed)
    levels = [0.0, 0.1, 0.5, 1.0, 2.0, 7.0]
    return [(float(t), rng.choice(levels)) for t in range(int(stop))]


def fmpy_input(schedule, stop):
    # A step signal for fmpy: the value holds over [t_i, t_{i+1}); repeated
    # times mark the discontinuities (fmpy applies the right-hand value).
    rows = []
    for i, (t, k) in enumerate(schedule):
        rows.append((t, k))
        t_next = schedule[i + 1][0] if i + 1 < len(schedule) else stop
        rows.append((t_next, k))
    return np.array(rows, dtype=[("time", np.float64), ("k_in", np.float64)])


def check_schedule(tclrl, fmu, label, schedule, stop, work):
    outputs = ["P_total", "P_ref", "v"]
    sched_csv = work / "schedule.csv"
    with open(sched_csv, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time", "k_in"])
        w.writerows(schedule)
    ref = simulate_fmu(str(fmu), fmi_type="CoSimulation", stop_time=stop, output_interval=1.0,
                       input=fmpy_input(schedule, stop), output=outputs)
    ours = tclrl_simulate(tclrl, fmu, stop, 1.0, work / f"{label}.csv", ["--input-file", str(sched_csv)])
    compare(f"{label}: seeded k_in schedule, tclrl == fmpy", ref, ours, outputs)
    return ref


def check_feeder_model_exchange(tclrl, fmu, schedule, stop, work):
    """The feeder's Model Exchange interface: tclrl's BDF against fmpy's
    CVode, both at ME_SOLVER_RTOL, with the seeded k_in schedule."""
    outputs = ["P_total", "P_ref", "v"]
    sched_csv = work / "schedule_me.csv"
    with open(sched_csv, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time", "k_in"])
        w.writerows(schedule)
    ref = simulate_fmu(str(fmu), fmi_type="ModelExchange", solver="CVode", stop_time=stop, output_interval=1.0,
                       relative_tolerance=ME_SOLVER_RTOL, record_events=False,
                       input=fmpy_input(schedule, stop), output=outputs)
    ours = tclrl_simulate(tclrl, fmu, stop, 1.0, work / "feeder_me.csv",
                          ["--interface", "me", "--relative-tolerance", str(ME_SOLVER_RTOL),
                           "--input-file", str(sched_csv)])
    cs = simulate_fmu(str(fmu), fmi_type="CoSimulation", stop_time=stop, output_interval=1.0,
                      input=fmpy_input(schedule, stop), output=outputs)
    n = min(len(ref["time"]), len(ours["time"]))

    def worst(a, b):
        w = max_rel_diff(a["time"][:n], b["time"][:n])
        for o in outputs:
            w = max(w, max_rel_diff(a[o][:n], b[o][:n]))
        return w

    me_me, ours_cs, fmpy_cs = worst(ref, ours), worst(ours, cs), worst(ref, cs)
    check("ME Feeder: seeded k_in schedule, tclrl --interface me (BDF) == fmpy ModelExchange (CVode)",
          len(ref["time"]) == len(ours["time"]) and me_me <= RTOL_ME_FEEDER,
          f"max relative difference {me_me:.3e} (tolerance {RTOL_ME_FEEDER:g}) over {n} rows "
          f"({len(ref['time'])} fmpy, {len(ours['time'])} tclrl), outputs {', '.join(outputs)}; "
          f"against the CS interface (fmpy): tclrl ME {ours_cs:.3e}, fmpy ME {fmpy_cs:.3e}")


def check_source_build(fmu, schedule, stop, binary_result, work):
    from fmpy import extract
    from fmpy.build import build_platform_binary

    unzipdir = Path(extract(str(fmu), unzipdir=str(work / "from_sources")))
    shutil.rmtree(unzipdir / "binaries")
    build_platform_binary(unzipdir)
    outputs = ["P_total", "P_ref", "v"]
    built = simulate_fmu(str(unzipdir), fmi_type="CoSimulation", stop_time=stop, output_interval=1.0,
                         input=fmpy_input(schedule, stop), output=outputs)
    compare("Feeder: binary compiled by fmpy from sources/ == shipped binary", binary_result, built, outputs)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tclrl", default=str(ROOT / "target" / "release" / "tclrl"))
    ap.add_argument("--fmu", default=str(ROOT / "fmus" / "Feeder.fmu"))
    ap.add_argument("--seed", type=int, default=2020)
    args = ap.parse_args()
    tclrl = str(Path(args.tclrl).resolve())

    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        fmu = Path(args.fmu)
        subprocess.run([tclrl, "export", str(ROOT / "modelica" / "TCLGrid.mo"), "--model", "TCLGrid.Feeder",
                        "-o", str(fmu)], check=True)

        fixture = build_fixture_fmu(work)
        if fixture is not None:
            check_plain_simulation(tclrl, fixture, "fixture first_order", 10.0, 0.1, work)
            check_fixture_options(tclrl, fixture, work)
            check_self_termination(tclrl, work)
        check_model_exchange(tclrl, fixture, work)
        check_plain_simulation(tclrl, fmu, "Feeder (k_in = 0)", 200.0, 1.0, work)

        problems = validate_fmu(str(fmu))
        check("Feeder: fmpy validate_fmu", not problems, "; ".join(problems) if problems else "no problems")

        stop = 200.0
        schedule = k_schedule(args.seed, stop)
        print(f"k_in schedule seed: {args.seed}")
        binary_result = check_schedule(tclrl, fmu, "Feeder", schedule, stop, work)
        check_feeder_model_exchange(tclrl, fmu, schedule, stop, work)
        check_source_build(fmu, schedule, stop, binary_result, work)

        # The tap changer variant (time events, discrete v): a valid
        # modelDescription and the same trajectory under fmpy.
        tap = work / "TapFeeder.fmu"
        subprocess.run([tclrl, "export", str(ROOT / "modelica" / "TCLGrid.mo"), "--model", "TCLGrid.TapFeeder",
                        "-o", str(tap)], check=True)
        problems = validate_fmu(str(tap))
        check("TapFeeder: fmpy validate_fmu", not problems, "; ".join(problems) if problems else "no problems")
        check_schedule(tclrl, tap, "TapFeeder", schedule, stop, work)

    failed = [n for n, ok in CHECKS if not ok]
    print(f"{len(CHECKS) - len(failed)} passed, {len(failed)} failed")
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
