"""Seeded, jit/vmap-able simulation: worlds, trajectories, odometry, laser scans."""

from jaxloc.sim.laser import laser_beam_angles, simulate_scans
from jaxloc.sim.panorama import (
    LightingCondition,
    PanoramaLabels,
    PanoramaScene,
    PanoramaWorld,
    add_noise,
    apply_lighting,
    building_world,
    corridor_world,
    free_grid_positions,
    free_space_mask,
    occlude,
    panorama_column_bearings,
    panorama_elevations,
    panorama_labels,
    random_lighting,
    region_of,
    render_panorama,
    render_panoramas,
    room_world,
    sample_free_positions,
    sample_lighting,
    shadow_mask,
)
from jaxloc.sim.trajectories import noisy_odometry, true_increments, waypoint_trajectory
from jaxloc.sim.worlds import IndoorWorld, corridor_grid, indoor_world

__all__ = [
    "IndoorWorld",
    "LightingCondition",
    "PanoramaLabels",
    "PanoramaScene",
    "PanoramaWorld",
    "add_noise",
    "apply_lighting",
    "building_world",
    "corridor_grid",
    "corridor_world",
    "free_grid_positions",
    "free_space_mask",
    "indoor_world",
    "laser_beam_angles",
    "noisy_odometry",
    "occlude",
    "panorama_column_bearings",
    "panorama_elevations",
    "panorama_labels",
    "random_lighting",
    "region_of",
    "render_panorama",
    "render_panoramas",
    "room_world",
    "sample_free_positions",
    "sample_lighting",
    "shadow_mask",
    "simulate_scans",
    "true_increments",
    "waypoint_trajectory",
]

# Narrowband RF channels of a twisted device (ALGORITHMS.md section 5).
from jaxloc.sim.rf import (  # noqa: E402
    WAVELENGTH_2_4GHZ,
    WAVELENGTH_5GHZ,
    TwistPath,
    azimuth_to,
    polar_angle_to,
    rotation_channels,
    twist_path,
)

__all__ += [
    "WAVELENGTH_2_4GHZ",
    "WAVELENGTH_5GHZ",
    "TwistPath",
    "azimuth_to",
    "polar_angle_to",
    "rotation_channels",
    "twist_path",
]
