"""The competition's generalized MDPs: wind parameters, training tables and the sampler (§5).

* **2008 (static):** ``(p1, p2)`` in [−1, 1]; wind_N = 5·p1, wind_E = 5·p2.
* **2009 (sinusoidal):** per axis (north, east) ``(maxStr, hz, phase, center)`` in [0, 1];
  A = 5·maxStr − 5·center, Ω = 2π·10·hz rad/s, φ = 2π·phase, C = 5·center,
  wind(τ) = A·sin(Ω·τ + φ) + C.

Named MDPs are ``"2009-<i>"`` and ``"2008-<i>"`` (i = 0…9, the training tables), ``"none"``,
and ``"sampled-<year>-<seed>"``: the MDP that :func:`sample_mdp` draws with
``np.random.default_rng(seed)`` — the generalized task's unseen winds, by a name a unit key and a
JSON file can hold (:func:`sampled_name`). The paper's setting is ``"2009-1"`` (:data:`PAPER_MDP`).
Every learner's configuration takes any of these names or a parameter vector
(:func:`check_mdp`).

Imports: numpy, :mod:`pisrl.portable` and the package's data files only.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from functools import cache
from importlib import resources

import numpy as np

from pisrl import portable

WIND_MAX = 5.0  # m/s
PAPER_MDP = "2009-1"
YEARS = (2008, 2009)


@dataclass(frozen=True)
class Wind:
    """A wind setting: ``year`` (2008, 2009, or 0 for no wind) and its parameter vector."""

    year: int
    params: tuple[float, ...]
    name: str | None = None

    def __post_init__(self):
        check_params(self.year, self.params)

    @property
    def coefficients(self) -> np.ndarray:
        """(A_N, Ω_N, φ_N, C_N, A_E, Ω_E, φ_E, C_E) for the simulator's kernels."""
        c = np.zeros(8)
        if self.year == 2008:
            c[3] = WIND_MAX * self.params[0]
            c[7] = WIND_MAX * self.params[1]
        elif self.year == 2009:
            for axis in range(2):
                max_str, hz, phase, center = self.params[4 * axis : 4 * axis + 4]
                c[4 * axis + 0] = WIND_MAX * max_str - WIND_MAX * center
                c[4 * axis + 1] = 2.0 * math.pi * 10.0 * hz
                c[4 * axis + 2] = 2.0 * math.pi * phase
                c[4 * axis + 3] = WIND_MAX * center
        return c

    def label(self) -> str:
        if self.name is not None:
            return self.name
        return "none" if self.year == 0 else f"{self.year}:{list(self.params)}"


def check_params(year: int, params) -> None:
    """Raise a ValueError naming the allowed range when ``params`` is not a valid wind."""
    if year == 0:
        if len(params) != 0:
            raise ValueError("no-wind settings take no parameters")
        return
    if year not in YEARS:
        raise ValueError(f"wind year must be 2008 or 2009, got {year!r}")
    size, lo = (2, -1.0) if year == 2008 else (8, 0.0)
    if len(params) != size:
        raise ValueError(f"a {year} wind has {size} parameters, got {len(params)}")
    arr = np.asarray(params, dtype=np.float64)
    bad = ~np.isfinite(arr) | (arr < lo) | (arr > 1.0)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(
            f"wind parameter {i} of a {year} wind must be in [{lo:g}, 1], got {arr[i]!r}"
        )


@cache
def _tables() -> dict:
    with resources.files("pisrl.sim").joinpath("data/competition-mdps.json").open() as f:
        return json.load(f)


def training_mdps(year: int) -> list[tuple[float, ...]]:
    """The ten training MDPs of the competition of ``year`` (2008 or 2009), as parameter tuples."""
    if year not in YEARS:
        raise ValueError(f"year must be 2008 or 2009, got {year!r}")
    return [tuple(map(float, row)) for row in _tables()[str(year)]["training"]]


def competition_mdp(year: int, index: int) -> Wind:
    """Training MDP ``index`` (0…9) of the competition of ``year`` (2008 or 2009)."""
    table = training_mdps(year)
    if isinstance(index, bool) or not isinstance(index, int | np.integer):
        raise TypeError(f"MDP index must be an integer in [0, {len(table) - 1}], got {index!r}")
    if not 0 <= index < len(table):
        raise ValueError(f"MDP index must be in [0, {len(table) - 1}], got {index}")
    return Wind(year, table[index], name=f"{year}-{index}")


def mdp_names() -> list[str]:
    """The fixed MDP names (the sampled ones, ``sampled-<year>-<seed>``, take any seed)."""
    return ["none"] + [f"{y}-{i}" for y in YEARS for i in range(len(training_mdps(y)))]


SAMPLED = "sampled"


def sampled_name(year: int, seed: int) -> str:
    """The name of the MDP :func:`sample_mdp` draws from ``np.random.default_rng(seed)``."""
    if year not in YEARS:
        raise ValueError(f"year must be 2008 or 2009, got {year!r}")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    return f"{SAMPLED}-{year}-{int(seed)}"


@cache
def _sampled(year: int, seed: int) -> Wind:
    wind = sample_mdp(np.random.default_rng(seed), year)
    return Wind(wind.year, wind.params, name=sampled_name(year, seed))


def by_name(name: str) -> Wind:
    """A named MDP: ``"none"``, ``"2008-<i>"`` or ``"2009-<i>"`` with i in 0…9, or
    ``"sampled-<year>-<seed>"`` (:func:`sample_mdp` with ``np.random.default_rng(seed)``)."""
    if name == "none":
        return Wind(0, (), name="none")
    head, sep, rest = name.partition("-")
    if head == SAMPLED and sep:
        year, sep, seed = rest.partition("-")
        if sep and year.isdigit() and seed.isdigit() and int(year) in YEARS:
            return _sampled(int(year), int(seed))
    elif sep and head.isdigit() and rest.isdigit() and int(head) in YEARS:
        return competition_mdp(int(head), int(rest))
    raise ValueError(
        f"unknown MDP name {name!r}; known names: 'none', '2008-0'…'2008-9', '2009-0'…'2009-9', "
        "'sampled-2008-<seed>', 'sampled-2009-<seed>' (seed an integer >= 0)"
    )


def check_mdp(mdp, name: str = "mdp"):
    """``mdp`` in the form a configuration keeps and a JSON file holds: a name (any of
    :func:`by_name`'s) as it is, a 2008 pair or a 2009 8-vector as a tuple of floats. A
    :class:`Wind` gives its name, or its parameters when it has none. Anything else is a
    ``TypeError`` or ``ValueError`` that names ``name``."""
    if isinstance(mdp, Wind):
        mdp = mdp.name if mdp.name is not None else mdp.params
    try:
        wind = as_wind_object(mdp)
    except (TypeError, ValueError) as err:
        raise type(err)(f"{name}: {err}") from None
    if isinstance(mdp, str):
        return mdp
    if wind.year == 0:
        return "none"
    return tuple(float(x) for x in wind.params)


def as_wind_object(wind) -> Wind:
    """Interpret ``None``, a name, a 2008 pair, a 2009 8-vector or a :class:`Wind`."""
    if wind is None:
        return Wind(0, ())
    if isinstance(wind, Wind):
        return wind
    if isinstance(wind, str):
        return by_name(wind)
    allowed = (
        "wind must be None, an MDP name ('2009-1'), a Wind, a 2008 pair (p1, p2) in [-1, 1] or a "
        "2009 8-vector in [0, 1]"
    )
    try:
        arr = np.asarray(wind)
    except (TypeError, ValueError) as err:  # ragged sequences
        raise ValueError(f"{allowed}; got {wind!r}") from err
    if isinstance(wind, bool | np.bool_) or arr.dtype == object or arr.dtype.kind not in "iuf":
        raise TypeError(f"{allowed}; got {type(wind).__name__} {wind!r}")
    if arr.ndim != 1:  # a (1, 8) or (2, 4) array is not silently flattened
        raise ValueError(f"{allowed}: a one-dimensional vector; got shape {arr.shape}")
    arr = arr.astype(np.float64)
    if arr.size == 2:
        return Wind(2008, tuple(map(float, arr)))
    if arr.size == 8:
        return Wind(2009, tuple(map(float, arr)))
    raise ValueError(f"{allowed}; got {arr.size} values")


def check_wind(wind, name: str = "wind"):
    """``wind`` unchanged if :func:`as_wind_object` accepts it; otherwise the same error class
    (``ValueError``/``TypeError``) with a message that names ``name``."""
    try:
        as_wind_object(wind)
    except (TypeError, ValueError) as err:
        raise type(err)(f"{name}: {err}") from None
    return wind


# Mixture of the north parameters: (weight, mean, std).
_NORTH_MIXTURE = ((0.5, 0.0, 0.3), (0.25, -0.7, 0.1), (0.25, 0.8, 0.2))


def _north_parameter(rng: np.random.Generator, year: int) -> float:
    weights = [w for w, _, _ in _NORTH_MIXTURE]
    _, mean, std = _NORTH_MIXTURE[rng.choice(len(_NORTH_MIXTURE), p=weights)]
    while True:
        x = mean + std * portable.standard_normal(rng)
        if -1.0 <= x <= 1.0:  # the parameter range: [-1, 1] (2008), |x| in [0, 1] (2009)
            return float(abs(x) if year == 2009 else x)


def sample_mdp(rng: np.random.Generator, year: int = 2009) -> Wind:
    """A new MDP drawn from the competition's distribution.

    Every north parameter is x (2008) or ``|x|`` (2009) with x from the mixture ½ N(0, 0.3),
    ¼ N(−0.7, 0.1), ¼ N(0.8, 0.2), redrawn from the same component until it lies in the range;
    every east parameter is uniform on its range.
    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    if year == 2008:
        return Wind(2008, (_north_parameter(rng, 2008), float(rng.uniform(-1.0, 1.0))))
    if year == 2009:
        north = tuple(_north_parameter(rng, 2009) for _ in range(4))
        east = tuple(float(rng.uniform(0.0, 1.0)) for _ in range(4))
        return Wind(2009, north + east)
    raise ValueError(f"year must be 2008 or 2009, got {year!r}")
