"""Drives along a straight corridor ``[0, length] x [0, width]`` that runs along ``+x``.

* :func:`weaving_drive`: a zig-zag between two lateral offsets at constant speed
  (:func:`jaxloc.sim.waypoint_trajectory`), the test drive of a corridor;
* :func:`centre_line_poses`: evenly spaced poses on the centre line, heading ``+x``
  (a mapping run).

Odometry for such a drive: :func:`jaxloc.sim.drifting_odometry` (noise, wheel-scale
error, heading drift).

Example:
    >>> from jaxloc.motion import OdometryMotionModel
    >>> from jaxloc.sim import drifting_odometry
    >>> poses = weaving_drive(1.5, 25.5, (0.6, 1.4), num_weaves=4, speed=0.5, dt=0.4)
    >>> poses.shape                                                      # [T, 3]
    (125, 3)
    >>> motion = OdometryMotionModel.create(alphas=(0.01, 0.01, 0.01, 0.01))
    >>> controls = drifting_odometry(jax.random.key(0), poses, motion, 0.02, 0.0)  # 2 % scale
    >>> controls.shape                                                   # [T, 3] increments
    (125, 3)
    >>> centre_line_poses(30.0, 2.0, step=0.25).shape                    # a mapping run
    (120, 3)
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from jaxloc.sim.trajectories import waypoint_trajectory

__all__ = ["centre_line_poses", "weaving_drive"]


def weaving_drive(
    start_x: float,
    end_x: float,
    weave: tuple[float, float],
    num_weaves: int,
    speed: float = 0.5,
    dt: float = 0.4,
) -> Float[Array, "T 3"]:
    """Poses ``[T, 3]`` of a weaving drive from ``x = start_x`` to ``end_x``, one every
    ``dt`` seconds at ``speed`` m/s.

    The waypoints are ``2 num_weaves + 1`` evenly spaced ``x`` values whose ``y``
    alternates between ``weave[0]`` and ``weave[1]``; the first and the last sit half-way
    between them. ``T = ceil(L / (speed dt)) + 1`` for the polyline's length ``L``, so the
    drive reaches the last waypoint.

    Example:
        >>> weaving_drive(1.5, 4.3, (0.6, 1.4), num_weaves=1, speed=0.5, dt=0.4).shape
        (16, 3)
    """
    xs = np.linspace(start_x, end_x, 2 * num_weaves + 1)
    ys = np.where(np.arange(xs.size) % 2 == 0, weave[0], weave[1])
    ys[0] = ys[-1] = 0.5 * (weave[0] + weave[1])
    waypoints = jnp.asarray(np.stack([xs, ys], 1), jnp.float32)
    path = float(np.sum(np.hypot(np.diff(xs), np.diff(ys))))
    num_steps = int(math.ceil(path / (speed * dt))) + 1
    return waypoint_trajectory(waypoints, num_steps, speed=speed, dt=dt)


def centre_line_poses(length: float, width: float, step: float) -> Float[Array, "P 3"]:
    """Poses ``[P, 3]`` at ``x = step / 2, 3 step / 2, ... < length``, ``y = width / 2``,
    heading 0.

    Example:
        >>> centre_line_poses(8.0, 2.0, 0.5)[:2]
        Array([[0.25, 1.  , 0.  ],
               [0.75, 1.  , 0.  ]], dtype=float32)
    """
    xs = np.arange(0.5 * step, length, step)
    return jnp.asarray(np.stack([xs, np.full_like(xs, 0.5 * width), 0 * xs], 1), jnp.float32)
