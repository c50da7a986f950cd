"""PI-SRL itself: the case base (Eq. 1) and one module per figure of the paper.

* :mod:`pisrl.algorithm.casebase` — cases (s, a, V) with exact nearest-neighbour retrieval;
* :mod:`pisrl.algorithm.safety` — the safety function's step (a known case acts, else the
  teacher), compiled once for every kernel;
* :mod:`pisrl.algorithm.fig3_imitation` — Fig. 3, step 1: imitating the teacher;
* :mod:`pisrl.algorithm.fig4_management` — Fig. 4: case-base management;
* :mod:`pisrl.algorithm.fig5_montecarlo` — Fig. 5: Monte Carlo values of the cases;
* :mod:`pisrl.algorithm.fig6_improvement` — Fig. 6 with Eq. 2, step 2: safe improvement.

The harness that runs them (configurations, runs, checkpoints, evaluations) is
:mod:`pisrl.experiments`; ``docs/`` has a page per figure and the decisions D1–D17.
"""
