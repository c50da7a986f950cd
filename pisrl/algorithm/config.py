"""The parameters of PI-SRL: step 1's (Fig. 3 with Fig. 4) and step 2's (Fig. 5, Fig. 6, Eq. 2).

:class:`ImitationConfig` holds θ, μ, φ and D3's stop criterion of step 1; :class:`ImprovementConfig`
holds θ, σ, Θ, γ, α, μ, φ and the Monte Carlo episodes of step 2, with the conference version's
values as defaults and the journal's options (D19, D20, D23) and the listing's readings (D31–D34)
beside them. Each field's docstring says what it is and why it has its default; each class checks
its fields on construction (:mod:`pisrl.validation`), so a wrong value fails with its name before
anything runs.

The algorithm owns its parameters: the figures' modules (:mod:`pisrl.algorithm.fig3_imitation`,
:mod:`pisrl.algorithm.fig6_improvement`) read them from here, and the harness that runs the
steps (:mod:`pisrl.experiments.step1`, :mod:`pisrl.experiments.step2`) builds them from its
profiles; both classes stay importable where they were (``pisrl.ImprovementConfig``,
``pisrl.experiments.step2.ImprovementConfig``, ``pisrl.algorithm.fig3_imitation.ImitationConfig``).

Imports: :mod:`pisrl.validation`, :mod:`pisrl.sim` (the MDPs, the episode length) and the
constants of :mod:`pisrl.algorithm.fig4_management` and :mod:`pisrl.algorithm.fig5_montecarlo`;
never the harness.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from pisrl import validation
from pisrl.algorithm.fig4_management import MANAGEMENTS
from pisrl.algorithm.fig5_montecarlo import UNVISITED
from pisrl.sim import mdps
from pisrl.sim.helicopter import ACTION_SIZE, EPISODE_STEPS

NOISE_MODES = ("per_step", "per_episode")
MAX_REWARD_STARTS = ("mc_best", "mc_mean", "zero")
VALUE_UPDATES = ("positive", "always")


# ---------------------------------------------------------------------------------------------
# Step 1: Fig. 3 with Fig. 4
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ImitationConfig:
    """Parameters of step 1 (Fig. 3 with Fig. 4); the defaults are the replication's step 1
    (``docs/decisions.md`` and :mod:`pisrl.experiments.step1` say how each was chosen)."""

    theta: float = 0.141
    """θ, the safety threshold: a state is known when its nearest case is nearer than θ (Eq. 1).
    0.141: the largest candidate of the θ procedure whose case-base policy never crashed and lost
    at most 5 % of the teacher's mean return."""
    mu: int = 50_000
    """μ, the maximum size of the case base (Fig. 4, with the D1 hard cap)."""
    phi: int = 10
    """φ, Fig. 4 deletes cases unused for more than φ episodes once ‖CB‖ > μ."""
    max_episodes: int = 100
    """D3, the budget: stop after this many episodes (imitation keeps adding a few cases per
    episode, so the budget, not "no new case", ends step 1)."""
    min_new_cases: int = 1
    """D3: stop after an episode that added fewer than this many cases (1: none added)."""
    hard_cap: bool = True
    """D1, the hard cap of Fig. 4."""
    wind: str = "2009-1"
    """The MDP (a name accepted by :func:`pisrl.sim.helicopter.as_wind`)."""
    noise: bool = True
    """Gust noise on (the competition's setting)."""
    steps: int = EPISODE_STEPS
    """maxEpisodeLength."""
    full_altitude: bool = False
    """The simulator's optional altitude crash test."""
    management: str = "fig4"
    """The management routine: ``"fig4"`` (Fig. 4 with μ, φ and D1, after every addition) or
    ``"lfu"`` (D19: least-frequently-used removal down to ``eta`` after every episode)."""
    eta: int | None = None
    """η, the case base's maximum size under ``management="lfu"`` (the journal's Eq. 6); must be
    None with ``"fig4"``."""

    def __post_init__(self):
        # Checked, not converted: the configuration is part of a run's identity.
        check_imitation_fields(self, "ImitationConfig")
        mdps.check_wind(self.wind, "ImitationConfig.wind")
        validation.boolean(self.noise, "ImitationConfig.noise")
        validation.boolean(self.full_altitude, "ImitationConfig.full_altitude")


def check_imitation_fields(config, owner: str) -> None:
    """The checks of the Fig. 3 parameters ``config`` shares with :class:`ImitationConfig` (θ,
    μ, φ, D3's budget and threshold, D1, the episode length, the management): ``TypeError`` or
    ``ValueError`` naming ``owner``'s field. A numpy integer η is stored as an ``int``."""
    validation.real(config.theta, f"{owner}.theta", 0.0, lo_open=True)
    validation.integer(config.mu, f"{owner}.mu", 1)
    validation.integer(config.phi, f"{owner}.phi", 0)
    validation.integer(config.max_episodes, f"{owner}.max_episodes", 1)
    validation.integer(config.min_new_cases, f"{owner}.min_new_cases", 0)
    validation.boolean(config.hard_cap, f"{owner}.hard_cap")
    validation.integer(config.steps, f"{owner}.steps", 1, EPISODE_STEPS)
    check_management(owner, config.management, config.eta)
    if config.eta is not None:  # JSON round trip
        object.__setattr__(config, "eta", int(config.eta))


def check_management(owner: str, management, eta) -> None:
    """``ValueError`` naming ``owner``'s field unless (management, eta) is ("fig4", None) or
    ("lfu", an integer ≥ 1)."""
    if management not in MANAGEMENTS:
        raise ValueError(f"{owner}.management must be one of {MANAGEMENTS}, got {management!r}")
    if management == "lfu":
        if isinstance(eta, bool) or not isinstance(eta, int | np.integer) or eta < 1:
            raise ValueError(
                f"{owner}.eta must be an integer >= 1 with management='lfu', got {eta!r}"
            )
    elif eta is not None:
        raise ValueError(
            f"{owner}.eta must be None with management='fig4' (Fig. 4 bounds the case base by "
            f"mu), got {eta!r}"
        )


# ---------------------------------------------------------------------------------------------
# Step 2: Fig. 5, then Fig. 6 with Eq. 2
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ImprovementConfig:
    """Every parameter of step 2 (Fig. 5 and Fig. 6).

    θ, σ, Θ, γ, α, μ, φ and ``mc_episodes`` are the output of
    ``replication/procedures/step2_parameters.py`` (seed 20240; σ and Θ rounded to three
    significant digits), which prints the evidence for each; each field's line below says what it
    is and why it has its default.
    """

    theta: float = ImitationConfig.theta
    """θ, the safety threshold on Eq. 1 distances: step 1's (the same known region)."""
    sigma: float | tuple[float, float, float, float] = (0.0119, 0.0171, 0.00125, 0.0125)
    """σ of Eq. 2 per action (D8): each action's sd in the step-1 case base (Fig. 9), κ = 1."""
    Theta: float = 1825.0
    """Θ: update when the return > best − Θ (Fig. 6 (d)): the sd of the MC returns (gusts)."""
    gamma: float = 1.0
    """γ, the TD discount of Fig. 6 (d): 1, the task is undiscounted (D16)."""
    alpha: float = 0.1
    """α, the TD step size of Fig. 6 (d): 1/mc_episodes, a TD update weighs like one MC return."""
    mu: int = 81_000
    """μ, the case base's maximum size (Fig. 4, D1): twice step 1's size, room to add cases."""
    phi: int = 29
    """φ, delete cases unused for more than φ episodes (Fig. 4): 90 % of used cases survive."""
    hard_cap: bool = True
    """D1: Fig. 4 also deletes least recently used cases down to μ (the listing alone does not)."""
    mc_episodes: int = 10
    """Episodes of Fig. 5 (the MC values); they count against the budget (D12)."""
    gamma_mc: float = 1.0
    """γ_MC, discount of the MC returns (Fig. 5) and of (c): 1, undiscounted, literal (D16)."""
    budget_steps: int = 6_000_000
    """Simulator steps of step 2 (MC episodes included, D12, D13): the competition's budget."""
    budget_episodes: int | None = None
    """D23: learning episodes of Fig. 6 after the MC episodes (the journal: 5 000), whatever
    their lengths; ``budget_steps`` is then unused (and must stay at its default). None: the
    step budget."""
    noise: str = "per_step"
    """Eq. 2 noise redrawn every step ("per_step", literal) or once per episode (D9)."""
    safety: bool = True
    """The teacher acts in unknown states (the safety function); False is the ablation (D11)."""
    max_reward_start: str = "mc_best"
    """Start of maxTotalRwEpisode: the best MC return (D6), their mean ("mc_mean") or the
    listing's 0 ("zero")."""
    mdp: str | tuple[float, ...] = "2009-1"
    """The environment: a :mod:`pisrl.sim.mdps` name (a training MDP, ``"sampled-2009-<seed>"``)
    or a parameter vector; the paper's MDP by default."""
    full_altitude: bool = False
    """Add ``|p_D| > 20`` m to the crash test: off, as the competition."""
    checkpoint_every: int = 50
    """Learning episodes between checkpoints (about 10 s of work at full speed)."""
    eval_episodes: int = 100
    """Fresh seeded episodes of the final greedy case-base policy: the paper's count for Fig. 7."""
    management: str = "fig4"
    """``"fig4"`` (Fig. 4 with μ, φ and D1) or ``"lfu"`` (D19, the journal's removal down to η)."""
    eta: int | None = None
    """η of ``management="lfu"`` (the journal's Eq. 6, published 49 735); None with "fig4"."""
    Theta_relative: float | None = None
    """D20: Θ as a fraction of ``|maxTotalRwEpisode|`` (the journal: 0.05); None: ``Theta``."""
    delta_mask: bool = True
    """D31: replace a known case only when δ > 0 (the listing); False: every known case of an
    accepted episode."""
    value_update: str = "positive"
    """D34: V of a known case learns only with its action, when δ > 0 ("positive", the listing)
    or from every δ of an accepted episode ("always", CACLA, the paper's reference [22])."""
    unvisited_value: str = "zero"
    """D32: V of a case no Monte Carlo episode visited: 0 ("zero", as before) or the lowest V of
    the visited cases ("lowest")."""
    best_decay: float = 0.0
    """D33: after every uncrashed episode below it, maxTotalRwEpisode moves this fraction of the
    way down to the episode's return; 0: the listing's ratchet (it only rises)."""

    def __post_init__(self):
        real, integer = validation.field_real, validation.field_integer
        boolean, choice = validation.field_boolean, validation.field_choice
        real(self, "theta", 0.0, lo_open=True)
        if isinstance(self.sigma, list | tuple | np.ndarray):
            self._check_sigma_vector()
        else:
            real(self, "sigma", 0.0)
        real(self, "Theta", 0.0)
        real(self, "gamma", 0.0, 1.0)
        real(self, "alpha", 0.0, 1.0, lo_open=True)
        integer(self, "mu", 1)
        integer(self, "phi", 0)
        integer(self, "mc_episodes", 1)
        real(self, "gamma_mc", 0.0, 1.0, lo_open=True)
        integer(self, "budget_steps", 1)
        choice(self, "noise", NOISE_MODES)
        boolean(self, "safety")
        choice(self, "max_reward_start", MAX_REWARD_STARTS)
        try:
            object.__setattr__(self, "mdp", mdps.check_mdp(self.mdp))
        except (ValueError, TypeError) as err:
            raise validation.field_error(
                self, "mdp", f"an MDP name or a parameter vector ({err})", self.mdp
            ) from None
        boolean(self, "hard_cap")
        boolean(self, "full_altitude")
        integer(self, "checkpoint_every", 1)
        integer(self, "eval_episodes", 1)
        check_management("ImprovementConfig", self.management, self.eta)
        if self.eta is not None:
            object.__setattr__(self, "eta", int(self.eta))
        if self.Theta_relative is not None:
            real(self, "Theta_relative", 0.0, 1.0)
        boolean(self, "delta_mask")
        choice(self, "value_update", VALUE_UPDATES)
        choice(self, "unvisited_value", UNVISITED)
        real(self, "best_decay", 0.0, 1.0, hi_open=True)
        self._check_budget()

    def _check_sigma_vector(self) -> None:
        """σ as four numbers ≥ 0 (D8), stored as a tuple of floats."""
        sigma = self.sigma
        try:
            arr = np.asarray(sigma, dtype=np.float64) if len(sigma) == 4 else None
        except (TypeError, ValueError):  # strings, nested lists
            arr = None
        if arr is None or arr.shape != (4,) or not np.all(np.isfinite(arr)) or arr.min() < 0:
            raise validation.field_error(
                self,
                "sigma",
                "a number >= 0 or 4 numbers >= 0 (aileron, elevator, rudder, collective)",
                sigma,
            )
        object.__setattr__(self, "sigma", tuple(float(x) for x in arr))

    def _check_budget(self) -> None:
        """D23's episode budget excludes the step budget; D12: the MC episodes count."""
        if self.budget_episodes is not None:
            validation.field_integer(self, "budget_episodes", 1, 10**7)
            if self.budget_steps != _BUDGET_STEPS_DEFAULT:
                raise validation.field_error(
                    self,
                    "budget_steps",
                    f"its default {_BUDGET_STEPS_DEFAULT} when budget_episodes is set (the two "
                    "budgets exclude each other, D23)",
                    self.budget_steps,
                )
        if self.budget_steps < (self.mc_episodes + 1) * EPISODE_STEPS:
            raise validation.field_error(
                self,
                "budget_steps",
                f"at least (mc_episodes + 1)·6000 = "
                f"{(self.mc_episodes + 1) * EPISODE_STEPS} (MC episodes count, D12)",
                self.budget_steps,
            )

    @property
    def max_steps(self) -> int:
        """The most simulator steps step 2 can fly: ``budget_steps``, or with
        ``budget_episodes`` the MC and learning episodes all flown to their end."""
        if self.budget_episodes is None:
            return self.budget_steps
        return (self.mc_episodes + self.budget_episodes) * EPISODE_STEPS

    def budget_left(self, learning_episodes: int, steps_done: int) -> bool:
        """Whether another learning episode is flown: the episode budget not reached, or a whole
        episode still fits in the step budget (D13)."""
        if self.budget_episodes is not None:
            return learning_episodes < self.budget_episodes
        return steps_done + EPISODE_STEPS <= self.budget_steps

    @property
    def sigma_vector(self) -> np.ndarray:
        """σ per action dimension (aileron, elevator, rudder, collective), D8."""
        return np.broadcast_to(np.asarray(self.sigma, dtype=np.float64), (ACTION_SIZE,)).copy()

    def replace(self, **changes) -> ImprovementConfig:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """JSON types only (σ as a number or a list of 4). The journal options (``management``,
        ``eta``, ``Theta_relative``, ``budget_episodes``) appear only when they are not at their
        defaults, so that a default run's identity and files keep their bytes."""
        out = dataclasses.asdict(self)
        for name in ("sigma", "mdp"):
            if isinstance(out[name], tuple):
                out[name] = list(out[name])
        for name, default in _OPTION_DEFAULTS.items():
            if out[name] == default:
                del out[name]
        return out

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ImprovementConfig:
        return validation.from_mapping(cls, d)


#: Fields added with the journal options: left out of :meth:`ImprovementConfig.to_dict` at these
#: values (the conference version).
_OPTION_DEFAULTS = {
    "management": "fig4",
    "eta": None,
    "Theta_relative": None,
    "budget_episodes": None,
    "delta_mask": True,
    "value_update": "positive",
    "unvisited_value": "zero",
    "best_decay": 0.0,
}
_BUDGET_STEPS_DEFAULT = 6_000_000
