"""Input checks shared by the library's constructors and functions.

jaxloc validates at the boundary: settings that fix shapes or loop counts must be
static Python numbers, checked once when a function is traced; array arguments
that may be traced are checked only when their values are known. Every check
raises a one-line ``ValueError`` that names the field, the value and what is
allowed, e.g. ``height must be an integer >= 1, got 0``.

>>> static_number("sigma", 0.5, low=0.0, low_open=True)
0.5
>>> static_number("num_rows", 8.0, low=1, integer=True)
8
>>> static_int("bins", 16)
16
"""

from __future__ import annotations

import math
import numbers

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

__all__ = ["concrete", "is_traced", "scalar", "static_int", "static_number"]


def is_traced(*values) -> bool:
    """Whether any of ``values`` is a JAX tracer (an argument under jit, vmap or grad)."""
    return any(isinstance(value, jax.core.Tracer) for value in values)


def concrete(x) -> np.ndarray | None:
    """``x`` as a NumPy array, or ``None`` when it is traced (under jit, vmap or grad)."""
    try:
        return np.asarray(x)
    except (jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError):
        return None


def _bound(value) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def _allowed(low, high, low_open: bool, integer: bool) -> str:
    """What a range admits, in words: ``a positive number``, ``an integer in [1, 4]``."""
    kind = "an integer" if integer else "a number"
    if high is None:
        if low is None:
            return kind
        if low == 0 and not integer:
            return "a positive number" if low_open else "a non-negative number"
        return f"{kind} {'>' if low_open else '>='} {_bound(low)}"
    if low is None:
        return f"{kind} <= {_bound(high)}"
    return f"{kind} in {'(' if low_open else '['}{_bound(low)}, {_bound(high)}]"


def _check_range(name: str, number, shown, low, high, low_open, integer, allow_inf) -> None:
    if not (math.isfinite(number) or (allow_inf and number == math.inf)):
        raise ValueError(f"{name} must be finite, got {shown}")
    bad_low = low is not None and (number <= low if low_open else number < low)
    bad_high = high is not None and number > high
    if bad_low or bad_high:
        raise ValueError(f"{name} must be {_allowed(low, high, low_open, integer)}, got {shown}")


def static_number(
    name: str,
    value,
    *,
    low=None,
    high=None,
    low_open: bool = False,
    integer: bool = False,
    allow_inf: bool = False,
):
    """A static Python number in ``[low, high]`` (``(low, high]`` when ``low_open``).

    Args:
        name: the field, as the user knows it (it starts the error message).
        value: a Python or NumPy number (a string that parses as one is accepted,
            as YAML may give); a traced value is refused, since the setting fixes
            what gets compiled.
        low, high: inclusive bounds (``None``: unbounded); ``low_open`` makes the
            lower bound exclusive (``low=0, low_open=True``: positive).
        integer: the value must be a whole number (``3`` or ``3.0``, not ``True``);
            it is returned as an ``int``.
        allow_inf: ``+inf`` passes the finiteness check (a "no limit" setting).

    Returns:
        ``float(value)``, or ``int(value)`` when ``integer``.

    Raises:
        ValueError: naming ``name``, the value and what is allowed.
    """
    kind = "int" if integer else "float"
    if is_traced(value):
        raise ValueError(
            f"{name} must be a static Python {kind}, got a traced value "
            "(pass a Python number, static under jax.jit)"
        )
    if integer and isinstance(value, bool):
        raise ValueError(f"{name} must be {_allowed(low, high, low_open, True)}, got {value!r}")
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    shown = repr(value) if type(value) in (int, float, str) else repr(number)
    if integer:
        if isinstance(value, numbers.Integral):
            number = int(value)
        elif math.isfinite(number) and number == int(number):
            number = int(number)
        else:
            allowed = _allowed(low, high, low_open, True)
            raise ValueError(f"{name} must be {allowed}, got {shown}")
    _check_range(name, number, shown, low, high, low_open, integer, allow_inf)
    return number


def static_int(name: str, value, minimum: int = 1) -> int:
    """A static Python (or NumPy) int ``>= minimum``: not a bool, not a float.

    For counts that fix array shapes (bins, segments, ``k``); under ``jax.jit``
    they must be static arguments.
    """
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise ValueError(
            f"{name} must be an int >= {minimum} (a static Python int under jit), got {value!r}"
        )
    return int(value)


def scalar(name: str, value, *, low=None, high=None, low_open: bool = False) -> Array:
    """A 0-d array that may be traced; a concrete one is checked like :func:`static_number`.

    Returns ``jnp.asarray(value)`` (its dtype unchanged). The shape is checked
    always; finiteness and the range only when the value is known (not under jit).
    """
    array = jnp.asarray(value)
    if array.ndim != 0:
        raise ValueError(f"{name} must be a scalar, got shape {tuple(array.shape)}")
    known = concrete(array)
    if known is not None:
        number = float(known)
        _check_range(name, number, repr(number), low, high, low_open, False, False)
    return array
