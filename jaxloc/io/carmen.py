"""CARMEN "corrected" laser logs (Radish / Freiburg datasets in ``../shared/data/carmen``).

Format (one message per line, space separated; the files are gzip text, plain text is
accepted too)::

    ODOM x y theta tv rv accel ts host logger_ts
    FLASER n r_1 .. r_n x y theta odom_x odom_y odom_theta ts host logger_ts
    NEFF k | PARAM name value ... | # comment          (ignored)

so a FLASER line has exactly ``n + 11`` tokens. Ranges are metres; the ``n`` beams span
180 deg counter-clockwise starting at -90 deg (the robot's right), with CARMEN's own
spacing rule (:func:`carmen_beam_angles`). In the corrected logs ``x y theta`` (and the
``odom_*`` copy) is the SLAM-corrected pose of the scan, used here as reference poses.

Two traps that this loader handles:

* **No-return readings** are logged as the sensor's maximum, which differs per log
  (81.83 / 81.91 SICK, 50.0, 51.0x-51.25, 32.767). A reading ``>= log maximum - 0.5 m`` is
  a no-return and becomes ``inf``; so does a beam that reads the same value in every scan
  of a log (acapulco's last beam always reads 50.0 while its log maximum is 51.25).
* **The ODOM lines leak ground truth.** The correction tool wrote an ODOM line right after
  each FLASER that equals that scan's corrected pose (an "anchor") and re-based the raw
  odometry that follows on it. The last ODOM before FLASER ``k`` is therefore the corrected
  pose ``k - 1`` plus a few centimetres of motion: a filter fed with it is not localizing.
  :func:`load_carmen` builds the honest track instead (see :func:`honest_increments`).

Example:
    >>> log_path, map_path = carmen_paths("intel", default_data_root())  # doctest: +SKIP
    >>> log = load_carmen(log_path)  # doctest: +SKIP
    >>> log.ranges.shape, log.odometry_increments.shape  # doctest: +SKIP
    ((910, 180), (910, 3))
"""

from __future__ import annotations

import dataclasses
import gzip
import os
import zlib

import numpy as np

from jaxloc.geometry import wrap_angle_np

__all__ = [
    "CARMEN_DATASETS",
    "CarmenLog",
    "load_carmen",
    "carmen_paths",
    "carmen_beam_angles",
    "honest_increments",
    "relative_poses",
    "chain_increments",
    "default_data_root",
]

CARMEN_DATASETS: tuple[str, ...] = (
    "acapulco",
    "aces",
    "belgioioso",
    "csail",
    "edmonton",
    "fhw",
    "freiburg-079",
    "freiburg-101",
    "freiburg-campus",
    "infinite-corridor",
    "intel",
    "orebro",
    "seattle",
)
"""Names of the 13 corrected logs in ``../shared/data/carmen`` (``NAME-corrected.log.gz``)."""

_DATASETS_WITHOUT_MAP = ("seattle",)

NO_RETURN_MARGIN = 0.5
"""Readings within this many metres of the log maximum are no-returns."""

ANCHOR_TOLERANCE = 1e-4
"""An ODOM line equals a scan's pose when x, y and wrapped theta agree within this."""

CONSTANT_BEAM_MIN_SCANS = 10
"""A beam constant over all scans is a stuck no-return beam only if the log has this many."""

_FLASER_FORMAT = "FLASER n r_1..r_n x y theta odom_x odom_y odom_theta ts host logger_ts"
_ODOM_FORMAT = "ODOM x y theta tv rv accel ts host logger_ts"


@dataclasses.dataclass(frozen=True)
class CarmenLog:
    """One CARMEN log, scan-aligned (``S`` scans of ``n`` beams).

    Attributes:
        ranges: ``[S, n]`` float32 metres; no-return readings are ``inf``; zero or
            negative readings are kept (sensor models drop readings ``<= min range``).
        beam_angles: ``[n]`` float32 radians in the robot frame (counter-clockwise, 0 ahead).
        poses: ``[S, 3]`` float32 SLAM-corrected pose ``(x, y, theta)`` of each scan.
        odometry: ``[S, 3]`` float32 honest odometry track: ``honest_increments`` chained
            (in float64) from ``poses[0]``, so ``odometry[0] == poses[0]``.
        odometry_increments: ``[S, 3]`` float32 increment ``(dx, dy, dtheta)`` from scan
            ``k - 1`` to scan ``k`` in the frame of scan ``k - 1``; row 0 is zero.
        timestamps: ``[S]`` float64 seconds (the FLASER ``ts`` field; all zero in orebro and
            freiburg-campus, low precision in csail and belgioioso, wrapped in
            infinite-corridor).
        name: file stem without ``-corrected.log[.gz]``, e.g. ``"intel"``.
        max_range: the no-return threshold used (metres): log maximum minus 0.5 m.
        path: the file that was read.
        odometry_missing: ``[S]`` bool, scan gaps without any odometry reading (their
            increment is zero but the robot may have moved); row 0 is False.
    """

    ranges: np.ndarray
    beam_angles: np.ndarray
    poses: np.ndarray
    odometry: np.ndarray
    odometry_increments: np.ndarray
    timestamps: np.ndarray
    name: str
    max_range: float
    path: str = ""
    odometry_missing: np.ndarray | None = None

    @property
    def num_scans(self) -> int:
        """``S``, the number of FLASER scans."""
        return int(self.ranges.shape[0])

    @property
    def num_beams(self) -> int:
        """``n``, the number of beams per scan."""
        return int(self.ranges.shape[1])


def default_data_root() -> str:
    """Absolute path of ``../shared/data`` relative to the project root (may not exist)."""
    project_root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    return os.path.abspath(os.path.join(project_root, "..", "shared", "data"))


def carmen_beam_angles(num_beams: int) -> np.ndarray:
    """CARMEN beam angles ``[n]`` float32 radians, from -90 deg counter-clockwise over 180 deg.

    Odd ``n`` includes both ends (spacing ``180 / (n - 1)`` deg: 181 -> 1 deg, 361 -> 0.5 deg,
    last beam at +90 deg); even ``n`` does not (spacing ``180 / n`` deg: 180 -> 1 deg,
    360 -> 0.5 deg, last beam at +90 deg minus one step), as CARMEN's own reader does.
    """
    if isinstance(num_beams, bool) or int(num_beams) != num_beams or num_beams < 2:
        raise ValueError(f"num_beams must be an integer >= 2, got {num_beams!r}")
    num_beams = int(num_beams)
    spacing_deg = 180.0 / (num_beams - 1) if num_beams % 2 else 180.0 / num_beams
    angles_deg = -90.0 + spacing_deg * np.arange(num_beams, dtype=np.float64)
    return np.deg2rad(angles_deg).astype(np.float32)


def relative_poses(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pose of ``b`` in the frame of ``a`` (NumPy, float64): ``a^-1 (+) b``, ``[..., 3]``."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    dx, dy = b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]
    return np.stack(
        [c * dx + s * dy, -s * dx + c * dy, wrap_angle_np(b[..., 2] - a[..., 2])], axis=-1
    )


def chain_increments(start: np.ndarray, increments: np.ndarray) -> np.ndarray:
    """Dead-reckon ``[S, 3]`` poses from ``start [3]`` and ``increments [S, 3]`` (row 0 unused).

    ``pose[0] = start`` and ``pose[k] = pose[k-1] (+) increments[k]``, computed in float64
    with a cumulative sum (exact, no Python loop). Returns float64; theta wrapped to
    ``[-pi, pi]``.
    """
    start = np.asarray(start, dtype=np.float64)
    increments = np.asarray(increments, dtype=np.float64)
    if start.shape != (3,) or increments.ndim != 2 or increments.shape[1] != 3:
        raise ValueError(
            f"chain_increments expects start [3] and increments [S, 3], got "
            f"{start.shape} and {increments.shape}"
        )
    steps = increments.copy()
    steps[0] = 0.0
    headings = start[2] + np.cumsum(steps[:, 2])
    previous_heading = np.concatenate([[start[2]], headings[:-1]])
    c, s = np.cos(previous_heading), np.sin(previous_heading)
    x = start[0] + np.cumsum(c * steps[:, 0] - s * steps[:, 1])
    y = start[1] + np.cumsum(s * steps[:, 0] + c * steps[:, 1])
    return np.stack([x, y, wrap_angle_np(headings)], axis=-1)


def honest_increments(
    scan_poses: np.ndarray,
    odom_poses: np.ndarray,
    odom_gap: np.ndarray,
    tolerance: float = ANCHOR_TOLERANCE,
    return_missing: bool = False,
):
    """Odometry increments ``[S, 3]`` that do not leak the corrected poses.

    Args:
        scan_poses: ``[S, 3]`` corrected pose of each FLASER.
        odom_poses: ``[M, 3]`` ``(x, y, theta)`` of every ODOM line, in file order.
        odom_gap: ``[M]`` int, number of FLASER lines before each ODOM line (so ODOM lines
            between FLASER ``k - 1`` and FLASER ``k`` have gap ``k``); non-decreasing.
        tolerance: anchor test tolerance on x, y and wrapped theta.

    Returns:
        ``[S, 3]`` float64; row ``k`` is the motion from scan ``k - 1`` to scan ``k`` in the
        frame of scan ``k - 1``; row 0 is zero. For gap ``k``:

        * its first ODOM equals ``scan_poses[k - 1]`` (an anchor): the relative pose from that
          anchor to the last ODOM of the gap (zero if the anchor is the only ODOM there);
        * otherwise (an ordinary log): last ODOM before FLASER ``k - 1`` to last ODOM before
          FLASER ``k``; zero if the gap holds no ODOM; if no ODOM precedes FLASER ``k - 1``,
          from the first to the last ODOM of the gap.

        With ``return_missing=True`` also ``missing [S]`` bool: gap ``k`` holds no odometry
        reading at all (no ODOM line, or only the anchor), so its zero increment means
        "unknown motion", not "stood still" (orebro: 219 of 236 gaps).
    """
    scan_poses = np.asarray(scan_poses, dtype=np.float64)
    odom_poses = np.asarray(odom_poses, dtype=np.float64).reshape(-1, 3)
    odom_gap = np.asarray(odom_gap, dtype=np.int64).reshape(-1)
    num_scans = scan_poses.shape[0]
    increments = np.zeros((num_scans, 3), dtype=np.float64)
    missing = np.zeros((num_scans,), dtype=bool)
    if num_scans < 2 or odom_poses.shape[0] == 0:
        missing[1:] = True
        return (increments, missing) if return_missing else increments
    gaps = np.arange(1, num_scans)
    first = np.searchsorted(odom_gap, gaps, side="left")  # first ODOM of gap k
    end = np.searchsorted(odom_gap, gaps, side="right")  # one past its last ODOM
    last = end - 1
    count = end - first
    before_previous = first - 1  # last ODOM before FLASER k - 1 (-1 if none)

    safe_first = np.minimum(first, odom_poses.shape[0] - 1)
    difference = odom_poses[safe_first] - scan_poses[gaps - 1]
    anchored = (
        (count > 0)
        & (np.abs(difference[:, 0]) <= tolerance)
        & (np.abs(difference[:, 1]) <= tolerance)
        & (np.abs(wrap_angle_np(difference[:, 2])) <= tolerance)
    )
    start = np.where(anchored | (before_previous < 0), first, before_previous)
    has_motion = count > 0
    safe_start = np.clip(start, 0, odom_poses.shape[0] - 1)
    safe_last = np.clip(last, 0, odom_poses.shape[0] - 1)
    motion = relative_poses(odom_poses[safe_start], odom_poses[safe_last])
    increments[1:] = np.where(has_motion[:, None], motion, 0.0)
    missing[1:] = (count == 0) | (anchored & (count == 1))
    return (increments, missing) if return_missing else increments


def _read_text(path: str | os.PathLike, what: str) -> str:
    """Whole file as text, gunzipped if it starts with the gzip magic bytes."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise ValueError(f"{what} not found: {path}")
    with open(path, "rb") as handle:
        raw = handle.read()
    if raw[:2] == b"\x1f\x8b":
        try:
            raw = gzip.decompress(raw)
        except (OSError, EOFError, zlib.error) as error:
            raise ValueError(f"{what} {path} is not a valid gzip file: {error}") from error
    return raw.decode("utf-8", errors="replace")


def _is_number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def _first_bad_token(tokens: list[str]) -> str | None:
    for token in tokens:
        if not _is_number(token):
            return token
    return None


def _parse(path: str, text: str):
    """Tokenise a CARMEN log; every error names ``path:line``."""
    flaser_lines: list[int] = []
    flaser_numeric: list[str] = []  # n + 7 numeric tokens per scan: ranges, pose, odom, ts
    odom_lines: list[int] = []
    odom_numeric: list[str] = []  # x y theta per ODOM
    odom_gap: list[int] = []
    num_beams = None
    for line_number, line in enumerate(text.splitlines(), start=1):
        if line.startswith("FLASER"):
            tokens = line.split()
            if tokens[0] != "FLASER":
                continue
            if len(tokens) < 2:
                raise ValueError(f"{path}:{line_number}: FLASER line has no beam count")
            try:
                n = int(tokens[1])
            except ValueError:
                raise ValueError(
                    f"{path}:{line_number}: FLASER beam count {tokens[1]!r} is not an integer"
                ) from None
            if n < 2:
                raise ValueError(f"{path}:{line_number}: FLASER beam count {n} is < 2")
            if len(tokens) != n + 11:
                raise ValueError(
                    f"{path}:{line_number}: FLASER line has {len(tokens)} tokens, expected "
                    f"n + 11 = {n + 11} for n = {n} ({_FLASER_FORMAT}); truncated line?"
                )
            if num_beams is None:
                num_beams = n
            elif n != num_beams:
                raise ValueError(
                    f"{path}:{line_number}: FLASER has {n} beams but earlier scans have "
                    f"{num_beams}; mixed beam counts are not supported"
                )
            flaser_lines.append(line_number)
            flaser_numeric.extend(tokens[2 : n + 9])
        elif line.startswith("ODOM"):
            tokens = line.split()
            if tokens[0] != "ODOM":
                continue
            if len(tokens) < 4:
                raise ValueError(
                    f"{path}:{line_number}: ODOM line has {len(tokens)} tokens, expected at "
                    f"least x y theta ({_ODOM_FORMAT})"
                )
            odom_lines.append(line_number)
            odom_numeric.extend(tokens[1:4])
            odom_gap.append(len(flaser_lines))
    if not flaser_lines:
        raise ValueError(f"{path}: no FLASER lines (expected '{_FLASER_FORMAT}')")

    width = num_beams + 7
    try:
        flaser = np.array(flaser_numeric, dtype=np.float64).reshape(len(flaser_lines), width)
    except ValueError:
        for index, line_number in enumerate(flaser_lines):
            bad = _first_bad_token(flaser_numeric[index * width : (index + 1) * width])
            if bad is not None:
                raise ValueError(
                    f"{path}:{line_number}: non-numeric token {bad!r} in FLASER line "
                    f"({_FLASER_FORMAT})"
                ) from None
        raise
    try:
        odom = np.array(odom_numeric, dtype=np.float64).reshape(len(odom_lines), 3)
    except ValueError:
        for index, line_number in enumerate(odom_lines):
            bad = _first_bad_token(odom_numeric[3 * index : 3 * index + 3])
            if bad is not None:
                raise ValueError(
                    f"{path}:{line_number}: non-numeric token {bad!r} in ODOM x y theta "
                    f"({_ODOM_FORMAT})"
                ) from None
        raise

    bad_rows = ~np.isfinite(flaser).all(axis=1)
    if bad_rows.any():
        line_number = flaser_lines[int(np.argmax(bad_rows))]
        raise ValueError(f"{path}:{line_number}: FLASER line holds a NaN or infinite value")
    bad_rows = ~np.isfinite(odom).all(axis=1)
    if bad_rows.any():
        line_number = odom_lines[int(np.argmax(bad_rows))]
        raise ValueError(f"{path}:{line_number}: ODOM pose holds a NaN or infinite value")
    return flaser, odom, np.asarray(odom_gap, dtype=np.int64), num_beams


def _mark_no_returns(ranges: np.ndarray) -> tuple[np.ndarray, float]:
    """``inf`` for readings ``>= max - 0.5 m`` and for beams stuck at one positive value."""
    threshold = float(ranges.max()) - NO_RETURN_MARGIN
    no_return = ranges >= threshold
    if ranges.shape[0] >= CONSTANT_BEAM_MIN_SCANS:
        stuck = (ranges.min(axis=0) == ranges.max(axis=0)) & (ranges[0] > 0.0)
        no_return |= stuck[None, :]
    return np.where(no_return, np.inf, ranges), threshold


def _dataset_name(path: str) -> str:
    name = os.path.basename(path)
    for suffix in (".gz", ".log", "-corrected"):
        if name.endswith(suffix):
            name = name[: -len(suffix)]
    return name


def load_carmen(path: str | os.PathLike) -> CarmenLog:
    """Read a CARMEN corrected log (``NAME-corrected.log.gz`` or plain text) into a CarmenLog.

    Ranges become float32 metres with no-returns as ``inf`` (module docstring); poses are the
    FLASER corrected poses; odometry is the honest track of :func:`honest_increments`
    chained from ``poses[0]`` in float64. Nothing is cached.

    Raises:
        ValueError: the file is missing, holds no FLASER line, or a FLASER / ODOM line is
            malformed (wrong token count, non-numeric or non-finite token); the message names
            the file and line number.
    """
    path = os.fspath(path)
    text = _read_text(path, "CARMEN log")
    flaser, odom, odom_gap, num_beams = _parse(path, text)
    ranges, threshold = _mark_no_returns(flaser[:, :num_beams])
    poses = flaser[:, num_beams : num_beams + 3]
    timestamps = flaser[:, num_beams + 6].copy()

    increments, missing = honest_increments(poses, odom, odom_gap, return_missing=True)
    odometry = chain_increments(poses[0], increments)
    return CarmenLog(
        ranges=ranges.astype(np.float32),
        beam_angles=carmen_beam_angles(num_beams),
        poses=poses.astype(np.float32),
        odometry=odometry.astype(np.float32),
        odometry_increments=increments.astype(np.float32),
        timestamps=timestamps,
        name=_dataset_name(path),
        max_range=threshold,
        path=path,
        odometry_missing=missing,
    )


def carmen_paths(
    name: str, data_root: str | os.PathLike, require_map: bool = True
) -> tuple[str, str | None]:
    """Paths ``(log_path, map_yaml_path)`` of a known CARMEN dataset.

    Args:
        name: one of :data:`CARMEN_DATASETS`.
        data_root: the shared data folder holding ``carmen/`` (e.g. :func:`default_data_root`),
            or the ``carmen`` folder itself.
        require_map: seattle has no map; with ``False`` its map path is ``None`` instead of
            an error.

    Raises:
        ValueError: unknown name (the message lists the known ones), a dataset without a
            map while ``require_map``, or a file that is not there.
    """
    if name not in CARMEN_DATASETS:
        raise ValueError(
            f"unknown CARMEN dataset {name!r}; known datasets: {', '.join(CARMEN_DATASETS)}"
        )
    data_root = os.fspath(data_root)
    carmen_dir = os.path.join(data_root, "carmen")
    if not os.path.isdir(carmen_dir):
        carmen_dir = data_root
    log_path = os.path.join(carmen_dir, f"{name}-corrected.log.gz")
    if not os.path.isfile(log_path):
        raise ValueError(f"CARMEN log of {name!r} not found: {log_path}")
    if name in _DATASETS_WITHOUT_MAP:
        if require_map:
            raise ValueError(
                f"CARMEN dataset {name!r} has no map in {os.path.join(carmen_dir, 'maps')}; "
                f"datasets with maps: "
                f"{', '.join(d for d in CARMEN_DATASETS if d not in _DATASETS_WITHOUT_MAP)}"
                f" (pass require_map=False to get only the log path)"
            )
        return log_path, None
    map_path = os.path.join(carmen_dir, "maps", f"{name}.yaml")
    if not os.path.isfile(map_path):
        raise ValueError(f"map of CARMEN dataset {name!r} not found: {map_path}")
    return log_path, map_path
