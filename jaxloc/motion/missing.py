"""Odometry that is sometimes missing: a random walk where no reading exists.

Some logs have scan gaps without any odometry reading (orebro: 219 of 236); their
increment is zero, yet the robot may have moved. Feeding that zero to the odometry
model pins the particles in place (its noise vanishes with the motion) and the
filter loses the robot. :class:`MissingOdometryMotionModel` wraps any motion model:
its control is ``(increment, missing)``; where ``missing`` is true the increment is a
guess (zero, or e.g. the last known increment: constant velocity) and the particles
follow it with a Gaussian random-walk step in the robot frame,

    x' = x (+) u (+) (e_x, e_y, e_theta),   e ~ N(0, diag(walk_std^2)),

and elsewhere the wrapped model applies unchanged.
"""

from __future__ import annotations

import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from jaxtyping import Array, Bool, Float, PRNGKeyArray

from jaxloc import geometry
from jaxloc._validation import check_shape, static_number
from jaxloc.motion.odometry import check_move, check_poses

__all__ = ["MissingOdometryMotionModel", "drop_increments", "last_read_increments"]


def _check_control(control) -> None:
    if not isinstance(control, tuple | list) or len(control) != 2:
        if isinstance(control, tuple | list):
            got = f"a {type(control).__name__} of {len(control)}"
        elif hasattr(control, "shape"):
            got = f"an array of shape {tuple(control.shape)}"
        else:
            got = type(control).__name__
        raise ValueError(
            f"control must be a pair (increment [3], missing []) for the missing-odometry "
            f"model, got {got}"
        )
    check_shape("control increment", control[0], "3", note="(dx, dy, dtheta)")
    check_shape("control missing", control[1], "", dtype="bool", note="(one flag per step)")


@struct.dataclass
class MissingOdometryMotionModel:
    """``base`` motion model plus a random walk for steps without odometry.

    Example:
        >>> from jaxloc.motion import OdometryMotionModel
        >>> model = MissingOdometryMotionModel.create(OdometryMotionModel.create())
        >>> poses, increment = jnp.zeros((500, 3)), jnp.array([0.5, 0.0, 0.0])
        >>> read = model.sample(jax.random.key(0), poses, (increment, jnp.bool_(False)))
        >>> walk = model.sample(jax.random.key(0), poses, (increment, jnp.bool_(True)))
        >>> round(float(read[:, 0].mean()), 1)                  # odometry read: moved 0.5 m
        0.5
        >>> [round(float(s), 1) for s in walk.std(axis=0)]      # missing: the random walk
        [0.5, 0.5, 0.6]
    """

    base: Any
    log_walk_std: Float[Array, "3"]

    @classmethod
    def create(cls, base, walk_std=(0.5, 0.5, 0.6)) -> MissingOdometryMotionModel:
        values = [float(v) for v in walk_std]
        if len(values) != 3 or any((not math.isfinite(v)) or v <= 0 for v in values):
            raise ValueError(
                f"missing-odometry walk_std must be 3 positive numbers, got {walk_std}"
            )
        return cls(base, jnp.log(jnp.asarray(values, jnp.float32)))

    @property
    def walk_std(self) -> Float[Array, "3"]:
        return jnp.exp(self.log_walk_std)

    def sample(
        self,
        key: PRNGKeyArray,
        poses: Float[Array, "N 3"],
        control: tuple[Float[Array, "3"], Bool[Array, ""]],
    ) -> Float[Array, "N 3"]:
        """``x' ~ base`` where odometry was read, the random walk where ``missing``.

        Raises:
            ValueError: at trace time, ``poses`` not ``[N, 3]`` floats or ``control``
                not ``(increment [3] floats, missing [] bool)``.
        """
        check_poses(poses)
        _check_control(control)
        increment, missing = control
        key_base, key_walk = jax.random.split(key)
        moved = self.base.sample(key_base, poses, increment)
        steps = jax.random.normal(key_walk, poses.shape, poses.dtype) * self.walk_std[None, :]
        guessed = geometry.compose(poses, jnp.broadcast_to(increment, poses.shape))
        walked = geometry.compose(guessed, steps)
        return jnp.where(missing, walked, moved)

    def log_prob(
        self,
        new_poses: Float[Array, "N 3"],
        poses: Float[Array, "N 3"],
        control: tuple[Float[Array, "3"], Bool[Array, ""]],
    ) -> Float[Array, "N"]:
        """``log p(x' | x, u)`` of the random walk where ``missing``, else the base model's."""
        check_move(new_poses, poses)
        _check_control(control)
        increment, missing = control
        guessed = geometry.compose(poses, jnp.broadcast_to(increment, poses.shape))
        step = geometry.relative_pose(guessed, new_poses) / self.walk_std[None, :]
        walk = (
            -0.5 * jnp.sum(step * step, axis=-1)
            - jnp.sum(self.log_walk_std)
            - 1.5 * math.log(2 * math.pi)
        )
        return jnp.where(missing, walk, self.base.log_prob(new_poses, poses, increment))


def _host_increments(increments, missing) -> tuple[np.ndarray, np.ndarray]:
    """``increments [T, ...]`` and ``missing [T]`` as new NumPy arrays (``missing`` bool)."""
    increments = np.array(increments)
    if increments.ndim < 1:
        raise ValueError(f"increments must be [T, ...], got shape {increments.shape}")
    check_shape("missing", missing, "T", dtype=None, sizes={"T": (len(increments), "increments")})
    return increments, np.array(missing, dtype=bool)


def drop_increments(
    increments: Float[Array, "T 3"], missing: Bool[Array, "T"], fraction: float, seed: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Remove a seeded random ``fraction`` of the odometry readings, for robustness studies.

    Step ``t`` is dropped when ``numpy.random.default_rng(seed).random(T)[t] < fraction``
    (never step 0); a dropped increment becomes zero and is marked missing.

    Returns:
        ``(increments [T, 3], missing [T], dropped [T])`` as new NumPy arrays.

    Raises:
        ValueError: ``missing`` not ``[T]``, or ``fraction`` not in ``[0, 1]``.

    Example:
        >>> increments, missing, dropped = drop_increments(
        ...     np.ones((6, 3)), np.zeros(6, bool), 0.5, seed=0)
        >>> bool(np.all(increments[dropped] == 0) and np.all(missing == dropped))
        True
    """
    increments, missing = _host_increments(increments, missing)
    fraction = static_number("fraction", fraction, low=0.0, high=1.0)
    dropped = np.random.default_rng(seed).random(len(increments)) < fraction
    dropped[:1] = False
    increments[dropped] = 0.0
    missing |= dropped
    return increments, missing, dropped


def last_read_increments(increments: Float[Array, "T 3"], missing: Bool[Array, "T"]) -> np.ndarray:
    """The constant-velocity guess for missing odometry: each missing increment replaced
    by the last one that was read (steps before the first reading take step 0's).

    Raises:
        ValueError: ``missing`` not ``[T]``.

    Example:
        >>> last_read_increments(np.array([[1.0], [2.0], [0.0], [0.0], [5.0]]),
        ...                      np.array([False, False, True, True, False])).ravel()
        array([1., 2., 2., 2., 5.])
    """
    increments, missing = _host_increments(increments, missing)
    last_read = np.maximum.accumulate(np.where(missing, 0, np.arange(len(missing))))
    return increments[last_read]
