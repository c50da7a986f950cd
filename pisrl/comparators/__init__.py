"""The learners PI-SRL is compared with.

* :mod:`pisrl.comparators.evolution` — the evolutionary neuro-controller learner of Fig. 10;
* :mod:`pisrl.comparators.shield` — beyond the paper: the teacher as a shield around it.
"""
