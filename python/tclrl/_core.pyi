"""Type stubs of the compiled extension `tclrl._core` (crates/py)."""

from os import PathLike
from typing import Any, Sequence

import numpy as np
import numpy.typing as npt

__version__: str

class TclrlError(Exception):
    """Base class of every error raised by tclrl."""

class ConfigError(TclrlError):
    """A setting, an environment file or an argument is wrong (unknown variables come with suggestions)."""

class ModelError(TclrlError):
    """The model could not be found, exported or opened."""

class SimulationError(TclrlError):
    """The model failed while running (the message names the time and the FMU's last log lines)."""

class ResetNeeded(TclrlError):
    """step() on an episode that has ended (or failed): call reset() first."""

class Spec:
    """An environment with its model resolved and checked; `Env` and
    `VecEnv` instances are made from it."""

    @staticmethod
    def feeder(
        backend: str,
        settings: str,
        fmu: str | PathLike[str] | None = None,
        tcls: int | None = None,
        isolate: bool = False,
    ) -> Spec:
        """The paper's feeder of `tcls` TCLs (default 20); `settings` is a JSON object of the `[env]` keys."""
    @staticmethod
    def from_file(path: str | PathLike[str], fmu: str | PathLike[str] | None = None, isolate: bool = False) -> Spec:
        """An environment file."""
    @staticmethod
    def from_json(
        json: str, base_dir: str | PathLike[str], fmu: str | PathLike[str] | None = None, isolate: bool = False
    ) -> Spec:
        """An environment file's content as JSON; relative paths start at `base_dir`."""
    def to_toml(self) -> str:
        """The environment file of this environment, as TOML."""
    @property
    def model(self) -> str: ...
    @property
    def fmu_path(self) -> str | None: ...
    @property
    def label(self) -> str: ...

class Env:
    """One environment stepped in Rust."""

    def __init__(self, spec: Spec) -> None: ...
    def layout(self) -> dict[str, Any]:
        """`n_actions`, `action_values`, `action_variables`, `observation_names`,
        `low`, `high`, `steps`, `step_size`, `model`, `reset_strategy`."""
    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[npt.NDArray[np.float64], dict[str, Any]]: ...
    def step(self, action: int) -> tuple[npt.NDArray[np.float64], float, bool, bool, dict[str, Any]]: ...
    def close(self) -> None: ...
    @property
    def closed(self) -> bool: ...
    def trajectory(self) -> dict[str, npt.NDArray[np.float64]]: ...
    def metric(self) -> float: ...
    @property
    def episode_seed(self) -> int: ...
    @property
    def steps(self) -> int: ...
    @property
    def time(self) -> float: ...
    @property
    def training(self) -> bool: ...

class VecEnv:
    """`num_envs` environments stepped in parallel without the GIL (next-step autoreset)."""

    def __init__(self, spec: Spec, num_envs: int) -> None: ...
    @property
    def num_envs(self) -> int: ...
    def layout(self) -> dict[str, Any]: ...
    def reset(
        self, seeds: Sequence[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[npt.NDArray[np.float64], dict[str, Any]]: ...
    def step(
        self, actions: npt.ArrayLike
    ) -> tuple[
        npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.bool_], npt.NDArray[np.bool_], dict[str, Any]
    ]: ...
    def metrics(self) -> npt.NDArray[np.float64]: ...
    def close(self) -> None: ...
    @property
    def closed(self) -> bool: ...

def serve_worker(args: list[str]) -> int:
    """The FMU isolation worker's serve loop (`python -m tclrl._worker`); the exit status."""

def rust_step_loop(spec: Spec, actions: list[int], steps: int, seed: int = 0) -> tuple[float, int]:
    """The bench script's Rust-side loop: seconds spent stepping (resets excluded) and steps."""
