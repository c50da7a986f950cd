"""The evolutionary comparator of Fig. 10: neuro-controllers evolved online, every candidate flown.

The paper compares PI-SRL with the winner of the 2009 RL-Competition helicopter track (Martín H. &
de Lope, EUROCAST 2009), "an evolutionary RL method ... to find a near optimal neuro-controller",
which crashed a mean of 161 times, all early in learning (Sec. III, Fig. 10). Its operators are not
in the paper, so this module is a learner *in that spirit*, with every choice documented below.

Algorithm (one run, :func:`run`)
--------------------------------
A separable CMA-ES (Ros & Hansen 2008, "A simple modification in CMA-ES achieving linear time and
space complexity") over the parameters θ of a small feed-forward controller. One generation:

1. sample λ candidates  x_k = m + σ·D∘z_k,  z_k ~ N(0, I)       (D = √diag C); by default
   from the teacher *mirrored*: z_{⌊λ/2⌋+k} = −z_k, the candidates in pairs m ± σ·D∘z_k
2. fly each candidate for one real episode of the MDP and log it (return, crashed, steps); the
   episode's return is the candidate's fitness. By default the λ candidates of a generation fly
   the *same* gust normals (common random numbers, ``gusts="common"``), a new draw per
   generation; ``gusts="fresh"`` gives every candidate its own
3. stop as soon as the steps flown reach the budget (the last episode is flown whole)
4. rank the λ returns; the μ = ⌊λ/2⌋ best get the log-rank weights w_i
5. m ← m + Σ w_i (x_i:λ − m)
6. p_σ ← (1 − c_σ) p_σ + √(c_σ(2 − c_σ)μ_eff) · Σ w_i z_i:λ
7. p_c ← (1 − c_c) p_c + h_σ √(c_c(2 − c_c)μ_eff) · Σ w_i D∘z_i:λ
8. C ← (1 − c_1 − c_μ + (1 − h_σ)c_1c_c(2 − c_c)) C + c_1 p_c² + c_μ Σ w_i (D∘z_i:λ)²
9. σ ← σ · exp((c_σ/d_σ)(‖p_σ‖/E‖N(0, I)‖ − 1))

with Hansen's default constants, c_1 and c_μ multiplied by (n + 2)/3 for the diagonal model.
``search="cma"`` is the same with a full covariance matrix (:class:`FullCMA`), ``"tiny-ga"`` the
2009 winner's design (:class:`TinyGA`).

Named configurations (:data:`CONFIGURATIONS`, ``docs/decisions.md`` D26–D28)
------------------------------------------------------------------------------
* ``"default"`` — the strongest found by the ablations of D26 and D28: sep-CMA-ES, common gusts
  within a generation, the final mean m as the run's controller, the teacher's network structure
  with integral action on its position and heading errors (D28); from the teacher mirrored pairs,
  λ = 6 and σ₀ = 0.05, from random weights CMA-ES's λ without mirroring.
* ``"proportional"`` — D26's default, without integral action (σ₀ = 0.02 from the teacher).
* ``"conference"`` — the first replication's design (fresh gusts for every candidate, no
  mirroring, CMA-ES's default λ, the luckiest single episode's candidate as the best controller).
* ``"winner"`` — the 2009 winner's design as far as it is published (D27).

The controller (Eq. ``a = W·x + b + V·tanh(U·x + c) + K∘I``, ``x = o / OBS_BOUNDS``)
------------------------------------------------------------------------------------
The 12 observations are divided by their bounds (±5, ±20, ±12.566, ±1), so every input lies in
[−1, 1] and a single initial σ means the same for every weight. ``structure="full"`` evolves all
48 weights of W; ``structure="baseline"`` only the 9 the teacher uses (:mod:`pisrl.sim.teacher`).
``hidden`` > 0 adds a tanh layer in parallel to the linear map (a one-hidden-layer network with a
linear skip path). ``integral`` (D28, on by default) adds K∘I: I the running sum of each action's
own position or heading error (:data:`INTEGRATED_OBS`, normalised, times the 0.1 s step),
clipped to ±``integral`` against wind-up, and four gains K at the end of θ. The teacher is exactly
representable: W = TEACHER_W·diag(OBS_BOUNDS), b = TEACHER_B, V = 0, K = 0.

Choices, each a deviation from the 2009 winner (whose operators are not public to us)
-------------------------------------------------------------------------------------
1. **Search: separable CMA-ES**, i.e. selection and Gaussian mutation whose per-weight step sizes
   adapt, at linear cost in n, with the textbook default constants (nothing tuned here). It is
   non-elitist: with a one-episode, noisy fitness an elitist strategy would keep a lucky
   candidate for ever; the best candidate is kept aside instead (6).
2. **Network: linear**, a = W·x + b on the 12 observations (``hidden=0``), because the teacher is
   linear and the task is regulation about one trim point; a tanh hidden layer is available
   (``hidden`` > 0) and not used in Fig. 10. From random weights all 48 weights evolve (no prior
   knowledge of which inputs matter); from the teacher, the teacher's own 9 connections and the
   4 biases (``structure=None`` picks these; either can be forced).
3. **Population: λ = 6 from the teacher**, CMA-ES's default 4 + ⌊3 ln n⌋ from random weights (11
   for the teacher's 13 parameters, 15 for the 52 of the full network), μ = ⌊λ/2⌋: from the
   teacher the runs are limited by the budget (the returns still improve at its end), and with
   common gusts and mirrored pairs a small generation ranks well enough, so more, smaller
   generations learn faster; from random weights six candidates that nearly all crash rank too
   coarsely and a run can stay in the crashing region for tens of thousands of episodes (D26).
4. **Initialisation.** Random start: m₀ ~ N(0, 0.1²) per normalised weight and σ₀ = 0.1, the
   scale of the teacher's smaller normalised weights (0.1–0.8), so that the first controllers are
   random but rarely saturate the actions. Teacher start: m₀ = the teacher (integral gains 0),
   σ₀ = 0.05 with integral action (D28) and 0.02 without (D26), a few per cent of its weights, a
   small neighbourhood of a controller that never crashes.
5. **Fitness and budget.** Every candidate flies exactly one episode and its return is its
   fitness; the candidates of a generation share that generation's gusts (a gust that costs one
   candidate 300 costs its rivals about as much, so the ranking compares controllers); every
   episode, crashed or not, counts against the step budget and is logged, and a crash is
   counted exactly as PI-SRL's are (an episode that ends before its last step).
6. **The run's controller** (``champion``) is the final mean m (default) or, as in the
   conference design, the candidate with the highest single-episode return so far (the earliest
   on ties; a noisy maximum, biased towards lucky gusts). It, the final mean and the teacher are
   evaluated greedily on the same fresh episodes at the end; the summary's ``best`` is it.

Randomness (SPEC 7)
-------------------
``np.random.SeedSequence(seed).spawn(4)`` gives, in this order:

* ``init``       — the random start's initial weights (and the hidden layer's U at any start);
* ``mutation``   — the z_k of every generation, (λ, n) normals per generation;
* ``gusts``      — the gust normals, (steps, 6) per candidate, in the order the
  candidates are flown, whether a generation is flown in one batch or one by one (common gusts:
  one draw per generation);
* ``evaluation`` — the normals of the final greedy evaluations (the same episodes for the best
  controller, the final mean and the teacher: common random numbers).

The package: :mod:`~pisrl.comparators.evolution.config` (the parameters and the named
configurations), :mod:`~pisrl.comparators.evolution.controller` (the neuro-controller and its
compiled episodes), :mod:`~pisrl.comparators.evolution.loop` (a run: the generations, the
checkpoints, the final evaluations, the pipeline's unit); the search strategies are in
:mod:`pisrl.comparators.cma`. Every name is importable from here.

Imports: its own modules and :mod:`pisrl.comparators.cma` (re-exported).
"""

from __future__ import annotations

from pisrl.comparators.cma import FullCMA as FullCMA
from pisrl.comparators.cma import SepCMA as SepCMA
from pisrl.comparators.cma import TinyGA as TinyGA
from pisrl.comparators.evolution.config import CHAMPIONS as CHAMPIONS
from pisrl.comparators.evolution.config import CONFIGURATIONS as CONFIGURATIONS
from pisrl.comparators.evolution.config import FIG10_CONFIGS as FIG10_CONFIGS
from pisrl.comparators.evolution.config import GUSTS as GUSTS
from pisrl.comparators.evolution.config import SEARCHES as SEARCHES
from pisrl.comparators.evolution.config import STARTS as STARTS
from pisrl.comparators.evolution.config import STEPS as STEPS
from pisrl.comparators.evolution.config import EvolutionConfig as EvolutionConfig
from pisrl.comparators.evolution.config import configuration as configuration
from pisrl.comparators.evolution.controller import BASELINE_ENTRIES as BASELINE_ENTRIES
from pisrl.comparators.evolution.controller import INTEGRAL_DT as INTEGRAL_DT
from pisrl.comparators.evolution.controller import INTEGRATED_OBS as INTEGRATED_OBS
from pisrl.comparators.evolution.controller import RATE_ENTRIES as RATE_ENTRIES
from pisrl.comparators.evolution.controller import STRUCTURES as STRUCTURES
from pisrl.comparators.evolution.controller import Layout as Layout
from pisrl.comparators.evolution.controller import controller_action as controller_action
from pisrl.comparators.evolution.controller import controller_integral as controller_integral
from pisrl.comparators.evolution.controller import controller_start as controller_start
from pisrl.comparators.evolution.controller import controller_weights as controller_weights
from pisrl.comparators.evolution.controller import fly as fly
from pisrl.comparators.evolution.controller import fly_one as fly_one
from pisrl.comparators.evolution.loop import BEST as BEST
from pisrl.comparators.evolution.loop import CHECKPOINT as CHECKPOINT
from pisrl.comparators.evolution.loop import CURVE as CURVE
from pisrl.comparators.evolution.loop import RESULT as RESULT
from pisrl.comparators.evolution.loop import EvolutionResult as EvolutionResult
from pisrl.comparators.evolution.loop import Progress as Progress
from pisrl.comparators.evolution.loop import Run as Run
from pisrl.comparators.evolution.loop import RunState as RunState
from pisrl.comparators.evolution.loop import compute as compute
from pisrl.comparators.evolution.loop import crash_deciles as crash_deciles
from pisrl.comparators.evolution.loop import evaluate as evaluate
from pisrl.comparators.evolution.loop import initial_mean as initial_mean
from pisrl.comparators.evolution.loop import load_best as load_best
from pisrl.comparators.evolution.loop import make_search as make_search
from pisrl.comparators.evolution.loop import run as run
from pisrl.comparators.evolution.loop import run_loop as run_loop
from pisrl.sim.helicopter import OBS_BOUNDS as OBS_BOUNDS
