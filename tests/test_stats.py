"""Interval estimates over runs (rliable-style): definitions, determinism, coverage."""

import numpy as np
import pytest
import scipy.stats
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from pisrl.experiments import stats

finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
samples = arrays(np.float64, st.integers(1, 60), elements=finite)


@given(samples)
@settings(max_examples=100, deadline=None)
def test_iqm_is_the_25_percent_trimmed_mean(x):
    assert stats.iqm(x) == pytest.approx(scipy.stats.trim_mean(x, 0.25), rel=1e-12, abs=1e-6)


@given(samples)
@settings(max_examples=50, deadline=None)
def test_mean_and_standard_error_match_numpy_and_scipy(x):
    assert stats.mean(x) == pytest.approx(np.mean(x), rel=1e-12, abs=1e-6)
    if len(x) < 2:
        assert np.isnan(stats.standard_error(x))
    else:
        assert stats.standard_error(x) == pytest.approx(scipy.stats.sem(x), rel=1e-9, abs=1e-9)


def test_reductions_are_over_axis_0():
    x = np.arange(24.0).reshape(8, 3)
    np.testing.assert_allclose(stats.mean(x), x.mean(axis=0))
    np.testing.assert_allclose(stats.iqm(x), scipy.stats.trim_mean(x, 0.25, axis=0))
    assert stats.standard_error(x).shape == (3,)


@given(samples, st.integers(0, 2**32 - 1))
@settings(max_examples=50, deadline=None)
def test_the_same_generator_state_gives_the_same_interval(x, seed):
    a = stats.bootstrap_ci(x, np.random.default_rng(seed), n_resamples=200)
    b = stats.bootstrap_ci(x, np.random.default_rng(seed), n_resamples=200)
    assert a == b
    assert a[0] <= a[1]
    assert x.min() - 1e-9 <= a[0] and a[1] <= x.max() + 1e-9


def test_one_sample_gives_a_degenerate_interval():
    assert stats.bootstrap_ci([3.5], np.random.default_rng(0)) == (3.5, 3.5)
    s = stats.summarize([3.5], np.random.default_rng(0))
    assert (s.n, s.mean, s.iqm, s.ci_low, s.ci_high) == (1, 3.5, 3.5, 3.5, 3.5)
    assert np.isnan(s.standard_error)


def test_the_percentile_interval_covers_the_mean_about_95_percent_of_the_time():
    # 400 experiments of n = 30 normal samples; false-alarm rate of the bounds below < 1e-3.
    rng = np.random.default_rng(12345)
    hits = 0
    for _ in range(400):
        x = rng.normal(10.0, 2.0, size=30)
        lo, hi = stats.bootstrap_ci(x, rng, n_resamples=500)
        hits += lo <= 10.0 <= hi
    assert 0.88 <= hits / 400 <= 0.99


def test_iqm_interval_and_callable_statistics():
    x = np.random.default_rng(1).standard_normal(50)
    lo, hi = stats.bootstrap_ci(x, np.random.default_rng(2), "iqm", n_resamples=300)
    assert lo < stats.iqm(x) < hi
    lo2, hi2 = stats.bootstrap_ci(
        x, np.random.default_rng(2), lambda a: np.median(a, axis=1), n_resamples=300
    )
    assert lo2 < np.median(x) < hi2


@pytest.mark.parametrize("bad", [[], [1.0, np.nan], [np.inf]])
def test_empty_or_non_finite_samples_are_rejected(bad):
    with pytest.raises(ValueError, match="sample|finite"):
        stats.summarize(bad, np.random.default_rng(0))


def test_bad_arguments_are_rejected():
    with pytest.raises(TypeError, match="Generator"):
        stats.bootstrap_ci([1.0, 2.0], 0)
    with pytest.raises(ValueError, match="level"):
        stats.bootstrap_ci([1.0, 2.0], np.random.default_rng(0), level=1.5)
    with pytest.raises(ValueError, match="n_resamples"):
        stats.bootstrap_ci([1.0, 2.0], np.random.default_rng(0), n_resamples=0)
    with pytest.raises(ValueError, match="statistic"):
        stats.bootstrap_ci([1.0, 2.0], np.random.default_rng(0), "median")
    with pytest.raises(ValueError, match="1-D"):
        stats.bootstrap_ci(np.zeros((3, 2)), np.random.default_rng(0))
