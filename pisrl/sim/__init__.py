"""The helicopter hovering simulator: dynamics, rollouts, the MDPs, the teacher, the environment.

* :mod:`pisrl.sim.dynamics` — the compiled dynamics: constants, one control step, observation
  and reward;
* :mod:`pisrl.sim.helicopter` — the simulator's Python API: the kernels with their arguments
  checked, the wind, rollouts and batches of episodes;
* :mod:`pisrl.sim.mdps` — the competition's training MDPs and its MDP sampler;
* :mod:`pisrl.sim.teacher` — the competition's baseline controller, PI-SRL's teacher;
* :mod:`pisrl.sim.env` — the Gymnasium environment ``pisrl/HelicopterHover-v0`` and
  :class:`SafetyStepWrapper`, its step with the per-step cost as Safety-Gymnasium returns it.

``docs/simulator.md`` describes the model in the project's own words.

Imports: :mod:`pisrl.sim.env` (re-exported). The simulator's modules import one another,
:mod:`pisrl.portable` and :mod:`pisrl.validation` only.
"""

from pisrl.sim.env import ENV_ID, HelicopterHoverEnv, SafetyStepWrapper

__all__ = ["ENV_ID", "HelicopterHoverEnv", "SafetyStepWrapper"]
