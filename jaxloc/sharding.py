"""Batch sharding: place the leading (batch) axis of a pytree across all local devices.

A 1-D mesh over ``jax.local_devices()`` with the axis name ``"batch"``; every array
of a batch is split along its first axis (``PartitionSpec("batch")``), everything
else is replicated. On one device this is a no-op placement, so the same code runs
on a laptop, on one GPU and on a host with several accelerators (or on CPU with
``XLA_FLAGS=--xla_force_host_platform_device_count=4``).

The batch size must be divisible by the device count. :func:`batch_sharding` and
:func:`shard_batch` raise a one-line ``ValueError`` otherwise; callers that want
any size pad first: :func:`padded_size` gives the next multiple and
:func:`pad_batch` repeats the last item up to it (drop the extra rows of the
results). Sharding changes where the numbers are computed, never which numbers:
randomness must come from per-item keys computed before sharding (e.g.
``jax.random.fold_in(key, item_index)``), not from the layout.

Example:
    >>> num_runs = 5
    >>> size = padded_size(num_runs)            # a multiple of device_count()
    >>> keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.key(0), i))(jnp.arange(size))
    >>> keys = shard_batch(keys)                # [B_pad] split over the devices
    >>> run_one = lambda key: jax.random.normal(key, ())   # one run: a number per key
    >>> out = jax.jit(jax.vmap(run_one))(keys)  # computed where its shard lives
    >>> out[:num_runs].shape, size % device_count()     # drop the padded runs
    ((5,), 0)
"""

from __future__ import annotations

from typing import Any

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from jaxloc import batching

__all__ = [
    "BATCH_AXIS",
    "batch_mesh",
    "batch_sharding",
    "device_count",
    "pad_batch",
    "padded_size",
    "replicated_sharding",
    "shard_batch",
]

BATCH_AXIS = "batch"


def device_count() -> int:
    """Number of local devices the batch is split over."""
    return len(jax.local_devices())


def batch_mesh() -> Mesh:
    """A 1-D :class:`~jax.sharding.Mesh` of all local devices, axis ``"batch"``."""
    return Mesh(np.asarray(jax.local_devices()), (BATCH_AXIS,))


def _check_divisible(num_items: int) -> None:
    if not isinstance(num_items, int | np.integer) or num_items < 1:
        raise ValueError(f"num_items must be a positive integer, got {num_items!r}")
    devices = device_count()
    if num_items % devices:
        raise ValueError(
            f"num_items={num_items} is not divisible by the {devices} local devices; "
            f"pad the batch to {padded_size(num_items)} with pad_batch"
        )


def batch_sharding(num_items: int | None = None) -> NamedSharding:
    """``NamedSharding`` splitting axis 0 over :func:`batch_mesh`.

    Args:
        num_items: the batch size ``B`` it will be used for; checked to be a positive
            multiple of the device count (``ValueError`` otherwise). ``None``: no check.
    """
    if num_items is not None:
        _check_divisible(num_items)
    return NamedSharding(batch_mesh(), PartitionSpec(BATCH_AXIS))


def replicated_sharding() -> NamedSharding:
    """``NamedSharding`` holding a full copy on every device of :func:`batch_mesh`."""
    return NamedSharding(batch_mesh(), PartitionSpec())


def padded_size(num_items: int) -> int:
    """Smallest multiple of the device count ``>= num_items``."""
    devices = device_count()
    return -(-int(num_items) // devices) * devices


def pad_batch(tree: Any, size: int) -> Any:
    """Repeat the last item of every leaf's axis 0 up to ``size`` items (``[B, ...]`` ->
    ``[size, ...]``); the tree unchanged if it already has ``size`` items
    (:func:`jaxloc.batching.pad`)."""
    return batching.pad(tree, size)


def shard_batch(tree: Any, pad: bool = False) -> Any:
    """Place every leaf of ``tree`` (``[B, ...]``, one shared ``B``) split along axis 0
    over the local devices.

    Args:
        tree: a pytree of arrays (typed PRNG key arrays included).
        pad: if ``B`` is not a multiple of the device count, pad it with
            :func:`pad_batch` (the result then has :func:`padded_size` ``(B)`` items);
            otherwise (the default) raise ``ValueError``.

    Returns:
        The tree as ``jax.Array`` s with ``sharding`` = :func:`batch_sharding`.
    """
    num = batching.leading_size(tree)
    if pad:
        tree = pad_batch(tree, padded_size(num))
        num = padded_size(num)
    sharding = batch_sharding(num)
    return jax.tree_util.tree_map(lambda x: jax.device_put(x, sharding), tree)
