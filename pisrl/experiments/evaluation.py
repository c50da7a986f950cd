"""Evaluations of the step-1 policies: the teacher, the case-base policy and the pure one.

Every evaluation flies one episode per row of a gust array (E, steps, 6) with the compiled
:func:`pisrl.algorithm.fig3_imitation.policy_episode`, so that several policies evaluated on the
same array are paired (common random numbers). :func:`episode_normals` makes such arrays from a
seed, one ``SeedSequence`` child per episode, so an episode's gusts do not depend on how many
episodes are run.

The episodes do not change the case base, so its queries read the θ-cell lists
(:meth:`~pisrl.algorithm.casebase.CaseBase.fast_data`, the same answers as the kd-tree) when
they are built already or when the flight is long enough to pay for them
(:data:`~pisrl.algorithm.casebase_cells.BUILD_STEPS_PER_CASE` steps per case).

Imports: the algorithm (the case base, Fig. 3's policy episode), :mod:`pisrl.sim`,
:mod:`pisrl.portable`, :mod:`pisrl.validation`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from pisrl import portable, validation
from pisrl.algorithm import casebase_cells as cells
from pisrl.algorithm.casebase import CaseBase, check_helicopter_case_base
from pisrl.algorithm.fig3_imitation import (
    POLICIES,
    POLICY_CASE_BASE,
    POLICY_TEACHER,
    policy_episode,
)
from pisrl.sim.helicopter import (
    ACTION_SIZE,
    EPISODE_STEPS,
    MAX_NORMAL,
    OBS_SIZE,
    as_wind,
    cached_wind_table,
)


def seed_sequence(seed) -> np.random.SeedSequence:
    """A fresh ``SeedSequence`` from an int, or a copy of a ``SeedSequence`` (its spawn counter
    reset), so that spawning from it never depends on what was spawned before."""
    if isinstance(seed, np.random.SeedSequence):
        return np.random.SeedSequence(seed.entropy, spawn_key=seed.spawn_key)
    return np.random.SeedSequence(seed)


def episode_normals(seed, episodes: int, steps: int = EPISODE_STEPS, first: int = 0) -> np.ndarray:
    """Gust normals (episodes, steps, 6) for episodes ``first … first + episodes − 1`` of ``seed``.

    Episode e draws ``portable.standard_normal(rng, (steps, 6))`` from the e-th child of
    ``SeedSequence(seed)`` (``seed`` an int or a SeedSequence, which is not advanced: ``spawn``
    is called on a copy), so an episode's noise does not depend on how many episodes are run.
    """
    episodes = validation.integer(episodes, "episodes", 0)
    steps = validation.integer(steps, "steps", 1, EPISODE_STEPS)
    first = validation.integer(first, "first", 0)
    children = seed_sequence(seed).spawn(first + episodes)[first:]
    out = np.empty((episodes, steps, 6))
    for e, child in enumerate(children):
        out[e] = portable.standard_normal(np.random.default_rng(child), (steps, 6))
    return out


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
    if not isinstance(policy, str) or policy not in POLICIES:
        raise ValueError(f"policy must be one of {sorted(POLICIES)}, got {policy!r}")
    return POLICIES[policy]


def _policy_data(case_base: CaseBase | None, pid: int):
    if case_base is None:
        if pid != POLICY_TEACHER:
            raise ValueError("case_base: the case-base policies need a case base, got None")
        case_base = CaseBase(OBS_SIZE, ACTION_SIZE, capacity=1)
    return check_helicopter_case_base(case_base).data


def _fast(case_base: CaseBase | None, data, pid: int, theta: float, steps: int):
    """The case base's data with its θ-cell lists (:meth:`CaseBase.fast_data`) for a policy that
    reads it (the episodes of an evaluation do not change the case base): lists already built,
    or built for a flight of ``steps`` that pays for them."""
    if case_base is None or pid == POLICY_TEACHER:
        return data
    build = steps >= cells.BUILD_STEPS_PER_CASE * len(case_base)
    return case_base.fast_data(theta, build=build)


def _check_flight(theta, steps, full_altitude) -> tuple[float, int, bool]:
    return (
        validation.real(theta, "theta", 0.0, lo_open=True),
        validation.integer(steps, "steps", 1, EPISODE_STEPS),
        validation.boolean(full_altitude, "full_altitude"),
    )


def _checked_flight(case_base, theta, policy, steps, full_altitude) -> tuple:
    """The arguments every flight of a step-1 policy checks: (the policy's id, the case base's
    data, θ, steps, full_altitude)."""
    pid = _check_policy(policy)
    data = _policy_data(case_base, pid)
    return (pid, data, *_check_flight(theta, steps, full_altitude))


def _check_normals(normals, steps: int, episodes: int | None) -> tuple[np.ndarray, bool]:
    if episodes is not None:
        episodes = validation.integer(episodes, "episodes", 1)
    if normals is None:
        return np.zeros((episodes or 1, 1, 6)), False
    what = f"episodes × at least {steps} steps × six standard normals"
    xi = validation.array(normals, "normals", (None, None, 6), bound=MAX_NORMAL, what=what)
    if xi.shape[1] < steps or xi.shape[0] < 1:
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
        cached_wind_table(coeffs, steps),
    )
    return float(total), bool(crashed), int(n), int(teacher_steps)


def evaluate(
    case_base: CaseBase | None,
    theta: float,
    policy: str,
    normals: np.ndarray | None,
    *,
    episodes: int | None = None,
    wind="2009-1",
    steps: int = EPISODE_STEPS,
    full_altitude: bool = False,
) -> Evaluation:
    """Fly the step-1 ``policy`` ("teacher", "case_base" or "pure", see :func:`policy_action`)
    for one episode per row of ``normals`` (E, steps, 6); ``normals=None`` flies ``episodes``
    noise-free episodes. The case base is not changed."""
    pid, data, theta, steps, full_altitude = _checked_flight(
        case_base, theta, policy, steps, full_altitude
    )
    xi, noisy = _check_normals(normals, steps, episodes)
    data = _fast(case_base, data, pid, theta, xi.shape[0] * steps)
    return _fly_all(data, theta, pid, as_wind(wind), xi, noisy, steps, full_altitude)


def _fly_all(data, theta, pid, coeffs, xi, noisy, steps, full_altitude, sums=None, counts=None):
    """One episode per row of ``xi``; ``sums``/``counts`` (C,) collect Fig. 8's per-case rewards."""
    sums = _NO_REWARDS if sums is None else sums
    counts = _NO_REWARDS if counts is None else counts
    rows = [
        _fly(data, theta, pid, coeffs, xi[e], noisy, steps, full_altitude, sums, counts, None)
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
    pid, data, theta, steps, full_altitude = _checked_flight(
        case_base, theta, policy, steps, full_altitude
    )
    if normals is not None:
        what = f"at least {steps} rows of six standard normals"
        normals = validation.array(normals, "normals", (None, 6), bound=MAX_NORMAL, what=what)
        normals = normals[None]
    xi, noisy = _check_normals(normals, steps, 1)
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
    theta, steps, full_altitude = _check_flight(theta, steps, full_altitude)
    if normals is None:
        raise TypeError("normals must be an array of shape (episodes, steps, 6), got None")
    xi, noisy = _check_normals(normals, steps, None)
    data = _fast(case_base, data, POLICY_CASE_BASE, theta, xi.shape[0] * steps)
    cap = data.ids.shape[0]
    sums = np.zeros(cap)
    counts = np.zeros(cap)
    ev = _fly_all(
        data, theta, POLICY_CASE_BASE, as_wind(wind), xi, noisy, steps, full_altitude, sums, counts
    )
    slots = case_base.slots
    return CaseRewards(case_base.states, sums[slots], counts[slots].astype(np.int64)), ev
