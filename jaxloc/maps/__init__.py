"""Maps: occupancy grids (ROS ``map_server`` files), distance fields, ray casting.

Example:
    >>> from jaxloc import maps, sim
    >>> sim.corridor_grid(10.0, 4.0, 0.1).to_ros_yaml("room.yaml")    # a 10 x 4 m room
    >>> grid = maps.OccupancyGrid.from_ros_yaml("room.yaml")            # + room.pgm
    >>> poses = jnp.array([[5.0, 2.0, 0.0], [1.0, 1.0, jnp.pi / 2]])     # [N, 3]
    >>> beam_angles = jnp.array([0.0, jnp.pi / 2, jnp.pi])               # [B], robot frame
    >>> maps.raycast(grid, poses, beam_angles, max_range=30.0)          # [N, B] metres
    Array([[5., 2., 5.],
           [3., 1., 1.]], dtype=float32)
"""

from jaxloc.maps.distance import distance_field
from jaxloc.maps.grid import (
    DEFAULT_MAX_DISTANCE,
    FREE,
    OCCUPIED,
    UNKNOWN,
    OccupancyGrid,
    cell_indices,
    grid_to_world,
    is_free,
    lookup_distance,
    sample_free_poses,
    world_to_grid,
)
from jaxloc.maps.ray_casting import raycast, raycast_differentiable

__all__ = [
    "DEFAULT_MAX_DISTANCE",
    "FREE",
    "OCCUPIED",
    "UNKNOWN",
    "OccupancyGrid",
    "cell_indices",
    "distance_field",
    "grid_to_world",
    "is_free",
    "lookup_distance",
    "raycast",
    "raycast_differentiable",
    "sample_free_poses",
    "world_to_grid",
]
