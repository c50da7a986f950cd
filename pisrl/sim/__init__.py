"""The helicopter hovering simulator: dynamics, rollouts, the MDPs, the teacher, the environment.

* :mod:`pisrl.sim.helicopter` — the compiled dynamics kernel and rollouts;
* :mod:`pisrl.sim.mdps` — the competition's training MDPs and its MDP sampler;
* :mod:`pisrl.sim.teacher` — the competition's baseline controller, PI-SRL's teacher;
* :mod:`pisrl.sim.env` — the Gymnasium environment ``pisrl/HelicopterHover-v0``.

``docs/simulator.md`` describes the model in the project's own words.
"""
