"""Errors arrive as tclrl exceptions with the CLI's messages."""

import zipfile

import pytest

import tclrl
from conftest import ROOT, run_cli


def test_unknown_variables_get_the_clis_suggestions(tmp_path, tclrl_bin):
    text = (ROOT / "examples/cartpole/env.toml").read_text()
    text = text.replace('variable = "x_dot"', 'variable = "x_dott"')
    text = text.replace('file = "CartPole.mo"', f'file = "{ROOT / "examples/cartpole/CartPole.mo"}"')
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    with pytest.raises(tclrl.ConfigError) as e:
        tclrl.FmuEnv(bad)
    message = str(e.value)
    assert 'observation[1].variable = "x_dott": no such variable in the model (did you mean `x_dot`' in message
    cli = run_cli(tclrl_bin, "env", "check", bad, check=False)
    assert cli.returncode != 0
    problem = message.splitlines()[1].strip()
    assert f"{bad}: {problem}" in cli.stderr


def test_unknown_settings_and_backends_get_suggestions():
    with pytest.raises(tclrl.ConfigError, match=r"unknown feeder setting `lenght` \(did you mean `length`\?\)"):
        tclrl.FeederEnv(lenght=10.0)
    with pytest.raises(tclrl.ConfigError, match="did you mean `native`"):
        tclrl.FeederEnv(backend="nativ")
    with pytest.raises(tclrl.ConfigError, match="a whole number of control steps"):
        tclrl.FeederEnv(dt=3.0, length=10.0)


def test_an_fmu_failure_names_the_time_and_the_fmus_log_lines_as_the_cli_does(tclrl_bin, feeder_fmu, tmp_path):
    # An ambient temperature the FMU's solver cannot follow (settings that
    # make no physical sense, such as T_v = 0, are refused before any run).
    env = tclrl.FeederEnv(backend="fmu", fmu=feeder_fmu, parameters={"theta_a": 1e300})
    env.reset(seed=0)
    with pytest.raises(tclrl.SimulationError) as e:
        env.step(0)
    message = str(e.value)
    assert "simulation failed at t = 0" in message
    assert "last FMU messages:\n  [fmi2Error logStatusError] step size 0 too small at t=0" in message
    with pytest.raises(tclrl.ResetNeeded):
        env.step(0)
    cli = run_cli(
        tclrl_bin, "baseline", "--backend", "fmu", "--fmu", feeder_fmu, "--set", "episodes=1",
        "--set", "env.parameters.theta_a=1e300", "--quiet", "--out", str(tmp_path / "run"), check=False,
    )
    assert message in cli.stderr, cli.stderr


def test_a_missing_fmu_is_a_model_error():
    with pytest.raises(tclrl.ModelError, match="opening /nonexistent/F.fmu"):
        tclrl.FeederEnv(backend="fmu", fmu="/nonexistent/F.fmu")


def once_per_process(src, dst):
    """A copy of `src` declaring canBeInstantiatedOnlyOncePerProcess."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = data.replace(b"<CoSimulation", b'<CoSimulation canBeInstantiatedOnlyOncePerProcess="true"', 1)
            zout.writestr(item, data)


def test_an_fmu_allowed_once_per_process_gets_one_live_instance(tmp_path, feeder_fmu):
    once = tmp_path / "Once.fmu"
    once_per_process(feeder_fmu, once)
    with pytest.raises(tclrl.ModelError, match="canBeInstantiatedOnlyOncePerProcess.*AsyncVectorEnv"):
        tclrl.VectorEnv(tclrl.feeder_spec("fmu", fmu=once), 2)
    first = tclrl.FeederEnv(backend="fmu", fmu=once)
    with pytest.raises(tclrl.ModelError, match="an instance of it is alive"):
        tclrl.FeederEnv(backend="fmu", fmu=once)
    first.close()
    second = tclrl.FeederEnv(backend="fmu", fmu=once)
    second.reset(seed=0)
    second.close()
    single = tclrl.VectorEnv(tclrl.feeder_spec("fmu", fmu=once), 1)
    single.reset(seed=0)
    single.step([0])
