"""Linear-Gaussian sensor (the observation model of the Kalman filter).

    z = H x + v,   v ~ N(0, R),   R = diag(r^2),   r = exp(log_noise_std),

with ``H [K, D]``. The log-likelihood of a particle ``x_i`` is

    log p(z | x_i) = -1/2 sum_k ((z_k - (H x_i)_k) / r_k)^2 - sum_k log r_k - K/2 log 2 pi.

Example:
    >>> sensor = LinearGaussianSensor.create(jnp.eye(2), noise_std=0.5)
    >>> z = sensor.sample(jax.random.key(0), jnp.zeros(2))              # [2]
    >>> sensor.log_likelihood(z, jnp.zeros((100, 2))).shape
    (100,)
"""

from __future__ import annotations

import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from jaxtyping import Array, Float, PRNGKeyArray

from jaxloc._validation import check_shape
from jaxloc.motion.linear import check_matrix, check_noise_std

__all__ = ["LinearGaussianSensor"]

_LOG_2PI = math.log(2.0 * math.pi)


@struct.dataclass
class LinearGaussianSensor:
    """``z = H x + N(0, diag(exp(2 log_noise_std)))``; build with :meth:`create`.

    Fields (unconstrained, learnable): ``observation_matrix`` ``H [K, D]`` and
    ``log_noise_std [K]``.
    """

    observation_matrix: Float[Array, "K D"]
    log_noise_std: Float[Array, "K"]

    @classmethod
    def create(cls, observation_matrix, noise_std=1.0, dtype=jnp.float32) -> LinearGaussianSensor:
        """Build from ``observation_matrix [K, D]`` and ``noise_std`` (``> 0``, scalar or ``[K]``).

        Raises:
            ValueError: a wrong shape, a non-finite matrix, a std <= 0.
        """
        h = check_matrix("linear sensor observation_matrix", observation_matrix, (None, None))
        if h.shape[0] < 1 or h.shape[1] < 1:
            raise ValueError(f"linear sensor observation_matrix must be [K, D], got {h.shape}")
        std = check_noise_std("linear sensor noise_std", noise_std, h.shape[0])
        return cls(jnp.asarray(h, dtype), jnp.asarray(np.log(std), dtype))

    @property
    def observation_dim(self) -> int:
        return self.observation_matrix.shape[0]

    @property
    def noise_std(self) -> Float[Array, "K"]:
        return jnp.exp(self.log_noise_std)

    @property
    def noise_covariance(self) -> Float[Array, "K K"]:
        """``R = diag(exp(2 log_noise_std))``."""
        return jnp.diag(jnp.exp(2.0 * self.log_noise_std))

    def _check_state(self, name: str, value, batch: str, dtype: str = "float") -> None:
        dim = self.observation_matrix.shape[1]
        note = f"(the state dimension is {dim})"
        check_shape(name, value, f"{batch} {dim}", dtype=dtype, note=note)

    def predict(self, particles: Float[Array, "N D"]) -> Float[Array, "N K"]:
        """Noise-free observations ``H x_i``."""
        self._check_state("particles", particles, "N")
        return particles @ self.observation_matrix.T

    def log_likelihood(
        self, observation: Float[Array, "K"], particles: Float[Array, "N D"], world: Any = None
    ) -> Float[Array, "N"]:
        """``log N(z; H x_i, R)`` for every particle, ``[N]`` (``world`` is unused)."""
        del world
        self._check_state("particles", particles, "N")
        observation = jnp.asarray(observation, particles.dtype)
        if observation.shape != (self.observation_dim,):
            raise ValueError(
                f"linear sensor observation must have shape [{self.observation_dim}], "
                f"got {observation.shape}"
            )
        residual = (observation[None, :] - self.predict(particles)) / self.noise_std[None, :]
        return (
            -0.5 * jnp.sum(residual * residual, axis=-1)
            - jnp.sum(self.log_noise_std)
            - 0.5 * self.observation_dim * _LOG_2PI
        )

    def sample(self, key: PRNGKeyArray, state: Float[Array, "D"]) -> Float[Array, "K"]:
        """Reparameterised draw ``z = H x + r * eps``, ``eps ~ N(0, I_K)``."""
        self._check_state("state", state, "", dtype="real")
        state = jnp.asarray(state, self.observation_matrix.dtype)
        eps = jax.random.normal(key, (self.observation_dim,), dtype=state.dtype)
        return self.observation_matrix @ state + self.noise_std * eps
