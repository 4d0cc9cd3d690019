"""Lighting changes between a map and a query panorama: gain, colour cast and shadows."""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, PRNGKeyArray

from jaxloc._validation import is_traced, static_number
from jaxloc.sim.panorama._checks import _check_panorama, _static_or_traced

__all__ = [
    "LightingCondition",
    "shadow_mask",
    "apply_lighting",
    "sample_lighting",
    "random_lighting",
]


class LightingCondition(NamedTuple):
    """A global gain ``[]``, a per-channel colour cast ``[3]`` and a shadow strength ``[]``."""

    gain: Float[Array, ""]
    cast: Float[Array, "3"]
    shadow_strength: Float[Array, ""]


def shadow_mask(
    key: PRNGKeyArray, height: int, width: int, num_shadows: int = 2
) -> Bool[Array, "H W"]:
    """Where ``num_shadows`` random shadows fall, ``[height, width]`` bool.

    Each shadow is a band of bearings (centre uniform over the circle, width uniform in
    10-35 % of the columns, wrapping around) from a random row (uniform in the lower
    70 % of the image) down to the bottom: a shadow cast by a tree or a building on the
    ground and the lower part of the walls behind. Overlapping shadows do not compound.
    """
    height = static_number("height", height, low=1, integer=True)
    width = static_number("width", width, low=1, integer=True)
    num_shadows = static_number("num_shadows", num_shadows, low=0, integer=True)
    return _shadow_mask(key, height, width, num_shadows)


@functools.partial(jax.jit, static_argnums=(1, 2, 3))
def _shadow_mask(key, height: int, width: int, num_shadows: int):
    if num_shadows == 0:
        return jnp.zeros((height, width), dtype=bool)
    keys = jax.random.split(key, 3)
    centre = jax.random.uniform(keys[0], (num_shadows,)) * width
    half_width = 0.5 * width * jax.random.uniform(keys[1], (num_shadows,), minval=0.1, maxval=0.35)
    top = height * jax.random.uniform(keys[2], (num_shadows,), minval=0.3, maxval=1.0)
    columns = jnp.arange(width, dtype=jnp.float32) + 0.5
    offset = jnp.mod(columns[None, :] - centre[:, None] + 0.5 * width, width) - 0.5 * width
    in_band = jnp.abs(offset) <= half_width[:, None]  # [num_shadows, W]
    rows = jnp.arange(height, dtype=jnp.float32) + 0.5
    below_top = rows[None, :] >= top[:, None]  # [num_shadows, H]
    return jnp.any(below_top[:, :, None] & in_band[:, None, :], axis=0)


def apply_lighting(
    key: PRNGKeyArray,
    panorama: Float[Array, "H W 3"],
    gain: Float[Array, ""] | float = 1.0,
    cast: Float[Array, "3"] | tuple = (1.0, 1.0, 1.0),
    shadow_strength: Float[Array, ""] | float = 0.0,
    num_shadows: int = 2,
) -> Float[Array, "H W 3"]:
    """A lighting change: ``clip(P * gain * cast_c * (1 - shadow_strength [shadow]), 0, 1)``.

    ``gain >= 0`` scales intensity (a pixel below ``1 / gain`` is multiplied exactly by
    ``gain``), ``cast`` ``[3]`` scales each channel (a colour cast), and the pixels of
    :func:`shadow_mask` ``(key, H, W, num_shadows)`` are darkened by the factor
    ``1 - shadow_strength``, ``shadow_strength in [0, 1]``. ``key`` only places shadows.
    """
    panorama = _check_panorama(panorama)
    gain = _static_or_traced("gain", gain, low=0.0)
    shadow_strength = _static_or_traced("shadow_strength", shadow_strength, low=0.0, high=1.0)
    cast = jnp.asarray(cast, dtype=panorama.dtype)
    if cast.shape != (3,):
        raise ValueError(f"cast must have shape [3] (per-channel gains), got {cast.shape}")
    if not is_traced(cast) and bool(jnp.any(cast < 0)):
        raise ValueError(f"cast must be non-negative, got {np.asarray(cast)}")
    num_shadows = static_number("num_shadows", num_shadows, low=0, integer=True)
    return _apply_lighting(key, panorama, gain, cast, shadow_strength, num_shadows)


@functools.partial(jax.jit, static_argnums=(5,))
def _apply_lighting(key, panorama, gain, cast, shadow_strength, num_shadows: int):
    height, width = panorama.shape[:2]
    shadow = _shadow_mask(key, height, width, num_shadows)
    darkening = 1.0 - shadow_strength * shadow.astype(panorama.dtype)
    image = panorama * gain * cast[None, None, :] * darkening[..., None]
    return jnp.clip(image, 0.0, 1.0).astype(panorama.dtype)


def sample_lighting(key: PRNGKeyArray, strength: float = 1.0) -> LightingCondition:
    """A random lighting condition whose size grows with ``strength >= 0``.

    ``gain = 2^(strength U(-1, 1))``; ``cast_c = exp(0.3 strength U_c(-1, 1))`` divided by
    its geometric mean (a pure change of hue, no change of brightness);
    ``shadow_strength = min(1, 0.6 strength U(0.5, 1))``. ``strength = 0`` is no change.
    """
    strength = _static_or_traced("strength", strength, low=0.0)
    return _sample_lighting(key, strength)


@jax.jit
def _sample_lighting(key, strength) -> LightingCondition:
    keys = jax.random.split(key, 3)
    gain = jnp.exp2(strength * jax.random.uniform(keys[0], (), minval=-1.0, maxval=1.0))
    log_cast = 0.3 * strength * jax.random.uniform(keys[1], (3,), minval=-1.0, maxval=1.0)
    cast = jnp.exp(log_cast - jnp.mean(log_cast))
    shadow = jnp.minimum(0.6 * strength * jax.random.uniform(keys[2], (), minval=0.5), 1.0)
    return LightingCondition(gain, cast, shadow)


def random_lighting(
    key: PRNGKeyArray,
    panorama: Float[Array, "H W 3"],
    strength: float = 1.0,
    num_shadows: int = 2,
) -> Float[Array, "H W 3"]:
    """:func:`apply_lighting` with a condition from :func:`sample_lighting` ``(strength)``."""
    condition_key, shadow_key = jax.random.split(key)
    condition = sample_lighting(condition_key, strength)
    return apply_lighting(shadow_key, panorama, *condition, num_shadows=num_shadows)
