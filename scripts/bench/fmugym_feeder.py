"""The 20-TCL feeder FMU as an fmugym environment (the Python stack a user
would otherwise pick: fmugym + gymnasium + fmpy).

fmugym's `FMUGym` is abstract and is configured through `FMUGymConfig`; the
subclass below only overrides the hooks fmugym documents as meant to be
overridden ("can be overwritten in subclasses"):

- `_create_action_space`: fmugym builds a continuous `Box` from the inputs'
  bounds; tabular Q-learning needs the paper's 5 discrete gains, so the
  action space is `Discrete(5)` and `_process_action` maps an index to k_in.
- `_noisy_init`: fmugym's default samples each random variable from its own
  gymnasium space (whose generator `reset(seed=...)` does not seed) and, in
  0.2.0, writes into an attribute `self.init_states` that the base class
  never creates (AttributeError unless a subclass defines it). We draw
  u_i ~ U[0, 1) from the env's own seeded `self.np_random` instead and also
  set the constant-RPL parameters (P_ref_height = 1.2, P_ref_step = 0).
- `_get_terminated`: fmugym evaluates termination at the START of `step()`
  on the previous observation and calls `self.reset()` itself when
  `time > stop_time` or an observation leaves its `terminations` box, i.e.
  the step that reports "terminated" is already run on a fresh episode. The
  Q-learning loop needs the end of the episode after the step that caused
  it, so this hook reports nothing and the loop ends episodes itself
  (200 steps, or APL > RPL + 1 in learning episodes).
- `compute_reward` (abstract): -1000 (APL - RPL)^2, -1000 on overshoot.

Left as fmugym does it (the cost a user of fmugym pays): `reset()` closes the
instance, deletes the extracted directory, extracts the FMU zip again, loads
the shared library again and instantiates a new FMU (a workaround for an
OpenModelica export bug, per its source comment); outputs are read with one
`getReal` call per output and returned as float32.
"""

import gymnasium as gym
import numpy as np
from fmugym import FMUGym, FMUGymConfig, VarSpace

ACTIONS = [0.1, 0.5, 1.0, 2.0, 7.0]
N_TCL = 20
RPL = 1.2


def feeder_config(fmu_path, stop_time=200.0, dt=1.0, stochastic=True):
    inputs = VarSpace("inputs")
    inputs.add_var_box("k_in", 0.0, 10.0)
    outputs = VarSpace("outputs")
    outputs.add_var_box("P_total", 0.0, 4.0)
    outputs.add_var_box("P_ref", 0.0, 4.0)
    outputs.add_var_box("v", 0.8, 1.2)
    random_vars = VarSpace("random_vars")
    if stochastic:
        for i in range(1, N_TCL + 1):
            random_vars.add_var_box(f"tcl[{i}].u", 0.0, 1.0)
    return FMUGymConfig(
        fmu_path=str(fmu_path),
        start_time=0.0,
        stop_time=stop_time,
        sim_step_size=dt,
        action_step_size=dt,
        inputs=inputs,
        input_noise=VarSpace("input_noise"),
        outputs=outputs,
        output_noise=VarSpace("output_noise"),
        random_vars=random_vars,
        set_point_nominal_start=None,
        set_point_stop=None,
        terminations=VarSpace("terminations"),
    )


class FeederEnv(FMUGym):
    """fmugym env of the feeder: observation [P_total, P_ref, v] (float32)."""

    def __init__(self, config, actions=ACTIONS, rpl=RPL):
        self.actions = list(actions)
        self.rpl = rpl
        self.init_states = {}
        self._param_refs = None
        super().__init__(config)
        names = [v.name for v in self.fmu_description.modelVariables]
        order = list(self.output_dict)
        self.i_apl = order.index("P_total")
        self.i_rpl = order.index("P_ref")
        assert "P_ref_height" in names and "P_ref_step" in names

    def _create_action_space(self, inputs):
        return gym.spaces.Discrete(len(self.actions))

    def _process_action(self, action):
        return np.array([self.actions[int(action)]]) + self._get_input_noise()

    def _noisy_init(self):
        if self._param_refs is None:
            refs = {v.name: v.valueReference for v in self.fmu_description.modelVariables}
            self._param_refs = (refs["P_ref_height"], refs["P_ref_step"])
        h, s = self._param_refs
        init = {h: self.rpl, s: 0.0}
        for _name, (vr, _space) in self.random_vars_refs.items():
            init[vr] = float(self.np_random.uniform(0.0, 1.0))
        return init

    def _get_terminated(self):
        return False, False

    def compute_reward(self, obs, info):
        apl, rpl = float(obs[self.i_apl]), float(obs[self.i_rpl])
        if apl > rpl + 1.0:
            return -1000.0
        return -1000.0 * (apl - rpl) ** 2
