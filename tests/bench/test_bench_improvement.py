"""Speed of step 2: learning episodes per second at the case-base sizes that occur.

Step 1 (``pisrl.algorithm.fig3_imitation`` defaults, θ = 0.141) leaves ≈ 40 000 cases; step 2 grows
the case base towards μ = 81 000. Target: one 6 000 000-step learning run — 1 000 episodes — in
under two minutes on one core, i.e. at least ≈ 8.3 learning episodes per second.
"""

from __future__ import annotations

import numpy as np
import pytest

from pisrl.algorithm import fig5_montecarlo as montecarlo
from pisrl.algorithm.casebase import CaseBase
from pisrl.algorithm.fig6_improvement import EpisodeBuffers, learning_episode
from pisrl.experiments.step1 import step1_case_base
from pisrl.experiments.step2 import ImprovementConfig, variant

pytestmark = pytest.mark.bench


@pytest.fixture(scope="module")
def step1() -> CaseBase:
    config = ImprovementConfig()
    cb = step1_case_base(np.random.default_rng(0), theta=config.theta)
    montecarlo.monte_carlo_values(
        cb,
        theta=config.theta,
        episodes=config.mc_episodes,
        rng=np.random.default_rng(1),
        first_episode=100,
    )
    return cb


def grown(cb: CaseBase, size: int) -> CaseBase:
    """``cb`` with jittered copies of its cases added up to ``size`` (the size step 2 reaches)."""
    rng = np.random.default_rng(2)
    extra = rng.integers(len(cb), size=size - len(cb))
    states = np.concatenate([cb.states, cb.states[extra] + rng.normal(0, 0.05, (len(extra), 12))])
    actions = np.concatenate([cb.actions, cb.actions[extra]])
    values = np.concatenate([cb.values, cb.values[extra]])
    last_used = np.full(size, 110, dtype=np.int64)
    return CaseBase.from_arrays(states, actions, values, last_used, capacity=size + 6001)


@pytest.mark.parametrize("name", ["literal", "variant"])
@pytest.mark.parametrize("size", ["step1", 81_000])
def test_learning_episodes_per_second(benchmark, step1, name, size):
    cb = step1.copy() if size == "step1" else grown(step1, size)
    config = variant(name)
    rng = np.random.default_rng(3)
    buffers = EpisodeBuffers()
    state = {"episode": 111, "best": -8.0e4}

    def one_episode():
        gusts, explore = rng.standard_normal((6000, 6)), rng.standard_normal((6000, 4))
        out = learning_episode(cb, config, state["best"], state["episode"], gusts, explore, buffers)
        state["episode"] += 1
        state["best"] = out.max_total_reward
        return out

    one_episode()  # compile
    benchmark.pedantic(one_episode, rounds=10, iterations=1)
    if benchmark.stats is None:  # --benchmark-disable: the episode ran once, nothing measured
        return
    mean = benchmark.stats.stats.mean
    benchmark.extra_info["case_base_size"] = len(cb)
    benchmark.extra_info["episodes_per_second"] = 1.0 / mean
    benchmark.extra_info["projected_run_s"] = 1000 * mean  # 6 000 000 steps
    print(
        f"\n{name} at |CB| = {len(cb)}: {1 / mean:.1f} episodes/s, "
        f"projected 6e6-step run {1000 * mean:.0f} s"
    )
