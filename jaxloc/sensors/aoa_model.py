"""Angle-of-arrival likelihood for the particle filter: peaks of AoA spectra to anchors.

An observation is, for each of ``K`` anchors (access points, beacons) at known
positions ``a_k``, up to ``P`` peaks of its angle spectrum: device-frame azimuths
``alpha_kp`` (radians, counter-clockwise from the device's +x axis, as
:mod:`jaxloc.features.aoa`), their weights ``w_kp >= 0`` (e.g. the spectrum's value at the
peak) and a validity mask. For a particle at pose ``(x, y, theta)`` the predicted
azimuth of anchor ``k`` is ``mu_k = wrap(atan2(a_k,y - y, a_k,x - x) - theta)``, and

    p(alpha_k | x) = z_out / (2 pi) + (1 - z_out) sum_p wn_kp VM(alpha_kp; mu_k, kappa),
    log p(z | x) = sum_{k with a peak} log p(alpha_k | x),

a mixture over the peaks (multipath: the direct path is one of them, not always the
strongest) with normalised weights ``wn_kp = w_kp / sum_p w_kp`` plus a uniform outlier
floor ``z_out`` (a blocked direct path). ``VM`` is the von Mises density with
concentration ``kappa = 1 / sigma^2``, computed stably for any ``kappa`` as
``exp(kappa (cos d - 1)) / (2 pi i0e(kappa))``. Anchors without a valid peak do not
score. ``sigma`` and ``z_out`` are learnable (stored unconstrained: ``log sigma`` and
``logit z_out``).

Example:
    >>> from jaxloc.solvers import bearings_from_pose
    >>> anchors = jnp.array([[0.0, 0.0], [10.0, 0.0], [10.0, 8.0]])      # [K, 2]
    >>> azimuths = bearings_from_pose(jnp.array([3.0, 2.0, 0.4]), anchors)   # seen from there
    >>> peaks = AoAPeaks.single(azimuths)                                # one peak per anchor
    >>> model = AoAModel.create(angle_std=0.1, outlier_weight=0.1)
    >>> particles = jnp.array([[3.0, 2.0, 0.4], [3.5, 2.0, 0.4], [3.0, 2.0, 0.6]])
    >>> log_lik = jax.jit(model.log_likelihood)(peaks, particles, anchors)   # [N]
    >>> [round(float(v), 2) for v in log_lik]
    [3.84, 3.52, -2.05]
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from jaxtyping import Array, Bool, Float, PRNGKeyArray

from jaxloc._validation import check_shape, concrete, static_number
from jaxloc.geometry import bearings_from_pose, wrap_angle

__all__ = ["AoAModel", "AoAPeaks", "von_mises_log_density"]

_LOG_2PI = math.log(2.0 * math.pi)


class AoAPeaks(NamedTuple):
    """Spectrum peaks per anchor: ``azimuths``, ``weights``, ``mask``, each ``[K, P]``."""

    azimuths: Float[Array, "K P"]
    weights: Float[Array, "K P"]
    mask: Bool[Array, "K P"]

    @classmethod
    def single(cls, azimuths: Float[Array, "K"], mask: Bool[Array, "K"] | None = None):
        """One peak per anchor (``[K]`` azimuths; NaN or ``mask`` false: no peak)."""
        azimuths = jnp.asarray(azimuths)
        valid = ~jnp.isnan(azimuths)
        if mask is not None:
            valid = valid & jnp.asarray(mask, bool)
        return cls(
            jnp.where(valid, azimuths, 0.0)[:, None],
            jnp.ones(azimuths.shape + (1,), azimuths.dtype),
            valid[:, None],
        )


def von_mises_log_density(
    x: Float[Array, "..."], mean: Float[Array, "..."], kappa: Float[Array, "..."]
) -> Float[Array, "..."]:
    """``log VM(x; mean, kappa) = kappa (cos(x - mean) - 1) - log(2 pi i0e(kappa))``."""
    return kappa * (jnp.cos(x - mean) - 1.0) - _LOG_2PI - jnp.log(jax.scipy.special.i0e(kappa))


def _check_anchors(anchors) -> None:
    if anchors.ndim != 2 or anchors.shape[1] != 2 or anchors.shape[0] < 1:
        raise ValueError(f"AoAModel anchors must have shape [K, 2], got {tuple(anchors.shape)}")


@struct.dataclass
class AoAModel:
    """Peak-mixture AoA likelihood with an outlier floor; build with :meth:`create`.

    Fields: ``log_angle_std`` and ``outlier_logit`` (scalars, learnable) and optional
    ``anchors [K, 2]`` (used when ``log_likelihood`` gets no ``world``).
    """

    log_angle_std: Float[Array, ""]
    outlier_logit: Float[Array, ""]
    anchors: Float[Array, "K 2"] | None = None

    @classmethod
    def create(
        cls,
        angle_std: float = 0.1,
        outlier_weight: float = 0.1,
        anchors=None,
        dtype=jnp.float32,
    ) -> AoAModel:
        """From ``angle_std > 0`` (radians), ``outlier_weight`` in ``(0, 1)``, optional anchors.

        Raises:
            ValueError: a non-positive std, an outlier weight outside ``(0, 1)``,
            anchors not ``[K, 2]`` or not finite.
        """
        std = static_number("AoAModel angle_std", angle_std, low=0.0, low_open=True)
        try:
            outlier = float(outlier_weight)
        except (TypeError, ValueError):
            raise ValueError(
                f"AoAModel outlier_weight must be a number, got {outlier_weight!r}"
            ) from None
        if not 0.0 < outlier < 1.0:
            raise ValueError(f"AoAModel outlier_weight must be in (0, 1), got {outlier}")
        stored = None
        if anchors is not None:
            stored = jnp.asarray(anchors, dtype)
            _check_anchors(stored)
            if not np.all(np.isfinite(np.asarray(stored))):
                raise ValueError("AoAModel anchors contain non-finite values")
        return cls(
            jnp.asarray(math.log(std), dtype),
            jnp.asarray(math.log(outlier / (1.0 - outlier)), dtype),
            stored,
        )

    @property
    def angle_std(self) -> Float[Array, ""]:
        return jnp.exp(self.log_angle_std)

    @property
    def outlier_weight(self) -> Float[Array, ""]:
        return jax.nn.sigmoid(self.outlier_logit)

    def _anchors(self, world) -> Float[Array, "K 2"]:
        anchors = self.anchors if world is None else world
        if anchors is None:
            raise ValueError(
                "AoAModel needs anchor positions: pass world=[K, 2] or create the model "
                "with anchors="
            )
        anchors = jnp.asarray(anchors)
        _check_anchors(anchors)
        return anchors

    def log_likelihood(
        self,
        observation: AoAPeaks | Float[Array, "K"],
        particles: Float[Array, "N 3"],
        world: Float[Array, "K 2"] | None = None,
    ) -> Float[Array, "N"]:
        """``sum_k log p(alpha_k | x_i)`` for every particle, ``[N]`` (module docstring).

        Args:
            observation: :class:`AoAPeaks` (``[K, P]`` each), or ``[K]`` azimuths (one
                peak per anchor, NaN: none).
            particles: ``[N, 3]`` poses ``(x, y, theta)``.
            world: anchors ``[K, 2]``; ``None`` uses the model's ``anchors``.
        """
        check_shape("particles", particles, "N 3", note="(x, y, theta)")
        if not isinstance(observation, AoAPeaks):
            observation = AoAPeaks.single(jnp.asarray(observation, particles.dtype))
        anchors = self._anchors(world).astype(particles.dtype)
        if particles.ndim != 2 or particles.shape[1] != 3:
            raise ValueError(f"particles must be [N, 3] poses, got {tuple(particles.shape)}")
        azimuths = jnp.asarray(observation.azimuths, particles.dtype)
        weights = jnp.asarray(observation.weights, particles.dtype)
        mask = jnp.asarray(observation.mask, bool)
        num_anchors = anchors.shape[0]
        if azimuths.ndim != 2 or azimuths.shape[0] != num_anchors:
            raise ValueError(
                f"AoA peaks must have shape [K={num_anchors}, P], got {tuple(azimuths.shape)}"
            )
        if weights.shape != azimuths.shape or mask.shape != azimuths.shape:
            raise ValueError(
                "AoA peaks: azimuths, weights and mask must share one shape, got "
                f"{tuple(azimuths.shape)}, {tuple(weights.shape)}, {tuple(mask.shape)}"
            )
        known = concrete(weights)
        if known is not None and (np.any(known < 0) or not np.all(np.isfinite(known))):
            raise ValueError("AoA peak weights must be finite and non-negative")
        mask = mask & (weights > 0) & jnp.isfinite(azimuths)
        weights = jnp.where(mask, weights, 0.0)
        total = jnp.sum(weights, axis=1, keepdims=True)
        has_peak = total[:, 0] > 0
        normalised = weights / jnp.where(total > 0, total, 1.0)  # [K, P]
        safe_azimuths = jnp.where(mask, azimuths, 0.0)

        predicted = bearings_from_pose(particles, anchors)  # [N, K]
        kappa = jnp.exp(-2.0 * self.log_angle_std.astype(particles.dtype))
        log_vm = von_mises_log_density(safe_azimuths[None], predicted[..., None], kappa)
        log_mix = jax.nn.logsumexp(
            log_vm, axis=-1, b=jnp.broadcast_to(normalised, log_vm.shape)
        )  # [N, K]
        log_out = jax.nn.log_sigmoid(self.outlier_logit.astype(particles.dtype))
        log_in = jax.nn.log_sigmoid(-self.outlier_logit.astype(particles.dtype))
        per_anchor = jnp.logaddexp(log_out - _LOG_2PI, log_in + log_mix)
        return jnp.sum(jnp.where(has_peak[None, :], per_anchor, 0.0), axis=-1)

    def sample(
        self,
        key: PRNGKeyArray,
        state: Float[Array, "3"],
        anchors: Float[Array, "K 2"] | None = None,
    ) -> Float[Array, "K"]:
        """One azimuth per anchor: the truth plus wrapped normal noise of std ``sigma``
        (the von Mises with ``kappa = 1 / sigma^2`` to second order), or uniform with
        probability ``outlier_weight``. ``[K]``."""
        check_shape("state", state, "... 3", dtype="real", note="(x, y, theta)")
        anchors = self._anchors(anchors)
        state = jnp.asarray(state, anchors.dtype)
        truth = bearings_from_pose(state, anchors)
        key_vm, key_out, key_uniform = jax.random.split(key, 3)
        noise = self.angle_std.astype(truth.dtype) * jax.random.normal(
            key_vm, truth.shape, truth.dtype
        )
        noisy = wrap_angle(truth + noise)
        outlier = jax.random.uniform(key_out, truth.shape) < self.outlier_weight
        uniform = jax.random.uniform(
            key_uniform, truth.shape, truth.dtype, minval=-math.pi, maxval=math.pi
        )
        return jnp.where(outlier, uniform, noisy)
