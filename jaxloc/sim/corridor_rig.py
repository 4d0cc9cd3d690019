"""A :class:`~jaxloc.sim.LaserCameraRig` in a :func:`~jaxloc.sim.corridor_world`, and the
texture map of the corridor's walls from a mapping run along its centre line.

* :func:`corridor_rig`: the rig of a corridor ``[0, length] x [0, width]``; the laser
  casts its rays in :func:`~jaxloc.sim.corridor_grid` (the same free rectangle, walls
  all around), the camera renders the corridor's world;
* :func:`corridor_texture_map`: the texture strips of the corridor's four walls (the
  first four segments of ``corridor_world(...).world``: ``y = 0``, ``y = width``,
  ``x = length``, ``x = 0``) from panoramas at :func:`~jaxloc.sim.centre_line_poses`
  (true poses), :meth:`LaserCameraRig.texture_map`.

Example:
    >>> from jaxloc import sim
    >>> from jaxloc.sensors import WallWindow
    >>> key_world, key_map = jax.random.split(jax.random.key(0))
    >>> scene = sim.corridor_world(key_world, length=8.0, width=2.0)
    >>> rig = corridor_rig(scene.world, 8.0, 2.0, resolution=0.02, max_range=4.0,
    ...                    num_beams=121, image_height=24, image_width=256)
    >>> window = WallWindow(width_m=1.6, num_columns=32)
    >>> world = corridor_texture_map(key_map, rig, 8.0, 2.0, step=0.5, window=window)
    >>> world.strip.shape                     # WallTextureMap: [walls, rows, strip columns]
    (4, 8, 160)
"""

from __future__ import annotations

import numpy as np
from jaxtyping import PRNGKeyArray

from jaxloc.sensors import WallTextureMap, WallWindow
from jaxloc.sensors.wall_texture import DEFAULT_WINDOW
from jaxloc.sim.corridor_drives import centre_line_poses
from jaxloc.sim.laser_camera import LaserCameraRig
from jaxloc.sim.panorama import PanoramaWorld
from jaxloc.sim.worlds import corridor_grid

__all__ = ["corridor_rig", "corridor_texture_map"]


def corridor_rig(
    world: PanoramaWorld,
    length: float,
    width: float,
    resolution: float = 0.02,
    margin: float = 0.2,
    **options,
) -> LaserCameraRig:
    """The laser and camera of :meth:`LaserCameraRig.create` in a corridor's ``world``.

    Args:
        world: ``corridor_world(key, length, width, ...).world``.
        length, width: the corridor's size (metres), as given to ``corridor_world``.
        resolution: cell size of the laser's occupancy grid (metres).
        margin: occupied border of the grid around the corridor (metres).
        **options: the sensors' settings, as :meth:`LaserCameraRig.create` (``num_beams``,
            ``max_range``, ``image_width``, ...).

    Returns:
        :class:`LaserCameraRig` with ``grid = corridor_grid(length, width, resolution,
        margin)``.
    """
    grid = corridor_grid(length, width, resolution, margin=margin)
    return LaserCameraRig.create(world, grid, **options)


def corridor_texture_map(
    key: PRNGKeyArray,
    rig: LaserCameraRig,
    length: float,
    width: float,
    step: float = 0.25,
    window: WallWindow = DEFAULT_WINDOW,
) -> WallTextureMap:
    """The texture strips of a corridor's four walls from a mapping run along its centre
    line: one noisy panorama every ``step`` metres (:func:`centre_line_poses`), each strip
    column taken from the mapping pose nearest to it (:func:`jaxloc.sensors.texture_strips`).

    Args:
        key: PRNG key of the camera noise.
        rig: the rig of a ``corridor_world`` (:func:`corridor_rig`).
        length, width: the corridor's size (metres).
        step: metres between mapping poses.
        window: the wall-image geometry (its column spacing is the strips').

    Returns:
        :class:`jaxloc.sensors.WallTextureMap` of ``L = 4`` walls.
    """
    poses = centre_line_poses(length, width, step)
    return rig.texture_map(key, poses, np.asarray(rig.world.segments[:4]), window)
