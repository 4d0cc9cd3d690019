"""Range measurements to known point landmarks (Prob. Rob. section 6.6, ranges only).

For a particle whose position is ``p_i = (x_i, y_i)`` (the first two coordinates: an
SE(2) pose ``[N, 3]`` or a position ``[N, 2]``) and landmarks ``l_j [L, 2]``, the
range to landmark ``j`` is ``z_j = ||p_i - l_j|| + v_j``, ``v_j ~ N(0, s^2)`` i.i.d.,
``s = exp(log_range_std)``. The log-likelihood of a scan of ranges is

    log p(z | x_i) = sum_{j observed} [ -1/2 ((z_j - ||p_i - l_j||) / s)^2 - log s
                                        - 1/2 log 2 pi ].

A range is *missing* (not scored) where ``mask`` is false or the range is NaN; the
observation may be a plain ``[L]`` array (NaN: missing) or a :class:`LandmarkRanges`
``(ranges, mask)``, whose mask then travels through ``lax.scan`` with the ranges.

The landmarks are the ``world`` argument of ``log_likelihood`` (``[L, 2]``) or, when
``world`` is ``None``, the model's own ``landmarks`` field.

Example:
    >>> model = LandmarkRangeModel.create(range_std=0.2)
    >>> landmarks = jnp.array([[0.0, 0.0], [5.0, 0.0], [0.0, 5.0]])
    >>> z = model.sample(jax.random.key(0), jnp.array([1.0, 2.0, 0.3]), landmarks)   # [3]
    >>> model.log_likelihood(z, jnp.zeros((100, 3)), landmarks).shape
    (100,)
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from jaxtyping import Array, Bool, Float, PRNGKeyArray

from jaxloc._validation import check_shape, static_number
from jaxloc.motion.linear import check_matrix
from jaxloc.sensors._common import is_symbolic_zero, sum_columns

__all__ = ["LandmarkRangeModel", "LandmarkRanges", "landmark_distances", "range_log_likelihood"]

_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)


class LandmarkRanges(NamedTuple):
    """Ranges to the ``L`` landmarks and which of them were measured (``[L]`` each)."""

    ranges: Float[Array, "L"]
    mask: Bool[Array, "L"]


def landmark_distances(
    particles: Float[Array, "N D"], landmarks: Float[Array, "L 2"]
) -> Float[Array, "N L"]:
    """``||p_i - l_j||`` from the first two coordinates of each particle, ``[N, L]``.

    The square root has a finite (zero) gradient where a particle sits on a landmark.
    """
    dx = particles[:, 0:1] - landmarks[None, :, 0]
    dy = particles[:, 1:2] - landmarks[None, :, 1]
    return _safe_hypot(dx, dy)[1]


def _safe_hypot(dx, dy):
    """``(positive, hypot(dx, dy))``; where ``dx = dy = 0`` (``positive`` false) the
    distance is 0 with a zero, not NaN, gradient."""
    squared = dx * dx + dy * dy
    positive = squared > 0.0
    return positive, jnp.where(positive, jnp.sqrt(jnp.where(positive, squared, 1.0)), 0.0)


@jax.custom_jvp
def range_log_likelihood(
    ranges: Float[Array, "L"],
    observed: Bool[Array, "L"],
    positions: Float[Array, "N 2"],
    landmarks: Float[Array, "L 2"],
    log_std: Float[Array, ""],
) -> Float[Array, "N"]:
    """``sum_j m_j log N(z_j; d_ij, s^2)``, ``d_ij = ||p_i - l_j||``, ``s = exp(log_std)``.

    ``ranges`` must be finite where ``observed`` (the caller zeroes the rest). The
    derivative rule is written out (a ``custom_jvp``, so forward and reverse mode both
    work): with ``r_ij = (z_j - d_ij) / s``,

        d/dp_i = sum_j m_j (r_ij / s) (p_i - l_j) / d_ij,    d/dl_j = -(same term),
        d/dz_j = -m_j r_ij / s,                              d/dlog s = sum_j m_j (r_ij^2 - 1),

    with ``(p_i - l_j) / d_ij := 0`` where a particle sits on a landmark. Reverse mode
    then costs one multiply per particle instead of transposing the ``[N, L]`` graph:
    the particle filter's gradient step is dominated by this transpose otherwise.

    Up to 32 landmarks the value is summed landmark by landmark (per-particle arrays;
    faster inside a filter step); under differentiation the rule sums the same terms as
    one ``[N, L]`` array, so the two values agree to float rounding, not bit for bit.
    """
    return _range_log_likelihood_value(ranges, observed, positions, landmarks, log_std)


# Up to this many landmarks the primal sums over j landmark by landmark, so that every
# intermediate is a per-particle [N] array. XLA fuses the particles' own computation
# (the motion model's sin/cos) into its consumers; an [N, L] consumer evaluates it once
# per landmark. Larger maps use the [N, L] form (no unrolled code to compile).
_UNROLL_LANDMARKS = 32


def _distance_residual(dx, dy, z, inv_std):
    """``(positive, d, r)``: ``d`` from :func:`_safe_hypot` and ``r = (z - d) / s``."""
    positive, distance = _safe_hypot(dx, dy)
    return positive, distance, (z - distance) * inv_std


def _log_density(dx, dy, z, m, log_std):
    """``m log N(z; hypot(dx, dy), s^2)`` elementwise (0 where ``m`` is false)."""
    _, _, residual = _distance_residual(dx, dy, z, jnp.exp(-log_std))
    return jnp.where(m, -0.5 * residual * residual - log_std - _HALF_LOG_2PI, 0.0)


def _range_log_likelihood_value(ranges, observed, positions, landmarks, log_std):
    x, y = positions[:, 0], positions[:, 1]
    if landmarks.shape[0] > _UNROLL_LANDMARKS:
        dx = x[:, None] - landmarks[None, :, 0]
        dy = y[:, None] - landmarks[None, :, 1]
        terms = _log_density(dx, dy, ranges[None, :], observed[None, :], log_std)
        return jnp.sum(terms, axis=-1)
    total = jnp.zeros_like(x)
    for j in range(landmarks.shape[0]):
        dx, dy = x - landmarks[j, 0], y - landmarks[j, 1]
        total = total + _log_density(dx, dy, ranges[j], observed[j], log_std)
    return total


def _range_log_likelihood_jvp(primals, tangents):
    ranges, observed, positions, landmarks, log_std = primals
    t_ranges, _, t_positions, t_landmarks, t_log_std = tangents
    # Value and tangent from [N, L] arrays, whatever the number of landmarks: summed
    # over j from primal values (one variadic reduction) before the tangents meet them,
    # they leave reverse mode a few [N] residuals per step. (The landmark-by-landmark
    # value of the primal made the filter's gradient step 1.5x slower here; the two
    # values agree to rounding.)
    inv_std = jnp.exp(-log_std)
    dx = positions[:, 0:1] - landmarks[None, :, 0]
    dy = positions[:, 1:2] - landmarks[None, :, 1]
    positive, distance, residual = _distance_residual(dx, dy, ranges[None, :], inv_std)
    mask = observed[None, :]
    # c_ij = m_j r_ij / s, the sensitivity of log p_i to d_ij (negated) and to z_j.
    c = jnp.where(mask, residual * inv_std, 0.0)
    columns = [jnp.where(mask, -0.5 * residual * residual - log_std - _HALF_LOG_2PI, 0.0)]
    need_u = not (is_symbolic_zero(t_positions) and is_symbolic_zero(t_landmarks))
    if need_u:
        inv_distance = jnp.where(positive, 1.0 / jnp.where(positive, distance, 1.0), 0.0)
        ux, uy = c * dx * inv_distance, c * dy * inv_distance  # [N, L]
        if not is_symbolic_zero(t_positions):
            columns += [ux, uy]
    if not is_symbolic_zero(t_log_std):
        columns.append(jnp.where(mask, residual * residual - 1.0, 0.0))
    sums = list(sum_columns(*columns))
    value = sums.pop(0)
    out = jnp.zeros_like(value)
    if need_u:
        if not is_symbolic_zero(t_positions):
            grad_x, grad_y = sums.pop(0), sums.pop(0)
            out = out + grad_x * t_positions[:, 0] + grad_y * t_positions[:, 1]
        if not is_symbolic_zero(t_landmarks):
            out = out - ux @ t_landmarks[:, 0] - uy @ t_landmarks[:, 1]
    if not is_symbolic_zero(t_ranges):
        out = out - c @ t_ranges
    if not is_symbolic_zero(t_log_std):
        out = out + sums.pop(0) * t_log_std
    return value, out


range_log_likelihood.defjvp(_range_log_likelihood_jvp, symbolic_zeros=True)


def _check_landmarks(landmarks) -> None:
    if landmarks.ndim != 2 or landmarks.shape[1] != 2 or landmarks.shape[0] < 1:
        raise ValueError(f"landmarks must have shape [L, 2] with L >= 1, got {landmarks.shape}")


@struct.dataclass
class LandmarkRangeModel:
    """Gaussian range noise to known landmarks; build with :meth:`create`.

    Fields: ``log_range_std`` (scalar, learnable) and optional ``landmarks [L, 2]``
    (used when ``log_likelihood`` gets no ``world``).
    """

    log_range_std: Float[Array, ""]
    landmarks: Float[Array, "L 2"] | None = None

    @classmethod
    def create(cls, range_std: float = 0.1, landmarks=None, dtype=jnp.float32):
        """Build from ``range_std > 0`` and optional ``landmarks [L, 2]``.

        Raises:
            ValueError: ``range_std <= 0`` (or not finite), landmarks not ``[L, 2]`` or
            not finite.
        """
        std = static_number("landmark range_std", range_std, low=0.0, low_open=True)
        stored = None
        if landmarks is not None:
            array = check_matrix("landmarks", landmarks, (None, 2))
            _check_landmarks(array)
            stored = jnp.asarray(array, dtype)
        return cls(jnp.asarray(np.log(std), dtype), stored)

    @property
    def range_std(self) -> Float[Array, ""]:
        return jnp.exp(self.log_range_std)

    def _landmarks(self, world) -> Float[Array, "L 2"]:
        landmarks = self.landmarks if world is None else world
        if landmarks is None:
            raise ValueError(
                "LandmarkRangeModel needs landmark positions: pass world=[L, 2] or create "
                "the model with landmarks="
            )
        landmarks = jnp.asarray(landmarks)
        _check_landmarks(landmarks)
        return landmarks

    def log_likelihood(
        self,
        observation: Float[Array, "L"] | LandmarkRanges,
        particles: Float[Array, "N D"],
        world: Float[Array, "L 2"] | None = None,
        mask: Bool[Array, "L"] | None = None,
    ) -> Float[Array, "N"]:
        """``sum_j observed log N(z_j; ||p_i - l_j||, s^2)`` for every particle, ``[N]``.

        Args:
            observation: ranges ``[L]`` (NaN: missing) or :class:`LandmarkRanges`.
            particles: ``[N, D]`` with ``D >= 2``; the first two coordinates are used.
            world: landmarks ``[L, 2]``; ``None`` uses the model's ``landmarks``.
            mask: optional ``[L]`` booleans, false for a missing range.
        """
        check_shape("particles", particles, "N D")
        if isinstance(observation, LandmarkRanges):
            ranges = jnp.asarray(observation.ranges, particles.dtype)
            observed = jnp.asarray(observation.mask, bool)
        else:
            ranges = jnp.asarray(observation, particles.dtype)
            observed = jnp.ones(ranges.shape, bool)
        if mask is not None:
            observed = observed & jnp.asarray(mask, bool)
        landmarks = self._landmarks(world).astype(particles.dtype)
        if particles.ndim != 2 or particles.shape[1] < 2:
            raise ValueError(f"particles must be [N, D] with D >= 2, got {particles.shape}")
        if ranges.shape != (landmarks.shape[0],) or observed.shape != ranges.shape:
            raise ValueError(
                f"ranges (and mask) must have shape [{landmarks.shape[0]}] (one per landmark), "
                f"got {ranges.shape} and {observed.shape}"
            )
        observed = observed & ~jnp.isnan(ranges)
        safe_ranges = jnp.where(observed, ranges, 0.0)
        log_std = jnp.asarray(self.log_range_std, particles.dtype)
        return range_log_likelihood(safe_ranges, observed, particles[:, :2], landmarks, log_std)

    def sample(
        self,
        key: PRNGKeyArray,
        state: Float[Array, "D"],
        landmarks: Float[Array, "L 2"] | None = None,
    ) -> Float[Array, "L"]:
        """Simulated ranges ``||p - l_j|| + s eps_j``, ``eps ~ N(0, I_L)`` (reparameterised)."""
        landmarks = self._landmarks(landmarks)
        state = jnp.asarray(state, landmarks.dtype)
        if state.ndim != 1 or state.shape[0] < 2:
            raise ValueError(f"state must be [D] with D >= 2, got {state.shape}")
        distance = landmark_distances(state[None, :], landmarks)[0]
        eps = jax.random.normal(key, distance.shape, dtype=distance.dtype)
        return distance + self.range_std * eps

    def simulate(
        self,
        key: PRNGKeyArray,
        states: Float[Array, "T D"],
        landmarks: Float[Array, "L 2"] | None = None,
    ) -> Float[Array, "T L"]:
        """:meth:`sample` along a trajectory ``[T, D]`` with independent keys: ``[T, L]``."""
        landmarks = self._landmarks(landmarks)
        keys = jax.random.split(key, states.shape[0])
        return jax.vmap(lambda k, s: self.sample(k, s, landmarks))(keys, states)
