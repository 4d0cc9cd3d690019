"""The LIAS planar UWB dataset: 8 anchors x 3 tags on a trolley, with motion capture.

CUHK-Shenzhen LIAS (2022), ``../shared/data/uwb_lias`` (:func:`lias_paths`): the
development split is ``Static_8.14/UWB_static_exp_8_14_pos{1..5}_deg_0.csv`` (the
trolley parked at five surveyed poses, :data:`LIAS_STATIC_POSES`); the evaluation split
is ``Dynamic/UWB_dynamic_exp_fast.csv`` with its motion-capture truth
``Dynamic/motion_capture_dynamic_exp_fast.csv`` (2022-08-15, same anchors and tags).

Format of a UWB file (no header, ~100 Hz), one row per ranging round::

    YYYY-MM-DD H:MM:SS.fff,r_a0t0,r_a0t1,r_a0t2,r_a1t0,...,r_a7t2[,extra...]

24 ranges [m], ordered anchor-major (a0-t0, a0-t1, a0-t2, a1-t0, ..., a7-t2); they are
read as ``ranges[row, anchor, tag]``. What :func:`load_lias_ranges` does with the rows
that are not 24 plain numbers (all of these occur in the files):

* **Short rows are dropped.** A round that misses an anchor writes the readings it has
  *from the first column on* and pads the end with empty fields, so reading it by column
  position would move an anchor's ranges onto another's. A row whose first empty field
  comes before its 24th range is dropped and counted in ``dropped_rows`` (development
  files: 5, 7, 1, 6, 4 of 10635, 10426, 10726, 10641, 10558 rows; one pos1 row holds only
  18 ranges, every other dropped row 21 - a whole anchor missing).
* **Fields after the 24th range are not read**: the pos2 file has 9 empty trailing
  columns on every row, and three of its rows hold stray ``0`` / ``652.8`` values there.
  No 0 or 652.8 occurs among the 24 range columns of any kept row.

A malformed row (a bad timestamp, a non-numeric, NaN or infinite range) raises. Ranges
are quantised to 1 cm and read long (nothing here corrects them): on the five static
poses the median range of a link exceeds its geometric distance
(:func:`lias_link_distances`) by 0.19 m over all links, by 0.06-0.32 m per link (its
median over the poses), and one link's excess varies by up to 0.23 m between poses.

Format of a motion-capture file: the header ``time,x,y,z,rotation,,,`` then
``time, x, y, z, qw, qx, qy, qz``: the rigid body's centroid (the tag frame's origin) in
the global frame [m] and its orientation as a unit quaternion. The rigid body is defined
upside down (``qx ~ 1`` when the trolley faces global +x): applying the full rotation to
the tags' body offsets mirrors them, so :func:`load_lias_mocap` keeps only the heading of
the body x axis (:func:`body_x_heading`) and :func:`lias_tag_positions` places the tags
from ``(x, y, yaw)``.

Timestamps are naive wall-clock times; they are read as UTC and returned as POSIX
seconds (float64), so a UWB file and its mocap file align by subtraction. Loaders run on
the host and return NumPy arrays: float64 timestamps, float32 data.

Example:
    >>> from jaxloc.io.carmen import default_data_root
    >>> from jaxloc.io.lias import LIAS_STATIC_POSES, lias_paths, lias_tag_positions
    >>> from jaxloc.io.lias import load_lias_ranges
    >>> files = lias_paths("dev", default_data_root())  # doctest: +SKIP
    >>> log = load_lias_ranges(files["pos1"])  # doctest: +SKIP
    >>> log.ranges.shape, log.dropped_rows  # doctest: +SKIP
    ((10630, 8, 3), 5)
    >>> lias_tag_positions(np.array([LIAS_STATIC_POSES["pos1"]])).shape
    (1, 3, 2)
"""

from __future__ import annotations

import datetime
import math
import os
import re
from typing import NamedTuple

import numpy as np
from jaxtyping import Float

__all__ = [
    "LIAS_ANCHORS",
    "LIAS_TAGS",
    "LIAS_TAG_HEIGHT",
    "LIAS_STATIC_POSES",
    "LIAS_SPLITS",
    "LiasRanges",
    "LiasTruth",
    "load_lias_ranges",
    "load_lias_mocap",
    "body_x_heading",
    "lias_tag_positions",
    "lias_link_distances",
    "lias_paths",
]


def _constant(values) -> np.ndarray:
    array = np.array(values, dtype=np.float64)
    array.flags.writeable = False
    return array


LIAS_ANCHORS = _constant(
    [
        [-3.4203, 3.0053, 1.0442],
        [0.0016, 3.0110, 1.0446],
        [3.6056, 2.9795, 1.0463],
        [3.6011, -0.0008, 1.0422],
        [3.5674, -3.0087, 1.0443],
        [-0.0072, -2.9652, 1.0444],
        [-3.4673, -2.9587, 1.0445],
        [-3.4858, -0.0098, 1.0457],
    ]
)
"""``[8, 3]`` anchors 0..7 in the global frame, metres (the dataset's README tables,
2022-08-14/15)."""

LIAS_TAGS = _constant(
    [
        [-0.0689, -0.1423, 0.0011],
        [-0.0750, 0.1402, 0.0016],
        [0.2034, 0.1451, -0.0008],
    ]
)
"""``[3, 3]`` tags t0..t2 in the trolley's body frame, metres (the dataset's README tables)."""

LIAS_TAG_HEIGHT = 0.964
"""Height [m] of the tag frame's origin above the floor (the global z = 0).

The dataset's README gives no height for the static poses; this is the rigid body's
``z`` at the start of the dynamic run's motion capture (0.96412 m, the same trolley).
The tags sit ~8 cm below the anchors (z ~ 1.044 m), which changes a 2-7 m range by under
2 mm, so an error of a few centimetres here does not matter."""

LIAS_STATIC_POSES: dict[str, tuple[float, float, float]] = {
    name: (x, y, math.radians(yaw_deg))
    for name, (x, y, yaw_deg) in {
        "pos1": (-1.9298, -1.2368, -0.019),
        "pos2": (1.7393, -1.2132, 0.0230),
        "pos3": (1.7362, 1.2086, 1.375),
        "pos4": (-1.8708, 1.1814, 0.322),
        "pos5": (-0.0475, -0.0122, 0.233),
    }.items()
}
"""The ``deg_0`` static poses ``(x [m], y [m], yaw [rad])`` in the global frame.

The dataset's README table gives the yaw in **degrees** (column ``Yaw(°)``; the other
orientations of each pose read ~60, ~120, ... 300), so pos3's ``1.375`` is 1.375 deg
= 0.024 rad, not 1.375 rad; the range check on the static files confirms it."""

LIAS_SPLITS = ("dev", "eval")

_STATIC_FILE = "UWB_static_exp_8_14_{}_deg_0.csv"
_NUM_ANCHORS, _NUM_TAGS = 8, 3
_NUM_RANGES = _NUM_ANCHORS * _NUM_TAGS
_TIMESTAMP = re.compile(r"(\d{4})-(\d{1,2})-(\d{1,2}) (\d{1,2}):(\d{2}):(\d{2})(\.\d+)?")


class LiasRanges(NamedTuple):
    """The kept rows of a UWB file, in file order.

    Attributes:
        times: ``[T]`` float64 POSIX seconds (the wall-clock time read as UTC).
        ranges: ``[T, 8, 3]`` float32 metres, indexed ``[row, anchor, tag]``.
        dropped_rows: rows dropped because they did not hold 24 ranges.
    """

    times: Float[np.ndarray, " T"]
    ranges: Float[np.ndarray, "T 8 3"]
    dropped_rows: int


class LiasTruth(NamedTuple):
    """A motion-capture file, in file order.

    Attributes:
        times: ``[G]`` float64 POSIX seconds (the wall-clock time read as UTC).
        positions: ``[G, 3]`` float32 x, y, z of the rigid body (tag frame origin), metres.
        yaw: ``[G]`` float32 radians, the heading of the body x axis (:func:`body_x_heading`).
    """

    times: Float[np.ndarray, " G"]
    positions: Float[np.ndarray, "G 3"]
    yaw: Float[np.ndarray, " G"]


def _timestamp(text: str, where: str, cache: dict[str, int]) -> float:
    """POSIX seconds of ``YYYY-MM-DD H:MM:SS[.fff]`` read as UTC; ``cache`` maps a date
    to its midnight."""
    match = _TIMESTAMP.fullmatch(text.strip())
    if match is None:
        raise ValueError(f"{where}: bad timestamp {text!r} (expected YYYY-MM-DD H:MM:SS.fff)")
    year, month, day, hour, minute, second, fraction = match.groups()
    date = f"{year}-{month}-{day}"
    try:
        if date not in cache:
            midnight = datetime.datetime(int(year), int(month), int(day), tzinfo=datetime.UTC)
            cache[date] = int(midnight.timestamp())
        datetime.time(int(hour), int(minute), int(second))
    except ValueError:
        raise ValueError(f"{where}: bad timestamp {text!r} (no such date or time)") from None
    seconds = int(hour) * 3600 + int(minute) * 60 + int(second)
    return cache[date] + seconds + (float(fraction) if fraction else 0.0)


def _numbers(fields: list[str], where: str, what: str) -> list[float]:
    try:
        values = [float(field) for field in fields]
    except ValueError:
        raise ValueError(f"{where}: non-numeric {what}") from None
    if not all(math.isfinite(value) for value in values):
        raise ValueError(f"{where}: NaN or infinite {what}")
    return values


def _lines(path: str | os.PathLike, what: str):
    """``(file:line, line)`` of the file's non-blank lines."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise ValueError(f"LIAS {what} file not found: {path}")
    with open(path) as handle:
        for number, line in enumerate(handle, 1):
            if line.strip():
                yield f"{path}:{number}", line.rstrip("\r\n")


def load_lias_ranges(path: str | os.PathLike) -> LiasRanges:
    """Read a LIAS UWB file: the rows with 24 ranges, in file order.

    A row's ranges are its fields up to the first empty one: a row with fewer than 24 is
    dropped (counted in ``dropped_rows``), and fields after the 24th range (the empty or
    stray trailing columns) are not read. See the module docstring.

    Raises:
        ValueError: a missing file, a bad timestamp or a non-numeric, NaN or infinite
            range (naming the file and line), or no row with 24 ranges.
    """
    times, ranges, dropped, cache = [], [], 0, {}
    for where, line in _lines(path, "UWB"):
        fields = line.split(",")
        stamp = _timestamp(fields[0], where, cache)
        head = fields[1 : 1 + _NUM_RANGES]
        count = next((i for i, field in enumerate(head) if not field.strip()), len(head))
        values = _numbers(head[:count], where, "range")
        if count < _NUM_RANGES:
            dropped += 1
            continue
        times.append(stamp)
        ranges.append(values)
    if not ranges:
        raise ValueError(f"{os.fspath(path)}: no row with 24 ranges ({dropped} rows dropped)")
    return LiasRanges(
        times=np.array(times, dtype=np.float64),
        ranges=np.array(ranges, dtype=np.float32).reshape(-1, _NUM_ANCHORS, _NUM_TAGS),
        dropped_rows=dropped,
    )


def body_x_heading(quaternions: Float[np.ndarray, "... 4"]) -> Float[np.ndarray, "..."]:
    """Heading [rad, float64] of the body x axis of ``(qw, qx, qy, qz)`` quaternions.

    With ``R`` the rotation matrix of the quaternion, ``atan2(R[1, 0], R[0, 0])``: the
    direction of the rotated body x axis projected on the global x-y plane, whatever the
    body's roll (the LIAS rigid body is upside down, ``qx ~ 1``). Both entries are taken
    in their homogeneous form (``R00 = w^2 + x^2 - y^2 - z^2``, ``R10 = 2 (x y + w z)``),
    so the quaternion need not be normalised.
    """
    q = np.asarray(quaternions, dtype=np.float64)
    if q.shape[-1:] != (4,):
        raise ValueError(f"quaternions must be [..., 4] (qw, qx, qy, qz), got {q.shape}")
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.arctan2(2.0 * (x * y + w * z), w * w + x * x - y * y - z * z)


def load_lias_mocap(path: str | os.PathLike) -> LiasTruth:
    """Read a LIAS motion-capture file (header ``time,x,y,z,rotation,,,``).

    Every row needs 7 numbers after its timestamp (x, y, z, qw, qx, qy, qz) and a unit
    quaternion (norm within 1e-3 of 1); fields after the 8th are not read.

    Raises:
        ValueError: a missing file or header, a bad timestamp, a missing, non-numeric or
            non-finite value, a quaternion that is not of unit norm (naming the file and
            line), or no rows.
    """
    rows, times, cache = [], [], {}
    for index, (where, line) in enumerate(_lines(path, "mocap")):
        fields = line.split(",")
        if index == 0:
            if fields[0].strip().lower() != "time":
                raise ValueError(
                    f"{where}: expected the header 'time,x,y,z,rotation,,,', got {line!r}"
                )
            continue
        stamp = _timestamp(fields[0], where, cache)
        head = fields[1:8]
        count = next((i for i, field in enumerate(head) if not field.strip()), len(head))
        if count < 7:
            raise ValueError(f"{where}: needs 7 values (x, y, z, qw, qx, qy, qz), got {count}")
        values = _numbers(head, where, "value")
        norm = math.hypot(*values[3:])
        if abs(norm - 1.0) > 1e-3:
            raise ValueError(f"{where}: quaternion norm {norm:.6g} is not 1")
        times.append(stamp)
        rows.append(values)
    if not rows:
        raise ValueError(f"{os.fspath(path)}: no motion-capture rows")
    values = np.array(rows, dtype=np.float64)
    return LiasTruth(
        times=np.array(times, dtype=np.float64),
        positions=values[:, :3].astype(np.float32),
        yaw=body_x_heading(values[:, 3:]).astype(np.float32),
    )


def lias_tag_positions(
    poses: Float[np.ndarray, "... 3"], tags: Float[np.ndarray, "K 3"] = LIAS_TAGS
) -> Float[np.ndarray, "... K 2"]:
    """Planar positions ``[..., K, 2]`` (float64, metres) of the tags in the global frame.

    ``poses`` are ``(x, y, yaw)`` of the trolley (yaw in radians, the heading of the body
    x axis); each tag's body ``(x, y)`` is rotated by the yaw and shifted by ``(x, y)``.
    """
    poses = np.asarray(poses, dtype=np.float64)
    tags = np.asarray(tags, dtype=np.float64)
    if poses.shape[-1:] != (3,):
        raise ValueError(f"poses must be [..., 3] (x, y, yaw), got {poses.shape}")
    if tags.ndim != 2 or tags.shape[1] < 2:
        raise ValueError(f"tags must be [K, 2] or [K, 3], got {tags.shape}")
    c, s = np.cos(poses[..., 2:3]), np.sin(poses[..., 2:3])  # [..., 1]
    tx, ty = tags[:, 0], tags[:, 1]  # [K]
    x = poses[..., 0:1] + c * tx - s * ty
    y = poses[..., 1:2] + s * tx + c * ty
    return np.stack([x, y], axis=-1)


def lias_link_distances(
    poses: Float[np.ndarray, "... 3"],
    tag_height: float = LIAS_TAG_HEIGHT,
    anchors: Float[np.ndarray, "A 3"] = LIAS_ANCHORS,
    tags: Float[np.ndarray, "K 3"] = LIAS_TAGS,
) -> Float[np.ndarray, "... A K"]:
    """Anchor-to-tag distances ``[..., A, K]`` (float64, metres) at planar poses.

    The tags are placed by :func:`lias_tag_positions` at height ``tag_height`` plus their
    body z offset (a millimetre or two), and the 3D distance to each anchor is taken: the
    range a perfect UWB link would read, indexed like :attr:`LiasRanges.ranges`.
    """
    anchors = np.asarray(anchors, dtype=np.float64)
    tags = np.asarray(tags, dtype=np.float64)
    planar = lias_tag_positions(poses, tags)  # [..., K, 2]
    heights = tag_height + (tags[:, 2] if tags.shape[1] > 2 else 0.0)  # [K]
    dxy = planar[..., None, :, :] - anchors[:, None, :2]  # [..., A, K, 2]
    dz = heights[None, :] - anchors[:, 2:3]  # [A, K]
    return np.sqrt(np.sum(dxy**2, axis=-1) + dz**2)


def lias_paths(split: str, root: str | os.PathLike) -> dict[str, str]:
    """The files of a LIAS split.

    Args:
        split: ``"dev"``: ``{"pos1": ..., "pos5": ...}``, the five static UWB files;
            ``"eval"``: ``{"ranges": ..., "mocap": ...}``, the dynamic (fast) run's UWB
            and motion-capture files.
        root: the shared data folder holding ``uwb_lias/`` (e.g.
            :func:`~jaxloc.io.carmen.default_data_root`), or the ``uwb_lias`` folder itself.

    Raises:
        ValueError: an unknown split (the message lists the allowed ones) or a file that
            is not there.
    """
    if split not in LIAS_SPLITS:
        raise ValueError(
            f"unknown LIAS split {split!r}; allowed: {', '.join(map(repr, LIAS_SPLITS))}"
        )
    root = os.fspath(root)
    folder = os.path.join(root, "uwb_lias")
    if not os.path.isdir(folder):
        folder = root
    if split == "dev":
        static = os.path.join(folder, "Static_8.14")
        paths = {
            name: os.path.join(static, _STATIC_FILE.format(name)) for name in LIAS_STATIC_POSES
        }
    else:
        dynamic = os.path.join(folder, "Dynamic")
        paths = {
            "ranges": os.path.join(dynamic, "UWB_dynamic_exp_fast.csv"),
            "mocap": os.path.join(dynamic, "motion_capture_dynamic_exp_fast.csv"),
        }
    for name, path in paths.items():
        if not os.path.isfile(path):
            raise ValueError(f"LIAS {split} file {name!r} not found: {path}")
    return paths
