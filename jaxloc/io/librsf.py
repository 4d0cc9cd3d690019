"""libRSF's text datasets: UWB ranges, pseudoranges, differential-drive odometry, truth.

The robust sensor fusion library libRSF (Pfeifer, Lange and Protzel) ships its datasets
as whitespace-separated text, one measurement per line, its type first:

* ``range2 t range var anchor_x anchor_y anchor_id snr``: a range [m] with its
  variance [m^2] to an anchor at a known 2D position;
* ``pseudorange2 t pseudorange var x y module``: a pseudorange [m] (a common, drifting
  clock offset included) to a module at a known position;
* ``odom2diff t c1 c2 v_y b var1 var2 var3``: differential-drive odometry, two wheel
  speed columns, a lateral speed and the geometry term ``b`` (see :func:`librsf_twists`);
* ``point2 t x y ...``: a ground-truth 2D position (the ``*_GT.txt`` files).

Loaders run on the host and return NumPy arrays: float64 timestamps, float32 values.

Example:
    >>> from jaxloc import io
    >>> root = io.default_data_root()  # doctest: +SKIP
    >>> log = io.load_librsf(f"{root}/uwb_librsf/Indoor_UWB/Indoor_UWB_Input.txt")  # doctest: +SKIP
    >>> log.ranges.ranges.shape, log.odometry.speeds.shape  # doctest: +SKIP
    ((233,), (233, 3))
    >>> io.librsf_twists(log.odometry).shape  # doctest: +SKIP
    (233, 2)
"""

from __future__ import annotations

import os
from typing import NamedTuple

import numpy as np
from jaxtyping import Float

_COLUMNS = {"range2": 8, "pseudorange2": 7, "odom2diff": 9, "point2": 4}


class RangeRecords(NamedTuple):
    """Ranges (or pseudoranges) to anchors at known positions, in file order.

    Attributes:
        times: ``[R]`` float64 seconds.
        ranges: ``[R]`` metres: float32 ranges, float64 pseudoranges (their clock
            offsets reach 10^7 m, where float32 keeps whole metres only).
        variances: ``[R]`` the file's variances, m^2.
        anchors: ``[R, 2]`` the anchor's position, metres.
        anchor_ids: ``[R]`` the anchor's identifier as written (an id or a MAC address).
    """

    times: Float[np.ndarray, " R"]
    ranges: Float[np.ndarray, " R"]
    variances: Float[np.ndarray, " R"]
    anchors: Float[np.ndarray, "R 2"]
    anchor_ids: np.ndarray


class WheelOdometry(NamedTuple):
    """``odom2diff`` records: the file's columns, unconverted (:func:`librsf_twists`).

    Attributes:
        times: ``[O]`` float64 seconds.
        speeds: ``[O, 3]`` the two wheel-speed columns and the lateral speed, m/s.
        half_track: ``[O]`` the file's geometry term ``b``, metres.
        variances: ``[O, 3]`` the file's variances of the three speeds.
    """

    times: Float[np.ndarray, " O"]
    speeds: Float[np.ndarray, "O 3"]
    half_track: Float[np.ndarray, " O"]
    variances: Float[np.ndarray, "O 3"]


class LibrsfLog(NamedTuple):
    """One libRSF input file; a record type the file lacks has zero rows."""

    ranges: RangeRecords
    pseudoranges: RangeRecords
    odometry: WheelOdometry


def _range_records(rows: list[list[str]], dtype=np.float32) -> RangeRecords:
    """``range2`` / ``pseudorange2`` columns: t, range, var, x, y, then the anchor's id."""
    values = np.array([[float(x) for x in row[:5]] for row in rows], np.float64).reshape(-1, 5)
    return RangeRecords(
        times=values[:, 0],
        ranges=values[:, 1].astype(dtype),
        variances=values[:, 2].astype(np.float32),
        anchors=values[:, 3:5].astype(np.float32),
        anchor_ids=np.array([row[5] for row in rows], dtype=str),
    )


def _read(path: str | os.PathLike, allowed: tuple[str, ...]) -> dict[str, list[list[str]]]:
    """The file's data columns (type dropped) by record type, each line checked."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise ValueError(f"libRSF file not found: {path}")
    records: dict[str, list[list[str]]] = {kind: [] for kind in allowed}
    with open(path) as handle:
        for number, line in enumerate(handle, 1):
            tokens = line.split()
            if not tokens:
                continue
            kind = tokens[0]
            if kind not in allowed:
                raise ValueError(
                    f"{path}:{number}: unknown record type {kind!r} (expected one of "
                    f"{', '.join(allowed)})"
                )
            if len(tokens) < _COLUMNS[kind]:
                raise ValueError(
                    f"{path}:{number}: {kind} needs {_COLUMNS[kind] - 1} values, "
                    f"got {len(tokens) - 1}"
                )
            numeric = tokens[1:6] if kind in ("range2", "pseudorange2") else tokens[1:]
            try:
                finite = all(np.isfinite(float(x)) for x in numeric)
            except ValueError:
                raise ValueError(f"{path}:{number}: non-numeric value in {kind} line") from None
            if not finite:
                raise ValueError(f"{path}:{number}: NaN or infinite value in {kind} line")
            records[kind].append(tokens[1:])
    if not any(records.values()):
        raise ValueError(f"{path}: no {' / '.join(allowed)} records")
    return records


def load_librsf(path: str | os.PathLike) -> LibrsfLog:
    """Read a libRSF input file (``range2``, ``pseudorange2`` and ``odom2diff`` lines).

    Raises:
        ValueError: a missing file, an unknown record type, a line with too few,
            non-numeric or non-finite values (naming the file and line), or no records.
    """
    records = _read(path, ("range2", "pseudorange2", "odom2diff"))
    odometry = np.array(
        [[float(x) for x in row[:8]] for row in records["odom2diff"]], np.float64
    ).reshape(-1, 8)
    return LibrsfLog(
        ranges=_range_records(records["range2"]),
        pseudoranges=_range_records(records["pseudorange2"], np.float64),
        odometry=WheelOdometry(
            times=odometry[:, 0],
            speeds=odometry[:, 1:4].astype(np.float32),
            half_track=odometry[:, 4].astype(np.float32),
            variances=odometry[:, 5:8].astype(np.float32),
        ),
    )


def load_librsf_truth(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a libRSF ground-truth file (``point2`` lines).

    Returns:
        ``(times [G] float64, positions [G, 2] float32)``.

    Raises:
        ValueError: as :func:`load_librsf`.
    """
    rows = _read(path, ("point2",))["point2"]
    values = np.array([[float(x) for x in row[:3]] for row in rows], np.float64)
    return values[:, 0], values[:, 1:3].astype(np.float32)


def librsf_twists(odometry: WheelOdometry) -> Float[np.ndarray, "O 2"]:
    """Forward speed and turn rate ``[O, 2]`` (m/s, rad/s) from ``odom2diff`` columns.

    libRSF's differential-drive model reads the first speed column as
    :math:`c_1 = v - b\\,\\omega` and the second as :math:`c_2 = v + b\\,\\omega`, with
    :math:`b` the file's ``wheelbase`` value (half the track), so

    .. math:: v = (c_1 + c_2) / 2, \\qquad \\omega = (c_2 - c_1) / (2 b).

    Reading the columns as their labels say (right wheel, left wheel, full wheelbase)
    turns the wrong way at twice the rate.
    """
    c1, c2 = odometry.speeds[:, 0], odometry.speeds[:, 1]
    b = odometry.half_track
    if np.any(b <= 0):
        raise ValueError("odom2diff's wheelbase term b must be > 0")
    return np.stack([(c1 + c2) / 2, (c2 - c1) / (2 * b)], axis=-1).astype(np.float32)


def nearest_times(grid: Float[np.ndarray, " G"], times: Float[np.ndarray, " T"]) -> np.ndarray:
    """Index ``[T]`` of the nearest entry of the sorted ``grid`` to each of ``times``."""
    right = np.clip(np.searchsorted(grid, times), 0, len(grid) - 1)
    left = np.maximum(right - 1, 0)
    return np.where(np.abs(grid[left] - times) <= np.abs(grid[right] - times), left, right)


class RangeEpochs(NamedTuple):
    """Ranges (and odometry) on one time grid, ready for a filter or a smoother.

    Attributes:
        times: ``[T]`` float64 seconds, one per epoch.
        ranges: ``[T, L, 1]`` float32, metres; NaN where an anchor was not ranged.
            Pseudoranges less ``common``.
        anchors: ``[L, 2]`` float32, in the order of ``anchor_ids``.
        anchor_ids: ``[L]`` sorted identifiers.
        twists: ``[T, 2]`` ``(v, omega)`` of :func:`librsf_twists` at each epoch
            (zeros without odometry).
        common: ``[T]`` float64: what was taken off each epoch's ranges (pseudoranges:
            their smallest, a clock offset the models do not need; ranges: 0).
    """

    times: Float[np.ndarray, " T"]
    ranges: Float[np.ndarray, "T L 1"]
    anchors: Float[np.ndarray, "L 2"]
    anchor_ids: np.ndarray
    twists: Float[np.ndarray, "T 2"]
    common: Float[np.ndarray, " T"]


LIBRSF_KINDS = ("range", "pseudorange")
"""The record kinds :func:`librsf_epochs` arranges."""


def librsf_epochs(log: LibrsfLog, kind: str = "range", tolerance: float = 1e-3) -> RangeEpochs:
    """The log's ranges (``kind="range"``) or pseudoranges on one time grid: the
    odometry's epochs for ranges of a log with odometry, else the records' own times
    (a second record to one anchor at one time opens a second epoch at that time); one
    row per epoch and one column per anchor.

    Raises:
        ValueError: an unknown ``kind``, no such records, a range more than
            ``tolerance`` seconds from every epoch, two ranges to one anchor in an epoch,
            or an anchor id at two positions.
    """
    if kind not in LIBRSF_KINDS:
        raise ValueError(f"kind must be one of {', '.join(LIBRSF_KINDS)}, got {kind!r}")
    records = log.ranges if kind == "range" else log.pseudoranges
    if records.ranges.size == 0:
        raise ValueError(f"librsf_epochs: the log holds no {kind}2 records")
    has_odometry = kind == "range" and log.odometry.times.size > 0
    ids = np.unique(records.anchor_ids)
    anchors = np.zeros((len(ids), 2), np.float32)
    for index, name in enumerate(ids):
        positions = np.unique(records.anchors[records.anchor_ids == name], axis=0)
        if len(positions) != 1:
            raise ValueError(f"librsf_epochs: anchor {name} is at {len(positions)} positions")
        anchors[index] = positions[0]
    if has_odometry:
        times = log.odometry.times
        nearest = nearest_times(times, records.times)
        off = np.abs(times[nearest] - records.times) > tolerance
        if np.any(off):
            first = int(np.argmax(off))
            raise ValueError(
                f"librsf_epochs: the range at t={records.times[first]:.6f} s is more than "
                f"{tolerance} s from every epoch"
            )
    else:  # the records' own times; an anchor seen again at one time starts a new epoch
        counts: dict = {}
        rounds = np.zeros(len(records.times), np.int64)
        for index, key in enumerate(zip(records.times, records.anchor_ids, strict=True)):
            rounds[index] = counts.get(key, 0)
            counts[key] = rounds[index] + 1
        keys, nearest = np.unique(np.stack([records.times, rounds], 1), axis=0, return_inverse=True)
        times, nearest = keys[:, 0], nearest.ravel()
    columns = np.searchsorted(ids, records.anchor_ids)
    if len({(t, c) for t, c in zip(nearest, columns, strict=True)}) != len(nearest):
        raise ValueError("librsf_epochs: two ranges to one anchor in one epoch")
    values = records.ranges.astype(np.float64)
    common = np.zeros(len(times))
    if kind == "pseudorange":
        common = np.full(len(times), np.inf)
        np.minimum.at(common, nearest, values)
        common[~np.isfinite(common)] = 0.0
    ranges = np.full((len(times), len(ids), 1), np.nan, np.float32)
    ranges[nearest, columns, 0] = values - common[nearest]
    twists = librsf_twists(log.odometry) if has_odometry else np.zeros((len(times), 2), np.float32)
    return RangeEpochs(times, ranges, anchors, ids, twists, common)
