"""Correlative scan matching: the pose of a laser scan against a score grid, by scoring every
candidate pose of a window around a prior (Olson, "Real-time correlative scan matching",
ICRA 2009).

A :class:`ScoreGrid` holds a log-score per cell: the likelihood field of a map
(:func:`map_score_grid`) or of earlier scans (:func:`local_score_grid`). A candidate pose
``x`` puts the end points ``p_b`` of the ``V`` valid beams into the grid; its score is their
mean log-score ``S(x) = (1 / V) sum_b g(cell(x (+) p_b))``, the likelihood-field
log-likelihood of the scan divided by ``V``.

**Candidates.** Headings ``theta_0 + a s`` (``s`` the angular step) times translations by
whole cells ``(i r, j r)`` along the grid's axes (``r`` the resolution; the world axes for a
grid of yaw 0) within the window: a static ``[A, X, Y]`` volume. The scan is rotated once
per heading and floored to cells once; each translation is then an integer shift, so a
heading's ``[X, Y]`` scores are one contiguous ``[Y, X]`` patch of cells per beam, summed.

**Multi-resolution.** The coarse level of a :class:`ScorePyramid` holds the max of the
``f x f`` block of cells that starts at each cell, so a coarse candidate (every ``f``-th
translation) scores an upper bound of the ``f x f`` translations it stands for, as in
Cartographer's fast correlative matcher (Hess et al., ICRA 2016). The ``top_k`` best coarse
candidates are scored at full resolution; if their best is at least the next coarse bound,
no other candidate can beat it, and it is the exhaustive search's answer (``optimal``).

**Covariance** (Olson 2009): the scores as unnormalised probabilities
``p(x) = exp(T V S(x))`` (``T`` a temperature), their weighted second moment about their
weighted mean over the candidates scored at full resolution, plus ``diag(r^2, r^2, s^2) /
12``, the spread of a pose within one candidate cell (so a one-candidate peak stays
invertible). A surface flat along an axis (a corridor) spreads the weight along it: a large
variance on that axis.

**Sub-cell refinement** (``refine_steps > 0``): Gauss-Newton from the best candidate on the
bicubically interpolated grid ``f``, maximising ``F(x) = sum_b f(x (+) p_b)``. With the
residuals ``rho_b^2 = g_max - f_b + eps``, ``sum_b rho_b^2 = const - F``, and the step
``(sum_b J_b J_b^T / (4 rho_b^2))^-1 (sum_b J_b) / 2`` (``J_b = df_b / dx``) lands on the
peak of a quadratic score ``-d^2 / (2 sigma^2)`` at once. The best of the fractions 1, 1/2,
1/4 and 0 of each step is kept, so ``F`` never decreases; the result stays within one
candidate step of the best candidate, and is differentiable in the ranges, beam angles and
cells.

**No match.** Fewer than ``min_points`` valid beams, or a best score less than
``min_contrast`` above the mean of the scores at full resolution, sets ``no_match`` and
returns the prior. Beams that are NaN, ``inf``, ``<= min_range`` or ``>= max_range``, or
have a non-finite angle, are not scored, and a non-finite prior scores no beam: empty,
all-max-range and NaN scans give the flag, never NaN. Shapes are checked when traced.

Example (a 4 m x 3 m room with a pillar, a scan cast from a known pose):
    >>> from jaxloc import maps, sensors
    >>> data = np.zeros((60, 80), np.int8)
    >>> data[[0, -1], :] = data[:, [0, -1]] = data[20:30, 40:44] = 100
    >>> grid = maps.OccupancyGrid.create(data, resolution=0.05)
    >>> score_grid = map_score_grid(grid, sensors.LikelihoodFieldModel.create(sigma=0.1))
    >>> beam_angles = jnp.linspace(-jnp.pi / 2, jnp.pi / 2, 181)
    >>> truth = jnp.array([1.0, 1.2, 0.3])
    >>> ranges = maps.raycast(grid, truth[None], beam_angles, 8.0)[0]    # [181]
    >>> matcher = CorrelativeScanMatcher.create(window=(0.3, 0.3, 0.1), max_range=8.0)
    >>> prior = truth + jnp.array([0.12, -0.1, 0.05])
    >>> match = matcher.match(score_grid, ranges, beam_angles, prior)
    >>> bool(match.no_match), match.covariance.shape
    (False, (3, 3))
    >>> bool(jnp.all(jnp.abs(match.pose - truth) <= jnp.array([0.05, 0.05, 0.0175])))
    True
    >>> pyramid = score_pyramid(score_grid, factor=4)                    # once per map
    >>> fast = matcher.match_multi_resolution(pyramid, ranges, beam_angles, prior)
    >>> bool(fast.optimal), bool(jnp.all(fast.pose == match.pose))
    (True, True)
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
from jaxloc.maps.distance import distance_field
from jaxloc.maps.grid import OccupancyGrid, check_grid
from jaxloc.sensors.laser import valid_beams
from jaxloc.sensors.likelihood_field import LikelihoodFieldModel

__all__ = [
    "CorrelativeScanMatcher",
    "ScanMatch",
    "ScoreGrid",
    "ScorePyramid",
    "local_score_grid",
    "map_score_grid",
    "score_pyramid",
]

_CELL_BOUND = float(1 << 22)  # cell coordinates are clipped here: far outside any grid
_MAX_GATHER = 1 << 24  # cells gathered at once; larger volumes go a few headings at a time
_REFINE_EPS = 1e-3  # eps of the refinement's residuals (log-score units)
_REFINE_FRACTIONS = (1.0, 0.5, 0.25, 0.0)
_WINDOW = (0.5, 0.5, math.radians(10.0))
_DEGREE = math.radians(1.0)


@struct.dataclass
class ScoreGrid:
    """Log-score of a beam end point per cell; build with :func:`map_score_grid` or
    :func:`local_score_grid`. Conventions are those of :class:`~jaxloc.maps.OccupancyGrid`.

    Fields:
        cells: ``[H, W]`` log-score per cell (row 0 = lowest y).
        origin: ``[3]`` world pose ``(x, y, yaw)`` of the lower-left corner of cell (0, 0).
        outside: ``[]`` log-score of an end point outside the grid.
        resolution: cell size in metres (static); also the search's translation step.
    """

    cells: Float[Array, "H W"]
    origin: Float[Array, "3"]
    outside: Float[Array, ""]
    resolution: float = struct.field(pytree_node=False, default=0.05)


@struct.dataclass
class ScorePyramid:
    """A score grid and its max-pooled coarse level; build with :func:`score_pyramid`.

    ``coarse[r + f - 1, c + f - 1]`` is the max of ``fine.cells[r:r + f, c:c + f]`` (cells
    outside the grid count as ``fine.outside``), ``[H + f - 1, W + f - 1]``; ``factor`` is
    ``f`` (static).
    """

    fine: ScoreGrid
    coarse: Float[Array, "Hc Wc"]
    factor: int = struct.field(pytree_node=False, default=4)


class ScanMatch(NamedTuple):
    """The result of a scan match.

    Fields:
        pose: ``[3]`` best pose (refined if ``refine_steps > 0``); the prior if ``no_match``.
        score: ``[]`` mean log-score per valid beam of the best candidate (0 with no beam).
        covariance: ``[3, 3]`` of ``(x, y, theta)`` from the score surface (module doc).
        no_match: ``[]`` bool, too few valid beams or no distinct peak.
        num_valid: ``[]`` int32, beams scored.
        optimal: ``[]`` bool, the best candidate is provably the window's best (always for
            the exhaustive search).
    """

    pose: Float[Array, "3"]
    score: Float[Array, ""]
    covariance: Float[Array, "3 3"]
    no_match: Bool[Array, ""]
    num_valid: Int[Array, ""]
    optimal: Bool[Array, ""]


class _Scan(NamedTuple):
    valid: Bool[Array, "B"]
    num_valid: Int[Array, ""]
    ranges: Float[Array, "B"]  # 0 where not valid
    beam_angles: Float[Array, "B"]  # 0 where not valid
    prior: Float[Array, "3"]  # 0 where not finite


def _check_score_grid(score_grid, name: str = "score_grid") -> None:
    if not isinstance(score_grid, ScoreGrid):
        raise ValueError(
            f"{name} must be a ScoreGrid (map_score_grid or local_score_grid), "
            f"got {type(score_grid).__name__}"
        )
    check_shape(f"{name}.cells", score_grid.cells, "H W")
    check_shape(f"{name}.origin", score_grid.origin, "3", note="(x, y, yaw)")
    check_shape(f"{name}.outside", score_grid.outside, "")
    static_number(f"{name}.resolution", score_grid.resolution, low=0.0, low_open=True)


def _check_window(window) -> tuple[float, float, float]:
    """Half-widths ``(x, y, theta)`` of a search window: non-negative, ``theta <= pi``."""
    if not (isinstance(window, tuple | list) and len(window) == 3):
        raise ValueError(f"window must be (x, y, theta) half-widths, got {window!r}")
    return tuple(
        static_number(f"window[{i}]", value, low=0.0, high=None if i < 2 else math.pi)
        for i, value in enumerate(window)
    )


def _check_range_limits(min_range, max_range) -> tuple[float, float]:
    max_range = static_number("max_range", max_range, low=0.0, low_open=True, allow_inf=True)
    min_range = static_number("min_range", min_range, low=0.0)
    if min_range >= max_range:
        raise ValueError(f"min_range must be below max_range {max_range}, got {min_range}")
    return min_range, max_range


def _candidate_offsets(window, angular_step: float, resolution: float, dtype):
    """Headings ``[A]`` (``dtype``) and whole-cell shifts ``[X]``, ``[Y]`` (int32) of a
    window of half-widths ``window``, centred on 0."""
    half_x, half_y = (round(half / resolution) for half in window[:2])
    half_a = round(window[2] / angular_step)
    step = jnp.asarray(angular_step, dtype)
    return (
        jnp.arange(-half_a, half_a + 1, dtype=dtype) * step,
        jnp.arange(-half_x, half_x + 1, dtype=jnp.int32),
        jnp.arange(-half_y, half_y + 1, dtype=jnp.int32),
    )


def map_score_grid(grid: OccupancyGrid, model: LikelihoodFieldModel) -> ScoreGrid:
    """The likelihood field of a map as a score grid: ``log(w_hit N(d; 0, sigma^2) + w_rand /
    z_max)`` of ``model`` at each cell's distance ``d`` (``grid.distance``), and at the
    grid's ``max_distance`` outside it, as :class:`~jaxloc.sensors.LikelihoodFieldModel`
    scores a beam with ``interpolation="nearest"`` (its ``temperature`` is not applied).
    """
    check_grid(grid)
    if not isinstance(model, LikelihoodFieldModel):
        raise ValueError(
            f"model must be a LikelihoodFieldModel (LikelihoodFieldModel.create(sigma=...)), "
            f"got {type(model).__name__}"
        )
    outside = model.log_density_of_distance(jnp.asarray(grid.max_distance, grid.distance.dtype))
    return ScoreGrid(
        model.log_density_of_distance(grid.distance), grid.origin, outside, grid.resolution
    )


def local_score_grid(
    ranges: Float[Array, "K B"],
    beam_angles: Float[Array, "B"],
    poses: Float[Array, "K 3"],
    model: LikelihoodFieldModel,
    shape: tuple[int, int],
    resolution: float,
    center: Float[Array, "2"] = (0.0, 0.0),
    *,
    min_range: float = 0.0,
    max_range: float = math.inf,
    max_distance: float = 1.0,
) -> ScoreGrid:
    """A score grid from ``K`` earlier scans taken at ``poses``, for scan-to-scan matching.

    The end points of the valid beams (the module's beam policy) are rasterised into an
    ``[H, W] = shape`` grid of ``resolution`` centred on ``center`` (yaw 0), and each cell
    scores ``log(w_hit N(d; 0, sigma^2) + w_rand / z_max)`` of ``model`` at the distance ``d``
    from its centre to the nearest hit cell's centre (capped at ``max_distance``, also the
    value outside the grid): the log of the largest Gaussian kernel placed on the hit cells,
    so a densely sampled wall scores no higher than a sparse one.

    ``shape``, ``resolution``, ``min_range``, ``max_range`` and ``max_distance`` are static.

    Example (a wall 2 m ahead, as the previous scan; the next scan is matched against it):
        >>> from jaxloc import sensors
        >>> model = sensors.LikelihoodFieldModel.create(sigma=0.05)
        >>> beam_angles = jnp.linspace(-1.0, 1.0, 101)
        >>> ranges = 2.0 / jnp.cos(beam_angles)
        >>> previous = local_score_grid(ranges[None], beam_angles, jnp.zeros((1, 3)), model,
        ...                             shape=(100, 100), resolution=0.05, center=(2.0, 0.0))
        >>> previous.cells.shape, previous.origin
        ((100, 100), Array([-0.5, -2.5,  0. ], dtype=float32))
    """
    sizes = {}
    check_shape("ranges", ranges, "K B", dtype="real", sizes=sizes)
    check_shape("beam_angles", beam_angles, "B", dtype="real", sizes=sizes)
    check_shape("poses", poses, "K 3", note="(x, y, theta)", sizes=sizes)
    check_shape("center", center, "2", dtype="real", note="(x, y)")
    if not isinstance(model, LikelihoodFieldModel):
        raise ValueError(f"model must be a LikelihoodFieldModel, got {type(model).__name__}")
    if not (isinstance(shape, tuple | list) and len(shape) == 2):
        raise ValueError(f"shape must be (height, width), got {shape!r}")
    height, width = (static_int(f"shape[{i}]", size) for i, size in enumerate(shape))
    resolution = static_number("resolution", resolution, low=0.0, low_open=True)
    max_distance = static_number("max_distance", max_distance, low=0.0, low_open=True)
    min_range, max_range = _check_range_limits(min_range, max_range)
    ranges, beam_angles, poses = as_float(ranges), as_float(beam_angles), as_float(poses)
    valid = valid_beams(ranges, min_range, max_range, False) & jnp.isfinite(beam_angles)[None, :]
    valid = valid & jnp.all(jnp.isfinite(poses), axis=-1, keepdims=True)
    safe = jnp.where(valid, ranges, 0.0)
    angles = jnp.where(valid, beam_angles[None, :], 0.0)
    local = jnp.stack([safe * jnp.cos(angles), safe * jnp.sin(angles)], axis=-1)  # [K, B, 2]
    world = geometry.transform_points(jnp.where(jnp.isfinite(poses), poses, 0.0), local)
    corner = jnp.asarray(center, world.dtype) - jnp.array([width, height], world.dtype) * (
        resolution / 2
    )
    cells = jnp.floor((world - corner[None, None, :]) / resolution)
    inside = (cells[..., 0] >= 0) & (cells[..., 0] < width)
    inside = valid & inside & (cells[..., 1] >= 0) & (cells[..., 1] < height)
    flat = jnp.where(inside, cells[..., 1] * width + cells[..., 0], height * width)
    hits = (
        jnp.zeros(height * width, bool)
        .at[flat.reshape(-1).astype(jnp.int32)]
        .set(True, mode="drop")
    )
    distance = distance_field(hits.reshape(height, width), resolution, max_distance)
    outside = model.log_density_of_distance(jnp.asarray(max_distance, distance.dtype))
    origin = jnp.concatenate([corner, jnp.zeros(1, corner.dtype)])
    return ScoreGrid(model.log_density_of_distance(distance), origin, outside, resolution)


def score_pyramid(score_grid: ScoreGrid, factor: int = 4) -> ScorePyramid:
    """``score_grid`` with its coarse level: the max over each ``factor x factor`` block of
    cells (a sliding window, so every fine translation has its block). Build it once per map;
    ``factor`` is static (1 makes the coarse level the grid itself)."""
    _check_score_grid(score_grid)
    factor = static_int("score_pyramid factor", factor)
    pad = factor - 1
    padded = jnp.pad(score_grid.cells, pad, constant_values=score_grid.outside)
    coarse = lax.reduce_window(padded, -jnp.inf, lax.max, (factor, factor), (1, 1), "VALID").astype(
        score_grid.cells.dtype
    )
    return ScorePyramid(score_grid, coarse, factor)


def _base_cells(score_grid: ScoreGrid, scan: _Scan, headings: Float[Array, "A"]):
    """Integer ``(col, row)`` ``[A, B]`` of every end point at every heading, at the prior's
    translation (the arithmetic of the likelihood-field model's nearest-cell look-up)."""
    count = headings.shape[0]
    x, y, theta = scan.prior[0], scan.prior[1], scan.prior[2]
    poses = jnp.stack(
        [jnp.broadcast_to(x, (count,)), jnp.broadcast_to(y, (count,)), theta + headings], -1
    )
    in_grid = geometry.relative_pose(score_grid.origin[None, :], poses)
    scale = 1.0 / score_grid.resolution
    c, s = jnp.cos(in_grid[:, 2:3]), jnp.sin(in_grid[:, 2:3])
    local_x = (scan.ranges * jnp.cos(scan.beam_angles) * scale)[None, :]
    local_y = (scan.ranges * jnp.sin(scan.beam_angles) * scale)[None, :]
    col = in_grid[:, 0:1] * scale + c * local_x - s * local_y
    row = in_grid[:, 1:2] * scale + s * local_x + c * local_y

    def to_int(value):
        return jnp.floor(jnp.clip(value, -_CELL_BOUND, _CELL_BOUND)).astype(jnp.int32)

    # Computed once: XLA would otherwise fuse the trigonometry into every gather that reads it.
    return lax.optimization_barrier((to_int(col), to_int(row)))


def _planes(cells, outside, pad: int, stride: int) -> Float[Array, "f f Hp Wp"]:
    """``cells`` with ``pad`` (a multiple of ``stride``) or more cells of ``outside`` on each
    side, split into its ``stride x stride`` phases, ``planes[u, v, i, j] = padded[i stride +
    u, j stride + v]``: cells ``stride`` apart are neighbours in a phase."""
    height, width = cells.shape
    high = (-(height + 2 * pad) % stride, -(width + 2 * pad) % stride)
    padded = jnp.pad(cells, ((pad, pad + high[0]), (pad, pad + high[1])), constant_values=outside)
    rows, cols = padded.shape[0] // stride, padded.shape[1] // stride
    return padded.reshape(rows, stride, cols, stride).transpose(1, 3, 0, 2)


def _patch_sums(planes, pad: int, col, row, valid, start, size) -> Float[Array, "X Y"]:
    """``sum_b g(col_b + start_x + f i, row_b + start_y + f j)`` over the valid beams for
    ``i, j < size`` (``f`` the stride of ``planes``), read as one contiguous ``[Y, X]`` patch
    per beam: much cheaper to gather than single cells. With ``pad >= f * size``, a patch
    that ``dynamic_slice`` moves back inside the planes lies in the padding, as it should."""
    stride = planes.shape[0]
    padded_row, padded_col = row + start[1] + pad, col + start[0] + pad  # [B]

    def patch(phase_row, phase_col, top, left):
        # dynamic_slice reads a negative start from the far end (NumPy style) before it
        # clamps; a start clipped at 0 keeps a patch off the low side in the padding.
        corner = (phase_row, phase_col, jnp.maximum(top, 0), jnp.maximum(left, 0))
        return lax.dynamic_slice(planes, corner, (1, 1, size[1], size[0]))[0, 0]

    patches = jax.vmap(patch)(
        padded_row % stride, padded_col % stride, padded_row // stride, padded_col // stride
    )
    return jnp.sum(jnp.where(valid[:, None, None], patches, 0.0), axis=0).T


def _scores(planes, pad: int, cols, rows, starts, scan, size) -> Float[Array, "N X Y"]:
    """Mean scores of the ``size`` shifts from ``starts [N, 2]`` for the end-point cells
    ``cols, rows [N, B]`` (:func:`_patch_sums`), a few rows of ``N`` at a time when large."""
    sums = lambda col, row, start: _patch_sums(planes, pad, col, row, scan.valid, start, size)
    batch = max(1, _MAX_GATHER // max(1, size[0] * size[1] * cols.shape[1]))
    if batch >= cols.shape[0]:
        totals = jax.vmap(sums)(cols, rows, starts)
    else:
        totals = lax.map(lambda args: sums(*args), (cols, rows, starts), batch_size=batch)
    return totals / jnp.maximum(scan.num_valid, 1).astype(totals.dtype)


def _catmull_rom(fraction: Float[Array, "B"]) -> Float[Array, "B 4"]:
    """Weights of the cubic convolution (Catmull-Rom) of four samples around ``fraction``."""
    square, cube = fraction * fraction, fraction * fraction * fraction
    return 0.5 * jnp.stack(
        [
            -cube + 2.0 * square - fraction,
            3.0 * cube - 5.0 * square + 2.0,
            -3.0 * cube + 4.0 * square + fraction,
            cube - square,
        ],
        -1,
    )


def _bicubic(score_grid: ScoreGrid, padded, points: Float[Array, "B 2"]) -> Float[Array, "B"]:
    """The grid interpolated bicubically between cell centres at world points (``outside``
    from 1.5 cells beyond the grid); ``padded`` has 2 cells of ``outside`` around the cells.
    Not bilinear: a wall midway between two cell centres gives them equal scores, and a
    bilinear interpolant is flat between them."""
    height, width = score_grid.cells.shape
    cos, sin = jnp.cos(score_grid.origin[2]), jnp.sin(score_grid.origin[2])
    dx, dy = points[:, 0] - score_grid.origin[0], points[:, 1] - score_grid.origin[1]
    # Coordinates in padded cells, 0 at the centre of padded cell 0.
    u = jnp.clip((cos * dx + sin * dy) / score_grid.resolution + 1.5, 1.0, width + 2.0)
    v = jnp.clip((cos * dy - sin * dx) / score_grid.resolution + 1.5, 1.0, height + 2.0)
    col = jnp.clip(jnp.floor(u), 1, width + 1).astype(jnp.int32)
    row = jnp.clip(jnp.floor(v), 1, height + 1).astype(jnp.int32)
    patches = jax.vmap(lambda r, c: lax.dynamic_slice(padded, (r - 1, c - 1), (4, 4)))(row, col)
    return jnp.einsum("bi,bij,bj->b", _catmull_rom(v - row), patches, _catmull_rom(u - col))


def _refine(score_grid: ScoreGrid, scan, start, scales, num_steps: int) -> Float[Array, "3"]:
    """Gauss-Newton on the interpolated grid from ``start`` (module doc), within ``scales``."""
    points = jnp.stack(
        [scan.ranges * jnp.cos(scan.beam_angles), scan.ranges * jnp.sin(scan.beam_angles)], -1
    )
    weights = scan.valid.astype(points.dtype)
    padded = jnp.pad(score_grid.cells, 2, constant_values=score_grid.outside)
    best_cell = jnp.maximum(jnp.max(score_grid.cells), score_grid.outside)
    fractions = jnp.asarray(_REFINE_FRACTIONS, points.dtype)[:, None]

    def point_scores(pose):
        return _bicubic(score_grid, padded, geometry.transform_points(pose, points))

    def step(pose, _):
        jac = jax.jacfwd(point_scores)(pose) * scales[None, :]  # [B, 3], per candidate step
        # Cubic interpolation may overshoot the largest cell a little.
        spread = 4.0 * (jnp.maximum(best_cell - point_scores(pose), 0.0) + _REFINE_EPS)
        curvature = jac.T @ (jac * (weights / spread)[:, None])
        damped = curvature + 1e-3 * jnp.diag(jnp.diag(curvature)) + 1e-6 * jnp.eye(3)
        move = jnp.clip(jnp.linalg.solve(damped, 0.5 * weights @ jac), -1.0, 1.0) * scales
        trials = pose[None, :] + fractions * move[None, :]
        totals = jax.vmap(lambda trial: weights @ point_scores(trial))(trials)
        return trials[jnp.argmax(totals)], None

    refined, _ = lax.scan(step, start, None, length=num_steps)
    offset = jnp.clip(refined - start, -scales, scales)
    return jnp.concatenate([start[:2] + offset[:2], geometry.wrap_angle(start[2:] + offset[2:])])


@struct.dataclass
class CorrelativeScanMatcher:
    """Exhaustive and multi-resolution correlative scan matching (module doc); build with
    :meth:`create`. All fields are static configuration.

    Batches of scans are a ``vmap``: ``jax.vmap(matcher.match, in_axes=(None, 0, None, 0))(
    score_grid, ranges, beam_angles, priors)`` for ``ranges [N, B]`` and ``priors [N, 3]``.

    Example:
        >>> matcher = CorrelativeScanMatcher.create(window=(0.5, 0.5, 0.175), refine_steps=5)
        >>> grid = ScoreGrid(jnp.zeros((40, 40)), jnp.zeros(3), jnp.float32(-5.0), 0.05)
        >>> [axis.shape for axis in matcher.candidate_offsets(grid)]   # headings, x, y shifts
        [(21,), (21,), (21,)]
    """

    window: tuple = struct.field(pytree_node=False, default=_WINDOW)
    angular_step: float = struct.field(pytree_node=False, default=_DEGREE)
    min_range: float = struct.field(pytree_node=False, default=0.0)
    max_range: float = struct.field(pytree_node=False, default=math.inf)
    min_points: int = struct.field(pytree_node=False, default=10)
    min_contrast: float = struct.field(pytree_node=False, default=0.05)
    temperature: float = struct.field(pytree_node=False, default=1.0)
    top_k: int = struct.field(pytree_node=False, default=16)
    refine_steps: int = struct.field(pytree_node=False, default=0)

    @classmethod
    def create(
        cls,
        window=_WINDOW,
        angular_step: float = _DEGREE,
        min_range: float = 0.0,
        max_range: float = math.inf,
        min_points: int = 10,
        min_contrast: float = 0.05,
        temperature: float = 1.0,
        top_k: int = 16,
        refine_steps: int = 0,
    ) -> CorrelativeScanMatcher:
        """Build from readable values.

        Args:
            window: half-widths ``(x, y, theta)`` of the search around the prior (metres,
                metres, radians ``<= pi``); translations step by the score grid's
                resolution, headings by ``angular_step`` (radians).
            min_range, max_range: beams outside ``(min_range, max_range)`` are not scored.
            min_points: fewer valid beams give ``no_match``.
            min_contrast: a best score less than this above the mean score (log units per
                beam) gives ``no_match``.
            temperature: ``T`` of the covariance's weights ``exp(T V S)``.
            top_k: coarse candidates scored at full resolution by
                :meth:`match_multi_resolution`.
            refine_steps: Gauss-Newton steps of sub-cell refinement (0: none).
        """
        window = _check_window(window)
        min_range, max_range = _check_range_limits(min_range, max_range)
        return cls(
            window=window,
            angular_step=static_number("angular_step", angular_step, low=0.0, low_open=True),
            min_range=min_range,
            max_range=max_range,
            min_points=static_int("min_points", min_points),
            min_contrast=static_number("min_contrast", min_contrast, low=0.0),
            temperature=static_number("temperature", temperature, low=0.0, low_open=True),
            top_k=static_int("top_k", top_k),
            refine_steps=static_int("refine_steps", refine_steps, minimum=0),
        )

    def candidate_offsets(self, score_grid: ScoreGrid):
        """The window's offsets from the prior: headings ``[A]`` (radians) and shifts ``[X]``,
        ``[Y]`` (int32, whole cells along the grid's axes), centred on 0."""
        _check_score_grid(score_grid)
        return _candidate_offsets(
            self.window, self.angular_step, score_grid.resolution, score_grid.cells.dtype
        )

    def score_volume(self, score_grid, ranges, beam_angles, prior) -> Float[Array, "A X Y"]:
        """Mean log-score of every candidate (axes as :meth:`candidate_offsets`).

        Args:
            score_grid: a :class:`ScoreGrid`.
            ranges: ``[B]`` metres (no return as ``inf``); beam_angles: ``[B]`` radians in
                the sensor frame; prior: ``[3]`` sensor pose ``(x, y, theta)`` in the world.
        """
        scan = self._prepare(score_grid, ranges, beam_angles, prior)
        return self._volume(score_grid, scan, *self.candidate_offsets(score_grid))

    def match(self, score_grid: ScoreGrid, ranges, beam_angles, prior) -> ScanMatch:
        """The best candidate of the whole window (arguments as :meth:`score_volume`)."""
        scan = self._prepare(score_grid, ranges, beam_angles, prior)
        headings, shift_x, shift_y = self.candidate_offsets(score_grid)
        scores = self._volume(score_grid, scan, headings, shift_x, shift_y).reshape(-1)
        index = jnp.meshgrid(jnp.arange(headings.shape[0]), shift_x, shift_y, indexing="ij")
        candidates = [axis.reshape(-1) for axis in index]
        best = jnp.argmax(scores)
        return self._finish(score_grid, scan, prior, scores, candidates, headings, best, True)

    def match_multi_resolution(self, pyramid: ScorePyramid, ranges, beam_angles, prior):
        """The best of the ``top_k`` best coarse candidates' ``f x f`` translations at full
        resolution (module doc), a :class:`ScanMatch`; ``optimal`` says whether it is the
        window's best. Arguments as :meth:`score_volume`, with the grid's pyramid."""
        if not isinstance(pyramid, ScorePyramid):
            raise ValueError(
                f"pyramid must be a ScorePyramid (score_pyramid), got {type(pyramid).__name__}"
            )
        fine, factor = pyramid.fine, static_int("pyramid.factor", pyramid.factor)
        scan = self._prepare(fine, ranges, beam_angles, prior)
        coarse = tuple(size + factor - 1 for size in fine.cells.shape)
        if check_shape("pyramid.coarse", pyramid.coarse, "H W") != coarse:
            raise ValueError(
                f"pyramid.coarse must have shape {coarse} (score_pyramid of pyramid.fine), "
                f"got {tuple(pyramid.coarse.shape)}"
            )
        headings, shift_x, shift_y = self.candidate_offsets(fine)
        cols, rows = _base_cells(fine, scan, headings)
        coarse_x, coarse_y = shift_x[::factor], shift_y[::factor]
        size = (coarse_x.shape[0], coarse_y.shape[0])
        pad = factor * max(size)
        planes = _planes(pyramid.coarse, fine.outside, pad, factor)
        starts = jnp.broadcast_to(jnp.stack([shift_x[0], shift_y[0]]), (headings.shape[0], 2))
        bounds = _scores(
            planes, pad, cols + factor - 1, rows + factor - 1, starts, scan, size
        ).reshape(-1)
        num_refined = min(self.top_k, bounds.shape[0])
        top_bounds, top = lax.top_k(bounds, min(num_refined + 1, bounds.shape[0]))
        heading, block_x, block_y = jnp.unravel_index(top[:num_refined], (len(headings),) + size)
        starts = jnp.stack([coarse_x[block_x], coarse_y[block_y]], -1)  # [K, 2]
        planes = _planes(fine.cells, fine.outside, factor, 1)
        block = (factor, factor)
        scores = _scores(planes, factor, cols[heading], rows[heading], starts, scan, block)
        within = jnp.arange(factor, dtype=jnp.int32)
        sub_x = starts[:, 0:1] + within[None, :]  # [K, f]
        sub_y = starts[:, 1:2] + within[None, :]
        in_window = (sub_x <= shift_x[-1])[:, :, None] & (sub_y <= shift_y[-1])[:, None, :]
        scores = jnp.where(in_window, scores, -jnp.inf).reshape(-1)
        shape = (num_refined, factor, factor)
        candidates = [
            jnp.broadcast_to(axis, shape).reshape(-1)
            for axis in (heading[:, None, None], sub_x[:, :, None], sub_y[:, None, :])
        ]
        # Ties go to the first candidate in the order of the exhaustive volume, as its argmax.
        order = (candidates[0] * len(shift_x) + candidates[1] - shift_x[0]) * len(shift_y)
        order = order + candidates[2] - shift_y[0]
        best_score = jnp.max(scores)
        best = jnp.argmin(jnp.where(scores == best_score, order, jnp.iinfo(jnp.int32).max))
        optimal = best_score >= top_bounds[-1] if num_refined < len(bounds) else True
        return self._finish(fine, scan, prior, scores, candidates, headings, best, optimal)

    def refine(self, score_grid: ScoreGrid, ranges, beam_angles, pose) -> Float[Array, "3"]:
        """``pose`` after ``refine_steps`` Gauss-Newton steps on the interpolated grid, moved
        at most one candidate step per axis (module doc); arguments as :meth:`score_volume`.
        """
        scan = self._prepare(score_grid, ranges, beam_angles, pose)
        return self._refine(score_grid, scan, scan.prior)

    def _prepare(self, score_grid, ranges, beam_angles, prior) -> _Scan:
        _check_score_grid(score_grid)
        sizes = {}
        check_shape("ranges", ranges, "B", dtype="real", sizes=sizes)
        check_shape("beam_angles", beam_angles, "B", dtype="real", sizes=sizes)
        check_shape("prior", prior, "3", note="(x, y, theta)")
        ranges, beam_angles, prior = as_float(ranges), as_float(beam_angles), as_float(prior)
        valid = valid_beams(ranges, self.min_range, self.max_range, False)
        valid = valid & jnp.isfinite(beam_angles) & jnp.all(jnp.isfinite(prior))
        return _Scan(
            valid,
            jnp.sum(valid, dtype=jnp.int32),
            jnp.where(valid, ranges, 0.0),
            jnp.where(valid, beam_angles, 0.0),
            jnp.where(jnp.isfinite(prior), prior, 0.0),
        )

    def _volume(self, score_grid, scan, headings, shift_x, shift_y) -> Float[Array, "A X Y"]:
        cols, rows = _base_cells(score_grid, scan, headings)
        size = (len(shift_x), len(shift_y))
        planes = _planes(score_grid.cells, score_grid.outside, max(size), 1)
        starts = jnp.broadcast_to(jnp.stack([shift_x[0], shift_y[0]]), (len(headings), 2))
        return _scores(planes, max(size), cols, rows, starts, scan, size)

    def _refine(self, score_grid, scan, start):
        if self.refine_steps == 0:
            return start
        resolution = score_grid.resolution
        scales = jnp.asarray([resolution, resolution, self.angular_step], start.dtype)
        return _refine(score_grid, scan, start, scales, self.refine_steps)

    def _finish(self, score_grid, scan, prior, scores, candidates, headings, best, optimal):
        """The match from the full-resolution ``scores [N]`` of the ``candidates`` (heading
        index, x shift, y shift; ``[N]`` each)."""
        heading, shift_x, shift_y = candidates
        resolution = score_grid.resolution
        shifts = jnp.stack([shift_x, shift_y], -1).astype(scores.dtype) * resolution
        # The shifts run along the grid's axes: rotated by its yaw into the world.
        yaw = jnp.zeros_like(score_grid.origin).at[2].set(score_grid.origin[2])
        offsets = jnp.concatenate(
            [geometry.transform_points(yaw, shifts), headings[heading][:, None]], -1
        )
        best_score = scores[best]
        scored = jnp.isfinite(scores)
        mean_score = jnp.sum(jnp.where(scored, scores, 0.0)) / jnp.maximum(jnp.sum(scored), 1)
        distinct = best_score - mean_score >= self.min_contrast
        no_match = (scan.num_valid < self.min_points) | ~distinct

        log_weights = self.temperature * scan.num_valid * (scores - best_score)
        weights = jnp.exp(jnp.where(scored, log_weights, -jnp.inf))
        weights = weights / jnp.sum(weights)
        centred = offsets - (weights @ offsets)[None, :]
        cell = jnp.asarray([resolution, resolution, self.angular_step], scores.dtype)
        covariance = (centred * weights[:, None]).T @ centred + jnp.diag(cell**2 / 12.0)

        found = scan.prior + offsets[best]
        found = found.at[2].set(geometry.wrap_angle(found[2]))
        found = self._refine(score_grid, scan, found)
        return ScanMatch(
            pose=jnp.where(no_match, as_float(prior).astype(found.dtype), found),
            score=best_score,
            covariance=covariance,
            no_match=no_match,
            num_valid=scan.num_valid,
            optimal=jnp.asarray(optimal),
        )
