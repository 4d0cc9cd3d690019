"""Calibration losses: supervised measurement likelihood, filter evidence, tracking error.

Three ways to learn a model, from most to least supervision:

(a) :func:`measurement_nll`: the negative log-likelihood of the observations at
    known poses, ``-(1/T) sum_t log p(z_t | x_t, world)``; needs ground-truth
    (or corrected) poses, no filter.
(b) :func:`negative_log_evidence`: ``-(1/T) log Z_hat`` with
    ``Z_hat = prod_t sum_i w_i^(t-1) p(z_t | x_i^t)`` the particle filter's
    estimate of ``p(z_1:T | u_1:T)``; needs only odometry and scans. With the
    stop-gradient resampler the gradient of ``Z_hat`` is unbiased.
(c) :func:`tracking_loss`: the mean squared error of the filter's weighted-mean
    estimate against reference poses, differentiated end to end through a
    differentiable resampler (soft, Gumbel-softmax or optimal transport),
    ``(1/T) sum_t ||p_t - p*_t||^2 + heading_weight * angdiff(theta_t, theta*_t)^2``.

Every loss takes the models themselves (pytrees of unconstrained parameters),
so ``jax.grad`` w.r.t. a model gives the gradient for an optax step. A
likelihood-field model with a cached table (``precompute``) is scored without
the table here, because the table is a function of the very parameters being
learned (:func:`uncached`).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, PRNGKeyArray, Scalar

from jaxloc import geometry
from jaxloc.filters import particle_filter, run

__all__ = [
    "candidate_nll",
    "measurement_nll",
    "negative_log_evidence",
    "tracking_loss",
    "uncached",
]


def uncached(sensor: Any) -> Any:
    """The sensor without a precomputed lookup table (its parameters then reach the
    likelihood directly, so gradients flow to them); wrappers such as
    :class:`~jaxloc.sensors.Tempered` are unwrapped and rewrapped."""
    inner = getattr(sensor, "sensor", None)
    if inner is not None and hasattr(sensor, "replace"):
        return sensor.replace(sensor=uncached(inner))
    if getattr(sensor, "table", None) is not None:
        return sensor.replace(table=None)
    return sensor


def measurement_nll(
    sensor: Any,
    observations: Any,
    poses: Float[Array, "T 3"],
    world: Any = None,
) -> Float[Scalar, ""]:
    """``-(1/T) sum_t log p(z_t | x_t, world)`` at known poses.

    Args:
        sensor: a sensor model with ``log_likelihood(observation, poses [N, 3], world)``.
        observations: a pytree with a leading time axis ``T`` (e.g. a ``LaserScan``).
        poses: ``[T, 3]`` known (or corrected) poses.
        world: the map the sensor scores against.
    """
    sensor = uncached(sensor)
    poses = jnp.asarray(poses)
    lengths = {x.shape[0] for x in jax.tree_util.tree_leaves(observations)}
    if poses.ndim != 2 or lengths != {poses.shape[0]}:
        raise ValueError(
            f"measurement_nll: poses must be [T, 3] with T the observations' leading size; "
            f"got poses {poses.shape}, observation leading sizes {sorted(lengths)}"
        )

    def one(observation, pose):
        return sensor.log_likelihood(observation, pose[None, :], world)[0]

    return -jnp.mean(jax.vmap(one)(observations, poses))


def negative_log_evidence(
    motion: Any,
    sensor: Any,
    key: PRNGKeyArray,
    particles: Float[Array, "N D"],
    controls: Any,
    observations: Any,
    world: Any = None,
    resampler: Any = "stop_gradient",
    ess_threshold: float = 1.0,
    estimator=None,
) -> Float[Scalar, ""]:
    """``-(1/T) log Z_hat``: the particle filter's negative log-evidence per step.

    Args:
        motion, sensor: the models (the parameters being learned).
        key: randomness of the filter; the same key gives the same particles.
        particles: ``[N, D]`` initial particles (uniform weights).
        controls, observations: pytrees with a leading time axis ``T``.
        resampler: as for :func:`jaxloc.filters.particle_filter`; the default
            stop-gradient estimator leaves the forward pass unchanged.
        ess_threshold: 1.0 resamples every step.
        estimator: the filter's ``(particles, log_weights) -> (mean, cov)``;
            irrelevant to the loss, but must suit the state (default SE(2)).
    """
    pf = particle_filter(
        motion, uncached(sensor), resampler, ess_threshold=ess_threshold, estimator=estimator
    )
    final, _, _ = run(pf, key, pf.init(key, particles), controls, observations, world)
    num_steps = jax.tree_util.tree_leaves(controls)[0].shape[0]
    return -final.log_evidence / num_steps


def tracking_loss(
    motion: Any,
    sensor: Any,
    key: PRNGKeyArray,
    particles: Float[Array, "N 3"],
    controls: Any,
    observations: Any,
    reference: Float[Array, "T 3"],
    world: Any = None,
    resampler: Any = None,
    ess_threshold: float = 1.0,
    heading_weight: float = 1.0,
) -> Float[Scalar, ""]:
    """Mean squared pose error of the filter's estimate against ``reference``.

    ``(1/T) sum_t ||p_t - p*_t||^2 + heading_weight * angle_difference(theta_t, theta*_t)^2``
    with ``p_t`` the weighted mean position (before resampling) at step ``t``.
    ``resampler`` defaults to soft resampling with ``alpha = 0.5``.
    """
    from jaxloc.filters.differentiable import Soft

    pf = particle_filter(
        motion, uncached(sensor), resampler or Soft(0.5), ess_threshold=ess_threshold
    )
    _, infos, _ = run(pf, key, pf.init(key, particles), controls, observations, world)
    reference = jnp.asarray(reference)
    position = jnp.sum((infos.mean[:, :2] - reference[:, :2]) ** 2, axis=1)
    heading = geometry.angle_difference(infos.mean[:, 2], reference[:, 2]) ** 2
    return jnp.mean(position + heading_weight * heading)


def candidate_nll(
    sensor: Any,
    observations: Any,
    poses: Float[Array, "T 3"],
    candidates: Float[Array, "T C 3"],
    world: Any = None,
) -> Float[Scalar, ""]:
    """Measurement likelihood at known poses, normalised over candidate poses.

    ``-(1/T) sum_t log [p(z_t | x_t) / (p(z_t | x_t) + sum_c p(z_t | x_tc))]``: the
    log-probability of picking the true pose ``x_t`` among itself and ``C`` candidates
    ``x_tc`` (e.g. drawn around it) by the sensor's likelihood. Unlike
    :func:`measurement_nll` it has an optimum for a likelihood's temperature: an
    unnormalised ``log p = -d / tau`` grows without bound with ``tau``, while this
    ratio rewards only telling the true pose from the others. ``0 <= loss`` and
    ``loss = log(C + 1)`` for a sensor that cannot tell them apart.

    Args:
        sensor: a sensor model with ``log_likelihood(observation, poses [N, 3], world)``.
        observations: a pytree with a leading time axis ``T``.
        poses: ``[T, 3]`` true poses.
        candidates: ``[T, C, 3]`` other poses per step.
        world: the map the sensor scores against.

    Example:
        >>> from jaxloc import maps, sim
        >>> from jaxloc.sensors import LaserScan, LikelihoodFieldModel
        >>> grid = sim.corridor_grid(10.0, 4.0, 0.1)                    # a 10 x 4 m room
        >>> start, step = jnp.array([2.0, 2.0, 0.0]), jnp.array([0.2, 0.0, 0.0])
        >>> truth = start[None] + step[None] * jnp.arange(1.0, 7.0)[:, None]  # [T, 3], each step
        >>> angles = jnp.linspace(-jnp.pi / 2, jnp.pi / 2, 19)
        >>> noise = 0.05 * jax.random.normal(jax.random.key(0), (6, 19))
        >>> ranges = maps.raycast(grid, truth, angles, 8.0) + noise      # [T, 19]
        >>> scans = LaserScan(ranges, jnp.broadcast_to(angles, ranges.shape), ranges < 8.0)
        >>> field = LikelihoodFieldModel.create(sigma=0.3, max_range=8.0, interpolation="bilinear")
        >>> noise = 0.5 * jax.random.normal(jax.random.key(1), (6, 64, 3))   # [T, C, 3]
        >>> candidates = geometry.compose(truth[:, None], noise)        # around each pose
        >>> loss = jax.jit(candidate_nll)(field, scans, truth, candidates, grid)
        >>> bool(loss < 0.01), round(float(jnp.log(65.0)), 2)   # a blind sensor: log(C + 1)
        (True, 4.17)
    """
    sensor = uncached(sensor)

    def one(observation, pose, alternatives):
        scored = jnp.concatenate([pose[None], alternatives], axis=0)
        log_likelihood = sensor.log_likelihood(observation, scored, world)
        return jax.nn.logsumexp(log_likelihood) - log_likelihood[0]

    return jnp.mean(jax.vmap(one)(observations, jnp.asarray(poses), jnp.asarray(candidates)))
