"""Linear-Gaussian motion model (the state-space model of the Kalman filter).

    x' = A x + b(u) + w,   w ~ N(0, Q),   Q = diag(s^2),   s = exp(log_noise_std),

with ``b(u) = B u`` when a control matrix ``B [D, C]`` is given, ``b(u) = u`` (an
additive offset ``[D]``) when it is not, and ``b = 0`` for ``control=None``.

:meth:`LinearGaussianMotionModel.sample` is reparameterised,
``x' = A x + b(u) + s * eps`` with ``eps ~ N(0, I)``, so gradients w.r.t. ``A``,
``B`` and ``log_noise_std`` flow pathwise through the samples. The same model is
filtered exactly by :func:`jaxloc.filters.kalman.kalman_filter` (see
:func:`jaxloc.filters.kalman.kalman_filter_from_models`).

Example:
    >>> model = LinearGaussianMotionModel.create(jnp.eye(2), noise_std=0.1)
    >>> moved = model.sample(jax.random.key(0), jnp.zeros((100, 2)), jnp.array([1.0, 0.0]))
    >>> model.log_prob(moved, jnp.zeros((100, 2)), jnp.array([1.0, 0.0])).shape
    (100,)
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np
from flax import struct
from jaxtyping import Array, Float, PRNGKeyArray

from jaxloc import random as jl_random
from jaxloc._validation import check_shape

__all__ = ["LinearGaussianMotionModel", "check_noise_std", "check_matrix"]

_LOG_2PI = math.log(2.0 * math.pi)


def check_matrix(name: str, value, shape: tuple) -> np.ndarray:
    """``value`` as a finite float64 NumPy array of ``shape`` (``None`` entries: any size)."""
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{name} must be a numeric array, got {value!r}") from error
    if array.ndim != len(shape) or any(
        want is not None and got != want for got, want in zip(array.shape, shape, strict=True)
    ):
        expected = "[" + ", ".join("?" if s is None else str(s) for s in shape) + "]"
        raise ValueError(f"{name} must have shape {expected}, got {array.shape}")
    if array.size and not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite, got {array}")
    return array


def check_noise_std(name: str, value, size: int) -> np.ndarray:
    """A positive standard deviation per dimension (a scalar is broadcast): ``[size]``."""
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{name} must be a positive number or array, got {value!r}") from error
    if array.ndim == 0:
        array = np.full((size,), float(array))
    if array.shape != (size,):
        raise ValueError(f"{name} must be a scalar or have shape [{size}], got {array.shape}")
    if not np.all(np.isfinite(array)) or np.any(array <= 0.0):
        raise ValueError(f"{name} must be positive and finite, got {array}")
    return array


@struct.dataclass
class LinearGaussianMotionModel:
    """``x' = A x + b(u) + N(0, diag(exp(2 log_noise_std)))``; build with :meth:`create`.

    Fields (all unconstrained, learnable): ``transition`` ``A [D, D]``,
    ``log_noise_std [D]``, and optionally ``control_matrix`` ``B [D, C]``.
    """

    transition: Float[Array, "D D"]
    log_noise_std: Float[Array, "D"]
    control_matrix: Float[Array, "D C"] | None = None

    @classmethod
    def create(
        cls, transition, noise_std=1.0, control_matrix=None, dtype=jnp.float32
    ) -> LinearGaussianMotionModel:
        """Build from ``transition [D, D]``, ``noise_std`` (``> 0``, scalar or ``[D]``) and
        an optional ``control_matrix [D, C]``.

        Raises:
            ValueError: a non-square or non-finite matrix, a wrong shape, a std <= 0.
        """
        a = check_matrix("linear motion transition", transition, (None, None))
        if a.shape[0] != a.shape[1] or a.shape[0] < 1:
            raise ValueError(f"linear motion transition must be square [D, D], got {a.shape}")
        dim = a.shape[0]
        std = check_noise_std("linear motion noise_std", noise_std, dim)
        b = None
        if control_matrix is not None:
            b = jnp.asarray(
                check_matrix("linear motion control_matrix", control_matrix, (dim, None)), dtype
            )
        return cls(jnp.asarray(a, dtype), jnp.asarray(np.log(std), dtype), b)

    @property
    def dim(self) -> int:
        return self.transition.shape[0]

    @property
    def noise_std(self) -> Float[Array, "D"]:
        return jnp.exp(self.log_noise_std)

    @property
    def noise_covariance(self) -> Float[Array, "D D"]:
        """``Q = diag(exp(2 log_noise_std))``."""
        return jnp.diag(jnp.exp(2.0 * self.log_noise_std))

    def offset(self, control) -> Float[Array, "D"]:
        """``b(u)``: ``B u`` with a control matrix, ``u`` itself without, 0 for ``None``."""
        if control is None:
            return jnp.zeros((self.dim,), self.transition.dtype)
        control = jnp.asarray(control, self.transition.dtype)
        if self.control_matrix is None:
            if control.shape != (self.dim,):
                raise ValueError(
                    f"linear motion without control_matrix: control must be an offset "
                    f"[{self.dim}], got shape {control.shape}"
                )
            return control
        if control.shape != (self.control_matrix.shape[1],):
            raise ValueError(
                f"linear motion control must have shape [{self.control_matrix.shape[1]}], "
                f"got {control.shape}"
            )
        return self.control_matrix @ control

    def _check(self, name: str, particles) -> None:
        check_shape(name, particles, f"N {self.dim}", note=f"(the state dimension is {self.dim})")

    def mean(self, particles: Float[Array, "N D"], control=None) -> Float[Array, "N D"]:
        """``A x_i + b(u)`` for every particle."""
        self._check("particles", particles)
        return particles @ self.transition.T + self.offset(control)[None, :]

    def sample(
        self, key: PRNGKeyArray, particles: Float[Array, "N D"], control=None
    ) -> Float[Array, "N D"]:
        """Reparameterised draw ``x'_i = A x_i + b(u) + s * eps_i``, ``eps_i ~ N(0, I_D)``."""
        self._check("particles", particles)
        # The numbers of jax.random.normal(key, (N, D)), bit for bit, drawn by
        # jaxloc.random.normal (the hash unrolled: about 2x faster on the CPU).
        eps = jl_random.normal(key, particles.shape, dtype=particles.dtype)
        return self.mean(particles, control) + self.noise_std[None, :] * eps

    def log_prob(
        self, new_particles: Float[Array, "N D"], particles: Float[Array, "N D"], control=None
    ) -> Float[Array, "N"]:
        """``log N(x'_i; A x_i + b(u), Q) = -1/2 sum_d (r_d / s_d)^2 - sum_d log s_d
        - D/2 log 2 pi``, ``[N]``."""
        self._check("new_particles", new_particles)
        residual = (new_particles - self.mean(particles, control)) / self.noise_std[None, :]
        return (
            -0.5 * jnp.sum(residual * residual, axis=-1)
            - jnp.sum(self.log_noise_std)
            - 0.5 * self.dim * _LOG_2PI
        )
