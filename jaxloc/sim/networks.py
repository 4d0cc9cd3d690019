"""Random sensor networks with noisy pairwise ranges, for anchor-free network
localization (:mod:`jaxloc.solvers.network`; Moore, Leonard, Rus and Teller, SenSys 2004).

``N`` nodes are placed uniformly in a ``side x side`` square. Two nodes measure a range
when they are at most ``max_range`` apart; the range is the true distance plus Gaussian
noise ``N(0, noise_std^2)``, one draw per pair (both nodes share it), clipped at 0 (two
nodes closer than the noise measure no negative range). The expected degree
away from the edges is ``(N - 1) pi max_range^2 / side^2``; the square's edges lower the
mean.

Example:
    >>> net = random_network(jax.random.key(0), 50, side=10.0, max_range=3.0, noise_std=0.01)
    >>> net.positions.shape, net.distances.shape, bool(jnp.all(net.measured == net.measured.T))
    ((50, 2), (50, 50), True)
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

from jaxloc._validation import check_key, static_int, static_number

__all__ = ["RangeNetwork", "random_network"]


class RangeNetwork(NamedTuple):
    """A network of ``N`` nodes and its measured ranges.

    Fields:
        positions: ``[N, 2]`` true positions.
        distances: ``[N, N]`` measured ranges, symmetric (0 where not measured and on
            the diagonal).
        measured: ``[N, N]`` bool, the pairs within ``max_range`` (diagonal false).
    """

    positions: Float[Array, "N 2"]
    distances: Float[Array, "N N"]
    measured: Bool[Array, "N N"]


def random_network(
    key, num_nodes: int, side: float, max_range: float, noise_std: float
) -> RangeNetwork:
    """A :class:`RangeNetwork` (module doc); ``vmap`` over keys for many networks."""
    check_key("key", key)
    n = static_int("num_nodes", num_nodes, minimum=4)
    side = static_number("side", side, low=0.0, low_open=True)
    max_range = static_number("max_range", max_range, low=0.0, low_open=True)
    noise_std = static_number("noise_std", noise_std, low=0.0)
    place, noise = jax.random.split(key)
    positions = jax.random.uniform(place, (n, 2), maxval=side)
    truth = jnp.linalg.norm(positions[:, None] - positions[None], axis=-1)
    upper = jnp.triu(jax.random.normal(noise, (n, n)), 1) * noise_std
    measured = (truth <= max_range) & ~jnp.eye(n, dtype=bool)
    distances = jnp.where(measured, jnp.maximum(truth + upper + upper.T, 0.0), 0.0)
    return RangeNetwork(positions, distances, measured)
