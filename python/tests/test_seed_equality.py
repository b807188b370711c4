"""An episode run from Python with seed S is the CLI's episode with seed S:
same trajectory and MSE, bit for bit, on both backends."""

import csv

import numpy as np
import pytest

import tclrl
from conftest import run_cli


def cli_sweep(tclrl_bin, out, backend, feeder_fmu, tcls=None):
    args = ["sweep", "--backend", backend, "--seed", 5, "--set", "episodes=2", "--set", "evaluate_episodes=0"]
    if backend == "fmu":
        args += ["--fmu", feeder_fmu]
    if tcls is not None:
        args += ["--tcls", tcls]
    run_cli(tclrl_bin, *args, "--quiet", "--out", out)
    with open(out / "episodes.csv") as f:
        rows = [r for r in csv.DictReader(f) if float(r["k"]) == 2.0]
    with open(out / "trajectory_sweep_k2.csv") as f:
        reader = csv.reader(f)
        header = next(reader)
        traj = np.array([[float(x) for x in r] for r in reader])
    return rows, header, traj


@pytest.mark.parametrize("backend,tcls", [("native", None), ("fmu", None), ("native", 200)])
def test_python_replays_the_clis_episodes_with_their_seeds(tmp_path, tclrl_bin, feeder_fmu, backend, tcls):
    """With 200 TCLs the settings' reference powers and bins scale by 10 in both."""
    rows, header, traj = cli_sweep(tclrl_bin, tmp_path / backend, backend, feeder_fmu, tcls)
    assert len(rows) == 2
    env = tclrl.FeederEnv(backend=backend, fmu=feeder_fmu if backend == "fmu" else None, tcls=tcls)
    if tcls == 200:
        assert list(env.observation_space.high) == [40.0, 40.0]
    k2 = env.action_values.index((2.0,))
    for i, row in enumerate(rows):
        env.reset(seed=int(row["seed"]), options={"training": False})
        steps = 0
        while True:
            _, _, terminated, truncated, _ = env.step(k2)
            steps += 1
            if terminated or truncated:
                break
        assert steps == int(row["steps"])
        assert env.metric() == float(row["mse"]), "the MSE is bit-identical"
        if i == 0:
            got = env.trajectory()
            assert list(got) == header
            assert np.array_equal(np.column_stack([got[c] for c in header]), traj)


def test_the_feeder_fmu_exported_from_the_packages_own_source_is_the_checkouts(feeder_fmu, private_cache):
    embedded = tclrl.FeederEnv(backend="fmu")
    assert str(embedded.tclrl_spec.fmu_path).startswith(str(private_cache))
    checkout = tclrl.FeederEnv(backend="fmu", fmu=feeder_fmu)
    for env in (embedded, checkout):
        env.reset(seed=11)
        for a in [1, 3, 4, 0, 2] * 8:
            env.step(a)
    assert np.array_equal(embedded.trajectory()["P_total"], checkout.trajectory()["P_total"])


def test_a_feeder_of_another_size_is_exported_from_the_packages_source_and_matches_the_native_one():
    fmu = tclrl.FeederEnv(backend="fmu", tcls=30, init="deterministic")
    native = tclrl.FeederEnv(tcls=30, init="deterministic")
    assert fmu.tclrl_spec.fmu_path is not None and list(fmu.observation_space.high) == [6.0, 6.0]
    for env in (fmu, native):
        env.reset(seed=2)
        for a in [1, 3, 4, 0, 2] * 8:
            env.step(a)
    a, b = fmu.trajectory()["P_total"], native.trajectory()["P_total"]
    assert len(a) == 41 and np.max(np.abs(a - b)) < 1e-6
    with pytest.raises(tclrl.ConfigError, match="the FMU has its own number of TCLs"):
        tclrl.FeederEnv(backend="fmu", fmu=fmu.tclrl_spec.fmu_path, tcls=30)
    with pytest.raises(tclrl.ConfigError, match="tcls=0: a feeder has 1 to 100000 TCLs"):
        tclrl.FeederEnv(tcls=0)
