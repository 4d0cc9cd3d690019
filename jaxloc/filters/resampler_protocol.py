"""The particle-resampler protocol shared by the classical and differentiable resamplers.

See :mod:`jaxloc.filters.differentiable` for the schemes that implement it.
"""

from __future__ import annotations

import operator
from typing import NamedTuple, Protocol, runtime_checkable

import jax.numpy as jnp
from jaxtyping import Array, Float, Int32, PRNGKeyArray

from jaxloc._validation import check_key, check_shape

__all__ = ["ParticleResampler", "Resampled", "check_angle_dims", "check_resample_arguments"]


class Resampled(NamedTuple):
    """A resampled particle set: particles ``[M, D]``, normalised log-weights ``[M]``,
    ancestor indices ``int32 [M]``."""

    particles: Float[Array, "M D"]
    log_weights: Float[Array, "M"]
    ancestors: Int32[Array, "M"]


@runtime_checkable
class ParticleResampler(Protocol):
    """Anything with ``resample(key, particles, log_weights, num_samples) -> Resampled``.

    ``uniform_weights`` is ``True`` when the output log-weights are exactly
    ``-log M`` in value (the filter then keeps them exact under KLD sampling).
    """

    uniform_weights: bool

    def resample(
        self,
        key: PRNGKeyArray,
        particles: Float[Array, "N D"],
        log_weights: Float[Array, "N"],
        num_samples: int,
    ) -> Resampled: ...


def check_angle_dims(angle_dims) -> tuple[int, ...]:
    """``angle_dims`` as a tuple of non-negative ints (the heading dimensions of a particle)."""
    dims = tuple(int(d) for d in angle_dims)
    if any(d < 0 for d in dims):
        raise ValueError(f"angle_dims must be non-negative indices, got {angle_dims}")
    return dims


def check_resample_arguments(key, particles, log_weights, num_samples, *, needs_key: bool = True):
    """Check ``resample``'s arguments at trace time; return ``(particles, log_weights,
    num_samples)`` as arrays and an int.

    ``particles`` must be a floating-point ``[N, D]`` array, ``log_weights`` a
    floating-point ``[N]`` array with the same ``N``, ``num_samples`` a static int
    ``>= 1`` and ``key`` a PRNG key (unless ``needs_key`` is ``False``: a
    deterministic resampler ignores it).

    Raises:
        ValueError: naming the argument, what it got and what is allowed.
    """
    if needs_key:
        check_key("key", key)
    particles, log_weights = jnp.asarray(particles), jnp.asarray(log_weights)
    sizes: dict = {}
    check_shape("particles", particles, "N D", sizes=sizes)
    check_shape("log_weights", log_weights, "N", sizes=sizes)
    try:
        num_samples = operator.index(num_samples)
    except TypeError:
        raise ValueError(
            f"num_samples must be a static Python int, got {type(num_samples).__name__}"
        ) from None
    if num_samples < 1:
        raise ValueError(f"num_samples must be an int >= 1, got {num_samples}")
    return particles, log_weights, num_samples
