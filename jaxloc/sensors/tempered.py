"""A learnable tempering factor around any sensor model.

Laser beams of one scan are not independent, so their summed log-likelihood is
tempered, ``tau * sum_b log p(z_b)`` with ``tau ~ 1/k`` (Prob. Rob. section 6.3).
In :class:`~jaxloc.sensors.BeamModel` and :class:`~jaxloc.sensors.LikelihoodFieldModel`
``temperature`` is static configuration, because no per-beam likelihood can
identify it. A filter-level loss can (the log-evidence or the tracking error depend
on how sharply the particles are weighted), so this wrapper makes it a parameter:

    log p_tau(z | x) = exp(log_tau) * log p_1(z | x)

with the wrapped sensor's own temperature set to 1. ``log_tau`` is stored
unconstrained (any real value is a valid temperature), so optax can step it freely.

Example:
    >>> from jaxloc import maps, sim
    >>> from jaxloc.sensors import LikelihoodFieldModel, select_beams
    >>> grid = sim.corridor_grid(10.0, 4.0, 0.1)                      # a 10 x 4 m room
    >>> angles = jnp.linspace(-jnp.pi / 2, jnp.pi / 2, 19)
    >>> ranges = maps.raycast(grid, jnp.array([[5.0, 2.0, 0.0]]), angles, 8.0)[0]
    >>> scan = select_beams(ranges, angles, 19, 0.0, 8.0)             # seen from (5, 2, 0)
    >>> particles = jnp.array([[5.0, 2.0, 0.0], [5.0, 2.5, 0.0], [5.0, 2.0, 0.3]])
    >>> plain = LikelihoodFieldModel.create(sigma=0.2, max_range=8.0)
    >>> sensor = Tempered.create(plain.replace(temperature=0.3))
    >>> tempered = sensor.log_likelihood(scan, particles, grid)        # = the 0.3-tempered model
    >>> bool(jnp.allclose(tempered, 0.3 * plain.log_likelihood(scan, particles, grid)))
    True
    >>> grad = jax.grad(lambda s: s.log_likelihood(scan, particles, grid).sum())(sensor)
    >>> round(float(grad.log_temperature), 2)          # log_tau is a leaf that fits can learn
    -26.83
    >>> round(float(sensor.to_sensor().temperature), 3)   # back to a static temperature
    0.3
"""

from __future__ import annotations

import math
from typing import Any

import jax.numpy as jnp
from flax import struct
from jaxtyping import Array, Float

from jaxloc._validation import static_number

__all__ = ["Tempered"]


@struct.dataclass
class Tempered:
    """``exp(log_temperature) * sensor.log_likelihood(...)``; build with :meth:`create`."""

    sensor: Any
    log_temperature: Float[Array, ""]

    @classmethod
    def create(cls, sensor: Any, temperature: float | None = None) -> Tempered:
        """Wrap ``sensor`` (any model with a static ``temperature`` field); the
        tempering starts at ``temperature`` (default: the sensor's own)."""
        if not hasattr(sensor, "temperature") or not hasattr(sensor, "replace"):
            raise ValueError(
                f"Tempered: expected a sensor model with a temperature field, got "
                f"{type(sensor).__name__}"
            )
        value = sensor.temperature if temperature is None else temperature
        value = static_number("Tempered temperature", value, low=0.0, low_open=True)
        inner = sensor.replace(temperature=1.0)
        return cls(inner, jnp.asarray(math.log(value), jnp.float32))

    @property
    def temperature(self) -> Float[Array, ""]:
        return jnp.exp(self.log_temperature)

    def log_likelihood(self, observation: Any, poses: Float[Array, "N D"], world: Any = None):
        """``temperature * log p_1(z | x_i)``, ``[N]``."""
        return self.temperature * self.sensor.log_likelihood(observation, poses, world)

    def to_sensor(self) -> Any:
        """The wrapped model with its static ``temperature`` set to the learned value
        (call outside ``jit``; e.g. before caching a likelihood-field table)."""
        return self.sensor.replace(temperature=float(self.temperature))
