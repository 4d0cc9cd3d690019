"""Point estimates from a weighted particle set ``particles [N, 3]``, ``log_weights [N]``.

* :func:`weighted_mean`: (x, y) weighted mean, heading by circular mean
  ``atan2(sum w sin, sum w cos)``;
* :func:`weighted_covariance`: covariance about that mean, heading residual wrapped;
* :func:`weighted_pose_moments`: both at once from linear weights (what the particle
  filter's default estimator uses: one ``sin``/``cos`` pass, one softmax);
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


def weighted_pose_moments(
    particles: Float[Array, "N 3"], weights: Float[Array, "N"]
) -> tuple[Float[Array, "3"], Float[Array, "3 3"]]:
    """Weighted mean pose and covariance, :func:`weighted_mean` and
    :func:`weighted_covariance` in one go, from linear weights ``w`` (need not sum to 1).

    With ``w`` normalised, ``m = (sum w x, sum w y, atan2(sum w sin t, sum w cos t))``
    and ``Sigma = sum_i w_i r_i r_i^T``, ``r_i = (x_i - m_x, y_i - m_y, wrap(t_i - m_t))``.

    Equal to the two functions up to float rounding, at about half the cost: the
    heading's ``sin``/``cos`` (the dearest elementwise work) are evaluated once, the
    weights are normalised once, and the six distinct entries of ``Sigma`` are plain
    weighted sums over columns (XLA fuses them into one multi-output reduction
    instead of an ``[N, 3] x [N, 3]`` dot with a strided operand).
    """
    dtype = particles.dtype
    w = weights.astype(dtype)
    w = w / jnp.maximum(jnp.sum(w), jnp.finfo(dtype).tiny)
    x, y, t = particles[:, 0], particles[:, 1], particles[:, 2]
    mean_x = jnp.sum(w * x)
    mean_y = jnp.sum(w * y)
    mean_t = geometry.safe_atan2(jnp.sum(w * jnp.sin(t)), jnp.sum(w * jnp.cos(t)))
    rx, ry, rt = x - mean_x, y - mean_y, geometry.wrap_angle(t - mean_t)
    wx, wy, wt = w * rx, w * ry, w * rt
    sxx, sxy, sxt = jnp.sum(wx * rx), jnp.sum(wx * ry), jnp.sum(wx * rt)
    syy, syt, stt = jnp.sum(wy * ry), jnp.sum(wy * rt), jnp.sum(wt * rt)
    covariance = jnp.stack(
        [jnp.stack([sxx, sxy, sxt]), jnp.stack([sxy, syy, syt]), jnp.stack([sxt, syt, stt])]
    )
    return jnp.stack([mean_x, mean_y, mean_t]), covariance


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
