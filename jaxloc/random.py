"""Random draws that equal ``jax.random``'s bit for bit, faster on the CPU.

On the CPU, XLA lowers the Threefry-2x32 hash behind every ``jax.random`` draw as a
rolled loop of five steps (four rounds each), so each step reads and writes the whole
``[n]`` state from memory; drawing the particle filter's motion noise (``3 N B``
normals per step) then costs more than the rest of the filter step. :func:`normal`
computes the same hash with the twenty rounds written out, followed by the same
``uniform -> erfinv`` transform, as the single pass of a loop that XLA cannot remove
(its bound is not a compile-time constant), so the normals are computed once and
stored. After ``jax.random.normal`` the ``erfinv`` polynomial is instead fused into
every consumer of the draws and evaluated again by each; in a reverse-mode gradient,
which has several consumers (the forward step and the residuals it stores), that
recomputation was a large part of the particle filter's gradient step (the gradient
rows of ``experiments/bench_dpf.py``; README, "Speed").

The output is ``jax.random.normal(key, shape, dtype)`` exactly (same counters, same
bits, same float conversion) for Threefry keys under ``jax_threefry_partitionable``
(the default since JAX 0.5), float32 or float64; for any other key implementation,
setting or dtype it calls ``jax.random.normal`` itself. The tests compare the two bit
for bit, alone and through a whole particle filter run. What follows the draw can
still round differently in its last bit: XLA contracts ``a * b + c`` into a fused
multiply-add inside one fused loop only, so where a product meets its sum depends on
what is fused with what.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jaxtyping import Array, Float, PRNGKeyArray

__all__ = ["normal", "threefry2x32"]

_ROTATIONS = ((13, 15, 26, 6), (17, 29, 16, 24))
_PARITY = np.uint32(0x1BD11BDA)


def _rotate_left(x, distance: int):
    return lax.shift_left(x, np.uint32(distance)) | lax.shift_right_logical(
        x, np.uint32(32 - distance)
    )


def threefry2x32(key1: Array, key2: Array, count1: Array, count2: Array) -> tuple[Array, Array]:
    """The Threefry-2x32 block cipher (20 rounds, Salmon et al. 2011), unrolled.

    ``key1``, ``key2``: uint32 scalars; ``count1``, ``count2``: uint32 arrays of one
    shape. Returns the two uint32 output words, equal to JAX's ``threefry2x32_p``.
    """
    keys = (key1, key2, key1 ^ key2 ^ _PARITY)
    x1 = count1 + keys[0]
    x2 = count2 + keys[1]
    for block in range(5):
        for distance in _ROTATIONS[block % 2]:
            x1 = x1 + x2
            x2 = x1 ^ _rotate_left(x2, distance)
        x1 = x1 + keys[(block + 1) % 3]
        x2 = x2 + keys[(block + 2) % 3] + np.uint32(block + 1)
    return x1, x2


def _is_threefry(key) -> bool:
    if not jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        return key.dtype == jnp.uint32 and key.shape == (2,)  # a raw (legacy) key
    return "threefry" in str(jax.random.key_impl(key)).lower()


def _single_key(key) -> bool:
    """One key: a typed key of shape ``()`` or a raw ``uint32[2]`` key."""
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        return jnp.shape(key) == ()
    return key.dtype == jnp.uint32 and jnp.shape(key) == (2,)


def _fast_path(key, dtype, size: int) -> bool:
    return (
        dtype in (jnp.float32, jnp.float64)
        and bool(jax.config.jax_threefry_partitionable)
        and _single_key(key)
        and _is_threefry(key)
        and size < 2**32
    )


def _uniform_to_normal(out1: Array, out2: Array, dtype) -> Array:
    """``jax.random.normal``'s transform of the two hash words: the top mantissa bits
    give ``u`` uniform on ``(-1, 1)`` and ``z = sqrt(2) erfinv(u)``."""
    if dtype == jnp.float32:
        bits = out1 ^ out2
        mantissa = lax.shift_right_logical(bits, np.uint32(32 - 23))
        one = np.array(1.0, np.float32).view(np.uint32)
    else:
        bits = lax.shift_left(out1.astype(jnp.uint64), np.uint64(32)) | out2.astype(jnp.uint64)
        mantissa = lax.shift_right_logical(bits, np.uint64(64 - 52))
        one = np.array(1.0, np.float64).view(np.uint64)
    floats = lax.bitcast_convert_type(mantissa | one, dtype) - jnp.asarray(1.0, dtype)
    low = np.nextafter(np.array(-1.0, dtype), np.array(0.0, dtype), dtype=dtype)
    high = np.array(1.0, dtype)
    uniform = lax.max(jnp.asarray(low, dtype), floats * (high - low) + low)
    return np.array(np.sqrt(2), dtype) * lax.erf_inv(uniform)


def _normal_from_counts(key, counts: Array, dtype) -> Array:
    """The normals JAX draws at the flat element indices ``counts`` (uint32).

    Hash and transform run as the one pass of a ``while`` loop whose bound
    ``1 + [popcount(key1) > 32]`` is always 1 but which XLA cannot fold, so the loop
    stays and the normals are stored once. (Left outside, the ``erfinv`` polynomial is
    fused into, and evaluated again by, every consumer of the draws; under reverse mode
    there are several.)
    """
    data = key if key.dtype == jnp.uint32 else jax.random.key_data(key)
    key1, key2 = data[0], data[1]
    bound = 1 + (lax.population_count(key1) > 32).astype(jnp.int32)

    def body(carry):
        step, _ = carry
        words = threefry2x32(key1, key2, jnp.zeros_like(counts), counts)
        return step + 1, _uniform_to_normal(*words, dtype)

    _, normals = lax.while_loop(
        lambda carry: carry[0] < bound, body, (jnp.int32(0), jnp.zeros(counts.shape, dtype))
    )
    return normals


def normal(
    key: PRNGKeyArray, shape: tuple[int, ...] = (), dtype=jnp.float32
) -> Float[Array, "..."]:
    """``jax.random.normal(key, shape, dtype)``, bit for bit, with the hash unrolled.

    ``z = sqrt(2) erfinv(u)``, ``u`` uniform on ``(-1, 1)`` from 32 (float32) or 64
    (float64) random bits per element. ``key`` is a single key (use ``jax.vmap`` for
    several). The same numbers as ``jax.random.normal``; what consumes them may round
    differently in the last bit (see the module docstring). Falls back to
    ``jax.random.normal`` where the bits would differ.
    """
    dtype = jnp.dtype(dtype)
    shape = tuple(int(d) for d in shape)
    if any(d < 0 for d in shape):
        raise ValueError(f"jaxloc.random.normal: shape must have non-negative sizes, got {shape}")
    size = math.prod(shape)
    if not _fast_path(key, dtype, size):
        return jax.random.normal(key, shape, dtype)
    counts = lax.iota(jnp.uint32, size)
    return _normal_from_counts(key, counts, dtype).reshape(shape)
