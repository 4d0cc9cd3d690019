"""Grid-to-grid matching: the normalised cross-correlation (NCC) and the cross mean absolute
difference (CMAD) of a local grid placed on a map grid, at one pose or at every candidate
pose of a window at once (Hsu & Shiu, "3D LiDAR-based precision vehicle localization with
movable region constraints", Sensors 2019, 19(4), 942).

**Placement.** A local grid (a scan rasterised by :func:`rasterize_points`, say) holds
values ``l_k`` on its ``K = h w`` cells, whose centres ``c_k`` are points of the sensor
frame. Placed at the sensor pose ``x``, cell ``k`` reads the map cell under its centre,
``m_k(x) = M[cell(x (+) c_k)]`` (the map's ``outside`` value beyond the map): the map
resampled on the local grid, ``l, m(x)`` both ``[K]``.

**NCC** (maximise), in ``[-1, 1]`` and unchanged by ``l -> a l + b``, ``m -> c m + d``
(``a, c > 0``)::

    NCC(x) = sum_k (l_k - mean(l)) (m_k - mean(m))
             / sqrt(sum_k (l_k - mean(l))^2  sum_k (m_k - mean(m))^2)

**CMAD** (minimise). With ``S = {k : l_k > tau}`` the scan-occupied cells and ``O(x) = {k :
m_k(x) > tau}`` the map-occupied ones (``tau`` the ``threshold``)::

    D_S = (1 / |S|) sum_{k in S} |l_k - m_k|,   D_O = (1 / |O|) sum_{k in O} |l_k - m_k|,
    CMAD(x) = (D_S + D_O) / 2,

the mean of the directions whose set is not empty (0 when both are). The paper introduces
CMAD as its remedy for NCC on sparse grid points that are not normally distributed; the
formula here is a reconstruction from that description, not the paper's equation. Taken
one way only, the mean would reward laying the scan over any dense block of the map
(``D_S``), or a scan that covers everything (``D_O``); the two directions together
penalise structure missing on either side.

**Degenerate grids.** ``empty``: no local cell is above ``threshold`` (nothing to match).
``flat``: the local grid or the map patch is constant, so NCC has no correlation; NCC is
then 0. Both give a defined, finite value and a flag, never NaN. The deviations are scaled
by their largest magnitude before they are multiplied (NCC does not change), so neither
very small nor very large values underflow or overflow. A non-finite pose places the grid
nowhere: every map value is ``outside``, a flat patch. Cell values must be finite.

**Candidates** (as :class:`~jaxloc.solvers.CorrelativeScanMatcher`): headings ``theta_0 + a
s`` (``s`` the angular step) times translations by whole map cells ``(i r, j r)`` along the
map's axes within the window, a static ``[A, X, Y]`` volume. The local cell centres are
rotated once per heading and floored to map cells once; each translation is then an integer
shift, so a heading's ``[X, Y]`` scores come from one contiguous ``[Y, X]`` patch of map
cells per local cell. The best candidate maximises NCC or minimises CMAD over the candidates
that are not flat (over all of them when every one is); ties go to the first in the
volume's order.

Example (a map of walls and a box; the local grid is the map's occupied cells as seen from a
known pose, and the search starts two cells and 0.02 rad off):
    >>> from jaxloc import geometry, maps
    >>> data = np.zeros((40, 40), np.int8)
    >>> data[5:35, 10] = data[30, 10:30] = data[12:18, 22:26] = 100
    >>> world = ValueGrid.from_occupancy(maps.OccupancyGrid.create(data, resolution=0.1))
    >>> rows, cols = np.nonzero(data == 100)
    >>> occupied = jnp.stack([cols + 0.5, rows + 0.5], -1) * 0.1            # [P, 2] metres
    >>> truth = jnp.array([2.0, 2.0, 0.05])
    >>> seen = geometry.transform_points(geometry.inverse(truth), occupied)  # sensor frame
    >>> local = rasterize_points(seen, shape=(30, 30), resolution=0.1)       # [30, 30]
    >>> matcher = GridMatcher.create(window=(0.3, 0.3, 0.07), angular_step=0.01, metric="ncc")
    >>> match = jax.jit(matcher.match)(world, local, truth + jnp.array([0.2, -0.2, -0.02]))
    >>> match.scores.shape, bool(match.no_match)                           # [A, X, Y]
    ((15, 7, 7), False)
    >>> bool(jnp.allclose(match.pose, truth, atol=1e-4)), round(float(match.score), 2)
    (True, 0.99)
    >>> cmad(local.cells, local.cells).value                               # identical grids
    Array(0., dtype=float32)
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
from flax import struct
from jax import lax
from jaxtyping import Array, Bool, Float, Int

from jaxloc import geometry
from jaxloc._validation import as_float, check_shape, static_int, static_number
from jaxloc.maps.grid import FREE, OCCUPIED, OccupancyGrid, check_grid
from jaxloc.solvers.scan_matching import (
    _CELL_BOUND,
    _DEGREE,
    _MAX_GATHER,
    _WINDOW,
    _candidate_offsets,
    _check_window,
)

__all__ = [
    "GridMatch",
    "GridMatcher",
    "GridScore",
    "GridScores",
    "ValueGrid",
    "cmad",
    "ncc",
    "rasterize_points",
]

_METRICS = ("ncc", "cmad")


@struct.dataclass
class ValueGrid:
    """A value per cell (occupancy probability, hit count, height, ...): a map in the world,
    or a local grid in the sensor frame. Conventions are those of
    :class:`~jaxloc.maps.OccupancyGrid` (row 0 = lowest y; cell ``(row i, col j)`` covers
    ``[j, j + 1) x [i, i + 1)`` cells from the origin).

    Fields:
        cells: ``[H, W]`` values.
        origin: ``[3]`` pose ``(x, y, yaw)`` of the lower-left corner of cell (0, 0), in the
            world (a map) or the sensor frame (a local grid).
        outside: ``[]`` value read beyond the grid.
        resolution: cell size in metres (static); a map's is the search's translation step.
    """

    cells: Float[Array, "H W"]
    origin: Float[Array, "3"]
    outside: Float[Array, ""]
    resolution: float = struct.field(pytree_node=False, default=0.05)

    @classmethod
    def from_occupancy(cls, grid: OccupancyGrid, unknown: float = 0.5) -> ValueGrid:
        """Occupancy probabilities of a map: ROS value ``v`` in ``0..100`` as ``v / 100``
        (occupied 1, free 0), unknown (``-1``) cells and the outside as ``unknown``."""
        check_grid(grid)
        unknown = static_number("unknown", unknown, low=0.0, high=1.0)
        data = grid.data.astype(jnp.float32)
        known = (grid.data >= FREE) & (grid.data <= OCCUPIED)
        cells = jnp.where(known, data / OCCUPIED, jnp.float32(unknown))
        return cls(cells, grid.origin, jnp.float32(unknown), grid.resolution)


class GridScore(NamedTuple):
    """NCC or CMAD of a local grid against a map patch (module doc).

    Fields:
        value: ``[...]`` the score (NCC 0 where ``flat``).
        empty: ``[]`` bool, no local cell is above the threshold.
        flat: ``[...]`` bool, the local grid or the map patch is constant.
    """

    value: Float[Array, "..."]
    empty: Bool[Array, ""]
    flat: Bool[Array, "..."]


class GridScores(NamedTuple):
    """The scores of every candidate of a window, axes ``[A, X, Y]`` as
    :meth:`GridMatcher.candidate_offsets`.

    Fields:
        value: ``[A, X, Y]`` NCC or CMAD of each candidate.
        empty: ``[]`` bool, no local cell is above the threshold.
        flat: ``[A, X, Y]`` bool, the local grid or the candidate's map patch is constant.
    """

    value: Float[Array, "A X Y"]
    empty: Bool[Array, ""]
    flat: Bool[Array, "A X Y"]


class GridMatch(NamedTuple):
    """The best candidate of a window.

    Fields:
        pose: ``[3]`` best sensor pose; the prior if ``no_match``.
        score: ``[]`` its NCC or CMAD.
        index: ``[3]`` int32 (heading, x shift, y shift) indices of the best candidate in
            ``scores``.
        scores: ``[A, X, Y]`` the score of every candidate.
        empty: ``[]`` bool, no local cell is above the threshold.
        flat: ``[]`` bool, every candidate's map patch (or the local grid) is constant.
        no_match: ``[]`` bool, ``empty`` or ``flat`` or a non-finite prior.
    """

    pose: Float[Array, "3"]
    score: Float[Array, ""]
    index: Int[Array, "3"]
    scores: Float[Array, "A X Y"]
    empty: Bool[Array, ""]
    flat: Bool[Array, ""]
    no_match: Bool[Array, ""]


def _check_value_grid(grid, name: str) -> ValueGrid:
    if not isinstance(grid, ValueGrid):
        raise ValueError(
            f"{name} must be a ValueGrid (ValueGrid.from_occupancy or rasterize_points), "
            f"got {type(grid).__name__}"
        )
    check_shape(f"{name}.cells", grid.cells, "H W", dtype="real")
    check_shape(f"{name}.origin", grid.origin, "3", dtype="real", note="(x, y, yaw)")
    check_shape(f"{name}.outside", grid.outside, "", dtype="real")
    static_number(f"{name}.resolution", grid.resolution, low=0.0, low_open=True)
    cells = as_float(grid.cells)
    return ValueGrid(
        cells,
        as_float(grid.origin).astype(cells.dtype),
        as_float(grid.outside).astype(cells.dtype),
        grid.resolution,
    )


def _threshold(threshold) -> float:
    return static_number("threshold", threshold)


def rasterize_points(
    points: Float[Array, "P 2"],
    shape: tuple[int, int],
    resolution: float,
    center: Float[Array, "2"] = (0.0, 0.0),
    weights: Float[Array, "P"] | None = None,
) -> ValueGrid:
    """Points (a scan's end points in the sensor frame, say) as an ``[H, W] = shape`` grid
    of ``resolution`` centred on ``center`` (yaw 0): each cell holds the largest weight of
    the points that fall in it (``weights`` default 1, an occupancy grid), 0 when none does,
    and 0 outside. Points that are not finite or fall outside the grid are dropped.

    ``shape`` and ``resolution`` are static; use the map's resolution to match against it.

    Example:
        >>> grid = rasterize_points(jnp.array([[0.12, -0.05], [0.13, -0.01], [9.0, 0.0]]),
        ...                         shape=(4, 4), resolution=0.1)
        >>> grid.cells.astype(int), grid.origin
        (Array([[0, 0, 0, 0],
               [0, 0, 0, 1],
               [0, 0, 0, 0],
               [0, 0, 0, 0]], dtype=int32), Array([-0.2, -0.2,  0. ], dtype=float32))
    """
    sizes = {}
    check_shape("points", points, "P 2", dtype="real", sizes=sizes, note="(x, y)")
    if weights is not None:
        check_shape("weights", weights, "P", dtype="real", sizes=sizes)
    check_shape("center", center, "2", dtype="real", note="(x, y)")
    if not (isinstance(shape, tuple | list) and len(shape) == 2):
        raise ValueError(f"shape must be (height, width), got {shape!r}")
    height, width = (static_int(f"shape[{i}]", size) for i, size in enumerate(shape))
    resolution = static_number("resolution", resolution, low=0.0, low_open=True)
    points = as_float(points)
    dtype = points.dtype
    weights = jnp.ones(points.shape[0], dtype) if weights is None else as_float(weights)
    corner = as_float(center).astype(dtype) - jnp.array([width, height], dtype) * (resolution / 2)
    cells = jnp.floor((jnp.where(jnp.isfinite(points), points, 0.0) - corner[None, :]) / resolution)
    inside = jnp.all(jnp.isfinite(points), -1) & jnp.isfinite(weights)
    inside = inside & (cells[:, 0] >= 0) & (cells[:, 0] < width)
    inside = inside & (cells[:, 1] >= 0) & (cells[:, 1] < height)
    flat = jnp.where(inside, cells[:, 1] * width + cells[:, 0], height * width).astype(jnp.int32)
    values = jnp.zeros(height * width, dtype).at[flat].max(weights.astype(dtype), mode="drop")
    origin = jnp.concatenate([corner, jnp.zeros(1, dtype)])
    return ValueGrid(values.reshape(height, width), origin, jnp.zeros((), dtype), resolution)


def _constant(values: Float[Array, "K ..."]) -> Bool[Array, "..."]:
    return jnp.max(values, axis=0) == jnp.min(values, axis=0)


def _unit_deviations(values: Float[Array, "K ..."]) -> Float[Array, "K ..."]:
    """``values`` less their mean over axis 0, divided by the largest magnitude (1 if 0)."""
    deviations = values - jnp.mean(values, axis=0, keepdims=True)
    scale = jnp.max(jnp.abs(deviations), axis=0, keepdims=True)
    return deviations / jnp.where(scale > 0, scale, 1.0)


def _ncc(local: Float[Array, "K"], patch: Float[Array, "K ..."], threshold: float) -> GridScore:
    extra = (None,) * (patch.ndim - 1)
    local_dev = _unit_deviations(local)[(slice(None), *extra)]
    patch_dev = _unit_deviations(patch)
    product = jnp.sum(local_dev * patch_dev, axis=0)
    norms = jnp.sqrt(jnp.sum(local_dev**2, axis=0) * jnp.sum(patch_dev**2, axis=0))
    flat = _constant(local) | _constant(patch) | ~(norms > 0)
    value = jnp.clip(product / jnp.where(flat, 1.0, norms), -1.0, 1.0)
    return GridScore(jnp.where(flat, 0.0, value), ~jnp.any(local > threshold), flat)


def _cmad(local: Float[Array, "K"], patch: Float[Array, "K ..."], threshold: float) -> GridScore:
    extra = (None,) * (patch.ndim - 1)
    local = local[(slice(None), *extra)]
    difference = jnp.abs(local - patch)
    in_scan, in_map = local > threshold, patch > threshold
    scan_count = jnp.sum(in_scan, axis=0, dtype=jnp.int32)
    map_count = jnp.sum(in_map, axis=0, dtype=jnp.int32)
    scan_mean = jnp.sum(jnp.where(in_scan, difference, 0.0), axis=0) / jnp.maximum(scan_count, 1)
    map_mean = jnp.sum(jnp.where(in_map, difference, 0.0), axis=0) / jnp.maximum(map_count, 1)
    directions = (scan_count > 0).astype(patch.dtype) + (map_count > 0).astype(patch.dtype)
    value = (scan_mean + map_mean) / jnp.maximum(directions, 1.0)
    flat = _constant(local) | _constant(patch)
    return GridScore(value.astype(patch.dtype), ~jnp.any(in_scan), flat)


_SCORES = {"ncc": _ncc, "cmad": _cmad}


def _check_pair(local_values, map_values):
    sizes = {}
    shape = check_shape("local_values", local_values, "...", dtype="real")
    names = " ".join(f"D{i}" for i in range(len(shape)))
    check_shape("local_values", local_values, names, dtype="real", sizes=sizes)
    check_shape("map_values", map_values, names, dtype="real", sizes=sizes)
    if len(shape) == 0 or math.prod(shape) == 0:
        raise ValueError(f"local_values must hold at least one cell, got shape {shape}")
    local_values = as_float(local_values)
    return local_values.reshape(-1), as_float(map_values).astype(local_values.dtype).reshape(-1)


def ncc(local_values, map_values, threshold: float = 0.5) -> GridScore:
    """Normalised cross-correlation of two grids of the same shape (module doc), over all
    their cells: ``value`` in ``[-1, 1]``, 0 when either is constant (``flat``); ``empty``
    when no local value is above ``threshold`` (static). Maximise.

    Example:
        >>> grid = jnp.array([[0.0, 1.0], [1.0, 0.5]])
        >>> float(ncc(grid, 2.0 * grid + 3.0).value), float(ncc(grid, -grid).value)
        (1.0, -1.0)
    """
    local_values, map_values = _check_pair(local_values, map_values)
    return _ncc(local_values, map_values, _threshold(threshold))


def cmad(local_values, map_values, threshold: float = 0.5) -> GridScore:
    """Cross mean absolute difference of two grids of the same shape (module doc): the mean
    of ``|l - m|`` over the cells where ``l > threshold`` and over those where ``m >
    threshold``, averaged over the two (0 for identical grids). Minimise.

    Example:
        >>> scan = jnp.array([[0.0, 1.0], [1.0, 0.0]])
        >>> float(cmad(scan, jnp.array([[0.0, 1.0], [0.0, 0.0]])).value)  # (1/2 + 0/1) / 2
        0.25
    """
    local_values, map_values = _check_pair(local_values, map_values)
    return _cmad(local_values, map_values, _threshold(threshold))


def _local_centres(local: ValueGrid) -> Float[Array, "K 2"]:
    """Sensor-frame centres of the local grid's cells, row-major (as ``cells.reshape(-1)``)."""
    height, width = local.cells.shape
    rows, cols = jnp.meshgrid(
        jnp.arange(height, dtype=local.cells.dtype),
        jnp.arange(width, dtype=local.cells.dtype),
        indexing="ij",
    )
    centres = jnp.stack([cols + 0.5, rows + 0.5], -1).reshape(-1, 2) * local.resolution
    return geometry.transform_points(local.origin, centres)


def _base_cells(world: ValueGrid, local: ValueGrid, pose, headings: Float[Array, "A"]):
    """Integer map ``(col, row)`` ``[A, K]`` under every local cell centre at every heading,
    at ``pose``'s translation; far outside the map when the pose or origin is not finite."""
    points = _local_centres(local)
    finite = jnp.all(jnp.isfinite(pose)) & jnp.all(jnp.isfinite(local.origin))
    pose = jnp.where(jnp.isfinite(pose), pose, 0.0)
    points = jnp.where(jnp.isfinite(points), points, 0.0)
    count = headings.shape[0]
    poses = jnp.stack(
        [
            jnp.broadcast_to(pose[0], (count,)),
            jnp.broadcast_to(pose[1], (count,)),
            pose[2] + headings,
        ],
        -1,
    )
    in_map = geometry.relative_pose(world.origin[None, :], poses)  # [A, 3]
    scale = 1.0 / world.resolution
    c, s = jnp.cos(in_map[:, 2:3]), jnp.sin(in_map[:, 2:3])
    local_x, local_y = (points[:, 0] * scale)[None, :], (points[:, 1] * scale)[None, :]
    col = in_map[:, 0:1] * scale + c * local_x - s * local_y
    row = in_map[:, 1:2] * scale + s * local_x + c * local_y

    def to_int(value):
        value = jnp.where(finite, value, -_CELL_BOUND)
        return jnp.floor(jnp.clip(value, -_CELL_BOUND, _CELL_BOUND)).astype(jnp.int32)

    return to_int(col), to_int(row)


def _patches(padded, pad: int, col, row, start, size) -> Float[Array, "K X Y"]:
    """``M[row_k + start_y + j, col_k + start_x + i]`` for ``i, j < size`` (``outside``
    beyond the map), one contiguous ``[Y, X]`` slice of the padded map per local cell. With
    ``pad >= max(size)``, a slice whose start is clipped back inside the padded map lies
    wholly in the padding, as it should. (The clip is explicit: ``dynamic_slice`` would
    wrap a negative start around to the far side, into the map.)"""
    top = jnp.clip(row + start[1] + pad, 0, padded.shape[0] - size[1])
    left = jnp.clip(col + start[0] + pad, 0, padded.shape[1] - size[0])

    def patch(top, left):
        return lax.dynamic_slice(padded, (top, left), (size[1], size[0]))

    return jax.vmap(patch)(top, left).transpose(0, 2, 1)  # [K, X, Y]


@struct.dataclass
class GridMatcher:
    """NCC or CMAD matching of a local grid against a map grid over a window of candidate
    poses (module doc); build with :meth:`create`. All fields are static configuration.

    Batches of scans are a ``vmap``: ``jax.vmap(matcher.match, in_axes=(None, 0, 0))(world,
    scans, priors)`` for a :class:`ValueGrid` ``scans`` of ``[N, h, w]`` cells and ``[N, 3]``
    origins (``jax.vmap`` of :func:`rasterize_points` gives one) and ``priors [N, 3]``.

    Example:
        >>> matcher = GridMatcher.create(window=(0.5, 0.5, 0.175), metric="cmad")
        >>> world = ValueGrid(jnp.zeros((40, 40)), jnp.zeros(3), jnp.float32(0.0), 0.05)
        >>> [axis.shape for axis in matcher.candidate_offsets(world)]   # headings, x, y shifts
        [(21,), (21,), (21,)]
    """

    window: tuple = struct.field(pytree_node=False, default=_WINDOW)
    angular_step: float = struct.field(pytree_node=False, default=_DEGREE)
    metric: str = struct.field(pytree_node=False, default="ncc")
    threshold: float = struct.field(pytree_node=False, default=0.5)

    @classmethod
    def create(
        cls,
        window=_WINDOW,
        angular_step: float = _DEGREE,
        metric: str = "ncc",
        threshold: float = 0.5,
    ) -> GridMatcher:
        """Build from readable values.

        Args:
            window: half-widths ``(x, y, theta)`` of the search around the prior (metres,
                metres, radians ``<= pi``); translations step by the map's resolution,
                headings by ``angular_step`` (radians).
            metric: ``"ncc"`` (maximised) or ``"cmad"`` (minimised).
            threshold: a cell is occupied when its value is above this (CMAD's sets and the
                ``empty`` flag).
        """
        window = _check_window(window)
        if metric not in _METRICS:
            raise ValueError(f"metric must be one of {', '.join(_METRICS)}, got {metric!r}")
        return cls(
            window=window,
            angular_step=static_number("angular_step", angular_step, low=0.0, low_open=True),
            metric=metric,
            threshold=_threshold(threshold),
        )

    def candidate_offsets(self, world: ValueGrid):
        """The window's offsets from the prior: headings ``[A]`` (radians) and shifts ``[X]``,
        ``[Y]`` (int32, whole map cells along the map's axes), centred on 0."""
        world = _check_value_grid(world, "world")
        return _candidate_offsets(
            self.window, self.angular_step, world.resolution, world.cells.dtype
        )

    def place(self, world: ValueGrid, local: ValueGrid, pose) -> Float[Array, "h w"]:
        """The map resampled on the local grid placed at ``pose``: ``m_k(x)`` of the module
        doc, ``[h, w]`` as ``local.cells``.

        Args:
            world: the map, a :class:`ValueGrid` in the world frame.
            local: the local grid, a :class:`ValueGrid` in the sensor frame.
            pose: ``[3]`` sensor pose ``(x, y, theta)`` in the world.
        """
        world, local, pose = self._prepare(world, local, pose)
        col, row = _base_cells(world, local, pose, jnp.zeros(1, pose.dtype))
        padded = jnp.pad(world.cells, 1, constant_values=world.outside)
        values = _patches(padded, 1, col[0], row[0], jnp.zeros(2, jnp.int32), (1, 1))
        return values.reshape(local.cells.shape)

    def score(self, world: ValueGrid, local: ValueGrid, pose) -> GridScore:
        """NCC or CMAD of ``local`` placed at ``pose`` (arguments as :meth:`place`)."""
        values = self.place(world, local, pose).reshape(-1)
        local_values = as_float(local.cells).reshape(-1).astype(values.dtype)
        return _SCORES[self.metric](local_values, values, self.threshold)

    def score_volume(self, world: ValueGrid, local: ValueGrid, prior) -> GridScores:
        """The score of every candidate around ``prior`` (axes as :meth:`candidate_offsets`;
        arguments as :meth:`place`)."""
        return self._volume(*self._prepare(world, local, prior))

    def match(self, world: ValueGrid, local: ValueGrid, prior) -> GridMatch:
        """The best candidate of the window around ``prior`` (module doc), with the whole
        volume of scores; arguments as :meth:`place`."""
        world, local, prior = self._prepare(world, local, prior)
        scores = self._volume(world, local, prior)
        headings, shift_x, shift_y = self.candidate_offsets(world)
        every_flat = jnp.all(scores.flat)
        ranked = scores.value if self.metric == "ncc" else -scores.value
        ranked = jnp.where(scores.flat & ~every_flat, -jnp.inf, ranked).reshape(-1)
        best = jnp.argmax(ranked)
        heading, index_x, index_y = jnp.unravel_index(best, scores.value.shape)
        shift = jnp.stack([shift_x[index_x], shift_y[index_y]]).astype(prior.dtype)
        yaw = jnp.zeros(3, prior.dtype).at[2].set(world.origin[2])
        moved = geometry.transform_points(yaw, (shift * world.resolution)[None, :])[0]
        found = prior + jnp.concatenate([moved, headings[heading][None]])
        found = found.at[2].set(geometry.wrap_angle(found[2]))
        finite = jnp.all(jnp.isfinite(prior)) & jnp.all(jnp.isfinite(local.origin))
        no_match = scores.empty | every_flat | ~finite
        return GridMatch(
            pose=jnp.where(no_match, prior, found),
            score=scores.value.reshape(-1)[best],
            index=jnp.stack([heading, index_x, index_y]).astype(jnp.int32),
            scores=scores.value,
            empty=scores.empty,
            flat=every_flat,
            no_match=no_match,
        )

    def _volume(self, world: ValueGrid, local: ValueGrid, prior) -> GridScores:
        """:meth:`score_volume` of checked arguments (:meth:`_prepare`)."""
        headings, shift_x, shift_y = self.candidate_offsets(world)
        cols, rows = _base_cells(world, local, prior, headings)
        size = (len(shift_x), len(shift_y))
        pad = max(size)
        padded = jnp.pad(world.cells, pad, constant_values=world.outside)
        start = jnp.stack([shift_x[0], shift_y[0]])
        values = local.cells.reshape(-1)
        score = _SCORES[self.metric]

        def one_heading(col, row):
            result = score(values, _patches(padded, pad, col, row, start, size), self.threshold)
            return result.value, result.flat

        batch = max(1, _MAX_GATHER // (size[0] * size[1] * values.shape[0]))
        if batch >= len(headings):
            value, flat = jax.vmap(one_heading)(cols, rows)
        else:
            value, flat = lax.map(lambda args: one_heading(*args), (cols, rows), batch_size=batch)
        return GridScores(value, ~jnp.any(values > self.threshold), flat)

    def _prepare(self, world, local, pose):
        world = _check_value_grid(world, "world")
        local = _check_value_grid(local, "local")
        check_shape("pose", pose, "3", dtype="real", note="(x, y, theta)")
        if math.prod(local.cells.shape) == 0 or math.prod(world.cells.shape) == 0:
            raise ValueError(
                f"world and local grids must hold at least one cell, got shapes "
                f"{world.cells.shape} and {local.cells.shape}"
            )
        dtype = world.cells.dtype
        local = ValueGrid(
            local.cells.astype(dtype),
            local.origin.astype(dtype),
            local.outside.astype(dtype),
            local.resolution,
        )
        return world, local, as_float(pose).astype(dtype)
