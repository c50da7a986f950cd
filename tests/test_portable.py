"""The portable arithmetic: accurate to a few ulp, and defined by its own operations only.

That the bytes do not change on other CPUs is shown by ``tests/test_portable_bytes.py``; here,
that the functions compute what their names say, and that the normal draws are standard normals.
"""

from __future__ import annotations

import math
from decimal import Decimal, getcontext

import numpy as np
import pytest
import scipy.special
import scipy.stats
from hypothesis import given
from hypothesis import strategies as st

from pisrl import portable
from pisrl.experiments import stats


def ulps(got: float, want: float) -> float:
    """|got − want| in units of the last place of ``want``."""
    if want == 0.0:
        return 0.0 if got == 0.0 else math.inf
    return abs(got - want) / math.ulp(want)


def _decimal_pi() -> Decimal:
    def arctan_inv(x: int) -> Decimal:
        total, term, n, sign = Decimal(0), Decimal(1) / x, 1, 1
        while term / n > Decimal(10) ** -70:
            total += sign * term / n
            term /= x * x
            n += 2
            sign = -sign
        return total

    return 16 * arctan_inv(5) - 4 * arctan_inv(239)  # Machin's formula


def test_the_constants_are_the_quantities_they_name():
    getcontext().prec = 80
    pi = _decimal_pi()
    ln2 = Decimal(2).ln()
    assert portable.PI == float(pi)
    assert portable.HALF_PI == float(pi / 2)
    assert portable.TWO_OVER_PI == float(2 / pi)
    assert portable.LN2 == float(ln2)
    # the splits: the parts add up, and the first parts leave room for exact products
    rest = pi / 2 - Decimal(portable.PIO2_1) - Decimal(portable.PIO2_2)
    assert abs(rest - Decimal(portable.PIO2_3)) < Decimal(10) ** -36
    assert abs(ln2 - Decimal(portable.LN2_HI) - Decimal(portable.LN2_LO)) < Decimal(10) ** -25
    for part, bits in ((portable.PIO2_1, 33), (portable.PIO2_2, 33), (portable.LN2_HI, 32)):
        m, _ = math.frexp(part)
        assert (m * 2**bits).is_integer()


RNG = np.random.default_rng(20261220)


def _mix(*ranges) -> np.ndarray:
    """4000 uniform points from each (lo, hi) range."""
    return np.concatenate([RNG.uniform(lo, hi, 4000) for lo, hi in ranges])


CASES = {
    "sin": (portable.sin, math.sin, _mix((-8, 8), (-4e4, 4e4))),
    "cos": (portable.cos, math.cos, _mix((-8, 8), (-4e4, 4e4))),
    "exp": (portable.exp, math.exp, _mix((-700, 700), (-1, 1))),
    "expm1": (portable.expm1, math.expm1, _mix((-3, 3), (-1e-6, 1e-6))),
    "log": (portable.log, math.log, np.concatenate([_mix((1e-3, 3)), np.exp(_mix((-700, 700)))])),
    "tanh": (portable.tanh, math.tanh, _mix((-6, 6), (-1e-5, 1e-5))),
    "atan": (portable.atan, math.atan, _mix((-3, 3), (-1e4, 1e4))),
    "acos": (portable.acos, math.acos, np.concatenate([_mix((-1, 1)), 1 - _mix((0, 1e-8))])),
}


@pytest.mark.parametrize("name", list(CASES))
def test_each_function_is_within_three_ulps_of_the_c_library(name):
    """The C library is within 1 ulp of the truth, the portable functions within 2 (measured
    against 120-bit arithmetic when they were written): 3 ulp apart at most."""
    mine, libm, xs = CASES[name]
    worst = max(ulps(mine(float(x)), libm(float(x))) for x in xs)
    assert worst <= 3.0, f"{name}: {worst} ulp"


def test_special_values():
    assert portable.exp(0.0) == 1.0 and portable.exp(1000.0) == math.inf
    assert portable.exp(-1000.0) == 0.0 and math.isnan(portable.exp(math.nan))
    assert portable.log(1.0) == 0.0 and portable.log(0.0) == -math.inf
    assert math.isnan(portable.log(-1.0)) and portable.log(math.inf) == math.inf
    assert portable.sin(0.0) == 0.0 and portable.cos(0.0) == 1.0
    assert math.isnan(portable.sin(math.inf)) and math.isnan(portable.cos(math.nan))
    assert portable.tanh(100.0) == 1.0 and portable.tanh(-100.0) == -1.0
    assert portable.acos(1.0) == 0.0 and portable.acos(-1.0) == portable.PI
    assert math.isnan(portable.acos(1.5))
    assert portable.atan(math.inf) == portable.HALF_PI
    assert portable.expm1(0.0) == 0.0 and portable.expm1(-100.0) == -1.0


@given(st.floats(-1e5, 1e5))
def test_sincos_is_sin_and_cos_and_lies_on_the_circle(x):
    s, c = portable.sincos(x)
    assert s == portable.sin(x) and c == portable.cos(x)
    assert abs(s * s + c * c - 1.0) <= 4e-16


@given(st.floats(-3.0, 3.0), st.integers(0, 60))
def test_integer_powers_are_products(x, n):
    want = 1.0
    for _ in range(n):
        want *= x
    assert portable.powi(x, n) == pytest.approx(want, rel=1e-13, abs=1e-300)


def test_sums_run_in_index_order():
    x = np.array([1e16, 1.0, -1e16, 1.0])
    assert portable.dot(x, np.ones(4)) == 1.0  # ((1e16 + 1) − 1e16) + 1: the first 1 is lost
    assert (
        portable.sum_sq(np.array([3.0, 4.0])) == 25.0 and portable.norm(np.array([3.0, 4.0])) == 5.0
    )
    a = RNG.standard_normal((5, 7))
    b = RNG.standard_normal((7, 3))
    np.testing.assert_allclose(portable.mat_mul(a, b), a @ b, rtol=1e-13, atol=1e-14)
    np.testing.assert_allclose(portable.mat_vec(a, b[:, 0]), a @ b[:, 0], rtol=1e-13, atol=1e-14)
    y = RNG.standard_normal(50)
    np.testing.assert_allclose(portable.moving_mean(y, 7), np.convolve(y, np.ones(7) / 7, "valid"))
    np.testing.assert_allclose(portable.moving_sum(y, 7), np.convolve(y, np.ones(7), "valid"))
    z = y + RNG.standard_normal(50)
    assert portable.correlation(y, z) == pytest.approx(np.corrcoef(y, z)[0, 1], rel=1e-13)
    assert math.isnan(portable.correlation(y, np.ones(50)))


@pytest.mark.parametrize("df", [1, 2, 3, 4, 5, 9, 19, 99, 999, 4999])
def test_the_t_quantile_is_scipys(df):
    for p in (0.6, 0.9, 0.975, 0.995):
        assert portable.t_quantile(p, df) == pytest.approx(scipy.stats.t.ppf(p, df), rel=1e-12)
        assert portable.t_quantile(1 - p, df) == -portable.t_quantile(p, df)
    assert portable.t_quantile(0.5, df) == 0.0
    assert math.isnan(portable.t_quantile(1.0, df)) and math.isnan(portable.t_quantile(0.5, 0))


def test_the_normal_quantile_is_within_ten_ulps_of_scipys():
    ps = np.concatenate([_mix((0, 1)), 10 ** _mix((-300, -1)), 1 - 10 ** _mix((-15, -1))])
    worst = max(ulps(portable.normal_quantile(float(p)), float(scipy.special.ndtri(p))) for p in ps)
    assert worst <= 10.0
    assert portable.normal_quantile(0.5) == 0.0 and portable.normal_quantile(0.0) == -math.inf
    assert math.isnan(portable.normal_quantile(1.5))
    for p in (1e-10, 0.01, 0.3):
        assert portable.normal_quantile(1 - p) == pytest.approx(-portable.normal_quantile(p))


def test_normal_draws_are_standard_normals():
    z = portable.standard_normal(np.random.default_rng(3), 400_000)
    assert abs(z.mean()) < 4 * 1 / math.sqrt(len(z))
    assert abs(z.var() - 1.0) < 4 * math.sqrt(2 / len(z))
    assert scipy.stats.kstest(z, "norm").pvalue > 1e-3
    assert abs(stats.skewness(z)) < 0.02 and abs(stats.excess_kurtosis(z)) < 0.04
    assert np.abs(z).max() <= -portable.normal_quantile(2.0**-54) < 8.3


def test_normal_draws_are_a_function_of_the_generator_only():
    a = portable.standard_normal(np.random.default_rng(7), (3, 5))
    b = portable.standard_normal(np.random.default_rng(7), 15).reshape(3, 5)
    assert a.shape == (3, 5) and a.tobytes() == b.tobytes()
    # in pieces of any size: the numbers of one draw (the environment draws 6 per step)
    rng = np.random.default_rng(7)
    pieces = np.concatenate([portable.standard_normal(rng, n) for n in (6, 1, 5, 3, 9)])
    assert pieces.tobytes() == portable.standard_normal(np.random.default_rng(7), 24).tobytes()
    out = np.empty((2, 3))
    assert portable.standard_normal(np.random.default_rng(7), out=out) is out
    assert out.tobytes() == portable.standard_normal(np.random.default_rng(7), (2, 3)).tobytes()
    assert isinstance(portable.standard_normal(np.random.default_rng(7)), float)
    assert portable.standard_normal(np.random.default_rng(7), 0).shape == (0,)


def test_bad_arguments_to_the_normal_draws_are_named():
    rng = np.random.default_rng(0)
    with pytest.raises(TypeError, match="rng must be a numpy.random.Generator"):
        portable.standard_normal(np.random.RandomState(0), 3)
    with pytest.raises(ValueError, match="size must be"):
        portable.standard_normal(rng, -1)
    with pytest.raises(ValueError, match="size or out"):
        portable.standard_normal(rng, 3, out=np.empty(3))
    with pytest.raises(ValueError, match="out must be"):
        portable.standard_normal(rng, out=np.empty(3, dtype=np.float32))


def test_the_statistics_are_scipys():
    x = RNG.standard_normal(300) ** 3
    y = x + RNG.standard_normal(300)
    assert stats.spearman(x, y) == pytest.approx(scipy.stats.spearmanr(x, y).statistic, rel=1e-12)
    ties = np.array([1.0, 2.0, 2.0, 3.0, 3.0, 3.0])
    np.testing.assert_array_equal(stats.ranks(ties), scipy.stats.rankdata(ties))
    assert stats.skewness(x) == pytest.approx(scipy.stats.skew(x), rel=1e-12)
    assert stats.excess_kurtosis(x) == pytest.approx(scipy.stats.kurtosis(x), rel=1e-12)
    k2, p = stats.normal_test(x)
    want = scipy.stats.normaltest(x)
    assert k2 == pytest.approx(want.statistic, rel=1e-10) and p == pytest.approx(
        want.pvalue, rel=1e-8
    )
    assert stats.skewness(np.ones(5)) == 0.0 and stats.excess_kurtosis(np.ones(5)) == 0.0
    with pytest.raises(ValueError, match="at least 20"):
        stats.normal_test(np.ones(5))
    m = stats.mean_interval(x[:30])
    half = scipy.stats.t.ppf(0.975, 29) * x[:30].std(ddof=1) / math.sqrt(30)
    assert m["hi"] - m["mean"] == pytest.approx(half, rel=1e-12)
