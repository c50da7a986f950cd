"""PI-SRL itself: the case base (Eq. 1) and one module per figure of the paper.

* :mod:`pisrl.algorithm.config` — the parameters of steps 1 and 2 (θ, μ, φ; σ, Θ, γ, α …),
  :class:`~pisrl.algorithm.config.ImitationConfig` and
  :class:`~pisrl.algorithm.config.ImprovementConfig`, each field with its reason;
* :mod:`pisrl.algorithm.casebase` — cases (s, a, V) with exact nearest-neighbour retrieval;
* :mod:`pisrl.algorithm.safety` — the safety function's step (a known case acts, else the
  teacher), compiled once for every kernel;
* :mod:`pisrl.algorithm.fig3_imitation` — Fig. 3, step 1: imitating the teacher;
* :mod:`pisrl.algorithm.fig4_management` — Fig. 4: case-base management;
* :mod:`pisrl.algorithm.fig5_montecarlo` — Fig. 5: Monte Carlo values of the cases;
* :mod:`pisrl.algorithm.fig6_improvement` — Fig. 6 with Eq. 2, step 2: safe improvement.

The harness that runs them (resumable runs, checkpoints, evaluations, the pipeline) is
:mod:`pisrl.experiments`; ``docs/`` has a page per figure and the decisions D1–D34.

Imports: nothing (a package of modules). Its modules import :mod:`pisrl.sim`,
:mod:`pisrl.portable`, :mod:`pisrl.validation`, :mod:`pisrl.storage` and one another; never
:mod:`pisrl.experiments` or :mod:`pisrl.comparators` (``tests/test_layout.py``).
"""
