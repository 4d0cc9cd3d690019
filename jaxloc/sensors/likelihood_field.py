"""Likelihood-field laser model (Thrun, Burgard, Fox, *Probabilistic Robotics*, section 6.4).

Each scored beam's end point is projected into the map; with ``d`` the distance
from the end point to the nearest occupied cell (a distance transform of the map,
``OccupancyGrid.distance``),

    p(z | x, m) = w_hit N(d; 0, s^2) + w_rand / z_max,

and a scan's log-likelihood is ``temperature * sum_b log p(z_b)``. End points
outside the map get the grid's capped distance, so they score about the
``w_rand`` floor. No-return beams are not scored (Prob. Rob. skips max-range
readings; :func:`jaxloc.sensors.select_beams` masks them).

``interpolation="nearest"`` reads the distance of the cell that holds the end
point (the classical model); ``"bilinear"`` interpolates the field and has
finite gradients w.r.t. the pose.

Speed: with ``nearest``, end points are computed directly in cell units of the
grid (the particle poses are moved into the grid frame once, so each beam costs
a few multiply-adds, a floor and one gather from the flattened field).
:meth:`LikelihoodFieldModel.precompute` goes further, as ROS AMCL does: it stores
the per-cell log-density ``log p(d(cell))`` so a beam costs one gather and no
transcendental function. The table is a function of the parameters at the time
it is built: call ``precompute`` inside a loss that learns ``sigma``.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from flax import struct
from jaxtyping import Array, Float

from jaxloc import geometry, maps
from jaxloc.sensors._common import check_laser_pose, check_positive, laser_poses, mixture_logits
from jaxloc.sensors.laser import LaserScan

__all__ = ["LikelihoodFieldModel", "beam_endpoints"]

_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)


def beam_endpoints(
    sensor_poses: Float[Array, "N 3"], ranges: Float[Array, "M"], beam_angles: Float[Array, "M"]
) -> Float[Array, "N M 2"]:
    """World coordinates of beam end points for every sensor pose."""
    local_x = ranges * jnp.cos(beam_angles)
    local_y = ranges * jnp.sin(beam_angles)
    c = jnp.cos(sensor_poses[:, 2:3])
    s = jnp.sin(sensor_poses[:, 2:3])
    x = sensor_poses[:, 0:1] + c * local_x[None, :] - s * local_y[None, :]
    y = sensor_poses[:, 1:2] + s * local_x[None, :] + c * local_y[None, :]
    return jnp.stack([x, y], axis=-1)


@struct.dataclass
class LikelihoodFieldModel:
    """Likelihood-field model; build with :meth:`create`.

    Example:
        >>> model = LikelihoodFieldModel.create(sigma=0.2, max_range=30.0)
        >>> log_lik = model.log_likelihood(scan, particles, grid)   # [N]
    """

    mixture_logits: Float[Array, "2"]
    log_sigma: Float[Array, ""]
    max_range: float = struct.field(pytree_node=False, default=30.0)
    min_range: float = struct.field(pytree_node=False, default=0.0)
    temperature: float = struct.field(pytree_node=False, default=1.0)
    interpolation: str = struct.field(pytree_node=False, default="nearest")
    laser_pose: tuple = struct.field(pytree_node=False, default=(0.0, 0.0, 0.0))
    table: Float[Array, "HW"] | None = None

    @classmethod
    def create(
        cls,
        z_hit: float = 0.9,
        z_rand: float = 0.1,
        sigma: float = 0.2,
        max_range: float = 30.0,
        min_range: float = 0.0,
        temperature: float = 1.0,
        interpolation: str = "nearest",
        laser_pose=(0.0, 0.0, 0.0),
    ) -> LikelihoodFieldModel:
        """Build from readable values (weights must form a mixture; scales > 0)."""
        logits = mixture_logits("likelihood field", (z_hit, z_rand), ("hit", "rand"))
        sigma = check_positive("likelihood field sigma", sigma)
        max_range = check_positive("likelihood field max_range", max_range)
        temperature = check_positive("likelihood field temperature", temperature)
        if not 0.0 <= float(min_range) < max_range:
            raise ValueError(
                f"likelihood field min_range must be in [0, max_range), got {min_range}"
            )
        if interpolation not in ("nearest", "bilinear"):
            raise ValueError(
                "likelihood field interpolation must be 'nearest' or 'bilinear', "
                f"got {interpolation!r}"
            )
        return cls(
            logits,
            jnp.asarray(math.log(sigma), jnp.float32),
            max_range,
            float(min_range),
            temperature,
            interpolation,
            check_laser_pose(laser_pose),
        )

    @property
    def weights(self) -> Float[Array, "2"]:
        """Mixture weights (hit, rand)."""
        return jax.nn.softmax(self.mixture_logits)

    @property
    def sigma(self) -> Float[Array, ""]:
        return jnp.exp(self.log_sigma)

    def log_density_of_distance(self, distance: Float[Array, "..."]) -> Float[Array, "..."]:
        """``log(w_hit N(d; 0, s^2) + w_rand / z_max)`` per end point."""
        log_w = jax.nn.log_softmax(self.mixture_logits)
        log_hit = (
            log_w[0] - 0.5 * jnp.square(distance / self.sigma) - self.log_sigma - _HALF_LOG_2PI
        )
        log_rand = log_w[1] - math.log(self.max_range)
        return jnp.logaddexp(log_hit, log_rand)

    def precompute(self, grid: maps.OccupancyGrid) -> LikelihoodFieldModel:
        """This model with the per-cell log-density table of ``grid`` cached (``[H*W]``).

        The result must be used with the same ``grid``; it scores exactly like the
        uncached model with ``interpolation="nearest"``.
        """
        if self.interpolation != "nearest":
            raise ValueError("LikelihoodFieldModel.precompute needs interpolation='nearest'")
        return self.replace(table=self.log_density_of_distance(grid.distance).reshape(-1))

    def log_likelihood(
        self, observation: LaserScan, poses: Float[Array, "N 3"], world: maps.OccupancyGrid
    ) -> Float[Array, "N"]:
        """``temperature * sum_b log p(z_b | x_i, m)`` over the scored beams, ``[N]``."""
        ranges = jnp.where(observation.mask, observation.ranges, 0.0)
        sensor_poses = laser_poses(poses, self.laser_pose)
        if self.interpolation == "bilinear":
            endpoints = beam_endpoints(sensor_poses, ranges, observation.beam_angles)
            distance = maps.lookup_distance(world, endpoints, interpolation="bilinear")
            log_density = self.log_density_of_distance(distance)
        else:
            log_density = self._nearest_log_density(
                sensor_poses, ranges, observation.beam_angles, world
            )
        log_density = jnp.where(observation.mask[None, :], log_density, 0.0)
        return self.temperature * jnp.sum(log_density, axis=-1)

    def _nearest_log_density(self, sensor_poses, ranges, beam_angles, world):
        """Per-beam log-density with the end point's cell read from the flattened grid."""
        height, width = world.data.shape
        scale = 1.0 / world.resolution
        in_grid = geometry.relative_pose(world.origin[None, :], sensor_poses)  # [N, 3]
        c = jnp.cos(in_grid[:, 2:3])
        s = jnp.sin(in_grid[:, 2:3])
        local_x = (ranges * jnp.cos(beam_angles) * scale)[None, :]
        local_y = (ranges * jnp.sin(beam_angles) * scale)[None, :]
        col = jnp.floor(in_grid[:, 0:1] * scale + c * local_x - s * local_y)
        row = jnp.floor(in_grid[:, 1:2] * scale + s * local_x + c * local_y)
        inside = (col >= 0) & (col < width) & (row >= 0) & (row < height)
        flat = jnp.where(inside, row * width + col, 0).astype(jnp.int32)
        if self.table is not None:
            outside = self.log_density_of_distance(jnp.float32(world.max_distance))
            return jnp.where(inside, self.table[flat], outside)
        distance = jnp.where(inside, world.distance.reshape(-1)[flat], world.max_distance)
        return self.log_density_of_distance(distance)
