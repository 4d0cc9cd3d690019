"""The panorama world: vertical wall segments, ground and sky (:class:`PanoramaWorld`), a world
with its regions and obstacles (:class:`PanoramaScene`) and per-pixel labels."""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
from flax import struct
from jaxtyping import Array, ArrayLike, Float, Int

from jaxloc._validation import static_number
from jaxloc.sim.panorama._checks import _array

__all__ = ["PanoramaWorld", "PanoramaScene", "PanoramaLabels"]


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
        ground_id = static_number(
            "PanoramaWorld ground_texture_id", ground_texture_id, integer=True
        )
        if not 0 <= ground_id < num_textures:
            raise ValueError(
                f"PanoramaWorld ground_texture_id must be in [0, {num_textures}), got {ground_id}"
            )
        sun = _array("sun_direction", sun_direction, (2,))
        if np.hypot(*sun) <= 1e-9:
            raise ValueError("PanoramaWorld sun_direction must be a non-zero vector")
        sun = sun / np.hypot(*sun)

        def scalar(name, value, **bounds):
            return jnp.asarray(static_number(f"PanoramaWorld {name}", value, **bounds), jnp.float32)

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
