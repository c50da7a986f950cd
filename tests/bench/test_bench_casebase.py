"""Speed of the case base: one nearest-case query, and one 6000-step episode of the case-base
policy, at 1 000, 10 000 and 50 000 cases (the target: ≤ 10 µs per simulator step including
the query at 10 000 cases). Run with ``nox -s bench`` (or ``pytest -m bench --benchmark-enable``).

The case bases hold states the baseline visits on 2009 MDP 1 (a random subset of the observations
of 10 seeded baseline episodes) with the teacher's action at each, so that the case-base policy
flies the trajectories it would fly after imitation; queries are the states of another episode.
"""

from __future__ import annotations

import numba
import numpy as np
import pytest

from pisrl.algorithm.casebase import CaseBase, brute_force_nearest, nearest
from pisrl.experiments import evaluation, step1
from pisrl.sim import helicopter
from pisrl.sim.teacher import teacher

pytestmark = pytest.mark.bench

SIZES = (1_000, 10_000, 50_000)
THETA = step1.THETA  # the step-1 θ (0.141)


@pytest.fixture(scope="module")
def baseline_states():
    rng = np.random.default_rng(2024)
    runs = [
        helicopter.rollout_seeded("baseline", "2009-1", rng).observations[:-1] for _ in range(10)
    ]
    return np.concatenate(runs[:-1]), runs[-1]


@pytest.fixture(scope="module")
def case_bases(baseline_states):
    pool, _ = baseline_states
    rng = np.random.default_rng(7)
    out = {}
    for n in SIZES:
        states = pool[rng.choice(len(pool), n, replace=False)]
        out[n] = CaseBase.from_arrays(states, np.clip(teacher(states), -1, 1))
    return out


@numba.njit
def _query_all(data, queries, find):
    acc = 0.0
    for k in range(queries.shape[0]):
        _, d = find(data, queries[k])
        acc += d
    return acc


@pytest.mark.parametrize("n", SIZES)
def test_bench_nearest_query(benchmark, case_bases, baseline_states, n):
    """One exact Eq. 1 query (timed over the 6000 states of a held-out episode, in order)."""
    queries = baseline_states[1]
    data = case_bases[n].data
    _query_all(data, queries[:10], nearest)
    benchmark.extra_info["queries_per_round"] = len(queries)
    benchmark.pedantic(_query_all, args=(data, queries, nearest), rounds=10, iterations=1)


@pytest.mark.parametrize("n", SIZES[:2])
def test_bench_brute_force_query(benchmark, case_bases, baseline_states, n):
    """The reference: a linear scan over every case (6000 queries per round)."""
    queries = baseline_states[1]
    data = case_bases[n].data
    _query_all(data, queries[:10], brute_force_nearest)
    benchmark.pedantic(_query_all, args=(data, queries, brute_force_nearest), rounds=2)


@pytest.mark.parametrize("n", SIZES)
def test_bench_case_base_policy_episode(benchmark, case_bases, n):
    """One 6000-step episode of the case-base policy (the step-1 θ, the teacher as fallback)."""
    cb = case_bases[n]
    normals = evaluation.episode_normals(99, 1)
    evaluation.evaluate(cb, THETA, "case_base", normals)
    result = benchmark.pedantic(
        evaluation.evaluate, args=(cb, THETA, "case_base", normals), rounds=10, iterations=1
    )
    benchmark.extra_info["teacher_fraction"] = float(result.teacher_fraction[0])
    benchmark.extra_info["steps"] = int(result.steps[0])


def test_bench_teacher_episode(benchmark):
    """The simulator and the teacher alone: one 6000-step episode (the per-step floor)."""
    normals = evaluation.episode_normals(99, 1)
    evaluation.evaluate(None, THETA, "teacher", normals)
    benchmark.pedantic(
        evaluation.evaluate, args=(None, THETA, "teacher", normals), rounds=10, iterations=1
    )
