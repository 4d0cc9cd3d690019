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

The package, by job: :mod:`~jaxloc.sim.panorama.world` (the world and scene types),
:mod:`~jaxloc.sim.panorama.render` (the renderer), :mod:`~jaxloc.sim.panorama.lighting`,
:mod:`~jaxloc.sim.panorama.occlusion` (people and camera noise),
:mod:`~jaxloc.sim.panorama.regions` (region labels and free space),
:mod:`~jaxloc.sim.panorama.textures` and :mod:`~jaxloc.sim.panorama.builders` (the seeded
worlds); every public name is exported here.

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
    >>> poses = jnp.concatenate([sample_free_positions(jax.random.key(1), scene, 20),
    ...                          jnp.zeros((20, 1))], axis=1)                # [20, 3]
    >>> maps = render_panoramas(scene.world, poses, height=16, width=64)
    >>> maps.shape                                                          # [P, H, W, 3]
    (20, 16, 64, 3)
    >>> query = random_lighting(jax.random.key(2), maps[0], strength=0.5)   # a revisit
    >>> query, mask = occlude(jax.random.key(3), query, fraction=0.3)       # people in view
    >>> query.shape, mask.shape
    ((16, 64, 3), (16, 64))
    >>> regions = region_of(scene, poses[:, :2])                            # [P] int32
    >>> regions.shape, regions.dtype
    ((20,), dtype('int32'))
"""

from jaxloc.sim.panorama.builders import (
    building_world,
    corridor_world,
    room_world,
)
from jaxloc.sim.panorama.lighting import (
    LightingCondition,
    apply_lighting,
    random_lighting,
    sample_lighting,
    shadow_mask,
)
from jaxloc.sim.panorama.occlusion import (
    add_noise,
    occlude,
)
from jaxloc.sim.panorama.regions import (
    free_grid_positions,
    free_space_mask,
    region_of,
    sample_free_positions,
)
from jaxloc.sim.panorama.render import (
    panorama_column_bearings,
    panorama_elevations,
    panorama_labels,
    render_panorama,
    render_panoramas,
)
from jaxloc.sim.panorama.world import (
    PanoramaLabels,
    PanoramaScene,
    PanoramaWorld,
)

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
