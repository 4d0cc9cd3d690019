"""TUM RGB-D trajectory files, the format ``evo`` (``evo_ape tum ...``) reads.

One pose per line, space separated; ``#`` comment lines and blank lines are ignored::

    timestamp tx ty tz qx qy qz qw

Planar poses ``(x, y, theta)`` map to ``tz = 0`` and the quaternion of a rotation by
``theta`` about z: ``(qx, qy, qz, qw) = (0, 0, sin(theta / 2), cos(theta / 2))``.

Example:
    >>> estimates = np.array([[0.0, 0.0, 0.0], [0.5, 0.1, 0.2], [1.0, 0.3, 0.4]])  # [T, 3]
    >>> write_tum("trajectory.tum", np.array([0.0, 0.5, 1.0]), estimates)  # True: stamps kept
    True
    >>> timestamps, poses = read_tum("trajectory.tum")
    >>> timestamps.tolist(), bool(np.allclose(poses, estimates))
    ([0.0, 0.5, 1.0], True)
"""

from __future__ import annotations

import os
import secrets
import warnings

import numpy as np

__all__ = ["TimestampWarning", "write_tum", "read_tum", "yaw_to_quaternion", "quaternion_to_yaw"]

_TUM_FORMAT = "timestamp tx ty tz qx qy qz qw"


class TimestampWarning(UserWarning):
    """:func:`write_tum` could not use the given timestamps and wrote the pose index."""


def yaw_to_quaternion(yaw: np.ndarray) -> np.ndarray:
    """``[...]`` yaw (rad) -> ``[..., 4]`` unit quaternion ``(qx, qy, qz, qw)`` about z."""
    half = 0.5 * np.asarray(yaw, dtype=np.float64)
    zeros = np.zeros_like(half)
    return np.stack([zeros, zeros, np.sin(half), np.cos(half)], axis=-1)


def quaternion_to_yaw(quaternion: np.ndarray) -> np.ndarray:
    """``[..., 4]`` quaternion ``(qx, qy, qz, qw)`` -> ``[...]`` yaw (rad, ``[-pi, pi]``).

    The z-y-x Euler yaw ``atan2(2 (qw qz + qx qy), 1 - 2 (qy^2 + qz^2))``, so a 3D
    trajectory read back keeps its heading. Scale-invariant: no normalisation needed.
    """
    q = np.asarray(quaternion, dtype=np.float64)
    qx, qy, qz, qw = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    norm_sq = np.sum(q * q, axis=-1)
    return np.arctan2(2.0 * (qw * qz + qx * qy), norm_sq - 2.0 * (qy * qy + qz * qz))


def write_tum(path: str | os.PathLike, timestamps: np.ndarray, poses: np.ndarray) -> bool:
    """Write ``poses [T, 3]`` (x, y, theta) with ``timestamps [T]`` as a TUM file, atomically.

    evo needs strictly increasing stamps. If the timestamps are all zero or not strictly
    increasing (orebro and freiburg-campus log zeros, csail repeats low-precision stamps,
    infinite-corridor wraps), the index ``0, 1, ..., T - 1`` is written as the timestamp
    instead, a :class:`TimestampWarning` naming the file says so, and the function
    returns ``False``; it returns ``True`` when the given stamps were written. The file is
    written to a temporary file in the same folder and moved into place with
    ``os.replace``, so a reader never sees a partial file; it gets the permissions of any
    new file (``0o666`` less the umask).

    Raises:
        ValueError: shapes other than ``[T]`` and ``[T, 3]``, or non-finite values.

    Example:
        >>> import warnings
        >>> with warnings.catch_warnings(record=True) as caught:
        ...     write_tum("odometry.tum", np.zeros(3), np.zeros((3, 3)))
        False
        >>> str(caught[0].message)
        'odometry.tum: the 3 timestamps are all zero; wrote the pose index 0..2 instead'
    """
    path = os.fspath(path)
    timestamps = np.asarray(timestamps, dtype=np.float64)
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 2 or poses.shape[1] != 3:
        raise ValueError(f"poses must have shape [T, 3] (x, y, theta), got {poses.shape}")
    if timestamps.shape != (poses.shape[0],):
        raise ValueError(
            f"timestamps must have shape [T] = ({poses.shape[0]},) to match poses, "
            f"got {timestamps.shape}"
        )
    if not np.isfinite(poses).all():
        raise ValueError("poses hold NaN or infinite values; cannot write a TUM file")
    if not np.isfinite(timestamps).all():
        raise ValueError("timestamps hold NaN or infinite values; cannot write a TUM file")
    problem = _timestamp_problem(timestamps)
    if problem is not None:
        count = poses.shape[0]
        warnings.warn(
            f"{path}: {problem}; wrote the pose index 0..{count - 1} instead",
            TimestampWarning,
            stacklevel=2,
        )
        timestamps = np.arange(count, dtype=np.float64)

    quaternions = yaw_to_quaternion(poses[:, 2])
    table = np.column_stack(
        [timestamps, poses[:, 0], poses[:, 1], np.zeros(poses.shape[0]), quaternions]
    )
    folder, name = os.path.split(os.path.abspath(path))
    temporary = os.path.join(folder, f".{name}.{secrets.token_hex(6)}.tmp")
    # os.open applies the umask to 0o666, as open() does (tempfile.mkstemp would give 0o600).
    handle = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(handle, "w") as stream:
            stream.write(f"# {_TUM_FORMAT}\n")
            # repr() is the shortest text that reads back as the same float64.
            stream.writelines(" ".join(map(repr, row)) + "\n" for row in table.tolist())
        os.replace(temporary, path)
    except BaseException:
        if os.path.exists(temporary):
            os.remove(temporary)
        raise
    return problem is None


def _timestamp_problem(timestamps: np.ndarray) -> str | None:
    """Why ``timestamps`` cannot be written as TUM stamps, or ``None`` when they can."""
    count = timestamps.shape[0]
    if not np.any(timestamps != 0.0):
        return f"the {count} timestamps are all zero"
    steps = np.diff(timestamps)
    stalls = np.flatnonzero(steps <= 0.0)
    if stalls.size == 0:
        return None
    first = int(stalls[0]) + 1
    return (
        f"the timestamps are not strictly increasing ({stalls.size} of {count - 1} steps "
        f"do not increase, the first at pose {first}: {float(timestamps[first])!r} after "
        f"{float(timestamps[first - 1])!r})"
    )


def read_tum(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a TUM file into ``(timestamps [T] float64, poses [T, 3] float64)``.

    ``poses`` are ``(tx, ty, yaw)``; ``tz`` and roll / pitch are dropped.

    Raises:
        ValueError: missing file, a line without 8 numeric columns, a zero quaternion, or
            no pose at all; the message names the file and line number.
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise ValueError(f"TUM trajectory not found: {path}")
    rows = []
    with open(path) as stream:
        for line_number, line in enumerate(stream, start=1):
            text = line.strip()
            if not text or text.startswith("#"):
                continue
            tokens = text.split()
            if len(tokens) != 8:
                raise ValueError(
                    f"{path}:{line_number}: {len(tokens)} columns, expected 8 ({_TUM_FORMAT})"
                )
            try:
                row = [float(token) for token in tokens]
            except ValueError:
                raise ValueError(
                    f"{path}:{line_number}: non-numeric value in TUM line ({_TUM_FORMAT})"
                ) from None
            if not np.isfinite(row).all():
                raise ValueError(f"{path}:{line_number}: NaN or infinite value in TUM line")
            if not any(row[4:8]):
                raise ValueError(f"{path}:{line_number}: zero quaternion")
            rows.append(row)
    if not rows:
        raise ValueError(f"{path}: no poses (expected lines '{_TUM_FORMAT}')")
    table = np.array(rows, dtype=np.float64)
    poses = np.column_stack([table[:, 1], table[:, 2], quaternion_to_yaw(table[:, 4:8])])
    return table[:, 0], poses
