"""Repeated drives of a :class:`~jaxloc.sim.LaserCameraRig` along known true poses.

:func:`rig_drives` simulates ``R`` drives along the same true poses ``[T, 3]``: drive
``r`` folds ``r`` into ``key`` and splits it into ``(odometry, observation, filter)``
keys; its odometry is :func:`~jaxloc.sim.drifting_odometry` (the motion model's noise,
then a wheel-scale error and a heading drift per metre) and its observations are the
rig's laser lines and wall textures at the true poses (:meth:`LaserCameraRig.observe`).
The third key is returned for the filter that tracks the drive, so every filter compared
on a drive can derive its randomness from the same key.

Example:
    >>> from jaxloc import sim
    >>> from jaxloc.motion import OdometryMotionModel
    >>> from jaxloc.sensors import WallWindow
    >>> scene = sim.corridor_world(jax.random.key(0), length=8.0, width=2.0)
    >>> rig = sim.corridor_rig(scene.world, 8.0, 2.0, max_range=4.0, num_beams=121,
    ...                        image_height=24, image_width=256)
    >>> poses = sim.weaving_drive(1.5, 4.3, (0.6, 1.4), num_weaves=1, speed=0.5, dt=0.4)
    >>> motion = OdometryMotionModel.create(alphas=(0.01, 0.01, 0.01, 0.01))
    >>> drives, keys = rig_drives(jax.random.key(1), rig, poses, motion, 2, scale_error=0.05,
    ...                           window=WallWindow(width_m=1.6, num_columns=32))
    >>> len(drives), drives[0].controls.shape, drives[0].observations.line_angle.shape
    (2, (16, 3), (16, 4))
"""

from __future__ import annotations

from typing import NamedTuple

import jax
from jaxtyping import Array, Float, PRNGKeyArray

from jaxloc._validation import static_int
from jaxloc.sensors import WallTextureObservation, WallWindow
from jaxloc.sensors.wall_texture import DEFAULT_WINDOW
from jaxloc.sim.laser_camera import LaserCameraRig
from jaxloc.sim.tours import drifting_odometry

__all__ = ["RigDrive", "rig_drives"]


class RigDrive(NamedTuple):
    """One simulated drive: odometry ``controls`` ``[T, 3]`` and stacked ``observations``
    ``[T]`` (a filter's ``(controls, observations)``)."""

    controls: Float[Array, "T 3"]
    observations: WallTextureObservation


def rig_drives(
    key: PRNGKeyArray,
    rig: LaserCameraRig,
    poses: Float[Array, "T 3"],
    motion,
    num_drives: int,
    scale_error: float = 0.0,
    heading_drift_rad_per_m: float = 0.0,
    window: WallWindow = DEFAULT_WINDOW,
    num_texture_walls: int = 2,
    max_texture_distance: float = 2.5,
) -> tuple[list[RigDrive], list[PRNGKeyArray]]:
    """``num_drives`` drives of ``rig`` along the true ``poses`` (see the module docstring).

    Args:
        key: PRNG key; drive ``r`` uses ``jax.random.split(fold_in(key, r), 3)``.
        rig: the laser and camera.
        poses: ``[T, 3]`` true poses of every drive.
        motion: the true motion model (its noise drives the odometry).
        num_drives: ``R``.
        scale_error, heading_drift_rad_per_m: the odometry's systematic drift.
        window, num_texture_walls, max_texture_distance: as :meth:`LaserCameraRig.observe`.

    Returns:
        ``(drives, filter_keys)``: ``R`` :class:`RigDrive` and their ``R`` filter keys.

    Raises:
        ValueError: ``num_drives`` below 1; the checks of
            :func:`~jaxloc.sim.drifting_odometry` and :meth:`LaserCameraRig.observe`.
    """
    drives, filter_keys = [], []
    for index in range(static_int("num_drives", num_drives)):
        key_odometry, key_observe, key_filter = jax.random.split(jax.random.fold_in(key, index), 3)
        controls = drifting_odometry(
            key_odometry, poses, motion, scale_error, heading_drift_rad_per_m
        )
        observations = rig.observe(
            key_observe, poses, window, num_texture_walls, max_texture_distance
        )
        drives.append(RigDrive(controls, observations))
        filter_keys.append(key_filter)
    return drives, filter_keys
