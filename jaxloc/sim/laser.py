"""Simulated laser scans from the beam model."""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float, PRNGKeyArray

from jaxloc import maps

__all__ = ["simulate_scans", "laser_beam_angles"]


def laser_beam_angles(num_beams: int = 181, field_of_view_deg: float = 180.0) -> Float[Array, "B"]:
    """Evenly spaced beam angles over the field of view, centred ahead, inclusive."""
    half = jnp.deg2rad(field_of_view_deg) / 2
    return jnp.linspace(-half, half, num_beams, dtype=jnp.float32)


def simulate_scans(
    key: PRNGKeyArray,
    poses: Float[Array, "T 3"],
    grid: maps.OccupancyGrid,
    beam_angles: Float[Array, "B"],
    beam_model,
) -> Float[Array, "T B"]:
    """Scans ``[T, B]`` drawn from ``beam_model`` at ``poses`` (no-return as ``inf``).

    Ray casting is exact (:func:`jaxloc.maps.raycast`); each reading is drawn from the
    hit / short / max / random mixture of ``beam_model`` (see ``BeamModel.sample_ranges``).
    """
    sensor_poses = poses
    if tuple(beam_model.laser_pose) != (0.0, 0.0, 0.0):
        from jaxloc import geometry

        sensor_poses = geometry.compose(poses, jnp.asarray(beam_model.laser_pose, poses.dtype))
    expected = maps.raycast(grid, sensor_poses, beam_angles, beam_model.max_range)
    return beam_model.sample_ranges(key, expected)
