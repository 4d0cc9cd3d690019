"""Exact Euclidean distance transform of an occupancy mask, in pure JAX.

The distance of a cell is the Euclidean distance from its centre to the nearest
occupied cell centre (0 on occupied cells), in metres, capped at
``max_distance``. The transform is separable (as in Felzenszwalb & Huttenlocher,
"Distance transforms of sampled functions", 2012):

1. per column, the distance ``g`` (in cells) to the nearest occupied cell of
   the same column, from two cumulative scans (last occupied row at or above,
   next occupied row at or below): O(HW);
2. per row, ``D^2(i, j) = min_j' (j - j')^2 + g(i, j')^2``. Instead of the
   sequential lower-envelope algorithm (a data-dependent stack, slow under
   XLA), the minimum runs over the window ``|j - j'| <= K`` with
   ``K = ceil(max_distance / resolution)``: a cell whose nearest occupied
   centre lies within the cap is at most ``K`` columns from it, and any cell
   beyond the cap only needs to be reported as ``>= cap``. So the result is
   exact below the cap, in ``O(HW K)`` fused element-wise work.

Everything is traced JAX (``jit`` and ``vmap`` over maps of a fixed shape);
``resolution`` and ``max_distance`` are static Python floats.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
from jax import lax
from jaxtyping import Array, Bool, Float, Int

from jaxloc._validation import check_shape

__all__ = ["distance_field"]


def _column_distance(occupied: Bool[Array, "H W"], cap: int) -> Int[Array, "H W"]:
    """Distance in cells to the nearest occupied cell of the same column, at most ``cap``."""
    height = occupied.shape[0]
    rows = lax.broadcasted_iota(jnp.int32, occupied.shape, 0)
    far = height + cap + 1
    above = lax.cummax(jnp.where(occupied, rows, -far), axis=0)
    below = lax.cummin(jnp.where(occupied, rows, height + far), axis=0, reverse=True)
    return jnp.minimum(jnp.minimum(rows - above, below - rows), cap)


def distance_field(
    occupied: Bool[Array, "H W"], resolution: float, max_distance: float
) -> Float[Array, "H W"]:
    """Euclidean distance (metres) from each cell centre to the nearest occupied centre.

    Exact (equal to ``scipy.ndimage.distance_transform_edt(~occupied) *
    resolution``) wherever that is below ``max_distance``, and ``max_distance``
    elsewhere, including everywhere on a map without occupied cells.

    Args:
        occupied: ``[H, W]`` boolean mask, ``True`` on occupied cells (for a grid's ROS
            values: ``data == 100``).
        resolution: cell size in metres (static).
        max_distance: cap in metres (static; ``inf`` for no cap).

    Example:
        >>> occupied = jnp.zeros((5, 5), bool).at[2, 2].set(True)
        >>> distance_field(occupied, 0.1, 1.0)[2, 4]
        Array(0.2, dtype=float32)
    """
    check_shape("distance_field occupied", occupied, "H W", dtype="bool")
    for name, value in (("resolution", resolution), ("max_distance", max_distance)):
        if isinstance(value, jax.core.Tracer) or not float(value) > 0:
            raise ValueError(
                f"distance_field {name} must be a positive Python float, got {value!r}"
            )
    return _distance_field(
        jnp.asarray(occupied, dtype=bool),
        resolution=float(resolution),
        max_distance=float(max_distance),
    )


@functools.partial(jax.jit, static_argnames=("resolution", "max_distance"))
def _distance_field(occupied, resolution, max_distance):
    height, width = occupied.shape
    cap_cells = max_distance / resolution
    if cap_cells < height + width:
        # Beyond the window a cell is farther than the cap anyway.
        window = min(math.ceil(cap_cells), width - 1)
        cap = math.ceil(cap_cells) + 1
    else:
        # The cap is never reached inside the map: search everything, and keep the
        # sentinel above the largest squared distance a map of this size can hold.
        window = width - 1
        cap = height + width
    # Squared distances in int32 are exact (floats lose integers above 2**24).
    column_sq = jnp.square(_column_distance(occupied, cap))
    padded = jnp.pad(column_sq, ((0, 0), (window, window)), constant_values=cap * cap)

    def relax(offset, best):
        shifted = lax.dynamic_slice_in_dim(padded, offset, width, axis=1)
        return jnp.minimum(best, shifted + jnp.square(offset - window))

    squared = lax.fori_loop(0, 2 * window + 1, relax, jnp.full_like(column_sq, cap * cap))
    distance = jnp.sqrt(squared.astype(jnp.float32)) * jnp.float32(resolution)
    capped = jnp.minimum(distance, jnp.float32(max_distance))
    return jnp.where(squared >= cap * cap, jnp.float32(max_distance), capped)
