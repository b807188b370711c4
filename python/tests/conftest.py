"""Fixtures of the Python package's tests: the repository's `tclrl`
binary and feeder FMU (scripts/test.sh builds both before pytest runs), and
a private export cache for the whole session."""

import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session", autouse=True)
def private_cache(tmp_path_factory):
    """FMUs exported by the package go to a fresh cache, not the user's."""
    cache = tmp_path_factory.mktemp("tclrl-cache")
    old = os.environ.get("TCLRL_CACHE_DIR")
    os.environ["TCLRL_CACHE_DIR"] = str(cache)
    yield cache
    if old is None:
        del os.environ["TCLRL_CACHE_DIR"]
    else:
        os.environ["TCLRL_CACHE_DIR"] = old


@pytest.fixture(scope="session")
def tclrl_bin():
    """The CLI (`$TCLRL_BIN`, else target/release/tclrl, built if missing)."""
    path = Path(os.environ.get("TCLRL_BIN", ROOT / "target/release/tclrl"))
    if not path.exists():
        subprocess.run(["cargo", "build", "--release", "-p", "tclrl"], cwd=ROOT, check=True)
    return path


@pytest.fixture(scope="session")
def feeder_fmu(tclrl_bin):
    """fmus/Feeder.fmu, exported from modelica/TCLGrid.mo if missing."""
    fmu = ROOT / "fmus/Feeder.fmu"
    if not fmu.exists():
        subprocess.run(
            [str(tclrl_bin), "export", "modelica/TCLGrid.mo", "--model", "TCLGrid.Feeder", "-o", str(fmu)],
            cwd=ROOT,
            check=True,
        )
    return fmu


def run_cli(tclrl_bin, *args, check=True):
    return subprocess.run([str(tclrl_bin), *map(str, args)], cwd=ROOT, capture_output=True, text=True, check=check)
