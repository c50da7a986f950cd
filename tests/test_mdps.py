"""The competition's generalized MDPs (docs/simulator.md §5): tables, wind, sampler."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy import integrate, stats

from pisrl.sim import helicopter, mdps

# §5's tables, typed from the competition's source (not read from the package's data file)
SPEC_2009 = [
    (0.693851, 0.115374, 0.669592, 0.588185, 0.853936, 0.252569, 0.757596, 0.367433),
    (0.720038, 0.635304, 0.044392, 0.648565, 0.132414, 0.259877, 0.086958, 0.813711),
    (0.724593, 0.666699, 0.311691, 0.786064, 0.600669, 0.021126, 0.236896, 0.562895),
    (0.607132, 0.442880, 0.360980, 0.167207, 0.081301, 0.742238, 0.002850, 0.550981),
    (0.949278, 0.276789, 0.115042, 0.270776, 0.268197, 0.861445, 0.942433, 0.971455),
    (0.550625, 0.867898, 0.916801, 0.643898, 0.211139, 0.425095, 0.758741, 0.897585),
    (0.116730, 0.373797, 0.113577, 0.766653, 0.428122, 0.021471, 0.995174, 0.281151),
    (0.680743, 0.024624, 0.224401, 0.606206, 0.739881, 0.397792, 0.043179, 0.897237),
    (0.397997, 0.791233, 0.736065, 0.738457, 0.989597, 0.169351, 0.532904, 0.149639),
    (0.187150, 0.631497, 0.268372, 0.896376, 0.190854, 0.726746, 0.766254, 0.929489),
]
SPEC_2008 = [
    (-0.982730, 0.631781),
    (-0.045686, 0.579628),
    (-0.102530, -0.270641),
    (0.762356, 0.283768),
    (-0.489788, 0.569548),
    (0.999573, 0.149759),
    (0.887261, 0.382718),
    (-0.150035, -0.841268),
    (0.812929, 0.329428),
    (-0.431899, -0.645667),
]
MIXTURE = [(0.5, 0.0, 0.3), (0.25, -0.7, 0.1), (0.25, 0.8, 0.2)]  # (weight, mean, std)


def test_the_training_tables_are_the_competitions():
    assert mdps.training_mdps(2009) == SPEC_2009
    assert mdps.training_mdps(2008) == SPEC_2008
    for i in range(10):
        assert mdps.by_name(f"2009-{i}").params == SPEC_2009[i]
        assert mdps.competition_mdp(2008, i).params == SPEC_2008[i]
    assert mdps.mdp_names() == ["none"] + [f"{y}-{i}" for y in (2008, 2009) for i in range(10)]
    assert mdps.PAPER_MDP == "2009-1"


def test_the_wind_coefficients_follow_the_competition_formulas():
    n_max, n_hz, n_phase, n_center, e_max, e_hz, e_phase, e_center = SPEC_2009[1]
    expected = [
        5 * n_max - 5 * n_center,
        2 * math.pi * 10 * n_hz,
        2 * math.pi * n_phase,
        5 * n_center,
        5 * e_max - 5 * e_center,
        2 * math.pi * 10 * e_hz,
        2 * math.pi * e_phase,
        5 * e_center,
    ]
    np.testing.assert_array_equal(helicopter.as_wind("2009-1"), expected)
    np.testing.assert_array_equal(helicopter.as_wind((0.3, -0.4)), [0, 0, 0, 1.5, 0, 0, 0, -2.0])
    np.testing.assert_array_equal(helicopter.as_wind("2008-0"), helicopter.as_wind(SPEC_2008[0]))
    np.testing.assert_array_equal(helicopter.as_wind("none"), np.zeros(8))
    np.testing.assert_array_equal(helicopter.as_wind(None), np.zeros(8))


@given(params=st.lists(st.floats(0, 1), min_size=8, max_size=8), tau=st.floats(0, 600))
def test_the_2009_wind_is_a_sinusoid_about_its_center(params, tau):
    coeffs = helicopter.as_wind(params)
    north, east = helicopter.wind_at(coeffs, tau)
    for value, (max_str, hz, phase, center) in ((north, params[:4]), (east, params[4:])):
        amplitude = 5 * max_str - 5 * center
        expected = amplitude * math.sin(2 * math.pi * 10 * hz * tau + 2 * math.pi * phase)
        assert value == pytest.approx(expected + 5 * center, abs=1e-9)
        assert abs(value - 5 * center) <= abs(amplitude) + 1e-12
    steady = list(params)
    steady[1] = steady[5] = 0.0  # hz = 0: a constant wind
    c = helicopter.as_wind(steady)
    assert helicopter.wind_at(c, tau) == helicopter.wind_at(c, 0.0)


@pytest.mark.parametrize(
    ("call", "error", "message"),
    [
        (lambda: mdps.by_name("2009-12"), ValueError, r"MDP index must be in \[0, 9\], got 12"),
        (lambda: mdps.by_name("2007-1"), ValueError, r"unknown MDP name '2007-1'; known names"),
        (lambda: mdps.by_name("2009"), ValueError, "unknown MDP name '2009'"),
        (lambda: mdps.competition_mdp(2009, -1), ValueError, r"must be in \[0, 9\], got -1"),
        (lambda: mdps.competition_mdp(2009, 1.0), TypeError, r"MDP index must be an integer"),
        (lambda: mdps.competition_mdp(2010, 1), ValueError, "year must be 2008 or 2009"),
        (lambda: mdps.Wind(2009, (0.5,) * 7), ValueError, "a 2009 wind has 8 parameters"),
        (lambda: mdps.Wind(2009, (0.5,) * 7 + (1.01,)), ValueError, r"parameter 7 .*\[0, 1\]"),
        (lambda: mdps.Wind(2008, (0.0, -1.01)), ValueError, r"parameter 1 .*\[-1, 1\]"),
        (lambda: mdps.Wind(2008, (0.0, np.inf)), ValueError, r"parameter 1 .*\[-1, 1\]"),
        (lambda: mdps.sample_mdp(np.random.default_rng(0), 2010), ValueError, "2008 or 2009"),
        (lambda: mdps.sample_mdp(0), TypeError, "rng must be a numpy.random.Generator"),
    ],
)
def test_bad_mdps_are_clear_errors(call, error, message):
    with pytest.raises(error, match=message):
        call()


def test_the_sampler_is_reproducible_and_stays_in_range():
    a = [mdps.sample_mdp(np.random.default_rng(3)) for _ in range(2)]
    assert a[0] == a[1]
    rng = np.random.default_rng(4)
    for year, lo in ((2009, 0.0), (2008, -1.0)):
        params = np.array([mdps.sample_mdp(rng, year).params for _ in range(500)])
        assert np.all((params >= lo) & (params <= 1.0))


def _component(mean: float, std: float):
    """N(mean, std) redrawn until it lies in [−1, 1]."""
    return stats.truncnorm((-1 - mean) / std, (1 - mean) / std, loc=mean, scale=std)


def _folded_mean(dist) -> float:
    return integrate.quad(lambda x: abs(x) * dist.pdf(x), -1, 1, points=[0])[0]


def _mixture_mean(fold: bool) -> float:
    """E[x] (or E|x| when ``fold``, as 2009 samples |x|) of the north mixture."""
    mean = _folded_mean if fold else (lambda d: d.mean())
    return sum(w * mean(_component(m, s)) for w, m, s in MIXTURE)


def test_the_sampler_follows_the_competition_distribution():
    """East parameters uniform; north parameters from the mixture (folded in 2009)."""
    n = 4000
    rng = np.random.default_rng(2009)
    p2009 = np.array([mdps.sample_mdp(rng, 2009).params for _ in range(n)])
    p2008 = np.array([mdps.sample_mdp(rng, 2008).params for _ in range(n)])

    east = np.concatenate([p2009[:, 4:].ravel(), (p2008[:, 1] + 1) / 2])
    assert stats.kstest(east, "uniform").pvalue > 1e-3

    for north, fold in ((p2009[:, :4].ravel(), True), (p2008[:, 0], False)):
        expected = _mixture_mean(fold)
        se = north.std() / math.sqrt(len(north))
        assert abs(north.mean() - expected) < 4 * se, (north.mean(), expected)
    # the mixture's components show: 2008 north values near −0.7 come only from N(−0.7, 0.1)
    near = np.mean(np.abs(p2008[:, 0] + 0.7) < 0.2)
    expected = sum(
        w * (_component(m, s).cdf(-0.5) - _component(m, s).cdf(-0.9)) for w, m, s in MIXTURE
    )
    assert near == pytest.approx(expected, abs=4 * math.sqrt(expected * (1 - expected) / n))
