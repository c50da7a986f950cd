"""Speed of the simulator: figures in ``extra_info``, no timing asserts.

    pytest -m bench --benchmark-enable --benchmark-only tests/bench/test_bench_helicopter.py

Targets: a 6000-step baseline episode at ≥ 1 000 000 simulator steps/s; ``env.step`` through
Gymnasium at ≥ 50 000 steps/s; the batched baseline over 100 episodes at ≥ 1 000 000
episode-steps/s.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import pisrl
from pisrl.sim import helicopter

pytestmark = pytest.mark.bench

STEPS = helicopter.EPISODE_STEPS
MDP = "2009-1"


def _rate(benchmark, steps_per_call: int, name: str = "steps_per_second") -> None:
    stats = getattr(benchmark, "stats", None)
    if stats is not None:  # None when benchmarks are disabled (a plain test run)
        benchmark.extra_info[name] = round(steps_per_call / stats.stats.median)
        benchmark.extra_info["steps_per_call"] = steps_per_call


@pytest.fixture(scope="module")
def normals() -> np.ndarray:
    return np.random.default_rng(0).standard_normal((100, STEPS, 6))


def test_bench_baseline_episode(benchmark, normals):
    """``rollout("baseline", ...)``: one noisy 6000-step episode, outputs allocated per call."""
    r = benchmark(helicopter.rollout, "baseline", MDP, normals[0])
    assert r.steps == STEPS
    _rate(benchmark, STEPS)


def test_bench_baseline_episode_on_a_new_mdp(benchmark, normals):
    """The same with the wind table rebuilt every time (an MDP never flown before)."""

    def fly():
        helicopter._TABLES.clear()
        return helicopter.rollout("baseline", MDP, normals[0])

    r = benchmark(fly)
    assert r.steps == STEPS
    _rate(benchmark, STEPS)


def test_bench_baseline_kernel(benchmark, normals):
    """The compiled episode alone, into preallocated arrays."""
    obs, actions, rewards = np.empty((STEPS + 1, 12)), np.empty((STEPS, 4)), np.empty(STEPS)
    table = helicopter.cached_wind_table(helicopter.as_wind(MDP))
    args = (helicopter.TEACHER_W, helicopter.TEACHER_B, table, normals[0], True, STEPS, False)
    n, crashed = benchmark(helicopter._linear_episode, *args, obs, actions, rewards)
    assert n == STEPS and not crashed
    _rate(benchmark, STEPS)


def test_bench_env_step(benchmark):
    """6000 ``env.step`` calls through ``gymnasium.make`` (its wrappers included), replaying the
    baseline's actions of the same seed (so no crash)."""
    env = gym.make(pisrl.ENV_ID)
    plan = helicopter.rollout_seeded("baseline", MDP, np.random.default_rng(1)).actions
    actions = list(plan)

    def episode():
        env.reset(seed=1)
        step = env.step
        for a in actions:
            out = step(a)
        return out

    out = benchmark(episode)
    assert out[3] and not out[2]  # truncated at 6000, no crash
    _rate(benchmark, STEPS)


def test_bench_batched_baseline(benchmark, normals):
    """``evaluate_linear``: 100 noisy baseline episodes on the paper's MDP (parallel threads)."""
    res = benchmark(helicopter.evaluate_linear, MDP, normals)
    assert not res.crashed.any()
    _rate(benchmark, 100 * STEPS, "episode_steps_per_second")
