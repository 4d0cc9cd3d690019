"""Maps: occupancy grids (ROS ``map_server`` files), distance fields, ray casting.

Example:
    >>> from jaxloc import maps
    >>> grid = maps.OccupancyGrid.from_ros_yaml("intel.yaml")
    >>> ranges = maps.raycast(grid, poses, beam_angles, max_range=30.0)   # [N, B]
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
