"""Synthetic panoramic colour images of a 2-D world of vertical walls.

A :class:`PanoramaWorld` is a set of vertical wall segments standing on a flat ground
under a sky. :func:`render_panorama` draws what an omnidirectional camera at a pose sees,
already unwarped to a panorama, and :func:`render_panoramas` draws a whole map of
reference panoramas in one ``vmap``-ed call. Pure functions then change an image the way
the real world does between a map and a query (Blaer & Allen 2002; Schenderlein et al.
2007): lighting gain, colour cast and shadows (:func:`apply_lighting`,
:func:`random_lighting`), people occluding part of the view (:func:`occlude`) and camera
noise (:func:`add_noise`). Seeded NumPy builders make the worlds of the experiments: a
campus of coloured buildings in regions (:func:`building_world`), rooms with coloured
walls (:func:`room_world`) and a corridor with doors and posters (:func:`corridor_world`).

Conventions (shared with :mod:`jaxloc.vision.camera`):

- A panorama is ``[H, W, 3]`` float32 in ``[0, 1]``.
- Column ``j`` looks along the robot-frame bearing ``phi_j = 2 pi j / W``,
  counter-clockwise positive (to the left); column 0 is robot forward, column ``W / 4``
  the robot's left. The world bearing of column ``j`` is ``theta + phi_j``.
- Row 0 is the top. Rows sample elevation angles linearly at pixel centres,
  ``beta_i = e_max - (i + 0.5) (e_max + e_min) / H``, from ``+e_max`` at the top edge of
  the image to ``-e_min`` at the bottom edge (defaults 40 and 40 degrees).
- Turning the robot left by ``2 pi k / W`` moves the content ``k`` columns to the left:
  ``P'[:, j] = P[:, j + k]``, i.e. ``jnp.roll(P, -k, axis=1)``
  (as :func:`jaxloc.vision.rotate_panorama`).
- Poses are SE(2) ``(x, y, theta)``; lengths in metres; the camera centre is at
  ``world.camera_height`` above the ground.

Image formation, per column (ray ``p + t r``, ``r = (cos(theta + phi_j), sin(...))``):
every segment ``a + s e``, ``s in [0, 1]``, is intersected in closed form,

    t = cross(a - p, e) / cross(r, e),   s = cross(a - p, r) / cross(r, e),

(a hit needs ``t > 0`` and ``0 <= s <= 1``), and the ``max_layers`` nearest hits are kept.
The ray of row ``i`` is at height ``z = camera_height + t tan(beta_i)`` when it reaches a
hit at distance ``t``; the pixel shows the nearest hit whose wall spans that height,
``bottom <= z <= height``. A ray that passes over (or under) all of them shows the ground
if it points down (``beta < 0``: it meets the ground at ``camera_height / tan(-beta)``,
which is before any wall where ``z`` would be negative) and the sky otherwise. So a low
wall in front of a tall one hides only the tall one's lower part.

Colours:

- wall: ``colour * texture(u, v) * shade``, with ``u = s |e|`` the distance along the
  segment from its start ``(x0, y0)`` and ``v = z - bottom`` the height above the
  segment's bottom. Textures tile: ``texture_sizes[s] = (along, up)`` metres per tile.
  Texture images are stored like pictures: texture row 0 is the top of the tile, column 0
  is at ``u = 0``, so a texture reads left to right when seen from the right-hand side
  of the segment's direction (the outside of a counter-clockwise box). Nearest-texel
  look-up (no anti-aliasing).
  ``shade = ambient + (1 - ambient) max(0, n . l)``, with ``n`` the segment normal on the
  side the camera sees and ``l`` the unit ``sun_direction`` (towards the light).
- ground: ``ground_colour * texture(x / size, y / size)`` of the world point hit (texture
  column along world x, texture row 0 at the top of the tile in y).
- sky: ``horizon + (zenith - horizon) sin(beta)``. For indoor worlds the "sky" is the
  ceiling (give it a ceiling colour).
- haze: walls and ground are blended towards the horizon colour with weight
  ``1 - exp(-haze t)`` (``haze = 0`` turns it off); this is the distance shading.

Sizes: a render keeps ``[W, S]`` intersections and ``[H, W, max_layers]`` height tests
per pose; ``P`` poses under ``vmap`` keep ``P`` times that (``batch_size`` in
:func:`render_panoramas` bounds it, and on CPU ``batch_size`` about 100 is also about
twice as fast as one big ``vmap``, being kinder to the caches).

Example:
    >>> scene = building_world(jax.random.key(0))
    >>> poses = jnp.concatenate([sample_free_positions(jax.random.key(1), scene, 500),
    ...                          jnp.zeros((500, 1))], axis=1)
    >>> maps = render_panoramas(scene.world, poses, height=32, width=128)  # [500, 32, 128, 3]
    >>> query = random_lighting(jax.random.key(2), maps[0], strength=0.5)
    >>> query, mask = occlude(jax.random.key(3), query, fraction=0.3)
    >>> region_of(scene, poses[:, :2])                                      # [500] int32
"""

from __future__ import annotations

import colorsys
import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from jaxtyping import Array, ArrayLike, Bool, Float, Int, PRNGKeyArray

__all__ = [
    "PanoramaWorld",
    "PanoramaScene",
    "PanoramaLabels",
    "LightingCondition",
    "panorama_column_bearings",
    "panorama_elevations",
    "render_panorama",
    "render_panoramas",
    "panorama_labels",
    "apply_lighting",
    "shadow_mask",
    "sample_lighting",
    "random_lighting",
    "occlude",
    "add_noise",
    "building_world",
    "room_world",
    "corridor_world",
    "region_of",
    "free_space_mask",
    "sample_free_positions",
    "free_grid_positions",
]

_TWO_PI = 2.0 * math.pi
_PARALLEL_EPS = 1e-9
_MIN_DISTANCE = 1e-6

DEFAULT_HEIGHT = 32
DEFAULT_WIDTH = 128
DEFAULT_ELEVATION_MAX_DEG = 40.0
DEFAULT_ELEVATION_MIN_DEG = 40.0
DEFAULT_MAX_LAYERS = 8


# --------------------------------------------------------------------------- validation


def _is_traced(*values) -> bool:
    return any(isinstance(value, jax.core.Tracer) for value in values)


def _number(name: str, value, *, low=None, high=None, low_open=False, integer=False):
    """A static Python number checked against ``[low, high]`` (``(low, high]`` if open)."""
    if _is_traced(value):
        raise ValueError(f"{name} must be a static Python number, got a traced value")
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(number):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if integer:
        if number != int(number):
            raise ValueError(f"{name} must be an integer, got {value!r}")
        number = int(number)
    bad_low = low is not None and (number <= low if low_open else number < low)
    bad_high = high is not None and number > high
    if bad_low or bad_high:
        left = "(" if low_open else "["
        low_text = "-inf" if low is None else f"{low:g}"
        high_text = "inf" if high is None else f"{high:g}"
        raise ValueError(f"{name} must be in {left}{low_text}, {high_text}], got {value!r}")
    return number


def _static_or_traced(name: str, value, **bounds):
    """Check ``value`` when it is a static number; pass traced values through."""
    if _is_traced(value) or (hasattr(value, "shape") and np.ndim(value) != 0):
        return value
    return _number(name, value, **bounds)


def _array(name: str, value, shape: tuple, *, dtype=np.float32, minimum=None, positive=False):
    """A NumPy copy of ``value`` with the given shape (``None`` = any size), finite."""
    array = np.asarray(value, dtype=np.float64)
    if array.ndim != len(shape) or any(
        want is not None and got != want for got, want in zip(array.shape, shape, strict=True)
    ):
        wanted = "[" + ", ".join("?" if s is None else str(s) for s in shape) + "]"
        raise ValueError(f"PanoramaWorld {name} must have shape {wanted}, got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"PanoramaWorld {name} must be finite")
    if positive and np.any(array <= 0):
        raise ValueError(f"PanoramaWorld {name} must be positive, got min {array.min():g}")
    if minimum is not None and np.any(array < minimum):
        raise ValueError(f"PanoramaWorld {name} must be >= {minimum:g}, got min {array.min():g}")
    return array.astype(dtype)


def _check_world(world: PanoramaWorld) -> int:
    """Static shape checks of a world; returns the number of segments."""
    if not isinstance(world, PanoramaWorld):
        raise ValueError(f"world must be a PanoramaWorld, got {type(world).__name__}")
    segments = world.segments.shape
    if len(segments) != 2 or segments[1] != 4:
        raise ValueError(f"world.segments must have shape [S, 4], got {tuple(segments)}")
    count = segments[0]
    if count == 0:
        raise ValueError("world is empty: world.segments has no segments (S = 0)")
    for name, shape in (
        ("heights", (count,)),
        ("bottoms", (count,)),
        ("colours", (count, 3)),
        ("texture_ids", (count,)),
        ("texture_sizes", (count, 2)),
    ):
        got = tuple(getattr(world, name).shape)
        if got != shape:
            raise ValueError(f"world.{name} must have shape {list(shape)}, got {list(got)}")
    textures = world.textures.shape
    if len(textures) != 4 or textures[3] != 3 or min(textures[:3]) < 1:
        raise ValueError(f"world.textures must have shape [K, TH, TW, 3], got {tuple(textures)}")
    return count


def _check_camera(height, width, elevation_max_deg, elevation_min_deg, max_layers):
    height = _number("height", height, low=1, integer=True)
    width = _number("width", width, low=1, integer=True)
    top = _number("elevation_max_deg", elevation_max_deg, low=-90.0, high=90.0, low_open=True)
    bottom = _number("elevation_min_deg", elevation_min_deg, low=-90.0, high=90.0, low_open=True)
    if top >= 90.0 or bottom >= 90.0:
        raise ValueError(
            f"elevation_max_deg and elevation_min_deg must be below 90, got {top}, {bottom}"
        )
    if top + bottom <= 0.0:
        raise ValueError(
            "elevation_max_deg + elevation_min_deg (the vertical field of view) must be "
            f"positive, got {top} + {bottom}"
        )
    layers = _number("max_layers", max_layers, low=1, integer=True)
    return height, width, top, bottom, layers


def _check_poses(poses, batched: bool):
    poses = jnp.asarray(poses)
    expected = "[P, 3]" if batched else "[3]"
    if (batched and (poses.ndim != 2 or poses.shape[1] != 3)) or (
        not batched and poses.shape != (3,)
    ):
        what = "poses" if batched else "pose"
        hint = "" if batched else " (use render_panoramas for a batch)"
        raise ValueError(
            f"{what} must have shape {expected} (x, y, theta), got {tuple(poses.shape)}{hint}"
        )
    if not jnp.issubdtype(poses.dtype, jnp.floating):
        poses = poses.astype(jnp.float32)
    return poses


def _check_panorama(panorama, name: str = "panorama"):
    panorama = jnp.asarray(panorama)
    if panorama.ndim != 3 or panorama.shape[2] != 3 or min(panorama.shape[:2]) < 1:
        raise ValueError(f"{name} must have shape [H, W, 3], got {tuple(panorama.shape)}")
    if not jnp.issubdtype(panorama.dtype, jnp.floating):
        raise ValueError(f"{name} must be floating point in [0, 1], got dtype {panorama.dtype}")
    return panorama


# --------------------------------------------------------------------------- the world


@struct.dataclass
class PanoramaWorld:
    """Vertical wall segments on a flat ground under a sky; build with :meth:`create`.

    Every field is an array (a pytree leaf), so a world passes through ``jit``, worlds of
    equal sizes ``vmap``, and ``grad`` reaches the colours.

    Fields:
        segments: ``[S, 4]`` wall segments ``(x0, y0, x1, y1)`` in metres.
        heights: ``[S]`` height of each wall's top above the ground.
        bottoms: ``[S]`` height of each wall's bottom (0 for walls standing on the
            ground; a poster or a door header hangs above it).
        colours: ``[S, 3]`` base RGB colour in ``[0, 1]``.
        texture_ids: ``[S]`` int32 index into ``textures``.
        texture_sizes: ``[S, 2]`` metres per texture tile ``(along the wall, upwards)``.
        textures: ``[K, TH, TW, 3]`` texture atlas (multiplies the base colour; 1 = plain).
        ground_colour: ``[3]``; ground_texture_id: ``[]`` int32 into ``textures``;
        ground_texture_size: ``[]`` metres per ground tile.
        sky_horizon, sky_zenith: ``[3]`` sky colours at elevation 0 and 90 degrees.
        camera_height: ``[]`` height of the camera centre above the ground.
        haze: ``[]`` per metre; blend towards ``sky_horizon`` with ``1 - exp(-haze t)``.
        sun_direction: ``[2]`` unit vector towards the light in the world frame.
        ambient: ``[]`` in ``[0, 1]``; 1 means walls are not shaded by the sun.
    """

    segments: Float[Array, "S 4"]
    heights: Float[Array, " S"]
    bottoms: Float[Array, " S"]
    colours: Float[Array, "S 3"]
    texture_ids: Int[Array, " S"]
    texture_sizes: Float[Array, "S 2"]
    textures: Float[Array, "K TH TW 3"]
    ground_colour: Float[Array, "3"]
    ground_texture_id: Int[Array, ""]
    ground_texture_size: Float[Array, ""]
    sky_horizon: Float[Array, "3"]
    sky_zenith: Float[Array, "3"]
    camera_height: Float[Array, ""]
    haze: Float[Array, ""]
    sun_direction: Float[Array, "2"]
    ambient: Float[Array, ""]

    @classmethod
    def create(
        cls,
        segments: ArrayLike,
        heights: ArrayLike,
        colours: ArrayLike,
        *,
        bottoms: ArrayLike | None = None,
        texture_ids: ArrayLike | None = None,
        texture_sizes: ArrayLike | float = 1.0,
        textures: ArrayLike | None = None,
        ground_colour: ArrayLike = (0.45, 0.45, 0.42),
        ground_texture_id: int = 0,
        ground_texture_size: float = 1.0,
        sky_horizon: ArrayLike = (0.80, 0.85, 0.92),
        sky_zenith: ArrayLike = (0.40, 0.58, 0.88),
        camera_height: float = 1.0,
        haze: float = 0.0,
        sun_direction: ArrayLike = (1.0, 0.0),
        ambient: float = 1.0,
    ) -> PanoramaWorld:
        """Check readable values and store them as float32 / int32 arrays.

        ``heights`` may be a scalar (every wall that high); ``texture_sizes`` a scalar or
        ``[S]`` (square tiles) or ``[S, 2]``; without ``textures`` the atlas is one plain
        (all ones) texture. Raises ``ValueError`` naming the bad field.
        """
        segments = np.asarray(segments, dtype=np.float64)
        if segments.ndim == 2 and segments.shape[0] == 0:
            raise ValueError("PanoramaWorld segments is empty: a world needs at least 1 wall")
        segments = _array("segments", segments, (None, 4))
        count = segments.shape[0]
        lengths = np.hypot(segments[:, 2] - segments[:, 0], segments[:, 3] - segments[:, 1])
        if np.any(lengths <= 1e-6):
            bad = int(np.argmax(lengths <= 1e-6))
            raise ValueError(f"PanoramaWorld segments[{bad}] has zero length: {segments[bad]}")
        heights = np.broadcast_to(np.asarray(heights, dtype=np.float64), (count,))
        heights = _array("heights", heights, (count,), positive=True)
        bottoms = np.zeros(count) if bottoms is None else bottoms
        bottoms = np.broadcast_to(np.asarray(bottoms, dtype=np.float64), (count,))
        bottoms = _array("bottoms", bottoms, (count,), minimum=0.0)
        if np.any(bottoms >= heights):
            bad = int(np.argmax(bottoms >= heights))
            raise ValueError(
                f"PanoramaWorld bottoms[{bad}] = {bottoms[bad]:g} must be below "
                f"heights[{bad}] = {heights[bad]:g}"
            )
        colours = _array("colours", colours, (count, 3), minimum=0.0)
        if textures is None:
            textures = np.ones((1, 1, 1, 3))
        textures = _array("textures", textures, (None, None, None, 3), minimum=0.0)
        if min(textures.shape[:3]) < 1:
            raise ValueError(f"PanoramaWorld textures must be non-empty, got {textures.shape}")
        num_textures = textures.shape[0]
        texture_ids = np.zeros(count) if texture_ids is None else np.asarray(texture_ids)
        texture_ids = _array("texture_ids", texture_ids, (count,), dtype=np.float64)
        if np.any(texture_ids != np.round(texture_ids)):
            raise ValueError("PanoramaWorld texture_ids must be integers")
        texture_ids = texture_ids.astype(np.int64)
        if np.any(texture_ids < 0) or np.any(texture_ids >= num_textures):
            raise ValueError(
                f"PanoramaWorld texture_ids must be in [0, {num_textures}), got "
                f"[{texture_ids.min()}, {texture_ids.max()}]"
            )
        sizes = np.asarray(texture_sizes, dtype=np.float64)
        if sizes.ndim == 1 and sizes.shape == (count,):
            sizes = sizes[:, None]
        try:
            sizes = np.broadcast_to(sizes, (count, 2))
        except ValueError:
            raise ValueError(
                f"PanoramaWorld texture_sizes must be a scalar, [S] or [S, 2] with S = {count}, "
                f"got shape {sizes.shape}"
            ) from None
        sizes = _array("texture_sizes", sizes, (count, 2), positive=True)
        ground_id = _number("PanoramaWorld ground_texture_id", ground_texture_id, integer=True)
        if not 0 <= ground_id < num_textures:
            raise ValueError(
                f"PanoramaWorld ground_texture_id must be in [0, {num_textures}), got {ground_id}"
            )
        sun = _array("sun_direction", sun_direction, (2,))
        if np.hypot(*sun) <= 1e-9:
            raise ValueError("PanoramaWorld sun_direction must be a non-zero vector")
        sun = sun / np.hypot(*sun)

        def scalar(name, value, **bounds):
            return jnp.asarray(_number(f"PanoramaWorld {name}", value, **bounds), jnp.float32)

        return cls(
            segments=jnp.asarray(segments),
            heights=jnp.asarray(heights),
            bottoms=jnp.asarray(bottoms),
            colours=jnp.asarray(colours),
            texture_ids=jnp.asarray(texture_ids, dtype=jnp.int32),
            texture_sizes=jnp.asarray(sizes),
            textures=jnp.asarray(np.clip(textures, 0.0, None)),
            ground_colour=jnp.asarray(_array("ground_colour", ground_colour, (3,), minimum=0.0)),
            ground_texture_id=jnp.asarray(ground_id, dtype=jnp.int32),
            ground_texture_size=scalar(
                "ground_texture_size", ground_texture_size, low=0.0, low_open=True
            ),
            sky_horizon=jnp.asarray(_array("sky_horizon", sky_horizon, (3,), minimum=0.0)),
            sky_zenith=jnp.asarray(_array("sky_zenith", sky_zenith, (3,), minimum=0.0)),
            camera_height=scalar("camera_height", camera_height, low=0.0, low_open=True),
            haze=scalar("haze", haze, low=0.0),
            sun_direction=jnp.asarray(sun, dtype=jnp.float32),
            ambient=scalar("ambient", ambient, low=0.0, high=1.0),
        )

    @property
    def num_segments(self) -> int:
        return self.segments.shape[0]


class PanoramaScene(NamedTuple):
    """A world with its regions (for labelling places) and its solid obstacles.

    Fields:
        world: the :class:`PanoramaWorld` to render.
        region_boxes: ``[R, 4]`` axis-aligned boxes ``(xmin, ymin, xmax, ymax)``, one per
            region (a block of the campus, a room, the corridor); region ``r`` is box ``r``.
        region_centres: ``[R, 2]`` box centres.
        obstacles: ``[B, 4]`` solid boxes (buildings, furniture) where the robot cannot be.
    """

    world: PanoramaWorld
    region_boxes: Float[Array, "R 4"]
    region_centres: Float[Array, "R 2"]
    obstacles: Float[Array, "B 4"]


class PanoramaLabels(NamedTuple):
    """What each pixel of a panorama shows: ``segment`` ``[H, W]`` int32 is the segment
    index, ``-1`` for sky and ``-2`` for ground; ``distance`` ``[H, W]`` is the horizontal
    distance in metres to the wall or ground point seen (``inf`` for sky)."""

    segment: Int[Array, "H W"]
    distance: Float[Array, "H W"]


# --------------------------------------------------------------------------- rendering


def panorama_column_bearings(width: int) -> Float[Array, "W"]:
    """Robot-frame bearing of each column, ``phi_j = 2 pi j / W`` (radians, CCW), ``[W]``."""
    width = _number("width", width, low=1, integer=True)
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
        >>> image = render_panorama(world, jnp.array([1.0, 2.0, 0.5]), height=24, width=96)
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
        batch_size = _number("batch_size", batch_size, low=1, integer=True)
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
    for the inverse-perspective wall texture of ALGORITHMS.md section 4).
    """
    _check_world(world)
    pose = _check_poses(pose, batched=False)
    config = _check_camera(height, width, elevation_max_deg, elevation_min_deg, max_layers)
    _, segment, distance = _render_one(world, pose, *config)
    return PanoramaLabels(segment, distance)


# --------------------------------------------------------------------------- image changes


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
    height = _number("height", height, low=1, integer=True)
    width = _number("width", width, low=1, integer=True)
    num_shadows = _number("num_shadows", num_shadows, low=0, integer=True)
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
    if not _is_traced(cast) and bool(jnp.any(cast < 0)):
        raise ValueError(f"cast must be non-negative, got {np.asarray(cast)}")
    num_shadows = _number("num_shadows", num_shadows, low=0, integer=True)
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
    strip_width = _number("strip_width", strip_width, low=1, high=width, integer=True)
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


# --------------------------------------------------------------------------- regions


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
    clearance = _number("clearance", clearance, low=0.0)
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
    num = _number("num", num, low=0, integer=True)
    boxes = np.asarray(scene.region_boxes, dtype=np.float64)
    if region is not None:
        region = _number("region", region, low=0, high=boxes.shape[0] - 1, integer=True)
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
    spacing = _number("spacing", spacing, low=0.0, low_open=True)
    boxes = np.asarray(scene.region_boxes, dtype=np.float64)
    low, high = boxes[:, :2].min(axis=0), boxes[:, 2:].max(axis=0)
    xs = np.arange(low[0] + 0.5 * spacing, high[0], spacing)
    ys = np.arange(low[1] + 0.5 * spacing, high[1], spacing)
    points = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
    keep = np.asarray(free_space_mask(scene, points, clearance))
    return jnp.asarray(points[keep], jnp.float32)


# --------------------------------------------------------------------------- textures


def _plain(size: int) -> np.ndarray:
    return np.ones((size, size, 3))


def _speckle(rng: np.random.Generator, size: int, depth: float) -> np.ndarray:
    """Fine random texture (stucco, asphalt): values in ``[1 - depth, 1]``, grey."""
    return np.repeat(1.0 - depth * rng.uniform(size=(size, size, 1)), 3, axis=2)


def _window_bay(rng: np.random.Generator, size: int) -> np.ndarray:
    """One facade bay: plain wall around a dark, bluish window (tile = bay x storey)."""
    tile = _speckle(rng, size, 0.08)
    width = rng.uniform(0.35, 0.6)
    top, bottom = rng.uniform(0.15, 0.3), rng.uniform(0.65, 0.8)
    c0, c1 = int(size * (0.5 - width / 2)), int(math.ceil(size * (0.5 + width / 2)))
    r0, r1 = int(size * top), int(math.ceil(size * bottom))
    glass = np.array([0.35, 0.42, 0.55]) * rng.uniform(0.7, 1.2)
    tile[r0:r1, c0:c1] = glass
    tile[r0:r1, (c0 + c1) // 2] = 0.9  # mullion
    return tile


def _wallpaper(rng: np.random.Generator, size: int) -> np.ndarray:
    """Vertical stripes of two tones."""
    period = int(rng.integers(3, 8))
    stripes = (np.arange(size) // period) % 2
    tone = 1.0 - rng.uniform(0.1, 0.3) * stripes
    return np.broadcast_to(tone[None, :, None], (size, size, 3)).copy()


def _floor_tiles(size: int) -> np.ndarray:
    tile = np.full((size, size, 3), 0.95)
    tile[0, :] = tile[:, 0] = 0.6
    return tile


def _door(size: int) -> np.ndarray:
    """A panelled door (the tile is the whole door): frame, two panels, a handle."""
    rows, cols = np.mgrid[0:size, 0:size] / size
    tone = 0.95 - 0.05 * np.sin(40 * cols + 3 * np.sin(8 * rows))  # wood grain
    frame = (cols < 0.08) | (cols > 0.92) | (rows < 0.05)
    panel = (cols > 0.2) & (cols < 0.8) & (((rows > 0.12) & (rows < 0.45)) | (rows > 0.55))
    panel &= rows < 0.92
    tone = np.where(frame, 0.55, np.where(panel, 0.8, tone))
    handle = (np.abs(cols - 0.82) < 0.05) & (np.abs(rows - 0.5) < 0.03)
    tone = np.where(handle, 0.25, tone)
    return np.repeat(tone[..., None], 3, axis=2)


def _poster(rng: np.random.Generator, size: int) -> np.ndarray:
    """A poster: light paper, a few coloured blocks and lines of 'text'."""
    tile = np.ones((size, size, 3)) * rng.uniform(0.85, 1.0, size=3)
    for _ in range(int(rng.integers(2, 5))):
        r0, c0 = rng.integers(0, size - 4, size=2)
        r1, c1 = r0 + rng.integers(3, size // 2), c0 + rng.integers(3, size // 2)
        tile[r0:r1, c0:c1] = rng.uniform(0.05, 0.95, size=3)
    text = np.arange(size) % 4 == 0
    tile[(np.arange(size) > int(0.75 * size)) & text, size // 8 : 7 * size // 8] = 0.2
    return tile


def _soften(textures: np.ndarray, contrast: float) -> np.ndarray:
    """Blend textures towards plain: ``1 - contrast (1 - t)``."""
    return 1.0 - contrast * (1.0 - textures)


# --------------------------------------------------------------------------- world builders


class _Walls:
    """Collects segments for a builder."""

    def __init__(self):
        self.rows: list[list[float]] = []

    def add(self, x0, y0, x1, y1, height, colour, texture=0, size=(1.0, 1.0), bottom=0.0):
        self.rows.append([x0, y0, x1, y1, height, bottom, *colour, texture, *size])

    def box(self, x0, y0, x1, y1, height, colour, texture=0, size=(1.0, 1.0)):
        """Four faces of an axis-aligned box, counter-clockwise."""
        corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
        for (ax, ay), (bx, by) in zip(corners, corners[1:] + corners[:1], strict=True):
            self.add(ax, ay, bx, by, height, colour, texture, size)

    def world(self, textures, **kwargs) -> PanoramaWorld:
        rows = np.asarray(self.rows, dtype=np.float64)
        return PanoramaWorld.create(
            segments=rows[:, 0:4],
            heights=rows[:, 4],
            bottoms=rows[:, 5],
            colours=np.clip(rows[:, 6:9], 0.0, 1.0),
            texture_ids=rows[:, 9].astype(np.int64),
            texture_sizes=rows[:, 10:12],
            textures=np.clip(np.stack(textures), 0.0, 1.0),
            **kwargs,
        )


def _hsv(hue, saturation, value) -> tuple[float, float, float]:
    return colorsys.hsv_to_rgb(float(hue) % 1.0, float(saturation), float(value))


def _range_pair(name: str, value, low: float = 0.0) -> tuple[float, float]:
    try:
        a, b = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a (min, max) pair, got {value!r}") from None
    if not (math.isfinite(a) and math.isfinite(b)) or a <= low or b < a:
        raise ValueError(f"{name} must be (min, max) with {low:g} < min <= max, got {value!r}")
    return a, b


def _scene(world, boxes, obstacles) -> PanoramaScene:
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    centres = 0.5 * (boxes[:, :2] + boxes[:, 2:])
    return PanoramaScene(
        world=world,
        region_boxes=jnp.asarray(boxes, jnp.float32),
        region_centres=jnp.asarray(centres, jnp.float32),
        obstacles=jnp.asarray(np.asarray(obstacles, np.float64).reshape(-1, 4), jnp.float32),
    )


def building_world(
    key: PRNGKeyArray,
    num_regions: int = 8,
    regions_per_row: int = 4,
    region_size: float = 30.0,
    buildings_per_region: int = 3,
    building_size: tuple[float, float] = (5.0, 10.0),
    building_height: tuple[float, float] = (6.0, 20.0),
    min_gap: float = 4.0,
    camera_height: float = 1.0,
    texture_resolution: int = 16,
) -> PanoramaScene:
    """An outdoor campus: regions on a grid, each with a few coloured buildings.

    Region ``r`` is the square cell ``(r % regions_per_row, r // regions_per_row)`` of side
    ``region_size``. Each region has a hue of its own (hues spread evenly around the colour
    circle, shuffled); its buildings take colours near that hue (hue +- 0.04, saturation
    0.3-0.75, value 0.5-0.9), so regions differ in colour but overlap, and buildings of
    neighbouring regions are in view. A building is an axis-aligned box (4 segments) of
    side ``building_size``, height ``building_height``, with a facade of window bays
    (2.5-4 m wide, 3-3.5 m storeys) or plain stucco, at least ``min_gap`` from the other
    buildings and ``min_gap / 2`` from its region's edges (streets between regions).
    Buildings that do not fit after 200 tries are dropped. Grass-grey ground, blue sky,
    a sun at a random bearing (ambient 0.55) and a light haze. NumPy, outside ``jit``.

    Returns:
        :class:`PanoramaScene` with the region cells as ``region_boxes`` and the
        buildings as ``obstacles``.
    """
    num_regions = _number("num_regions", num_regions, low=1, integer=True)
    per_row = _number("regions_per_row", regions_per_row, low=1, integer=True)
    region_size = _number("region_size", region_size, low=0.0, low_open=True)
    per_region = _number("buildings_per_region", buildings_per_region, low=1, integer=True)
    size_low, size_high = _range_pair("building_size", building_size)
    height_low, height_high = _range_pair("building_height", building_height)
    min_gap = _number("min_gap", min_gap, low=0.0)
    resolution = _number("texture_resolution", texture_resolution, low=4, integer=True)
    if size_high + min_gap > region_size:
        raise ValueError(
            f"building_size max {size_high} + min_gap {min_gap} must fit in region_size "
            f"{region_size}"
        )
    rng = _numpy_rng(key)
    num_facades = 4
    textures = [_plain(resolution), _speckle(rng, resolution, 0.15)]
    textures += [_window_bay(rng, resolution) for _ in range(num_facades)]
    hues = rng.permutation((rng.uniform() + np.arange(num_regions) / num_regions) % 1.0)

    walls, boxes, obstacles = _Walls(), [], []
    for region in range(num_regions):
        x0 = (region % per_row) * region_size
        y0 = (region // per_row) * region_size
        boxes.append([x0, y0, x0 + region_size, y0 + region_size])
        placed: list[list[float]] = []
        for _ in range(per_region):
            for _ in range(200):
                width, depth = rng.uniform(size_low, size_high, size=2)
                margin = 0.5 * min_gap
                bx = rng.uniform(x0 + margin, x0 + region_size - margin - width)
                by = rng.uniform(y0 + margin, y0 + region_size - margin - depth)
                candidate = [bx, by, bx + width, by + depth]
                clear = all(
                    candidate[0] >= other[2] + min_gap
                    or candidate[2] <= other[0] - min_gap
                    or candidate[1] >= other[3] + min_gap
                    or candidate[3] <= other[1] - min_gap
                    for other in placed
                )
                if clear:
                    placed.append(candidate)
                    break
        for building in placed:
            colour = _hsv(
                hues[region] + rng.normal(0.0, 0.04), rng.uniform(0.3, 0.75), rng.uniform(0.5, 0.9)
            )
            if rng.uniform() < 0.75:
                texture = 2 + int(rng.integers(num_facades))
                tile = (rng.uniform(2.5, 4.0), rng.uniform(3.0, 3.5))
            else:
                texture, tile = 1, (1.5, 1.5)
            walls.box(*building, rng.uniform(height_low, height_high), colour, texture, tile)
            obstacles.append(building)
    textures.append(_speckle(rng, resolution, 0.25))  # ground
    sun = rng.uniform(0.0, _TWO_PI)
    world = walls.world(
        textures,
        ground_colour=(0.42, 0.47, 0.38),
        ground_texture_id=len(textures) - 1,
        ground_texture_size=2.0,
        sky_horizon=(0.80, 0.85, 0.92),
        sky_zenith=(0.38, 0.56, 0.86),
        camera_height=camera_height,
        haze=0.004,
        sun_direction=(math.cos(sun), math.sin(sun)),
        ambient=0.55,
    )
    return _scene(world, boxes, obstacles)


def room_world(
    key: PRNGKeyArray,
    num_rooms: int = 12,
    rooms_per_row: int = 4,
    room_size: tuple[float, float] = (5.0, 4.0),
    wall_height: float = 2.6,
    door_width: float = 0.9,
    door_height: float = 2.1,
    extra_door_probability: float = 0.3,
    furniture_per_room: int = 2,
    pictures_per_room: int = 1,
    wall_thickness: float = 0.1,
    camera_height: float = 1.0,
    texture_resolution: int = 16,
    num_hues: int | None = None,
    uniform_decor: bool = False,
) -> PanoramaScene:
    """An indoor floor: rooms on a grid joined by doors; each room its own colours.

    Room ``r`` fills the cell ``(r % rooms_per_row, r // rooms_per_row)`` of size
    ``room_size = (x, y)``; its four walls stand ``wall_thickness / 2`` inside the cell, so
    the two faces of a wall between rooms are separate segments in the two rooms' colours.
    Doors (``door_width`` wide, a header above ``door_height``, jambs across the wall
    thickness) join the rooms along a random spanning tree (every room reachable), plus
    every other neighbouring pair with probability ``extra_door_probability``. Each room
    has a hue of its own (hues spread around the colour circle, shuffled), or, with
    ``num_hues = k``, one of ``k`` shared hues (a building painted from a small palette:
    rooms then differ by furniture, pictures, wallpaper and shape of view, not by colour
    alone); its walls vary around it, some with striped wallpaper.
    ``furniture_per_room`` (at most 4) boxes stand in distinct corners (0.4-0.9 m wide,
    0.5-1.2 m high) and ``pictures_per_room`` framed pictures hang on walls. The "sky"
    is a white ceiling, the ground a tiled floor, a mild directional light (ambient 0.8)
    shades the walls. NumPy, outside ``jit``.

    ``uniform_decor=True`` (needs ``num_hues``) decorates every room of one hue alike, as
    an office floor fitted out in one go: one wall shade and wallpaper for all four walls,
    one furniture colour and one picture per hue. Rooms of a hue then differ only by
    their layout (doors, which corners hold furniture, where the picture hangs), the
    look-alike rooms that make indoor colour-histogram localization fail.

    Returns:
        :class:`PanoramaScene` with each room's interior as its region (regions = rooms)
        and the furniture as ``obstacles``.
    """
    num_rooms = _number("num_rooms", num_rooms, low=1, integer=True)
    per_row = _number("rooms_per_row", rooms_per_row, low=1, integer=True)
    try:
        room_x, room_y = (float(v) for v in room_size)
    except (TypeError, ValueError):
        raise ValueError(f"room_size must be an (x, y) pair, got {room_size!r}") from None
    if not (room_x > 0 and room_y > 0 and math.isfinite(room_x + room_y)):
        raise ValueError(f"room_size must be two positive lengths, got {room_size!r}")
    wall_height = _number("wall_height", wall_height, low=0.0, low_open=True)
    door_width = _number("door_width", door_width, low=0.0, low_open=True)
    door_height = _number("door_height", door_height, low=0.0, high=wall_height, low_open=True)
    extra = _number("extra_door_probability", extra_door_probability, low=0.0, high=1.0)
    furniture = _number("furniture_per_room", furniture_per_room, low=0, high=4, integer=True)
    pictures = _number("pictures_per_room", pictures_per_room, low=0, integer=True)
    thickness = _number("wall_thickness", wall_thickness, low=0.0, low_open=True)
    resolution = _number("texture_resolution", texture_resolution, low=4, integer=True)
    if num_hues is not None:
        num_hues = _number("num_hues", num_hues, low=1, integer=True)
    if uniform_decor and num_hues is None:
        raise ValueError("uniform_decor=True needs num_hues (the decor is shared per hue)")
    max_box = 0.9
    corner = 0.2 + max_box + 0.5 * door_width  # door centres stay clear of the furniture
    if min(room_x, room_y) - thickness < 2 * corner:
        raise ValueError(
            f"room_size {tuple(room_size)} is too small for doors of width {door_width} "
            f"beside furniture: each side must be at least {2 * corner + thickness:.2f} m"
        )
    rng = _numpy_rng(key)
    textures = [_plain(resolution), _floor_tiles(resolution)]
    textures += [_wallpaper(rng, resolution) for _ in range(3)]
    textures += [_poster(rng, resolution) for _ in range(4)]
    first_paper, first_picture = 2, 5

    cells = [((r % per_row) * room_x, (r // per_row) * room_y) for r in range(num_rooms)]
    # Neighbouring pairs (a, b, horizontal): b right of a (horizontal) or above a.
    pairs = [
        (r, r + 1, True)
        for r in range(num_rooms)
        if r % per_row < per_row - 1 and r + 1 < num_rooms
    ]
    pairs += [(r, r + per_row, False) for r in range(num_rooms) if r + per_row < num_rooms]
    parent = list(range(num_rooms))

    def root(r):
        while parent[r] != r:
            parent[r] = parent[parent[r]]
            r = parent[r]
        return r

    doors = []  # (room a, room b, horizontal, centre along the shared wall)
    for index in rng.permutation(len(pairs)):
        a, b, horizontal = pairs[index]
        joins = root(a) != root(b)
        if joins or rng.uniform() < extra:
            parent[root(a)] = root(b)
            side = room_y if horizontal else room_x
            doors.append((a, b, horizontal, rng.uniform(corner, side - corner)))

    # Door gaps per room side: side 0 = y low, 1 = x high, 2 = y high, 3 = x low.
    gaps: dict[tuple[int, int], list[float]] = {}
    jambs = []
    for a, b, horizontal, centre in doors:
        gaps.setdefault((a, 1 if horizontal else 2), []).append(centre)
        gaps.setdefault((b, 3 if horizontal else 0), []).append(centre)
        jambs.append((b, centre, horizontal))

    hues = rng.permutation((rng.uniform() + np.arange(num_rooms) / num_rooms) % 1.0)
    if num_hues is not None:
        # Drawn after the default hues, so the rest of the world is the same.
        palette = (rng.uniform() + np.arange(num_hues) / num_hues) % 1.0
        design = rng.permutation(np.arange(num_rooms) % num_hues)
        hues = palette[design]
    if uniform_decor:
        decor = {
            "saturation": rng.uniform(0.2, 0.6, num_hues),
            "value": rng.uniform(0.6, 0.95, num_hues),
            "texture": np.where(
                rng.uniform(size=num_hues) < 0.3, first_paper + rng.integers(3, size=num_hues), 0
            ),
            "furniture": [
                _hsv(rng.uniform(0.05, 0.12), rng.uniform(0.2, 0.6), rng.uniform(0.25, 0.7))
                for _ in range(num_hues)
            ],
            "picture": first_picture + rng.integers(4, size=num_hues),
            "picture_colour": [
                _hsv(rng.uniform(), rng.uniform(0.0, 0.4), rng.uniform(0.8, 1.0))
                for _ in range(num_hues)
            ],
        }
    walls, boxes, obstacles = _Walls(), [], []
    half = 0.5 * thickness
    half_door = 0.5 * door_width
    frame_colour = (0.45, 0.33, 0.22)
    for room, (cx, cy) in enumerate(cells):
        x0, y0, x1, y1 = cx + half, cy + half, cx + room_x - half, cy + room_y - half
        boxes.append([x0, y0, x1, y1])
        corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
        for side in range(4):
            (ax, ay), (bx, by) = corners[side], corners[(side + 1) % 4]
            colour = _hsv(
                hues[room] + rng.normal(0.0, 0.03), rng.uniform(0.2, 0.6), rng.uniform(0.6, 0.95)
            )
            paper = rng.uniform() < 0.3
            texture = first_paper + int(rng.integers(3)) if paper else 0
            if uniform_decor:
                d = design[room]
                colour = _hsv(hues[room], decor["saturation"][d], decor["value"][d])
                texture = int(decor["texture"][d])
            tile = (0.5, wall_height)
            side_length = math.hypot(bx - ax, by - ay)
            # Door centres are measured from the cell's low corner; convert to this side's
            # direction (sides 2 and 3 run from high to low).
            cuts = []
            for centre in gaps.get((room, side), []):
                along = centre - half if side in (0, 1) else side_length - (centre - half)
                cuts.append((along - half_door, along + half_door))
            cuts.sort()
            position = 0.0
            ux, uy = (bx - ax) / side_length, (by - ay) / side_length
            for low, high in [*cuts, (side_length, side_length)]:
                if low > position + 1e-6:
                    walls.add(
                        ax + ux * position, ay + uy * position, ax + ux * low, ay + uy * low,
                        wall_height, colour, texture, tile,
                    )  # fmt: skip
                if high < side_length:
                    walls.add(
                        ax + ux * low, ay + uy * low, ax + ux * high, ay + uy * high,
                        wall_height, colour, texture, tile, bottom=door_height,
                    )  # fmt: skip
                position = high

        # Furniture in distinct corners.
        for corner_index in rng.permutation(4)[:furniture]:
            width, depth = rng.uniform(0.4, max_box, size=2)
            fx = x0 + 0.05 if corner_index in (0, 3) else x1 - 0.05 - width
            fy = y0 + 0.05 if corner_index in (0, 1) else y1 - 0.05 - depth
            colour = _hsv(rng.uniform(0.05, 0.12), rng.uniform(0.2, 0.6), rng.uniform(0.25, 0.7))
            if uniform_decor:
                colour = decor["furniture"][design[room]]
            walls.box(fx, fy, fx + width, fy + depth, rng.uniform(0.5, 1.2), colour)
            obstacles.append([fx, fy, fx + width, fy + depth])

        # Pictures, hung 2 cm in front of a wall, away from the corners (and so the doors'
        # centres' margin keeps most of them off doors; a picture over a door is harmless).
        for _ in range(pictures):
            side = int(rng.integers(4))
            (ax, ay), (bx, by) = corners[side], corners[(side + 1) % 4]
            side_length = math.hypot(bx - ax, by - ay)
            ux, uy = (bx - ax) / side_length, (by - ay) / side_length
            nx, ny = -uy, ux  # inward normal of a counter-clockwise room
            width = rng.uniform(0.5, 1.0)
            start = rng.uniform(0.3, side_length - 0.3 - width)
            bottom = rng.uniform(1.1, 1.4)
            px, py = ax + ux * start + 0.02 * nx, ay + uy * start + 0.02 * ny
            picture = first_picture + int(rng.integers(4))
            colour = _hsv(rng.uniform(), rng.uniform(0.0, 0.4), rng.uniform(0.8, 1.0))
            if uniform_decor:
                picture = int(decor["picture"][design[room]])
                colour = decor["picture_colour"][design[room]]
            top = bottom + rng.uniform(0.4, 0.8)
            walls.add(
                px, py, px + ux * width, py + uy * width, top,
                colour, picture, (width, top - bottom), bottom=bottom,
            )  # fmt: skip

    for b, centre, horizontal in jambs:
        cx, cy = cells[b]
        for edge in (centre - half_door, centre + half_door):
            if horizontal:  # wall at x = cx between rooms a (left) and b (right)
                walls.add(cx - half, cy + edge, cx + half, cy + edge, wall_height, frame_colour)
            else:
                walls.add(cx + edge, cy - half, cx + edge, cy + half, wall_height, frame_colour)
    light = rng.uniform(0.0, _TWO_PI)
    world = walls.world(
        textures,
        ground_colour=(0.55, 0.50, 0.44),
        ground_texture_id=1,
        ground_texture_size=0.5,
        sky_horizon=(0.86, 0.86, 0.84),
        sky_zenith=(0.95, 0.95, 0.93),
        camera_height=camera_height,
        haze=0.0,
        sun_direction=(math.cos(light), math.sin(light)),
        ambient=0.8,
    )
    return _scene(world, boxes, obstacles)


def corridor_world(
    key: PRNGKeyArray,
    length: float = 30.0,
    width: float = 2.0,
    wall_height: float = 2.6,
    contrast: float = 1.0,
    door_probability: float = 0.35,
    poster_probability: float = 0.35,
    plain_length: tuple[float, float] = (0.5, 2.5),
    camera_height: float = 1.0,
    texture_resolution: int = 32,
) -> PanoramaScene:
    """A straight corridor along x, ``[0, length] x [0, width]``, with textured walls.

    Along each long wall, plain stretches (``plain_length`` metres, uniform) alternate with
    a feature: a panelled door (0.9 m wide, 2.1 m high, probability
    ``door_probability``), a poster (0.5-1.0 m wide, 0.5-0.9 m high, bottom at 1.0-1.4 m,
    ``poster_probability``) or another plain stretch. Features are segments 1 cm in front
    of the wall, one texture tile each. ``contrast in [0, 1]`` scales how much features
    stand out: texture ``1 - contrast (1 - t)`` and colour ``wall + contrast (c - wall)``;
    ``contrast = 0`` is the textureless corridor (uniform walls, where along-wall
    matching must fail). End walls close the corridor. NumPy, outside ``jit``.

    Returns:
        :class:`PanoramaScene` with one region (the corridor) and no obstacles.
    """
    length = _number("length", length, low=0.0, low_open=True)
    width = _number("width", width, low=0.0, low_open=True)
    wall_height = _number("wall_height", wall_height, low=2.2)
    contrast = _number("contrast", contrast, low=0.0, high=1.0)
    door_probability = _number("door_probability", door_probability, low=0.0, high=1.0)
    poster_probability = _number("poster_probability", poster_probability, low=0.0, high=1.0)
    if door_probability + poster_probability > 1.0:
        raise ValueError(
            "door_probability + poster_probability must be at most 1, got "
            f"{door_probability} + {poster_probability}"
        )
    plain_low, plain_high = _range_pair("plain_length", plain_length)
    resolution = _number("texture_resolution", texture_resolution, low=4, integer=True)
    rng = _numpy_rng(key)
    num_posters = 4
    textures = [_plain(resolution), _door(resolution)]
    textures += [_poster(rng, resolution) for _ in range(num_posters)]
    textures = [textures[0]] + [_soften(t, contrast) for t in textures[1:]]
    textures.append(_floor_tiles(resolution))

    wall = np.array([0.85, 0.83, 0.78])

    def feature_colour(colour):
        return tuple(wall + contrast * (np.asarray(colour) - wall))

    walls = _Walls()
    walls.add(0.0, 0.0, length, 0.0, wall_height, tuple(wall))
    walls.add(length, width, 0.0, width, wall_height, tuple(wall))
    walls.add(length, 0.0, length, width, wall_height, tuple(wall * 0.92))
    walls.add(0.0, width, 0.0, 0.0, wall_height, tuple(wall * 0.92))
    for y, inward in ((0.0, 0.01), (width, -0.01)):
        position = rng.uniform(0.0, plain_high)
        while position < length:
            position += rng.uniform(plain_low, plain_high)
            choice = rng.uniform()
            if choice < door_probability:
                size, bottom, top = 0.9, 0.0, 2.1
                colour = _hsv(0.08, rng.uniform(0.4, 0.6), rng.uniform(0.35, 0.6))
                texture = 1
            elif choice < door_probability + poster_probability:
                size, bottom = rng.uniform(0.5, 1.0), rng.uniform(1.0, 1.4)
                top = bottom + rng.uniform(0.5, 0.9)
                colour = _hsv(rng.uniform(), rng.uniform(0.3, 0.9), rng.uniform(0.6, 1.0))
                texture = 2 + int(rng.integers(num_posters))
            else:
                continue
            if position + size > length - 0.2:
                break
            # Segments run so that u grows with x on both walls.
            walls.add(
                position, y + inward, position + size, y + inward, top,
                feature_colour(colour), texture, (size, top - bottom), bottom=bottom,
            )  # fmt: skip
            position += size
    world = walls.world(
        textures,
        ground_colour=(0.50, 0.48, 0.45),
        ground_texture_id=len(textures) - 1,
        ground_texture_size=0.6,
        sky_horizon=(0.88, 0.88, 0.86),
        sky_zenith=(0.95, 0.95, 0.94),
        camera_height=camera_height,
        haze=0.0,
        sun_direction=(0.0, 1.0),
        ambient=0.85,
    )
    return _scene(world, [[0.0, 0.0, length, width]], np.zeros((0, 4)))
