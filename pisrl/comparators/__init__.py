"""The learners PI-SRL is compared with.

* :mod:`pisrl.comparators.evolution` — the evolutionary neuro-controller learner of Fig. 10
  (its parameters, its controller, its run loop), with the search strategies of
  :mod:`pisrl.comparators.cma`;
* :mod:`pisrl.comparators.risk_sensitive` — the journal's risk-sensitive comparator (D24);
* :mod:`pisrl.comparators.shield` — beyond the paper: the teacher as a shield around it.

Imports: nothing (a package of modules). Its modules import the simulator, the algorithm and
the harness's runs and storage (:mod:`pisrl.experiments`); the harness plans their units by
name, never imports them at the top of a module.
"""
