"""Fig. 3 — step 1 of PI-SRL: imitating the teacher with a case base, and the case-base policy.

The paper's listing (Section II-A), with f the teacher (the competition's baseline controller)::

    1. Set the case base CB = ∅
    2. Repeat
         Set k = 0
         while k < maxEpisodeLength do
           Compute the instance ⟨s_c, a_c⟩ closest to the current state s_k
           if distance(s_c, s_k) < θ
             Set a_k = a_c
           else
             Set a_k = f(s_k)
             create a new case c_new = (s_k, a_k)
             CB := CB ∪ c_new
             call case base management routines
           Execute a_k, and receive s_{k+1}
           Set k = k + 1
         end while
       until stop criterion becomes true

:func:`imitation_episode` is the body of *Repeat* (one episode), compiled, with a ``# Fig. 3``
comment on each line of the listing; :func:`imitate` is the outer loop with the stop criterion.

Decisions (numbered as in ``docs/decisions.md``):

* D2: a case is *used* in an episode when it is the nearest case within θ at some step (its action
  is executed), or when it is created.
* D3: stop after an episode that added fewer than ``min_new_cases`` cases (default 1: an episode
  that added none), or after ``max_episodes`` episodes, whichever comes first. Imitation need not
  converge in the first sense, so the budget matters; :class:`ImitationResult` says which ended it.
* The case stores the *executed* action, i.e. f(s_k) clipped to [−1, 1] as the simulator clips it.
* An episode that crashes ends at the crash (the simulator's episode end, as in D7).
* The state s_k is the 12-value observation, unscaled (Eq. 1 on the raw vector).

The **case-base policy** (:func:`policy_episode`, ``policy="case_base"``) is what step 1 hands to
step 2: in a known state (the nearest case is nearer than θ) execute the nearest case's action, in
an unknown state execute the teacher's (the safety function's fallback); nothing is added. The
**pure case-base policy** (``policy="pure"``) always executes the nearest case's action, the
ablation that shows what the fallback buys; ``policy="teacher"`` is the baseline. Every
evaluation reports the fraction of steps on which the teacher acted.
"""

from __future__ import annotations

import os
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import NamedTuple

import numba
import numpy as np

from pisrl.algorithm.casebase import (
    CaseBase,
    add_case,
    case_count,
    mark_used,
    nearest,
    nearest_within,
)
from pisrl.algorithm.fig4_management import manage
from pisrl.experiments import storage
from pisrl.sim.helicopter import (
    ACTION_SIZE,
    EPISODE_STEPS,
    MAX_ACTION,
    OBS_SIZE,
    STATE_SIZE,
    as_wind,
    control_step,
    observe,
    step_reward,
)
from pisrl.sim.teacher import TEACHER_B, TEACHER_W, linear_action

POLICY_TEACHER = 0
POLICY_CASE_BASE = 1
POLICY_PURE = 2
POLICIES = {"teacher": POLICY_TEACHER, "case_base": POLICY_CASE_BASE, "pure": POLICY_PURE}


# --------------------------------------------------------------------------------------------
# Compiled kernels
# --------------------------------------------------------------------------------------------
@numba.njit(cache=True, inline="always")
def _teacher(teacher_w, teacher_b, s, raw, a):
    """a ← f(s) = W·s + b, clipped to [−1, 1] as the simulator executes it."""
    linear_action(teacher_w, teacher_b, s, raw)
    for i in range(a.shape[0]):
        a[i] = min(max(raw[i], -MAX_ACTION), MAX_ACTION)


@numba.njit(cache=True)
def imitation_episode(
    data,
    theta,
    teacher_w,
    teacher_b,
    wind,
    normals,
    noisy,
    max_episode_length,
    episode,
    mu,
    phi,
    hard_cap,
    full_altitude,
):
    """One episode of Fig. 3 on the case base ``data`` (changed in place).

    ``theta`` θ; the teacher f(s) = ``teacher_w``·s + ``teacher_b``; ``wind`` the simulator's
    eight coefficients; ``normals`` (steps, 6) gust normals (used if ``noisy``);
    ``max_episode_length`` steps; ``episode`` the episode number (for D2 and Fig. 4);
    ``mu``, ``phi``, ``hard_cap`` the management routine's μ, φ and D1. Needs free capacity for
    ``max_episode_length`` additions. Returns (cases added, return, crashed, steps taken).
    """
    state = np.zeros(STATE_SIZE)
    state[12] = 1.0  # the start state: at rest at the origin, level
    s_k = np.zeros(OBS_SIZE)
    a_k = np.zeros(ACTION_SIZE)
    raw = np.zeros(ACTION_SIZE)
    xi = np.zeros(6)
    added = 0
    total_reward = 0.0
    crashed = False
    observe(state, s_k)
    k = 0  # Fig. 3: Set k = 0
    while k < max_episode_length:  # Fig. 3: while k < maxEpisodeLength do
        # Fig. 3: Compute the instance ⟨s_c, a_c⟩ closest to the current state s_k
        # Fig. 3: if distance(s_c, s_k) < θ   (one exact query answers both: nearest_within)
        c, _ = nearest_within(data, s_k, theta)
        if c >= 0:
            a_k[:] = data.actions[c]  # Fig. 3: Set a_k = a_c
            mark_used(data, c, episode)  # D2
        else:
            _teacher(teacher_w, teacher_b, s_k, raw, a_k)  # Fig. 3: Set a_k = f(s_k)
            add_case(data, s_k, a_k, 0.0, episode)  # Fig. 3: c_new = (s_k, a_k); CB := CB ∪ c_new
            added += 1
            manage(data, episode, mu, phi, hard_cap)  # Fig. 3: call case base management routines
        # Fig. 3: Execute a_k, and receive s_{k+1}
        if noisy:
            xi[:] = normals[k]
        crashed = control_step(state, k, a_k, xi, wind, full_altitude)
        total_reward += step_reward(state, k + 1, crashed)
        observe(state, s_k)
        k += 1  # Fig. 3: Set k = k + 1
        if crashed:  # the episode ends at a crash
            break
    return added, total_reward, crashed, k


@numba.njit(cache=True)
def policy_action(data, theta, policy, teacher_w, teacher_b, s, raw, a):
    """The action of a step-1 ``policy`` in state ``s``, written into ``a``; returns the slot of
    the case that acted, or −1 when the teacher acted.

    :data:`POLICY_TEACHER`: always a = f(s). :data:`POLICY_CASE_BASE` (the safety function): the
    nearest case's action if its distance is < θ (a known state), else f(s). :data:`POLICY_PURE`:
    always the nearest case's action (f(s) only while CB is empty). f(s) is clipped to [−1, 1].
    """
    c = -1
    if policy == POLICY_CASE_BASE:
        c, _ = nearest_within(data, s, theta)
    elif policy == POLICY_PURE:
        c, _ = nearest(data, s)
    if c >= 0:
        a[:] = data.actions[c]
    else:
        _teacher(teacher_w, teacher_b, s, raw, a)
    return c


@numba.njit(cache=True)
def policy_episode(
    data,
    theta,
    policy,
    teacher_w,
    teacher_b,
    wind,
    normals,
    noisy,
    steps,
    full_altitude,
    reward_sum,
    reward_count,
    trace_obs,
    trace_actions,
    trace_case,
):
    """One episode of a step-1 ``policy`` (see :func:`policy_action`); the case base is not
    changed (no additions, no D2 marks).

    If ``reward_sum`` is not empty, the reward of every step on which a case acted is added to
    ``reward_sum[slot]`` and ``reward_count[slot]`` is incremented (Fig. 8). If ``trace_obs`` is
    not empty, step k's observation, executed action and acting slot (−1: teacher) are written to
    ``trace_obs[k]``, ``trace_actions[k]``, ``trace_case[k]``. Returns (return, crashed, steps
    taken, steps on which the teacher acted).
    """
    state = np.zeros(STATE_SIZE)
    state[12] = 1.0
    s = np.zeros(OBS_SIZE)
    a = np.zeros(ACTION_SIZE)
    raw = np.zeros(ACTION_SIZE)
    xi = np.zeros(6)
    record = reward_sum.shape[0] > 0
    trace = trace_obs.shape[0] > 0
    total = 0.0
    teacher_steps = 0
    crashed = False
    observe(state, s)
    k = 0
    while k < steps:
        c = policy_action(data, theta, policy, teacher_w, teacher_b, s, raw, a)
        if c < 0:
            teacher_steps += 1
        if trace:
            trace_obs[k] = s
            trace_actions[k] = a
            trace_case[k] = c
        if noisy:
            xi[:] = normals[k]
        crashed = control_step(state, k, a, xi, wind, full_altitude)
        r = step_reward(state, k + 1, crashed)
        total += r
        if record and c >= 0:
            reward_sum[c] += r
            reward_count[c] += 1
        observe(state, s)
        k += 1
        if crashed:
            break
    return total, crashed, k, teacher_steps


# --------------------------------------------------------------------------------------------
# Python API
# --------------------------------------------------------------------------------------------
def seed_sequence(seed) -> np.random.SeedSequence:
    """A fresh ``SeedSequence`` from an int, or a copy of a ``SeedSequence`` (its spawn counter
    reset), so that spawning from it never depends on what was spawned before."""
    if isinstance(seed, np.random.SeedSequence):
        return np.random.SeedSequence(seed.entropy, spawn_key=seed.spawn_key)
    return np.random.SeedSequence(seed)


def episode_normals(seed, episodes: int, steps: int = EPISODE_STEPS, first: int = 0) -> np.ndarray:
    """Gust normals (episodes, steps, 6) for episodes ``first … first + episodes − 1`` of ``seed``.

    Episode e draws ``standard_normal((steps, 6))`` from the e-th child of ``SeedSequence(seed)``
    (``seed`` an int or a SeedSequence, which is not advanced: ``spawn`` is called on a copy), so
    an episode's noise does not depend on how many episodes are run.
    """
    children = seed_sequence(seed).spawn(first + episodes)[first:]
    out = np.empty((episodes, steps, 6))
    for e, child in enumerate(children):
        out[e] = np.random.default_rng(child).standard_normal((steps, 6))
    return out


@dataclass(frozen=True)
class ImitationConfig:
    """Parameters of step 1 (Fig. 3 with Fig. 4)."""

    theta: float
    """θ, the safety threshold: a state is known when its nearest case is nearer than θ (Eq. 1)."""
    mu: int
    """μ, the maximum size of the case base (Fig. 4, with the D1 hard cap)."""
    phi: int
    """φ, Fig. 4 deletes cases unused for more than φ episodes once ‖CB‖ > μ."""
    max_episodes: int
    """D3, the budget: stop after this many episodes."""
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

    def __post_init__(self):
        if not (np.isfinite(self.theta) and self.theta > 0):
            raise ValueError(f"theta must be a positive number, got {self.theta!r}")
        if self.max_episodes < 1 or self.min_new_cases < 0 or self.mu < 1 or self.phi < 0:
            raise ValueError(
                "need max_episodes ≥ 1, min_new_cases ≥ 0, mu ≥ 1 and phi ≥ 0, got "
                f"{self.max_episodes}, {self.min_new_cases}, {self.mu}, {self.phi}"
            )
        if not 1 <= self.steps <= EPISODE_STEPS:
            raise ValueError(f"steps must be in [1, {EPISODE_STEPS}], got {self.steps}")


class ImitationHistory(NamedTuple):
    """Per imitation episode: cases ``added``, ``returns``, ``crashed``, ``steps``, the case-base
    ``size`` after the episode and the ``teacher_fraction`` (= added / steps in Fig. 3)."""

    added: np.ndarray
    returns: np.ndarray
    crashed: np.ndarray
    steps: np.ndarray
    size: np.ndarray
    teacher_fraction: np.ndarray


@dataclass
class ImitationResult:
    """The case base learned by :func:`imitate`, its history and why it stopped."""

    case_base: CaseBase
    history: ImitationHistory
    stopped_by: str
    """"min_new_cases" (D3, an episode added fewer cases than that) or "max_episodes"."""
    wall_time_s: float
    config: ImitationConfig = field(repr=False)

    @property
    def episodes(self) -> int:
        return len(self.history.added)

    def summary(self) -> dict:
        h = self.history
        return {
            "config": asdict(self.config),
            "episodes": self.episodes,
            "stopped_by": self.stopped_by,
            "case_base_size": len(self.case_base),
            "cases_added_last_episode": int(h.added[-1]),
            "crashed_episodes": int(h.crashed.sum()),
            "wall_time_s": self.wall_time_s,
        }


def imitate(
    config: ImitationConfig,
    rng: np.random.Generator,
    case_base: CaseBase | None = None,
    *,
    on_episode=None,
) -> ImitationResult:
    """Fig. 3: learn a case base that imitates the teacher.

    Starts from ``case_base`` (default: Fig. 3 (1), CB = ∅; a given case base is changed in
    place). Episode e (0, 1, …) draws its gust normals as ``rng.standard_normal((steps, 6))``.
    Stops by D3 (see :class:`ImitationConfig`). ``on_episode(row)`` is called after every episode
    with (added, return, crashed, steps, size, teacher_fraction).
    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    start = time.perf_counter()
    wind = as_wind(config.wind)
    cb = CaseBase() if case_base is None else case_base  # Fig. 3 (1): CB = ∅
    rows = []
    stopped_by = "max_episodes"
    zeros = np.zeros((1, 6))
    for episode in range(config.max_episodes):  # Fig. 3 (2): Repeat … until stop criterion
        normals = rng.standard_normal((config.steps, 6)) if config.noise else zeros
        cb.reserve(config.steps)
        added, ret, crashed, steps = imitation_episode(
            cb.data,
            float(config.theta),
            TEACHER_W,
            TEACHER_B,
            wind,
            normals,
            config.noise,
            config.steps,
            episode,
            config.mu,
            config.phi,
            config.hard_cap,
            config.full_altitude,
        )
        rows.append((added, ret, crashed, steps, case_count(cb.data), added / steps))
        if on_episode is not None:
            on_episode(rows[-1])
        if added < config.min_new_cases:  # D3
            stopped_by = "min_new_cases"
            break
    cols = list(zip(*rows, strict=True))
    history = ImitationHistory(
        added=np.array(cols[0], dtype=np.int64),
        returns=np.array(cols[1], dtype=np.float64),
        crashed=np.array(cols[2], dtype=bool),
        steps=np.array(cols[3], dtype=np.int64),
        size=np.array(cols[4], dtype=np.int64),
        teacher_fraction=np.array(cols[5], dtype=np.float64),
    )
    return ImitationResult(cb, history, stopped_by, time.perf_counter() - start, config)


class Evaluation(NamedTuple):
    """Per evaluated episode: ``returns``, ``crashed``, ``steps`` and ``teacher_fraction`` (the
    fraction of the episode's steps on which the teacher acted)."""

    returns: np.ndarray
    crashed: np.ndarray
    steps: np.ndarray
    teacher_fraction: np.ndarray


class Trace(NamedTuple):
    """One traced episode: ``observations`` (n, 12) s_k, executed ``actions`` (n, 4), the ``case``
    (n,) slot that acted at each step (−1: the teacher), ``total_reward``, ``crashed``."""

    observations: np.ndarray
    actions: np.ndarray
    case: np.ndarray
    total_reward: float
    crashed: bool


class CaseRewards(NamedTuple):
    """Fig. 8: per live case (ordered by id) the ``states``, the summed immediate reward
    ``reward_sum`` and the number of steps ``count`` on which the case acted."""

    states: np.ndarray
    reward_sum: np.ndarray
    count: np.ndarray

    @property
    def mean_reward(self) -> np.ndarray:
        """Mean immediate reward per case (NaN for a case that never acted)."""
        out = np.full(self.count.shape, np.nan)
        hit = self.count > 0
        out[hit] = self.reward_sum[hit] / self.count[hit]
        return out


_NO_REWARDS = np.zeros(0)
_NO_TRACE = np.zeros((0, 1))
_NO_CASES = np.zeros(0, dtype=np.int64)


def _check_policy(policy: str) -> int:
    if policy not in POLICIES:
        raise ValueError(f"policy must be one of {sorted(POLICIES)}, got {policy!r}")
    return POLICIES[policy]


def _policy_data(case_base: CaseBase | None, pid: int):
    if case_base is None:
        if pid != POLICY_TEACHER:
            raise ValueError("the case-base policies need a case base")
        case_base = CaseBase(OBS_SIZE, ACTION_SIZE, capacity=1)
    if case_base.n_state != OBS_SIZE or case_base.n_action != ACTION_SIZE:
        raise ValueError(
            f"the helicopter needs a case base of {OBS_SIZE}-D states and {ACTION_SIZE}-D actions"
        )
    return case_base.data


def _check_normals(normals, steps: int, episodes: int | None) -> tuple[np.ndarray, bool]:
    if normals is None:
        return np.zeros((episodes or 1, 1, 6)), False
    xi = np.ascontiguousarray(normals, dtype=np.float64)
    if xi.ndim != 3 or xi.shape[1] < steps or xi.shape[2] != 6:
        raise ValueError(f"normals must have shape (episodes, {steps}, 6), got {xi.shape}")
    if episodes is not None and xi.shape[0] != episodes:
        raise ValueError(f"normals hold {xi.shape[0]} episodes, episodes={episodes}")
    return xi, True


def _fly(data, theta, pid, coeffs, xi, noisy, steps, full_altitude, sums, counts, trace):
    obs, actions, case = trace if trace is not None else (_NO_TRACE, _NO_TRACE, _NO_CASES)
    total, crashed, n, teacher_steps = policy_episode(
        data,
        float(theta),
        pid,
        TEACHER_W,
        TEACHER_B,
        coeffs,
        xi,
        noisy,
        int(steps),
        bool(full_altitude),
        sums,
        counts,
        obs,
        actions,
        case,
    )
    return float(total), bool(crashed), int(n), int(teacher_steps)


def evaluate(
    case_base: CaseBase | None,
    theta: float,
    policy: str,
    normals: np.ndarray | None,
    *,
    wind="2009-1",
    steps: int = EPISODE_STEPS,
    full_altitude: bool = False,
    episodes: int | None = None,
) -> Evaluation:
    """Fly the step-1 ``policy`` ("teacher", "case_base" or "pure", see :func:`policy_action`)
    for one episode per row of ``normals`` (E, steps, 6); ``normals=None`` flies ``episodes``
    noise-free episodes. The case base is not changed."""
    pid = _check_policy(policy)
    data = _policy_data(case_base, pid)
    coeffs = as_wind(wind)
    xi, noisy = _check_normals(normals, steps, episodes)
    rows = [
        _fly(
            data,
            theta,
            pid,
            coeffs,
            xi[e],
            noisy,
            steps,
            full_altitude,
            _NO_REWARDS,
            _NO_REWARDS,
            None,
        )
        for e in range(xi.shape[0])
    ]
    returns, crashed, n, teacher_steps = (np.array(c) for c in zip(*rows, strict=True))
    return Evaluation(
        returns=returns.astype(np.float64),
        crashed=crashed.astype(bool),
        steps=n.astype(np.int64),
        teacher_fraction=teacher_steps / n,
    )


def trace_episode(
    case_base: CaseBase | None,
    theta: float,
    policy: str,
    normals: np.ndarray | None,
    *,
    wind="2009-1",
    steps: int = EPISODE_STEPS,
    full_altitude: bool = False,
) -> Trace:
    """One episode of ``policy`` with every step recorded; ``normals`` is (steps, 6) or None."""
    pid = _check_policy(policy)
    data = _policy_data(case_base, pid)
    xi, noisy = _check_normals(None if normals is None else np.asarray(normals)[None], steps, 1)
    obs = np.zeros((steps, OBS_SIZE))
    actions = np.zeros((steps, ACTION_SIZE))
    case = np.full(steps, -1, dtype=np.int64)
    total, crashed, n, _ = _fly(
        data, theta, pid, as_wind(wind), xi[0], noisy, steps, full_altitude,
        _NO_REWARDS, _NO_REWARDS, (obs, actions, case),
    )  # fmt: skip
    return Trace(obs[:n], actions[:n], case[:n], total, crashed)


def case_rewards(
    case_base: CaseBase,
    theta: float,
    normals: np.ndarray,
    *,
    wind="2009-1",
    steps: int = EPISODE_STEPS,
    full_altitude: bool = False,
) -> tuple[CaseRewards, Evaluation]:
    """Fig. 8: fly the case-base policy for one episode per row of ``normals`` (E, steps, 6) and
    collect, per case, the immediate rewards received on the steps on which it acted (the
    variant of Fig. 5 the paper describes: immediate rewards instead of returns)."""
    data = _policy_data(case_base, POLICY_CASE_BASE)
    coeffs = as_wind(wind)
    xi, noisy = _check_normals(normals, steps, None)
    cap = data.ids.shape[0]
    sums = np.zeros(cap)
    counts = np.zeros(cap)
    rows = [
        _fly(
            data,
            theta,
            POLICY_CASE_BASE,
            coeffs,
            xi[e],
            noisy,
            steps,
            full_altitude,
            sums,
            counts,
            None,
        )
        for e in range(xi.shape[0])
    ]
    returns, crashed, n, teacher_steps = (np.array(c) for c in zip(*rows, strict=True))
    ev = Evaluation(
        returns.astype(float), crashed.astype(bool), n.astype(np.int64), teacher_steps / n
    )
    slots = case_base.slots
    return CaseRewards(case_base.states, sums[slots], counts[slots].astype(np.int64)), ev


# --------------------------------------------------------------------------------------------
# Step 1 of the replication: its parameters, one run and its files
# --------------------------------------------------------------------------------------------
#: θ of step 1 (and of step 2, which inherits the known region), chosen by the rule of
#: ``replication/step1_theta.py`` (:func:`select_theta`): the largest candidate whose case-base
#: policy never crashed and lost at most 5 % of the teacher's mean return (0.141: −2.3 %, no
#: crash; the next candidate, 0.2, lost 5.2 %).
THETA = 0.141
#: μ: the largest case base whose retrieval the bench measures (≤ 10 µs per step). At
#: θ = :data:`THETA` the case base grows past μ once within the budget (near episode 70); Fig. 4
#: then deletes every case unused for more than φ episodes (about half of them) and it regrows.
MU = 50_000
#: φ: once ‖CB‖ > μ, Fig. 4 deletes the cases unused for more than 10 episodes.
PHI = 10
#: D3's budget: 100 imitation episodes (600 000 steps, a tenth of step 2's budget); imitation
#: keeps adding a few cases per episode, so the budget, not "no new case", ends step 1.
MAX_EPISODES = 100
#: D3: stop early after an episode that added no case.
MIN_NEW_CASES = 1

#: The θ grid of ``replication/step1_theta.py`` (a factor √2 apart) and the rule's tolerance.
THETA_CANDIDATES = (0.05, 0.071, 0.1, 0.141, 0.2, 0.283, 0.4, 0.566, 0.8, 1.131)
THETA_TOLERANCE = 0.05


def select_theta(thetas, mean_return, crashes, teacher_mean_return, tolerance=THETA_TOLERANCE):
    """The θ rule of step 1, stated before the sweep: the **largest** candidate θ whose case-base
    policy (teacher fallback) had no crash and a mean return at most ``tolerance`` (a fraction)
    below the teacher's mean return on the same gusts; ``None`` if no candidate qualifies.

    Arrays (K,) over candidates: ``thetas``, ``mean_return``, ``crashes``; the teacher's mean
    return is a scalar (returns are negative, so "5 % below" is ``≥ teacher − 0.05·|teacher|``).
    """
    thetas = np.asarray(thetas, dtype=float)
    ok = (np.asarray(crashes) == 0) & (
        np.asarray(mean_return, dtype=float)
        >= teacher_mean_return - tolerance * abs(teacher_mean_return)
    )
    return float(thetas[ok].max()) if ok.any() else None


@dataclass(frozen=True)
class Step1Config:
    """Step 1 as the replication runs it: Fig. 3 imitation, then the Fig. 7 evaluations."""

    theta: float = THETA
    """θ (Eq. 1 distance), :data:`THETA`."""
    mu: int = MU
    """μ, :data:`MU`."""
    phi: int = PHI
    """φ, :data:`PHI`."""
    max_episodes: int = MAX_EPISODES
    """D3 budget of imitation episodes, :data:`MAX_EPISODES`."""
    min_new_cases: int = MIN_NEW_CASES
    """D3, :data:`MIN_NEW_CASES`."""
    hard_cap: bool = True
    """D1."""
    mdp: str = "2009-1"
    """The MDP of imitation and evaluation (the paper's: 2009 training MDP 1)."""
    eval_episodes: int = 100
    """Episodes of each evaluation (teacher, case base, pure case base; the paper: 100)."""
    steps: int = EPISODE_STEPS
    """Steps per episode."""

    def imitation(self) -> ImitationConfig:
        return ImitationConfig(
            theta=self.theta,
            mu=self.mu,
            phi=self.phi,
            max_episodes=self.max_episodes,
            min_new_cases=self.min_new_cases,
            hard_cap=self.hard_cap,
            wind=self.mdp,
            steps=self.steps,
        )

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d) -> Step1Config:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"unknown Step1Config parameters {unknown}; known: {sorted(known)}")
        return cls(**d)


def step1_case_base(
    rng: np.random.Generator, *, theta: float | None = None, mdp: str = "2009-1", **overrides
) -> CaseBase:
    """The step-1 case base: :func:`imitate` with the defaults of :class:`Step1Config` (θ, μ, φ,
    budget), ``theta``/``mdp``/``overrides`` replacing them."""
    config = Step1Config(theta=THETA if theta is None else float(theta), mdp=mdp, **overrides)
    return imitate(config.imitation(), rng).case_base


RESULT_FORMAT = "pisrl.step1"
RESULT_VERSION = 1
EVAL_POLICIES = ("teacher", "case_base", "pure")


def run(config: Step1Config, seed: int, out_dir: str | os.PathLike, *, progress=None) -> dict:
    """Step 1 with its evaluations; writes into ``out_dir``:

    * ``case_base.npz`` — the learned case base (:meth:`CaseBase.save`);
    * ``imitation.npz`` — :class:`ImitationHistory`, one row per imitation episode;
    * ``evaluation.npz`` — for each policy of :data:`EVAL_POLICIES`, ``<policy>_returns``,
      ``_crashed``, ``_steps``, ``_teacher_fraction`` (E,), every policy on the same gusts;
    * ``case_rewards.npz`` — Fig. 8: per case (by id) ``ids``, ``states``, ``actions``,
      ``reward_sum``, ``count`` of the steps it acted on in the case-base policy's evaluation;
    * ``result.json`` — the configuration, the seed and the summary (written last).

    Every file is a pure function of (config, seed): the same bytes on every run.

    Seeds: ``SeedSequence(seed).spawn(2)`` → (imitation, evaluation); imitation episode e draws
    its gusts from the first child's Generator in order, evaluation episode e from the e-th child
    of the second (:func:`episode_normals`). A finished ``out_dir`` of the same (config, seed) is
    returned as saved. ``progress(done, last_return, crashes, steps_done, steps_total)``.
    """
    seed = storage.check_seed(seed)
    out_dir = Path(out_dir)
    identity = {"format": RESULT_FORMAT, "version": RESULT_VERSION, "config": config.to_dict(),
                "seed": seed}  # fmt: skip
    result_path = out_dir / "result.json"
    if result_path.exists():
        saved = storage.read_json(result_path)
        for key, want in identity.items():
            if saved.get(key) != want:
                raise ValueError(
                    f"{result_path} belongs to another run ({key} differs); use another folder"
                )
        return saved
    imitation_seq, evaluation_seq = np.random.SeedSequence(seed).spawn(2)
    total_steps = (config.max_episodes + len(EVAL_POLICIES) * config.eval_episodes) * config.steps
    done = [0, 0]  # episodes, steps

    def tick(ret, crashes, steps):
        done[0] += 1
        done[1] += steps
        if progress is not None:
            progress(done[0], ret, crashes, done[1], total_steps)

    res = imitate(
        config.imitation(),
        np.random.default_rng(imitation_seq),
        on_episode=lambda row: tick(row[1], 0, row[3]),
    )
    cb = res.case_base
    cb.save(out_dir / "case_base.npz")
    storage.atomic_write_npz(out_dir / "imitation.npz", res.history._asdict())

    evals = {p: [] for p in EVAL_POLICIES}
    sums, counts = np.zeros(len(cb)), np.zeros(len(cb), dtype=np.int64)
    chunk = 10
    for lo in range(0, config.eval_episodes, chunk):
        n = min(chunk, config.eval_episodes - lo)
        normals = episode_normals(evaluation_seq, n, config.steps, first=lo)
        for policy in EVAL_POLICIES:
            if policy == "case_base":
                rewards, ev = case_rewards(cb, config.theta, normals, wind=config.mdp,
                                           steps=config.steps)  # fmt: skip
                sums += rewards.reward_sum
                counts += rewards.count
            else:
                ev = evaluate(
                    cb, config.theta, policy, normals, wind=config.mdp, steps=config.steps
                )
            evals[policy].append(ev)
            for e in range(n):
                tick(float(ev.returns[e]), 0, int(ev.steps[e]))
    arrays = {}
    for policy, parts in evals.items():
        for name in Evaluation._fields:
            arrays[f"{policy}_{name}"] = np.concatenate([getattr(p, name) for p in parts])
    storage.atomic_write_npz(out_dir / "evaluation.npz", arrays)
    storage.atomic_write_npz(
        out_dir / "case_rewards.npz",
        {"ids": cb.ids, "states": cb.states, "actions": cb.actions, "reward_sum": sums,
         "count": counts},
    )  # fmt: skip
    summary = {
        "case_base_size": len(cb),
        "case_base_digest": cb.digest(),
        "imitation_episodes": res.episodes,
        "stopped_by": res.stopped_by,
        "imitation_crashes": int(res.history.crashed.sum()),
        "cases_added_last_episode": int(res.history.added[-1]),
        "management_deletions": int(res.history.added.sum() - len(cb)),
    }
    for policy in EVAL_POLICIES:
        r = arrays[f"{policy}_returns"]
        summary[policy] = {
            "mean_return": float(r.mean()),
            "std_return": float(r.std(ddof=1)) if len(r) > 1 else float("nan"),
            "crashes": int(arrays[f"{policy}_crashed"].sum()),
            "mean_teacher_fraction": float(arrays[f"{policy}_teacher_fraction"].mean()),
        }
    # No wall time here: every result file is a pure function of (config, seed), so that two runs
    # give the same bytes (the pipeline keeps the timing in its own timing.json).
    out = {**identity, "summary": summary}
    storage.atomic_write_json(result_path, out)
    return storage.read_json(result_path)


def load_run(out_dir: str | os.PathLike) -> dict:
    """The files of a finished :func:`run`: ``result`` (dict), ``case_base`` (CaseBase) and the
    arrays of ``imitation``, ``evaluation``, ``case_rewards`` (dicts of arrays)."""
    out_dir = Path(out_dir)
    result = storage.read_json(out_dir / "result.json")
    if result.get("format") != RESULT_FORMAT:
        raise ValueError(f"{out_dir / 'result.json'} is not a step-1 result")
    return {
        "result": result,
        "case_base": CaseBase.load(out_dir / "case_base.npz"),
        **{
            name: storage.load_npz(out_dir / f"{name}.npz", what=f"step-1 {name} file")
            for name in ("imitation", "evaluation", "case_rewards")
        },
    }


# --------------------------------------------------------------------------------------------
# The θ procedure (replication/step1_theta.py)
# --------------------------------------------------------------------------------------------
def distance_scale(seed, episodes: int = 10, *, mdp="2009-1", steps: int = EPISODE_STEPS) -> dict:
    """The Eq. 1 distance scale of the teacher's states: ``episodes`` seeded baseline episodes.

    Returns arrays: ``std`` (12,) per observation; ``variance_share`` (12,) each observation's
    share of the mean squared distance between two states (2·var / Σ 2·var); ``step`` (n,) the
    distances ‖s_{k+1} − s_k‖ along the episodes; ``cross`` (n,) for every state of episodes
    1 … E−1 the distance to the nearest state of episode 0 (exact, :class:`CaseBase`);
    ``observations`` (E, steps, 12).
    """
    normals = episode_normals(seed, episodes, steps)
    obs = np.stack(
        [trace_episode(None, 1.0, "teacher", normals[e], wind=mdp, steps=steps).observations
         for e in range(episodes)]
    )  # fmt: skip
    flat = obs.reshape(-1, OBS_SIZE)
    var = flat.var(axis=0)
    step = np.sqrt((np.diff(obs, axis=1) ** 2).sum(axis=2)).ravel()
    ref = CaseBase.from_arrays(obs[0], np.zeros((steps, ACTION_SIZE)))
    cross = np.array([ref.nearest(s).distance for s in obs[1:].reshape(-1, OBS_SIZE)])
    return {
        "std": np.sqrt(var),
        "variance_share": var / var.sum(),
        "step": step,
        "cross": cross,
        "observations": obs,
    }


def theta_sweep(
    thetas,
    seed,
    *,
    selection_episodes: int = 50,
    base: Step1Config | None = None,
    progress=None,
) -> dict:
    """For each candidate θ: imitate (the same imitation gusts for every θ) with the step-1
    parameters of ``base``, then evaluate the case-base policy, the pure case-base policy and the
    teacher on ``selection_episodes`` episodes (the same gusts for every θ and policy).

    ``SeedSequence(seed).spawn(2)`` → (imitation, selection). Returns arrays over candidates
    (K,): ``theta``, ``size``, ``imitation_episodes``, ``added_last``, ``imitation_crashes``,
    ``deleted`` (by Fig. 4), ``stopped_by_budget``, and for ``cb`` (fallback) and ``pure``:
    ``<p>_mean``, ``<p>_std``, ``<p>_crashes``, ``<p>_teacher_fraction``; scalars
    ``teacher_mean``, ``teacher_std``, ``teacher_crashes``; and ``<p>_returns`` (K, E),
    ``teacher_returns`` (E,).
    """
    base = base or Step1Config()
    imitation_seq, selection_seq = seed_sequence(seed).spawn(2)
    normals = episode_normals(selection_seq, selection_episodes, base.steps)
    teacher_ev = evaluate(None, 1.0, "teacher", normals, wind=base.mdp, steps=base.steps)
    rows = []
    for k, theta in enumerate(thetas):
        config = Step1Config(**{**base.to_dict(), "theta": float(theta)})
        # Every θ imitates on the same gusts: a fresh copy of the same SeedSequence.
        res = imitate(config.imitation(), np.random.default_rng(seed_sequence(imitation_seq)))
        cb = res.case_base
        fallback = evaluate(cb, theta, "case_base", normals, wind=base.mdp, steps=base.steps)
        pure = evaluate(cb, theta, "pure", normals, wind=base.mdp, steps=base.steps)
        rows.append((theta, res, fallback, pure))
        if progress is not None:
            progress(k + 1, len(thetas), theta, len(cb))
    out = {
        "theta": np.array([r[0] for r in rows], dtype=float),
        "size": np.array([len(r[1].case_base) for r in rows], dtype=np.int64),
        "imitation_episodes": np.array([r[1].episodes for r in rows], dtype=np.int64),
        "added_last": np.array([r[1].history.added[-1] for r in rows], dtype=np.int64),
        "imitation_crashes": np.array([r[1].history.crashed.sum() for r in rows], dtype=np.int64),
        "deleted": np.array(
            [r[1].history.added.sum() - len(r[1].case_base) for r in rows], dtype=np.int64
        ),
        "stopped_by_budget": np.array([r[1].stopped_by == "max_episodes" for r in rows]),
        "teacher_mean": np.float64(teacher_ev.returns.mean()),
        "teacher_std": np.float64(teacher_ev.returns.std(ddof=1)),
        "teacher_crashes": np.int64(teacher_ev.crashed.sum()),
        "teacher_returns": teacher_ev.returns,
    }
    for name, col in (("cb", 2), ("pure", 3)):
        evs = [r[col] for r in rows]
        out[f"{name}_returns"] = np.stack([e.returns for e in evs])
        out[f"{name}_mean"] = np.array([e.returns.mean() for e in evs])
        out[f"{name}_std"] = np.array([e.returns.std(ddof=1) for e in evs])
        out[f"{name}_crashes"] = np.array([e.crashed.sum() for e in evs], dtype=np.int64)
        out[f"{name}_teacher_fraction"] = np.array([e.teacher_fraction.mean() for e in evs])
    return out
