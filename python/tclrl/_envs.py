"""`FeederEnv` and `FmuEnv`: `gymnasium.Env` subclasses around the Rust
environment `tclrl._core.Env`."""

from __future__ import annotations

import json
import os
from typing import Any, Mapping, Union

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from tclrl import _core

EnvSource = Union[str, "os.PathLike[str]", Mapping[str, Any], _core.Spec]


def feeder_spec(
    backend: str = "native",
    fmu: str | os.PathLike[str] | None = None,
    tcls: int | None = None,
    *,
    isolate: bool = False,
    **settings: Any,
) -> _core.Spec:
    """The paper's feeder as a :class:`tclrl.Spec`.

    ``backend="native"`` runs the Rust reference model; ``"fmu"`` the FMU at
    ``fmu``, or, without one, the feeder FMU exported from the package's own
    Modelica source into the user cache on first use (``$TCLRL_CACHE_DIR``,
    else ``~/.cache/tclrl``; exporting needs a C compiler once).
    ``settings`` are the keys of the feeder configs' ``[env]`` table:
    ``dt``, ``t_start``, ``length``, ``rpl`` (e.g.
    ``{"profile": "step_down", "high": 1.4, "low": 1.1}``), ``init``
    (``"stochastic"`` or ``"deterministic"``), ``actions``, ``reward_scale``,
    ``overshoot_limit``, ``overshoot_reward``, ``termination``
    (``"training_only"``, ``"always"``, ``"never"``), ``parameters``.
    ``tcls`` is the number of TCLs of the native feeder or of the exported
    one (default 20; an FMU given by ``fmu`` has its own). The settings are
    the paper's, for 20 TCLs: on a feeder of another size their reference
    powers, RPL levels, power bins and observation bounds scale by
    ``n / 20``, as in the CLI's experiments. ``isolate=True`` runs the FMU in
    worker processes (see :func:`env_spec`).
    """
    return _core.Spec.feeder(backend, json.dumps(settings), None if fmu is None else os.fspath(fmu), tcls, isolate)


def env_spec(env: EnvSource, fmu: str | os.PathLike[str] | None = None, isolate: bool = False) -> _core.Spec:
    """An environment file (a path, or its content as a dict such as
    ``tomllib.load`` gives) as a :class:`tclrl.Spec`; ``fmu`` replaces the
    file's model. A :class:`tclrl.Spec` is returned as it is.

    ``isolate=True`` runs each instance of the FMU in a worker process of
    its own (this interpreter running ``python -m tclrl._worker``): a
    segfault, an ``exit`` or a garbled logger call of the FMU raises
    :class:`SimulationError` naming the FMU, the FMI call and the time,
    and this interpreter lives on. It costs one round trip per step."""
    fmu_path = None if fmu is None else os.fspath(fmu)
    if isinstance(env, _core.Spec):
        if fmu_path is not None or isolate:
            raise _core.ConfigError(
                "fmu= and isolate= cannot change the model of a Spec; pass the file or dict instead"
            )
        return env
    if isinstance(env, Mapping):
        return _core.Spec.from_json(json.dumps(dict(env)), os.getcwd(), fmu_path, isolate)
    return _core.Spec.from_file(os.fspath(env), fmu_path, isolate)


class TclrlEnv(gym.Env):
    """A Gymnasium environment stepped in Rust (base of :class:`FeederEnv`
    and :class:`FmuEnv`).

    - ``action_space``: ``Discrete(n)``, every combination of the action
      values (``action_values[a]`` gives action ``a``'s values);
    - ``observation_space``: ``Box`` (float64) of the observed variables
      (``observation_names``), bounded by their ``range`` in the
      environment file, else by the largest finite float;
    - ``reset(seed=S)`` replays the episode the CLI runs with episode seed
      ``S``; ``reset()`` continues with the next seed derived from the last
      one (``info["seed"]`` is the episode's seed);
      ``options={"training": False}`` makes the next episodes evaluation
      episodes (``done`` does not end them under ``done_ends = "training"``);
    - ``close()`` frees the model instance.
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, spec: _core.Spec, render_mode: str | None = None) -> None:
        if render_mode is not None:
            raise _core.ConfigError(f"render_mode {render_mode!r}: tclrl environments do not render")
        self.render_mode = None
        self.tclrl_spec = spec
        self._core = _core.Env(spec)
        layout = self._core.layout()
        self.action_space = spaces.Discrete(layout["n_actions"])
        self.observation_space = spaces.Box(layout["low"], layout["high"], dtype=np.float64)
        self.action_values: tuple[tuple[float, ...], ...] = tuple(tuple(v) for v in layout["action_values"])
        self.action_variables: tuple[str, ...] = tuple(layout["action_variables"])
        self.observation_names: tuple[str, ...] = tuple(layout["observation_names"])
        self.max_steps: int = layout["steps"]
        self.step_size: float = layout["step_size"]
        self.model: str = layout["model"]
        self.reset_strategy: str = layout["reset_strategy"]

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        return self._core.reset(seed, options)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        return self._core.step(action)

    def close(self) -> None:
        self._core.close()

    def trajectory(self) -> dict[str, np.ndarray]:
        """The current episode's samples by column (``t``, every variable
        read, the action values), the initial one included."""
        return self._core.trajectory()

    def metric(self) -> float:
        """The current episode's metric (the feeder: its MSE), as the CLI's
        ``episodes.csv`` reports it."""
        return self._core.metric()

    @property
    def episode_seed(self) -> int:
        return self._core.episode_seed

    @property
    def time(self) -> float:
        return self._core.time


class FeederEnv(TclrlEnv):
    """The paper's feeder: 20 TCLs (``tcls``), a voltage controller whose gain ``k`` is
    the action (default ``[0.1, 0.5, 1, 2, 7]``), observation
    ``[P_ref, P_total]``, reward ``-1000 (P_total - P_ref)^2``, the episode
    ends with -1000 when ``P_total > P_ref + 1`` (in training episodes), 200
    steps of 1 s. See :func:`feeder_spec` for ``backend``, ``fmu`` and the
    settings."""

    def __init__(
        self,
        backend: str = "native",
        fmu: str | os.PathLike[str] | None = None,
        render_mode: str | None = None,
        tcls: int | None = None,
        isolate: bool = False,
        **settings: Any,
    ) -> None:
        super().__init__(feeder_spec(backend, fmu, tcls, isolate=isolate, **settings), render_mode)


class FmuEnv(TclrlEnv):
    """Any environment file of the CLI (``tclrl env template``; an FMU, a
    Modelica source exported on first use, or the native feeder), from its
    path or its content as a dict; ``fmu`` replaces the file's model;
    ``isolate=True`` runs the FMU in worker processes (see :func:`env_spec`)."""

    def __init__(
        self,
        env: EnvSource,
        fmu: str | os.PathLike[str] | None = None,
        render_mode: str | None = None,
        isolate: bool = False,
    ) -> None:
        super().__init__(env_spec(env, fmu, isolate), render_mode)
