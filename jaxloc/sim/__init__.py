"""Seeded, jit/vmap-able simulation: worlds, trajectories, odometry, laser scans."""

from jaxloc.sim.laser import laser_beam_angles, simulate_scans
from jaxloc.sim.trajectories import noisy_odometry, true_increments, waypoint_trajectory
from jaxloc.sim.worlds import IndoorWorld, indoor_world

__all__ = [
    "IndoorWorld",
    "indoor_world",
    "laser_beam_angles",
    "noisy_odometry",
    "simulate_scans",
    "true_increments",
    "waypoint_trajectory",
]
