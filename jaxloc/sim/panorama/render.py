"""Rendering panoramas of a :class:`~jaxloc.sim.panorama.PanoramaWorld` (closed-form ray /
segment intersections, layered height tests; the image formation of :mod:`jaxloc.sim.panorama`)."""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from jaxloc._validation import static_number
from jaxloc.sim.panorama._checks import _check_camera, _check_poses
from jaxloc.sim.panorama.world import PanoramaLabels, PanoramaWorld, _check_world

__all__ = [
    "DEFAULT_HEIGHT",
    "DEFAULT_WIDTH",
    "DEFAULT_ELEVATION_MAX_DEG",
    "DEFAULT_ELEVATION_MIN_DEG",
    "DEFAULT_MAX_LAYERS",
    "panorama_column_bearings",
    "panorama_elevations",
    "render_panorama",
    "render_panoramas",
    "panorama_labels",
]

_TWO_PI = 2.0 * math.pi


_PARALLEL_EPS = 1e-9


_MIN_DISTANCE = 1e-6


DEFAULT_HEIGHT = 32


DEFAULT_WIDTH = 128


DEFAULT_ELEVATION_MAX_DEG = 40.0


DEFAULT_ELEVATION_MIN_DEG = 40.0


DEFAULT_MAX_LAYERS = 8


def panorama_column_bearings(width: int) -> Float[Array, "W"]:
    """Robot-frame bearing of each column, ``phi_j = 2 pi j / W`` (radians, CCW), ``[W]``."""
    width = static_number("width", width, low=1, integer=True)
    return jnp.arange(width, dtype=jnp.float32) * jnp.float32(_TWO_PI / width)


def panorama_elevations(
    height: int,
    elevation_max_deg: float = DEFAULT_ELEVATION_MAX_DEG,
    elevation_min_deg: float = DEFAULT_ELEVATION_MIN_DEG,
) -> Float[Array, "H"]:
    """Elevation of each row's centre, ``e_max - (i + 0.5)(e_max + e_min) / H`` (radians)."""
    height, _, top, bottom, _ = _check_camera(height, 1, elevation_max_deg, elevation_min_deg, 1)
    return _elevations(height, top, bottom)


def _elevations(height: int, top_deg: float, bottom_deg: float):
    top, bottom = math.radians(top_deg), math.radians(bottom_deg)
    rows = np.arange(height, dtype=np.float64) + 0.5
    return jnp.asarray(top - rows * (top + bottom) / height, dtype=jnp.float32)


def _fraction(value):
    return value - jnp.floor(value)


def _texels(textures, texture_id, along, up):
    """Nearest texel at tile coordinates ``(along, up)`` in ``[0, 1)``; row 0 = tile top."""
    _, tile_height, tile_width, _ = textures.shape
    column = jnp.clip(jnp.floor(along * tile_width).astype(jnp.int32), 0, tile_width - 1)
    row = jnp.clip(
        tile_height - 1 - jnp.floor(up * tile_height).astype(jnp.int32), 0, tile_height - 1
    )
    return textures[texture_id, row, column]


def _render_core(world: PanoramaWorld, pose, height, width, top_deg, bottom_deg, max_layers):
    """Image ``[H, W, 3]``, segment labels ``[H, W]`` and distances ``[H, W]`` at ``pose``."""
    dtype = jnp.float32
    pose = pose.astype(dtype)
    count = world.segments.shape[0]
    layers = min(max_layers, count)

    # Columns: closed-form ray / segment intersections, [W, S].
    start = world.segments[:, :2]
    edge = world.segments[:, 2:] - start
    length = jnp.linalg.norm(edge, axis=-1)
    angle = pose[2] + jnp.arange(width, dtype=dtype) * dtype(_TWO_PI / width)
    ray_x, ray_y = jnp.cos(angle), jnp.sin(angle)
    offset_x, offset_y = start[:, 0] - pose[0], start[:, 1] - pose[1]
    edge_x, edge_y = edge[:, 0], edge[:, 1]
    denominator = ray_x[:, None] * edge_y[None, :] - ray_y[:, None] * edge_x[None, :]
    parallel = jnp.abs(denominator) < _PARALLEL_EPS
    safe = jnp.where(parallel, 1.0, denominator)
    t = (offset_x * edge_y - offset_y * edge_x)[None, :] / safe
    s = (offset_x[None, :] * ray_y[:, None] - offset_y[None, :] * ray_x[:, None]) / safe
    hits = ~parallel & (t > _MIN_DISTANCE) & (s >= 0.0) & (s <= 1.0)
    t = jnp.where(hits, t, jnp.inf)
    negative_distance, index = jax.lax.top_k(-t, layers)  # nearest first, [W, L]
    finite = jnp.isfinite(negative_distance)
    distance = jnp.where(finite, -negative_distance, 0.0)
    along = jnp.take_along_axis(s, index, axis=1) * length[index]

    # Sun shading of the face of each segment that the camera sees, [S].
    normal = jnp.stack([-edge_y, edge_x], axis=-1) / length[:, None]
    facing = jnp.sign(jnp.sum(normal * (pose[None, :2] - start), axis=-1))
    lit = jnp.maximum(facing * (normal @ world.sun_direction), 0.0)
    shade = world.ambient + (1.0 - world.ambient) * lit

    # Rows: the first layer whose wall spans the ray's height there, [H, W, L].
    elevation = _elevations(height, top_deg, bottom_deg)
    tan_elevation = jnp.tan(elevation)
    camera_height = world.camera_height.astype(dtype)
    z = camera_height + distance[None] * tan_elevation[:, None, None]
    covered = finite[None] & (z >= world.bottoms[index][None]) & (z <= world.heights[index][None])
    layer = jnp.argmax(covered, axis=-1)[..., None]
    on_wall = jnp.any(covered, axis=-1)

    def pick(values):
        return jnp.take_along_axis(
            jnp.broadcast_to(values[None], (height,) + values.shape), layer, axis=-1
        )[..., 0]

    segment = pick(index)
    wall_distance = pick(distance)
    wall_z = camera_height + wall_distance * tan_elevation[:, None]
    tile = world.texture_sizes[segment]
    texel = _texels(
        world.textures,
        world.texture_ids[segment],
        _fraction(pick(along) / tile[..., 0]),
        _fraction((wall_z - world.bottoms[segment]) / tile[..., 1]),
    )
    wall_rgb = world.colours[segment] * texel * shade[segment][..., None]

    # Ground: where a downward ray meets z = 0, [H, W].
    below = elevation < 0.0
    ground_range = jnp.where(below, camera_height / jnp.where(below, -tan_elevation, 1.0), 0.0)
    ground_x = pose[0] + ground_range[:, None] * ray_x[None, :]
    ground_y = pose[1] + ground_range[:, None] * ray_y[None, :]
    ground_texel = _texels(
        world.textures,
        jnp.broadcast_to(world.ground_texture_id, ground_x.shape),
        _fraction(ground_x / world.ground_texture_size),
        _fraction(ground_y / world.ground_texture_size),
    )
    ground_rgb = world.ground_colour[None, None, :] * ground_texel

    # Sky gradient and distance haze.
    horizon = world.sky_horizon[None, None, :]
    sky = (
        horizon
        + (world.sky_zenith - world.sky_horizon)[None, None, :]
        * jnp.sin(jnp.maximum(elevation, 0.0))[:, None, None]
    )
    wall_keep = jnp.exp(-world.haze * wall_distance)[..., None]
    wall_rgb = wall_keep * wall_rgb + (1.0 - wall_keep) * horizon
    ground_keep = jnp.exp(-world.haze * ground_range)[:, None, None]
    ground_rgb = ground_keep * ground_rgb + (1.0 - ground_keep) * horizon

    image = jnp.where(
        on_wall[..., None], wall_rgb, jnp.where(below[:, None, None], ground_rgb, sky)
    )
    image = jnp.clip(image, 0.0, 1.0).astype(dtype)
    labels = jnp.where(on_wall, segment, jnp.where(below[:, None], -2, -1)).astype(jnp.int32)
    seen = jnp.where(
        on_wall, wall_distance, jnp.where(below[:, None], ground_range[:, None], jnp.inf)
    )
    return image, labels, seen.astype(dtype)


_STATIC = ("height", "width", "top_deg", "bottom_deg", "max_layers")


@functools.partial(jax.jit, static_argnames=_STATIC)
def _render_one(world, pose, height, width, top_deg, bottom_deg, max_layers):
    return _render_core(world, pose, height, width, top_deg, bottom_deg, max_layers)


@functools.partial(jax.jit, static_argnames=_STATIC + ("batch_size",))
def _render_many(world, poses, height, width, top_deg, bottom_deg, max_layers, batch_size):
    def one(pose):
        return _render_core(world, pose, height, width, top_deg, bottom_deg, max_layers)[0]

    if batch_size is None:
        return jax.vmap(one)(poses)
    return jax.lax.map(one, poses, batch_size=batch_size)


def render_panorama(
    world: PanoramaWorld,
    pose: Float[Array, "3"],
    height: int = DEFAULT_HEIGHT,
    width: int = DEFAULT_WIDTH,
    elevation_max_deg: float = DEFAULT_ELEVATION_MAX_DEG,
    elevation_min_deg: float = DEFAULT_ELEVATION_MIN_DEG,
    max_layers: int = DEFAULT_MAX_LAYERS,
) -> Float[Array, "H W 3"]:
    """The panorama ``[height, width, 3]`` seen from ``pose`` ``[3]`` (module conventions).

    ``max_layers`` nearest walls per column are composited (a ray that passes over all of
    them sees sky or ground). The default 8 covers the worlds here (indoors a ray can pass
    a door header, a picture and two furniture faces before it meets a wall); too few
    layers show sky where a far wall should be. The sizes and angles are static;
    ``world`` and ``pose`` may be traced, so this runs under ``jit``, ``vmap`` over poses
    and ``vmap`` over worlds of equal sizes.

    Example:
        >>> from jaxloc.sim import building_world
        >>> world = building_world(jax.random.key(0)).world
        >>> image = render_panorama(world, jnp.array([1.0, 2.0, 0.5]), height=24, width=96)
        >>> image.shape, bool(jnp.all((image >= 0) & (image <= 1)))          # RGB in [0, 1]
        ((24, 96, 3), True)
    """
    _check_world(world)
    pose = _check_poses(pose, batched=False)
    config = _check_camera(height, width, elevation_max_deg, elevation_min_deg, max_layers)
    return _render_one(world, pose, *config)[0]


def render_panoramas(
    world: PanoramaWorld,
    poses: Float[Array, "P 3"],
    height: int = DEFAULT_HEIGHT,
    width: int = DEFAULT_WIDTH,
    elevation_max_deg: float = DEFAULT_ELEVATION_MAX_DEG,
    elevation_min_deg: float = DEFAULT_ELEVATION_MIN_DEG,
    max_layers: int = DEFAULT_MAX_LAYERS,
    batch_size: int | None = None,
) -> Float[Array, "P H W 3"]:
    """Panoramas ``[P, height, width, 3]`` at ``poses`` ``[P, 3]``, in one jitted call.

    Equal to ``vmap(render_panorama)``; with ``batch_size`` the poses are rendered
    ``batch_size`` at a time (``lax.map``), which bounds memory to that many renders.
    """
    _check_world(world)
    poses = _check_poses(poses, batched=True)
    config = _check_camera(height, width, elevation_max_deg, elevation_min_deg, max_layers)
    if batch_size is not None:
        batch_size = static_number("batch_size", batch_size, low=1, integer=True)
    return _render_many(world, poses, *config, batch_size)


def panorama_labels(
    world: PanoramaWorld,
    pose: Float[Array, "3"],
    height: int = DEFAULT_HEIGHT,
    width: int = DEFAULT_WIDTH,
    elevation_max_deg: float = DEFAULT_ELEVATION_MAX_DEG,
    elevation_min_deg: float = DEFAULT_ELEVATION_MIN_DEG,
    max_layers: int = DEFAULT_MAX_LAYERS,
) -> PanoramaLabels:
    """Per pixel of :func:`render_panorama`: the segment seen and its distance.

    Useful as ground truth (which wall a pixel shows, the laser range of a wall column
    for the inverse-perspective wall texture of Olszewski, Siemiatkowska et al.).
    """
    _check_world(world)
    pose = _check_poses(pose, batched=False)
    config = _check_camera(height, width, elevation_max_deg, elevation_min_deg, max_layers)
    _, segment, distance = _render_one(world, pose, *config)
    return PanoramaLabels(segment, distance)
