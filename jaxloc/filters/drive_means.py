"""A filter's mean trajectories over several drives, each from a Gaussian cloud at its start.

:func:`mean_trajectories` runs :func:`~jaxloc.filters.mean_trajectory` once per drive.
Drive ``r`` splits ``keys[r]`` into ``(key_init, key_run)`` and starts from ``N``
particles ``start + e_i``, ``e_i ~ N(0, diag(init_std^2))`` drawn with ``key_init`` (the
noise is added in the world frame, unlike :func:`~jaxloc.filters.gaussian_pose_particles`,
which composes it in the robot frame); the run uses ``key_run``. The filter is an
argument of the compiled program, so filters with the same structure (a sensor model
before and after calibration) share one compilation.

Example:
    >>> from jaxloc.filters import particle_filter
    >>> from jaxloc.motion import LinearGaussianMotionModel
    >>> from jaxloc.sensors import LinearGaussianSensor
    >>> motion = LinearGaussianMotionModel.create(jnp.eye(3), noise_std=0.05)   # x' = x + u
    >>> pf = particle_filter(motion, LinearGaussianSensor.create(jnp.eye(2, 3), noise_std=0.1))
    >>> start = jnp.array([2.0, 2.0, 0.0])
    >>> moves = [jnp.tile(jnp.array([0.2, 0.0, 0.0]), (6, 1)), jnp.zeros((6, 3))]   # R = 2
    >>> drives = [(u, (start[None] + jnp.cumsum(u, axis=0))[:, :2]) for u in moves]   # (x, y) seen
    >>> keys = list(jax.random.split(jax.random.key(0), 2))
    >>> means = mean_trajectories(pf, keys, start, 200, (0.1, 0.1, 0.05), drives)
    >>> [m.shape for m in means], [round(float(m[-1, 0]), 1) for m in means]   # final x
    ([(6, 3), (6, 3)], [3.2, 2.0])
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, PRNGKeyArray

from jaxloc._validation import check_shape
from jaxloc.filters.localization import _check_cloud
from jaxloc.filters.tracking import mean_trajectory

__all__ = ["mean_trajectories"]


def mean_trajectories(
    pf: Any,
    keys: Sequence[PRNGKeyArray],
    start: Float[Array, "3"],
    num_particles: int,
    init_std: Sequence[float],
    drives: Sequence[tuple[Any, Any]],
    world: Any = None,
) -> list[np.ndarray]:
    """The filter's mean estimate after every step of each drive (host arrays).

    Args:
        pf: a :class:`~jaxloc.filters.ParticleFilter` over SE(2) poses.
        keys: one PRNG key per drive.
        start: ``[3]`` the known start pose of every drive.
        num_particles: ``N``.
        init_std: ``[3]`` standard deviations of the initial cloud (m, m, rad).
        drives: ``(controls, observations)`` per drive, pytrees with a leading time axis.
        world: the map, passed to the sensor model.

    Returns:
        One ``[T, 3]`` NumPy array per drive.

    Raises:
        ValueError: ``len(keys) != len(drives)``, ``start`` not ``[3]``,
            ``num_particles`` below 1, or ``init_std`` not three numbers ``>= 0``.
    """
    if len(keys) != len(drives):
        raise ValueError(f"keys must have one key per drive ({len(drives)}), got {len(keys)}")
    check_shape("start", start, "3", dtype="real", note="(x, y, theta)")
    num_particles, init_std = _check_cloud(num_particles, init_std)
    spread = jnp.asarray(init_std)[None, :]
    estimates = []
    for key, (controls, observations) in zip(keys, drives, strict=True):
        key_init, key_run = jax.random.split(key)
        particles = start[None, :] + jax.random.normal(key_init, (num_particles, 3)) * spread
        means = mean_trajectory(pf, key_run, particles, controls, observations, world)
        estimates.append(np.asarray(means))
    return estimates
