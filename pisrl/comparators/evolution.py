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
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numba
import numpy as np

from pisrl import portable, validation
from pisrl.comparators.cma import FullCMA, SepCMA, TinyGA
from pisrl.experiments import storage
from pisrl.sim import helicopter, mdps
from pisrl.sim.helicopter import ACTION_SIZE, EPISODE_STEPS, OBS_BOUNDS, OBS_SIZE, STATE_SIZE
from pisrl.sim.teacher import TEACHER_B, TEACHER_W

Progress = Callable[[int, float, int, int, int], Any]

STARTS = ("random", "teacher")
STRUCTURES = ("full", "baseline", "rates")
GUSTS = ("fresh", "common")
CHAMPIONS = ("episode", "mean")
SEARCHES = ("sep-cma", "cma", "tiny-ga")
STEPS = ("uniform", "relative")
#: Flat indices (row-major in the 4 × 12 W) of the weights the teacher uses.
BASELINE_ENTRIES = tuple(int(i) for i in np.flatnonzero(TEACHER_W.ravel()))
#: The teacher's weights plus each action's own body-rate damping: roll rate p → action 0 (the
#: action of v, y and q_x), pitch rate q → action 1 (u, x, q_y), yaw rate r → action 2 (q_z).
RATE_ENTRIES = tuple(sorted(BASELINE_ENTRIES + (0 * 12 + 6, 1 * 12 + 7, 2 * 12 + 8)))
CHECKPOINT = "checkpoint.json"
CURVE = "curve.npz"
RESULT = "result.json"
BEST = "best.npz"
_FORMAT = 1


# ---------------------------------------------------------------------------------------------
# Configuration
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class EvolutionConfig:
    """Every parameter of one evolutionary run (validated on construction)."""

    mdp: str | tuple[float, ...] = mdps.PAPER_MDP
    """the MDP flown: a :mod:`pisrl.sim.mdps` name (a training MDP, or ``"sampled-2009-<seed>"``)
    or a parameter vector; the paper's Fig. 10 uses 2009 training MDP 1"""
    start: str = "random"
    """"random" (no prior knowledge, the paper's description of the winner) or "teacher" (the mean
    starts at the baseline's weights)"""
    structure: str | None = None
    """"full" (all 48 weights of W evolve), "baseline" (only the 9 the teacher uses) or "rates"
    (those and each action's own body-rate damping); None: "baseline" from either start (the
    competition's published network structure; from random weights "full" learned far slower,
    D26)"""
    hidden: int = 0
    """tanh hidden units in parallel to the linear map (0: the baseline's linear structure)"""
    population: int | None = None
    """λ, candidates per generation; None: 6 for sep-cma from the teacher (D26), else CMA-ES's
    default 4 + ⌊3 ln n⌋ for n parameters (from random weights most early candidates crash, and
    six of them rank too coarsely to leave that region)"""
    sigma0: float | None = None
    """initial step size σ in normalised-weight units; None: from the teacher 0.05 with integral
    action (D28: its gains grow from 0) and 0.02 without (a small neighbourhood of a controller
    that never crashes, D26), init_scale from a random start"""
    init_scale: float = 0.1
    """standard deviation of the random start's initial weights (and of U at any start)"""
    budget_steps: int = 6_000_000
    """simulator steps of learning (crashed episodes are short: the budget is not an episode
    count); the competition's and PI-SRL's budget (1 000 full episodes)"""
    episode_steps: int = EPISODE_STEPS
    """control steps of an uncrashed episode; the competition's 6000 (shorter only for tests)"""
    final_episodes: int = 100
    """the final return is the mean return of the last this-many learning episodes"""
    eval_episodes: int = 100
    """fresh seeded episodes of the final greedy evaluation of the best controller"""
    checkpoint_every: int = 100
    """episodes between checkpoints (written at the next generation boundary)"""
    batched: bool = False
    """fly a generation's candidates in one parallel kernel call instead of one by one (the same
    numbers either way); off by default: the figures run one learner per core already, and on this
    2-core machine one by one was as fast or faster even for a lone run (``tests/bench``)"""
    full_altitude: bool = False
    """add the ``|p_D| > 20`` crash test (``docs/simulator.md`` §7); the competition's test is
    without it"""
    gusts: str = "common"
    """"fresh": every candidate flies its own gust normals; "common": the λ candidates of a
    generation fly the same gust normals (common random numbers: the ranking within a generation
    compares controllers, not gusts)"""
    search: str = "sep-cma"
    """"sep-cma" (separable CMA-ES), "cma" (full covariance, :class:`FullCMA`) or "tiny-ga" (the
    2009 winner's design, :class:`TinyGA`)"""
    steps: str = "uniform"
    """sep-cma's initial per-weight step sizes √C₀: "uniform" (1: σ₀ means the same for every
    weight) or "relative" (max(abs(m₀,i), step_floor): σ₀ is a fraction of each starting weight,
    so a large gain and a small one change by the same proportion)"""
    mirrored: bool | None = None
    """sep-cma: mirrored sampling, candidates in pairs m ± σ·√C∘z (with common gusts a pair
    differs only by the sign of its step); None: mirrored from the teacher, not from random
    weights (there it learned worse, D26)"""
    step_floor: float = 0.1
    """"relative" steps: the smallest √C₀ (for the zero weights and biases of the start)"""
    ga_elite: int = 2
    """tiny-ga: individuals kept unchanged (and re-flown) from one generation to the next"""
    ga_blend: float = 0.1
    """tiny-ga: a child moves a fraction U(0, ga_blend) of the way from one parent to the other"""
    champion: str = "mean"
    """the controller reported as the run's best and evaluated alone at the end: "episode" (the
    candidate with the highest single-episode fitness so far) or "mean" (the search mean m at the
    end of the run)"""
    integral: float | None = 1.0
    """integral action (D28): each action also gets k·I, I the running sum of its own position or
    heading error (normalised, times the 0.1 s step: lateral position → aileron, longitudinal →
    elevator, heading qz → rudder, altitude → collective), clipped to ±``integral`` (anti-windup),
    with four gains k that evolve (0 at the teacher's start); None: the proportional controller
    of D26"""

    def __post_init__(self):
        # Checked, not converted: the configuration is the run's identity (its saved files).
        integer = functools.partial(validation.field_integer, self, convert=False)
        real = functools.partial(validation.field_real, self, lo_open=True, convert=False)
        choice = functools.partial(validation.field_choice, self)
        object.__setattr__(self, "mdp", mdps.check_mdp(self.mdp, f"{type(self).__name__}.mdp"))
        choice("start", STARTS)
        if self.structure is not None and self.structure not in STRUCTURES:
            raise validation.field_error(
                self, "structure", f"None or one of {STRUCTURES}", self.structure
            )
        integer("hidden", 0, 64)
        if self.population is not None:
            integer("population", 2, 10_000)
        if self.sigma0 is not None:
            real("sigma0", 0.0, 10.0)
        real("init_scale", 0.0, 10.0)
        integer("budget_steps", 1, 10**12)
        integer("episode_steps", 1, EPISODE_STEPS)
        integer("final_episodes", 1, 10**9)
        integer("eval_episodes", 1, 100_000)
        integer("checkpoint_every", 1, 10**9)
        choice("gusts", GUSTS)
        choice("steps", STEPS)
        real("step_floor", 0.0, 10.0)
        choice("search", SEARCHES)
        integer("ga_elite", 1, 9_999)
        real("ga_blend", 0.0, 1.0)
        if self.search == "tiny-ga" and self.ga_elite >= self.lam:
            raise validation.field_error(
                self, "ga_elite", f"below the population {self.lam}", self.ga_elite
            )
        choice("champion", CHAMPIONS)
        if self.mirrored is not None and not isinstance(self.mirrored, bool):
            raise validation.field_error(self, "mirrored", "None, True or False", self.mirrored)
        if self.integral is not None:
            real("integral", 0.0, 100.0)
        for name in ("batched", "full_altitude"):
            if not isinstance(getattr(self, name), bool):
                raise validation.field_error(self, name, "True or False", getattr(self, name))

    @property
    def network(self) -> str:
        """The structure actually used ("full" or "baseline")."""
        if self.structure is not None:
            return self.structure
        return "baseline"

    @property
    def n_params(self) -> int:
        """n, the length of θ."""
        return Layout(self.network, self.hidden, self.integral).size

    @property
    def lam(self) -> int:
        """λ, the population size actually used."""
        if self.population is not None:
            return self.population
        if self.start == "teacher" and self.search == "sep-cma":
            return 6
        return 4 + int(3 * portable.log(float(self.n_params)))

    @property
    def is_mirrored(self) -> bool:
        """Whether sep-cma samples mirrored pairs (``mirrored``, None resolved by the start)."""
        if self.mirrored is not None:
            return self.mirrored
        return self.start == "teacher"

    @property
    def initial_sigma(self) -> float:
        """σ₀ (``sigma0``, None resolved: from the teacher 0.05 with integral action and 0.02
        without, D28 and D26; from random weights ``init_scale``)."""
        if self.sigma0 is not None:
            return self.sigma0
        if self.start == "teacher":
            return 0.02 if self.integral is None else 0.05
        return self.init_scale

    def to_dict(self) -> dict:
        """The parameters as JSON types (the run's identity in its saved files)."""
        return storage.to_jsonable(asdict(self))

    @classmethod
    def from_dict(cls, d) -> EvolutionConfig:
        return validation.from_mapping(cls, d)


#: The named configurations (``docs/decisions.md``): "default" (the strongest found, the
#: defaults of :class:`EvolutionConfig`), "conference" (the design of the first replication: fresh
#: gusts for every candidate, the luckiest single episode as the best controller) and "winner"
#: (the 2009 winner's design as far as it is published, :class:`TinyGA`). Each is a set of
#: overrides of the defaults (a dict by start where the two starts differ).
CONFIGURATIONS = {
    "default": {},
    "proportional": {"integral": None},
    "conference": {
        "integral": None,
        "gusts": "fresh",
        "champion": "episode",
        "steps": "uniform",
        "mirrored": False,
        "population": {"random": None, "teacher": 11},
        "structure": {"random": "full", "teacher": "baseline"},
    },
    "winner": {
        "integral": None,
        "search": "tiny-ga",
        "population": 10,
        "sigma0": 0.005,
        "ga_elite": 2,
        "ga_blend": 0.1,
        "gusts": "fresh",
        "champion": "mean",
        "steps": "uniform",
        "mirrored": False,
    },
}


def configuration(name: str, start: str, **overrides) -> EvolutionConfig:
    """The named configuration ``name`` of :data:`CONFIGURATIONS` from ``start``, with overrides."""
    if name not in CONFIGURATIONS:
        raise ValueError(f"configuration must be one of {sorted(CONFIGURATIONS)}, got {name!r}")
    values = {k: v[start] if isinstance(v, dict) else v for k, v in CONFIGURATIONS[name].items()}
    return EvolutionConfig(**{**values, "start": start, **overrides})


#: The two starts of Fig. 10 in the default configuration: from no prior knowledge and from the
#: teacher's weights on the teacher's own structure.
FIG10_CONFIGS = {
    "random": EvolutionConfig(start="random"),
    "teacher": EvolutionConfig(start="teacher"),
}


# ---------------------------------------------------------------------------------------------
# The controller: θ ↔ (W, b, U, c, V)
# ---------------------------------------------------------------------------------------------
class Layout:
    """Where each part of the controller lies in θ (array contract of the compiled kernel)."""

    @staticmethod
    def entries(structure: str):
        """The flat indices of W that a structure evolves."""
        return {"full": range(48), "baseline": BASELINE_ENTRIES, "rates": RATE_ENTRIES}[structure]

    def __init__(self, structure: str, hidden: int, integral: float | None = None):
        entries = self.entries(structure)
        #: flat indices into the row-major 4 × 12 W of θ's first ``n_lin`` values
        self.linear = np.array(entries, dtype=np.int64)
        self.hidden = int(hidden)
        self.n_lin = len(self.linear)
        #: the integrator's clip (D28), 0.0 for none; its 4 gains are θ's last values
        self.clip = 0.0 if integral is None else float(integral)
        self.size = (
            self.n_lin
            + ACTION_SIZE
            + self.hidden * (OBS_SIZE + 1 + ACTION_SIZE)
            + (ACTION_SIZE if self.clip > 0 else 0)
        )

    def split(self, theta: np.ndarray) -> dict[str, np.ndarray]:
        """The controller's arrays W (4, 12), b (4,), U (h, 12), c (h,), V (4, h) and the
        integral gains K (4,) (empty without integral action) from θ (n,)."""
        theta = np.asarray(theta, dtype=np.float64)
        if theta.shape != (self.size,):
            raise ValueError(f"theta must have shape ({self.size},), got {theta.shape}")
        W = np.zeros(ACTION_SIZE * OBS_SIZE)
        W[self.linear] = theta[: self.n_lin]
        i = self.n_lin
        b = theta[i : i + ACTION_SIZE]
        i += ACTION_SIZE
        h = self.hidden
        U = theta[i : i + h * OBS_SIZE].reshape(h, OBS_SIZE)
        i += h * OBS_SIZE
        c = theta[i : i + h]
        i += h
        V = theta[i : i + ACTION_SIZE * h].reshape(ACTION_SIZE, h)
        i += ACTION_SIZE * h
        K = theta[i:]
        return {"W": W.reshape(ACTION_SIZE, OBS_SIZE), "b": b, "U": U, "c": c, "V": V, "K": K}

    def teacher(self, rng: np.random.Generator, init_scale: float) -> np.ndarray:
        """θ of the teacher in normalised inputs, with V = 0 (U from ``rng`` when h > 0)."""
        theta = np.zeros(self.size)
        theta[: self.n_lin] = (TEACHER_W * OBS_BOUNDS[None, :]).ravel()[self.linear]
        theta[self.n_lin : self.n_lin + ACTION_SIZE] = TEACHER_B
        if self.hidden:
            i = self.n_lin + ACTION_SIZE
            theta[i : i + self.hidden * OBS_SIZE] = init_scale * portable.standard_normal(
                rng, self.hidden * OBS_SIZE
            )
        return theta


def initial_mean(config: EvolutionConfig, rng: np.random.Generator) -> np.ndarray:
    """m₀: N(0, init_scale²) weights (random start) or the teacher (teacher start)."""
    layout = Layout(config.network, config.hidden, config.integral)
    if config.start == "teacher":
        return layout.teacher(rng, config.init_scale)
    return config.init_scale * portable.standard_normal(rng, layout.size)


@numba.njit(cache=True)
def controller_weights(theta, linear):
    """The flat row-major W (48,) of θ's first ``len(linear)`` values (zeros elsewhere)."""
    W = np.zeros(ACTION_SIZE * OBS_SIZE)
    for k in range(linear.shape[0]):
        W[linear[k]] = theta[k]
    return W


@numba.njit(cache=True)
def controller_action(theta, W, n_lin, hidden, obs, x, z, act):
    """``act ← W·x + b + V·tanh(U·x + c)`` with ``x = obs / OBS_BOUNDS`` (unclipped).

    ``W`` from :func:`controller_weights`; ``x`` (12,) and ``z`` (≥ max(hidden, 1),) are scratch.
    """
    i_b = n_lin
    i_u = i_b + ACTION_SIZE
    i_c = i_u + hidden * OBS_SIZE
    i_v = i_c + hidden
    for j in range(OBS_SIZE):
        x[j] = obs[j] * (1.0 / OBS_BOUNDS[j])
    for u in range(hidden):
        acc = theta[i_c + u]
        for j in range(OBS_SIZE):
            acc += theta[i_u + u * OBS_SIZE + j] * x[j]
        z[u] = portable.tanh(acc)
    for a in range(ACTION_SIZE):
        acc = theta[i_b + a]
        for j in range(OBS_SIZE):
            acc += W[a * OBS_SIZE + j] * x[j]
        for u in range(hidden):
            acc += theta[i_v + a * hidden + u] * z[u]
        act[a] = acc


#: The observation each action integrates (D28): lateral position y → aileron, longitudinal x →
#: elevator, heading qz → rudder, altitude z → collective (the teacher's own position terms).
INTEGRATED_OBS = np.array([4, 3, 11, 5], dtype=np.int64)
#: The control step (s) that scales the integrator's increments.
INTEGRAL_DT = 0.1


@numba.njit(cache=True, inline="always")
def controller_integral(theta, clip, obs, integ, act):
    """D28: ``integ`` += the normalised errors · Δt, clipped to ±clip; ``act`` += K∘integ with
    K = θ's last four values. Nothing when ``clip`` is 0 (the proportional controller)."""
    if clip > 0.0:
        k0 = theta.shape[0] - ACTION_SIZE
        for a in range(ACTION_SIZE):
            j = INTEGRATED_OBS[a]
            v = integ[a] + obs[j] * (INTEGRAL_DT / OBS_BOUNDS[j])
            integ[a] = min(max(v, -clip), clip)
            act[a] += theta[k0 + a] * integ[a]


@numba.njit(cache=True, inline="always")
def controller_start(hidden):
    """The start of a controller's episode: the simulator's state and observation at the start
    (:func:`pisrl.sim.helicopter.start_episode`) and the controller's work arrays (the scaled
    observation, the action, the hidden layer)."""
    state = np.zeros(STATE_SIZE)
    obs = np.zeros(OBS_SIZE)
    helicopter.start_episode(state, obs)
    return state, obs, np.zeros(OBS_SIZE), np.zeros(ACTION_SIZE), np.zeros(max(hidden, 1))


@numba.njit(cache=True)
def _episode(theta, linear, hidden, clip, wind, normals, steps, full_altitude):
    """One episode of the controller θ (Eq. above); returns (return, steps flown, crashed)."""
    n_lin = linear.shape[0]
    W = controller_weights(theta, linear)
    state, obs, x, act, z = controller_start(hidden)
    integ = np.zeros(ACTION_SIZE)
    total = 0.0
    for t in range(steps):
        controller_action(theta, W, n_lin, hidden, obs, x, z, act)
        controller_integral(theta, clip, obs, integ, act)
        crashed = helicopter.control_step(state, t, act, normals[t], wind, full_altitude)
        helicopter.observe(state, obs)
        total += helicopter.step_reward(state, t + 1, crashed)
        if crashed:
            return total, t + 1, True
    return total, steps, False


@numba.njit(cache=True, parallel=True)
def _episodes(
    thetas, linear, hidden, clip, wind, normals, steps, full_altitude, returns, lengths, hit
):
    """:func:`_episode` for every row of ``thetas`` (E, n) with ``normals[e]``, in parallel."""
    for e in numba.prange(thetas.shape[0]):
        r, n, c = _episode(thetas[e], linear, hidden, clip, wind, normals[e], steps, full_altitude)
        returns[e] = r
        lengths[e] = n
        hit[e] = c


def _check_wind(wind) -> np.ndarray:
    """The eight wind coefficients the kernels read (``helicopter.as_wind(mdp)``)."""
    return validation.array(wind, "wind", (8,), what="the coefficients of helicopter.as_wind")


def fly(
    thetas: np.ndarray,
    layout: Layout,
    wind: np.ndarray,
    normals: np.ndarray,
    *,
    full_altitude: bool = False,
) -> helicopter.BatchResult:
    """Fly controller e of ``thetas`` (E, n) once with ``normals[e]`` (E, steps, 6), in parallel.

    Each episode's numbers depend only on its own θ and normals, never on the batch.
    """
    thetas = validation.array(thetas, "thetas", (None, layout.size), what="one θ per episode")
    normals = validation.array(
        normals, "normals", (len(thetas), None, 6), bound=helicopter.MAX_NORMAL,
        what="one (steps, 6) array of standard normals per θ",
    )  # fmt: skip
    steps = normals.shape[1]
    if not 1 <= steps <= EPISODE_STEPS:
        raise ValueError(f"normals must hold 1 to {EPISODE_STEPS} steps, got {steps}")
    wind = _check_wind(wind)
    full_altitude = validation.boolean(full_altitude, "full_altitude")
    n = len(thetas)
    out = helicopter.BatchResult(np.zeros(n), np.zeros(n, np.int64), np.zeros(n, np.bool_))
    _episodes(
        thetas, layout.linear, layout.hidden, layout.clip, wind, normals, steps, full_altitude, *out
    )
    return out


def fly_one(theta, layout: Layout, wind, normals, *, full_altitude: bool = False):
    """One episode of θ with ``normals`` (steps, 6), serially: (return, steps, crashed)."""
    theta = validation.array(theta, "theta", (layout.size,))
    normals = validation.array(
        normals, "normals", (None, 6), bound=helicopter.MAX_NORMAL, what="one row per step"
    )
    if not 1 <= len(normals) <= EPISODE_STEPS:
        raise ValueError(f"normals must hold 1 to {EPISODE_STEPS} steps, got {len(normals)}")
    wind = _check_wind(wind)
    full_altitude = validation.boolean(full_altitude, "full_altitude")
    r, n, c = _episode(
        theta, layout.linear, layout.hidden, layout.clip, wind, normals, len(normals), full_altitude
    )
    return float(r), int(n), bool(c)


def make_search(config: EvolutionConfig, mean: np.ndarray):
    """The search of ``config.search`` started at ``mean``."""
    if config.search == "tiny-ga":
        return TinyGA(mean, config.initial_sigma, config.lam, config.ga_elite, config.ga_blend)
    scales = None
    if config.steps == "relative":
        scales = np.maximum(np.abs(mean), config.step_floor)
    if config.search == "cma":
        return FullCMA(mean, config.initial_sigma, config.lam, scales)
    return SepCMA(mean, config.initial_sigma, config.lam, scales, config.is_mirrored)


# ---------------------------------------------------------------------------------------------
# A run
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class EvolutionResult:
    """The summary of a finished run (``result.json``); the arrays are in the run's folder."""

    out_dir: Path
    episodes: int
    generations: int
    steps_done: int
    crashes: int
    crash_episodes: tuple[int, ...]
    final_return: float
    best_return: float | None
    best_eval_mean: float
    best_eval_crashes: int
    teacher_eval_mean: float
    wall_time_s: float | None
    """seconds this run computed (summed over resumptions); None when read back finished"""
    summary: dict

    @classmethod
    def from_summary(
        cls, out_dir: Path, s: dict, wall_time_s: float | None = None
    ) -> EvolutionResult:
        return cls(
            out_dir=Path(out_dir),
            episodes=s["episodes"],
            generations=s["generations"],
            steps_done=s["steps_done"],
            crashes=s["crashes"],
            crash_episodes=tuple(s["crash_episodes"]),
            final_return=s["final_return"],
            best_return=s["best"]["return"],
            best_eval_mean=s["best"]["evaluation"]["mean"],
            best_eval_crashes=s["best"]["evaluation"]["crashes"],
            teacher_eval_mean=s["teacher_evaluation"]["mean"],
            wall_time_s=wall_time_s,
            summary=s,
        )

    def curve(self) -> dict[str, np.ndarray]:
        """The per-episode arrays of ``curve.npz``."""
        return storage.load_npz(self.out_dir / CURVE, ("returns", "crashed", "steps"), "curve")


@dataclass
class _RunState:
    """Everything a run carries from one generation to the next (the checkpoint's content).

    The next generation's population is sampled from ``es`` and the mutation generator, so the
    search distribution is the population's whole state between generations.
    """

    es: SepCMA
    mutation: np.random.Generator
    gusts: np.random.Generator
    log: dict[str, list]
    per_generation: dict[str, list]
    best: dict
    steps_done: int = 0
    crashes: int = 0
    wall_time_s: float = 0.0

    LOG_KEYS = ("returns", "crashed", "steps", "generation", "candidate")

    @property
    def episodes(self) -> int:
        return len(self.log["returns"])

    @classmethod
    def fresh(cls, config: EvolutionConfig, children) -> _RunState:
        init_ss, mutation_ss, gusts_ss, _ = children
        mean = initial_mean(config, np.random.default_rng(init_ss))
        return cls(
            es=make_search(config, mean),
            mutation=np.random.default_rng(mutation_ss),
            gusts=np.random.default_rng(gusts_ss),
            log={k: [] for k in cls.LOG_KEYS},
            per_generation={"sigma": [], "mean_return": []},
            best={"theta": mean.copy(), "return": -math.inf, "episode": -1},
        )

    def to_json(self) -> dict:
        return {
            "es": self.es.state(),
            "generators": {
                "mutation": storage.generator_state(self.mutation),
                "gusts": storage.generator_state(self.gusts),
            },
            "log": self.log,
            "per_generation": self.per_generation,
            "best": {**self.best, "theta": self.best["theta"].tolist()},
            "steps_done": self.steps_done,
            "crashes": self.crashes,
            "wall_time_s": self.wall_time_s,
        }

    @classmethod
    def from_json(cls, config: EvolutionConfig, d: dict) -> _RunState:
        es = make_search(config, np.array(d["es"]["mean"]))
        es.restore(d["es"])
        return cls(
            es=es,
            mutation=storage.restore_generator(d["generators"]["mutation"]),
            gusts=storage.restore_generator(d["generators"]["gusts"]),
            log={k: list(d["log"][k]) for k in cls.LOG_KEYS},
            per_generation={k: list(v) for k, v in d["per_generation"].items()},
            best={**d["best"], "theta": np.array(d["best"]["theta"], dtype=np.float64)},
            steps_done=int(d["steps_done"]),
            crashes=int(d["crashes"]),
            wall_time_s=float(d["wall_time_s"]),
        )

    def check(self, config: EvolutionConfig) -> None:
        """Raise ``storage.CheckpointError`` unless a restored state adds up: every log has one
        entry per episode, the counters are the sums of the log, the search distribution has
        the controller's size, a positive finite step size and one generation per logged one."""
        n = self.episodes
        for k in self.LOG_KEYS:
            if len(self.log[k]) != n:
                raise storage.CheckpointError(
                    f"the log {k!r} has {len(self.log[k])} entries, not {n}"
                )
        if self.steps_done != int(np.sum(self.log["steps"], dtype=np.int64)):
            raise storage.CheckpointError("steps_done is not the sum of the episodes' steps")
        if self.crashes != int(np.sum(self.log["crashed"])):
            raise storage.CheckpointError("crashes is not the number of crashed episodes")
        size = Layout(config.network, config.hidden, config.integral).size
        es = self.es
        c_shape = es.C.shape[:1] if es.C.shape == (size, size) else es.C.shape
        shapes = (
            es.mean.shape,
            c_shape,
            es.p_sigma.shape,
            es.p_c.shape,
            self.best["theta"].shape,
        )
        if any(shape != (size,) for shape in shapes):
            raise storage.CheckpointError(f"the search distribution is not of size {size}")
        if not (math.isfinite(es.sigma) and es.sigma > 0 and np.all(np.isfinite(es.C))):
            raise storage.CheckpointError("the step size or the variances are not finite")
        if not 0 <= es.generation == len(self.per_generation["sigma"]):
            raise storage.CheckpointError("the generation does not match the per-generation log")

    def add(self, theta, ret: float, steps: int, crashed: bool, candidate: int) -> None:
        """Log one flown episode; keep the best candidate (strictly higher return replaces)."""
        for k, v in zip(
            self.LOG_KEYS,
            (float(ret), bool(crashed), int(steps), self.es.generation, candidate),
            strict=True,
        ):
            self.log[k].append(v)
        self.steps_done += int(steps)
        self.crashes += bool(crashed)
        if ret > self.best["return"]:
            self.best = {"theta": theta.copy(), "return": float(ret), "episode": self.episodes - 1}


def _identity(config: EvolutionConfig, seed: int) -> dict:
    return {"format": _FORMAT, "config": config.to_dict(), "seed": seed}


def _check_identity(saved: dict, identity: dict, path: Path) -> None:
    for key in ("format", "config", "seed"):
        if saved.get(key) != identity[key]:
            raise ValueError(
                f"{path} holds a run with a different {key} ({saved.get(key)!r}, asked for "
                f"{identity[key]!r}); use another out_dir or delete it"
            )


def _evaluation(returns: np.ndarray, crashed: np.ndarray) -> dict:
    return {
        "mean": float(np.mean(returns)),
        "std": float(np.std(returns)),
        "min": float(np.min(returns)),
        "max": float(np.max(returns)),
        "crashes": int(np.sum(crashed)),
        "episodes": len(returns),
    }


def evaluate(theta, layout: Layout, wind, normals, *, full_altitude: bool = False) -> dict:
    """Greedy evaluation of one controller θ on the episodes ``normals`` (E, steps, 6)."""
    thetas = np.repeat(np.asarray(theta, dtype=np.float64)[None, :], len(normals), 0)
    out = fly(thetas, layout, wind, normals, full_altitude=full_altitude)
    return _evaluation(out.returns, out.crashed)


def crash_deciles(crash_steps_done: np.ndarray, budget_steps: int) -> list[int]:
    """Crashes per tenth of the step budget, from the cumulative steps at each crash's end."""
    tenth = np.minimum((np.asarray(crash_steps_done) - 1) * 10 // budget_steps, 9)
    return np.bincount(tenth.astype(np.int64), minlength=10).tolist()


class _Run:
    """One evolutionary run: the run loop and its files, shared with the shielded learner.

    :func:`run_loop` drives it; a learner that flies its candidates otherwise (the shield,
    :mod:`pisrl.comparators.shield`) subclasses it and overrides the hooks below: what a run's
    identity is, how its state starts or is restored, how one candidate is flown and logged, and
    which extra columns, summary entries and files it saves.
    """

    method = "evolution"
    #: ``SeedSequence(seed).spawn(children)``: init, mutation, gusts, evaluation (module docstring)
    children = 4
    #: the per-generation mean of the ranked values is saved as ``generation_mean_<ranked>``
    ranked = "return"
    #: the per-episode log's float and boolean columns (the others are int64)
    FLOAT_COLUMNS = ("returns",)
    BOOL_COLUMNS = ("crashed",)

    def __init__(self, config: EvolutionConfig, seed: int, out_dir: Path):
        self.config, self.seed, self.out_dir = config, seed, out_dir
        self.layout = Layout(config.network, config.hidden, config.integral)
        self.wind = helicopter.as_wind(config.mdp)

    # -- hooks --------------------------------------------------------------------------------
    @staticmethod
    def identity_of(config, seed: int) -> dict:
        """What a saved file must match to belong to this run."""
        return _identity(config, seed)

    def start(self, children, saved: dict | None, paths: dict | None = None) -> _RunState:
        """The run state: fresh from the seed's children, or restored from a checkpoint that
        passed :func:`pisrl.experiments.storage.read_checkpoint`'s checks (``paths``: its
        checked files) and is checked here (:meth:`_RunState.check`)."""
        if saved is None:
            return _RunState.fresh(self.config, children)
        state = _RunState.from_json(self.config, saved)
        state.check(self.config)
        return state

    def begin_generation(self, thetas: np.ndarray, normals: np.ndarray) -> None:
        """Before a generation's candidates are flown (batched: all of them at once)."""
        self._flown = None
        if self.config.batched:
            self._flown = fly(
                thetas, self.layout, self.wind, normals, full_altitude=self.config.full_altitude
            )

    def fly_candidate(self, state, k: int, theta, normals) -> tuple[float, float]:
        """Fly candidate k and log its episode; (its return, its fitness for selection)."""
        if self._flown is not None:
            flown = self._flown
            ret, n, hit = flown.returns[k], flown.steps[k], flown.crashed[k]
        else:
            ret, n, hit = fly_one(
                theta, self.layout, self.wind, normals, full_altitude=self.config.full_altitude
            )
        state.add(theta, ret, n, hit, k)
        return float(ret), ret

    def write_checkpoint(self, state, ckpt: dict, files: dict | None = None) -> None:
        """Write ``checkpoint.json`` (:func:`pisrl.experiments.storage.write_checkpoint`: with
        its digest and those of ``files``; the shield writes its visited states beside it)."""
        storage.write_checkpoint(self.out_dir, ckpt, files)

    def summary_extra(self, state, curve: dict, last: slice) -> dict:
        return {}

    def write_extra(self) -> None:
        """Files of a finished run besides the curve and the best controller (none here)."""

    def clean_extra(self) -> None:
        """Remove what the checkpoints left besides ``checkpoint.json`` (nothing here)."""


def run(
    config: EvolutionConfig,
    seed: int,
    out_dir: Path,
    *,
    progress: Progress | None = None,
) -> EvolutionResult:
    """Evolve controllers online on ``config.mdp`` until ``config.budget_steps`` steps are flown.

    Writes ``checkpoint.json`` every ``checkpoint_every`` episodes (at the next generation
    boundary), and at the end ``curve.npz`` (per episode: returns, crashed, steps, generation,
    candidate; per generation: generation_sigma, generation_mean_return), ``best.npz`` and, last,
    ``result.json``; then the checkpoint is deleted. Every file is a pure function of (config,
    seed): no wall time, host or code version is written (the returned result carries the wall
    time). A finished ``out_dir`` is returned as saved; one with a checkpoint of the same
    (config, seed) is resumed and ends with the same bytes as an uninterrupted run.
    ``progress(episode, last_return, crashes, steps_done, budget_steps)`` is called after every
    episode. The generation in which the budget runs out is logged up to the episode that reaches
    the budget and is not used for an update.
    """
    if not isinstance(config, EvolutionConfig):
        raise TypeError(f"config must be an EvolutionConfig, got {type(config).__name__}")
    return run_loop(_Run, config, seed, out_dir, progress)


def run_loop(kind: type[_Run], config, seed, out_dir, progress) -> EvolutionResult:
    """The run of :func:`run` (and of the shielded learner) with the hooks of ``kind``."""
    seed = storage.check_seed(seed)
    out_dir = Path(out_dir)
    identity = kind.identity_of(config, seed)
    result_path = out_dir / RESULT
    if result_path.exists():  # a finished run is only read back
        saved = storage.read_json(
            result_path, ("format", "config", "seed"), f"{kind.method} result"
        )
        _check_identity(saved, identity, result_path)
        return EvolutionResult.from_summary(out_dir, saved)

    t0 = time.perf_counter()
    learner = kind(config, seed, out_dir)
    lam, budget = config.lam, config.budget_steps
    children = np.random.SeedSequence(seed).spawn(learner.children)
    # A checkpoint is resumed only when it passes its checks; otherwise it is discarded with a
    # warning and the run starts over (the same bytes as a run that never stopped).
    state = storage.read_checkpoint(
        out_dir,
        lambda saved, paths: learner.start(children, saved, paths),
        check_identity=lambda saved, path: _check_identity(saved, identity, path),
    )
    if state is None:
        state = learner.start(children, None)
    elapsed0 = state.wall_time_s
    version = storage.code_version()
    every = config.checkpoint_every
    next_checkpoint = (state.episodes // every + 1) * every
    normals = np.empty((lam, config.episode_steps, 6))

    while state.steps_done < budget:
        z, thetas = state.es.ask(state.mutation)
        if config.gusts == "common":  # one draw per generation, flown by every candidate
            portable.standard_normal(state.gusts, out=normals[0])
            normals[1:] = normals[0]
        else:
            for k in range(lam):  # the fixed order of the gust normals, batched or not
                portable.standard_normal(state.gusts, out=normals[k])
        learner.begin_generation(thetas, normals)
        fitness = np.zeros(lam)
        for k in range(lam):
            ret, fitness[k] = learner.fly_candidate(state, k, thetas[k], normals[k])
            if progress is not None:
                progress(state.episodes, ret, state.crashes, state.steps_done, budget)
            if state.steps_done >= budget:
                break
        else:
            state.per_generation["sigma"].append(state.es.sigma)
            state.per_generation["mean_return"].append(float(np.mean(fitness)))
            state.es.tell(z, fitness, thetas)
            if state.episodes >= next_checkpoint and state.steps_done < budget:
                next_checkpoint = (state.episodes // every + 1) * every
                state.wall_time_s = elapsed0 + time.perf_counter() - t0
                ckpt = {**identity, **state.to_json(), "code_version": version}
                learner.write_checkpoint(state, ckpt)
    state.wall_time_s = elapsed0 + time.perf_counter() - t0
    return _finish(learner, identity, state, children[3])


def _finish(learner: _Run, identity: dict, state: _RunState, eval_ss) -> EvolutionResult:
    """Evaluate the best candidate, the final mean and the teacher alone; write the run's files."""
    t0 = time.perf_counter()
    config, layout, wind, out_dir = learner.config, learner.layout, learner.wind, learner.out_dir
    eval_normals = portable.standard_normal(
        np.random.default_rng(eval_ss), (config.eval_episodes, config.episode_steps, 6)
    )
    fa = config.full_altitude
    mean_eval = evaluate(state.es.mean, layout, wind, eval_normals, full_altitude=fa)
    if config.champion == "mean":
        champion = {"theta": state.es.mean.copy(), "return": None, "episode": None}
        best_eval = mean_eval
    else:
        champion = state.best
        best_eval = evaluate(champion["theta"], layout, wind, eval_normals, full_altitude=fa)
    teacher_layout = Layout("baseline", 0)
    teacher_theta = teacher_layout.teacher(None, 0.0)
    teacher_eval = evaluate(teacher_theta, teacher_layout, wind, eval_normals, full_altitude=fa)

    curve = {}
    for key in state.LOG_KEYS:
        dtype = (
            np.float64
            if key in learner.FLOAT_COLUMNS
            else np.bool_
            if key in learner.BOOL_COLUMNS
            else np.int64
        )
        curve[key] = np.array(state.log[key], dtype=dtype)
    curve["generation_sigma"] = np.array(state.per_generation["sigma"], dtype=np.float64)
    curve[f"generation_mean_{learner.ranked}"] = np.array(
        state.per_generation["mean_return"], dtype=np.float64
    )
    cum_steps = np.cumsum(curve["steps"])
    crash_idx = np.flatnonzero(curve["crashed"])
    last = slice(-config.final_episodes, None)
    summary = {
        **identity,
        "method": learner.method,
        "episodes": state.episodes,
        "generations": state.es.generation,
        "population": config.lam,
        "n_params": layout.size,
        "steps_done": state.steps_done,
        "crashes": state.crashes,
        "crash_episodes": crash_idx.tolist(),
        "crash_steps_done": cum_steps[crash_idx].tolist(),
        "crashes_by_budget_decile": crash_deciles(cum_steps[crash_idx], config.budget_steps),
        "first_crash_episode": int(crash_idx[0]) if len(crash_idx) else None,
        "last_crash_episode": int(crash_idx[-1]) if len(crash_idx) else None,
        "final_return": float(np.mean(curve["returns"][last])),
        "final_median_return": float(np.median(curve["returns"][last])),
        "final_episodes": len(curve["returns"][last]),
        "final_crashes": int(np.sum(curve["crashed"][last])),
        "best": {
            "controller": config.champion,
            "return": champion["return"],
            "episode": champion["episode"],
            "evaluation": best_eval,
        },
        "mean_evaluation": mean_eval,
        "teacher_evaluation": teacher_eval,
        "final_sigma": state.es.sigma,
        **learner.summary_extra(state, curve, last),
    }
    storage.atomic_write_npz(out_dir / CURVE, curve)
    best = {"theta": champion["theta"], "mean_theta": state.es.mean}
    storage.atomic_write_npz(out_dir / BEST, {**best, **layout.split(champion["theta"])})
    learner.write_extra()
    storage.atomic_write_json(out_dir / RESULT, summary)  # last: the run is finished
    (out_dir / CHECKPOINT).unlink(missing_ok=True)
    learner.clean_extra()
    wall = state.wall_time_s + time.perf_counter() - t0
    return EvolutionResult.from_summary(out_dir, summary, wall_time_s=wall)


def load_best(out_dir: Path) -> dict[str, np.ndarray]:
    """The best controller of a finished run: θ, the final mean θ, and its W, b, U, c, V."""
    return storage.load_npz(Path(out_dir) / BEST, ("theta", "mean_theta", "W", "b"), "best")
