"""What hides or corrupts pixels between a map and a query: people around the robot
(:func:`occlude`) and camera noise (:func:`add_noise`)."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, PRNGKeyArray

from jaxloc._validation import static_number
from jaxloc.sim.panorama._checks import _check_panorama, _static_or_traced

__all__ = ["occlude", "add_noise"]


def occlude(
    key: PRNGKeyArray,
    panorama: Float[Array, "H W 3"],
    fraction: Float[Array, ""] | float,
    strip_width: int | None = None,
) -> tuple[Float[Array, "H W 3"], Bool[Array, "H W"]]:
    """People standing around the robot hide ``fraction`` of the columns.

    The circle of columns is cut into ``W // strip_width`` slots of ``strip_width``
    columns, with a random circular offset; ``round(fraction W / strip_width)`` slots,
    chosen at random, hold a person (neighbouring people merge into a group), so the
    occluded columns number ``fraction W`` to within half a strip. A person covers the
    rows from the bottom of the image up to a random row in the upper half (near people
    tower over the horizon), upper 45 % torso and lower 55 % legs, each either dark
    (grey 0.05-0.3) or a random bright colour.

    Args:
        key: PRNG key.
        panorama: ``[H, W, 3]``.
        fraction: in ``[0, 1]`` (checked when static; traced values are clipped).
        strip_width: columns per person (static); default ``max(1, round(W / 24))``,
            about 15 degrees, a person half a metre wide at two metres.

    Returns:
        ``(image [H, W, 3], mask [H, W] bool)``, ``mask`` True where a person is.
    """
    panorama = _check_panorama(panorama)
    height, width = panorama.shape[:2]
    fraction = _static_or_traced("fraction", fraction, low=0.0, high=1.0)
    if strip_width is None:
        strip_width = max(1, round(width / 24))
    strip_width = static_number("strip_width", strip_width, low=1, high=width, integer=True)
    return _occlude(key, panorama, fraction, strip_width)


@functools.partial(jax.jit, static_argnums=(3,))
def _occlude(key, panorama, fraction, strip_width: int):
    height, width = panorama.shape[:2]
    num_slots = width // strip_width
    keys = jax.random.split(key, 7)
    count = jnp.clip(jnp.round(fraction * width / strip_width), 0, num_slots)
    rank = jnp.argsort(jnp.argsort(jax.random.uniform(keys[0], (num_slots,))))
    occupied = rank < count
    shift = jax.random.randint(keys[1], (), 0, strip_width)
    slot = jnp.mod(jnp.arange(width) - shift, width) // strip_width  # [W]
    valid = slot < num_slots
    slot = jnp.minimum(slot, num_slots - 1)
    column_occupied = valid & occupied[slot]

    top = jax.random.uniform(keys[2], (num_slots,), maxval=0.5) * height
    waist = top + 0.45 * (height - top)
    rows = jnp.arange(height, dtype=jnp.float32)[:, None] + 0.5
    mask = column_occupied[None, :] & (rows >= top[slot][None, :])

    def clothing(colour_key, dark_key):
        bright_key, grey_key = jax.random.split(colour_key)
        bright = jax.random.uniform(bright_key, (num_slots, 3), minval=0.1, maxval=0.9)
        grey = jax.random.uniform(grey_key, (num_slots, 1), minval=0.05, maxval=0.3)
        dark = jax.random.bernoulli(dark_key, 0.5, (num_slots, 1))
        return jnp.where(dark, jnp.broadcast_to(grey, (num_slots, 3)), bright)

    torso = clothing(keys[3], keys[4])[slot]  # [W, 3]
    legs = clothing(keys[5], keys[6])[slot]
    person = jnp.where((rows < waist[slot][None, :])[..., None], torso[None], legs[None])
    image = jnp.where(mask[..., None], person.astype(panorama.dtype), panorama)
    return image, mask


def add_noise(
    key: PRNGKeyArray, panorama: Float[Array, "H W 3"], std: Float[Array, ""] | float
) -> Float[Array, "H W 3"]:
    """Camera noise: ``clip(P + std N(0, 1), 0, 1)`` per pixel and channel, ``std >= 0``."""
    panorama = _check_panorama(panorama)
    std = _static_or_traced("std", std, low=0.0)
    return _add_noise(key, panorama, std)


@jax.jit
def _add_noise(key, panorama, std):
    noise = jax.random.normal(key, panorama.shape, dtype=panorama.dtype)
    return jnp.clip(panorama + std * noise, 0.0, 1.0).astype(panorama.dtype)
