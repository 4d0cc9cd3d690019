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

Gradients: without the table, a scan's log-density goes through
:func:`scan_log_density`, whose derivative rule sums the parameter sensitivities in
the same pass as the value, so reverse mode keeps a few per-particle numbers per
scan instead of the ``[N, M]`` graph of ``logaddexp`` (the MCL filter's gradient step
then costs about as much as its forward step; see the README's Speed section).
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from jaxtyping import Array, Bool, Float

from jaxloc import geometry, maps
from jaxloc._validation import check_shape, static_number
from jaxloc.maps.grid import check_grid
from jaxloc.sensors._common import (
    check_laser_pose,
    is_symbolic_zero,
    laser_poses,
    mixture_logits,
    sum_columns,
)
from jaxloc.sensors.laser import LaserScan, check_scan

__all__ = ["LikelihoodFieldModel", "beam_endpoints", "scan_log_density"]

_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)


def beam_endpoints(
    sensor_poses: Float[Array, "N 3"], ranges: Float[Array, "M"], beam_angles: Float[Array, "M"]
) -> Float[Array, "N M 2"]:
    """World coordinates of beam end points for every sensor pose."""
    sizes = {}
    check_shape("sensor_poses", sensor_poses, "N 3", note="(x, y, theta)")
    check_shape("ranges", ranges, "M", sizes=sizes)
    check_shape("beam_angles", beam_angles, "M", sizes=sizes)
    local_x = ranges * jnp.cos(beam_angles)
    local_y = ranges * jnp.sin(beam_angles)
    c = jnp.cos(sensor_poses[:, 2:3])
    s = jnp.sin(sensor_poses[:, 2:3])
    x = sensor_poses[:, 0:1] + c * local_x[None, :] - s * local_y[None, :]
    y = sensor_poses[:, 1:2] + s * local_x[None, :] + c * local_y[None, :]
    return jnp.stack([x, y], axis=-1)


def _log_density_terms(distance, mixture_logits, log_sigma, max_range: float):
    """``(log w, d / s, log of the hit term, log p(d))`` elementwise, ``s = exp(log_sigma)``:
    the value (last) and what its derivative rule reuses."""
    log_w = jax.nn.log_softmax(mixture_logits)
    scaled = distance / jnp.exp(log_sigma)
    log_hit = log_w[0] - 0.5 * jnp.square(scaled) - log_sigma - _HALF_LOG_2PI
    return log_w, scaled, log_hit, jnp.logaddexp(log_hit, log_w[1] - math.log(max_range))


def _log_density(distance, mixture_logits, log_sigma, max_range: float):
    """``log(w_hit N(d; 0, s^2) + w_rand / z_max)`` elementwise, ``s = exp(log_sigma)``."""
    return _log_density_terms(distance, mixture_logits, log_sigma, max_range)[3]


def scan_log_density(
    distance: Float[Array, "N M"],
    mask: Bool[Array, "M"],
    mixture_logits: Float[Array, "2"],
    log_sigma: Float[Array, ""],
    max_range: float,
) -> Float[Array, "N"]:
    """``sum_b m_b log(w_hit N(d_ib; 0, s^2) + w_rand / z_max)`` for every row ``i``.

    ``distance[i, b]`` is beam ``b``'s end-point distance for pose ``i``, ``mask[b]``
    whether beam ``b`` is scored, ``mixture_logits`` the (hit, rand) logits, ``s =
    exp(log_sigma)`` and ``max_range`` a static ``z_max > 0``.

    The derivative rule is written out (a ``custom_jvp``: forward and reverse mode).
    With ``p_ib = w_hit N(d_ib; 0, s^2) / p(z_b | x_i)`` the hit component's share of
    beam ``b`` and ``u = log w = log_softmax(mixture_logits)``,

        d/du_hit = sum_b m_b p_ib,          d/du_rand = sum_b m_b (1 - p_ib),
        d/dlog s = sum_b m_b p_ib ((d_ib / s)^2 - 1),
        d/dd_ib  = -m_b p_ib d_ib / s^2.

    The sums are taken in the same pass as the value (one variadic reduction), so
    reverse mode keeps two ``[N]`` residuals per scan instead of transposing the
    ``[N, M]`` graph of ``logaddexp``; the ``[N, M]`` term for ``d`` is formed only where
    ``distance`` has a tangent (bilinear look-up; a nearest-cell look-up has none).
    Under differentiation the value comes from that pass: the same terms, summed by
    another reduction, so equal to float rounding.
    """
    distance, mask = jnp.asarray(distance), jnp.asarray(mask)
    mixture_logits, log_sigma = jnp.asarray(mixture_logits), jnp.asarray(log_sigma)
    if mask.dtype != jnp.bool_:
        raise ValueError(f"scan_log_density: mask must be booleans, got dtype {mask.dtype}")
    if distance.ndim != 2 or mask.shape != distance.shape[1:]:
        raise ValueError(
            "scan_log_density: distance must be [N, M] and mask [M], got distance "
            f"{distance.shape} and mask {mask.shape}"
        )
    if mixture_logits.shape != (2,) or log_sigma.shape != ():
        raise ValueError(
            "scan_log_density: mixture_logits must be [2] and log_sigma a scalar, got "
            f"{mixture_logits.shape} and {log_sigma.shape}"
        )
    max_range = static_number("scan_log_density max_range", max_range, low=0.0, low_open=True)
    return _scan_log_density(distance, mask, mixture_logits, log_sigma, max_range)


@functools.partial(jax.custom_jvp, nondiff_argnums=(4,))
def _scan_log_density(distance, mask, mixture_logits, log_sigma, max_range: float):
    terms = _log_density(distance, mixture_logits, log_sigma, max_range)
    return jnp.sum(jnp.where(mask[None, :], terms, 0.0), axis=-1)


def _scan_log_density_jvp(max_range, primals, tangents):
    distance, mask, logits, log_sigma = primals
    t_distance, _, t_logits, t_log_sigma = tangents
    log_w, scaled, log_hit, terms = _log_density_terms(distance, logits, log_sigma, max_range)
    share = jnp.exp(log_hit - terms)  # p_ib
    beam_mask = mask[None, :]
    columns = [jnp.where(beam_mask, terms, 0.0)]
    if not is_symbolic_zero(t_logits):
        columns.append(jnp.where(beam_mask, share, 0.0))
    if not is_symbolic_zero(t_log_sigma):
        columns.append(jnp.where(beam_mask, share * (jnp.square(scaled) - 1.0), 0.0))
    sums = list(sum_columns(*columns))
    value = sums.pop(0)
    out = jnp.zeros_like(value)
    if not is_symbolic_zero(t_logits):
        hit_share = sums.pop(0)
        count = jnp.sum(mask).astype(value.dtype)
        t_log_w = t_logits - jnp.sum(jnp.exp(log_w) * t_logits)
        out = out + hit_share * (t_log_w[0] - t_log_w[1]) + count * t_log_w[1]
    if not is_symbolic_zero(t_log_sigma):
        out = out + sums.pop(0) * t_log_sigma
    if not is_symbolic_zero(t_distance):
        slope = jnp.where(beam_mask, -share * scaled / jnp.exp(log_sigma), 0.0)
        out = out + jnp.sum(slope * t_distance, axis=-1)
    return value, out


_scan_log_density.defjvp(_scan_log_density_jvp, symbolic_zeros=True)


@struct.dataclass
class LikelihoodFieldModel:
    """Likelihood-field model; build with :meth:`create`.

    Example:
        >>> from jaxloc import maps, sim
        >>> from jaxloc.sensors import select_beams
        >>> grid = sim.corridor_grid(10.0, 4.0, 0.1)                      # a 10 x 4 m room
        >>> angles = jnp.linspace(-jnp.pi / 2, jnp.pi / 2, 19)
        >>> ranges = maps.raycast(grid, jnp.array([[5.0, 2.0, 0.0]]), angles, 8.0)[0]
        >>> scan = select_beams(ranges, angles, 19, 0.0, 8.0)             # seen from (5, 2, 0)
        >>> particles = jnp.array([[5.0, 2.0, 0.0], [5.0, 2.5, 0.0], [5.0, 2.0, 0.3]])
        >>> model = LikelihoodFieldModel.create(sigma=0.2, max_range=8.0)
        >>> log_lik = jax.jit(model.log_likelihood)(scan, particles, grid)   # [N]
        >>> [round(float(v), 1) for v in log_lik]                         # the true pose first
        [10.5, -55.7, -44.3]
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
        sigma = static_number("likelihood field sigma", sigma, low=0.0, low_open=True)
        max_range = static_number("likelihood field max_range", max_range, low=0.0, low_open=True)
        temperature = static_number(
            "likelihood field temperature", temperature, low=0.0, low_open=True
        )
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
        return _log_density(distance, self.mixture_logits, self.log_sigma, self.max_range)

    def precompute(self, grid: maps.OccupancyGrid) -> LikelihoodFieldModel:
        """This model with the per-cell log-density table of ``grid`` cached (``[H*W]``).

        The result must be used with the same ``grid``; it scores exactly like the
        uncached model with ``interpolation="nearest"``.
        """
        if self.interpolation != "nearest":
            raise ValueError("LikelihoodFieldModel.precompute needs interpolation='nearest'")
        check_grid(grid)
        return self.replace(table=self.log_density_of_distance(grid.distance).reshape(-1))

    def log_likelihood(
        self, observation: LaserScan, poses: Float[Array, "N 3"], world: maps.OccupancyGrid
    ) -> Float[Array, "N"]:
        """``temperature * sum_b log p(z_b | x_i, m)`` over the scored beams, ``[N]``.

        Raises:
            ValueError: at trace time, naming the argument: ``observation`` not a
                :class:`LaserScan` of ``[M]`` fields, ``poses`` not ``[N, 3]`` floats,
                ``world`` not an :class:`~jaxloc.maps.OccupancyGrid`, or a cached
                ``table`` built for a grid of another size.
        """
        self._check(observation, poses, world)
        ranges = jnp.where(observation.mask, observation.ranges, 0.0)
        sensor_poses = laser_poses(poses, self.laser_pose)
        if self.interpolation == "bilinear":
            endpoints = beam_endpoints(sensor_poses, ranges, observation.beam_angles)
            distance = maps.lookup_distance(world, endpoints, interpolation="bilinear")
        else:
            inside, flat = self._nearest_cells(sensor_poses, ranges, observation.beam_angles, world)
            if self.table is not None:
                outside = self.log_density_of_distance(jnp.float32(world.max_distance))
                log_density = jnp.where(inside, self.table[flat], outside)
                log_density = jnp.where(observation.mask[None, :], log_density, 0.0)
                return self.temperature * jnp.sum(log_density, axis=-1)
            distance = jnp.where(inside, world.distance.reshape(-1)[flat], world.max_distance)
        total = _scan_log_density(
            distance, observation.mask, self.mixture_logits, self.log_sigma, self.max_range
        )
        return self.temperature * total

    def _check(self, observation, poses, world) -> None:
        check_scan(observation)
        check_shape("poses", poses, "N 3", note="(x, y, theta)")
        check_grid(world, "world")
        if self.table is not None and self.table.shape != (world.data.size,):
            height, width = world.data.shape
            raise ValueError(
                f"LikelihoodFieldModel table has shape {tuple(self.table.shape)} but world is "
                f"{height} x {width} cells (build it with precompute(world))"
            )

    def _nearest_cells(self, sensor_poses, ranges, beam_angles, world):
        """``(inside, flat)``, ``[N, M]``: whether each end point lies in the grid and the
        flattened index of its cell (0 outside)."""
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
        return inside, flat


def mean_endpoint_distances(
    grid: maps.OccupancyGrid,
    poses: Float[Array, "P 3"],
    scan: LaserScan,
    laser_pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> np.ndarray:
    """How well one scan fits the map from each of ``P`` robot poses: the mean distance
    (m) from the end points of the scan's valid beams to the nearest occupied cell
    (:func:`jaxloc.maps.lookup_distance`, capped at the grid's ``max_distance``).

    A consistency check without ground truth: a pose where the scan lines up with the
    walls gives a small distance. The laser sits at ``laser_pose`` in the robot frame.

    Args:
        grid: the map.
        poses: ``[P, 3]`` robot poses.
        scan: one :class:`LaserScan` (``ranges``, ``beam_angles``, ``mask`` of ``[M]``).
        laser_pose: ``(x, y, theta)`` of the laser in the robot frame.

    Returns:
        ``[P]`` NumPy mean distances over the beams where ``scan.mask`` holds.

    Raises:
        ValueError: ``grid`` not one :class:`~jaxloc.maps.OccupancyGrid`, ``poses`` not
            ``[P, 3]``, ``laser_pose`` not three numbers, ``scan`` not a
            :class:`LaserScan` of ``[M]`` fields, or no valid beam in ``scan.mask`` (a
            mean over no end point).

    Example:
        >>> data = np.zeros((40, 40), np.int8); data[:, 30] = 100     # a wall at x = 3 m
        >>> grid = maps.OccupancyGrid.create(data, resolution=0.1)
        >>> scan = LaserScan(jnp.array([2.0, 9.0]), jnp.zeros(2), jnp.array([True, False]))
        >>> poses = jnp.array([[1.0, 2.0, 0.0], [0.5, 2.0, 0.0]])   # the wall 2 m / 2.5 m ahead
        >>> [round(float(d), 1) for d in mean_endpoint_distances(grid, poses, scan)]
        [0.0, 0.5]
    """
    check_grid(grid)
    check_shape("poses", poses, "P 3", note="(x, y, theta)")
    check_laser_pose(laser_pose)
    check_scan(scan, name="scan")
    mask = np.asarray(scan.mask)
    if not mask.any():
        raise ValueError("scan.mask must select at least one beam, got none")
    sensor_poses = geometry.compose(jnp.asarray(poses), jnp.asarray(laser_pose)[None, :])
    ends = beam_endpoints(sensor_poses, jnp.where(scan.mask, scan.ranges, 0.0), scan.beam_angles)
    distance = np.asarray(maps.lookup_distance(grid, ends))
    return np.array([d[mask].mean() for d in distance])


__all__ += ["mean_endpoint_distances"]
