"""Interval estimates over independent runs, in the manner of rliable (Agarwal et al., 2021).

Small pure functions over arrays. Every function reduces over axis 0, the axis of independent
samples (seeds, or the episodes of one evaluation), and states its array contract. Randomness
(the bootstrap) comes only from a ``numpy.random.Generator`` passed in (SPEC 7).

Definitions
-----------
* **mean**: the arithmetic mean over the n samples.
* **IQM** (interquartile mean): the mean of the samples left after cutting ⌊0.25·n⌋ from each end
  of the sorted samples — ``scipy.stats.trim_mean(x, 0.25)``, as rliable uses it.
* **standard error**: the sample standard deviation (ddof = 1) over √n; NaN for n < 2.
* **percentile bootstrap CI**: resample the n samples with replacement ``n_resamples`` times,
  compute the statistic on each resample, and take the (1 − level)/2 and (1 + level)/2 quantiles
  of those values (Efron's percentile interval). With n = 1 the interval is the single value.

Imports: numpy and :mod:`pisrl.portable` only.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from pisrl import portable

#: Bootstrap resamples used by :func:`summarize` (rliable's default is 2000 for its stratified
#: bootstrap; the percentile interval's quantiles are stable to ~0.01 σ at this size).
N_RESAMPLES = 2000
LEVEL = 0.95


def _samples(x, name: str = "x") -> np.ndarray:
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim == 0 or arr.shape[0] == 0:
        raise ValueError(
            f"{name} must have at least one sample along axis 0, got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    return arr


def mean(x) -> np.ndarray | float:
    """Mean over axis 0.

    ``x``: (n, ...) finite floats, n ≥ 1. Returns shape ``x.shape[1:]`` (a float for 1-D ``x``).
    """
    arr = _samples(x)
    out = arr.mean(axis=0)
    return float(out) if out.ndim == 0 else out


def iqm(x) -> np.ndarray | float:
    """Interquartile mean over axis 0: the mean after cutting ⌊0.25·n⌋ samples from each end.

    ``x``: (n, ...) finite floats, n ≥ 1. Returns shape ``x.shape[1:]``. Equal to
    ``scipy.stats.trim_mean(x, 0.25, axis=0)``; for n < 4 nothing is cut and it is the mean.
    """
    arr = np.sort(_samples(x), axis=0)
    n = arr.shape[0]
    cut = int(0.25 * n)
    out = arr[cut : n - cut].mean(axis=0)
    return float(out) if out.ndim == 0 else out


def standard_error(x) -> np.ndarray | float:
    """Standard error of the mean over axis 0: std(ddof=1)/√n, NaN when n < 2.

    ``x``: (n, ...) finite floats, n ≥ 1. Returns shape ``x.shape[1:]``.
    """
    arr = _samples(x)
    n = arr.shape[0]
    if n < 2:
        out = np.full(arr.shape[1:], np.nan)
    else:
        out = arr.std(axis=0, ddof=1) / np.sqrt(n)
    return float(out) if np.ndim(out) == 0 else out


def bootstrap_ci(
    x,
    rng: np.random.Generator,
    statistic: Callable[[np.ndarray], np.ndarray] | str = "mean",
    *,
    n_resamples: int = N_RESAMPLES,
    level: float = LEVEL,
) -> tuple[float, float]:
    """Percentile bootstrap confidence interval of ``statistic`` over the samples of ``x``.

    ``x``: (n,) finite floats, n ≥ 1 (one value per seed or episode). ``rng``: the only source of
    randomness. ``statistic``: ``"mean"``, ``"iqm"`` or a function mapping an (n_resamples, n)
    array to (n_resamples,) along axis 1. Returns ``(low, high)`` with low ≤ high; the same
    ``rng`` state gives the same interval.
    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    arr = _samples(x)
    if arr.ndim != 1:
        raise ValueError(f"x must be 1-D (one value per sample), got shape {arr.shape}")
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must be in (0, 1), got {level!r}")
    if isinstance(n_resamples, bool) or not isinstance(n_resamples, int) or n_resamples < 1:
        raise ValueError(f"n_resamples must be a positive integer, got {n_resamples!r}")
    if statistic == "mean":
        stat = _mean_rows
    elif statistic == "iqm":
        stat = _iqm_rows
    elif callable(statistic):
        stat = statistic
    else:
        raise ValueError(f"statistic must be 'mean', 'iqm' or a callable, got {statistic!r}")
    n = arr.shape[0]
    idx = rng.integers(0, n, size=(n_resamples, n))
    values = np.asarray(stat(arr[idx]), dtype=np.float64)
    alpha = (1.0 - level) / 2.0
    low, high = np.quantile(values, [alpha, 1.0 - alpha])
    return float(low), float(high)


def _mean_rows(a: np.ndarray) -> np.ndarray:
    return a.mean(axis=1)


def _iqm_rows(a: np.ndarray) -> np.ndarray:
    a = np.sort(a, axis=1)
    n = a.shape[1]
    cut = int(0.25 * n)
    return a[:, cut : n - cut].mean(axis=1)


class Summary(NamedTuple):
    """An interval estimate: n samples, their mean, IQM, standard error and a bootstrap CI."""

    n: int
    mean: float
    iqm: float
    standard_error: float
    ci_low: float
    ci_high: float
    level: float = LEVEL
    method: str = f"percentile bootstrap of the mean, {N_RESAMPLES} resamples"


def summarize(
    x, rng: np.random.Generator, *, n_resamples: int = N_RESAMPLES, level: float = LEVEL
) -> Summary:
    """Mean, IQM, standard error and the percentile-bootstrap CI of the mean of ``x``.

    ``x``: (n,) finite floats, n ≥ 1. ``rng`` drives the bootstrap only.
    """
    arr = _samples(x)
    if arr.ndim != 1:
        raise ValueError(f"x must be 1-D (one value per sample), got shape {arr.shape}")
    low, high = bootstrap_ci(arr, rng, "mean", n_resamples=n_resamples, level=level)
    return Summary(
        n=int(arr.shape[0]),
        mean=mean(arr),
        iqm=iqm(arr),
        standard_error=standard_error(arr),
        ci_low=low,
        ci_high=high,
        level=level,
        method=f"percentile bootstrap of the mean, {n_resamples} resamples",
    )


def ranks(x) -> np.ndarray:
    """The ranks 1 … n of ``x`` (n,), tied values sharing the mean of their ranks (scipy's
    ``rankdata(x, "average")``)."""
    x = np.asarray(x, dtype=np.float64)
    order = np.argsort(x, kind="stable")
    out = np.empty(len(x))
    i = 0
    while i < len(x):
        j = i
        while j + 1 < len(x) and x[order[j + 1]] == x[order[i]]:
            j += 1
        out[order[i : j + 1]] = 0.5 * (i + j) + 1.0
        i = j + 1
    return out


def spearman(x, y) -> float:
    """Spearman's ρ of x and y (n,): Pearson's correlation of their :func:`ranks`, every sum in
    index order (:func:`pisrl.portable.correlation`); NaN when either is constant."""
    return float(portable.correlation(ranks(x), ranks(y)))


def skewness(x) -> float:
    """The sample skewness m₃/m₂^(3/2) of ``x`` (n,) with the central moments mₖ = mean((x −
    x̄)ᵏ) (scipy's ``skew`` with ``bias=True``); 0 when x is constant. Powers are products."""
    d = np.asarray(x, dtype=np.float64)
    d = d - d.mean()
    m2 = float(np.mean(d * d))
    if m2 == 0.0:
        return 0.0
    return float(np.mean(d * d * d)) / (m2 * math.sqrt(m2))


def excess_kurtosis(x) -> float:
    """The sample excess kurtosis m₄/m₂² − 3 of ``x`` (n,) (scipy's ``kurtosis`` with
    ``bias=True``, Fisher's definition); 0 when x is constant. Powers are products."""
    d = np.asarray(x, dtype=np.float64)
    d = d - d.mean()
    d2 = d * d
    m2 = float(np.mean(d2))
    if m2 == 0.0:
        return 0.0
    return float(np.mean(d2 * d2)) / (m2 * m2) - 3.0


def normal_test(x) -> tuple[float, float]:
    """D'Agostino and Pearson's omnibus test of normality of ``x`` (n ≥ 20,): (K², p) with
    K² = Z(√b₁)² + Z(b₂)², the skewness and kurtosis statistics transformed to standard normals
    (D'Agostino 1970; Anscombe and Glynn 1983), and p = exp(−K²/2), the χ²₂ tail (scipy's
    ``normaltest``). Every power, root and logarithm is from :mod:`pisrl.portable`."""
    a = np.asarray(x, dtype=np.float64)
    n = float(len(a))
    if n < 20:
        raise ValueError(f"normal_test needs at least 20 samples, got {len(a)}")
    log, exp = portable.log, portable.exp
    # the skewness statistic
    y = skewness(a) * math.sqrt((n + 1) * (n + 3) / (6.0 * (n - 2)))
    beta2 = (
        3.0 * (n * n + 27 * n - 70) * (n + 1) * (n + 3) / ((n - 2) * (n + 5) * (n + 7) * (n + 9))
    )
    w2 = -1.0 + math.sqrt(2.0 * (beta2 - 1.0))
    delta = 1.0 / math.sqrt(0.5 * log(w2))
    alpha = math.sqrt(2.0 / (w2 - 1.0))
    y = 1.0 if y == 0.0 else y
    t = y / alpha
    z_skew = delta * log(t + math.sqrt(t * t + 1.0))
    # the kurtosis statistic
    b2 = excess_kurtosis(a) + 3.0
    mean_b2 = 3.0 * (n - 1) / (n + 1)
    var_b2 = 24.0 * n * (n - 2) * (n - 3) / ((n + 1) * (n + 1) * (n + 3) * (n + 5))
    u = (b2 - mean_b2) / math.sqrt(var_b2)
    sqrt_beta1 = (
        6.0 * (n * n - 5 * n + 2) / ((n + 7) * (n + 9))
        * math.sqrt(6.0 * (n + 3) * (n + 5) / (n * (n - 2) * (n - 3)))
    )  # fmt: skip
    root = math.sqrt(1.0 + 4.0 / (sqrt_beta1 * sqrt_beta1))
    big_a = 6.0 + 8.0 / sqrt_beta1 * (2.0 / sqrt_beta1 + root)
    term1 = 1.0 - 2.0 / (9.0 * big_a)
    denom = 1.0 + u * math.sqrt(2.0 / (big_a - 4.0))
    if denom == 0.0:
        return math.nan, math.nan
    ratio = (1.0 - 2.0 / big_a) / abs(denom)
    term2 = math.copysign(exp(log(ratio) / 3.0), denom)  # the signed cube root
    z_kurt = (term1 - term2) / math.sqrt(2.0 / (9.0 * big_a))
    k2 = z_skew * z_skew + z_kurt * z_kurt
    return float(k2), float(exp(-0.5 * k2))


def mean_interval(x, confidence: float = 0.95) -> dict:
    """Mean of ``x`` (n,) with a Student-t ``confidence`` interval (n − 1 degrees of freedom; the
    quantile from :func:`pisrl.portable.t_quantile`, the same bits on every CPU)."""
    x = np.asarray(x, dtype=np.float64)
    n = x.size
    mean = float(x.mean())
    if n < 2:
        return {"mean": mean, "lo": math.nan, "hi": math.nan, "n": int(n), "sd": math.nan}
    sd = float(x.std(ddof=1))
    half = portable.t_quantile(0.5 + confidence / 2, n - 1) * sd / math.sqrt(n)
    return {"mean": mean, "lo": mean - half, "hi": mean + half, "n": int(n), "sd": sd}
