"""Fig. 5 — first-visit Monte Carlo values of the cases (the start of step 2 of PI-SRL).

The listing (paper, Fig. 5)::

    1. Given the case base CB
    2. Initialize, for each cᵢ ∈ CB: vᵢ ← arbitrary; π(s) ← a of cᵢ = ⟨s, a, v⟩; Returns(s) ← []
    3. while k < maxNumberEpisodes
           Generate an episode using π
           for each s appearing in the episode with ⟨s, a, v⟩ ∈ CB
               R ← return following the first occurrence of s
               append R to Returns(s);  v ← average(Returns(s))
    4. Return CB

The policy π is the case base's own (``docs/figures/fig05.md``): in a *known* state (the
nearest case is nearer than θ, Eq. 1) the nearest case's action, without noise; in an *unknown*
state the teacher f(s); nothing is added. A case *appears* in an episode when it is the nearest
case within θ at some step; its first such step is its first visit (D2 marks it used). The return
is the undiscounted sum of the rewards from that step to the end of the episode, the terminal
reward included (the task is undiscounted), or the γ_MC-discounted sum when ``gamma_mc < 1``.
Cases never visited get V = 0 and are reported (``visits == 0``): the listing's "vᵢ ← arbitrary",
read as 0. D32 (``unvisited="lowest"``) gives them the lowest value of the visited cases instead.

Decisions (numbered in ``docs/decisions.md``):

* D2 — a case visited in an MC episode is marked used in that episode (``mark=True``); the
  evaluation of a finished case base uses ``mark=False`` and changes nothing.
* D12 — the Monte Carlo episodes are episodes of step 2: they are numbered after the last episode
  of step 1 and their simulator steps count against step 2's budget (``improvement``).
* D32 — the V of a never-visited case: 0 (``unvisited="zero"``, the default) or the lowest V of
  the visited ones (``"lowest"``). Returns are about −8·10⁴, so a V of 0 is better than any case
  can earn: Fig. 6 (d)'s δ is then negative for ever and the case is never replaced.

:func:`cb_policy_episode` flies the same greedy policy as
:func:`pisrl.algorithm.fig3_imitation.policy_episode` (``policy="case_base"``) with Fig. 5's visit
bookkeeping added; ``tests/test_montecarlo.py`` proves that both give the same returns. Evaluations
of a case base use :func:`pisrl.experiments.evaluation.evaluate`.

Imports: the case base (with its θ-cell lists), the safety function, :mod:`pisrl.sim`,
:mod:`pisrl.portable`, :mod:`pisrl.validation`; never the harness.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np

from pisrl import portable, validation
from pisrl.algorithm import casebase_cells as cells
from pisrl.algorithm.casebase import CaseBase, check_helicopter_case_base, mark_used, settle_index
from pisrl.algorithm.safety import NO_NOISE, safety_step
from pisrl.sim import helicopter
from pisrl.sim.helicopter import EPISODE_STEPS


@numba.njit(cache=True)
def cb_policy_episode(
    data, theta, wind, gusts, full_altitude, episode, mark, first_step, visited, rewards, table=None
):
    """One episode of the case base's greedy policy π (Fig. 5's "generate an episode using π").

    ``data`` a :class:`~pisrl.algorithm.casebase.CaseBaseData`; ``gusts`` (n, 6) standard normals,
    one row per control step (n ≤ 6000 is the episode length); ``episode`` the episode number for D2
    when ``mark``. Outputs: ``first_step`` (C,) int64 — must hold −1 for every slot on entry; the
    first step at which each slot was the nearest case within θ is written there — ``visited`` (n,)
    int64, the visited slots in order of first visit, ``rewards`` (n,) the reward of each step.
    ``table``: the wind's :func:`~pisrl.sim.helicopter.cached_wind_table` (the same numbers
    without the sines), or None. Returns ``(steps, crashed, n_visited, teacher_steps)``.
    """
    settle_index(data)  # the index after the last additions (the same answers, found faster)
    state = np.zeros(helicopter.STATE_SIZE)
    obs = np.zeros(helicopter.OBS_SIZE)
    helicopter.start_episode(state, obs)
    action = np.zeros(helicopter.ACTION_SIZE)
    n_visited = 0
    teacher_steps = 0
    n = gusts.shape[0]
    for k in range(n):
        # the safety function: known, the case's action (no noise); unknown, the teacher
        slot, _ = safety_step(data, obs, theta, True, NO_NOISE, NO_NOISE, action)
        if slot >= 0:
            if first_step[slot] < 0:
                first_step[slot] = k
                visited[n_visited] = slot
                n_visited += 1
            if mark:
                mark_used(data, slot, episode)  # D2
        else:
            teacher_steps += 1
        xi = gusts[k]
        if table is None:
            crashed = helicopter.control_step(state, k, action, xi, wind, full_altitude)
        else:
            crashed = helicopter.control_step_table(state, k, action, xi, table, full_altitude)
        rewards[k] = helicopter.step_reward(state, k + 1, crashed)
        helicopter.observe(state, obs)
        if crashed:
            return k + 1, True, n_visited, teacher_steps
    return n, False, n_visited, teacher_steps


@numba.njit(cache=True)
def accumulate_first_visit_returns(
    rewards, steps, gamma_mc, first_step, visited, n_visited, returns_sum, returns_count, go
):
    """Fig. 5, step 3: append to Returns(c) the return following c's first occurrence.

    ``go`` (≥ steps,) scratch for the returns-to-go G_k = r_k + γ_MC·G_{k+1}. ``first_step`` of
    the visited slots is reset to −1 for the next episode.
    """
    acc = 0.0
    for k in range(steps - 1, -1, -1):
        acc = rewards[k] + gamma_mc * acc
        go[k] = acc
    for j in range(n_visited):
        slot = visited[j]
        returns_sum[slot] += go[first_step[slot]]
        returns_count[slot] += 1
        first_step[slot] = -1


#: D32: the V of a never-visited case — 0, or the lowest V of the visited cases.
UNVISITED = ("zero", "lowest")


class MonteCarloResult(NamedTuple):
    """What Fig. 5 measured (arrays over the live cases ordered by id, episodes in order).

    ``ids`` (n,), ``values`` (n,) V(c) = mean(Returns(c)) (0 if never visited), ``visits`` (n,)
    the number of episodes in which c appeared, ``first_visit_mean`` (n,) the mean step of its
    first visit (NaN if never visited — the "clock" diagnostic of step 2), ``returns`` (E,),
    ``steps`` (E,), ``crashed`` (E,), ``teacher_fraction`` (E,) per episode.
    """

    ids: np.ndarray
    values: np.ndarray
    visits: np.ndarray
    first_visit_mean: np.ndarray
    returns: np.ndarray
    steps: np.ndarray
    crashed: np.ndarray
    teacher_fraction: np.ndarray

    @property
    def best_return(self) -> float:
        return float(self.returns.max())

    @property
    def mean_return(self) -> float:
        return float(self.returns.mean())


def monte_carlo_values(
    case_base: CaseBase,
    *,
    theta: float,
    episodes: int,
    rng: np.random.Generator,
    wind="2009-1",
    gamma_mc: float = 1.0,
    first_episode: int = 0,
    full_altitude: bool = False,
    unvisited: str = "zero",
) -> MonteCarloResult:
    """Fig. 5: set every case's V to its first-visit Monte Carlo value, in place.

    ``episodes`` episodes of the case base's policy (θ the safety threshold), numbered
    ``first_episode, first_episode + 1, …`` for D2; gusts
    ``portable.standard_normal(rng, (6000, 6))`` per episode, drawn in episode order.
    ``gamma_mc`` = 1 is the paper's undiscounted return. ``unvisited``: the V of a case no
    episode visited, ``"zero"`` or ``"lowest"`` (D32).
    """
    check_helicopter_case_base(case_base)
    theta = validation.real(theta, "theta", 0.0, lo_open=True)
    episodes = validation.integer(episodes, "episodes", 1)
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    gamma_mc = validation.real(gamma_mc, "gamma_mc", 0.0, 1.0, lo_open=True)
    first_episode = validation.integer(first_episode, "first_episode")
    full_altitude = validation.boolean(full_altitude, "full_altitude")
    if unvisited not in UNVISITED:
        raise ValueError(f"unvisited must be one of {UNVISITED}, got {unvisited!r}")
    coeffs = helicopter.as_wind(wind)
    table = helicopter.cached_wind_table(coeffs)
    # The episodes mark cases used and the values are set after them: the cases stay the same,
    # so the θ-cell lists answer the queries when the episodes pay for building them.
    build = episodes * EPISODE_STEPS >= cells.BUILD_STEPS_PER_CASE * len(case_base)
    data = case_base.fast_data(theta, build=build)
    cap = data.ids.shape[0]
    first_step = np.full(cap, -1, dtype=np.int64)
    visited = np.zeros(EPISODE_STEPS, dtype=np.int64)
    rewards = np.zeros(EPISODE_STEPS)
    go = np.zeros(EPISODE_STEPS)
    returns_sum = np.zeros(cap)
    returns_count = np.zeros(cap, dtype=np.int64)
    first_sum = np.zeros(cap)
    out_returns = np.zeros(episodes)
    out_steps = np.zeros(episodes, dtype=np.int64)
    out_crashed = np.zeros(episodes, dtype=np.bool_)
    out_teacher = np.zeros(episodes)
    for e in range(episodes):
        gusts = portable.standard_normal(rng, (EPISODE_STEPS, 6))
        steps, crashed, n_visited, teacher_steps = cb_policy_episode(
            data,
            theta,
            coeffs,
            gusts,
            full_altitude,
            first_episode + e,
            True,
            first_step,
            visited,
            rewards,
            table,
        )
        slots = visited[:n_visited]
        first_sum[slots] += first_step[slots]
        accumulate_first_visit_returns(
            rewards,
            steps,
            gamma_mc,
            first_step,
            visited,
            n_visited,
            returns_sum,
            returns_count,
            go,
        )
        out_returns[e] = rewards[:steps].sum()
        out_steps[e] = steps
        out_crashed[e] = crashed
        out_teacher[e] = teacher_steps / steps
    live = case_base.slots
    count = returns_count[live]
    values = np.where(count > 0, returns_sum[live] / np.maximum(count, 1), 0.0)
    if unvisited == "lowest" and np.any(count > 0):  # D32
        values = np.where(count > 0, values, values[count > 0].min())
    data.values[live] = values  # Fig. 5: v ← average(Returns(s)); never visited → 0 (D32)
    with np.errstate(invalid="ignore"):
        first_mean = np.where(count > 0, first_sum[live] / np.maximum(count, 1), np.nan)
    return MonteCarloResult(
        ids=data.ids[live].copy(),
        values=values,
        visits=count,
        first_visit_mean=first_mean,
        returns=out_returns,
        steps=out_steps,
        crashed=out_crashed,
        teacher_fraction=out_teacher,
    )
