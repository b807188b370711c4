"""tclrl: Gymnasium environments backed by the Rust harness.

The stepping, the model (an FMU through tclrl's FMI importer, or the native
feeder) and the episode logic run in Rust (the extension ``tclrl._core``);
the classes here add the Gymnasium interface.

- :class:`FeederEnv`: the paper's feeder (20 TCLs, gain ``k`` as the
  action), ``backend="native"`` or ``"fmu"``, with the settings of the
  ``[env]`` table of the feeder configs (``dt``, ``rpl``, ``init``, ...).
- :class:`FmuEnv`: any environment file of the CLI (``tclrl env template``),
  from its path or as a dict.
- :class:`VectorEnv`: several sub-environments stepped in parallel on Rust
  threads with the GIL released (Gymnasium's next-step autoreset).

Errors raise :class:`TclrlError` subclasses with the CLI's messages.
"""

from tclrl._core import (
    ConfigError,
    ModelError,
    ResetNeeded,
    SimulationError,
    Spec,
    TclrlError,
    __version__,
)
from tclrl._envs import FeederEnv, FmuEnv, TclrlEnv, env_spec, feeder_spec
from tclrl._vector import VectorEnv

__all__ = [
    "ConfigError",
    "FeederEnv",
    "FmuEnv",
    "ModelError",
    "ResetNeeded",
    "SimulationError",
    "Spec",
    "TclrlEnv",
    "TclrlError",
    "VectorEnv",
    "__version__",
    "env_spec",
    "feeder_spec",
]


def _register() -> None:
    """`gymnasium.make("tclrl/Feeder-v0", backend=...)`, `"tclrl/Fmu-v0"` and
    `gymnasium.make_vec(..., vectorization_mode="vector_entry_point")`."""
    import gymnasium

    if "tclrl/Feeder-v0" not in gymnasium.registry:
        gymnasium.register(
            id="tclrl/Feeder-v0",
            entry_point="tclrl._envs:FeederEnv",
            vector_entry_point="tclrl._vector:feeder_vector",
        )
    if "tclrl/Fmu-v0" not in gymnasium.registry:
        gymnasium.register(
            id="tclrl/Fmu-v0",
            entry_point="tclrl._envs:FmuEnv",
            vector_entry_point="tclrl._vector:fmu_vector",
        )


_register()
