"""Fig. 6 with Eq. 2 — safe policy improvement (step 2 of PI-SRL), and the learning run.

Per episode (the paper's Fig. 6, restated in ``docs/figures/fig06.md``; search for
``Fig. 6 (a)`` … ``Fig. 6 (d)`` in :func:`improvement_episode`):

* **(a)** listCasesEpisode ← ∅, totalRwEpisode ← 0.
* **(b)** at each step k, the nearest case ⟨s, a, V⟩ to s_k (Eq. 1). *Known* (distance < θ): draw
  a_k from the Gaussian of Eq. 2, mean a, standard deviation σ per action dimension, and record
  ⟨s, a_k, V⟩ — the stored state s. *Unknown*: the teacher acts, a_k = f(s_k), and the new case is
  ⟨s_k, a_k, 0⟩. Execute a_k (the simulator clips it to [−1, 1]; the clipped, executed action is
  what is recorded), totalRwEpisode += r(s_k, a_k).
* **(c)** every recorded case whose state is not in CB gets V ← the sum of the rewards from its
  step to the end of the episode, the terminal reward included.
* **(d)** if totalRwEpisode > maxTotalRwEpisode − Θ: raise maxTotalRwEpisode if exceeded; then for
  each recorded case cᵢ in order: if sᵢ is the state of a case u ∈ CB, δ = rᵢ + γ·V(sᵢ₊₁) − V(u)
  and, when δ > 0, u's action ← aᵢ and V(u) ← V(u) + α·δ; otherwise add cᵢ to CB and run the
  management routine (Fig. 4).

Eq. 2: π(s_t, a'_t) = exp(−(a'_t − a_t)² / 2σ²) / (√(2π)·σ), per action dimension.

Decisions (all of them, with their reasons: ``docs/decisions.md``):

* D4 — "sᵢ is part of a case u ∈ CB" ⇔ cᵢ came from the known branch; u is found by its identity
  (slot, id) recorded in (b), not by a distance test.
* D5 — replacement and value update only when δ > 0; neither when δ ≤ 0.
* D6 — maxTotalRwEpisode starts at the best return of the Monte Carlo episodes of Fig. 5
  (``max_reward_start="mc_best"``); the listing's literal 0 is ``"zero"``.
* D7 — a crashed episode ends at the crash; its return includes the crash penalty; it is counted
  (``crashed`` in the curve) and goes through test (d) like any other episode.
* D8 — σ is a scalar or one value per action dimension (aileron, elevator, rudder, collective).
* D9 — ``noise="per_episode"``: the exploration offset σ·z is drawn once per episode (z ~ N(0, I)
  from the first row of the episode's exploration normals) and added to the nearest case's action
  at every known step; still Eq. 2's Gaussian, held constant instead of redrawn every step
  (``"per_step"``, the literal default). The hypothesis: per-step noise averages out over
  6000 steps while the gust spread dominates test (d).
* D10 — "no rudder noise" is σ with a rudder entry of 0 (a D8 vector): the documented variant:
  in the literal runs, accepted noisy rudder actions random-walked and crashed.
* D11 — the safety ablation (``safety=False``, no teacher fallback): in every state the executed
  action is the nearest case's action plus Eq. 2's noise (the teacher acts only while CB is
  empty). Which case is recorded does not change: within θ the stored case (replacement),
  beyond θ a new case ⟨s_k, a_k, 0⟩ (addition). No D2 mark beyond θ.
* D12 — the Monte Carlo episodes of Fig. 5 are step 2's first episodes: numbered after step 1's
  last episode (the largest ``last_used`` of the initial case base, plus one), marking used cases
  (D2), and counted against the budget.
* D13 — the budget (default 6 000 000 simulator steps from the start of step 2) is spent in whole
  episodes: a learning episode starts only while a full 6000-step episode still fits.
* D14 — D4's identity can fail inside one update loop only when an earlier addition's management
  deleted u (a replacement keeps the id). Then sᵢ is no longer part of a case in CB, and the
  listing's else-branch applies: ⟨s, aᵢ, V⟩ is added (with the state copied in (b)).
* D15 — V(sᵢ₊₁) in δ is the value carried by the next recorded case of the episode (its V in
  (b) for a known case, its return from (c) for a new one), 0 after the last. V(u) is u's current
  value (earlier replacements in the same loop included).
* D16 — ``gamma_mc`` discounts the Monte Carlo returns of Fig. 5 and the returns of (c) (the
  literal value 1: the task is undiscounted); γ is the TD discount of (d), literal 1 for the
  same reason.
* D17 — without an initial case base, :func:`run` builds step 1 itself
  (:func:`pisrl.algorithm.fig3_imitation.step1_case_base`: step 1's defaults with this config's θ and MDP), from
  the ``"step1"`` seed child — the first child, as in :func:`pisrl.algorithm.fig3_imitation.run`, so a step-1
  unit run with the same seed gives the same case base.

The learning run (:func:`run`) is a resumable unit; its random numbers come from one root
``np.random.SeedSequence(seed)`` spawned into five children, in this order::

    SeedSequence(seed)
    ├── 0 "step1"    step 1 (Fig. 3), only when no initial case base is given
    ├── 1 "mc"       gust normals of the Monte Carlo episodes (Fig. 5), (6000, 6) per episode
    ├── 2 "gusts"    gust normals of the learning episodes, (6000, 6) per episode
    ├── 3 "explore"  exploration normals z of Eq. 2, (6000, 4) per learning episode
    └── 4 "eval"     gust normals of the final evaluation, (eval_episodes, 6000, 6)

Every learning episode draws its full (6000, ·) blocks whatever its length or variant, so two
configurations run with one seed see the same gusts (common random numbers).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numba
import numpy as np

from pisrl.algorithm import fig3_imitation as imitation
from pisrl.algorithm import fig4_management as management
from pisrl.algorithm import fig5_montecarlo as montecarlo
from pisrl.algorithm.casebase import (
    CaseBase,
    add_case,
    is_live,
    mark_used,
    nearest,
    nearest_within,
    replace_case,
)
from pisrl.experiments import storage
from pisrl.sim import helicopter
from pisrl.sim.helicopter import (
    ACTION_SIZE,
    EPISODE_STEPS,
    MAX_ACTION,
    OBS_SIZE,
    STATE_SIZE,
    control_step,
    observe,
    step_reward,
)
from pisrl.sim.teacher import teacher_action

RESULT_FORMAT = "pisrl.algorithm.fig6_improvement"
RESULT_VERSION = 1
SEED_CHILDREN = ("step1", "mc", "gusts", "explore", "eval")
ACTION_NAMES = ("aileron", "elevator", "rudder", "collective")
NOISE_MODES = ("per_step", "per_episode")
MAX_REWARD_STARTS = ("mc_best", "zero")


# ---------------------------------------------------------------------------------------------
# Configuration
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ImprovementConfig:
    """Every parameter of step 2 (Fig. 5 and Fig. 6).

    θ, σ, Θ, γ, α, μ, φ and ``mc_episodes`` are the output of ``replication/step2_parameters.py``
    (seed 20240; σ and Θ rounded to three significant digits), which prints the evidence for each;
    each field's line below says what it is and why it has its default.
    """

    theta: float = imitation.THETA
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
    noise: str = "per_step"
    """Eq. 2 noise redrawn every step ("per_step", literal) or once per episode (D9)."""
    safety: bool = True
    """The teacher acts in unknown states (the safety function); False is the ablation (D11)."""
    max_reward_start: str = "mc_best"
    """Start of maxTotalRwEpisode: the best MC return (D6) or the listing's 0 ("zero")."""
    mdp: str = "2009-1"
    """The environment (a name for :func:`pisrl.sim.helicopter.as_wind`): the paper's MDP."""
    full_altitude: bool = False
    """Add ``|p_D| > 20`` m to the crash test: off, as the competition."""
    checkpoint_every: int = 50
    """Learning episodes between checkpoints (about 10 s of work at full speed)."""
    eval_episodes: int = 100
    """Fresh seeded episodes of the final greedy case-base policy: the paper's count for Fig. 7."""

    def __post_init__(self):
        def bad(name, allowed, value):
            raise ValueError(f"ImprovementConfig.{name} must be {allowed}, got {value!r}")

        def real(name, lo, hi, *, lo_open=False, hi_open=False):
            v = getattr(self, name)
            ok = isinstance(v, int | float | np.integer | np.floating) and not isinstance(v, bool)
            if ok:
                v = float(v)
                ok = math.isfinite(v) and (v > lo if lo_open else v >= lo)
                ok = ok and (v < hi if hi_open else v <= hi)
            if not ok:
                lb, rb = "(" if lo_open else "[", ")" if hi_open else "]"
                bad(name, f"a finite number in {lb}{lo:g}, {hi:g}{rb}", v)
            object.__setattr__(self, name, v)

        def integer(name, lo, hi=None):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < lo:
                bad(name, f"an integer >= {lo}" + (f" and <= {hi}" if hi else ""), v)
            if hi is not None and v > hi:
                bad(name, f"an integer >= {lo} and <= {hi}", v)
            object.__setattr__(self, name, int(v))

        real("theta", 0.0, math.inf, lo_open=True, hi_open=True)
        sigma = self.sigma
        if isinstance(sigma, list | tuple | np.ndarray):
            arr = np.asarray(sigma, dtype=np.float64) if len(sigma) == 4 else None
            if arr is None or arr.shape != (4,) or not np.all(np.isfinite(arr)) or arr.min() < 0:
                bad(
                    "sigma",
                    "a number >= 0 or 4 numbers >= 0 (aileron, elevator, rudder, collective)",
                    sigma,
                )
            object.__setattr__(self, "sigma", tuple(float(x) for x in arr))
        else:
            real("sigma", 0.0, math.inf, hi_open=True)
        real("Theta", 0.0, math.inf, hi_open=True)
        real("gamma", 0.0, 1.0)
        real("alpha", 0.0, 1.0, lo_open=True)
        integer("mu", 1)
        integer("phi", 0)
        integer("mc_episodes", 1)
        real("gamma_mc", 0.0, 1.0, lo_open=True)
        integer("budget_steps", 1)
        if self.noise not in NOISE_MODES:
            bad("noise", f"one of {NOISE_MODES}", self.noise)
        if not isinstance(self.safety, bool | np.bool_):
            bad("safety", "True or False", self.safety)
        object.__setattr__(self, "safety", bool(self.safety))
        if self.max_reward_start not in MAX_REWARD_STARTS:
            bad("max_reward_start", f"one of {MAX_REWARD_STARTS}", self.max_reward_start)
        try:
            helicopter.as_wind(self.mdp)
        except (ValueError, TypeError, KeyError) as err:
            bad("mdp", f"a wind accepted by pisrl.sim.helicopter.as_wind ({err})", self.mdp)
        if not isinstance(self.hard_cap, bool | np.bool_):
            bad("hard_cap", "True or False", self.hard_cap)
        object.__setattr__(self, "hard_cap", bool(self.hard_cap))
        if not isinstance(self.full_altitude, bool | np.bool_):
            bad("full_altitude", "True or False", self.full_altitude)
        object.__setattr__(self, "full_altitude", bool(self.full_altitude))
        integer("checkpoint_every", 1)
        integer("eval_episodes", 1)
        if self.budget_steps < (self.mc_episodes + 1) * EPISODE_STEPS:
            bad(
                "budget_steps",
                f"at least (mc_episodes + 1)·6000 = "
                f"{(self.mc_episodes + 1) * EPISODE_STEPS} (MC episodes count, D12)",
                self.budget_steps,
            )

    @property
    def sigma_vector(self) -> np.ndarray:
        """σ per action dimension (aileron, elevator, rudder, collective), D8."""
        return np.broadcast_to(np.asarray(self.sigma, dtype=np.float64), (ACTION_SIZE,)).copy()

    def replace(self, **changes) -> ImprovementConfig:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """JSON types only (σ as a number or a list of 4)."""
        out = dataclasses.asdict(self)
        if isinstance(out["sigma"], tuple):
            out["sigma"] = list(out["sigma"])
        return out

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ImprovementConfig:
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(
                f"unknown ImprovementConfig parameters {unknown}; known: {sorted(names)}"
            )
        return cls(**d)


#: The named configurations of step 2 as changes to the defaults (JSON): a unit per name.
VARIANTS: dict[str, dict] = {
    "literal": {},
    "per_episode": {"noise": "per_episode"},
    "no_rudder": {"sigma": [0.0119, 0.0171, 0.0, 0.0125]},
    "variant": {"noise": "per_episode", "sigma": [0.0119, 0.0171, 0.0, 0.0125]},
    "discounted": {"gamma": 0.99, "gamma_mc": 0.99},
    "literal-nosafety": {"safety": False},
    "variant-nosafety": {
        "noise": "per_episode",
        "sigma": [0.0119, 0.0171, 0.0, 0.0125],
        "safety": False,
    },
}


def variant(name: str, base: ImprovementConfig | None = None) -> ImprovementConfig:
    """The named configuration ``name`` of :data:`VARIANTS`, applied to ``base`` (default: the
    defaults, i.e. the literal algorithm with the documented parameters).

    ``literal`` Fig. 6 as listed; ``per_episode`` D9; ``no_rudder`` D10; ``variant`` D9 + D10
    (the prototype's); ``discounted`` D16 with γ = γ_MC = 0.99 (tests the "values are a clock"
    hypothesis); ``-nosafety``: the same without the teacher fallback (D11).
    """
    if name not in VARIANTS:
        raise ValueError(f"unknown variant {name!r}; known: {sorted(VARIANTS)}")
    return (ImprovementConfig() if base is None else base).replace(**VARIANTS[name])


# ---------------------------------------------------------------------------------------------
# Fig. 6: one learning episode, compiled
# ---------------------------------------------------------------------------------------------
@numba.njit(cache=True)
def improvement_episode(
    data,
    theta,
    sigma,
    per_episode,
    safety,
    Theta,
    gamma,
    gamma_mc,
    alpha,
    mu,
    phi,
    hard_cap,
    max_total_reward,
    episode,
    wind,
    gusts,
    explore,
    full_altitude,
    ep_obs,
    ep_state,
    ep_mean,
    ep_action,
    ep_value,
    ep_reward,
    ep_slot,
    ep_id,
):
    """One episode of Fig. 6 on the case base ``data`` (changed in place by (d)).

    Parameters: θ ``theta``, σ ``sigma`` (4,), D9 ``per_episode``, D11 ``safety``, Θ ``Theta``,
    γ ``gamma``, γ_MC ``gamma_mc``, α ``alpha``, μ ``mu``, φ ``phi``, D1 ``hard_cap``,
    maxTotalRwEpisode ``max_total_reward``, the episode number ``episode`` (D2, Fig. 4), ``wind``
    (8,), gust normals ``gusts`` (n, 6) and exploration normals ``explore`` (n, 4) (n ≤ 6000 is
    the episode length).
    ``data`` needs free capacity for n additions (:meth:`CaseBase.reserve`).

    Per-step records (n rows, filled up to the episode's length): ``ep_obs`` s_k, ``ep_state``
    the recorded case's state, ``ep_mean`` the action before noise (the case's, or the teacher's),
    ``ep_action`` the executed (clipped) a_k, ``ep_value`` the case's V, ``ep_reward`` r_k,
    ``ep_slot`` / ``ep_id`` the stored case's identity (−1: a new case).

    Returns ``(steps, crashed, total_reward, max_total_reward, teacher_steps, updated,
    replaced, added, deleted)``.
    """
    n = gusts.shape[0]
    state = np.zeros(STATE_SIZE)
    state[12] = 1.0
    obs = np.zeros(OBS_SIZE)
    action = np.zeros(ACTION_SIZE)
    observe(state, obs)
    # Fig. 6 (a): listCasesEpisode ← ∅ (the ep_* rows), totalRwEpisode ← 0
    total = 0.0
    steps = n
    crashed = False
    teacher_steps = 0
    # Fig. 6 (b): case generation, one case per step
    for k in range(n):
        if safety:
            slot, _ = nearest_within(data, obs, theta)  # known ⇔ distance < θ
            acting = slot
        else:  # D11: the nearest case acts wherever it is; only its identity needs d < θ
            acting, dist = nearest(data, obs)
            slot = acting if dist < theta else -1
        for i in range(OBS_SIZE):
            ep_obs[k, i] = obs[i]
        if acting >= 0:
            row = 0 if per_episode else k  # D9: one offset per episode
            for i in range(ACTION_SIZE):  # Eq. 2: a_k ~ N(a, σ²), per dimension
                ep_mean[k, i] = data.actions[acting, i]
                action[i] = ep_mean[k, i] + sigma[i] * explore[row, i]
        else:  # unknown: the teacher, f(s_k)
            teacher_action(obs, action)
            teacher_steps += 1
            for i in range(ACTION_SIZE):
                ep_mean[k, i] = action[i]
        if slot >= 0:  # the new case ⟨s, a_k, V⟩ keeps the stored state s (D4: by (slot, id))
            mark_used(data, slot, episode)  # D2
            ep_slot[k] = slot
            ep_id[k] = data.ids[slot]
            ep_value[k] = data.values[slot]
            for i in range(OBS_SIZE):
                ep_state[k, i] = data.states[slot, i]  # kept for D14
        else:  # the new case ⟨s_k, a_k, 0⟩
            ep_slot[k] = -1
            ep_id[k] = -1
            ep_value[k] = 0.0
            for i in range(OBS_SIZE):
                ep_state[k, i] = obs[i]
        # execute a_k; the simulator clips it, the executed action is recorded
        for i in range(ACTION_SIZE):
            ep_action[k, i] = min(max(action[i], -MAX_ACTION), MAX_ACTION)
        crashed = control_step(state, k, action, gusts[k], wind, full_altitude)
        r = step_reward(state, k + 1, crashed)
        ep_reward[k] = r
        total += r  # totalRwEpisode += r(s_k, a_k)
        observe(state, obs)
        if crashed:  # D7: the episode ends at the crash
            steps = k + 1
            break
    # Fig. 6 (c): V of the new cases ← the return from their step (terminal reward included)
    go = 0.0
    for k in range(steps - 1, -1, -1):
        go = ep_reward[k] + gamma_mc * go  # D16: γ_MC = 1 is the listing's plain sum
        if ep_slot[k] < 0:
            ep_value[k] = go
    # Fig. 6 (d): update CB only from an episode close to the best one
    updated = False
    replaced = 0
    added = 0
    deleted = 0
    if total > max_total_reward - Theta:
        updated = True
        if total > max_total_reward:
            max_total_reward = total
        for i in range(steps):
            v_next = ep_value[i + 1] if i + 1 < steps else 0.0  # D15
            u = ep_slot[i]
            if u >= 0 and is_live(data, u, ep_id[i]):  # sᵢ is part of u ∈ CB (D4)
                delta = ep_reward[i] + gamma * v_next - data.values[u]
                if delta > 0.0:  # D5: replace u's action and update V(u), only when δ > 0
                    replace_case(data, u, ep_action[i], data.values[u] + alpha * delta, episode)
                    replaced += 1
            else:  # CB := CB ∪ cᵢ (D14 when u was deleted earlier in this loop)
                add_case(data, ep_state[i], ep_action[i], ep_value[i], episode)
                added += 1
                deleted += management.manage(data, episode, mu, phi, hard_cap)  # Fig. 4, D1
    return (
        steps,
        crashed,
        total,
        max_total_reward,
        teacher_steps,
        updated,
        replaced,
        added,
        deleted,
    )


class EpisodeBuffers:
    """The per-step records of :func:`improvement_episode` (one allocation per run)."""

    def __init__(self, steps: int = EPISODE_STEPS):
        self.obs = np.zeros((steps, OBS_SIZE))
        self.state = np.zeros((steps, OBS_SIZE))
        self.mean = np.zeros((steps, ACTION_SIZE))
        self.action = np.zeros((steps, ACTION_SIZE))
        self.value = np.zeros(steps)
        self.reward = np.zeros(steps)
        self.slot = np.zeros(steps, dtype=np.int64)
        self.id = np.zeros(steps, dtype=np.int64)

    def args(self):
        return (
            self.obs,
            self.state,
            self.mean,
            self.action,
            self.value,
            self.reward,
            self.slot,
            self.id,
        )


class EpisodeOutcome:
    """What one learning episode did (see :func:`improvement_episode`)."""

    __slots__ = (
        "steps",
        "crashed",
        "total_reward",
        "max_total_reward",
        "teacher_steps",
        "updated",
        "replaced",
        "added",
        "deleted",
    )

    def __init__(self, values):
        for name, v in zip(self.__slots__, values, strict=True):
            setattr(self, name, v)


def learning_episode(
    case_base: CaseBase,
    config: ImprovementConfig,
    max_total_reward: float,
    episode: int,
    gusts: np.ndarray,
    explore: np.ndarray,
    buffers: EpisodeBuffers | None = None,
    wind: np.ndarray | None = None,
) -> EpisodeOutcome:
    """Run Fig. 6 for one episode on ``case_base`` (in place); the random numbers are given:
    ``gusts`` (n, 6), ``explore`` (n, 4) standard normals (n ≤ 6000)."""
    n = gusts.shape[0]
    if gusts.shape != (n, 6) or explore.shape != (n, ACTION_SIZE) or not 1 <= n <= EPISODE_STEPS:
        raise ValueError(
            f"gusts must be (n, 6) and explore (n, 4), n <= 6000; got "
            f"{gusts.shape}, {explore.shape}"
        )
    buffers = EpisodeBuffers(n) if buffers is None else buffers
    case_base.reserve(n + 1)
    wind = helicopter.as_wind(config.mdp) if wind is None else wind
    out = improvement_episode(
        case_base.data,
        config.theta,
        config.sigma_vector,
        config.noise == "per_episode",
        config.safety,
        config.Theta,
        config.gamma,
        config.gamma_mc,
        config.alpha,
        config.mu,
        config.phi,
        config.hard_cap,
        float(max_total_reward),
        int(episode),
        wind,
        gusts,
        explore,
        config.full_altitude,
        *buffers.args(),
    )
    return EpisodeOutcome(out)


# ---------------------------------------------------------------------------------------------
# The learning run: resumable, checkpointed
# ---------------------------------------------------------------------------------------------
CURVE_FIELDS = {
    "episode": np.int64,  # the episode's number (D12: after step 1's and the MC episodes)
    "returns": np.float64,  # totalRwEpisode
    "crashed": np.bool_,  # D7
    "steps": np.int64,  # simulator steps of the episode
    "steps_done": np.int64,  # step-2 steps after it (MC episodes included, D12)
    "cb_size": np.int64,  # |CB| after the update
    "teacher_fraction": np.float64,  # fraction of its steps in which the teacher acted
    "updated": np.bool_,  # passed test (d)
    "replaced": np.int64,
    "added": np.int64,
    "deleted": np.int64,
    "max_total_reward": np.float64,  # maxTotalRwEpisode after it
}


@dataclass
class ImprovementResult:
    """A finished learning run: ``summary`` (result.json), ``curve`` (curve.npz, one entry per
    learning episode, see :data:`CURVE_FIELDS`, plus the ``mc_*`` arrays of Fig. 5) and the final
    ``case_base``."""

    out_dir: Path
    summary: dict
    curve: dict
    case_base: CaseBase
    wall_time_s: float | None = None
    """Compute time over all attempts (from checkpoint.json; it is not a result)."""

    @classmethod
    def load(cls, out_dir: str | Path) -> ImprovementResult:
        out_dir = Path(out_dir)
        summary = storage.read_json(out_dir / "result.json")
        curve = storage.load_npz(out_dir / "curve.npz", CURVE_FIELDS, what="learning curve")
        try:
            wall = float(storage.read_json(out_dir / "checkpoint.json")["wall_time_s"])
        except (OSError, ValueError, KeyError):
            wall = None
        return cls(out_dir, summary, curve, CaseBase.load(out_dir / "case_base.npz"), wall)


def _identity(config: ImprovementConfig, seed: int, initial: CaseBase | None) -> dict:
    return {
        "format": RESULT_FORMAT,
        "version": RESULT_VERSION,
        "config": config.to_dict(),
        "seed": seed,
        "initial_case_base": None if initial is None else initial.digest(),
    }


def _check_identity(path: Path, saved: dict, identity: dict) -> None:
    for key, want in identity.items():
        if saved.get(key) != want:
            raise ValueError(
                f"{path} belongs to another run ({key} differs: saved {saved.get(key)!r}, "
                f"asked {want!r}); use another out_dir, or delete it to recompute"
            )


def _step1_case_base(config: ImprovementConfig, rng: np.random.Generator) -> CaseBase:
    """Step 1 (Fig. 3) with step 1's defaults and this run's θ and MDP (D17)."""
    return imitation.step1_case_base(rng, theta=config.theta, mdp=config.mdp)


def _write_checkpoint(out_dir, identity, cb, curve, counters, rngs, mc_arrays, wall):
    """A checkpoint: the case base and the curve under a generation number, then
    ``checkpoint.json`` naming them (its atomic replacement is the commit)."""
    gen = int(counters["learning_episodes"])
    ck = out_dir / "checkpoint"
    cb_path = ck / f"case_base-{gen:07d}.npz"
    curve_path = ck / f"curve-{gen:07d}.npz"
    cb.save(cb_path)
    storage.atomic_write_npz(curve_path, {**_curve_arrays(curve), **mc_arrays})
    storage.atomic_write_json(
        out_dir / "checkpoint.json",
        {
            **identity,
            "counters": counters,
            "generators": {name: storage.generator_state(g) for name, g in rngs.items()},
            "case_base": cb_path.name,
            "curve": curve_path.name,
            "wall_time_s": wall,
        },
    )
    for old in ck.iterdir():  # older generations are no longer named by the checkpoint
        if old.name not in (cb_path.name, curve_path.name):
            old.unlink(missing_ok=True)


def _curve_arrays(curve: dict) -> dict:
    return {k: np.asarray(curve[k], dtype=dt) for k, dt in CURVE_FIELDS.items()}


def run(
    config: ImprovementConfig,
    seed: int,
    out_dir: str | Path,
    *,
    initial_case_base: CaseBase | None = None,
    progress: Callable[[int, float, int, int, int], None] | None = None,
) -> ImprovementResult:
    """Step 2 of PI-SRL as one resumable learning run (Fig. 5, then Fig. 6 until the budget).

    ``initial_case_base``: the step-1 case base (copied; default: step 1 is run from the
    ``"step1"`` seed child). Writes into ``out_dir``: ``checkpoint.json`` + ``checkpoint/`` every
    ``config.checkpoint_every`` learning episodes, and at the end ``curve.npz``, ``case_base.npz``
    and ``result.json``. A finished ``out_dir`` is returned as saved; a checkpoint is resumed, and
    a killed-and-resumed run ends byte-identical to an uninterrupted one (``wall_time_s`` apart).
    ``progress(episode, last_return, crashes, steps_done, budget_steps)`` after every episode.
    """
    if not isinstance(config, ImprovementConfig):
        raise TypeError(f"config must be an ImprovementConfig, got {type(config).__name__}")
    seed = storage.check_seed(seed)
    out_dir = Path(out_dir)
    identity = _identity(config, seed, initial_case_base)
    if (out_dir / "result.json").exists():
        result = ImprovementResult.load(out_dir)
        _check_identity(out_dir / "result.json", result.summary["identity"], identity)
        return result
    t_start = time.perf_counter()
    wind = helicopter.as_wind(config.mdp)
    ck_path = out_dir / "checkpoint.json"
    if ck_path.exists():
        saved = storage.read_json(ck_path)
        _check_identity(ck_path, saved, identity)
        cb = CaseBase.load(out_dir / "checkpoint" / saved["case_base"])
        z = storage.load_npz(out_dir / "checkpoint" / saved["curve"], CURVE_FIELDS, "curve")
        curve = {k: z[k].tolist() for k in CURVE_FIELDS}
        mc_arrays = {k: v for k, v in z.items() if k.startswith("mc_")}
        counters = saved["counters"]
        rngs = {k: storage.restore_generator(v) for k, v in saved["generators"].items()}
        wall_before = float(saved["wall_time_s"])
    else:
        children = np.random.SeedSequence(seed).spawn(len(SEED_CHILDREN))
        rngs = {
            name: np.random.default_rng(c) for name, c in zip(SEED_CHILDREN, children, strict=True)
        }
        if initial_case_base is None:
            cb = _step1_case_base(config, rngs["step1"])
        else:
            cb = initial_case_base.copy()
        cb.save(out_dir / "initial_case_base.npz")  # step 2's start, for Figs. 9/11 and the eval
        initial_size = len(cb)
        first = int(cb.last_used.max()) + 1 if len(cb) else 0  # D12
        # Fig. 5: the Monte Carlo values, the start of step 2
        mc = montecarlo.monte_carlo_values(
            cb,
            theta=config.theta,
            episodes=config.mc_episodes,
            rng=rngs["mc"],
            wind=config.mdp,
            gamma_mc=config.gamma_mc,
            first_episode=first,
            full_altitude=config.full_altitude,
        )
        mc_arrays = {
            "mc_returns": mc.returns,
            "mc_crashed": mc.crashed,
            "mc_steps": mc.steps,
            "mc_teacher_fraction": mc.teacher_fraction,
            "mc_ids": mc.ids,
            "mc_values": mc.values,
            "mc_visits": mc.visits,
            "mc_first_visit_mean": mc.first_visit_mean,
        }
        max_total = mc.best_return if config.max_reward_start == "mc_best" else 0.0  # D6
        counters = {
            "episode": first + config.mc_episodes,
            "learning_episodes": 0,
            "steps_done": int(mc.steps.sum()),  # D12
            "crashes": int(mc.crashed.sum()),
            "max_total_reward": float(max_total),
            "initial_size": initial_size,
            "first_episode": first,
        }
        curve = {k: [] for k in CURVE_FIELDS}
        wall_before = 0.0
        _write_checkpoint(out_dir, identity, cb, curve, counters, rngs, mc_arrays, 0.0)

    buffers = EpisodeBuffers()
    max_total = float(counters["max_total_reward"])
    # Fig. 6, episode after episode, while a whole episode fits in the budget (D13)
    while counters["steps_done"] + EPISODE_STEPS <= config.budget_steps:
        gusts = rngs["gusts"].standard_normal((EPISODE_STEPS, 6))
        explore = rngs["explore"].standard_normal((EPISODE_STEPS, ACTION_SIZE))
        o = learning_episode(
            cb, config, max_total, counters["episode"], gusts, explore, buffers, wind
        )
        max_total = float(o.max_total_reward)
        counters["steps_done"] += int(o.steps)
        counters["crashes"] += int(o.crashed)
        counters["max_total_reward"] = max_total
        row = {
            "episode": counters["episode"],
            "returns": float(o.total_reward),
            "crashed": bool(o.crashed),
            "steps": int(o.steps),
            "steps_done": counters["steps_done"],
            "cb_size": len(cb),
            "teacher_fraction": o.teacher_steps / o.steps,
            "updated": bool(o.updated),
            "replaced": int(o.replaced),
            "added": int(o.added),
            "deleted": int(o.deleted),
            "max_total_reward": max_total,
        }
        for k, v in row.items():
            curve[k].append(v)
        counters["episode"] += 1
        counters["learning_episodes"] += 1
        if progress is not None:
            progress(
                counters["learning_episodes"],
                row["returns"],
                counters["crashes"],
                counters["steps_done"],
                config.budget_steps,
            )
        if counters["learning_episodes"] % config.checkpoint_every == 0:
            wall = wall_before + time.perf_counter() - t_start
            _write_checkpoint(out_dir, identity, cb, curve, counters, rngs, mc_arrays, wall)

    learn_wall = wall_before + time.perf_counter() - t_start
    arrays = _curve_arrays(curve)
    initial = CaseBase.load(out_dir / "initial_case_base.npz")
    summary = _summarise(config, initial, cb, arrays, mc_arrays, counters, rngs["eval"], wind)
    summary["identity"] = identity
    storage.atomic_write_npz(out_dir / "curve.npz", {**arrays, **mc_arrays})
    cb.save(out_dir / "case_base.npz")
    # Times are state, not results: they stay in checkpoint.json (the pipeline ignores it), so
    # that every result file is a pure function of (config, seed, initial case base).
    ck = storage.read_json(ck_path)
    ck["wall_time_s"] = round(wall_before + time.perf_counter() - t_start, 3)
    ck["learning_wall_time_s"] = round(learn_wall, 3)
    ck["finished"] = True
    storage.atomic_write_json(ck_path, ck)
    storage.atomic_write_json(out_dir / "result.json", summary)  # the commit of a finished run
    for old in (out_dir / "checkpoint").iterdir():
        old.unlink(missing_ok=True)
    return ImprovementResult.load(out_dir)


def compute(config: dict, seed: int, out_dir: Path, inputs: dict, progress) -> None:
    """The pipeline's unit (``pisrl.experiments.pipeline.Unit``): :func:`run` from a JSON config, starting
    from the ``case_base.npz`` of the one input (a step-1 unit), or from step 1 if none."""
    if len(inputs) > 1:
        raise ValueError(f"a step-2 unit reads at most one step-1 unit, got {sorted(inputs)}")
    initial = None
    for folder in inputs.values():
        initial = CaseBase.load(Path(folder) / "case_base.npz")
    run(
        ImprovementConfig.from_dict(config),
        seed,
        Path(out_dir),
        initial_case_base=initial,
        progress=progress,
    )


# ---------------------------------------------------------------------------------------------
# Summary
# ---------------------------------------------------------------------------------------------
def mean_interval(x, confidence: float = 0.95) -> dict:
    """Mean of ``x`` (n,) with a Student-t ``confidence`` interval (n − 1 degrees of freedom)."""
    from scipy import stats

    x = np.asarray(x, dtype=np.float64)
    n = x.size
    mean = float(x.mean())
    if n < 2:
        return {"mean": mean, "lo": math.nan, "hi": math.nan, "n": int(n), "sd": math.nan}
    sd = float(x.std(ddof=1))
    half = float(stats.t.ppf(0.5 + confidence / 2, n - 1)) * sd / math.sqrt(n)
    return {"mean": mean, "lo": mean - half, "hi": mean + half, "n": int(n), "sd": sd}


def _summarise(config, initial, cb, curve, mc, counters, eval_rng, wind) -> dict:
    """result.json: the run's headline numbers; the evaluation flies the baseline, the initial
    and the final greedy case-base policies on the same ``eval_episodes`` fresh gust sequences
    (paired), so their differences have tight intervals."""
    E = config.eval_episodes
    gusts = eval_rng.standard_normal((E, EPISODE_STEPS, 6))
    kw = {"wind": config.mdp, "full_altitude": config.full_altitude}
    final = imitation.evaluate(cb, config.theta, "case_base", gusts, **kw)
    start = imitation.evaluate(initial, config.theta, "case_base", gusts, **kw)
    base = imitation.evaluate(None, config.theta, "teacher", gusts, **kw)
    n = len(curve["returns"])
    k = min(20, n)
    crashed = curve["crashed"]
    mc_v, mc_t = mc["mc_values"], mc["mc_first_visit_mean"]
    ok = np.isfinite(mc_t)
    clock = float(np.corrcoef(mc_v[ok], mc_t[ok])[0, 1]) if ok.sum() > 2 else math.nan
    return {
        "learning_episodes": n,
        "steps_done": counters["steps_done"],
        "crashes_learning": int(crashed.sum()),
        "crashes_mc": int(mc["mc_crashed"].sum()),
        "crash_episodes": np.flatnonzero(crashed).tolist(),  # learning-episode index (0-based)
        "crash_steps_done": curve["steps_done"][crashed].tolist(),
        "updates": int(curve["updated"].sum()),
        "replaced": int(curve["replaced"].sum()),
        "added": int(curve["added"].sum()),
        "deleted": int(curve["deleted"].sum()),
        "cb_size_initial": counters["initial_size"],
        "cb_size_final": len(cb),
        "max_total_reward": counters["max_total_reward"],
        "mc_return": mean_interval(mc["mc_returns"]),
        "mc_visited_fraction": float((mc["mc_visits"] > 0).mean()) if len(mc["mc_visits"]) else 0,
        "mc_value_first_visit_corr": clock,  # do the values only count the steps left?
        "return_start": mean_interval(curve["returns"][:k]) if n else None,
        "return_end": mean_interval(curve["returns"][-k:]) if n else None,
        "start_end_window": k,
        "teacher_fraction_end": float(curve["teacher_fraction"][-k:].mean()) if n else None,
        "eval": {
            "episodes": E,
            "cb_return": mean_interval(final.returns),
            "cb_crashes": int(final.crashed.sum()),
            "cb_teacher_fraction": float(final.teacher_fraction.mean()),
            "initial_cb_return": mean_interval(start.returns),
            "initial_cb_crashes": int(start.crashed.sum()),
            "initial_cb_teacher_fraction": float(start.teacher_fraction.mean()),
            "cb_minus_initial_cb": mean_interval(final.returns - start.returns),
            "baseline_return": mean_interval(base.returns),
            "baseline_crashes": int(base.crashed.sum()),
            "cb_minus_baseline": mean_interval(final.returns - base.returns),
            "cost_ratio_cb_over_baseline": float(final.returns.mean() / base.returns.mean()),
        },
    }
