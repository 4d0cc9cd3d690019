"""Filter losses of one run from its known start pose, in the ``(params, data, key)`` form
of :func:`~jaxloc.calibration.fit`.

A run (simulated or recorded) gives controls and observations for ``T`` steps and
reference poses ``x*_t`` aligned with them (the filter's estimate after step ``t`` is
compared with ``x*_t``). Each loss starts ``N`` particles ``x*_0 (+) e_i``,
``e_i ~ N(0, diag(init_std^2))`` in the robot frame
(:func:`~jaxloc.filters.gaussian_pose_particles`), runs the particle filter over the
``T`` steps with the same key and scores it:

* :func:`run_evidence_loss` (the motion model learns): the mean over ``B`` independent
  runs (keys ``split(key, B)``) of the negative log-evidence per step
  ``-(1/T) log Z_hat`` (:func:`~jaxloc.calibration.negative_log_evidence`, stop-gradient
  resampling: an unbiased gradient of ``Z_hat``); no ground truth past ``x*_0``;
* :func:`run_tracking_loss` (the sensor model learns): the mean squared pose error
  ``(1/T) sum_t ||p_t - p*_t||^2 + angdiff(theta_t, theta*_t)^2`` through soft
  resampling (:func:`~jaxloc.calibration.tracking_loss`).

``data`` is a tuple ``(controls, observations, (model, world, poses), init_std,
num_particles, option)``: ``controls`` and ``observations`` pytrees with a leading axis
``T``, ``model`` the one that does not learn, ``poses`` the reference (``[T, 3]`` for the
tracking loss; only ``poses[0]`` is read by the evidence), ``init_std`` three floats,
``option`` the number of runs ``B`` (evidence) or the soft-resampling ``alpha``
(tracking). ``fit`` passes the arrays of ``data`` as arguments of its compiled update;
wrapping the fixed triple in a pytree without leaves (e.g. the experiments'
``Constant``) makes its arrays compile-time constants instead.

Example:
    >>> import optax
    >>> from jaxloc import maps, sim
    >>> from jaxloc.calibration import fit
    >>> from jaxloc.motion import OdometryMotionModel
    >>> from jaxloc.sensors import LaserScan, LikelihoodFieldModel
    >>> grid = sim.corridor_grid(10.0, 4.0, 0.1)                    # a 10 x 4 m room
    >>> start, step = jnp.array([2.0, 2.0, 0.0]), jnp.array([0.2, 0.0, 0.0])
    >>> truth = start[None] + step[None] * jnp.arange(6.0)[:, None]  # [T, 3], truth[0] = start
    >>> angles = jnp.linspace(-jnp.pi / 2, jnp.pi / 2, 19)
    >>> ranges = maps.raycast(grid, truth, angles, 8.0)              # [T, 19], noise-free
    >>> scans = LaserScan(ranges, jnp.broadcast_to(angles, ranges.shape), ranges < 8.0)
    >>> increments = jnp.tile(step, (6, 1))                          # exact odometry [T, 3]
    >>> sensor = LikelihoodFieldModel.create(max_range=8.0, interpolation="bilinear")
    >>> data = (increments, scans, (sensor, grid, truth), (0.1, 0.1, 0.05), 64, 2)
    >>> start_motion = OdometryMotionModel.create(alphas=(0.2,) * 4)   # too noisy
    >>> result = fit(start_motion, run_evidence_loss, data, optax.adam(0.1), 20,
    ...              key=jax.random.key(0))
    >>> bool(result.losses[-1] < result.losses[0])              # the evidence rose
    True
    >>> [round(float(a), 2) for a in result.params.alphas]      # from 0.2 each
    [0.2, 0.05, 0.17, 0.2]
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from jaxtyping import Float, PRNGKeyArray, Scalar

from jaxloc.calibration.losses import negative_log_evidence, tracking_loss
from jaxloc.filters.differentiable import Soft, StopGradient
from jaxloc.filters.initialization import gaussian_pose_particles

__all__ = ["run_evidence_loss", "run_tracking_loss"]


def run_evidence_loss(motion: Any, data: tuple, key: PRNGKeyArray) -> Float[Scalar, ""]:
    """Negative log-evidence per step of the filter with ``motion``, averaged over
    ``B = data[5]`` runs (see the module docstring for ``data``)."""
    controls, observations, (sensor, world, poses), init_std, num_particles, batch = data

    def one(run_key):
        particles = gaussian_pose_particles(run_key, poses[0], num_particles, init_std)
        return negative_log_evidence(
            motion, sensor, run_key, particles, controls, observations, world, StopGradient()
        )

    return jnp.mean(jax.vmap(one)(jax.random.split(key, batch)))


def run_tracking_loss(sensor: Any, data: tuple, key: PRNGKeyArray) -> Float[Scalar, ""]:
    """Mean squared tracking error of the filter with ``sensor`` against the reference
    poses, soft resampling with ``alpha = data[5]`` (see the module docstring)."""
    controls, observations, (motion, world, poses), init_std, num_particles, alpha = data
    particles = gaussian_pose_particles(key, poses[0], num_particles, init_std)
    return tracking_loss(
        motion, sensor, key, particles, controls, observations, poses, world, Soft(alpha)
    )
