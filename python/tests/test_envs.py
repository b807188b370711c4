"""FeederEnv and FmuEnv: Gymnasium's API and checker, seeding, spaces,
close(), errors."""

import tomllib
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import tclrl
from conftest import ROOT


def no_warnings(fn):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fn()
    assert [str(w.message) for w in caught] == []


def test_feeder_env_passes_gymnasiums_checker_without_warnings(feeder_fmu):
    for kwargs in [{"backend": "native"}, {"backend": "fmu", "fmu": str(feeder_fmu)}]:
        env = gym.make("tclrl/Feeder-v0", **kwargs)
        no_warnings(lambda: check_env(env.unwrapped))
        env.close()


def test_fmu_env_passes_the_checker_on_cartpole_and_the_feeder_file():
    for path in [ROOT / "examples/cartpole/env.toml", ROOT / "examples/feeder/env.toml"]:
        env = gym.make("tclrl/Fmu-v0", env=str(path))
        no_warnings(lambda: check_env(env.unwrapped))
        env.close()


def test_spaces_follow_the_environment_file():
    env = tclrl.FeederEnv(actions=[0.5, 2.0, 7.0])
    assert isinstance(env, gym.Env)
    assert env.action_space == gym.spaces.Discrete(3)
    assert env.action_values == ((0.5,), (2.0,), (7.0,))
    assert env.observation_names == ("P_ref", "P_total")
    box = env.observation_space
    assert box.dtype == np.float64 and box.shape == (2,)
    assert list(box.low) == [0.0, 0.0] and list(box.high) == [4.0, 4.0]
    assert env.render_mode is None
    cart = tclrl.FmuEnv(ROOT / "examples/cartpole/env.toml")
    assert cart.observation_names == ("x", "x_dot", "theta", "theta_dot")
    assert np.all(cart.observation_space.high == np.finfo(np.float64).max), "no range: unbounded but finite"
    assert cart.reset_strategy == "snapshot"


def test_reset_and_step_return_gymnasiums_types():
    env = tclrl.FeederEnv(dt=5.0, length=20.0)
    obs, info = env.reset(seed=1)
    assert obs.dtype == np.float64 and obs in env.observation_space
    assert info == {"seed": 1, "time": 0.0}
    n = 0
    while True:
        obs, reward, terminated, truncated, info = env.step(np.int64(1))
        n += 1
        assert isinstance(reward, float) and isinstance(terminated, bool) and isinstance(truncated, bool)
        if terminated or truncated:
            break
    assert truncated and n == 4 and env.time == 20.0
    with pytest.raises(tclrl.ResetNeeded, match="call reset first"):
        env.step(0)
    with pytest.raises(tclrl.ConfigError, match=r"action 5 out of range \(0..5\)"):
        env.reset(seed=0) and env.step(5)


def test_the_same_seed_gives_the_same_episode_and_reset_without_seed_continues_the_sequence():
    env = tclrl.FeederEnv()

    def episode(seed):
        obs, info = env.reset(seed=seed)
        rows = [obs]
        for a in [0, 3, 4, 1] * 10:
            rows.append(env.step(a)[0])
        return info["seed"], np.array(rows)

    s1, a = episode(7)
    s2, b = episode(None)
    s3, c = episode(7)
    s4, d = episode(None)
    assert (s1, s3) == (7, 7) and s2 == s4 and s2 != 7
    assert np.array_equal(a, c) and np.array_equal(b, d) and not np.array_equal(a, b)


def test_evaluation_episodes_are_not_ended_by_done():
    # k = 0.1 overshoots... the uncontrolled deterministic feeder exceeds RPL + 1 only with a
    # low overshoot limit; use one that every episode crosses at once.
    env = tclrl.FeederEnv(overshoot_limit=-10.0, init="deterministic")
    env.reset(seed=0)
    _, reward, terminated, _, _ = env.step(0)
    assert terminated and reward == -1000.0
    env.reset(seed=0, options={"training": False})
    _, reward, terminated, _, _ = env.step(0)
    assert not terminated and reward == -1000.0
    with pytest.raises(tclrl.ConfigError, match="did you mean `training`"):
        env.reset(options={"trainig": True})


def test_close_frees_the_model_and_is_idempotent(feeder_fmu):
    env = tclrl.FeederEnv(backend="fmu", fmu=feeder_fmu)
    env.reset(seed=0)
    env.close()
    env.close()
    with pytest.raises(tclrl.TclrlError, match="closed"):
        env.step(0)


def test_fmu_env_takes_a_dict_and_an_fmu_override(feeder_fmu):
    with open(ROOT / "examples/feeder/env.toml", "rb") as f:
        doc = tomllib.load(f)
    env = tclrl.FmuEnv(doc, fmu=feeder_fmu)
    assert "Feeder" in env.model
    obs, _ = env.reset(seed=3)
    native = tclrl.FmuEnv(doc)
    assert np.array_equal(obs, native.reset(seed=3)[0])
    assert "[[observation]]" in env.tclrl_spec.to_toml()


def test_an_environment_files_interface_chooses_model_exchange():
    """`interface = "me"` runs the FMU through tclrl's integrator; the
    feeder's FMU from this exporter has both interfaces."""
    fmu = tclrl.FeederEnv(backend="fmu").tclrl_spec.fmu_path
    with open(ROOT / "examples/feeder/env.toml", "rb") as f:
        doc = tomllib.load(f)
    envs = {i: tclrl.FmuEnv({**doc, "interface": i}, fmu=fmu) for i in ("cs", "me")}
    assert envs["me"].model.endswith(", Model Exchange)") and envs["cs"].model.endswith(", Co-Simulation)")
    for env in envs.values():
        env.reset(seed=4)
        for a in [1, 3, 4, 0, 2] * 4:
            env.step(a)
    p_cs, p_me = (envs[i].trajectory()["P_total"] for i in ("cs", "me"))
    assert len(p_me) == 21 and np.max(np.abs(p_cs - p_me)) < 1e-4
    with pytest.raises(tclrl.ModelError, match="built-in simulator, not an FMU"):
        tclrl.FmuEnv({**doc, "interface": "me"})
