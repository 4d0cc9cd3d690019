"""Point estimates from a weighted particle set ``particles [N, 3]``, ``log_weights [N]``.

* :func:`weighted_mean`: (x, y) weighted mean, heading by circular mean
  ``atan2(sum w sin, sum w cos)``;
* :func:`weighted_covariance`: covariance about that mean, heading residual wrapped;
* :func:`weighted_pose_moments` (:func:`jaxloc.geometry.weighted_pose_moments`): both
  at once from linear weights (what the particle filter's default estimator uses: one
  ``sin``/``cos`` pass, one normalisation);
* :func:`heaviest_cluster_mean`: for multi-modal sets (global localization), the
  weighted mean of the particles near the heaviest cell of a coarse grid, so that
  two modes are not averaged into a point between them;
  :func:`heaviest_cluster_estimator` is it as a filter ``estimator`` (the mean and
  the covariance about it);
* :func:`covariance_about`: the weighted covariance about a given mean (what the
  filter reports with an estimator that returns a mean only).

Dead particles (``log_weight = -inf``, e.g. beyond the KLD live count) have zero weight.
``NaN`` and ``+inf`` log-weights mean what they mean to the resamplers
(:func:`jaxloc.filters.resampling.sanitize_log_weights`): ``NaN`` is zero weight,
``+inf`` entries share all the weight, and with no valid entry the weights are
uniform. Shapes are checked when the function is traced: ``particles`` must be
``[N, 3]`` (x, y, theta) and ``log_weights`` ``[N]``, else a ``ValueError`` names the
argument.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from jaxloc import geometry
from jaxloc._validation import check_shape, scalar, static_number
from jaxloc.filters.resampling import sanitize_log_weights

__all__ = [
    "covariance_about",
    "heaviest_cluster_estimator",
    "heaviest_cluster_mean",
    "weighted_covariance",
    "weighted_mean",
    "weighted_pose_moments",
]


def _check_poses(particles, log_weights, weights_name: str = "log_weights"):
    """``(particles, log_weights)`` as arrays, checked to be ``[N, 3]`` and ``[N]``."""
    particles = jnp.asarray(particles)
    sizes: dict = {}
    check_shape("particles", particles, "N 3", sizes=sizes, note="(x, y, theta)")
    if log_weights is not None:
        log_weights = jnp.asarray(log_weights)
        check_shape(weights_name, log_weights, "N", sizes=sizes)
    return particles, log_weights


def _weights(log_weights: Float[Array, "N"]) -> Float[Array, "N"]:
    return jax.nn.softmax(sanitize_log_weights(log_weights)[0])


def weighted_mean(
    particles: Float[Array, "N 3"], log_weights: Float[Array, "N"]
) -> Float[Array, "3"]:
    """Weighted mean pose with circular heading.

    ``(sum w x, sum w y, atan2(sum w sin t, sum w cos t))`` with ``w`` the normalised
    ``exp(log_weights)``.

    Example:
        >>> poses = jnp.array([[0.0, 0.0, 3.0], [2.0, 0.0, -3.0]])
        >>> weighted_mean(poses, jnp.zeros(2))  # heading pi, not 0
        Array([1.       , 0.       , 3.1415927], dtype=float32)
    """
    particles, log_weights = _check_poses(particles, log_weights)
    return geometry.weighted_pose_mean(particles, _weights(log_weights))


def weighted_covariance(
    particles: Float[Array, "N 3"], log_weights: Float[Array, "N"]
) -> Float[Array, "3 3"]:
    """Weighted pose covariance (heading residuals wrapped) about :func:`weighted_mean`."""
    particles, log_weights = _check_poses(particles, log_weights)
    return geometry.weighted_pose_covariance(particles, _weights(log_weights))


def weighted_pose_moments(
    poses: Float[Array, "N 3"], weights: Float[Array, "N"] | None = None
) -> tuple[Float[Array, "3"], Float[Array, "3 3"]]:
    """:func:`weighted_mean` and :func:`weighted_covariance` at once, from *linear*
    weights (:func:`jaxloc.geometry.weighted_pose_moments`, its arguments checked).

    Args:
        poses: ``[N, 3]`` (x, y, theta).
        weights: ``[N]`` non-negative weights (need not sum to one); ``None``: equal.

    Returns:
        ``(mean [3], covariance [3, 3])``.
    """
    poses, weights = _check_poses(poses, weights, "weights")
    return geometry.weighted_pose_moments(poses, weights)


def covariance_about(
    particles: Float[Array, "N D"], weights: Float[Array, "N"], mean: Float[Array, "D"]
) -> Float[Array, "D D"]:
    """Weighted covariance ``sum_i w_i r_i r_i^T`` of ``particles`` about a given ``mean``.

    ``weights`` are linear and normalised here. For ``[N, 3]`` particles (SE(2) poses,
    as the particle filter's default estimate takes them) the heading residual
    ``r_i[2]`` is wrapped to ``[-pi, pi)``; for any other ``D`` the residuals are
    ``x_i - mean``.
    """
    if particles.shape[1] == 3:
        return geometry.weighted_pose_covariance(particles, weights, mean)
    weights = weights / jnp.maximum(jnp.sum(weights), jnp.finfo(weights.dtype).tiny)
    residuals = particles - mean[None, :]
    return jnp.einsum("n,ni,nj->ij", weights, residuals, residuals)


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

    Raises:
        ValueError: ``particles`` not ``[N, 3]``, ``log_weights`` not ``[N]``, or a
            ``cell_size`` or ``radius`` that is known and not positive.
    """
    particles, log_weights = _check_poses(particles, log_weights)
    scalar("cell_size", cell_size, low=0.0, low_open=True)
    scalar("radius", radius, low=0.0, low_open=True)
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


@dataclasses.dataclass(frozen=True)
class _HeaviestCluster:
    """The estimator :func:`heaviest_cluster_estimator` returns (compared by value, so
    two filters built with the same settings share a compiled program)."""

    cell_size: float
    radius: float

    def __call__(self, particles, log_weights):
        mean = heaviest_cluster_mean(particles, log_weights, self.cell_size, self.radius)
        return mean, covariance_about(particles, _weights(log_weights), mean)


def heaviest_cluster_estimator(cell_size: float = 1.0, radius: float = 1.0):
    """The heaviest mode as a particle-filter ``estimator``: ``(particles, log_weights)
    -> (mean [3], covariance [3, 3])``.

    ``mean`` is :func:`heaviest_cluster_mean` with these settings; ``covariance`` is the
    weighted covariance of all particles about that mean (heading residuals wrapped),
    so a multi-modal set shows a large covariance even though its mean sits on one mode.

    Example:
        >>> estimator = heaviest_cluster_estimator(cell_size=1.0, radius=1.0)
        >>> pf = particle_filter(motion, sensor, estimator=estimator)  # doctest: +SKIP
        >>> mean, covariance = estimator(jnp.zeros((4, 3)), jnp.zeros(4))
        >>> mean.shape, covariance.shape
        ((3,), (3, 3))
    """
    cell_size = static_number("cell_size", cell_size, low=0.0, low_open=True)
    radius = static_number("radius", radius, low=0.0, low_open=True)
    return _HeaviestCluster(cell_size, radius)
