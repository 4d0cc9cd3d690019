"""The particle-resampler protocol shared by the classical and differentiable resamplers.

See :mod:`jaxloc.filters.differentiable` for the schemes that implement it.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol, runtime_checkable

from jaxtyping import Array, Float, Int32, PRNGKeyArray

__all__ = ["ParticleResampler", "Resampled", "check_angle_dims"]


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
