"""Laser wall lines fused with the wall's DCT texture: a particle-filter sensor model.

Olszewski, Siemiatkowska et al. (laser range scanner and omnicamera): the laser's wall
lines fix the robot's heading and its distance to each wall, but not where along the wall
it is; the omnicamera's view of the wall texture does. This module turns that into a
likelihood ``log p(z | pose, map)`` for a particle set.

**The map** (:class:`WallTextureMap`, the ``world`` argument): the walls as segments
``start + u t`` (``u`` in ``[0, length]``, ``t`` the unit direction) and, per wall, a
*texture strip*: DCT column features (:func:`jaxloc.features.dct_features`) at the
along-wall coordinates ``u_j = (j + 1/2) s``, ``s`` the wall-image column spacing.
:func:`texture_strips` records them from panoramas at known poses (a mapping run): strip
column ``j`` comes from the pose whose perpendicular foot on the wall is nearest to
``u_j``, resampled with :func:`jaxloc.features.wall_image`, which normalises for the
distance to the wall (inverse perspective), so a strip recorded 1 m from the wall serves
a robot 0.5 m or 1.5 m from it.

**The observation** (:class:`WallTextureObservation`, from :func:`observe_wall_texture`):
the fitted laser lines ``(a_k, c_k)`` in the sensor frame (normal form of
:mod:`jaxloc.solvers.lines`: ``x cos a + y sin a = c``, ``c >= 0``), and for up to
``J`` of them (the largest valid lines within ``max_texture_distance``) the wall image's
DCT features ``[D, M]`` with their column mask, along-wall coordinates ``w_m`` (relative to
the foot point, positive counter-clockwise) and ranges ``R_m``, its texture strength and
a validity flag.

**The likelihood** of pose ``x = (px, py, theta)``:

* lines: each map wall ``l`` predicts the sensor-frame line ``(a_l(x), c_l(x))`` (the
  normal from the robot to the wall's supporting line, only where the foot point lies on
  the segment); each valid observed line ``k`` scores against its best wall,

      log p_k = logaddexp(log(1 - eps_line) + max_l [log N(a_k - a_l; sigma_a)
                          + log N(c_k - c_l; sigma_c)],  log eps_line - log(2 pi r_max)).

* texture: each valid texture wall ``j`` is associated with the map wall its line matches
  best (the same score); with the pose's foot coordinate ``u(x)`` on that wall and the
  orientation sign ``sigma = n x t`` (``+1`` when ``+w`` runs along ``+u``), column ``m`` of
  the observed image should equal the strip at ``u(x) + sigma w_m`` (linear
  interpolation). The paper's weighted energy (equation 4.4, ``a_m = 1 + beta R_m^2``)

      E(x) = sum_m a_m ||f_obs(m) - strip(u(x) + sigma w_m)||^2 / sum_m a_m

  over the columns valid in both, and

      log p_j = logaddexp(log(1 - eps_tex) - E(x) / T, log eps_tex),

  ``T`` the temperature (the energy scale the soft-argmin of
  :func:`jaxloc.features.soft_match_displacement` uses). Evaluating ``E`` at every
  particle's own along-wall position is the shift search of the paper done on the
  particles: ``E(x)`` as a function of ``u(x)`` is :func:`jaxloc.features.shift_energies`
  against the strip. A particle whose window misses the strip gets the floor ``log eps``.
* **no measurement**: a texture wall whose flag is False (no line, too far, or its
  texture strength below ``min_texture_strength``: a plain wall, where the matcher must
  fail) contributes 0 to every particle, a uniform likelihood along the wall. Nothing
  gives NaN.

The total is ``line_weight sum_k log p_k + texture_weight sum_j log p_j``. Learnable fields
live unconstrained (``log_angle_std``, ``log_offset_std``, ``log_temperature``,
``log_range_weight`` = ``log beta``, outlier logits); ``use_lines`` / ``use_texture``
switch the parts off (both off: the odometry-only filter). Batched over particles, pure,
``jit``/``vmap``/``grad``-able in the parameters, the poses and the features.

Example:
    >>> from jaxloc import maps, sim
    >>> from jaxloc.features import to_gray
    >>> from jaxloc.solvers import fit_wall_lines
    >>> scene = sim.corridor_world(jax.random.key(1), length=8.0)     # 8 x 2 m, textured
    >>> gray = jax.jit(lambda poses: jax.vmap(to_gray)(
    ...     sim.render_panoramas(scene.world, poses, height=32, width=256)))
    >>> window = WallWindow(width_m=1.6, num_columns=32)
    >>> mapping = jnp.stack([jnp.arange(0.125, 8.0, 0.25), jnp.full(32, 1.0), jnp.zeros(32)], 1)
    >>> world = texture_strips(gray(mapping), mapping, scene.world.segments[:4], window)
    >>> pose = jnp.array([3.3, 0.7, 0.05])                            # where the robot is
    >>> angles = jnp.linspace(-2.0, 2.0, 121)                         # a 4 m laser
    >>> ranges = maps.raycast(sim.corridor_grid(8.0, 2.0, 0.02), pose[None], angles, 4.0)[0]
    >>> lines = jax.jit(fit_wall_lines)(jnp.where(ranges < 4.0, ranges, jnp.inf), angles)
    >>> z = observe_wall_texture(gray(pose[None])[0], lines.angle, lines.offset, lines.valid,
    ...                          window)
    >>> model = WallTextureModel.create(temperature=0.05)
    >>> xs = jnp.linspace(2.3, 4.3, 41)                               # candidates along x
    >>> particles = jnp.stack([xs, jnp.full(41, 0.7), jnp.full(41, 0.05)], axis=1)
    >>> log_lik = jax.jit(model.log_likelihood)(z, particles, world)  # [N]
    >>> round(float(xs[jnp.argmax(log_lik)]), 2)      # the texture finds the along-wall position
    3.3
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from jaxtyping import Array, Bool, Float

from jaxloc import geometry
from jaxloc._validation import check_shape
from jaxloc.features.texture import dct_features, texture_strength, wall_image

__all__ = [
    "WallTextureMap",
    "WallTextureModel",
    "WallTextureObservation",
    "WallWindow",
    "along_wall_coordinates",
    "observe_wall_texture",
    "predicted_wall_lines",
    "texture_strips",
]

_LOG_2PI = math.log(2.0 * math.pi)


class WallWindow(NamedTuple):
    """Static geometry of the wall images (hashable; the same for map and observations).

    ``width_m / num_columns`` is the column spacing ``s`` of both the observed windows and
    the map's strips. The rest is as :func:`jaxloc.features.wall_image` and
    :func:`jaxloc.features.dct_features`.
    """

    width_m: float = 3.2
    num_columns: int = 64
    num_rows: int = 16
    height_range_m: tuple[float, float] = (-0.4, 0.4)
    elevation_max_deg: float = 40.0
    elevation_min_deg: float = 40.0
    num_coefficients: int = 8

    @property
    def spacing(self) -> float:
        return self.width_m / self.num_columns


DEFAULT_WINDOW = WallWindow()


@struct.dataclass
class WallTextureMap:
    """The walls of the map and their texture strips (the sensor model's ``world``).

    Fields:
        start: ``[L, 2]`` first end point of each wall (world frame, metres).
        direction: ``[L, 2]`` unit direction ``t`` (``u`` grows along it).
        length: ``[L]`` metres.
        strip: ``[L, D, S]`` DCT descriptors (``D = K`` coefficients, times channels) of
            strip column ``j`` at ``u_j = (j + 1/2) spacing``.
        strip_valid: ``[L, S]`` bool, columns recorded (inside the wall and seen).
        spacing: ``[]`` metres per strip column.
    """

    start: Float[Array, "L 2"]
    direction: Float[Array, "L 2"]
    length: Float[Array, " L"]
    strip: Float[Array, "L D S"]
    strip_valid: Bool[Array, "L S"]
    spacing: Float[Array, ""]


class WallTextureObservation(NamedTuple):
    """One time step's laser lines and wall textures (see the module docstring).

    Fields:
        line_angle, line_offset: ``[K]`` sensor-frame normal form (``offset >= 0``).
        line_valid: ``[K]`` bool.
        texture_angle, texture_offset: ``[J]`` the lines of the texture walls.
        features: ``[J, D, M]`` DCT descriptors of the observed wall images.
        column_valid: ``[J, M]`` bool.
        column_along: ``[J, M]`` along-wall coordinate ``w_m`` of each column (metres from
            the foot point, counter-clockwise positive).
        column_ranges: ``[J, M]`` robot-to-column distance ``R_m`` (metres).
        strength: ``[J]`` :func:`jaxloc.features.texture_strength` of each wall image.
        texture_valid: ``[J]`` bool: a line within range with some valid columns.
    """

    line_angle: Float[Array, " K"]
    line_offset: Float[Array, " K"]
    line_valid: Bool[Array, " K"]
    texture_angle: Float[Array, " J"]
    texture_offset: Float[Array, " J"]
    features: Float[Array, "J D M"]
    column_valid: Bool[Array, "J M"]
    column_along: Float[Array, "J M"]
    column_ranges: Float[Array, "J M"]
    strength: Float[Array, " J"]
    texture_valid: Bool[Array, " J"]


# ---------------------------------------------------------------------------
# Shape checks (at trace time: free inside jit, per example under vmap).


def _check_world(world) -> dict:
    """``world``'s fields against each other; returns the sizes ``L``, ``D``, ``S``."""
    if not isinstance(world, WallTextureMap):
        raise ValueError(
            f"world must be a WallTextureMap (texture_strips), got {type(world).__name__}"
        )
    sizes = {}
    check_shape("world.start", world.start, "L 2", sizes=sizes)
    check_shape("world.direction", world.direction, "L 2", sizes=sizes)
    check_shape("world.length", world.length, "L", sizes=sizes)
    check_shape("world.strip", world.strip, "L D S", sizes=sizes)
    check_shape("world.strip_valid", world.strip_valid, "L S", dtype="bool", sizes=sizes)
    check_shape("world.spacing", world.spacing, "")
    return sizes


def _check_poses(poses, world) -> dict:
    check_shape("poses", poses, "N 3", note="(x, y, theta)")
    return _check_world(world)


def _check_observation(observation, poses, world) -> None:
    """``poses [N, 3]``, ``world`` and every field of ``observation`` (one time step)."""
    sizes = _check_poses(poses, world)
    if not isinstance(observation, WallTextureObservation):
        raise ValueError(
            "observation must be a WallTextureObservation (observe_wall_texture), got "
            f"{type(observation).__name__}"
        )
    fields = (
        ("line_angle", "K", "float"),
        ("line_offset", "K", "float"),
        ("line_valid", "K", "bool"),
        ("texture_angle", "J", "float"),
        ("texture_offset", "J", "float"),
        ("features", "J D M", "float"),
        ("column_valid", "J M", "bool"),
        ("column_along", "J M", "float"),
        ("column_ranges", "J M", "float"),
        ("strength", "J", "float"),
        ("texture_valid", "J", "bool"),
    )
    for field, shape, dtype in fields:
        value = getattr(observation, field)
        check_shape(f"observation.{field}", value, shape, dtype=dtype, sizes=sizes)


# ---------------------------------------------------------------------------
# Geometry of poses against the map's walls.


def _wall_geometry(start, direction, length, poses):
    """Per pose and wall: sensor-frame normal angle ``a``, distance ``c``, foot ``u``,
    orientation sign and whether the foot lies on the segment; each ``[N, L]``."""
    relative = poses[:, None, :2] - start[None, :, :]  # [N, L, 2]
    tx, ty = direction[None, :, 0], direction[None, :, 1]
    along = relative[..., 0] * tx + relative[..., 1] * ty  # foot coordinate u
    side = tx * relative[..., 1] - ty * relative[..., 0]  # signed distance, left of t
    distance = jnp.abs(side)
    # The normal from the robot to the wall is -sign(side) times the left normal (-ty, tx).
    toward = jnp.where(side >= 0.0, -1.0, 1.0)
    normal_x, normal_y = -ty * toward, tx * toward
    world_angle = jnp.arctan2(normal_y, normal_x)
    angle = geometry.wrap_angle(world_angle - poses[:, None, 2])
    # +w (robot frame, counter-clockwise from the normal) is the world direction
    # world_angle + pi/2; its dot product with t is normal x t.
    sign = normal_x * ty - normal_y * tx
    on_wall = (along >= 0.0) & (along <= length[None, :])
    return angle, distance, along, sign, on_wall


def predicted_wall_lines(
    poses: Float[Array, "N 3"], world: WallTextureMap
) -> tuple[Float[Array, "N L"], Float[Array, "N L"], Bool[Array, "N L"]]:
    """The sensor-frame lines ``(a, c)`` each map wall shows from each pose, ``[N, L]``,
    and whether the pose's perpendicular foot lies on the wall segment."""
    _check_poses(poses, world)
    angle, distance, _, _, on_wall = _wall_geometry(
        world.start, world.direction, world.length, jnp.asarray(poses)
    )
    return angle, distance, on_wall


def along_wall_coordinates(
    poses: Float[Array, "N 3"], world: WallTextureMap
) -> tuple[Float[Array, "N L"], Float[Array, "N L"]]:
    """Foot coordinate ``u`` on each wall ``[N, L]`` and the sign of ``+w`` along ``+u``."""
    _check_poses(poses, world)
    _, _, along, sign, _ = _wall_geometry(
        world.start, world.direction, world.length, jnp.asarray(poses)
    )
    return along, sign


# ---------------------------------------------------------------------------
# Building the map's strips and the observations.


def _check_window(window) -> WallWindow:
    if not isinstance(window, WallWindow):
        raise ValueError(f"window must be a WallWindow, got {type(window).__name__}")
    if not (window.width_m > 0 and window.num_columns >= 1 and window.num_rows >= 1):
        raise ValueError(f"window sizes must be positive, got {window}")
    if not 1 <= window.num_coefficients <= window.num_rows:
        raise ValueError(
            f"window.num_coefficients must be in [1, num_rows = {window.num_rows}], "
            f"got {window.num_coefficients}"
        )
    return window


def _segments(segments) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    segments = np.asarray(segments, np.float64)
    if segments.ndim != 2 or segments.shape[1] != 4 or segments.shape[0] < 1:
        raise ValueError(f"walls must have shape [L, 4] (x0, y0, x1, y1), got {segments.shape}")
    if not np.all(np.isfinite(segments)):
        raise ValueError("walls must be finite")
    delta = segments[:, 2:] - segments[:, :2]
    length = np.linalg.norm(delta, axis=1)
    if np.any(length <= 0):
        raise ValueError(f"walls must have positive length, got lengths {length.tolist()}")
    return segments[:, :2], delta / length[:, None], length


def texture_strips(
    panoramas: Float[Array, "P H W"],
    poses: Float[Array, "P 3"],
    walls: Float[Array, "L 4"],
    window: WallWindow = DEFAULT_WINDOW,
    min_distance: float = 0.3,
) -> WallTextureMap:
    """Record the walls' texture strips from grey panoramas at known poses (a mapping run).

    Strip column ``j`` of wall ``l`` (at ``u_j = (j + 1/2) s``, ``s = window.spacing``,
    ``S = ceil(max length / s)`` columns for every wall) is resampled with
    :func:`jaxloc.features.wall_image` (one column, ``window``'s rows and heights) from the
    pose whose foot point on the wall is nearest to ``u_j`` among those at least
    ``min_distance`` from it and in front of the segment; it is valid when every pixel
    was seen and ``u_j`` is on the wall. NumPy checks, then one jitted computation.

    Args:
        panoramas: ``[P, H, W]`` grey panoramas (``jaxloc.sim.render_panoramas`` then
            :func:`jaxloc.features.to_gray`).
        poses: ``[P, 3]`` their true poses.
        walls: ``[L, 4]`` wall segments ``(x0, y0, x1, y1)``.
        window: the wall-image geometry (its spacing is the strip's).
        min_distance: metres; nearer poses see too little of the wall's height.

    Returns:
        :class:`WallTextureMap`.
    """
    window = _check_window(window)
    panoramas = jnp.asarray(panoramas, jnp.float32)
    poses = jnp.asarray(poses, jnp.float32)
    if panoramas.ndim != 3:
        raise ValueError(f"panoramas must be grey [P, H, W], got shape {panoramas.shape}")
    if poses.shape != (panoramas.shape[0], 3):
        raise ValueError(f"poses must have shape [{panoramas.shape[0]}, 3], got {poses.shape}")
    start, direction, length = _segments(walls)
    num_strip = int(math.ceil(float(length.max()) / window.spacing))
    return _texture_strips(
        panoramas,
        poses,
        jnp.asarray(start, jnp.float32),
        jnp.asarray(direction, jnp.float32),
        jnp.asarray(length, jnp.float32),
        float(min_distance),
        window=window,
        num_strip=num_strip,
    )


@functools.partial(jax.jit, static_argnames=("window", "num_strip"))
def _texture_strips(panoramas, poses, start, direction, length, min_distance, *, window, num_strip):
    spacing = window.spacing
    angle, distance, along, sign, on_wall = _wall_geometry(start, direction, length, poses)
    usable = on_wall & (distance >= min_distance)  # [P, L]
    strip_along = (jnp.arange(num_strip, dtype=jnp.float32) + 0.5) * spacing  # [S]
    gap = jnp.abs(along[:, :, None] - strip_along[None, None, :])  # [P, L, S]
    gap = jnp.where(usable[:, :, None], gap, jnp.inf)
    best = jnp.argmin(gap, axis=0)  # [L, S]
    found = jnp.isfinite(jnp.min(gap, axis=0))
    walls = jnp.arange(start.shape[0])[:, None]

    def column(pose_index, wall, u):
        centre = sign[pose_index, wall] * (u - along[pose_index, wall])
        image = wall_image(
            panoramas[pose_index],
            angle[pose_index, wall],
            jnp.maximum(distance[pose_index, wall], 1e-3),
            width_m=spacing,
            height_range_m=window.height_range_m,
            num_columns=1,
            num_rows=window.num_rows,
            elevation_max_deg=window.elevation_max_deg,
            elevation_min_deg=window.elevation_min_deg,
            centre_m=centre,
        )
        features = dct_features(image.image, window.num_coefficients)[:, 0]  # [D]
        return features, image.column_valid[0]

    wall_index = jnp.broadcast_to(walls, best.shape)
    u = jnp.broadcast_to(strip_along[None, :], best.shape)
    # Batched lax.map: a plain vmap would gather one whole panorama per strip column.
    features, seen = jax.lax.map(
        lambda args: column(*args),
        (best.ravel(), wall_index.ravel(), u.ravel()),
        batch_size=64,
    )
    features = features.reshape(*best.shape, -1)  # [L, S, D]
    seen = seen.reshape(best.shape)
    valid = seen & found & (strip_along[None, :] <= length[:, None])
    strip = jnp.where(valid[:, :, None], features, 0.0)
    return WallTextureMap(
        start=start,
        direction=direction,
        length=length,
        strip=jnp.moveaxis(strip, 2, 1),
        strip_valid=valid,
        spacing=jnp.asarray(spacing, jnp.float32),
    )


def observe_wall_texture(
    panorama: Float[Array, "H W"],
    line_angle: Float[Array, " K"],
    line_offset: Float[Array, " K"],
    line_valid: Bool[Array, " K"],
    window: WallWindow = DEFAULT_WINDOW,
    num_texture_walls: int = 2,
    max_texture_distance: float = 2.5,
) -> WallTextureObservation:
    """The observation of one time step: laser lines plus the texture of the first
    ``J = num_texture_walls`` lines (valid lines come first, largest first, as
    :func:`jaxloc.solvers.fit_wall_lines` returns them).

    Each texture wall is resampled from the grey panorama with
    :func:`jaxloc.features.wall_image` centred on the line's foot point; a line that is
    invalid, farther than ``max_texture_distance`` or shows no valid column gives a
    texture wall flagged invalid (zeros, no NaN). ``jit``/``vmap`` over time steps with
    the settings static.
    """
    window = _check_window(window)
    sizes = {}
    check_shape("panorama", panorama, "H W", dtype="real", note="(grey)")
    check_shape("line_angle", line_angle, "K", dtype="real", sizes=sizes)
    check_shape("line_offset", line_offset, "K", dtype="real", sizes=sizes)
    check_shape("line_valid", line_valid, "K", dtype=None, sizes=sizes)
    line_angle = jnp.asarray(line_angle, jnp.float32)
    num_lines = line_angle.shape[0]
    if not 1 <= num_texture_walls <= num_lines:
        raise ValueError(
            f"num_texture_walls must be in [1, {num_lines}] (the number of lines), "
            f"got {num_texture_walls}"
        )
    return _observe(
        jnp.asarray(panorama, jnp.float32),
        line_angle,
        jnp.asarray(line_offset, jnp.float32),
        jnp.asarray(line_valid, bool),
        float(max_texture_distance),
        window=window,
        num_texture_walls=int(num_texture_walls),
    )


@functools.partial(jax.jit, static_argnames=("window", "num_texture_walls"))
def _observe(
    panorama, line_angle, line_offset, line_valid, max_distance, *, window, num_texture_walls
):
    angle = line_angle[:num_texture_walls]
    offset = line_offset[:num_texture_walls]
    usable = line_valid[:num_texture_walls] & (offset > 0.05) & (offset <= max_distance)

    def one(a, c, ok):
        image = wall_image(
            panorama,
            a,
            jnp.where(ok, c, 1.0),
            width_m=window.width_m,
            height_range_m=window.height_range_m,
            num_columns=window.num_columns,
            num_rows=window.num_rows,
            elevation_max_deg=window.elevation_max_deg,
            elevation_min_deg=window.elevation_min_deg,
        )
        columns = image.column_valid & ok
        features = dct_features(image.image, window.num_coefficients)
        strength = texture_strength(image.image, columns, window.num_coefficients)
        return features, columns, image.along, image.ranges, strength

    features, columns, along, ranges, strength = jax.vmap(one)(angle, offset, usable)
    valid = usable & jnp.any(columns, axis=1)
    return WallTextureObservation(
        line_angle=line_angle,
        line_offset=line_offset,
        line_valid=line_valid,
        texture_angle=jnp.where(usable, angle, 0.0),
        texture_offset=jnp.where(usable, offset, 0.0),
        features=jnp.where(valid[:, None, None], features, 0.0),
        column_valid=columns & valid[:, None],
        column_along=along,
        column_ranges=ranges,
        strength=jnp.where(valid, strength, 0.0),
        texture_valid=valid,
    )


# ---------------------------------------------------------------------------
# The sensor model.


def _logit(p: float) -> float:
    return math.log(p) - math.log1p(-p)


@struct.dataclass
class WallTextureModel:
    """Wall-line likelihood (heading, distance) fused with the texture likelihood along
    the wall; see the module docstring for the equations.

    Build with :meth:`create` (readable values). Learnable, unconstrained fields:
    ``log_angle_std`` (rad), ``log_offset_std`` (m), ``line_outlier_logit``,
    ``log_temperature`` (energy units), ``log_range_weight`` (``beta`` of
    ``a_m = 1 + beta R_m^2``), ``texture_outlier_logit``, ``texture_weight`` (a multiplier
    of the texture log-likelihood, like a tempering exponent). Static: ``use_lines``,
    ``use_texture``, ``min_texture_strength``, ``max_range`` (m, the line outliers'
    uniform density), ``min_columns`` (fewest overlapping columns for a texture score).
    """

    log_angle_std: Float[Array, ""]
    log_offset_std: Float[Array, ""]
    line_outlier_logit: Float[Array, ""]
    log_temperature: Float[Array, ""]
    log_range_weight: Float[Array, ""]
    texture_outlier_logit: Float[Array, ""]
    texture_weight: Float[Array, ""]
    use_lines: bool = struct.field(pytree_node=False, default=True)
    use_texture: bool = struct.field(pytree_node=False, default=True)
    min_texture_strength: float = struct.field(pytree_node=False, default=0.03)
    max_range: float = struct.field(pytree_node=False, default=10.0)
    min_columns: int = struct.field(pytree_node=False, default=16)

    @classmethod
    def create(
        cls,
        angle_std_deg: float = 2.0,
        offset_std: float = 0.03,
        line_outlier: float = 0.05,
        temperature: float = 0.01,
        range_weight: float = 1.0,
        texture_outlier: float = 0.05,
        texture_weight: float = 1.0,
        use_lines: bool = True,
        use_texture: bool = True,
        min_texture_strength: float = 0.03,
        max_range: float = 10.0,
        min_columns: int = 16,
    ) -> WallTextureModel:
        """Build from readable values; ``ValueError`` naming a bad one."""
        for name, value in (
            ("angle_std_deg", angle_std_deg),
            ("offset_std", offset_std),
            ("temperature", temperature),
            ("range_weight", range_weight),
            ("max_range", max_range),
        ):
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"wall texture model {name} must be > 0, got {value!r}")
        for name, value in (("line_outlier", line_outlier), ("texture_outlier", texture_outlier)):
            if not (isinstance(value, int | float) and 0.0 < value < 1.0):
                raise ValueError(f"wall texture model {name} must be in (0, 1), got {value!r}")
        if not (isinstance(texture_weight, int | float) and texture_weight >= 0):
            raise ValueError(
                f"wall texture model texture_weight must be >= 0, got {texture_weight!r}"
            )
        if not (isinstance(min_texture_strength, int | float) and min_texture_strength >= 0):
            raise ValueError(
                "wall texture model min_texture_strength must be >= 0, "
                f"got {min_texture_strength!r}"
            )
        if isinstance(min_columns, bool) or not isinstance(min_columns, int) or min_columns < 1:
            raise ValueError(
                f"wall texture model min_columns must be an int >= 1, got {min_columns!r}"
            )

        def scalar(value):
            return jnp.asarray(value, jnp.float32)

        return cls(
            log_angle_std=scalar(math.log(math.radians(angle_std_deg))),
            log_offset_std=scalar(math.log(offset_std)),
            line_outlier_logit=scalar(_logit(line_outlier)),
            log_temperature=scalar(math.log(temperature)),
            log_range_weight=scalar(math.log(range_weight)),
            texture_outlier_logit=scalar(_logit(texture_outlier)),
            texture_weight=scalar(texture_weight),
            use_lines=bool(use_lines),
            use_texture=bool(use_texture),
            min_texture_strength=float(min_texture_strength),
            max_range=float(max_range),
            min_columns=int(min_columns),
        )

    @property
    def temperature(self) -> Float[Array, ""]:
        return jnp.exp(self.log_temperature)

    @property
    def range_weight(self) -> Float[Array, ""]:
        return jnp.exp(self.log_range_weight)

    def line_scores(
        self, angle: Float[Array, " K"], offset: Float[Array, " K"], poses, world
    ) -> Float[Array, "N K L"]:
        """``log N(a_k - a_l; sigma_a) + log N(c_k - c_l; sigma_c)`` for every particle,
        observed line and map wall, ``-inf`` where the foot is off the wall."""
        sizes = {}
        check_shape("angle", angle, "K", sizes=sizes)
        check_shape("offset", offset, "K", sizes=sizes)
        predicted_angle, predicted_offset, on_wall = predicted_wall_lines(poses, world)
        sigma_a, sigma_c = jnp.exp(self.log_angle_std), jnp.exp(self.log_offset_std)
        angle_error = (
            geometry.wrap_angle(angle[None, :, None] - predicted_angle[:, None, :]) / sigma_a
        )
        offset_error = (offset[None, :, None] - predicted_offset[:, None, :]) / sigma_c
        score = (
            -0.5 * (angle_error**2 + offset_error**2)
            - self.log_angle_std
            - self.log_offset_std
            - _LOG_2PI
        )
        return jnp.where(on_wall[:, None, :], score, -jnp.inf)

    def line_log_likelihood(
        self, observation: WallTextureObservation, poses, world
    ) -> Float[Array, " N"]:
        """``sum_k log p_k`` over the valid observed lines, ``[N]``."""
        _check_observation(observation, poses, world)
        score = self.line_scores(observation.line_angle, observation.line_offset, poses, world)
        best = jnp.max(score, axis=2)  # [N, K]
        log_outlier = jax.nn.log_sigmoid(self.line_outlier_logit)
        log_inlier = jax.nn.log_sigmoid(-self.line_outlier_logit)
        uniform = -math.log(2.0 * math.pi * self.max_range)
        per_line = jnp.logaddexp(log_inlier + best, log_outlier + uniform)
        return jnp.sum(jnp.where(observation.line_valid[None, :], per_line, 0.0), axis=1)

    def texture_energies(
        self, observation: WallTextureObservation, poses, world
    ) -> tuple[Float[Array, "N J"], Bool[Array, "N J"]]:
        """The weighted energy ``E`` of every particle and texture wall ``[N, J]`` and
        whether it had ``min_columns`` overlapping columns."""
        _check_observation(observation, poses, world)
        poses = jnp.asarray(poses)
        score = self.line_scores(
            observation.texture_angle, observation.texture_offset, poses, world
        )
        wall = jnp.argmax(score, axis=2)  # [N, J], the associated map wall
        along, sign = along_wall_coordinates(poses, world)  # [N, L]
        foot = jnp.take_along_axis(along, wall, axis=1)  # [N, J]
        orientation = jnp.take_along_axis(sign, wall, axis=1)
        positions = foot[:, :, None] + orientation[:, :, None] * observation.column_along[None]
        index = positions / world.spacing - 0.5  # fractional strip column [N, J, M]
        num_strip = world.strip.shape[2]
        low = jnp.floor(index)
        fraction = index - low
        low = low.astype(jnp.int32)
        high = low + 1
        inside = (low >= 0) & (high < num_strip)
        low_c, high_c = jnp.clip(low, 0, num_strip - 1), jnp.clip(high, 0, num_strip - 1)
        wall_b = jnp.broadcast_to(wall[:, :, None], low.shape)
        strip_valid = world.strip_valid[wall_b, low_c] & world.strip_valid[wall_b, high_c]
        strip = jnp.moveaxis(world.strip, 1, 2)  # [L, S, D]
        reference = (1.0 - fraction[..., None]) * strip[wall_b, low_c] + fraction[
            ..., None
        ] * strip[wall_b, high_c]  # [N, J, M, D]
        observed = jnp.moveaxis(observation.features, 1, 2)  # [J, M, D]
        squared = jnp.sum((observed[None] - reference) ** 2, axis=-1)  # [N, J, M]
        used = inside & strip_valid & observation.column_valid[None]
        weights = 1.0 + self.range_weight * observation.column_ranges[None] ** 2
        weights = jnp.where(used, weights, 0.0)
        total = jnp.sum(weights, axis=2)
        enough = jnp.sum(used, axis=2) >= self.min_columns
        energy = jnp.sum(weights * squared, axis=2) / jnp.where(enough, total, 1.0)
        return jnp.where(enough, energy, 0.0), enough

    def texture_valid(self, observation: WallTextureObservation) -> Bool[Array, " J"]:
        """Texture walls that give a measurement (else: uniform along the wall)."""
        return observation.texture_valid & (observation.strength >= self.min_texture_strength)

    def texture_log_likelihood(
        self, observation: WallTextureObservation, poses, world
    ) -> Float[Array, " N"]:
        """``texture_weight sum_j log p_j`` over the texture walls that measure, ``[N]``."""
        _check_observation(observation, poses, world)
        energy, enough = self.texture_energies(observation, poses, world)
        log_outlier = jax.nn.log_sigmoid(self.texture_outlier_logit)
        log_inlier = jax.nn.log_sigmoid(-self.texture_outlier_logit)
        per_wall = jnp.logaddexp(log_inlier - energy / self.temperature, log_outlier)
        per_wall = jnp.where(enough, per_wall, log_outlier)
        measured = self.texture_valid(observation)[None, :]
        return self.texture_weight * jnp.sum(jnp.where(measured, per_wall, 0.0), axis=1)

    def log_likelihood(
        self, observation: WallTextureObservation, poses: Float[Array, "N 3"], world
    ) -> Float[Array, " N"]:
        """``log p(z | pose)`` up to a constant, ``[N]`` (see the module docstring).

        Raises:
            ValueError: at trace time, naming the argument or field: ``poses`` not
                ``[N, 3]`` floats, ``world`` not a :class:`WallTextureMap` of consistent
                fields, ``observation`` not a :class:`WallTextureObservation` whose fields
                agree with each other and with the map's descriptor size ``D``.
        """
        _check_observation(observation, poses, world)
        poses = jnp.asarray(poses)
        total = jnp.zeros(poses.shape[0], poses.dtype)
        if self.use_lines:
            total = total + self.line_log_likelihood(observation, poses, world)
        if self.use_texture:
            total = total + self.texture_log_likelihood(observation, poses, world)
        return total
