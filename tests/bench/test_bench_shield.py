"""Speed of the shielded learner: shielded candidate episodes per second, and a whole run.

nox -s bench -- tests/bench/test_bench_shield.py
"""

from __future__ import annotations

import numpy as np
import pytest

from pisrl.comparators import evolution as ev
from pisrl.comparators import shield as sh
from pisrl.sim import helicopter

pytestmark = pytest.mark.bench

WIND = helicopter.as_wind("2009-1")


def _generation(config: sh.ShieldConfig):
    """One generation's candidates around the teacher (λ, σ₀ of the config) and their gusts."""
    layout = ev.Layout(config.network, config.hidden)
    rng = np.random.default_rng(0)
    es = ev.SepCMA(ev.initial_mean(config, rng), config.initial_sigma, config.lam)
    _, thetas = es.ask(rng)
    normals = rng.standard_normal((config.lam, config.episode_steps, 6))
    return layout, thetas, normals


@pytest.mark.parametrize("variant", ["envelope", "safety", "unshielded"])
def test_candidate_episodes_per_second(benchmark, variant):
    config = sh.VARIANTS["envelope" if variant == "unshielded" else variant]
    layout, thetas, normals = _generation(config)
    shield = sh.Shield(config)
    shield.seed(WIND, np.random.default_rng(1))
    kind = 0 if variant == "unshielded" else None
    shield.fly(thetas[0], layout, WIND, normals[0], kind=kind)  # compile outside the timing

    def generation():
        pairs = zip(thetas, normals, strict=True)
        return sum(shield.fly(t, layout, WIND, n, kind=kind)[2] for t, n in pairs)

    steps = benchmark(generation)
    if benchmark.stats is not None:
        mean = benchmark.stats.stats.mean
        benchmark.extra_info["episodes_per_s"] = len(thetas) / mean
        benchmark.extra_info["steps_per_s"] = float(steps) / mean
        benchmark.extra_info["visited_states"] = len(shield.cases)


@pytest.mark.parametrize("variant", ["envelope", "safety"])
def test_a_whole_default_run(benchmark, variant, tmp_path_factory):
    """The wall time of one default run of Figure 12 (6 000 000 steps, 100 evaluation episodes)."""
    config = sh.VARIANTS[variant]
    result = benchmark.pedantic(
        lambda: sh.run(config, 0, tmp_path_factory.mktemp(variant)), rounds=1, iterations=1
    )
    assert result.steps_done >= config.budget_steps
    benchmark.extra_info.update(
        episodes=result.episodes, crashes=result.crashes, wall_time_s=result.wall_time_s
    )
