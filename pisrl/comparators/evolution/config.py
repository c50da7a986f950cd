"""The evolutionary learner's parameters: :class:`EvolutionConfig` and its named configurations.

Every parameter of one run of :mod:`pisrl.comparators.evolution` (the MDP, the start, the
controller's structure, the search and its population, the budget, the evaluations), validated on
construction with :mod:`pisrl.validation`; :data:`CONFIGURATIONS` names the designs of D26–D28
(``"default"``, ``"proportional"``, ``"conference"``, ``"winner"``) as overrides of the defaults.

Imports: numpy, :mod:`pisrl.portable`, :mod:`pisrl.validation`, :mod:`pisrl.sim`,
:mod:`pisrl.storage` and the controller's :class:`~pisrl.comparators.evolution.controller.Layout`.
"""

from __future__ import annotations

import functools
from dataclasses import asdict, dataclass

from pisrl import portable, validation
from pisrl.comparators.evolution.controller import STRUCTURES, Layout
from pisrl.sim import mdps
from pisrl.sim.helicopter import EPISODE_STEPS
from pisrl.storage import to_jsonable

STARTS = ("random", "teacher")
GUSTS = ("fresh", "common")
CHAMPIONS = ("episode", "mean")
SEARCHES = ("sep-cma", "cma", "tiny-ga")
STEPS = ("uniform", "relative")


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
        return to_jsonable(asdict(self))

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
