"""Speed of the evolutionary comparator: candidate episodes per second, and a whole default run.

nox -s bench -- tests/bench/test_bench_evolution.py
"""

from __future__ import annotations

import numpy as np
import pytest

from pisrl.comparators import evolution as ev
from pisrl.sim import helicopter

pytestmark = pytest.mark.bench

WIND = helicopter.as_wind("2009-1")


def _generation(start: str):
    """One generation's candidates (λ of them, around m₀ with σ₀) and their gust normals."""
    config = ev.FIG10_CONFIGS[start]
    layout = ev.Layout(config.network, config.hidden)
    rng = np.random.default_rng(0)
    es = ev.SepCMA(ev.initial_mean(config, rng), config.initial_sigma, config.lam)
    _, thetas = es.ask(rng)
    normals = rng.standard_normal((config.lam, config.episode_steps, 6))
    return layout, thetas, normals


@pytest.mark.parametrize("batched", [True, False], ids=["batched", "one-by-one"])
@pytest.mark.parametrize("start", ["teacher", "random"])
def test_candidate_episodes_per_second(benchmark, start, batched):
    layout, thetas, normals = _generation(start)
    ev.fly(thetas[:1], layout, WIND, normals[:1])  # compile outside the timing

    def generation():
        if batched:
            return ev.fly(thetas, layout, WIND, normals).steps.sum()
        return sum(ev.fly_one(t, layout, WIND, n)[1] for t, n in zip(thetas, normals, strict=True))

    steps = benchmark(generation)
    if benchmark.stats is not None:
        mean = benchmark.stats.stats.mean
        benchmark.extra_info["episodes_per_s"] = len(thetas) / mean
        benchmark.extra_info["steps_per_s"] = float(steps) / mean


@pytest.mark.parametrize("start", ["teacher", "random"])
def test_a_whole_default_run(benchmark, start, tmp_path_factory):
    """The wall time of one default run of Fig. 10 (6 000 000 steps, 100 evaluation episodes)."""
    config = ev.FIG10_CONFIGS[start]
    result = benchmark.pedantic(
        lambda: ev.run(config, 0, tmp_path_factory.mktemp(start)), rounds=1, iterations=1
    )
    assert result.steps_done >= config.budget_steps
    benchmark.extra_info.update(
        episodes=result.episodes, crashes=result.crashes, wall_time_s=result.wall_time_s
    )
