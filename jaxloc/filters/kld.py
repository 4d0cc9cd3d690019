"""KLD sampling under jit (Fox 2003): a fixed maximum ``N`` with a live-particle count.

Fox's bound on the number of samples so that, with probability ``1 - delta``, the
K-L divergence between the sample-based and the true posterior stays below
``epsilon``, given ``k`` occupied histogram bins:

    n(k) = (k - 1) / (2 epsilon) * (1 - 2 / (9 (k - 1)) + sqrt(2 / (9 (k - 1))) z_{1-delta})^3,

where ``z_{1-delta}`` is the upper ``1 - delta`` quantile of the standard normal
(2.326 for ``delta = 0.01``; ROS AMCL's ``pf_z`` passes the probability instead, a
known bug). Samples are drawn one after another until their count reaches
``n(k)`` of the bins they occupy; here all ``N`` candidates are drawn at once (in
random order) and the live count is the first prefix length ``m`` with
``m >= n(k_m)``, where ``k_m`` is the number of distinct bins among the first
``m`` candidates (computed with one sort, O(N log N)).
"""

from __future__ import annotations

import math
from statistics import NormalDist

import jax.numpy as jnp
from flax import struct
from jaxtyping import Array, Float, Int

from jaxloc._validation import check_shape

__all__ = ["KLDSampling", "kld_sample_size", "distinct_prefix_counts"]


def kld_sample_size(num_bins: Float[Array, "..."], epsilon: float, z: float) -> Float[Array, "..."]:
    """Fox's ``n(k)``; returns 1 for ``k <= 1``."""
    k1 = jnp.maximum(jnp.asarray(num_bins, jnp.float32) - 1.0, 1.0)
    a = 2.0 / (9.0 * k1)
    n = k1 / (2.0 * epsilon) * jnp.power(1.0 - a + jnp.sqrt(a) * z, 3)
    return jnp.where(jnp.asarray(num_bins) > 1, n, 1.0)


def distinct_prefix_counts(keys: Int[Array, "N"]) -> Int[Array, "N"]:
    """``out[m] = number of distinct values in keys[: m + 1]``."""
    n = keys.shape[0]
    order = jnp.argsort(keys, stable=True)
    sorted_keys = keys[order]
    first_in_sorted = jnp.concatenate([jnp.array([True]), sorted_keys[1:] != sorted_keys[:-1]])
    first = jnp.zeros((n,), jnp.int32).at[order].set(first_in_sorted.astype(jnp.int32))
    return jnp.cumsum(first)


@struct.dataclass
class KLDSampling:
    """KLD-sampling configuration (all static).

    ``bin_size`` is the histogram cell (metres, metres, radians); ``delta`` gives
    ``z = Phi^{-1}(1 - delta)``.
    """

    epsilon: float = struct.field(pytree_node=False, default=0.05)
    delta: float = struct.field(pytree_node=False, default=0.01)
    bin_size: tuple = struct.field(pytree_node=False, default=(0.5, 0.5, math.radians(10.0)))
    min_particles: int = struct.field(pytree_node=False, default=100)

    def __post_init__(self):
        if not 0.0 < self.epsilon < 1.0:
            raise ValueError(f"KLD epsilon must be in (0, 1), got {self.epsilon}")
        if not 0.0 < self.delta < 1.0:
            raise ValueError(f"KLD delta must be in (0, 1), got {self.delta}")
        if len(self.bin_size) != 3 or any(float(b) <= 0 for b in self.bin_size):
            raise ValueError(f"KLD bin_size must be 3 positive sizes, got {self.bin_size}")
        if int(self.min_particles) < 1:
            raise ValueError(f"KLD min_particles must be >= 1, got {self.min_particles}")

    @property
    def z(self) -> float:
        """The normal quantile ``z_{1-delta}`` (not the probability)."""
        return NormalDist().inv_cdf(1.0 - self.delta)

    def bin_keys(self, particles: Float[Array, "N 3"]) -> Int[Array, "N"]:
        """One integer per particle naming its ``bin_size`` histogram cell, ``[N]``."""
        check_shape("particles", particles, "N 3", note="(x, y, theta)")
        bins = jnp.floor(particles / jnp.asarray(self.bin_size, particles.dtype)[None, :]).astype(
            jnp.int32
        )
        # Fold the three indices into one key (distinct for any realistic map).
        return (
            (bins[:, 0] & 0x7FF) * (1 << 20)
            + (bins[:, 1] & 0x7FF) * (1 << 9)
            + (bins[:, 2] & 0x1FF)
        )

    def live_count(self, particles: Float[Array, "N 3"]) -> Int[Array, ""]:
        """Number of leading particles to keep, in ``[min_particles, N]``."""
        n = particles.shape[0]
        k = distinct_prefix_counts(self.bin_keys(particles))
        m = jnp.arange(1, n + 1)
        # As in Fox's loop: stop at the first m >= min_particles that satisfies the bound.
        enough = (m >= kld_sample_size(k, self.epsilon, self.z)) & (m >= self.min_particles)
        first = jnp.where(jnp.any(enough), jnp.argmax(enough) + 1, n)
        return jnp.clip(first, min(self.min_particles, n), n).astype(jnp.int32)
