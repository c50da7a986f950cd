"""Arithmetic whose bytes do not depend on the CPU: elementary functions, normal draws, sums.

A result of this package is the same bytes on every machine only if every number on its path is
computed by the same operations in the same order. Three things on a stock Python stack break
that, each measured on one machine by simulating another CPU (``tests/test_portable_bytes.py``):

* **libm.** glibc picks, when it loads, an implementation of ``sin``, ``cos``, ``exp``, ``log``,
  ``tanh``, ``pow`` … for the CPU (with fused multiply-adds or without). About 1 value in 2 000
  differs in its last bit between the two, and numba's ``math.sin`` and numpy's scalar loops call
  that libm. (Seen with ``GLIBC_TUNABLES=glibc.cpu.hwcaps=-AVX2,-FMA``.)
* **numpy's SIMD dispatch.** ``np.exp``, ``np.log``, ``np.tanh``, ``np.sin`` … on float64 arrays
  run kernels chosen for the CPU's vector width (AVX-512 or not), with other roundings; so does
  numpy's normal sampler, whose ziggurat calls ``log1p`` and ``exp`` in its tails.
* **BLAS and LAPACK.** ``@``, ``np.dot``, ``np.linalg.norm`` and ``np.linalg.eigh`` run OpenBLAS
  kernels chosen for the CPU, which sum in other orders.

Everything here uses only IEEE-754 double ``+ − × ÷`` and ``√`` (correctly rounded on every
CPU), in a fixed order, compiled by numba without ``fastmath`` (so LLVM neither reassociates nor
fuses a·b + c into one rounding), plus the exact ``frexp``/``ldexp``/``floor``. The functions are
accurate to about 1 ulp over the ranges stated; what matters more is that they give the same
bits everywhere. Each is a compiled function that kernels call and Python can call too.

* :func:`sin`, :func:`cos`, :func:`sincos` — Cody–Waite reduction by π/2 (three parts), Taylor
  polynomials on [−π/4, π/4]; accurate for |x| < 8·10⁵ (the simulator's wind phases stay below
  4·10⁴), deterministic beyond.
* :func:`exp`, :func:`expm1`, :func:`log`, :func:`tanh`, :func:`atan`, :func:`acos`, :func:`powi`.
* :func:`standard_normal` — standard normals from a ``numpy.random.Generator``'s raw 64-bit
  words, one each, by the inverse of the normal distribution function (Wichura's AS 241,
  :func:`normal_quantile`), in place of ``Generator.standard_normal`` (whose numbers depend on
  libm). Same generator state → same bytes on every machine.
* :func:`dot`, :func:`norm`, :func:`sum_sq`, :func:`mat_vec`, :func:`mat_mul`,
  :func:`moving_mean`, :func:`moving_sum`, :func:`correlation` — sums in index order, for code
  that would otherwise reach BLAS (``@``, ``np.dot``, ``np.convolve``, ``np.corrcoef``).
* :func:`t_quantile` — Student's t quantile (for confidence intervals), by bisection on the
  closed-form CDF of an integer number of degrees of freedom.

Imports: numpy and numba only.
"""

from __future__ import annotations

import math

import numba
import numpy as np

# --------------------------------------------------------------------------------------------
# Constants (each the double nearest the quantity, or a split of it, derived in exact decimal
# arithmetic; ``tests/test_portable.py`` re-derives them)
# --------------------------------------------------------------------------------------------
PI = 3.141592653589793
HALF_PI = 1.5707963267948966
QUARTER_PI = 0.7853981633974483
TWO_OVER_PI = 0.6366197723675814
#: π/2 = PIO2_1 + PIO2_2 + PIO2_3 (+ 10⁻³⁷): the first two parts have 33 significant bits, so
#: k·PIO2_1 and k·PIO2_2 are exact for |k| < 2²⁰.
PIO2_1 = 1.5707963267341256
PIO2_2 = 6.077100506303966e-11
PIO2_3 = 2.0222662487959506e-21
#: ln 2 = LN2_HI + LN2_LO: LN2_HI has 32 significant bits, so k·LN2_HI is exact for |k| < 2²¹.
LN2 = 0.6931471805599453
LN2_HI = 0.6931471803691238
LN2_LO = 1.9082149292705877e-10
INV_LN2 = 1.4426950408889634
#: Beyond these, exp(x) overflows to inf or underflows to 0.
EXP_MAX = 709.782712893384
EXP_MIN = -745.1332191019412

# 1/n! rounded to double (Python's int division rounds correctly).
_F = tuple(1.0 / math.factorial(n) for n in range(20))


# --------------------------------------------------------------------------------------------
# exp, expm1, log, tanh
# --------------------------------------------------------------------------------------------
@numba.njit(cache=True, inline="always")
def _expm1_small(r):
    """e^r − 1 for |r| ≤ ln2/2 ≈ 0.347: the Taylor series to r¹⁴ (the next term < 4·10⁻¹⁸)."""
    p = _F[14]
    p = _F[13] + r * p
    p = _F[12] + r * p
    p = _F[11] + r * p
    p = _F[10] + r * p
    p = _F[9] + r * p
    p = _F[8] + r * p
    p = _F[7] + r * p
    p = _F[6] + r * p
    p = _F[5] + r * p
    p = _F[4] + r * p
    p = _F[3] + r * p
    p = _F[2] + r * p
    return r + r * r * p


@numba.njit(cache=True)
def exp(x):
    """eˣ: x = k·ln 2 + r with |r| ≤ ln2/2 (two-part ln 2), e^r by its series, times 2ᵏ."""
    if x != x:
        return x
    if x > EXP_MAX:
        return math.inf
    if x < EXP_MIN:
        return 0.0
    k = math.floor(x * INV_LN2 + 0.5)
    r = (x - k * LN2_HI) - k * LN2_LO
    return math.ldexp(1.0 + _expm1_small(r), int(k))


@numba.njit(cache=True)
def expm1(x):
    """eˣ − 1, accurate near 0: with x = k·ln 2 + r as in :func:`exp`,
    eˣ − 1 = (2ᵏ − 1) + 2ᵏ·(eʳ − 1), both terms exact but for the one rounding of their sum."""
    if x != x:
        return x
    if x > EXP_MAX:
        return math.inf
    if x < -40.0:
        return -1.0
    k = math.floor(x * INV_LN2 + 0.5)
    if k == 0.0:
        return _expm1_small(x)
    r = (x - k * LN2_HI) - k * LN2_LO
    p = _expm1_small(r)
    if k > 1020.0:
        return math.ldexp(1.0 + p, int(k))
    t = math.ldexp(1.0, int(k))
    return (t - 1.0) + t * p


@numba.njit(cache=True)
def log(x):
    """ln x: x = 2ᵉ·m with m ∈ [√½, √2), ln m = 2·atanh(s) with s = (m − 1)/(m + 1), |s| ≤ 0.172,
    by its series to s²⁵; ln x = e·ln 2 + ln m (two-part ln 2)."""
    if x != x or x < 0.0:
        return math.nan
    if x == 0.0:
        return -math.inf
    if x == math.inf:
        return x
    m, e = math.frexp(x)  # m ∈ [0.5, 1)
    if m < 0.7071067811865476:
        m = m * 2.0
        e -= 1
    f = m - 1.0  # exact (Sterbenz)
    s = f / (2.0 + f)
    z = s * s
    # 2·atanh(s) = 2s + 2s³·(1/3 + z/5 + z²/7 + …)
    p = 1.0 / 25.0
    p = 1.0 / 23.0 + z * p
    p = 1.0 / 21.0 + z * p
    p = 1.0 / 19.0 + z * p
    p = 1.0 / 17.0 + z * p
    p = 1.0 / 15.0 + z * p
    p = 1.0 / 13.0 + z * p
    p = 1.0 / 11.0 + z * p
    p = 1.0 / 9.0 + z * p
    p = 1.0 / 7.0 + z * p
    p = 1.0 / 5.0 + z * p
    p = 1.0 / 3.0 + z * p
    # ln m = f − s·(f − 2·z·p·… ) written so that the large term f is added last:
    # 2s = f − s·f exactly in real numbers (since 2s = f·(2/(2+f)) = f − s·f).
    log_m = f - s * f + 2.0 * s * z * p
    ke = float(e)
    return ke * LN2_HI + (log_m + ke * LN2_LO)


@numba.njit(cache=True)
def tanh(x):
    """tanh x = expm1(2|x|) / (expm1(2|x|) + 2), with the sign of x; ±1 beyond |x| = 22."""
    a = abs(x)
    if a != a:
        return x
    if a > 22.0:
        t = 1.0
    elif a < 1e-9:
        return x
    else:
        e = expm1(2.0 * a)
        t = e / (e + 2.0)
    return t if x >= 0.0 else -t


# --------------------------------------------------------------------------------------------
# sin, cos
# --------------------------------------------------------------------------------------------
@numba.njit(cache=True, inline="always")
def _sin_kernel(r):
    """sin r for |r| ≤ π/4: the Taylor series to r¹⁷ (the next term < 5·10⁻¹⁹)."""
    z = r * r
    p = -_F[17]
    p = _F[15] + z * p
    p = -_F[13] + z * p
    p = _F[11] + z * p
    p = -_F[9] + z * p
    p = _F[7] + z * p
    p = -_F[5] + z * p
    p = _F[3] + z * p
    return r - r * z * p


@numba.njit(cache=True, inline="always")
def _cos_kernel(r):
    """cos r for |r| ≤ π/4: the Taylor series to r¹⁸ (the next term < 5·10⁻²⁰)."""
    z = r * r
    p = _F[18]
    p = -_F[16] + z * p
    p = _F[14] + z * p
    p = -_F[12] + z * p
    p = _F[10] + z * p
    p = -_F[8] + z * p
    p = _F[6] + z * p
    p = -_F[4] + z * p
    # cos r = 1 − z/2 + z²·(1/24 − …): the small part first, 1 − z/2 last
    h = 0.5 * z
    w = 1.0 - h
    return w + (((1.0 - w) - h) + z * z * (-p))


@numba.njit(cache=True, inline="always")
def _reduce(x):
    """(r, k mod 4) with x = k·π/2 + r, |r| ≲ π/4 (Cody–Waite, three parts of π/2)."""
    if -QUARTER_PI <= x <= QUARTER_PI:
        return x, 0
    k = math.floor(x * TWO_OVER_PI + 0.5)
    r = ((x - k * PIO2_1) - k * PIO2_2) - k * PIO2_3
    q = int(k - 4.0 * math.floor(k * 0.25))
    return r, q


@numba.njit(cache=True)
def sincos(x):
    """(sin x, cos x) from one reduction."""
    if x != x or x == math.inf or x == -math.inf:
        return math.nan, math.nan
    r, q = _reduce(x)
    s = _sin_kernel(r)
    c = _cos_kernel(r)
    if q == 0:
        return s, c
    if q == 1:
        return c, -s
    if q == 2:
        return -s, -c
    return -c, s


@numba.njit(cache=True)
def sin(x):
    """sin x."""
    return sincos(x)[0]


@numba.njit(cache=True)
def cos(x):
    """cos x."""
    return sincos(x)[1]


# --------------------------------------------------------------------------------------------
# atan, acos, integer powers
# --------------------------------------------------------------------------------------------
_TAN_PI_8 = 0.41421356237309503  # √2 − 1
_TAN_PI_16 = 0.198912367379658


@numba.njit(cache=True, inline="always")
def _atan_kernel(t):
    """atan t for |t| ≤ tan(π/16) ≈ 0.199: the series to t²⁵ (the next term < 10⁻¹⁹·t)."""
    z = t * t
    p = 1.0 / 25.0
    for n in range(23, 1, -2):
        p = 1.0 / n - z * p
    return t - t * z * p


@numba.njit(cache=True)
def atan(x):
    """atan x: by symmetry t = |x|; atan t = π/2 − atan(1/t) beyond 1; then atan t = π/8 +
    atan((t − tan π/8) / (1 + t·tan π/8)) above tan(π/16); the series below."""
    if x != x:
        return x
    t = abs(x)
    base = 0.0
    flip = False
    if t > 1.0:
        t = 1.0 / t
        flip = True
    if t > _TAN_PI_16:
        # the identity atan t = π/8 + atan((t − c) / (1 + t·c)) with c = tan(π/8)
        t2 = (t - _TAN_PI_8) / (1.0 + t * _TAN_PI_8)
        base = 0.39269908169872414  # π/8
        if t2 > _TAN_PI_16:  # t ∈ (tan 3π/16, 1]: once more, about π/4
            t2 = (t - 1.0) / (1.0 + t)
            base = QUARTER_PI
        t = t2
    a = base + _atan_kernel(t)
    if flip:
        a = HALF_PI - a
    return a if x >= 0.0 else -a


@numba.njit(cache=True)
def acos(x):
    """acos x for x ∈ [−1, 1]: 2·atan(√((1 − x)/(1 + x))); NaN outside."""
    if not -1.0 <= x <= 1.0:
        return math.nan
    if x == -1.0:
        return PI
    return 2.0 * atan(math.sqrt((1.0 - x) / (1.0 + x)))


@numba.njit(cache=True)
def powi(x, n):
    """xⁿ for an integer n ≥ 0 by binary powering (the same multiplications on every CPU)."""
    result = 1.0
    base = x
    while n > 0:
        if n & 1:
            result *= base
        base *= base
        n >>= 1
    return result


# --------------------------------------------------------------------------------------------
# Sums
# --------------------------------------------------------------------------------------------
@numba.njit(cache=True)
def dot(x, y):
    """Σᵢ xᵢ·yᵢ, summed in index order."""
    acc = 0.0
    for i in range(x.shape[0]):
        acc += x[i] * y[i]
    return acc


@numba.njit(cache=True)
def sum_sq(x):
    """Σᵢ xᵢ², summed in index order."""
    return dot(x, x)


@numba.njit(cache=True)
def norm(x):
    """The Euclidean norm √(Σᵢ xᵢ²), summed in index order."""
    return math.sqrt(sum_sq(x))


@numba.njit(cache=True)
def mat_vec(a, x):
    """a·x for a (m, n) and x (n,): each row summed in index order."""
    m, n = a.shape
    out = np.zeros(m)
    for i in range(m):
        acc = 0.0
        for j in range(n):
            acc += a[i, j] * x[j]
        out[i] = acc
    return out


@numba.njit(cache=True)
def mat_mul(a, b):
    """a·b for a (m, k) and b (k, n): each entry summed over k in index order."""
    m, kk = a.shape
    n = b.shape[1]
    out = np.zeros((m, n))
    for i in range(m):
        for j in range(n):
            acc = 0.0
            for k in range(kk):
                acc += a[i, k] * b[k, j]
            out[i, j] = acc
    return out


@numba.njit(cache=True)
def moving_mean(x, window):
    """The means of the ``window`` consecutive values starting at 0, 1, …, n − window (the
    ``"valid"`` part of a moving average): :func:`moving_sum` over ``window``."""
    return moving_sum(x, window) / window


@numba.njit(cache=True)
def moving_sum(x, window):
    """The sums of the ``window`` consecutive values starting at 0, 1, …, n − window, each in
    index order."""
    n = x.shape[0] - window + 1
    out = np.zeros(max(n, 0))
    for i in range(n):
        acc = 0.0
        for j in range(window):
            acc += x[i + j]
        out[i] = acc
    return out


@numba.njit(cache=True)
def correlation(x, y):
    """Pearson's correlation of x and y (n,): Σ(x − x̄)(y − ȳ) / √(Σ(x − x̄)²·Σ(y − ȳ)²), every
    sum in index order; NaN when either has no spread."""
    n = x.shape[0]
    mx = 0.0
    my = 0.0
    for i in range(n):
        mx += x[i]
        my += y[i]
    mx /= n
    my /= n
    sxy = 0.0
    sxx = 0.0
    syy = 0.0
    for i in range(n):
        dx = x[i] - mx
        dy = y[i] - my
        sxy += dx * dy
        sxx += dx * dx
        syy += dy * dy
    if sxx == 0.0 or syy == 0.0:
        return math.nan
    return sxy / math.sqrt(sxx * syy)


# --------------------------------------------------------------------------------------------
# Normal draws
# --------------------------------------------------------------------------------------------
# Wichura's rational approximations of the normal quantile (Algorithm AS 241, Applied Statistics
# 37:477–484, 1988; "PPND16", about 1 part in 10¹⁶): numerator and denominator coefficients, the
# constant term first, for the centre (|p − ½| ≤ 0.425), the near tail (r = √(−ln p) ≤ 5) and
# the far tail.
_CENTRE_NUM = (
    3.3871328727963666080e0, 1.3314166789178437745e2, 1.9715909503065514427e3,
    1.3731693765509461125e4, 4.5921953931549871457e4, 6.7265770927008700853e4,
    3.3430575583588128105e4, 2.5090809287301226727e3,
)  # fmt: skip
_CENTRE_DEN = (
    1.0, 4.2313330701600911252e1, 6.8718700749205790830e2, 5.3941960214247511077e3,
    2.1213794301586595867e4, 3.9307895800092710610e4, 2.8729085735721942674e4,
    5.2264952788528545610e3,
)  # fmt: skip
_NEAR_NUM = (
    1.42343711074968357734e0, 4.63033784615654529590e0, 5.76949722146069140550e0,
    3.64784832476320460504e0, 1.27045825245236838258e0, 2.41780725177450611770e-1,
    2.27238449892691845833e-2, 7.74545014278341407640e-4,
)  # fmt: skip
_NEAR_DEN = (
    1.0, 2.05319162663775882187e0, 1.67638483018380384940e0, 6.89767334985100004550e-1,
    1.48103976427480074590e-1, 1.51986665636164571966e-2, 5.47593808499534494600e-4,
    1.05075007164441684324e-9,
)  # fmt: skip
_FAR_NUM = (
    6.65790464350110377720e0, 5.46378491116411436990e0, 1.78482653991729133580e0,
    2.96560571828504891230e-1, 2.65321895265761230930e-2, 1.24266094738807843860e-3,
    2.71155556874348757815e-5, 2.01033439929228813265e-7,
)  # fmt: skip
_FAR_DEN = (
    1.0, 5.99832206555887937690e-1, 1.36929880922735805310e-1, 1.48753612908506148525e-2,
    7.86869131145613259100e-4, 1.84631831751005468180e-5, 1.42151175831644588870e-7,
    2.04426310338993978564e-15,
)  # fmt: skip


@numba.njit(cache=True, inline="always")
def _ratio(num, den, r):
    """num(r)/den(r) for two polynomials of degree 7 (Horner, the highest coefficient first)."""
    p = num[7]
    q = den[7]
    for i in range(6, -1, -1):
        p = p * r + num[i]
        q = q * r + den[i]
    return p / q


@numba.njit(cache=True)
def normal_quantile(p):
    """Φ⁻¹(p) for 0 < p < 1 (AS 241, to about 1 part in 10¹⁶); ±inf at 0 and 1, NaN outside."""
    if not 0.0 <= p <= 1.0:
        return math.nan
    q = p - 0.5
    if abs(q) <= 0.425:
        return q * _ratio(_CENTRE_NUM, _CENTRE_DEN, 0.180625 - q * q)
    r = p if q < 0.0 else 1.0 - p
    if r == 0.0:
        return -math.inf if q < 0.0 else math.inf
    r = math.sqrt(-log(r))
    z = _ratio(_NEAR_NUM, _NEAR_DEN, r - 1.6) if r <= 5.0 else _ratio(_FAR_NUM, _FAR_DEN, r - 5.0)
    return -z if q < 0.0 else z


_TWO_M54 = 2.0**-54


@numba.njit(cache=True)
def normals_from_words(words, out):
    """Fill ``out`` (n,) with standard normals, one from each 64-bit word of ``words`` (n,).

    A word w gives the lower-tail probability q = (2·⌊w/2¹²⌋ + 1)·2⁻⁵⁴ ∈ (0, ½), exactly (the
    middle of one of 2⁵² equal bins), and the sign bit s = ⌊w/2¹¹⌋ mod 2: the normal is
    ±|Φ⁻¹(q)| (:func:`normal_quantile`), symmetric by construction. |z| ≤ −Φ⁻¹(2⁻⁵⁴) ≈ 8.3.
    """
    for i in range(out.shape[0]):
        w = words[i]
        k = w >> np.uint64(12)
        q = (2.0 * float(k) + 1.0) * _TWO_M54
        z = normal_quantile(q)  # < 0
        out[i] = z if (w >> np.uint64(11)) & np.uint64(1) else -z


def standard_normal(rng: np.random.Generator, size=None, out: np.ndarray | None = None):
    """Standard normals drawn from ``rng``, the same bytes on every CPU: the inverse of the normal
    distribution function at one raw 64-bit word of ``rng``'s bit generator each
    (:func:`normals_from_words`), so n draws in any number of pieces are the numbers of one draw
    of n.

    In place of ``rng.standard_normal(size)`` (or ``rng.standard_normal(out=out)``, for a
    C-contiguous float64 ``out``): the numbers differ from numpy's, their distribution does not.
    ``size=None`` and no ``out``: one float.
    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    if out is not None:
        if size is not None:
            raise ValueError("give size or out, not both")
        if not (
            isinstance(out, np.ndarray)
            and out.dtype == np.float64
            and out.flags.c_contiguous
            and out.flags.writeable
        ):
            raise ValueError("out must be a writeable C-contiguous float64 array")
        flat = out.reshape(-1)
    else:
        shape = () if size is None else (size,) if np.ndim(size) == 0 else tuple(size)
        if any(isinstance(s, bool) or not isinstance(s, int | np.integer) or s < 0 for s in shape):
            raise ValueError(f"size must be None, a count or a shape of counts >= 0, got {size!r}")
        flat = np.empty(int(np.prod(shape, dtype=np.int64)))
    n = flat.shape[0]
    if n:
        normals_from_words(rng.bit_generator.random_raw(n), flat)
    if out is not None:
        return out
    return float(flat[0]) if size is None else flat.reshape(shape)


# --------------------------------------------------------------------------------------------
# Student's t quantile
# --------------------------------------------------------------------------------------------
@numba.njit(cache=True)
def _t_central(t, df):
    """A(t|ν) = P(|T| ≤ t) for t ≥ 0 and an integer ν = ``df`` ≥ 1 (Abramowitz & Stegun
    26.7.3–4: with θ = atan(t/√ν), finite sums of powers of cos θ)."""
    theta = atan(t / math.sqrt(float(df)))
    s, c = sincos(theta)
    c2 = c * c
    # The sums nested from the inside out (Horner): 1 + c²·(k−1)/k·(1 + c²·(k+1)/(k+2)·(…)).
    acc = 1.0
    for k in range(df - 2, 1, -2):
        acc = 1.0 + c2 * ((k - 1.0) / k) * acc
    if df % 2 == 1:
        # A = (2/π)·(θ + sin θ·(cos θ + (2/3)·cos³θ + (2·4)/(3·5)·cos⁵θ + …)), to cos^(ν−2)θ
        return (2.0 / PI) * (theta + (s * c * acc if df > 1 else 0.0))
    # A = sin θ·(1 + (1/2)·cos²θ + (1·3)/(2·4)·cos⁴θ + …), to cos^(ν−2)θ
    return s * acc


@numba.njit(cache=True)
def t_cdf(t, df):
    """P(T ≤ t) for Student's t with an integer ``df`` ≥ 1 degrees of freedom."""
    a = _t_central(abs(t), df)
    return 0.5 + 0.5 * a if t >= 0.0 else 0.5 - 0.5 * a


@numba.njit(cache=True)
def t_quantile(p, df):
    """The ``p`` quantile (0 < p < 1) of Student's t with an integer ``df`` ≥ 1: the t ≥ 0 with
    P(|T| ≤ t) = |2p − 1| by bisection to the last bit, with the sign of p − ½ (so the quantiles
    of p and 1 − p are exact negatives). Within 10⁻¹² of the exact value for ν ≤ 5 000 and
    p ∈ [10⁻⁶, 1 − 10⁻⁶]."""
    if not 0.0 < p < 1.0 or df < 1:
        return math.nan
    if p == 0.5:
        return 0.0
    target = 2.0 * p - 1.0 if p > 0.5 else 1.0 - 2.0 * p
    lo = 0.0
    hi = 1.0
    while _t_central(hi, df) < target:
        lo = hi
        hi *= 2.0
    for _ in range(2100):
        mid = 0.5 * (lo + hi)
        if mid <= lo or mid >= hi:
            break
        if _t_central(mid, df) < target:
            lo = mid
        else:
            hi = mid
    t = hi if _t_central(hi, df) - target <= target - _t_central(lo, df) else lo
    return t if p > 0.5 else -t
