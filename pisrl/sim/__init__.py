"""The helicopter hovering simulator: dynamics, rollouts, the MDPs, the teacher, the environment.

* :mod:`pisrl.sim.helicopter` — the compiled dynamics kernel and rollouts;
* :mod:`pisrl.sim.mdps` — the competition's training MDPs and its MDP sampler;
* :mod:`pisrl.sim.teacher` — the competition's baseline controller, PI-SRL's teacher;
* :mod:`pisrl.sim.env` — the Gymnasium environment ``pisrl/HelicopterHover-v0`` and
  :class:`SafetyStepWrapper`, its step with the per-step cost as Safety-Gymnasium returns it.

``docs/simulator.md`` describes the model in the project's own words.
"""

from pisrl.sim.env import ENV_ID, HelicopterHoverEnv, SafetyStepWrapper

__all__ = ["ENV_ID", "HelicopterHoverEnv", "SafetyStepWrapper"]
