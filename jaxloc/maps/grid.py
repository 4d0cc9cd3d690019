"""Occupancy grid maps: ROS ``map_server`` files in and out, world/cell conversion,
distance look-ups and uniform sampling of free poses.

Conventions (those of ROS ``nav_msgs/OccupancyGrid``):

- ``data[row, col]`` holds ROS occupancy values: ``100`` occupied, ``0`` free,
  ``-1`` unknown. Values ``1..99`` (from ``mode: scale`` or ``raw`` maps) are
  kept but classified as unknown, as AMCL does: a cell is *occupied* iff it is
  100 and *free* iff it is 0.
- Row index = y, column index = x, **row 0 is the lowest y**: a PGM (whose first
  line is the top of the picture) is flipped vertically on load and on save.
- ``origin = (x, y, yaw)`` is the world pose of the lower-left corner of cell
  ``(0, 0)``; the grid's x axis points along ``yaw``.
- Continuous cell coordinates are ``(col, row)`` pairs in units of cells, with
  cell ``(row i, col j)`` covering ``[j, j+1) x [i, i+1)``, so its centre is
  ``(j + 0.5, i + 0.5)``.

Example:
    >>> from jaxloc import sim
    >>> sim.corridor_grid(10.0, 4.0, 0.1).to_ros_yaml("room.yaml")   # a 10 x 4 m room
    >>> grid = OccupancyGrid.from_ros_yaml("room.yaml")
    >>> poses = sample_free_poses(jax.random.key(0), grid, 1000)     # [1000, 3]
    >>> bool(jnp.all(is_free(grid, poses[:, :2])))
    True
    >>> distance = lookup_distance(grid, poses[:, :2], interpolation="bilinear")  # metres
    >>> distance.shape, float(distance.max())                        # at most 2 m to a wall
    ((1000,), 2.0)
"""

from __future__ import annotations

import functools
import math
import os
import tempfile

import cv2
import jax
import jax.numpy as jnp
import numpy as np
import yaml
from flax import struct
from jaxtyping import Array, ArrayLike, Bool, Float, Int, Int8, PRNGKeyArray

from jaxloc._validation import check_shape, is_traced, static_number
from jaxloc.geometry import transform_points
from jaxloc.maps.distance import distance_field

__all__ = [
    "OccupancyGrid",
    "DEFAULT_MAX_DISTANCE",
    "check_grid",
    "OCCUPIED",
    "FREE",
    "UNKNOWN",
    "world_to_grid",
    "grid_to_world",
    "cell_indices",
    "lookup_distance",
    "is_free",
    "sample_free_poses",
]

OCCUPIED = 100
FREE = 0
UNKNOWN = -1

DEFAULT_MAX_DISTANCE = 4.0
"""Default cap (metres) of the distance field: well beyond the few-sigma reach of a
likelihood-field model (sigma ~ 0.1-0.5 m), and large enough that sphere tracing
takes long steps through open space, yet small enough to keep the transform cheap."""

_MODES = ("trinary", "scale", "raw")
_REQUIRED_KEYS = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh")


def _check_origin(origin) -> Float[Array, "3"]:
    if is_traced(origin):
        return jnp.asarray(origin, dtype=jnp.float32)
    array = np.asarray(origin, dtype=np.float64)
    if array.shape != (3,) or not np.all(np.isfinite(array)):
        raise ValueError(
            f"OccupancyGrid origin must be 3 finite numbers (x, y, yaw), got {origin!r}"
        )
    return jnp.asarray(array, dtype=jnp.float32)


@struct.dataclass
class OccupancyGrid:
    """A 2-D occupancy grid with its distance field; build with :meth:`create`.

    Fields:
        data: ``[H, W]`` int8 ROS occupancy values (row 0 = lowest y).
        distance: ``[H, W]`` metres from each cell centre to the nearest occupied
            cell centre, 0 on occupied cells, capped at ``max_distance``.
        free_cumsum: ``[H*W]`` int32 running count of free cells in row-major
            order (for uniform sampling by binary search).
        origin: ``[3]`` world pose of the lower-left corner of cell (0, 0).
        resolution: cell size in metres (static).
        max_distance: cap of ``distance`` in metres (static, default 4 m).

    Example:
        >>> data = np.zeros((100, 200), np.int8); data[0, :] = 100   # a wall along row 0
        >>> grid = OccupancyGrid.create(data, resolution=0.05, origin=(-5.0, -2.5, 0.0))
        >>> grid.shape, grid.extent.tolist()                          # (x0, x1, y0, y1) m
        ((100, 200), [-5.0, 5.0, -2.5, 2.5])
    """

    data: Int8[Array, "H W"]
    distance: Float[Array, "H W"]
    free_cumsum: Int[Array, " HW"]
    origin: Float[Array, "3"]
    resolution: float = struct.field(pytree_node=False, default=0.05)
    max_distance: float = struct.field(pytree_node=False, default=DEFAULT_MAX_DISTANCE)

    # ------------------------------------------------------------------ constructors

    @classmethod
    def create(
        cls,
        data: Int[ArrayLike, "H W"],
        resolution: float,
        origin: Float[ArrayLike, "3"] = (0.0, 0.0, 0.0),
        max_distance: float = DEFAULT_MAX_DISTANCE,
    ) -> OccupancyGrid:
        """Grid from ROS occupancy values (``-1`` or ``0..100``; 100 occupied, 0 free).

        Concrete input is validated (2-D, integer values in ``[-1, 100]``);
        traced input (inside ``jit``/``vmap``, e.g. simulated worlds) is not.
        ``resolution`` and ``max_distance`` are static Python floats.
        """
        resolution = static_number("OccupancyGrid resolution", resolution, low=0.0, low_open=True)
        max_distance = static_number(
            "OccupancyGrid max_distance", max_distance, low=0.0, low_open=True, allow_inf=True
        )
        origin = _check_origin(origin)
        if is_traced(data):
            data = jnp.asarray(data)
            if data.ndim != 2:
                raise ValueError(f"OccupancyGrid data must be 2-D [H, W], got shape {data.shape}")
            data = data.astype(jnp.int8)
        else:
            data = jnp.asarray(_check_data(data))
        occupied = data == OCCUPIED
        free = (data == FREE).reshape(-1)
        return cls(
            data=data,
            distance=distance_field(occupied, resolution, max_distance),
            free_cumsum=jnp.cumsum(free, dtype=jnp.int32),
            origin=origin,
            resolution=resolution,
            max_distance=max_distance,
        )

    @classmethod
    def from_probabilities(
        cls,
        probabilities: Float[ArrayLike, "H W"],
        resolution: float,
        origin: Float[ArrayLike, "3"] = (0.0, 0.0, 0.0),
        occupied_thresh: float = 0.65,
        free_thresh: float = 0.196,
        max_distance: float = DEFAULT_MAX_DISTANCE,
    ) -> OccupancyGrid:
        """Grid from occupancy probabilities in ``[0, 1]`` (NaN = unknown), thresholded
        as ``map_server`` does: ``p > occupied_thresh`` occupied, ``p < free_thresh``
        free, otherwise unknown."""
        occupied_thresh, free_thresh = _check_thresholds(
            "OccupancyGrid.from_probabilities", occupied_thresh, free_thresh
        )
        if not is_traced(probabilities):
            array = np.asarray(probabilities, dtype=np.float64)
            if array.ndim != 2:
                raise ValueError(
                    f"OccupancyGrid probabilities must be 2-D [H, W], got shape {array.shape}"
                )
            finite = array[~np.isnan(array)]
            if finite.size and (finite.min() < 0.0 or finite.max() > 1.0):
                raise ValueError(
                    "OccupancyGrid probabilities must lie in [0, 1] (NaN = unknown), got values "
                    f"in [{finite.min()}, {finite.max()}]"
                )
        probabilities = jnp.asarray(probabilities)
        data = jnp.where(
            probabilities > occupied_thresh,
            jnp.int8(OCCUPIED),
            jnp.where(probabilities < free_thresh, jnp.int8(FREE), jnp.int8(UNKNOWN)),
        )
        if is_traced(data):
            return cls.create(data, resolution, origin, max_distance)
        return cls.create(np.asarray(data), resolution, origin, max_distance)

    @classmethod
    def from_ros_yaml(
        cls, path: str | os.PathLike, max_distance: float = DEFAULT_MAX_DISTANCE
    ) -> OccupancyGrid:
        """Load a ROS ``map_server`` map (YAML metadata + PGM/PNG image).

        Follows ``map_server``'s ``image_loader``: the pixel value ``v`` (mean of
        the colour channels) is negated if ``negate`` (``v -> 255 - v``), then
        ``p = (255 - v) / 255``; ``trinary``: ``p > occupied_thresh`` -> 100,
        ``p < free_thresh`` -> 0, else -1; ``scale``: between the thresholds
        ``1 + 98 (p - free) / (occ - free)``; ``raw``: ``v`` itself (values above
        100 become -1). ``image`` is relative to the YAML's folder. The image's
        first line is the top (largest y) of the map.

        Raises:
            ValueError: naming the file and key for a missing or unreadable file,
                a missing key, or a malformed value.
        """
        path = os.fspath(path)
        if not os.path.isfile(path):
            raise ValueError(f"ROS map YAML not found: {path}")
        try:
            with open(path, encoding="utf-8") as stream:
                meta = yaml.safe_load(stream)
        except (yaml.YAMLError, UnicodeDecodeError) as error:
            raise ValueError(f"ROS map YAML {path} is not valid YAML: {error}") from None
        if not isinstance(meta, dict):
            raise ValueError(f"ROS map YAML {path} must be a mapping of keys, got {meta!r}")
        for key in _REQUIRED_KEYS:
            if key not in meta:
                raise ValueError(f"ROS map YAML {path} is missing the key {key!r}")

        def number(key, value=None):
            value = meta[key] if value is None else value
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"ROS map YAML {path}: {key!r} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"ROS map YAML {path}: {key!r} must be finite, got {value!r}")
            return float(value)

        resolution = number("resolution")
        if resolution <= 0:
            raise ValueError(
                f"ROS map YAML {path}: 'resolution' must be positive, got {resolution}"
            )
        origin = meta["origin"]
        if not isinstance(origin, list | tuple) or len(origin) != 3:
            raise ValueError(f"ROS map YAML {path}: 'origin' must be [x, y, yaw], got {origin!r}")
        origin = [number("origin", value) for value in origin]
        negate = meta["negate"]
        if negate not in (0, 1) or isinstance(negate, float):
            raise ValueError(f"ROS map YAML {path}: 'negate' must be 0 or 1, got {negate!r}")
        occupied_thresh, free_thresh = _check_thresholds(
            f"ROS map YAML {path}:", number("occupied_thresh"), number("free_thresh")
        )
        mode = meta.get("mode", "trinary")
        if mode not in _MODES:
            raise ValueError(f"ROS map YAML {path}: 'mode' must be one of {_MODES}, got {mode!r}")
        image = meta["image"]
        if not isinstance(image, str) or not image:
            raise ValueError(f"ROS map YAML {path}: 'image' must be a file name, got {image!r}")
        image_path = os.path.join(os.path.dirname(os.path.abspath(path)), image)
        pixels = _read_image(image_path, path)
        data = _pixels_to_occupancy(pixels, bool(negate), occupied_thresh, free_thresh, mode)
        return cls.create(data[::-1], resolution, origin, max_distance)

    def to_ros_yaml(self, path: str | os.PathLike) -> None:
        """Write a trinary ``map_server`` map: ``path`` (YAML) and ``<stem>.pgm`` beside it.

        Pixels: 0 occupied, 254 free, 205 unknown (values 1..99 are unknown);
        the PGM's first line is the top (largest y). Both files are written
        atomically (temporary file + ``os.replace``).
        """
        path = os.fspath(path)
        folder = os.path.dirname(os.path.abspath(path))
        stem = os.path.splitext(os.path.basename(path))[0]
        image_name = f"{stem}.pgm"
        data = np.asarray(self.data)
        pixels = np.full(data.shape, 205, dtype=np.uint8)
        pixels[data == FREE] = 254
        pixels[data == OCCUPIED] = 0
        pixels = pixels[::-1]
        height, width = pixels.shape
        header = f"P5\n# CREATOR: jaxloc {self.resolution:.6f} m/pix\n{width} {height}\n255\n"
        _atomic_write(os.path.join(folder, image_name), header.encode("ascii") + pixels.tobytes())
        # Shortest decimals that read back as the same float32, never in exponent form
        # (YAML 1.1 reads "1e-05" as a string).
        x, y, yaw = (
            np.format_float_positional(value, unique=True, trim="0")
            for value in np.asarray(self.origin, dtype=np.float32)
        )
        meta = (
            f"image: {image_name}\n"
            f"mode: trinary\n"
            f"resolution: {self.resolution!r}\n"
            f"origin: [{x}, {y}, {yaw}]\n"
            f"negate: 0\n"
            f"occupied_thresh: 0.65\n"
            f"free_thresh: 0.196\n"
        )
        _atomic_write(path, meta.encode("utf-8"))

    # ------------------------------------------------------------------ properties

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)``: rows (y) and columns (x)."""
        return tuple(self.data.shape[-2:])

    @property
    def occupied(self) -> Bool[Array, "H W"]:
        return self.data == OCCUPIED

    @property
    def free(self) -> Bool[Array, "H W"]:
        return self.data == FREE

    @property
    def unknown(self) -> Bool[Array, "H W"]:
        """Neither occupied nor free (``-1`` and the intermediate values ``1..99``)."""
        return (self.data != OCCUPIED) & (self.data != FREE)

    @property
    def extent(self) -> Float[Array, "4"]:
        """World bounding box ``(x_min, x_max, y_min, y_max)`` of the grid's corners,
        e.g. for ``plt.imshow(grid.data, origin="lower", extent=grid.extent)``
        (which draws the grid unrotated: right when the origin's yaw is 0)."""
        height, width = self.shape
        corners = jnp.array(
            [[0.0, 0.0], [width, 0.0], [0.0, height], [width, height]], dtype=jnp.float32
        )
        world = grid_to_world(self, corners)
        return jnp.stack(
            [world[:, 0].min(), world[:, 0].max(), world[:, 1].min(), world[:, 1].max()]
        )


# ---------------------------------------------------------------------- functions


def check_grid(grid, name: str = "grid") -> None:
    """Check that ``grid`` is an :class:`OccupancyGrid` of one 2-D map (at trace time).

    Raises:
        ValueError: naming ``name``: not an ``OccupancyGrid`` (e.g. a bare array), or
            ``data`` and ``distance`` not both ``[H, W]`` (e.g. a stack of maps, which
            is mapped over with ``jax.vmap``).
    """
    if not isinstance(grid, OccupancyGrid):
        raise ValueError(
            f"{name} must be an OccupancyGrid (OccupancyGrid.create or from_ros_yaml), "
            f"got {type(grid).__name__}"
        )
    sizes = {}
    check_shape(f"{name}.data", grid.data, "H W", dtype="int", sizes=sizes)
    check_shape(f"{name}.distance", grid.distance, "H W", sizes=sizes)
    check_shape(f"{name}.origin", grid.origin, "3", note="(x, y, yaw)")


def _check_points(grid, points, name: str = "points") -> None:
    check_grid(grid)
    check_shape(name, points, "... 2", dtype="real", note="(x, y)")


# The public functions are jitted (with their static arguments) so that eager calls
# compile once per shape instead of dispatching each primitive; jit of jit is free.


@jax.jit
def world_to_grid(grid: OccupancyGrid, points: Float[Array, "... 2"]) -> Float[Array, "... 2"]:
    """Continuous ``(col, row)`` cell coordinates of world points (cell centres at
    ``j + 0.5, i + 0.5``); the origin's yaw is honoured."""
    _check_points(grid, points)
    points = jnp.asarray(points)
    # R(-yaw) (p - origin): subtracting first keeps float32 precision far from (0, 0).
    cos, sin = jnp.cos(grid.origin[2]), jnp.sin(grid.origin[2])
    dx = points[..., 0] - grid.origin[0]
    dy = points[..., 1] - grid.origin[1]
    return jnp.stack([cos * dx + sin * dy, cos * dy - sin * dx], axis=-1) / grid.resolution


@jax.jit
def grid_to_world(grid: OccupancyGrid, cells: Float[Array, "... 2"]) -> Float[Array, "... 2"]:
    """World points of continuous ``(col, row)`` cell coordinates; inverse of
    :func:`world_to_grid`."""
    _check_points(grid, cells, "cells")
    cells = jnp.asarray(cells)
    flat = cells.reshape(-1, 2) * grid.resolution
    return transform_points(grid.origin, flat).reshape(cells.shape)


@jax.jit
def cell_indices(
    grid: OccupancyGrid, points: Float[Array, "... 2"]
) -> tuple[Int[Array, "..."], Int[Array, "..."], Bool[Array, "..."]]:
    """Integer ``(row, col)`` of the cell containing each world point, and whether it
    lies inside the grid (indices are clipped into the grid, so they are always
    safe to gather with)."""
    _check_points(grid, points)
    cells = jnp.floor(world_to_grid(grid, points))
    height, width = grid.shape
    col, row = cells[..., 0], cells[..., 1]
    inside = (col >= 0) & (col < width) & (row >= 0) & (row < height)
    row = jnp.clip(row, 0, height - 1).astype(jnp.int32)
    col = jnp.clip(col, 0, width - 1).astype(jnp.int32)
    return row, col, inside


@jax.jit
def is_free(grid: OccupancyGrid, points: Float[Array, "... 2"]) -> Bool[Array, "..."]:
    """Whether each world point lies in a free cell (outside the grid: ``False``)."""
    _check_points(grid, points)
    row, col, inside = cell_indices(grid, points)
    return inside & (grid.data[row, col] == FREE)


def lookup_distance(
    grid: OccupancyGrid, points: Float[Array, "... 2"], interpolation: str = "nearest"
) -> Float[Array, "..."]:
    """Distance field (metres) at world points.

    ``"nearest"``: the value of the containing cell, ``max_distance`` outside
    the grid. ``"bilinear"``: bilinear interpolation between cell centres of
    the field padded with ``max_distance``, so it is continuous everywhere,
    has finite gradients with respect to ``points``, and equals
    ``max_distance`` from half a cell outside the grid on.
    """
    if interpolation not in ("nearest", "bilinear"):
        raise ValueError(f"interpolation must be 'nearest' or 'bilinear', got {interpolation!r}")
    _check_points(grid, points)
    return _lookup_distance(grid, points, interpolation=interpolation)


@functools.partial(jax.jit, static_argnames=("interpolation",))
def _lookup_distance(grid, points, interpolation):
    if interpolation == "nearest":
        row, col, inside = cell_indices(grid, points)
        return jnp.where(inside, grid.distance[row, col], jnp.float32(grid.max_distance))
    return _bilinear(grid, points)


def _bilinear(grid: OccupancyGrid, points: Float[Array, "... 2"]) -> Float[Array, "..."]:
    height, width = grid.shape
    far = jnp.asarray(grid.max_distance, grid.distance.dtype)
    padded = jnp.pad(grid.distance, 1, constant_values=far)
    # Padded-array coordinates of the point, measured from the centre of padded cell (0, 0).
    cells = world_to_grid(grid, points) + 0.5
    u = jnp.clip(cells[..., 0], 0.0, width + 1.0)
    v = jnp.clip(cells[..., 1], 0.0, height + 1.0)
    col = jnp.clip(jnp.floor(u), 0, width).astype(jnp.int32)
    row = jnp.clip(jnp.floor(v), 0, height).astype(jnp.int32)
    fu = u - col
    fv = v - row
    bottom = padded[row, col] * (1.0 - fu) + padded[row, col + 1] * fu
    top = padded[row + 1, col] * (1.0 - fu) + padded[row + 1, col + 1] * fu
    return bottom * (1.0 - fv) + top * fv


def sample_free_poses(key: PRNGKeyArray, grid: OccupancyGrid, num: int) -> Float[Array, "num 3"]:
    """``num`` poses uniform over the free cells: a free cell uniformly (binary search
    in ``free_cumsum``, O(num log HW)), a position uniform inside it (but for a
    1e-3-cell margin), a heading uniform in ``[-pi, pi)``. All NaN if the grid has
    no free cell. ``num`` is a static count (``>= 0``)."""
    check_grid(grid)
    num = static_number("sample_free_poses num", num, low=0, integer=True)
    return _sample_free_poses(key, grid, num=num)


# Jitted inside, so that eager calls compile once (searchsorted loops otherwise recompile).
@functools.partial(jax.jit, static_argnames=("num",))
def _sample_free_poses(key, grid, num):
    cell_key, offset_key, heading_key = jax.random.split(key, 3)
    total = grid.free_cumsum[-1]
    draws = jax.random.randint(cell_key, (num,), 0, jnp.maximum(total, 1), dtype=jnp.int32)
    index = jnp.searchsorted(grid.free_cumsum, draws, side="right")
    width = grid.shape[1]
    row, col = index // width, index % width
    cells = jnp.stack([col, row], axis=-1).astype(jnp.float32)
    # Offsets keep 1e-3 cell from the cell's edges, so that float32 rounding (of
    # col + offset, and of the world coordinates) cannot carry a sample into a neighbour.
    offsets = jax.random.uniform(offset_key, (num, 2), minval=1e-3, maxval=1.0 - 1e-3)
    cells = cells + offsets
    headings = jax.random.uniform(heading_key, (num,), minval=-jnp.pi, maxval=jnp.pi)
    poses = jnp.concatenate([grid_to_world(grid, cells), headings[:, None]], axis=-1)
    return jnp.where(total > 0, poses, jnp.nan)


# ---------------------------------------------------------------------- file helpers


def _check_data(data) -> np.ndarray:
    array = np.asarray(data)
    if array.ndim != 2:
        raise ValueError(f"OccupancyGrid data must be 2-D [H, W], got shape {array.shape}")
    if array.size == 0:
        raise ValueError(f"OccupancyGrid data must not be empty, got shape {array.shape}")
    if array.dtype == bool or not np.issubdtype(array.dtype, np.number):
        raise ValueError(
            f"OccupancyGrid data must hold integer ROS occupancy values, got dtype {array.dtype}"
        )
    if not np.all(np.isfinite(array)) or not np.all(array == np.round(array)):
        raise ValueError(
            "OccupancyGrid data must hold integer ROS occupancy values (-1, 0..100); "
            "use OccupancyGrid.from_probabilities for probabilities"
        )
    low, high = array.min(), array.max()
    if low < -1 or high > 100:
        raise ValueError(
            "OccupancyGrid data values must be -1 (unknown) or 0..100 (0 free, 100 occupied), "
            f"got values in [{low}, {high}]"
        )
    return array.astype(np.int8)


def _check_thresholds(where: str, occupied_thresh, free_thresh) -> tuple[float, float]:
    occupied_thresh, free_thresh = float(occupied_thresh), float(free_thresh)
    if not 0.0 <= free_thresh <= occupied_thresh <= 1.0:
        raise ValueError(
            f"{where} 'free_thresh' and 'occupied_thresh' must satisfy "
            f"0 <= free_thresh <= occupied_thresh <= 1, got free_thresh={free_thresh}, "
            f"occupied_thresh={occupied_thresh}"
        )
    return occupied_thresh, free_thresh


def _pixels_to_occupancy(
    pixels: np.ndarray, negate: bool, occupied_thresh: float, free_thresh: float, mode: str
) -> np.ndarray:
    """``map_server`` image_loader: pixel values (file order) to ROS occupancy values."""
    value = pixels.astype(np.float64)
    if negate:
        value = 255.0 - value
    if mode == "raw":
        data = np.where(value <= 100.0, value, UNKNOWN)
        return data.astype(np.int8)
    occupancy = (255.0 - value) / 255.0
    if mode == "scale":
        ratio = (occupancy - free_thresh) / max(occupied_thresh - free_thresh, 1e-12)
        between = np.clip(1 + np.floor(98.0 * ratio), 1, 99)
    else:
        between = np.full_like(occupancy, UNKNOWN)
    data = np.where(
        occupancy > occupied_thresh, OCCUPIED, np.where(occupancy < free_thresh, FREE, between)
    )
    return data.astype(np.int8)


def _read_image(image_path: str, yaml_path: str) -> np.ndarray:
    """Grey values ``[H, W]`` in file order (row 0 = top) of a PGM (P2/P5) or other image."""
    if not os.path.isfile(image_path):
        raise ValueError(f"ROS map YAML {yaml_path}: 'image' file not found: {image_path}")
    if image_path.lower().endswith((".pgm", ".pnm")):
        return _read_pgm(image_path, yaml_path)
    image = cv2.imread(image_path, cv2.IMREAD_UNCHANGED)
    if image is None:
        raise ValueError(f"ROS map YAML {yaml_path}: 'image' {image_path} cannot be decoded")
    if image.dtype != np.uint8:
        raise ValueError(f"ROS map YAML {yaml_path}: 'image' {image_path} must be 8-bit")
    if image.ndim == 3:
        # map_server averages the colour channels and ignores alpha.
        image = image[..., :3].mean(axis=-1)
    return image


def _read_pgm(image_path: str, yaml_path: str) -> np.ndarray:
    with open(image_path, "rb") as stream:
        raw = stream.read()

    def fail(reason: str):
        raise ValueError(
            f"ROS map YAML {yaml_path}: 'image' {image_path} is not a valid PGM: {reason}"
        )

    tokens: list[bytes] = []
    position = 0
    while len(tokens) < 4:
        while position < len(raw) and raw[position : position + 1].isspace():
            position += 1
        if position >= len(raw):
            fail("truncated header")
        if raw[position : position + 1] == b"#":
            end = raw.find(b"\n", position)
            position = len(raw) if end < 0 else end + 1
            continue
        start = position
        while position < len(raw) and not raw[position : position + 1].isspace():
            position += 1
        tokens.append(raw[start:position])
    magic = tokens[0]
    if magic not in (b"P2", b"P5"):
        fail(f"magic number must be P2 or P5, got {magic!r}")
    try:
        width, height, maxval = (int(token) for token in tokens[1:])
    except ValueError:
        fail(f"width, height and maxval must be integers, got {tokens[1:]!r}")
    if width <= 0 or height <= 0 or not 0 < maxval <= 255:
        fail(f"need positive width and height and 0 < maxval <= 255, got {width} {height} {maxval}")
    count = width * height
    if magic == b"P5":
        body = raw[position + 1 : position + 1 + count]
        if len(body) != count:
            fail(f"expected {count} bytes of pixels, found {len(body)}")
        values = np.frombuffer(body, dtype=np.uint8).astype(np.int64)
    else:
        text = b"\n".join(line.split(b"#")[0] for line in raw[position:].splitlines())
        try:
            values = np.array([int(token) for token in text.split()], dtype=np.int64)
        except ValueError:
            fail("P2 pixel values must be integers")
        if values.size != count:
            fail(f"expected {count} pixel values, found {values.size}")
    if values.max(initial=0) > maxval:
        fail(f"pixel values exceed maxval {maxval}")
    if maxval != 255:
        values = np.round(values * (255.0 / maxval))
    return values.reshape(height, width).astype(np.uint8)


def _atomic_write(path: str, payload: bytes) -> None:
    folder = os.path.dirname(os.path.abspath(path))
    descriptor, temporary = tempfile.mkstemp(dir=folder, prefix=".tmp-", suffix=".part")
    try:
        with os.fdopen(descriptor, "wb") as stream:
            stream.write(payload)
        os.replace(temporary, path)
    except BaseException:
        if os.path.exists(temporary):
            os.remove(temporary)
        raise
