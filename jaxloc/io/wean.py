"""CMU Wean Hall data (16-831 particle-filter lab, ``../shared/data/wean``).

Map ``wean.dat.gz`` (gzip or plain text, beesoft / bee-map.c format)::

    robot_specifications->global_mapsize_x  8000      (cm)
    robot_specifications->global_mapsize_y  8000
    robot_specifications->resolution        10        (cm per cell)
    robot_specifications->autoshifted_x    0
    robot_specifications->autoshifted_y    0
    <blank>
    global_map[0]: SIZE_Y SIZE_X
    SIZE_X * SIZE_Y floats, x-major: the file's i-th line is x = i, its j-th value y = j

A negative value (-1) is unknown. instruct.txt calls the others "probability of occupancy",
but the stored value is the probability that the cell is FREE: rendered as brightness it
reproduces wean.gif exactly (white corridors at 1.0, black walls at 0.0; the starter code
and bee-map.c also use ``1 - value``). :func:`load_wean_map` therefore returns
``occupancy = 1 - value``, transposed to row index = y (row 0 = lowest y), column = x, so
``jnp.flipud(occupancy)`` displays like wean.gif (x right, y up).

Logs ``robotdataN.log`` (plain text; cm, rad, s)::

    O x y theta ts                                       odometry
    L x y theta xl yl thetal r_1 .. r_180 ts             robot pose, laser pose, 180 ranges (cm)

Only L lines carry scans: the robot pose on the L line is the odometry of that scan. The
laser pose is 25 cm ahead of the robot pose on the same heading. The 180 ranges start at the
robot's right and go counter-clockwise 1 deg apart (-90 deg .. +89 deg). Readings of about
8183-8191 cm are the maximum range (no return). There is no ground truth.

Example:
    >>> import os
    >>> from jaxloc.io import default_data_root
    >>> path = os.path.join(default_data_root(), "wean", "wean.dat.gz")
    >>> wean_map = load_wean_map(path)  # doctest: +SKIP
    >>> wean_map.occupancy.shape, wean_map.resolution  # doctest: +SKIP
    ((800, 800), 0.1)
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np

from jaxloc.geometry import wrap_angle_np
from jaxloc.io.carmen import _read_text, relative_poses

__all__ = [
    "WeanMap",
    "WeanLog",
    "load_wean_map",
    "load_wean_log",
    "wean_to_ros_data",
    "wean_beam_angles",
    "WEAN_NO_RETURN_CM",
]

WEAN_NO_RETURN_CM = 8180.0
"""Wean readings at or above this (cm) are no-returns (the logs hold 8183..8191)."""

_CM = 0.01
_NUM_BEAMS = 180
_L_FORMAT = "L x y theta xl yl thetal r_1..r_180 ts"
_O_FORMAT = "O x y theta ts"


@dataclasses.dataclass(frozen=True)
class WeanMap:
    """The Wean Hall occupancy grid in the ROS convention.

    Attributes:
        occupancy: ``[H, W]`` float32 probability occupied in ``[0, 1]``; unknown cells 0.5.
            Row index = y (row 0 = lowest y), column = x.
        known: ``[H, W]`` bool, False where the file says unknown (-1).
        resolution: metres per cell (0.1).
        origin: ``(x, y, yaw)`` of the lower-left corner of cell ``[0, 0]``: ``(0, 0, 0)``, so
            cell ``[row, col]`` covers ``x in [col, col + 1) * resolution``, same for y / row.
    """

    occupancy: np.ndarray
    known: np.ndarray
    resolution: float
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)``."""
        return tuple(self.occupancy.shape)


@dataclasses.dataclass(frozen=True)
class WeanLog:
    """One Wean robot log, aligned on its ``S`` laser (L) lines.

    Attributes:
        ranges: ``[S, 180]`` float32 metres (cm / 100); readings ``>= 81.8 m`` are ``inf``.
        beam_angles: ``[180]`` float32 radians, ``-90 deg + i deg`` (right to left, CCW).
        odometry: ``[S, 3]`` float32 robot pose ``(x, y, theta)`` of each L line, metres, in
            the odometry frame (not the map frame: the benchmark is global localization).
        odometry_increments: ``[S, 3]`` float32 motion from scan ``k - 1`` to scan ``k`` in the
            frame of scan ``k - 1``; row 0 zero.
        laser_offsets: ``[S, 3]`` float32 laser pose in the robot frame (forward, left, yaw).
        laser_offset: median forward laser offset, metres (0.25).
        timestamps: ``[S]`` float64 seconds since the start of the run.
        name: file stem, e.g. ``"robotdata1"``.
    """

    ranges: np.ndarray
    beam_angles: np.ndarray
    odometry: np.ndarray
    odometry_increments: np.ndarray
    laser_offsets: np.ndarray
    laser_offset: float
    timestamps: np.ndarray
    name: str

    @property
    def num_scans(self) -> int:
        """``S``, the number of laser scans."""
        return int(self.ranges.shape[0])


def wean_beam_angles() -> np.ndarray:
    """``[180]`` float32 radians: ``-90 deg + i deg``, i = 0..179 (first beam at the right)."""
    return np.deg2rad(-90.0 + np.arange(_NUM_BEAMS, dtype=np.float64)).astype(np.float32)


def _header_value(line: str, key: str, path: str, line_number: int) -> float:
    value = line[len(key) :].strip()
    try:
        return float(value)
    except ValueError:
        raise ValueError(f"{path}:{line_number}: {key} value {value!r} is not a number") from None


def load_wean_map(path: str | os.PathLike) -> WeanMap:
    """Read ``wean.dat[.gz]`` into a :class:`WeanMap` (``[H, W]``, row = y, column = x).

    The stored value is P(free) (module docstring), so ``occupancy = 1 - value`` for known
    cells, 0.5 for unknown (negative) ones.

    Raises:
        ValueError: missing file, missing / malformed ``global_map[0]`` line or resolution,
            wrong number of cells, a non-numeric cell, or a value above 1; the message names
            the file (and the line where one can be named).
    """
    path = os.fspath(path)
    text = _read_text(path, "Wean map")
    lines = text.splitlines()
    resolution_cm = None
    size_line = None
    for index, line in enumerate(lines):
        key = "robot_specifications->resolution"
        if line.startswith(key):
            resolution_cm = _header_value(line, key, path, index + 1)
        if line.startswith("global_map[0]"):
            size_line = index
            break
    if size_line is None:
        raise ValueError(f"{path}: no 'global_map[0]: SIZE_Y SIZE_X' line (not a beesoft map?)")
    fields = lines[size_line].split(":", 1)[1].split()
    try:
        size_y, size_x = (int(field) for field in fields)
    except ValueError:
        raise ValueError(
            f"{path}:{size_line + 1}: expected 'global_map[0]: SIZE_Y SIZE_X', "
            f"got {lines[size_line]!r}"
        ) from None
    if size_x <= 0 or size_y <= 0:
        raise ValueError(f"{path}:{size_line + 1}: map size {size_y} x {size_x} is not positive")
    if resolution_cm is None or not resolution_cm > 0:
        raise ValueError(
            f"{path}: 'robot_specifications->resolution' (cm per cell, > 0) missing or "
            f"invalid: {resolution_cm}"
        )

    body = lines[size_line + 1 :]
    tokens = " ".join(body).split()
    if len(tokens) != size_x * size_y:
        raise ValueError(
            f"{path}: expected {size_x} x {size_y} = {size_x * size_y} cell values after line "
            f"{size_line + 1}, found {len(tokens)}"
        )
    try:
        values = np.array(tokens, dtype=np.float64)
    except ValueError:
        for offset, line in enumerate(body):
            for token in line.split():
                try:
                    float(token)
                except ValueError:
                    raise ValueError(
                        f"{path}:{size_line + 2 + offset}: non-numeric map value {token!r}"
                    ) from None
        raise
    if np.isnan(values).any() or (values > 1.0).any():
        flat = int(np.argmax(np.isnan(values) | (values > 1.0)))
        raise ValueError(
            f"{path}: map value {values[flat]} at x = {flat // size_y}, y = {flat % size_y} is "
            f"not -1 (unknown) or a probability in [0, 1]"
        )
    # x-major file: value index = x * SIZE_Y + y; transpose to [y, x].
    free_probability = values.reshape(size_x, size_y).T
    known = free_probability >= 0.0
    occupancy = np.where(known, 1.0 - free_probability, 0.5)
    return WeanMap(
        occupancy=occupancy.astype(np.float32),
        known=known,
        resolution=float(resolution_cm) * _CM,
        origin=(0.0, 0.0, 0.0),
    )


def wean_to_ros_data(
    wean_map: WeanMap, occupied_thresh: float = 0.65, free_thresh: float = 0.2
) -> np.ndarray:
    """ROS ``OccupancyGrid.data`` values ``[H, W]`` int8 (row 0 = lowest y, as ROS).

    100 where ``occupancy > occupied_thresh``, 0 where ``occupancy < free_thresh``, -1 for
    unknown cells and for those in between (map_server's trinary mode).
    """
    if not 0.0 <= free_thresh <= occupied_thresh <= 1.0:
        raise ValueError(
            f"need 0 <= free_thresh <= occupied_thresh <= 1, got free_thresh={free_thresh}, "
            f"occupied_thresh={occupied_thresh}"
        )
    occupancy = np.asarray(wean_map.occupancy)
    known = np.asarray(wean_map.known, dtype=bool)
    data = np.full(occupancy.shape, -1, dtype=np.int8)
    data[known & (occupancy > occupied_thresh)] = 100
    data[known & (occupancy < free_thresh)] = 0
    return data


def load_wean_log(path: str | os.PathLike) -> WeanLog:
    """Read a Wean ``robotdataN.log`` into a :class:`WeanLog` (metres, radians, seconds).

    Raises:
        ValueError: missing file, no L line, an unknown record type, or a malformed O / L
            line (wrong token count, non-numeric or non-finite token); the message names the
            file and line number.
    """
    path = os.fspath(path)
    text = _read_text(path, "Wean log")
    laser_lines: list[int] = []
    laser_values: list[str] = []
    for line_number, line in enumerate(text.splitlines(), start=1):
        tokens = line.split()
        if not tokens:
            continue
        kind = tokens[0]
        if kind == "L":
            if len(tokens) != 188:
                raise ValueError(
                    f"{path}:{line_number}: L line has {len(tokens)} tokens, expected 188 "
                    f"({_L_FORMAT}); truncated line?"
                )
            laser_lines.append(line_number)
            laser_values.extend(tokens[1:])
        elif kind == "O":
            if len(tokens) != 5:
                raise ValueError(
                    f"{path}:{line_number}: O line has {len(tokens)} tokens, expected 5 "
                    f"({_O_FORMAT})"
                )
            for token in tokens[1:]:
                try:
                    float(token)
                except ValueError:
                    raise ValueError(
                        f"{path}:{line_number}: non-numeric token {token!r} in O line ({_O_FORMAT})"
                    ) from None
        else:
            raise ValueError(
                f"{path}:{line_number}: unknown record type {kind!r} (expected 'L' or 'O')"
            )
    if not laser_lines:
        raise ValueError(f"{path}: no L (laser) lines (expected '{_L_FORMAT}')")
    try:
        values = np.array(laser_values, dtype=np.float64).reshape(len(laser_lines), 187)
    except ValueError:
        for index, line_number in enumerate(laser_lines):
            for token in laser_values[187 * index : 187 * (index + 1)]:
                try:
                    float(token)
                except ValueError:
                    raise ValueError(
                        f"{path}:{line_number}: non-numeric token {token!r} in L line ({_L_FORMAT})"
                    ) from None
        raise
    bad = ~np.isfinite(values).all(axis=1)
    if bad.any():
        line_number = laser_lines[int(np.argmax(bad))]
        raise ValueError(f"{path}:{line_number}: L line holds a NaN or infinite value")

    robot = values[:, 0:3] * np.array([_CM, _CM, 1.0])
    laser = values[:, 3:6] * np.array([_CM, _CM, 1.0])
    ranges_cm = values[:, 6:186]
    ranges = np.where(ranges_cm >= WEAN_NO_RETURN_CM, np.inf, ranges_cm * _CM)
    laser_offsets = relative_poses(robot, laser)
    increments = np.zeros_like(robot)
    increments[1:] = relative_poses(robot[:-1], robot[1:])
    odometry = robot.copy()
    odometry[:, 2] = wrap_angle_np(odometry[:, 2])
    name = os.path.basename(path)
    for suffix in (".gz", ".log"):
        if name.endswith(suffix):
            name = name[: -len(suffix)]
    return WeanLog(
        ranges=ranges.astype(np.float32),
        beam_angles=wean_beam_angles(),
        odometry=odometry.astype(np.float32),
        odometry_increments=increments.astype(np.float32),
        laser_offsets=laser_offsets.astype(np.float32),
        laser_offset=float(np.median(laser_offsets[:, 0])),
        timestamps=values[:, 186].copy(),
        name=name,
    )
