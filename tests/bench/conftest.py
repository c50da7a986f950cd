"""Helpers of the comparators' speed tests (evolution and the shield): one generation of
candidates, the rate of flying it, and the wall time of a whole default run."""

from __future__ import annotations

import numpy as np
import pytest

from pisrl.comparators import evolution as ev


@pytest.fixture
def candidate_generation():
    """``make(config)``: the layout, one generation's candidates (λ around m₀ with σ₀, the
    config's) and their gust normals, all from seed 0."""

    def make(config: ev.EvolutionConfig):
        layout = ev.Layout(config.network, config.hidden, config.integral)
        rng = np.random.default_rng(0)
        es = ev.SepCMA(ev.initial_mean(config, rng), config.initial_sigma, config.lam)
        _, thetas = es.ask(rng)
        normals = rng.standard_normal((config.lam, config.episode_steps, 6))
        return layout, thetas, normals

    return make


@pytest.fixture
def episode_rate(benchmark):
    """``rate(fly, episodes)``: time ``fly()`` (it returns the steps it flew) and record the
    episodes and steps per second in ``extra_info``."""

    def rate(fly, episodes: int):
        steps = benchmark(fly)
        if benchmark.stats is not None:
            mean = benchmark.stats.stats.mean
            benchmark.extra_info["episodes_per_s"] = episodes / mean
            benchmark.extra_info["steps_per_s"] = float(steps) / mean
        return steps

    return rate


@pytest.fixture
def whole_run(benchmark, tmp_path_factory):
    """``go(run, config, name)``: one timed ``run(config, 0, folder)`` of the whole budget."""

    def go(run, config, name: str):
        result = benchmark.pedantic(
            lambda: run(config, 0, tmp_path_factory.mktemp(name)), rounds=1, iterations=1
        )
        assert result.steps_done >= config.budget_steps
        benchmark.extra_info.update(
            episodes=result.episodes, crashes=result.crashes, wall_time_s=result.wall_time_s
        )
        return result

    return go
