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
* D19 (the journal version, ``management="lfu"``): the management routine is the journal's
  least-frequently-used removal down to η (:func:`pisrl.algorithm.fig4_management.manage_lfu`),
  run once after each episode, as the journal's step 1 does; the in-loop call of the listing then
  does nothing (μ is unbounded). The case base counts uses (D18) from the first episode.

The **case-base policy** (:func:`policy_action`, ``policy="case_base"``) is what step 1 hands to
step 2: in a known state (the nearest case is nearer than θ) execute the nearest case's action, in
an unknown state execute the teacher's (the safety function's fallback); nothing is added. The
**pure case-base policy** (``policy="pure"``) always executes the nearest case's action, the
ablation that shows what the fallback buys; ``policy="teacher"`` is the baseline.
:func:`policy_episode` flies one of them; the harness's evaluations
(:mod:`pisrl.experiments.evaluation`) and step 1's run (:mod:`pisrl.experiments.step1`) call it.

Imports: the case base, the safety function, Fig. 4's routines and the parameters
(:mod:`pisrl.algorithm.config`) of its own package, :mod:`pisrl.sim`, :mod:`pisrl.portable`;
never the harness.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from typing import NamedTuple

import numba
import numpy as np

from pisrl import portable
from pisrl.algorithm.casebase import (
    CaseBase,
    add_case,
    case_count,
    check_helicopter_case_base,
    mark_used,
    settle_index,
)
from pisrl.algorithm.config import ImitationConfig
from pisrl.algorithm.config import check_imitation_fields as check_imitation_fields
from pisrl.algorithm.config import check_management as check_management
from pisrl.algorithm.fig4_management import NO_LIMIT, manage, manage_lfu
from pisrl.algorithm.safety import NO_NOISE, clip_action, safety_step
from pisrl.sim.helicopter import (
    ACTION_SIZE,
    OBS_SIZE,
    STATE_SIZE,
    as_wind,
    cached_wind_table,
    control_step,
    control_step_table,
    observe,
    start_episode,
    step_reward,
)
from pisrl.sim.teacher import teacher_action

POLICY_TEACHER = 0
POLICY_CASE_BASE = 1
POLICY_PURE = 2
POLICIES = {"teacher": POLICY_TEACHER, "case_base": POLICY_CASE_BASE, "pure": POLICY_PURE}


# --------------------------------------------------------------------------------------------
# Compiled kernels
# --------------------------------------------------------------------------------------------
@numba.njit(cache=True, inline="always")
def _fly(state, k, a, xi, normals, noisy, wind, table, full_altitude):
    """Execute action ``a`` at step ``k`` (the gusts of ``normals[k]`` when ``noisy``), in the
    wind of ``table`` when there is one, else of the coefficients ``wind``; whether it crashed."""
    if noisy:
        xi[:] = normals[k]
    if table is None:
        return control_step(state, k, a, xi, wind, full_altitude)
    return control_step_table(state, k, a, xi, table, full_altitude)


@numba.njit(cache=True)
def imitation_episode(
    data,
    theta,
    wind,
    normals,
    noisy,
    max_episode_length,
    episode,
    mu,
    phi,
    hard_cap,
    full_altitude,
    table=None,
):
    """One episode of Fig. 3 on the case base ``data`` (changed in place).

    ``theta`` θ; ``wind`` the simulator's eight coefficients; ``normals`` (steps, 6) gust normals
    (used if ``noisy``); ``max_episode_length`` steps; ``episode`` the episode number (for D2 and
    Fig. 4); ``mu``, ``phi``, ``hard_cap`` the management routine's μ, φ and D1; ``table`` the
    wind's :func:`~pisrl.sim.helicopter.cached_wind_table` (the same numbers without the sines),
    or None. Needs free capacity for ``max_episode_length`` additions. Returns (cases added,
    return, crashed, steps taken).
    """
    state = np.zeros(STATE_SIZE)
    s_k = np.zeros(OBS_SIZE)
    start_episode(state, s_k)
    a_k = np.zeros(ACTION_SIZE)
    xi = np.zeros(6)
    added = 0
    total_reward = 0.0
    crashed = False
    k = 0  # Fig. 3: Set k = 0
    while k < max_episode_length:  # Fig. 3: while k < maxEpisodeLength do
        # Fig. 3: Compute the instance ⟨s_c, a_c⟩ closest to the current state s_k
        # Fig. 3: if distance(s_c, s_k) < θ: Set a_k = a_c, else Set a_k = f(s_k)
        c, _ = safety_step(data, s_k, theta, True, NO_NOISE, NO_NOISE, a_k)
        if c >= 0:
            mark_used(data, c, episode)  # D2
        else:
            clip_action(a_k)  # the case stores the executed action
            add_case(data, s_k, a_k, 0.0, episode)  # Fig. 3: c_new = (s_k, a_k); CB := CB ∪ c_new
            added += 1
            manage(data, episode, mu, phi, hard_cap)  # Fig. 3: call case base management routines
        # Fig. 3: Execute a_k, and receive s_{k+1}
        crashed = _fly(state, k, a_k, xi, normals, noisy, wind, table, full_altitude)
        total_reward += step_reward(state, k + 1, crashed)
        observe(state, s_k)
        k += 1  # Fig. 3: Set k = k + 1
        if crashed:  # the episode ends at a crash
            break
    return added, total_reward, crashed, k


@numba.njit(cache=True)
def policy_action(data, theta, policy, s, a):
    """The action of a step-1 ``policy`` in state ``s``, written into ``a``; returns the slot of
    the case that acted, or −1 when the teacher acted.

    :data:`POLICY_TEACHER`: always a = f(s). :data:`POLICY_CASE_BASE` (the safety function): the
    nearest case's action if its distance is < θ (a known state), else f(s). :data:`POLICY_PURE`:
    always the nearest case's action (f(s) only while CB is empty). f(s) is clipped to [−1, 1].
    """
    c = -1
    if policy == POLICY_TEACHER:
        teacher_action(s, a)
    else:
        c, _ = safety_step(data, s, theta, policy == POLICY_CASE_BASE, NO_NOISE, NO_NOISE, a)
    if c < 0:
        clip_action(a)
    return c


@numba.njit(cache=True)
def policy_episode(
    data,
    theta,
    policy,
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
    table=None,
):
    """One episode of a step-1 ``policy`` (see :func:`policy_action`); the case base is not
    changed (no additions, no D2 marks).

    If ``reward_sum`` is not empty, the reward of every step on which a case acted is added to
    ``reward_sum[slot]`` and ``reward_count[slot]`` is incremented (Fig. 8). If ``trace_obs`` is
    not empty, step k's observation, executed action and acting slot (−1: teacher) are written to
    ``trace_obs[k]``, ``trace_actions[k]``, ``trace_case[k]``. ``table``: as in
    :func:`imitation_episode`. Returns (return, crashed, steps taken, steps on which the teacher
    acted).
    """
    settle_index(data)  # the index after the last additions (the same answers, found faster)
    state = np.zeros(STATE_SIZE)
    s = np.zeros(OBS_SIZE)
    start_episode(state, s)
    a = np.zeros(ACTION_SIZE)
    xi = np.zeros(6)
    record = reward_sum.shape[0] > 0
    trace = trace_obs.shape[0] > 0
    total = 0.0
    teacher_steps = 0
    crashed = False
    k = 0
    while k < steps:
        c = policy_action(data, theta, policy, s, a)
        if c < 0:
            teacher_steps += 1
        if trace:
            trace_obs[k] = s
            trace_actions[k] = a
            trace_case[k] = c
        crashed = _fly(state, k, a, xi, normals, noisy, wind, table, full_altitude)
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
    place). Episode e (0, 1, …) draws its gust normals as
    ``portable.standard_normal(rng, (steps, 6))``.
    Stops by D3 (see :class:`ImitationConfig`). ``on_episode(row)`` is called after every episode
    with (added, return, crashed, steps, size, teacher_fraction). With ``management="lfu"`` the
    case base counts uses (D18; switched on for a given case base that does not) and D19 runs
    after every episode.
    """
    if not isinstance(config, ImitationConfig):
        raise TypeError(f"config must be an ImitationConfig, got {type(config).__name__}")
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    if case_base is not None:
        check_helicopter_case_base(case_base)
    if on_episode is not None and not callable(on_episode):
        raise TypeError(f"on_episode must be None or a callable, got {on_episode!r}")
    start = time.perf_counter()
    wind = as_wind(config.wind)
    table = cached_wind_table(wind, config.steps)
    cb = CaseBase() if case_base is None else case_base  # Fig. 3 (1): CB = ∅
    lfu = config.management == "lfu"
    if lfu:
        cb.track_uses = True  # D18 (a case base that already counts keeps its counts)
    mu = NO_LIMIT if lfu else config.mu  # D19: no management inside the episode
    rows = []
    stopped_by = "max_episodes"
    zeros = np.zeros((1, 6))
    for episode in range(config.max_episodes):  # Fig. 3 (2): Repeat … until stop criterion
        normals = portable.standard_normal(rng, (config.steps, 6)) if config.noise else zeros
        cb.reserve(config.steps)
        added, ret, crashed, steps = imitation_episode(
            cb.data,
            float(config.theta),
            wind,
            normals,
            config.noise,
            config.steps,
            episode,
            mu,
            config.phi,
            config.hard_cap,
            config.full_altitude,
            table,
        )
        if lfu:  # D19: least-frequently-used removal down to η, after the episode
            manage_lfu(cb.data, config.eta)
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
