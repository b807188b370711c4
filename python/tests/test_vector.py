"""VectorEnv: Gymnasium 1.x next-step autoreset, seeds, parallel stepping."""

import bisect
import os
import sys
import threading
import time
import warnings

import gymnasium as gym
import numpy as np
import pytest

import tclrl


def test_vector_env_is_a_gymnasium_vector_env_with_next_step_autoreset():
    venv = tclrl.VectorEnv(tclrl.feeder_spec(dt=5.0, length=15.0), 3)
    assert isinstance(venv, gym.vector.VectorEnv)
    assert venv.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    assert venv.action_space == gym.spaces.MultiDiscrete([5, 5, 5])
    obs, info = venv.reset(seed=10)
    assert obs.shape == (3, 2) and list(info["seed"]) == [10, 11, 12]
    for _ in range(2):
        obs, rew, term, trunc, info = venv.step(np.array([1, 2, 3]))
        assert not trunc.any() and info == {}
    obs, rew, term, trunc, info = venv.step([1, 2, 3])
    assert trunc.all() and not term.any()
    obs, rew, term, trunc, info = venv.step([4, 4, 4])
    assert list(rew) == [0.0, 0.0, 0.0] and not (term | trunc).any()
    assert info["_seed"].all() and obs in venv.observation_space


def test_sub_environments_replay_the_single_environments_episodes():
    spec = tclrl.feeder_spec(dt=5.0, length=20.0)
    venv = tclrl.VectorEnv(spec, 2)
    single = tclrl.FeederEnv(dt=5.0, length=20.0)
    vobs, _ = venv.reset(seed=[4, 9])
    sobs, _ = single.reset(seed=9)
    assert np.array_equal(vobs[1], sobs)
    actions = [0, 1, 2, 3]
    for episode in range(2):
        for a in actions:
            vobs, vrew, *_ = venv.step([a, a])
            sobs, srew, *_ = single.step(a)
            assert np.array_equal(vobs[1], sobs) and vrew[1] == srew
        vobs, _, _, _, info = venv.step([0, 0])  # autoreset with the next seed
        sobs, sinfo = single.reset()
        assert np.array_equal(vobs[1], sobs) and info["seed"][1] == sinfo["seed"]


def test_more_sub_environments_than_cores_each_replay_their_single_environment():
    # Five sub-environments are split into one share per core (the caller's
    # and the workers'); which thread steps one changes nothing in its numbers.
    spec = tclrl.feeder_spec(dt=5.0, length=20.0, init="stochastic")
    venv = tclrl.VectorEnv(spec, 5)
    singles = [tclrl.FeederEnv(dt=5.0, length=20.0, init="stochastic") for _ in range(5)]
    rng = np.random.default_rng(3)
    vobs, _ = venv.reset(seed=100)
    for i, env in enumerate(singles):
        sobs, _ = env.reset(seed=100 + i)
        assert np.array_equal(vobs[i], sobs)
    for _ in range(12):  # three episodes, with the autoresets between them
        actions = rng.integers(0, 5, size=5)
        vobs, vrew, vterm, vtrunc, info = venv.step(actions)
        for i, env in enumerate(singles):
            if "_seed" in info and info["_seed"][i]:
                sobs, sinfo = env.reset()
                assert info["seed"][i] == sinfo["seed"]
            else:
                sobs, srew, sterm, strunc, _ = env.step(int(actions[i]))
                assert vrew[i] == srew and vterm[i] == sterm and vtrunc[i] == strunc
            assert np.array_equal(vobs[i], sobs)
    venv.close()


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs os.fork")
def test_a_forked_child_gets_an_error_not_a_hang_from_its_parents_vector_env():
    venv = tclrl.VectorEnv(tclrl.feeder_spec(dt=5.0, length=20.0), 2)
    venv.reset(seed=1)
    read, write = os.pipe()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # fork of a multi-threaded process
        pid = os.fork()
    if pid == 0:
        os.close(read)
        try:
            venv.step([0, 0])
            message = b"stepped"
        except tclrl.TclrlError as e:
            message = str(e).encode()
        os.write(write, message)
        os._exit(0)
    os.close(write)
    with os.fdopen(read, "rb") as f:
        message = f.read().decode()
    os.waitpid(pid, 0)
    assert "forked process" in message and "spawn" in message, message
    venv.step([0, 0])  # the parent's threads are untouched
    venv.close()


def test_errors_name_the_sub_environment_and_reset_it_next(feeder_fmu):
    # An ambient temperature the FMU's solver cannot follow (settings that
    # make no physical sense, such as T_v = 0, are refused before any run).
    venv = tclrl.VectorEnv(tclrl.feeder_spec("fmu", fmu=feeder_fmu, parameters={"theta_a": 1e300}), 2)
    venv.reset(seed=0)
    with pytest.raises(tclrl.SimulationError, match=r"(?s)sub-environment 0: .*step size 0 too small"):
        venv.step([0, 0])
    with pytest.raises(tclrl.ConfigError, match="3 actions for 2 sub-environments"):
        venv.step([0, 0, 0])
    venv.close()
    with pytest.raises(tclrl.TclrlError, match="closed"):
        venv.step([0, 0])


def test_make_vec_uses_the_rust_vector_env():
    venv = gym.make_vec("tclrl/Feeder-v0", num_envs=2, vectorization_mode="vector_entry_point", dt=5.0)
    assert isinstance(venv.unwrapped, tclrl.VectorEnv)
    venv.reset(seed=0)
    venv.step(venv.action_space.sample())
    venv.close()


@pytest.mark.parametrize("num_envs", [1, 2])
def test_step_releases_the_gil(feeder_fmu, num_envs):
    """Another Python thread runs *during* vector steps. A thread reads the
    clock only while it holds the GIL, and with a long switch interval the
    main thread gives the GIL up only where it releases it itself: a tick
    strictly inside a step's interval means the step ran without the GIL.
    (Holding the GIL, as a single `FeederEnv.step` does, leaves at most a
    forced switch or two in the whole loop.)"""
    # Long steps (one 200 s step of the FMU each) leave the other thread time to get in.
    venv = tclrl.VectorEnv(tclrl.feeder_spec("fmu", fmu=feeder_fmu, dt=200.0, length=200.0), num_envs)
    venv.reset(seed=0)
    ticks = []
    stop = threading.Event()

    def ticker():
        while not stop.is_set():
            ticks.append(time.perf_counter())
            time.sleep(0)

    intervals = []
    switch = sys.getswitchinterval()
    sys.setswitchinterval(1.0)
    t = threading.Thread(target=ticker)
    t.start()
    try:
        for _ in range(200):
            t0 = time.perf_counter()
            venv.step([1] * num_envs)
            intervals.append((t0, time.perf_counter()))
    finally:
        stop.set()
        t.join()
        sys.setswitchinterval(switch)
    with_ticks = sum(1 for a, b in intervals if bisect.bisect_left(ticks, b) > bisect.bisect_right(ticks, a))
    assert with_ticks >= 20, f"{len(ticks)} ticks, during {with_ticks} of {len(intervals)} steps"
