"""The NumPy Q-learning example runs (a few episodes)."""

import subprocess
import sys

from conftest import ROOT


def test_the_numpy_q_learning_example_trains_and_reports_mses():
    out = subprocess.run(
        [sys.executable, str(ROOT / "examples/python/q_learning_numpy.py"), "--episodes", "5", "--test-episodes", "2"],
        capture_output=True, text=True, check=True,
    ).stdout
    assert "training: 5 episodes" in out and "greedy test: mean MSE" in out, out
