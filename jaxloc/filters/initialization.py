"""Initial particle sets for pose tracking: a Gaussian cloud around a known start pose.

(For global localization, start uniformly over the free space with
:func:`jaxloc.maps.sample_free_poses`.)
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, PRNGKeyArray

from jaxloc import geometry

__all__ = ["gaussian_pose_particles"]


def gaussian_pose_particles(
    key: PRNGKeyArray,
    pose: Float[Array, "3"],
    num: int,
    std: Sequence[float] | Float[Array, "3"],
) -> Float[Array, "num 3"]:
    """``num`` poses ``pose (+) e_i`` with ``e_i ~ N(0, diag(std^2))`` in the robot frame.

    The noise is composed on the right (:func:`jaxloc.geometry.compose`), so ``std``
    is ``(along, across, heading)`` of the start pose (metres, metres, radians), and
    the headings are wrapped to ``[-pi, pi]`` (:func:`jaxloc.geometry.wrap_angle`).

    Args:
        key: PRNG key.
        pose: ``[3]`` start pose ``(x, y, theta)``.
        num: number of particles (static).
        std: ``[3]`` standard deviations, ``>= 0``.

    Returns:
        ``[num, 3]`` particles (float32).

    Example:
        >>> start = jnp.array([1.0, 2.0, 0.0])
        >>> particles = gaussian_pose_particles(jax.random.key(0), start, 500, (0.1, 0.1, 0.05))
        >>> particles.shape, [round(float(s), 2) for s in particles.std(axis=0)]
        ((500, 3), [0.1, 0.1, 0.05])
    """
    noise = jax.random.normal(key, (num, 3)) * jnp.asarray(std, jnp.float32)[None, :]
    return geometry.compose(jnp.asarray(pose, jnp.float32)[None, :], noise)
