"""Visual MCL over a topological visual map (Schenderlein et al. 2007).

The map is a set of reference places about 2 m apart, each with the panorama taken
there. A panorama is stored as its **column histograms** ``[W, bins]``: the gradient
orientation histogram (Sobel gradients, magnitude-weighted votes, 16 bins) of every
column on its own (:func:`column_histograms`). Summing columns gives the histogram of
any range of bearings, so a feature can be cut into segments for any heading:

- Column ``j`` of a panorama taken at heading ``theta`` looks along the world bearing
  ``theta + 2 pi j / W``. **World segment** ``i`` (of ``S``) holds the world bearings
  of columns ``[i W / S, (i + 1) W / S)`` of a panorama taken at heading 0, i.e. the
  column coordinates ``[i W / S - c, (i + 1) W / S - c)`` with ``c = theta W / (2 pi)``
  of a panorama taken at ``theta``, column ``j`` covering ``[j, j + 1)``.
- :func:`world_segment_histograms` sums those ranges with a circular cumulative sum over
  the columns; a fractional ``c`` takes the matching fraction of the boundary columns
  (linear interpolation of the cumulative sum), so the features are piecewise linear,
  and differentiable, in ``theta``. For ``c`` an integer and ``S`` dividing ``W``
  they are exactly ``gradient_orientation_histogram(rotate_panorama(P, -theta), bins, S)``
  (the panorama turned to heading 0), up to float rounding.

Comparing the query's world-frame segments with a reference's world-frame segments
makes the particle's heading observable (a wrong heading compares the wrong bearings),
which is what lets MCL estimate the heading from an omnidirectional camera.

:class:`AppearanceModel` (a sensor model for :func:`jaxloc.filters.particle_filter`)
scores a particle ``(x, y, theta)``: the query's world segments at heading ``theta``,
each normalised to sum 1 (``normalize=True``: a global change of image contrast, such
as a lighting gain, then cancels), against those of the reference nearest to
``(x, y)``, by the chi-square distance per segment (paper eq. 1),

    d = sum_{r < k} w_r d_(r),     log p(z | x) = -d / tau,

with ``d_(0) <= d_(1) <= ...`` the segment distances in increasing order: ``k = 3`` of
``S = 6`` is the paper's occlusion-robust rule (segments hidden by people have the
largest distances and are left out), ``k = S`` sums them all. ``tau`` (stored as
``log_temperature``) and the rank weights ``w_r = k softmax(segment_logits)_r`` are
learnable. The weights always sum to ``k`` (logits 0 give all ones, the paper's plain
sum), so their overall scale stays ``tau``'s and the two are identifiable. The weights
are per rank, not per bearing: the world segments point in fixed compass directions, so
a weight per segment would be a property of the map, whereas a weight per rank says how
much the worst-matching (most likely occluded) segments are trusted.

``interpolate=True`` is the differentiable variant: instead of the single nearest
node, the segment-summed distance is averaged over the ``K`` nearest references with
Gaussian kernel weights in position, ``g_j = exp(-|p - p_j|^2 / (2 h^2))``, taken
relative to the ``(K + 1)``-th nearest (``w_j`` proportional to ``g_j - g_(K+1)``) so
that the weights, and so the likelihood, are continuous as the set of neighbours
changes; the likelihood then has a gradient with respect to the particle's position.

A heading can also be read from two panoramas directly: :func:`estimate_rotation` finds
the circular column shift that best aligns a query with a reference (chi-square or
correlation), :func:`soft_estimate_rotation` its differentiable soft-argmin.

:func:`histogram_log_likelihood` turns any histogram distance ``d`` (e.g. a summed L1
distance between colour histograms, :mod:`jaxloc.features.histograms`) into the
log-likelihood ``-d / tau`` of the same form, for place recognition over a database.

Cost: a filter step costs ``O(W bins)`` for the query's cumulative sum, ``O(N M)`` for
the nearest references (a grid look-up of ``M`` candidates per particle, exact inside
the map's grid; see :class:`VisualMap`) and ``O(N S bins)`` (times ``K`` when
interpolating) for the features and distances: it depends neither on the number of
references ``R`` nor on the panorama's height or the image pipeline.

Example:
    >>> from jaxloc.vision.camera import rotate_panorama
    >>> rng = np.random.default_rng(0)
    >>> panoramas = jnp.asarray(rng.uniform(size=(4, 8, 48, 3)), jnp.float32)  # [R, H, W, 3]
    >>> poses = jnp.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 2.0, 0.0], [2.0, 2.0, 0.0]])
    >>> histograms = jax.jit(jax.vmap(column_histograms))
    >>> columns = histograms(panoramas)                                     # [R, W, 16]
    >>> world = VisualMap.create(poses, columns, segments=6)
    >>> model = AppearanceModel.create(temperature=0.05, k=3, segments=6)
    >>> turned = rotate_panorama(panoramas[3], jnp.pi / 2)   # at reference 3, turned left
    >>> query = histograms(turned[None])[0]                                 # [W, 16]
    >>> particles = jnp.array([[2.0, 2.0, jnp.pi / 2], [2.0, 2.0, 0.0], [0.0, 0.0, jnp.pi / 2]])
    >>> log_lik = jax.jit(model.log_likelihood)(query, particles, world)    # [N]
    >>> [round(float(v), 1) for v in log_lik - log_lik.max()]    # the right place and heading
    [0.0, -14.9, -17.2]
    >>> round(float(estimate_rotation(query, world.column_histograms[3])), 4)   # pi / 2
    1.5708
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from jaxtyping import Array, Float, Int

from jaxloc._validation import check_shape, concrete, static_int, static_number
from jaxloc.features.histograms import chi_square_distance, gradient_orientation_histogram
from jaxloc.geometry import circular_mean, wrap_angle

__all__ = [
    "AppearanceModel",
    "VisualMap",
    "column_histograms",
    "estimate_rotation",
    "histogram_log_likelihood",
    "rotation_scores",
    "soft_estimate_rotation",
    "world_segment_histograms",
]

_TWO_PI = 2.0 * math.pi
_ROTATION_METHODS = ("chi_square", "correlation")


def _default_float():
    return jax.dtypes.canonicalize_dtype(np.float64)


def _check_columns(name: str, columns, bins: int | None = None) -> Array:
    columns = jnp.asarray(columns)
    if columns.ndim != 2 or columns.shape[0] < 1 or columns.shape[1] < 1:
        raise ValueError(f"{name} must have shape [W, bins], got {tuple(columns.shape)}")
    if bins is not None and columns.shape[1] != bins:
        raise ValueError(f"{name} must have {bins} bins (shape [W, {bins}]), got {columns.shape}")
    if not jnp.issubdtype(columns.dtype, jnp.floating):
        columns = columns.astype(jnp.float32)
    return columns


# --------------------------------------------------------------------------- features


def column_histograms(
    panorama: Float[Array, "H W 3"],
    bins: int = 16,
    soft: bool = False,
    bandwidth: float | None = None,
) -> Float[Array, "W bins"]:
    """Gradient orientation histogram of every column of a panorama, ``[W, bins]``.

    ``gradient_orientation_histogram(panorama, bins, segments=W)``: Sobel gradients with
    the panorama's columns wrapping around (so a turn of the robot by whole columns
    rolls these rows exactly), each pixel voting for its orientation bin with its
    gradient magnitude. ``soft=True`` uses triangular kernel votes (differentiable
    w.r.t. the image). Summing rows gives the paper's segment histograms.
    """
    panorama = jnp.asarray(panorama)
    if panorama.ndim not in (2, 3):
        raise ValueError(
            f"column_histograms panorama must be [H, W] or [H, W, 3], got {tuple(panorama.shape)}"
        )
    bins = static_int("column_histograms bins", bins)
    return gradient_orientation_histogram(
        panorama, bins, segments=panorama.shape[1], soft=soft, bandwidth=bandwidth
    )


def _cumulative(columns: Float[Array, "W B"]) -> Float[Array, "W+1 B"]:
    zero = jnp.zeros((1, columns.shape[1]), columns.dtype)
    return jnp.concatenate([zero, jnp.cumsum(columns, axis=0)], axis=0)


def _cumulative_at(cumulative, columns, x: Float[Array, "*P"]) -> Float[Array, "*P B"]:
    """The periodic cumulative sum ``F(x) = sum of the columns over [0, x)`` (column ``j``
    spread evenly over ``[j, j + 1)``), for real ``x``; ``F(x + W) = F(x) + total``."""
    width = columns.shape[0]
    wraps = jnp.floor(x / width)
    local = x - wraps * width
    index = jnp.clip(jnp.floor(local), 0, width - 1).astype(jnp.int32)
    fraction = local - index.astype(local.dtype)
    total = cumulative[width].reshape((1,) * x.ndim + (-1,))
    return wraps[..., None] * total + cumulative[index] + fraction[..., None] * columns[index]


def _world_segments(cumulative, columns, headings, segments: int):
    """World-segment histograms ``[*P, S, B]`` for headings ``[*P]`` (no checks)."""
    width = columns.shape[0]
    dtype = jnp.promote_types(columns.dtype, jnp.asarray(headings).dtype)
    shift = jnp.asarray(headings, dtype) * (width / _TWO_PI)
    edges = jnp.arange(segments + 1, dtype=dtype) * (width / segments)
    boundaries = edges.reshape((1,) * shift.ndim + (-1,)) - shift[..., None]  # [*P, S + 1]
    values = _cumulative_at(cumulative.astype(dtype), columns.astype(dtype), boundaries)
    return values[..., 1:, :] - values[..., :-1, :]


def world_segment_histograms(
    columns: Float[Array, "W B"],
    headings: Float[Array, "*P"],
    segments: int = 6,
) -> Float[Array, "*P S B"]:
    """The ``segments`` world-frame segment histograms of a panorama taken at each heading.

    Segment ``i`` sums the column histograms over the column coordinates
    ``[i W / S - c, (i + 1) W / S - c)``, ``c = heading W / (2 pi)`` (module docstring):
    a circular cumulative sum, linear in the fraction of a boundary column. Piecewise
    linear, and so differentiable almost everywhere, in ``headings`` and linear in
    ``columns``. For integer ``c`` and ``S`` dividing ``W`` it equals
    ``gradient_orientation_histogram(rotate_panorama(P, -heading), bins, S)``.

    Args:
        columns: ``[W, bins]`` column histograms (:func:`column_histograms`).
        headings: robot headings (radians) of any shape ``[*P]``, e.g. particles ``[N]``.
        segments: number of world segments ``S`` (static).

    Returns:
        ``[*P, S, bins]`` (not normalised).
    """
    columns = _check_columns("world_segment_histograms columns", columns)
    segments = static_int("world_segment_histograms segments", segments)
    if segments > columns.shape[0]:
        raise ValueError(
            f"world_segment_histograms: segments={segments} exceeds the panorama width "
            f"{columns.shape[0]}"
        )
    headings = jnp.asarray(headings)
    if not jnp.issubdtype(headings.dtype, jnp.floating):
        headings = headings.astype(columns.dtype)
    return _world_segments(_cumulative(columns), columns, headings, segments)


def _normalise_segments(histograms: Float[Array, "... B"]) -> Float[Array, "... B"]:
    """Each histogram divided by its sum; an empty one stays zero (finite gradients)."""
    total = jnp.sum(histograms, axis=-1, keepdims=True)
    positive = total > 0
    return jnp.where(positive, histograms / jnp.where(positive, total, 1.0), 0.0)


# --------------------------------------------------------------------------- the map


def _lookup_table(xy: np.ndarray, cell_size: float, margin: float, count: int):
    """Origin ``[2]`` and candidates ``[GX, GY, M]`` (-1 padded, nearest first) of a grid
    over the references' bounding box grown by ``margin``: every reference that can be
    among the ``count`` nearest of some point of the cell. With ``c`` the cell centre,
    ``h`` its half-diagonal and ``d_count(c)`` the ``count``-th smallest distance from
    ``c``, a point ``p`` of the cell has ``|p - r| >= |c - r| - h`` and at least ``count``
    references within ``d_count(c) + h``, so only references with
    ``|c - r| <= d_count(c) + 2 h`` qualify."""
    low = xy.min(axis=0) - margin
    shape = np.maximum(np.ceil((xy.max(axis=0) + margin - low) / cell_size), 1).astype(int)
    if shape[0] * shape[1] > 4_000_000:
        raise ValueError(
            f"VisualMap lookup grid of {shape[0]} x {shape[1]} cells is too large: raise "
            f"cell_size (got {cell_size} m) or lower margin ({margin} m)"
        )
    axes = [low[i] + (np.arange(shape[i]) + 0.5) * cell_size for i in range(2)]
    centres = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 2)
    bound_extra = math.sqrt(2.0) * cell_size * (1.0 + 1e-6) + 1e-6
    orders, keeps = [], []
    for start in range(0, centres.shape[0], 4096):
        distance = np.linalg.norm(centres[start : start + 4096, None] - xy[None], axis=-1)
        order = np.argsort(distance, axis=1, kind="stable")
        ranked = np.take_along_axis(distance, order, axis=1)
        keeps.append(ranked <= ranked[:, count - 1 : count] + bound_extra)
        orders.append(order)
    order, keep = np.concatenate(orders), np.concatenate(keeps)
    width = int(keep.sum(axis=1).max())
    candidates = np.where(keep[:, :width], order[:, :width], -1).astype(np.int32)
    return low, candidates.reshape(shape[0], shape[1], width)


@struct.dataclass
class VisualMap:
    """A topological visual map: reference poses and their column histograms.

    Build with :meth:`create`. Fields (arrays, so the map passes through ``jit`` and
    ``vmap``):

    - ``poses`` ``[R, 3]``: where each reference panorama was taken ``(x, y, theta)``.
    - ``column_histograms`` ``[R, W, bins]``: its column histograms, robot frame.
    - ``features`` ``[R, S, bins]``: its world-frame segment histograms
      (:func:`world_segment_histograms` at the reference's heading; not normalised).
    - ``lookup_origin`` ``[2]``, ``lookup_cell_size`` ``[]`` and ``lookup``
      ``[GX, GY, M]``: a grid over the map (grown by a margin) whose cells list the
      references that can be among the ``max_neighbours`` nearest of any point in the
      cell (-1 padded), so finding the nearest references of ``N`` particles costs
      ``O(N M)`` instead of ``O(N R)`` and does not grow with the map. Exact inside the
      grid; a position outside it is looked up in the nearest border cell.
    - ``max_neighbours`` (static): the most nearest references :meth:`neighbours` returns.
    """

    poses: Float[Array, "R 3"]
    column_histograms: Float[Array, "R W B"]
    features: Float[Array, "R S B"]
    lookup_origin: Float[Array, "2"]
    lookup_cell_size: Float[Array, ""]
    lookup: Int[Array, "GX GY M"]
    max_neighbours: int = struct.field(pytree_node=False, default=5)

    @classmethod
    def create(
        cls,
        poses,
        panoramas_or_column_histograms,
        bins: int = 16,
        segments: int = 6,
        soft: bool = False,
        cell_size: float = 0.5,
        margin: float = 5.0,
        max_neighbours: int = 5,
    ) -> VisualMap:
        """Build a map, checking shapes and values (``ValueError`` naming the problem).

        Args:
            poses: ``[R, 3]`` reference poses, finite.
            panoramas_or_column_histograms: either RGB panoramas ``[R, H, W, 3]`` (their
                column histograms are computed here, with ``bins`` and ``soft``), or
                column histograms ``[R, W, bins]`` (non-negative, finite).
            bins: orientation bins.
            segments: world segments ``S`` of the stored features (must match the
                :class:`AppearanceModel`'s ``segments``).
            soft: soft orientation binning when panoramas are given.
            cell_size: lookup grid cell (metres); smaller cells list fewer candidates.
            margin: the grid extends this far (metres) beyond the references.
            max_neighbours: nearest references the grid supports (the interpolating
                model needs ``num_neighbours + 1``).
        """
        bins = static_int("VisualMap bins", bins)
        segments = static_int("VisualMap segments", segments)
        cell_size = static_number("VisualMap cell_size", cell_size, low=0.0, low_open=True)
        margin = float(margin)
        if not (math.isfinite(margin) and margin >= 0.0):
            raise ValueError(f"VisualMap margin must be a number >= 0, got {margin!r}")
        max_neighbours = static_int("VisualMap max_neighbours", max_neighbours)
        pose_array = np.asarray(poses, dtype=np.float64)
        if pose_array.ndim != 2 or pose_array.shape[1] != 3 or pose_array.shape[0] < 1:
            raise ValueError(
                f"VisualMap poses must have shape [R, 3] with R >= 1, got {pose_array.shape}"
            )
        if not np.all(np.isfinite(pose_array)):
            raise ValueError("VisualMap poses must be finite (found NaN or inf)")
        count = pose_array.shape[0]
        data = jnp.asarray(panoramas_or_column_histograms)
        if data.ndim == 4:
            if data.shape[-1] != 3:
                raise ValueError(
                    f"VisualMap panoramas must have shape [R, H, W, 3], got {tuple(data.shape)}"
                )
            if data.shape[0] != count:
                raise ValueError(
                    f"VisualMap: {data.shape[0]} panoramas for {count} poses (need one each)"
                )
            columns = jax.vmap(lambda p: column_histograms(p, bins, soft=soft))(data)
        elif data.ndim == 3:
            if data.shape[0] != count:
                raise ValueError(
                    f"VisualMap: {data.shape[0]} column histograms for {count} poses "
                    "(need one each)"
                )
            if data.shape[2] != bins:
                raise ValueError(
                    f"VisualMap column histograms must have shape [R, W, bins={bins}], got "
                    f"{tuple(data.shape)} (pass RGB panoramas as [R, H, W, 3])"
                )
            columns = data if jnp.issubdtype(data.dtype, jnp.floating) else data.astype(float)
        else:
            raise ValueError(
                "VisualMap needs panoramas [R, H, W, 3] or column histograms [R, W, bins], "
                f"got shape {tuple(data.shape)}"
            )
        values = np.asarray(columns)
        if not np.all(np.isfinite(values)):
            raise ValueError("VisualMap column histograms must be finite (found NaN or inf)")
        if np.any(values < 0):
            raise ValueError(
                f"VisualMap column histograms must be non-negative, got min {values.min():g}"
            )
        width = columns.shape[1]
        if segments > width:
            raise ValueError(f"VisualMap segments={segments} exceeds the panorama width {width}")
        dtype = columns.dtype
        pose_values = jnp.asarray(pose_array, dtype)
        features = jax.vmap(
            lambda c, heading: _world_segments(_cumulative(c), c, heading, segments)
        )(columns, pose_values[:, 2])
        supported = min(max_neighbours, count)
        origin, lookup = _lookup_table(pose_array[:, :2], cell_size, margin, supported)
        return cls(
            pose_values,
            columns,
            features,
            jnp.asarray(origin, dtype),
            jnp.asarray(cell_size, dtype),
            jnp.asarray(lookup),
            supported,
        )

    @property
    def num_references(self) -> int:
        return self.poses.shape[0]

    @property
    def segments(self) -> int:
        return self.features.shape[1]

    @property
    def bins(self) -> int:
        return self.features.shape[2]

    @property
    def width(self) -> int:
        return self.column_histograms.shape[1]

    def squared_distances(self, positions: Float[Array, "N 2"]) -> Float[Array, "N R"]:
        """Squared distances from each position to every reference (brute force)."""
        positions = jnp.asarray(positions)
        difference = positions[:, None, :] - self.poses[None, :, :2].astype(positions.dtype)
        return jnp.sum(difference * difference, axis=-1)

    def _candidates(self, positions):
        positions = jnp.asarray(positions)
        if positions.ndim != 2 or positions.shape[1] != 2:
            raise ValueError(f"positions must have shape [N, 2], got {tuple(positions.shape)}")
        origin = self.lookup_origin.astype(positions.dtype)
        cell = jnp.floor((positions - origin[None, :]) / self.lookup_cell_size)
        cell = jax.lax.stop_gradient(cell).astype(jnp.int32)
        column = jnp.clip(cell[:, 0], 0, self.lookup.shape[0] - 1)
        row = jnp.clip(cell[:, 1], 0, self.lookup.shape[1] - 1)
        candidates = self.lookup[column, row]  # [N, M]
        reference = self.poses[jnp.maximum(candidates, 0), :2].astype(positions.dtype)
        squared = jnp.sum(jnp.square(positions[:, None, :] - reference), axis=-1)
        return candidates, jnp.where(candidates >= 0, squared, jnp.inf)

    def nearest(self, positions: Float[Array, "N 2"]) -> Int[Array, "N"]:
        """Index of the reference nearest to each position ``[N, 2]`` (grid look-up)."""
        candidates, squared = self._candidates(positions)
        best = jnp.argmin(squared, axis=1)
        return jnp.take_along_axis(candidates, best[:, None], axis=1)[:, 0]

    def neighbours(
        self, positions: Float[Array, "N 2"], count: int
    ) -> tuple[Int[Array, "N count"], Float[Array, "N count"]]:
        """The ``count`` nearest references of each position, nearest first: indices and
        squared distances (differentiable w.r.t. the positions)."""
        count = static_int("neighbours count", count)
        if count > self.max_neighbours:
            raise ValueError(
                f"neighbours count={count} exceeds the map's max_neighbours="
                f"{self.max_neighbours} (build the VisualMap with max_neighbours >= {count})"
            )
        candidates, squared = self._candidates(positions)
        negative, best = jax.lax.top_k(-squared, count)
        return jnp.take_along_axis(candidates, best, axis=1), -negative


# --------------------------------------------------------------------------- the model


@struct.dataclass
class AppearanceModel:
    """Gradient-orientation-histogram likelihood of a panorama against a :class:`VisualMap`.

    ``log p(z | x) = -d / tau`` with ``d`` the rank-weighted sum of the ``k`` smallest
    world-segment chi-square distances to the nearest reference (or the kernel-weighted
    average over the ``num_neighbours`` nearest with ``interpolate=True``); see the
    module docstring. Build with :meth:`create`.

    Fields:
        log_temperature: ``[]`` log of ``tau``.
        segment_logits: ``[k]`` logits of the rank weights ``k softmax(logits)`` of the
            kept segment distances (smallest first); zeros = the paper's plain sum.
        log_bandwidth: ``[]`` log of the interpolation kernel width ``h`` (metres).
        k, segments, interpolate, num_neighbours, normalize: static configuration.

    Example:
        >>> columns = jnp.asarray(np.random.default_rng(0).uniform(size=(2, 48, 16)), jnp.float32)
        >>> visual_map = VisualMap.create(jnp.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0]]),
        ...                               columns, segments=6)     # [R, 3] poses, [R, W, bins]
        >>> model = AppearanceModel.create(temperature=0.05, k=3, segments=6)
        >>> particles = jnp.array([[3.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
        >>> log_lik = jax.jit(model.log_likelihood)(columns[1], particles, visual_map)  # [N]
        >>> [round(float(v), 1) for v in log_lik - log_lik.max()]    # [N]: at reference 1 best
        [0.0, -1.7]
    """

    log_temperature: Float[Array, ""]
    segment_logits: Float[Array, "k"]
    log_bandwidth: Float[Array, ""]
    k: int = struct.field(pytree_node=False, default=3)
    segments: int = struct.field(pytree_node=False, default=6)
    interpolate: bool = struct.field(pytree_node=False, default=False)
    num_neighbours: int = struct.field(pytree_node=False, default=4)
    normalize: bool = struct.field(pytree_node=False, default=True)

    @classmethod
    def create(
        cls,
        temperature: float = 0.05,
        k: int = 3,
        segments: int = 6,
        interpolate: bool = False,
        bandwidth: float = 1.0,
        num_neighbours: int = 4,
        segment_weights=None,
        normalize: bool = True,
    ) -> AppearanceModel:
        """Build from readable values (each checked; ``ValueError`` names the field).

        Args:
            temperature: ``tau > 0`` of ``exp(-d / tau)``.
            k: how many of the smallest segment distances are summed, ``1 <= k <= S``
                (3 of 6 in the paper; ``k = segments`` sums all).
            segments: world segments ``S`` (6 in the paper).
            interpolate: kernel interpolation between the ``num_neighbours`` nearest
                references instead of the single nearest.
            bandwidth: kernel width ``h`` in metres (used with ``interpolate``).
            num_neighbours: ``K >= 1`` references interpolated.
            segment_weights: ``k`` positive rank weights (default all ones), rescaled to
                sum to ``k`` (their overall scale is ``tau``'s).
            normalize: normalise each segment histogram to sum 1 before comparing.
        """
        temperature = static_number(
            "AppearanceModel temperature", temperature, low=0.0, low_open=True
        )
        segments = static_int("AppearanceModel segments", segments)
        k = static_int("AppearanceModel k", k)
        if k > segments:
            raise ValueError(f"AppearanceModel k={k} exceeds segments={segments}")
        bandwidth = static_number("AppearanceModel bandwidth", bandwidth, low=0.0, low_open=True)
        num_neighbours = static_int("AppearanceModel num_neighbours", num_neighbours)
        dtype = _default_float()
        if segment_weights is None:
            logits = jnp.zeros((k,), dtype)
        else:
            weights = np.asarray(segment_weights, dtype=np.float64)
            if weights.shape != (k,):
                raise ValueError(
                    f"AppearanceModel segment_weights must have k={k} values, got shape "
                    f"{weights.shape}"
                )
            if not np.all(np.isfinite(weights)) or np.any(weights <= 0):
                raise ValueError(
                    f"AppearanceModel segment_weights must be positive, got {weights.tolist()}"
                )
            logits = jnp.asarray(np.log(weights) - np.mean(np.log(weights)), dtype)
        return cls(
            log_temperature=jnp.asarray(math.log(temperature), dtype),
            segment_logits=logits,
            log_bandwidth=jnp.asarray(math.log(bandwidth), dtype),
            k=k,
            segments=segments,
            interpolate=bool(interpolate),
            num_neighbours=num_neighbours,
            normalize=bool(normalize),
        )

    @property
    def temperature(self) -> Float[Array, ""]:
        return jnp.exp(self.log_temperature)

    @property
    def segment_weights(self) -> Float[Array, "k"]:
        """Rank weights ``k softmax(segment_logits)`` (sum to ``k``)."""
        return self.k * jax.nn.softmax(self.segment_logits)

    @property
    def bandwidth(self) -> Float[Array, ""]:
        return jnp.exp(self.log_bandwidth)

    def _check(self, observation, poses, world) -> tuple[Array, Array]:
        if not isinstance(world, VisualMap):
            raise ValueError(
                f"AppearanceModel world must be a VisualMap, got {type(world).__name__}"
            )
        if world.segments != self.segments:
            raise ValueError(
                f"AppearanceModel has segments={self.segments} but the VisualMap's features "
                f"have {world.segments} (build the map with segments={self.segments})"
            )
        if self.interpolate and min(self.num_neighbours + 1, world.num_references) > (
            world.max_neighbours
        ):
            raise ValueError(
                f"AppearanceModel num_neighbours={self.num_neighbours} needs a VisualMap "
                f"built with max_neighbours >= {self.num_neighbours + 1}, got "
                f"{world.max_neighbours}"
            )
        if self.segment_logits.shape != (self.k,):
            raise ValueError(
                f"AppearanceModel segment_logits must have shape [k={self.k}], got "
                f"{tuple(self.segment_logits.shape)}"
            )
        observation = jnp.asarray(observation)
        expected = tuple(world.column_histograms.shape[1:])
        if tuple(observation.shape) != expected:
            raise ValueError(
                f"AppearanceModel observation must be the query's column histograms "
                f"[W, bins] = {list(expected)} (column_histograms(panorama)), got "
                f"{list(observation.shape)}"
            )
        check_shape("poses", poses, "N 3", note="(x, y, theta)")
        return observation, jnp.asarray(poses)

    def _combine(self, segment_distances: Float[Array, "... S"]) -> Float[Array, "..."]:
        """Rank-weighted sum of the ``k`` smallest segment distances."""
        smallest = -jax.lax.top_k(-segment_distances, self.k)[0]
        weights = self.segment_weights.astype(smallest.dtype)
        return jnp.sum(smallest * weights.reshape((1,) * (smallest.ndim - 1) + (self.k,)), -1)

    def query_features(
        self, observation: Float[Array, "W B"], headings: Float[Array, "N"]
    ) -> Float[Array, "N S B"]:
        """The query's world-segment features at each heading (normalised if configured)."""
        observation = _check_columns("observation", observation)
        features = world_segment_histograms(observation, headings, self.segments)
        return _normalise_segments(features) if self.normalize else features

    def distance(
        self, observation: Float[Array, "W B"], poses: Float[Array, "N 3"], world: VisualMap
    ) -> Float[Array, "N"]:
        """The appearance distance ``d`` of each particle (``log p = -d / tau``)."""
        observation, poses = self._check(observation, poses, world)
        dtype = jnp.promote_types(poses.dtype, observation.dtype)
        poses = poses.astype(dtype)
        query = self.query_features(observation.astype(dtype), poses[:, 2])  # [N, S, B]
        references = world.features.astype(dtype)
        if self.normalize:
            references = _normalise_segments(references)
        if not self.interpolate:
            nearest = world.nearest(poses[:, :2])
            per_segment = chi_square_distance(query, references[nearest], axis=-1)  # [N, S]
            return self._combine(per_segment)
        count = world.num_references
        neighbours = min(self.num_neighbours, count)
        taken = min(neighbours + 1, count)
        index, squared = world.neighbours(poses[:, :2], taken)  # nearest first
        scale = 0.5 * jnp.exp(-2.0 * self.log_bandwidth).astype(dtype)
        # Kernel weights relative to the first reference left out: continuous in the
        # position when the set of neighbours changes. log-domain for small bandwidths.
        log_kernel = -squared * scale
        if taken > neighbours:
            kernel = jnp.exp(log_kernel[:, :neighbours] - log_kernel[:, :1])
            floor = jnp.exp(log_kernel[:, neighbours:] - log_kernel[:, :1])
            kernel = jnp.maximum(kernel - floor, 0.0)
        else:
            kernel = jnp.exp(log_kernel - log_kernel[:, :1])
        total = jnp.sum(kernel, axis=1, keepdims=True)
        # All K + 1 at the same distance (a tie): fall back to equal weights.
        weights = jnp.where(total > 0, kernel / jnp.where(total > 0, total, 1.0), 1.0 / neighbours)
        chosen = references[index[:, :neighbours]]  # [N, K, S, B]
        per_segment = chi_square_distance(query[:, None], chosen, axis=-1)  # [N, K, S]
        return jnp.sum(weights * self._combine(per_segment), axis=1)

    def log_likelihood(
        self, observation: Float[Array, "W B"], poses: Float[Array, "N 3"], world: VisualMap
    ) -> Float[Array, "N"]:
        """``log p(z | x_i) = -d_i / tau`` for each particle ``[N]`` (unnormalised)."""
        distance = self.distance(observation, poses, world)
        return -distance * jnp.exp(-self.log_temperature).astype(distance.dtype)


# --------------------------------------------------------------------------- rotation


def _window_sum(columns: Float[Array, "W B"], window: int) -> Float[Array, "W B"]:
    """Circular sum of ``window`` consecutive columns starting at each column."""
    if window == 1:
        return columns
    width = columns.shape[0]
    index = (jnp.arange(width)[:, None] + jnp.arange(window)[None, :]) % width
    return jnp.sum(columns[index], axis=1)


def rotation_scores(
    query_columns: Float[Array, "W B"],
    reference_columns: Float[Array, "W B"],
    method: str = "chi_square",
    window: int = 1,
) -> Float[Array, "W"]:
    """Mismatch of the query rolled by each column shift ``s`` against the reference.

    ``score[s]`` compares ``roll(query, s)`` (the query turned right by ``s`` columns)
    with the reference, after summing ``window`` neighbouring columns and normalising
    each panorama's histograms to total 1 (a lighting gain cancels). ``"chi_square"``:
    the chi-square distance summed over columns; ``"correlation"``: minus the cosine
    similarity of the two ``[W, bins]`` arrays. Lower is better; the best shift ``s``
    says the query was taken at the reference's heading ``+ 2 pi s / W``.
    """
    query = _check_columns("query_columns", query_columns)
    reference = _check_columns("reference_columns", reference_columns)
    if query.shape != reference.shape:
        raise ValueError(
            f"query_columns and reference_columns must have the same shape [W, bins], got "
            f"{tuple(query.shape)} and {tuple(reference.shape)}"
        )
    if method not in _ROTATION_METHODS:
        raise ValueError(f"method must be one of {_ROTATION_METHODS}, got {method!r}")
    width = query.shape[0]
    window = static_int("window", window)
    if window > width:
        raise ValueError(f"window={window} exceeds the panorama width {width}")
    dtype = jnp.promote_types(query.dtype, reference.dtype)
    query = _normalise_segments(_window_sum(query.astype(dtype), window).reshape(-1))
    reference = _normalise_segments(_window_sum(reference.astype(dtype), window).reshape(-1))
    query = query.reshape(width, -1)
    reference = reference.reshape(width, -1)
    # rolled[s, j] = query[j - s]
    index = (jnp.arange(width)[None, :] - jnp.arange(width)[:, None]) % width
    rolled = query[index]  # [W shifts, W, B]
    if method == "chi_square":
        return jnp.sum(chi_square_distance(rolled, reference[None], axis=-1), axis=-1)
    norms = jnp.sqrt(jnp.sum(query * query) * jnp.sum(reference * reference))
    inner = jnp.sum(rolled * reference[None], axis=(1, 2))
    return -inner / jnp.where(norms > 0, norms, 1.0)


def _shift_angles(width: int, dtype) -> Float[Array, "W"]:
    return wrap_angle(jnp.arange(width, dtype=dtype) * (_TWO_PI / width))


def estimate_rotation(
    query_columns: Float[Array, "W B"],
    reference_columns: Float[Array, "W B"],
    method: str = "chi_square",
    window: int = 1,
) -> Float[Array, ""]:
    """The turn ``delta`` (radians, in ``[-pi, pi]``) from the reference to the query.

    The best circular column shift of :func:`rotation_scores`: the query panorama looks
    like ``rotate_panorama(reference, delta)``, so the query's heading is the
    reference's heading ``+ delta``. Resolution one column (``2 pi / W``).
    """
    scores = rotation_scores(query_columns, reference_columns, method, window)
    best = jnp.argmin(scores)
    return _shift_angles(scores.shape[0], scores.dtype)[best]


def soft_estimate_rotation(
    query_columns: Float[Array, "W B"],
    reference_columns: Float[Array, "W B"],
    temperature: float | Float[Array, ""] = 0.01,
    method: str = "chi_square",
    window: int = 1,
) -> Float[Array, ""]:
    """Differentiable :func:`estimate_rotation`: the circular mean of the shift angles
    with soft-argmin weights ``softmax(-score / temperature)``,
    ``atan2(sum w sin, sum w cos)``. Tends to the hard estimate as ``temperature -> 0``;
    differentiable w.r.t. both column histograms and ``temperature``.
    """
    value = concrete(temperature)
    if value is not None and (value.shape != () or not float(value) > 0):
        raise ValueError(f"soft_estimate_rotation temperature must be a scalar > 0, got {value}")
    scores = rotation_scores(query_columns, reference_columns, method, window)
    weights = jax.nn.softmax(-scores / jnp.asarray(temperature, scores.dtype))
    angles = _shift_angles(scores.shape[0], scores.dtype)
    return circular_mean(angles, weights)


def histogram_log_likelihood(
    distance: Float[Array, "..."], log_temperature: float | Float[Array, ""]
) -> Float[Array, "..."]:
    """``log p(z | x) = -d / tau``, ``tau = exp(log_temperature)``: likelihood ``exp(-d / tau)``.

    The temperature is stored as its log so an optax step keeps ``tau > 0``; the
    normalising constant is left out (it cancels in particle weights).

    Raises:
        ValueError: at trace time, ``log_temperature`` not a scalar or either argument
            not real numbers.
    """
    check_shape("distance", distance, "...", dtype="real")
    check_shape("log_temperature", log_temperature, "", dtype="real")
    return -jnp.asarray(distance) * jnp.exp(-jnp.asarray(log_temperature))
