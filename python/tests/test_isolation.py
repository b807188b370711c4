"""Crash isolation from Python: ``isolate=True`` runs the FMU in a worker
process (``python -m tclrl._worker``), so an FMU that crashes raises
:class:`tclrl.SimulationError` and the interpreter lives on."""

import os
import re
import shutil
import subprocess
import zipfile
from pathlib import Path

import pytest

import tclrl

ROOT = Path(__file__).resolve().parents[2]
FIXTURES = ROOT / "crates/fmu-worker/tests"


@pytest.fixture(scope="module")
def faulty_fmu(tmp_path_factory):
    """The worker tests' fixture FMU, which crashes as `$FAULTY_FMU_FAULT` says."""
    if shutil.which(os.environ.get("CC", "cc")) is None:
        pytest.skip("no C compiler")
    d = tmp_path_factory.mktemp("faulty")
    so = d / "faulty.so"
    cc = os.environ.get("CC", "cc")
    subprocess.run(
        [cc, "-O1", "-shared", "-fPIC", "-fvisibility=hidden", "-w", "-o", str(so), str(FIXTURES / "fixtures/faulty.c")],
        check=True,
    )
    common = (FIXTURES / "common/mod.rs").read_text()
    md = re.search(r'r#"(.*?)"#', common, re.S).group(1)
    fmu = d / "faulty.fmu"
    with zipfile.ZipFile(fmu, "w") as z:
        z.writestr("modelDescription.xml", md)
        z.write(so, "binaries/linux64/faulty.so")
    return fmu


def faulty_env(fmu):
    return {
        "fmu": str(fmu),
        "time": {"step": 0.5, "steps": 10},
        "action": [{"variable": "u", "values": [0.0, 1.0]}],
        "observation": [{"variable": "x", "bins": {"strategy": "equal_width", "lo": 0.0, "hi": 1.0, "n": 5}}],
        "episode": {"reward": "-abs(x - 0.5)"},
    }


def test_a_segfaulting_fmu_raises_simulation_error_and_the_interpreter_lives(faulty_fmu, monkeypatch):
    monkeypatch.setenv("FAULTY_FMU_FAULT", "segv")
    monkeypatch.setenv("FAULTY_FMU_AT_STEP", "3")
    env = tclrl.FmuEnv(faulty_env(faulty_fmu), isolate=True)
    assert "isolated" in env.model
    env.reset(seed=1)
    env.step(0)
    env.step(1)
    with pytest.raises(tclrl.SimulationError) as e:
        env.step(0)
    message = str(e.value)
    assert "SIGSEGV" in message and "fmi2DoStep" in message, message
    env.close()
    # Still here, and a fresh isolated environment works until its fault.
    again = tclrl.FmuEnv(faulty_env(faulty_fmu), isolate=True)
    again.reset(seed=1)
    again.step(0)
    again.close()


def test_an_isolated_environment_steps_as_one_in_process(faulty_fmu):
    def run(isolate):
        env = tclrl.FmuEnv(faulty_env(faulty_fmu), isolate=isolate)
        obs, _ = env.reset(seed=4)
        rows = [obs.tolist()]
        for a in [0, 1, 1, 0, 1]:
            obs, reward, *_ = env.step(a)
            rows.append([*obs.tolist(), reward])
        env.close()
        return rows

    assert run(True) == run(False)


def test_fmus_are_opened_through_the_unpack_cache(faulty_fmu, private_cache):
    env = tclrl.FmuEnv(faulty_env(faulty_fmu))
    env.reset(seed=1)
    env.close()
    unpacked = [p for p in (private_cache / "unpacked").iterdir() if (p / "binaries/linux64/faulty.so").is_file()]
    assert len(unpacked) == 1, unpacked
    assert (unpacked[0] / ".tclrl-manifest").is_file()
