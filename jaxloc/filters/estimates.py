"""Point estimates from a weighted particle set ``particles [N, 3]``, ``log_weights [N]``.

* :func:`weighted_mean`: (x, y) weighted mean, heading by circular mean
  ``atan2(sum w sin, sum w cos)``;
* :func:`weighted_covariance`: covariance about that mean, heading residual wrapped;
* :func:`weighted_pose_moments` (:func:`jaxloc.geometry.weighted_pose_moments`): both
  at once from linear weights (what the particle filter's default estimator uses: one
  ``sin``/``cos`` pass, one normalisation);
* :func:`heaviest_cluster_mean`: for multi-modal sets (global localization), the
  weighted mean of the particles near the heaviest cell of a coarse grid, so that
  two modes are not averaged into a point between them.

Dead particles (``log_weight = -inf``, e.g. beyond the KLD live count) have zero weight.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from jaxloc import geometry
from jaxloc.geometry import weighted_pose_moments

__all__ = ["weighted_mean", "weighted_covariance", "weighted_pose_moments", "heaviest_cluster_mean"]


def _weights(log_weights: Float[Array, "N"]) -> Float[Array, "N"]:
    return jax.nn.softmax(jnp.where(jnp.isnan(log_weights), -jnp.inf, log_weights))


def weighted_mean(
    particles: Float[Array, "N 3"], log_weights: Float[Array, "N"]
) -> Float[Array, "3"]:
    """Weighted mean pose with circular heading."""
    return geometry.weighted_pose_mean(particles, _weights(log_weights))


def weighted_covariance(
    particles: Float[Array, "N 3"], log_weights: Float[Array, "N"]
) -> Float[Array, "3 3"]:
    """Weighted pose covariance (heading residuals wrapped) about :func:`weighted_mean`."""
    return geometry.weighted_pose_covariance(particles, _weights(log_weights))


def heaviest_cluster_mean(
    particles: Float[Array, "N 3"],
    log_weights: Float[Array, "N"],
    cell_size: float = 1.0,
    radius: float = 1.0,
) -> Float[Array, "3"]:
    """Mean of the heaviest mode.

    Particles are binned on a ``cell_size`` grid in (x, y); the bin with the
    largest total weight is found with a sort and segment sums (O(N log N),
    static shapes), and the estimate is the weighted mean pose of all particles
    within ``radius`` of that bin's weighted centroid.
    """
    weights = _weights(log_weights)
    cells = jnp.floor(particles[:, :2] / cell_size).astype(jnp.int32)
    # A collision-free key for any map smaller than 2^15 cells per side.
    key = (cells[:, 0] & 0xFFFF) * 65536 + (cells[:, 1] & 0xFFFF)
    order = jnp.argsort(key)
    sorted_key = key[order]
    sorted_w = weights[order]
    start = jnp.concatenate([jnp.array([True]), sorted_key[1:] != sorted_key[:-1]])
    segment = jnp.cumsum(start) - 1
    n = particles.shape[0]
    totals = jax.ops.segment_sum(sorted_w, segment, num_segments=n)
    best = jnp.argmax(totals)
    in_best = jnp.zeros((n,), bool).at[order].set(segment == best)
    w_best = jnp.where(in_best, weights, 0.0)
    centre = jnp.sum(w_best[:, None] * particles[:, :2], axis=0) / jnp.maximum(
        jnp.sum(w_best), 1e-30
    )
    near = jnp.sum(jnp.square(particles[:, :2] - centre[None, :]), axis=1) <= radius * radius
    w_near = jnp.where(near, weights, 0.0)
    return geometry.weighted_pose_mean(particles, w_near)
