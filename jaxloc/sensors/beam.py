"""Laser beam model (Thrun, Burgard, Fox, *Probabilistic Robotics*, section 6.3).

Per beam, with ``z*`` the range ray-cast in the map from the particle's pose,

    p(z | z*) = w_hit   N(z; z*, s_hit^2) / eta                    (0 <= z <= z_max)
              + w_short lambda e^(-lambda z) / (1 - e^(-lambda z*)) (z <= z*)
              + w_max   p_max(z)
              + w_rand  1 / z_max

with ``eta`` the mass of the Gaussian inside ``[0, z_max]`` and the weights on the
simplex. The max-range point mass is softened for gradients into a half-normal
of width ``max_width`` just below ``z_max``: ``p_max(z) = 2 N(z; z_max, max_width^2)``,
``z <= z_max``. So ``p`` is a proper density on ``[0, z_max]`` (up to the
half-normal's negligible mass below 0).

A scan's log-likelihood is the sum over its scored beams times ``temperature``
(``1/k`` tempering for correlated beams). No-return readings (``inf``) are scored
as ``z = z_max`` (see :mod:`jaxloc.sensors.laser` for the invalid-return policy).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from flax import struct
from jax.scipy.special import ndtr
from jaxtyping import Array, Float, PRNGKeyArray

from jaxloc import maps
from jaxloc._validation import check_shape, static_number
from jaxloc.maps.grid import check_grid
from jaxloc.sensors._common import check_laser_pose, laser_poses, mixture_logits
from jaxloc.sensors.laser import LaserScan, check_scan

__all__ = ["BeamModel"]

_COMPONENTS = ("hit", "short", "max", "rand")
_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)


def _check_broadcast(z, z_star) -> None:
    check_shape("z", z, "...", dtype="real")
    check_shape("z_star", z_star, "...", dtype="real")
    try:
        jnp.broadcast_shapes(jnp.shape(z), jnp.shape(z_star))
    except ValueError:
        raise ValueError(
            f"z and z_star must broadcast together, got shapes {jnp.shape(z)} and "
            f"{jnp.shape(z_star)}"
        ) from None


@struct.dataclass
class BeamModel:
    """Beam-model mixture; build with :meth:`create`.

    Example:
        >>> from jaxloc import maps, sim
        >>> from jaxloc.sensors import select_beams
        >>> grid = sim.corridor_grid(10.0, 4.0, 0.1)                      # a 10 x 4 m room
        >>> angles = jnp.linspace(-jnp.pi / 2, jnp.pi / 2, 19)
        >>> ranges = maps.raycast(grid, jnp.array([[5.0, 2.0, 0.0]]), angles, 8.0)[0]
        >>> scan = select_beams(ranges, angles, 19, 0.0, 8.0)             # seen from (5, 2, 0)
        >>> particles = jnp.array([[5.0, 2.0, 0.0], [5.0, 2.5, 0.0], [5.0, 2.0, 0.3]])
        >>> model = BeamModel.create(max_range=8.0)
        >>> log_lik = jax.jit(model.log_likelihood)(scan, particles, grid)   # [N]
        >>> [round(float(v), 1) for v in log_lik]                         # the true pose first
        [9.3, -49.2, -36.1]
    """

    mixture_logits: Float[Array, "4"]
    log_sigma_hit: Float[Array, ""]
    log_lambda_short: Float[Array, ""]
    max_range: float = struct.field(pytree_node=False, default=30.0)
    min_range: float = struct.field(pytree_node=False, default=0.0)
    max_width: float = struct.field(pytree_node=False, default=0.05)
    temperature: float = struct.field(pytree_node=False, default=1.0)
    raycaster: str = struct.field(pytree_node=False, default="exact")
    laser_pose: tuple = struct.field(pytree_node=False, default=(0.0, 0.0, 0.0))

    @classmethod
    def create(
        cls,
        z_hit: float = 0.8,
        z_short: float = 0.1,
        z_max: float = 0.05,
        z_rand: float = 0.05,
        sigma_hit: float = 0.2,
        lambda_short: float = 0.1,
        max_range: float = 30.0,
        min_range: float = 0.0,
        max_width: float = 0.05,
        temperature: float = 1.0,
        raycaster: str = "exact",
        laser_pose=(0.0, 0.0, 0.0),
    ) -> BeamModel:
        """Build from readable values (weights must form a mixture; scales > 0)."""
        logits = mixture_logits("beam model", (z_hit, z_short, z_max, z_rand), _COMPONENTS)
        sigma_hit = static_number("beam model sigma_hit", sigma_hit, low=0.0, low_open=True)
        lambda_short = static_number(
            "beam model lambda_short", lambda_short, low=0.0, low_open=True
        )
        max_range = static_number("beam model max_range", max_range, low=0.0, low_open=True)
        max_width = static_number("beam model max_width", max_width, low=0.0, low_open=True)
        temperature = static_number("beam model temperature", temperature, low=0.0, low_open=True)
        if not 0.0 <= float(min_range) < max_range:
            raise ValueError(f"beam model min_range must be in [0, max_range), got {min_range}")
        if raycaster not in ("exact", "differentiable"):
            raise ValueError(
                f"beam model raycaster must be 'exact' or 'differentiable', got {raycaster!r}"
            )
        return cls(
            logits,
            jnp.asarray(math.log(sigma_hit), jnp.float32),
            jnp.asarray(math.log(lambda_short), jnp.float32),
            max_range,
            float(min_range),
            max_width,
            temperature,
            raycaster,
            check_laser_pose(laser_pose),
        )

    @property
    def weights(self) -> Float[Array, "4"]:
        """Mixture weights (hit, short, max, rand) on the simplex."""
        return jax.nn.softmax(self.mixture_logits)

    @property
    def sigma_hit(self) -> Float[Array, ""]:
        return jnp.exp(self.log_sigma_hit)

    @property
    def lambda_short(self) -> Float[Array, ""]:
        return jnp.exp(self.log_lambda_short)

    def component_log_densities(
        self, z: Float[Array, "..."], z_star: Float[Array, "..."]
    ) -> Float[Array, "... 4"]:
        """``log p_k(z | z*)`` of the four components (before weighting)."""
        _check_broadcast(z, z_star)
        z_max = self.max_range
        z, z_star = jnp.broadcast_arrays(z, z_star)
        z = jnp.clip(jnp.where(jnp.isfinite(z), z, z_max), 0.0, z_max)
        z_star = jnp.clip(z_star, 1e-3, z_max)
        sigma = self.sigma_hit
        lam = self.lambda_short
        eta = ndtr((z_max - z_star) / sigma) - ndtr(-z_star / sigma)
        log_hit = (
            -0.5 * jnp.square((z - z_star) / sigma)
            - jnp.log(sigma)
            - _HALF_LOG_2PI
            - jnp.log(jnp.maximum(eta, 1e-30))
        )
        log_short_value = jnp.log(lam) - lam * z - jnp.log(-jnp.expm1(-lam * z_star))
        log_short = jnp.where(z <= z_star, log_short_value, -jnp.inf)
        width = self.max_width
        log_max = (
            math.log(2.0) - 0.5 * jnp.square((z - z_max) / width) - math.log(width) - _HALF_LOG_2PI
        )
        log_rand = jnp.full_like(z, -math.log(z_max))
        return jnp.stack([log_hit, log_short, log_max, log_rand], axis=-1)

    def beam_log_density(
        self, z: Float[Array, "..."], z_star: Float[Array, "..."]
    ) -> Float[Array, "..."]:
        """``log p(z | z*)`` of the mixture, per beam (broadcasting)."""
        log_components = self.component_log_densities(z, z_star)
        log_w = jax.nn.log_softmax(self.mixture_logits)
        log_w = log_w.reshape((1,) * (log_components.ndim - 1) + (4,))
        return jax.nn.logsumexp(log_components + log_w, axis=-1)

    def expected_ranges(
        self, poses: Float[Array, "N 3"], beam_angles: Float[Array, "M"], world: maps.OccupancyGrid
    ) -> Float[Array, "N M"]:
        """Ray-cast ranges ``z*`` from the laser of each particle.

        With ``raycaster="exact"`` (a DDA ``while_loop``) no gradient flows back to
        the poses (they pass through ``stop_gradient``), so the model can sit inside
        a filter that is differentiated w.r.t. other parameters; gradients w.r.t. the
        poses need ``raycaster="differentiable"``.
        """
        check_shape("poses", poses, "N 3", note="(x, y, theta)")
        check_shape("beam_angles", beam_angles, "M")
        check_grid(world, "world")
        sensor_poses = laser_poses(poses, self.laser_pose)
        if self.raycaster == "differentiable":
            return maps.raycast_differentiable(world, sensor_poses, beam_angles, self.max_range)
        return maps.raycast(world, jax.lax.stop_gradient(sensor_poses), beam_angles, self.max_range)

    def log_likelihood(
        self, observation: LaserScan, poses: Float[Array, "N 3"], world: maps.OccupancyGrid
    ) -> Float[Array, "N"]:
        """``temperature * sum_b log p(z_b | z*_b(x_i))`` over the scored beams, ``[N]``.

        Raises:
            ValueError: at trace time, naming the argument: ``observation`` not a
                :class:`LaserScan` of ``[M]`` fields, ``poses`` not ``[N, 3]`` floats,
                ``world`` not an :class:`~jaxloc.maps.OccupancyGrid`.
        """
        check_scan(observation)
        z_star = self.expected_ranges(poses, observation.beam_angles, world)
        log_density = self.beam_log_density(observation.ranges[None, :], z_star)
        log_density = jnp.where(observation.mask[None, :], log_density, 0.0)
        return self.temperature * jnp.sum(log_density, axis=-1)

    def sample_ranges(self, key: PRNGKeyArray, z_star: Float[Array, "..."]) -> Float[Array, "..."]:
        """Draw readings given ray-cast ranges ``z*``; max-range draws become ``inf``."""
        check_shape("z_star", z_star, "...")
        keys = jax.random.split(key, 4)
        z_max = self.max_range
        z_star = jnp.clip(z_star, 1e-3, z_max)
        component = jax.random.categorical(
            keys[0], jnp.broadcast_to(self.mixture_logits, z_star.shape + (4,))
        )
        # Hit: Gaussian truncated to [0, z_max] by inverse-CDF sampling.
        sigma = self.sigma_hit
        lo, hi = ndtr(-z_star / sigma), ndtr((z_max - z_star) / sigma)
        u = jax.random.uniform(keys[1], z_star.shape)
        hit = z_star + sigma * jax.scipy.special.ndtri(jnp.clip(lo + u * (hi - lo), 1e-7, 1 - 1e-7))
        # Short: exponential truncated to [0, z*].
        lam = self.lambda_short
        u = jax.random.uniform(keys[2], z_star.shape)
        short = -jnp.log1p(u * jnp.expm1(-lam * z_star)) / lam
        rand = jax.random.uniform(keys[3], z_star.shape, maxval=z_max)
        z = jnp.select(
            [component == 0, component == 1, component == 2],
            [jnp.clip(hit, 0.0, z_max), short, jnp.full_like(z_star, jnp.inf)],
            rand,
        )
        return jnp.where(z >= z_max, jnp.inf, z)
