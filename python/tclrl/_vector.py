"""`VectorEnv`: a `gymnasium.vector.VectorEnv` around `tclrl._core.VecEnv`,
which steps every sub-environment on Rust threads with the GIL released."""

from __future__ import annotations

import os
from typing import Any, Sequence

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode
from gymnasium.vector import VectorEnv as GymVectorEnv
from gymnasium.vector.utils import batch_space

from tclrl import _core
from tclrl._envs import EnvSource, env_spec, feeder_spec


class VectorEnv(GymVectorEnv):
    """``num_envs`` copies of one environment (a :class:`tclrl.Spec`, an
    environment file's path or dict), stepped together.

    Autoreset is Gymnasium's default, next-step: after a sub-environment's
    last step, its next ``step`` resets it (its action is ignored, the
    reward is 0, both flags are False) and ``info["seed"]`` (masked by
    ``info["_seed"]``) gives the new episode's seed. ``reset(seed=S)`` seeds
    sub-environment ``i`` with ``S + i`` (a list: one seed each); later
    resets continue each sub-environment's seed sequence, as
    :class:`tclrl.FeederEnv` does. An FMU that allows one instance per
    process cannot have ``num_envs > 1`` here (use
    ``gymnasium.vector.AsyncVectorEnv`` over :class:`tclrl.FmuEnv`).
    """

    metadata: dict[str, Any] = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, env_spec_or_file: EnvSource, num_envs: int, render_mode: str | None = None) -> None:
        if render_mode is not None:
            raise _core.ConfigError(f"render_mode {render_mode!r}: tclrl environments do not render")
        self.render_mode = None
        self.tclrl_spec = env_spec(env_spec_or_file)
        self._core = _core.VecEnv(self.tclrl_spec, int(num_envs))
        layout = self._core.layout()
        self.num_envs = int(num_envs)
        self.single_action_space = spaces.Discrete(layout["n_actions"])
        self.single_observation_space = spaces.Box(layout["low"], layout["high"], dtype=np.float64)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_values: tuple[tuple[float, ...], ...] = tuple(tuple(v) for v in layout["action_values"])
        self.observation_names: tuple[str, ...] = tuple(layout["observation_names"])
        self.max_steps: int = layout["steps"]

    def reset(
        self, *, seed: int | Sequence[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        if seed is None:
            seeds = None
            super().reset(seed=None)
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(self.num_envs)]
            super().reset(seed=int(seed))
        else:
            seeds = [None if s is None else int(s) for s in seed]
            super().reset(seed=None)
        return self._core.reset(seeds, options)

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        return self._core.step(actions)

    def metrics(self) -> np.ndarray:
        """Each sub-environment's current-episode metric."""
        return self._core.metrics()

    def close_extras(self, **kwargs: Any) -> None:
        self._core.close()


def feeder_vector(
    num_envs: int,
    backend: str = "native",
    fmu: str | os.PathLike[str] | None = None,
    tcls: int | None = None,
    **settings: Any,
) -> VectorEnv:
    """`gymnasium.make_vec("tclrl/Feeder-v0", num_envs, vectorization_mode="vector_entry_point", ...)`."""
    return VectorEnv(feeder_spec(backend, fmu, tcls, **settings), num_envs)


def fmu_vector(num_envs: int, env: EnvSource, fmu: str | os.PathLike[str] | None = None) -> VectorEnv:
    """`gymnasium.make_vec("tclrl/Fmu-v0", num_envs, vectorization_mode="vector_entry_point", env=...)`."""
    return VectorEnv(env_spec(env, fmu), num_envs)
