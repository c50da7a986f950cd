"""Checks at the boundary between Python callers and the compiled code.

Every public function, configuration and wrapper of a compiled kernel validates its arguments
here, so that a wrong type gives a ``TypeError`` and a wrong value, size or shape a
``ValueError``, each naming the parameter and what it accepts, before any compiled loop runs.
Inside the compiled loops nothing is checked again: they only ever see arrays of the sizes
checked here.

* :func:`boolean`, :func:`integer`, :func:`real` — scalars (a ``bool`` is not an integer here,
  the string ``"False"`` is not a boolean, NaN is not a real in any range);
* :func:`array` — an array of a given shape (``None`` for any length along an axis), dtype
  float64 or int64, C-contiguous, finite unless told otherwise; ``out=True`` for an array the
  kernel writes into (it must already be that exact array: never a converted copy);
* :func:`compiled_with_checks` — makes a compiled kernel checked when Python calls it and
  unchanged when compiled code calls it.

The configurations (PI-SRL's :mod:`pisrl.algorithm.config`, the comparators') check their fields
with the ``field_*`` functions: :func:`field_real`, :func:`field_integer`, :func:`field_boolean`
and :func:`field_choice` read ``config.<name>``, store the value converted (optionally) and raise
:func:`field_error`, a ``ValueError`` naming ``<Class>.<name>`` and what it accepts;
:func:`from_mapping` builds a configuration from its JSON dict.

Imports: numpy, numba and the standard library only (no other module of the package).
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import math
from collections.abc import Callable, Mapping, Sequence

import numpy as np
from numba.extending import overload

__all__ = [
    "array",
    "boolean",
    "compiled_with_checks",
    "field_boolean",
    "field_choice",
    "field_error",
    "field_integer",
    "field_real",
    "from_mapping",
    "integer",
    "real",
]


def boolean(value, name: str) -> bool:
    """``value`` if it is ``True`` or ``False`` (numpy's too); ``TypeError`` otherwise."""
    if isinstance(value, bool | np.bool_):
        return bool(value)
    raise TypeError(f"{name} must be True or False, got {value!r}")


def _range_text(lo, hi, lo_open: bool = False, hi_open: bool = False) -> str:
    lo, hi = (f"{x:g}" if isinstance(x, float) else x for x in (lo, hi))
    if lo is not None and hi is not None:
        return f"in {'(' if lo_open else '['}{lo}, {hi}{')' if hi_open else ']'}"
    if lo is not None:
        return f"{'>' if lo_open else '>='} {lo}"
    if hi is not None:
        return f"{'<' if hi_open else '<='} {hi}"
    return "finite"


def integer(value, name: str, lo: int | None = None, hi: int | None = None) -> int:
    """``value`` as an ``int`` if it is an integer (not a bool) in ``[lo, hi]``.

    ``TypeError`` for a non-integer (``2.0`` and ``"2"`` included), ``ValueError`` outside the
    range; either names ``name`` and the range.
    """
    allowed = _range_text(lo, hi) if (lo is not None or hi is not None) else "any integer"
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer):
        raise TypeError(f"{name} must be an integer {allowed}, got {value!r}")
    value = int(value)
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise ValueError(f"{name} must be an integer {allowed}, got {value}")
    return value


def real(
    value,
    name: str,
    lo: float | None = None,
    hi: float | None = None,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
) -> float:
    """``value`` as a ``float`` if it is a finite real number in the range (bounds inclusive
    unless ``lo_open`` / ``hi_open``); ``TypeError`` for a non-number or a bool, ``ValueError``
    for NaN, ±inf or a value outside the range."""
    allowed = _range_text(lo, hi, lo_open, hi_open)
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | float | np.number):
        raise TypeError(f"{name} must be a real number {allowed}, got {value!r}")
    if isinstance(value, complex | np.complexfloating):
        raise TypeError(f"{name} must be a real number {allowed}, got {value!r}")
    x = float(value)
    if not math.isfinite(x):
        raise ValueError(f"{name} must be a finite number {allowed}, got {x}")
    if (lo is not None and (x < lo or (lo_open and x == lo))) or (
        hi is not None and (x > hi or (hi_open and x == hi))
    ):
        raise ValueError(f"{name} must be {allowed}, got {x!r}")
    return x


def _shape_text(shape: Sequence[int | None]) -> str:
    parts = ["n" if s is None else str(s) for s in shape]
    return "(" + ", ".join(parts) + ("," if len(parts) == 1 else "") + ")"


def array(
    value,
    name: str,
    shape: Sequence[int | None] | None,
    *,
    dtype=np.float64,
    finite: bool = True,
    bound: float | None = None,
    out: bool = False,
    what: str = "",
) -> np.ndarray:
    """``value`` as a C-contiguous array of ``dtype`` and ``shape`` (``None``: any length along
    that axis; ``shape=None``: any shape, for a caller that checks it itself).

    An input (``out=False``) may be any array-like that converts without loss of kind (a float
    array for ``dtype=np.int64`` does not); it is returned converted, not copied when it already
    fits. An output (``out=True``) must already be a writeable ``numpy.ndarray`` of exactly that
    dtype, C-contiguous, since the kernel writes into it. ``finite`` rejects NaN and ±inf,
    ``bound`` any value of larger magnitude.
    ``what`` is appended to the messages (e.g. what the rows mean).
    """
    dtype = np.dtype(dtype)

    def wrong(got: str, kind=ValueError, written: bool = False) -> Exception:
        # The message is built only on failure: the checks run on every call from Python.
        expected = f"array of dtype {dtype}" + (
            "" if shape is None else f" and shape {_shape_text(shape)}"
        )
        where = " (it is written in place)" if written else ""
        tail = f" ({what})" if what else ""
        prefix = "a writeable, C-contiguous " if written else "an "
        return kind(f"{name} must be {prefix}{expected}{tail}{where}, got {got}")

    if out:
        if not isinstance(value, np.ndarray):
            raise wrong(type(value).__name__, TypeError, written=True)
        flags = value.flags
        if value.dtype != dtype or not flags.c_contiguous or not flags.writeable:
            state = ("" if flags.writeable else "read-only ") + (
                "" if flags.c_contiguous else "non-contiguous "
            )
            raise wrong(f"a {state}{value.dtype} array", written=True)
        arr = value
    elif isinstance(value, np.ndarray) and value.dtype == dtype and value.flags.c_contiguous:
        arr = value  # the common case, without a conversion
    else:
        if isinstance(value, str | bytes | dict | set) or value is None:
            raise wrong(type(value).__name__, TypeError)
        try:
            raw = np.asarray(value)
        except (TypeError, ValueError) as err:
            raise wrong(repr(value), TypeError) from err
        if raw.dtype == object or raw.dtype.kind not in "biuf":
            raise wrong(f"an array of dtype {raw.dtype}", TypeError)
        if dtype.kind in "iu" and raw.dtype.kind == "f":
            raise wrong(f"floats ({raw.dtype})", TypeError)
        arr = np.ascontiguousarray(raw, dtype=dtype)
    if shape is not None and (
        arr.ndim != len(shape)
        or any(s is not None and n != s for n, s in zip(arr.shape, shape, strict=True))
    ):
        raise wrong(f"shape {arr.shape}")
    if finite and dtype.kind == "f" and not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite (no NaN or inf)" + (f" ({what})" if what else ""))
    if bound is not None and arr.size:
        largest = np.abs(arr).max()
        if largest > bound:
            raise ValueError(
                f"{name} must lie in [-{bound:g}, {bound:g}]"
                + (f" ({what})" if what else "")
                + f", got a value of magnitude {largest:g}"
            )
    return arr


def compiled_with_checks(kernel, check: Callable) -> Callable:
    """A Python function that runs ``check(*args)`` and then ``kernel`` on what it returns.

    ``kernel`` is a ``numba.njit`` dispatcher; ``check`` takes the kernel's arguments and returns
    them validated (raising ``TypeError``/``ValueError`` naming the parameter). Compiled code that
    calls the returned function compiles ``kernel``'s own source instead (a numba overload, inlined
    if the kernel was ``inline="always"``): no check in the compiled loops, the same numbers. The
    unchecked kernel stays reachable as ``.kernel`` for Python code that has checked already.
    """
    py_func = kernel.py_func
    signature = inspect.signature(py_func)

    n_params = len(signature.parameters)

    @functools.wraps(py_func)
    def checked(*args, **kwargs):
        if kwargs or len(args) != n_params:
            args = signature.bind(*args, **kwargs).args  # TypeError naming a missing argument
        return kernel(*check(*args))

    def implementation(*args):
        return py_func

    # numba matches the overload's signature against the implementation's.
    implementation.__signature__ = signature
    inline = kernel.targetoptions.get("inline", "never")
    overload(checked, inline=inline)(implementation)
    checked.kernel = kernel
    return checked


# ---------------------------------------------------------------------------------------------
# The fields of a configuration
# ---------------------------------------------------------------------------------------------
def field_error(config, name: str, allowed: str, value) -> ValueError:
    """The error of the field ``name`` of a configuration: ``ValueError("<Class>.<name> must be
    <allowed>, got <value>")``. Always a ``ValueError``: a configuration is read from JSON, where a
    value of the wrong type is a wrong value."""
    return ValueError(f"{type(config).__name__}.{name} must be {allowed}, got {value!r}")


def _bounds_text(lo, hi, lo_open: bool = False, hi_open: bool = False) -> str:
    """A configuration field's range, its bounds written exactly (``(0.0, 10.0]``, ``>= 1``)."""
    exact = [
        None if b is None else str(float(b) if isinstance(b, float) else int(b)) for b in (lo, hi)
    ]
    return _range_text(*exact, lo_open, hi_open) if lo is not None or hi is not None else ""


def field_integer(config, name: str, lo=None, hi=None, *, convert: bool = True) -> int:
    """Check that the field ``name`` of the (frozen) ``config`` is an integer (not a bool) in
    ``[lo, hi]`` (``None``: unbounded), else :func:`field_error`; with ``convert`` a numpy
    integer is stored back as an ``int``. Returns the value as an ``int``."""
    value = getattr(config, name)
    allowed = _bounds_text(lo, hi)
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer):
        raise field_error(config, name, f"an integer {allowed}".rstrip(), value)
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise field_error(config, name, allowed, value)
    if convert:
        object.__setattr__(config, name, int(value))
    return int(value)


def field_real(
    config,
    name: str,
    lo=None,
    hi=None,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
    convert: bool = True,
) -> float:
    """Check that the field ``name`` of the (frozen) ``config`` is a finite real number (not a
    bool) in the range (bounds inclusive unless ``lo_open``/``hi_open``), else
    :func:`field_error`; with ``convert`` it is stored back as a ``float``. Returns it as one."""
    value = getattr(config, name)
    allowed = _bounds_text(lo, hi, lo_open, hi_open) or "finite"
    if isinstance(value, bool | np.bool_) or not isinstance(
        value, int | float | np.integer | np.floating
    ):
        raise field_error(config, name, f"a number {allowed}", value)
    x = float(value)
    if not math.isfinite(x) or (
        (lo is not None and (x < lo or (lo_open and x == lo)))
        or (hi is not None and (x > hi or (hi_open and x == hi)))
    ):
        raise field_error(config, name, allowed, value)
    if convert:
        object.__setattr__(config, name, x)
    return x


def field_boolean(config, name: str, *, convert: bool = True) -> bool:
    """Check that the field ``name`` of ``config`` is ``True`` or ``False`` (numpy's too), else
    :func:`field_error`; with ``convert`` it is stored back as a ``bool``."""
    value = getattr(config, name)
    if not isinstance(value, bool | np.bool_):
        raise field_error(config, name, "True or False", value)
    if convert:
        object.__setattr__(config, name, bool(value))
    return bool(value)


def field_choice(config, name: str, choices: Sequence) -> None:
    """Check that the field ``name`` of ``config`` is one of ``choices``, else
    :func:`field_error`."""
    value = getattr(config, name)
    if value not in choices:
        raise field_error(config, name, f"one of {tuple(choices)}", value)


def from_mapping(cls, d: Mapping):
    """``cls(**d)`` for the configuration dataclass ``cls``, once ``d`` is known to be a dict
    that names only fields of ``cls`` (``TypeError`` for another object, ``ValueError`` naming
    the unknown parameters and the known ones)."""
    if not isinstance(d, dict):
        raise TypeError(f"a {cls.__name__} is read from a dict, got {type(d).__name__}")
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(d) - names)
    if unknown:
        raise ValueError(f"unknown {cls.__name__} parameters {unknown}; known: {sorted(names)}")
    return cls(**d)
