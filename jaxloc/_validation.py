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

__all__ = [
    "as_float",
    "check_key",
    "check_shape",
    "concrete",
    "is_traced",
    "scalar",
    "static_int",
    "static_number",
]


def as_float(x) -> Array:
    """``x`` as a JAX array of a floating dtype: floats keep theirs, integers and bools
    become float32."""
    x = jnp.asarray(x)
    return x if jnp.issubdtype(x.dtype, jnp.floating) else x.astype(jnp.float32)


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


_DTYPE_KINDS = {
    "float": ("floating-point", lambda dtype: jnp.issubdtype(dtype, jnp.floating)),
    "bool": ("boolean", lambda dtype: dtype == jnp.bool_),
    "int": ("an integer array", lambda dtype: jnp.issubdtype(dtype, jnp.integer)),
    "real": (
        "real numbers (integer or floating-point)",
        lambda dtype: jnp.issubdtype(dtype, jnp.integer) or jnp.issubdtype(dtype, jnp.floating),
    ),
}


def _pattern_text(tokens: list[str]) -> str:
    return "[" + ", ".join(tokens) + "]"


def check_shape(
    name: str,
    x,
    shape: str,
    *,
    dtype: str | None = "float",
    sizes: dict | None = None,
    note: str = "",
) -> tuple[int, ...]:
    """Check an array argument's shape and dtype; return its shape.

    Only the shape and dtype are read (never the values), so the check costs nothing
    inside ``jit``: it runs once, when the function is traced, and under ``vmap`` it
    sees the shape of one example.

    Args:
        name: the argument, as the user knows it (it starts the error message).
        x: an array, a tracer, or anything ``np.asarray`` takes (a list, a number).
        shape: the axes, space-separated: a number is that size, a name (``N``) any
            size, and a leading ``...`` any number of leading axes, e.g. ``"N 3"``,
            ``"... 2"``, ``""`` (a scalar).
        dtype: ``"float"``, ``"bool"``, ``"int"``, ``"real"`` (integer or float, not
            bool) or ``None`` (any).
        sizes: shared by the checks of one call, so that a name has one size across
            arguments: ``{name: (size, source)}``, filled here (``source``, the
            argument that fixed the size, is quoted in the error); pre-seed it for a
            size the model fixes, e.g. ``{"D": (2, "the model's state dimension")}``.
        note: words shown after the shape, e.g. ``"(x, y, theta)"``.

    Raises:
        ValueError: one line naming ``name``, what it got and what is allowed, e.g.
            ``poses must have shape [N, 3] (x, y, theta), got (100, 2)``.

    >>> check_shape("poses", np.zeros((100, 3)), "N 3")
    (100, 3)
    >>> check_shape("poses", np.zeros((100, 2)), "N 3", note="(x, y, theta)")
    Traceback (most recent call last):
    ValueError: poses must have shape [N, 3] (x, y, theta), got (100, 2)
    >>> sizes = {}
    >>> check_shape("ranges", np.zeros(8), "M", sizes=sizes)
    (8,)
    >>> check_shape("beam_angles", np.zeros(7), "M", sizes=sizes)
    Traceback (most recent call last):
    ValueError: beam_angles must have shape [M] with M = 8 (as ranges), got (7,)
    """
    tokens = shape.split()
    ellipsis = bool(tokens) and tokens[0] == "..."
    axes = tokens[1:] if ellipsis else tokens
    expected = _pattern_text(tokens)
    suffix = f" {note}" if note else ""
    if hasattr(x, "shape") and hasattr(x, "dtype"):
        got_shape, got_dtype = tuple(x.shape), x.dtype
    else:
        try:
            array = np.asarray(x)
        except (TypeError, ValueError):
            array = None
        if array is None:
            # A list holding traced values: its shape, without adding to the trace.
            try:
                array = jax.eval_shape(jnp.asarray, x)
            except (TypeError, ValueError):
                array = None
        if array is None or array.dtype == object:
            raise ValueError(
                f"{name} must be an array of shape {expected}{suffix}, got {type(x).__name__}"
            )
        got_shape, got_dtype = array.shape, array.dtype
    rank_ok = len(got_shape) >= len(axes) if ellipsis else len(got_shape) == len(axes)
    if not rank_ok:
        raise ValueError(f"{name} must have shape {expected}{suffix}, got {got_shape}")
    tail = got_shape[len(got_shape) - len(axes) :]
    sizes = {} if sizes is None else sizes
    for token, size in zip(axes, tail, strict=True):
        if token.isdigit():
            if size != int(token):
                raise ValueError(f"{name} must have shape {expected}{suffix}, got {got_shape}")
        elif token in sizes:
            want, source = sizes[token]
            if size != want:
                raise ValueError(
                    f"{name} must have shape {expected} with {token} = {want} (as {source})"
                    f"{suffix}, got {got_shape}"
                )
        else:
            sizes[token] = (size, name)
    if dtype is not None:
        words, accepts = _DTYPE_KINDS[dtype]
        if not accepts(got_dtype):
            raise ValueError(f"{name} must be {words}, got dtype {got_dtype}")
    return got_shape


def check_key(name: str, key, batch: tuple[int, ...] = ()) -> None:
    """Check that ``key`` is a PRNG key (or a batch of keys of shape ``batch``).

    Accepted: a typed key array (``jax.random.key(0)``, shape ``batch``) or a legacy
    ``uint32`` key (``jax.random.PRNGKey(0)``, shape ``batch + (2,)``, or ``(4,)`` for
    the ``rbg`` implementations). Only the shape and dtype are read, so this costs
    nothing inside ``jit``; under ``vmap`` it sees one example's key.

    Raises:
        ValueError: one line naming ``name``, e.g.
            ``key must be a PRNG key (jax.random.key(0)), got float32 array of shape (3,)``.

    >>> check_key("key", jax.random.key(0))
    >>> check_key("keys", jax.random.split(jax.random.key(0), 5), batch=(5,))
    >>> check_key("key", 0)
    Traceback (most recent call last):
    ValueError: key must be a PRNG key (jax.random.key(0)), got int
    """
    batch = tuple(batch)
    wanted = "a PRNG key" if not batch else f"PRNG keys of shape {batch}"
    if not (hasattr(key, "shape") and hasattr(key, "dtype")):
        raise ValueError(f"{name} must be {wanted} (jax.random.key(0)), got {type(key).__name__}")
    shape, dtype = tuple(key.shape), key.dtype
    if jnp.issubdtype(dtype, jax.dtypes.prng_key):
        if shape == batch:
            return
    elif dtype == jnp.uint32 and len(shape) == len(batch) + 1 and shape[:-1] == batch:
        if shape[-1] in (2, 4):
            return
    raise ValueError(
        f"{name} must be {wanted} (jax.random.key(0)), got {dtype} array of shape {shape}"
    )
