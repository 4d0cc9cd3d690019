"""jaxloc.sensors.mean_endpoint_distances against the analytic distance to one straight wall
(beams, laser mount and mask), the likelihood field's own distance lookup, and one-line
errors for bad input (no valid beam, wrong shapes)."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

from jaxloc import maps
from jaxloc.sensors import LaserScan, mean_endpoint_distances


@pytest.mark.slow
def test_distance_to_a_straight_wall():
    data = np.zeros((60, 80), np.int8)
    data[:, 60] = 100  # the wall's cells span x in [6.0, 6.1) m
    grid = maps.OccupancyGrid.create(data, resolution=0.1)
    angles = jnp.array([-0.3, 0.0, 0.2, 1.0])
    ranges = jnp.array([2.0, 3.0, 1.5, 4.0])
    mask = jnp.array([True, True, True, False])  # the last beam is left out
    poses = jnp.array([[1.0, 3.0, 0.0], [2.0, 2.5, 0.1], [0.5, 3.2, -0.05]])
    laser = (0.2, 0.0, 0.0)
    got = mean_endpoint_distances(grid, poses, LaserScan(ranges, angles, mask), laser)
    assert got.shape == (3,)
    for p, pose in enumerate(np.asarray(poses)):
        x0 = pose[0] + laser[0] * math.cos(pose[2])
        ends = x0 + np.asarray(ranges) * np.cos(pose[2] + np.asarray(angles))
        # the distance field measures from cell centres: the wall's is x = 6.05 m
        expected = np.abs(6.05 - ends)[np.asarray(mask)].mean()
        assert abs(got[p] - expected) < 0.08, (p, got[p], expected)
    lookup = maps.lookup_distance(grid, jnp.array([[6.05 - 1.0, 3.0]]))
    assert abs(float(lookup[0]) - 1.0) < 0.05


def test_bad_input_names_the_argument():
    grid = maps.OccupancyGrid.create(np.zeros((20, 20), np.int8), resolution=0.1)
    scan = LaserScan(jnp.array([1.0, 2.0]), jnp.zeros(2), jnp.array([True, False]))
    poses = jnp.array([[1.0, 1.0, 0.0]])
    cases = [
        ((grid, poses, scan.replace(mask=jnp.zeros(2, bool))),
         r"^scan.mask must select at least one beam, got none$"),
        ((grid, poses[:, :2], scan), r"^poses must have shape \[P, 3\] \(x, y, theta\)"),
        ((grid, poses, scan.replace(mask=jnp.ones(3, bool))),
         r"^scan.mask must have shape \[M\] with M = 2 \(as scan.ranges\), got \(3,\)$"),
        ((grid, poses, scan, (0.1, 0.0)), r"^laser_pose: expected \(x, y, theta\)"),
        ((grid.data, poses, scan), r"^grid must be an OccupancyGrid"),
    ]  # fmt: skip
    for args, message in cases:
        with pytest.raises(ValueError, match=message):
            mean_endpoint_distances(*args)
