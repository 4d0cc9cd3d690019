"""Regions and free space of a :class:`~jaxloc.sim.panorama.PanoramaScene`: region labels,
free-space tests and sampled or lattice positions (NumPy, on the host)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int, PRNGKeyArray

from jaxloc._validation import static_number
from jaxloc.sim.panorama.world import PanoramaScene

__all__ = ["region_of", "free_space_mask", "sample_free_positions", "free_grid_positions"]


def region_of(scene: PanoramaScene, xy: Float[Array, "... 2"]) -> Int[Array, "..."]:
    """Index of the first region box that contains each point ``[..., 2]``; -1 if none."""
    xy = jnp.asarray(xy)
    if xy.ndim < 1 or xy.shape[-1] != 2:
        raise ValueError(f"xy must have shape [..., 2], got {tuple(xy.shape)}")
    boxes = jnp.asarray(scene.region_boxes)
    x, y = xy[..., 0, None], xy[..., 1, None]
    shape = (1,) * (xy.ndim - 1) + (boxes.shape[0],)
    inside = (
        (x >= boxes[:, 0].reshape(shape))
        & (x <= boxes[:, 2].reshape(shape))
        & (y >= boxes[:, 1].reshape(shape))
        & (y <= boxes[:, 3].reshape(shape))
    )
    return jnp.where(jnp.any(inside, axis=-1), jnp.argmax(inside, axis=-1), -1).astype(jnp.int32)


def free_space_mask(
    scene: PanoramaScene, xy: Float[Array, "N 2"], clearance: float = 0.5
) -> Bool[Array, " N"]:
    """True where a point is inside a region, outside every obstacle and at least
    ``clearance`` metres from every wall (NumPy, for building maps outside ``jit``)."""
    clearance = static_number("clearance", clearance, low=0.0)
    points = np.asarray(xy, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 2:
        raise ValueError(f"xy must have shape [N, 2], got {points.shape}")
    boxes = np.asarray(scene.region_boxes, dtype=np.float64)
    x, y = points[:, :1], points[:, 1:]
    in_region = np.any(
        (x >= boxes[:, 0]) & (x <= boxes[:, 2]) & (y >= boxes[:, 1]) & (y <= boxes[:, 3]), axis=1
    )
    solid = np.asarray(scene.obstacles, dtype=np.float64).reshape(-1, 4)
    in_obstacle = np.any(
        (x >= solid[:, 0] - clearance)
        & (x <= solid[:, 2] + clearance)
        & (y >= solid[:, 1] - clearance)
        & (y <= solid[:, 3] + clearance),
        axis=1,
    )
    segments = np.asarray(scene.world.segments, dtype=np.float64)
    start, edge = segments[:, :2], segments[:, 2:] - segments[:, :2]
    relative = points[:, None, :] - start[None]
    s = np.clip(np.sum(relative * edge, axis=-1) / np.sum(edge * edge, axis=-1), 0.0, 1.0)
    nearest = np.linalg.norm(relative - s[..., None] * edge[None], axis=-1).min(axis=1)
    return jnp.asarray(in_region & ~in_obstacle & (nearest >= clearance))


def _numpy_rng(key) -> np.random.Generator:
    if isinstance(key, int | np.integer):
        return np.random.default_rng(int(key))
    key = jnp.asarray(key) if not isinstance(key, jax.Array) else key
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        key = jax.random.key_data(key)
    return np.random.default_rng(np.asarray(key, dtype=np.uint32).ravel().tolist())


def sample_free_positions(
    key: PRNGKeyArray,
    scene: PanoramaScene,
    num: int,
    clearance: float = 0.5,
    region: int | None = None,
) -> Float[Array, "N 2"]:
    """``num`` positions ``[num, 2]`` uniform over the free space (see
    :func:`free_space_mask`) of all regions, or of region ``region`` only.

    Rejection sampling on the host (NumPy, not jit-able: the number of draws depends on
    the data); the same key gives the same positions.
    """
    num = static_number("num", num, low=0, integer=True)
    boxes = np.asarray(scene.region_boxes, dtype=np.float64)
    if region is not None:
        region = static_number("region", region, low=0, high=boxes.shape[0] - 1, integer=True)
        boxes = boxes[region : region + 1]
    rng = _numpy_rng(key)
    low, high = boxes[:, :2].min(axis=0), boxes[:, 2:].max(axis=0)
    found: list[np.ndarray] = []
    total, drawn = 0, 0
    while total < num:
        candidates = rng.uniform(low, high, size=(max(256, 4 * (num - total)), 2))
        drawn += candidates.shape[0]
        keep = np.array(free_space_mask(scene, candidates, clearance))
        if region is not None:
            keep &= np.asarray(region_of(scene, candidates)) == region
        found.append(candidates[keep])
        total += int(keep.sum())
        if total == 0 and drawn >= 100_000:
            raise ValueError(
                f"no free position found in 100000 draws (clearance {clearance}, region "
                f"{region}); lower clearance"
            )
    return jnp.asarray(np.concatenate(found)[:num] if num else np.zeros((0, 2)), jnp.float32)


def free_grid_positions(
    scene: PanoramaScene, spacing: float = 2.0, clearance: float = 0.5
) -> Float[Array, "N 2"]:
    """The free points of a square lattice of ``spacing`` metres over the regions'
    bounding box (first point half a spacing in from its corner): reference places for a
    topological map (Schenderlein et al. place references about 2 m apart)."""
    spacing = static_number("spacing", spacing, low=0.0, low_open=True)
    boxes = np.asarray(scene.region_boxes, dtype=np.float64)
    low, high = boxes[:, :2].min(axis=0), boxes[:, 2:].max(axis=0)
    xs = np.arange(low[0] + 0.5 * spacing, high[0], spacing)
    ys = np.arange(low[1] + 0.5 * spacing, high[1], spacing)
    points = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
    keep = np.asarray(free_space_mask(scene, points, clearance))
    return jnp.asarray(points[keep], jnp.float32)
