"""The heading of query panoramas from their rotation against the nearest map reference.

With the position known (or estimated), a query's heading follows from the visual map
alone: the reference nearest to the position (:meth:`VisualMap.nearest`) was taken at a
known heading ``theta_r``, and the best circular column shift of the query against that
reference (:func:`estimate_rotation`) gives the turn ``delta`` between the two, so

    theta = theta_r + delta,

to one column (``2 pi / W``) of resolution. This is the heading without a filter that
the Schenderlein et al. (2007) reproduction reports beside visual MCL;
:func:`nearest_reference_heading_errors` gives its error at the true poses.

Example:
    >>> from jaxloc.sensors import VisualMap
    >>> columns = jnp.asarray(np.random.default_rng(0).uniform(size=(2, 48, 16)), jnp.float32)
    >>> visual_map = VisualMap.create(jnp.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.5]]), columns)
    >>> queries = jnp.stack([jnp.roll(columns[0], -12, axis=0),    # turned left by 12 of 48
    ...                      jnp.roll(columns[1], 6, axis=0)])     # turned right by 6 of 48
    >>> positions = jnp.array([[0.2, 0.1], [2.9, 0.0]])            # [F, 2], near the references
    >>> [round(float(h), 4) for h in nearest_reference_headings(visual_map, queries, positions)]
    [1.5708, -0.2854]
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from jaxloc._validation import check_shape
from jaxloc.geometry import angle_difference
from jaxloc.sensors.appearance import VisualMap, estimate_rotation

__all__ = ["nearest_reference_heading_errors", "nearest_reference_headings"]


@functools.partial(jax.jit, static_argnames=("window",))
def nearest_reference_headings(
    visual_map: VisualMap,
    query_columns: Float[Array, "F W B"],
    positions: Float[Array, "F 2"],
    window: int = 3,
) -> Float[Array, " F"]:
    """Headings ``[F]`` (radians, not wrapped) of ``F`` queries: the heading of the
    reference nearest to each position ``[F, 2]`` plus :func:`estimate_rotation` of the
    query's column histograms ``[F, W, B]`` against that reference's (chi-square, columns
    summed over ``window`` neighbours)."""
    nearest = visual_map.nearest(positions)
    turns = jax.vmap(lambda q, r: estimate_rotation(q, r, window=window))(
        query_columns, visual_map.column_histograms[nearest]
    )
    return visual_map.poses[nearest, 2] + turns


@functools.partial(jax.jit, static_argnames=("window",))
def nearest_reference_heading_errors(
    visual_map: VisualMap,
    query_columns: Float[Array, "*F W B"],
    poses: Float[Array, "*F 3"],
    window: int = 3,
) -> Float[Array, " *F"]:
    """Absolute heading errors ``[*F]`` (degrees, in ``[0, 180]``) of
    :func:`nearest_reference_headings` at the true positions: the queries' column
    histograms ``[*F, W, B]`` (any leading axes, e.g. ``[runs, steps]``) are turned
    against the reference nearest to ``poses[..., :2]``, and the heading found is
    compared with ``poses[..., 2]``, ``|wrap(theta_r + delta - theta)|``.

    Example:
        >>> from jaxloc.sensors import VisualMap
        >>> columns = jnp.asarray(np.random.default_rng(0).uniform(size=(1, 48, 16)), jnp.float32)
        >>> visual_map = VisualMap.create(jnp.zeros((1, 3)), columns)
        >>> queries = jnp.roll(columns, -12, axis=1)[None]          # [1, 1, 48, 16]
        >>> truth = jnp.array([[[0.5, 0.0, 1.0]]])                  # [1, 1, 3]; found: pi / 2
        >>> errors = nearest_reference_heading_errors(visual_map, queries, truth)
        >>> errors.shape, round(float(errors[0, 0]), 2)
        ((1, 1), 32.7)

    Raises:
        ValueError: ``poses`` not ``[*F, 3]``, or ``query_columns`` not ``[*F, W, B]``
            with the same leading axes.
    """
    check_shape("poses", poses, "... 3", note="(x, y, theta)")
    check_shape("query_columns", query_columns, "... W B")
    leading, (width, bins) = poses.shape[:-1], query_columns.shape[-2:]
    if query_columns.shape[:-2] != leading:
        raise ValueError(
            f"query_columns must have the leading axes of poses {leading} (one histogram set "
            f"per pose), got shape {query_columns.shape}"
        )
    flat_poses = poses.reshape(-1, 3)
    headings = nearest_reference_headings(
        visual_map, query_columns.reshape(-1, width, bins), flat_poses[:, :2], window=window
    )
    errors = jnp.degrees(jnp.abs(angle_difference(headings, flat_poses[:, 2])))
    return errors.reshape(leading)
