"""Wall lines from a 2D laser scan: Hough transform, then least squares in normal form.

Olszewski, Siemiatkowska et al. ("Mobile robot localization using laser range scanner
and omnicamera", section 2)
find the walls around a robot in two stages: a Hough transform groups collinear scan
points, then each group is refined by least squares in the normal form

    x cos(a) + y sin(a) = c,                                                  (2.1)

minimising over ``(a, c)``

    delta(a, c) = sum_i (R_i cos(a - phi_i) - c)^2                            (2.2)

for the points ``(R_i, phi_i)`` of the group. A wall line gives the robot's heading
relative to the wall and its perpendicular distance to it; the paper reports errors
under 0.3 degrees and 0.2 cm in a corridor.

Conventions (every line this module returns):

* Lines live in the **sensor frame**: beam ``i`` at angle ``phi_i`` with range ``R_i``
  is the point ``p_i = (R_i cos phi_i, R_i sin phi_i)``.
* ``(a, c)`` is in normal form with ``c >= 0`` and ``a`` in ``(-pi, pi]``: ``c`` is
  the perpendicular distance from the sensor to the line and ``n = (cos a, sin a)``
  is the unit normal pointing **from the sensor towards the wall**; ``c n`` is the
  foot of the perpendicular. A line through the sensor (``c = 0``) keeps the ``a``
  it was computed with.
* ``R_i cos(a - phi_i) - c = n . p_i - c`` is the signed perpendicular distance of
  point ``i`` from the line (negative on the sensor's side).

The least-squares solution in closed form. With weights ``w_i`` (the inlier mask),
``W = sum_i w_i``, centroid ``m = sum_i w_i p_i / W`` and scatter matrix
``S = sum_i w_i (p_i - m)(p_i - m)^T``, setting d delta / dc = 0 gives ``c = n . m``,
so ``delta = n^T S n``, the squared perpendicular distances: (2.2) is total least
squares. Writing ``n^T S n`` in the double angle,

    delta(a) = (Sxx + Syy) / 2 + (Sxx - Syy) / 2 cos 2a + Sxy sin 2a,

it is minimal where ``(cos 2a, sin 2a)`` points against ``(Sxx - Syy, 2 Sxy)``:

    a* = 1/2 atan2(-2 Sxy, Syy - Sxx),    c* = m_x cos a* + m_y sin a*,          (*)

then flipped to ``c >= 0``. ``n`` is the eigenvector of ``S`` with the smaller
eigenvalue (the principal axis of the points is the wall direction), and
``delta(a*, c*) = (Sxx + Syy) / 2 - sqrt(((Sxx - Syy) / 2)^2 + Sxy^2)``.

The pipeline of :func:`fit_wall_lines`, all static shapes (``P`` beams, ``K`` lines):

1. Sequential Hough extraction. Each round votes the points no line has taken yet
   into a fixed ``[A, C]`` accumulator (:func:`hough_accumulator`: normals
   ``a_j = j pi / A``, signed offsets in ``[-max_offset, max_offset)``) and takes
   its top cell outside the suppression windows of earlier rounds (wrap-aware:
   ``(a, c)`` and ``(a + pi, -c)`` are one line). Re-voting, rather than reading
   many peaks off one accumulator as :func:`hough_lines` does, drops the ghost
   peaks a near wall spreads around its own.
2. The peak's line takes the untaken points within ``inlier_threshold`` and is
   refitted with (*), re-assigning inliers, ``num_iterations`` times; a line with
   fewer than ``min_points`` points, at the peak or after the refits, is dropped.
   Rounds stop after ``num_candidates``, at ``K`` lines, or when no cell has
   ``min_points`` votes left (a ``while_loop``).
3. Every point goes to its nearest line (within the threshold), which settles the
   points near corners, and each line is refitted by (*) once more: the only
   differentiable stage.

Invalid lines are zero-filled (angle, offset, rms, inliers, num_inliers), so the
outputs hold no NaN for any input, under jit and vmap. The fitted ``(a, c)`` are
differentiable in the ranges and beam angles with the inlier sets held fixed (the
Hough and assignment stages are piecewise constant and carry no gradient).

Example:
    >>> angles = jnp.linspace(-jnp.pi / 2, jnp.pi / 2, 361)
    >>> ranges = 1.0 / jnp.maximum(jnp.sin(angles), 1e-3)   # a wall at y = 1 m
    >>> lines = jax.jit(fit_wall_lines)(jnp.where(angles > 0.1, ranges, jnp.inf), angles)
    >>> round(float(lines.angle[0]), 4), round(float(lines.offset[0]), 4), bool(lines.valid[0])
    (1.5708, 1.0, True)
    >>> heading, distance = wall_heading_and_distance(lines.angle, lines.offset)
    >>> round(float(heading[0]), 4), round(float(distance[0]), 4)   # along the wall, 1 m off
    (0.0, 1.0)
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
from flax import struct
from jaxtyping import Array, Bool, Float, Int

from jaxloc._validation import static_number
from jaxloc.geometry import canonical_angle, safe_atan2

__all__ = [
    "HoughLines",
    "WallLines",
    "assign_inliers",
    "fit_line",
    "fit_wall_lines",
    "hough_accumulator",
    "hough_lines",
    "line_residuals",
    "lines_to_sensor",
    "lines_to_world",
    "normalize_lines",
    "scan_points",
    "wall_heading_and_distance",
]


class HoughLines(NamedTuple):
    """Hough peaks, strongest first (``[K]`` each): normal-form ``angle`` and ``offset``
    (the module's convention, at the peak cell's centre), ``votes`` and ``valid``
    (``votes >= min_votes``)."""

    angle: Float[Array, "K"]
    offset: Float[Array, "K"]
    votes: Int[Array, "K"]
    valid: Bool[Array, "K"]


@struct.dataclass
class WallLines:
    """Wall lines fitted to one scan, in the sensor frame, valid ones first by size.

    ``angle [K]`` and ``offset [K]``: the line ``x cos(angle) + y sin(angle) = offset``
    with ``offset >= 0`` (metres, the perpendicular distance from the sensor) and
    ``angle`` in ``(-pi, pi]`` (the normal points from the sensor to the wall);
    ``inliers [K, P]``: the beams assigned to each line (disjoint); ``valid [K]``;
    ``num_inliers [K]``; ``rms [K]``: root-mean-square perpendicular residual of the
    inliers (metres). Invalid lines are all zeros.
    """

    angle: Float[Array, "K"]
    offset: Float[Array, "K"]
    inliers: Bool[Array, "K P"]
    valid: Bool[Array, "K"]
    num_inliers: Int[Array, "K"]
    rms: Float[Array, "K"]


# ----------------------------------------------------------------------------------------
# Boundary checks (Python values only: they run at trace time, never inside jit).


def _check_scan(ranges, beam_angles, mask):
    """``ranges [P]``, ``beam_angles [P]`` and ``mask [P]`` (or None) as arrays."""
    ranges = jnp.asarray(ranges)
    if not jnp.issubdtype(ranges.dtype, jnp.floating):
        ranges = ranges.astype(jnp.float32)
    beam_angles = jnp.asarray(beam_angles)
    if ranges.ndim != 1 or ranges.shape[0] < 1:
        raise ValueError(
            f"ranges must be a 1-D array [P] of one scan (vmap over scans), "
            f"got shape {ranges.shape}"
        )
    if beam_angles.shape != ranges.shape:
        raise ValueError(
            f"beam_angles must have the shape of ranges {ranges.shape}, got {beam_angles.shape}"
        )
    beam_angles = beam_angles.astype(ranges.dtype)
    if mask is None:
        mask = jnp.ones(ranges.shape, dtype=bool)
    else:
        mask = jnp.asarray(mask)
        if mask.shape != ranges.shape:
            raise ValueError(f"mask must have the shape of ranges {ranges.shape}, got {mask.shape}")
        if mask.dtype != jnp.bool_:
            raise ValueError(f"mask must be boolean, got dtype {mask.dtype}")
    return ranges, beam_angles, mask


# ----------------------------------------------------------------------------------------
# Angles and frames.


def normalize_lines(
    angle: Float[Array, "..."], offset: Float[Array, "..."]
) -> tuple[Float[Array, "..."], Float[Array, "..."]]:
    """The same lines with ``offset >= 0`` and ``angle`` in ``(-pi, pi]``.

    ``(a, c)`` and ``(a + pi, -c)`` are one line; the representative with ``c >= 0``
    has its normal pointing from the frame's origin to the line.
    """
    angle = jnp.asarray(angle)
    offset = jnp.asarray(offset)
    flip = offset < 0.0
    return canonical_angle(jnp.where(flip, angle + math.pi, angle)), jnp.abs(offset)


def _check_pose(pose):
    pose = jnp.asarray(pose)
    if pose.shape != (3,):
        raise ValueError(
            f"pose must be one (x, y, theta) of shape [3] (vmap over poses), got {pose.shape}"
        )
    return pose


def lines_to_world(
    angle: Float[Array, "K"], offset: Float[Array, "K"], pose: Float[Array, "3"]
) -> tuple[Float[Array, "K"], Float[Array, "K"]]:
    """Lines from the frame at ``pose = (x, y, theta)`` (e.g. the sensor's world pose)
    to the world frame.

    The normal turns by ``theta``: ``A = a + theta``; a point ``c n`` of the line maps
    to ``t + R(theta) c n``, so ``C = c + x cos A + y sin A``. The result is normalised
    (``C >= 0``: its normal points from the world origin to the line).
    """
    pose = _check_pose(pose)
    world_angle = jnp.asarray(angle) + pose[2]
    world_offset = (
        jnp.asarray(offset) + pose[0] * jnp.cos(world_angle) + pose[1] * jnp.sin(world_angle)
    )
    return normalize_lines(world_angle, world_offset)


def lines_to_sensor(
    angle: Float[Array, "K"], offset: Float[Array, "K"], pose: Float[Array, "3"]
) -> tuple[Float[Array, "K"], Float[Array, "K"]]:
    """World-frame lines seen from a sensor at ``pose`` (the inverse of
    :func:`lines_to_world`): ``a = A - theta``, ``c = C - x cos A - y sin A``,
    normalised to the module's convention. Use it to predict the walls a scan
    should show from a pose hypothesis."""
    pose = _check_pose(pose)
    angle = jnp.asarray(angle)
    offset = jnp.asarray(offset) - pose[0] * jnp.cos(angle) - pose[1] * jnp.sin(angle)
    return normalize_lines(angle - pose[2], offset)


def wall_heading_and_distance(
    angle: Float[Array, "..."],
    offset: Float[Array, "..."],
    reference_heading: Float[Array, "..."] | float | None = None,
) -> tuple[Float[Array, "..."], Float[Array, "..."]]:
    """The robot's heading relative to a wall and its perpendicular distance to it.

    For a sensor-frame line ``(a, c)`` the wall runs along ``a - pi/2`` (or
    ``a + pi/2``), so the rotation from the wall's direction to the robot's x axis is

        heading = pi/2 - a   (mod pi),        distance = c.

    A line fixes the heading only modulo ``pi`` (nothing in it says which way along
    the corridor is forward): without ``reference_heading`` the result is in
    ``[-pi/2, pi/2]``; with it, the one of ``heading``, ``heading + pi`` nearest to
    the reference (e.g. from odometry), wrapped to ``(-pi, pi]``. The wall is on the
    robot's left where ``sin(a) > 0``. Example: in a corridor along the world x axis
    a robot at heading ``theta`` gets ``heading = theta (mod pi)`` from either wall.
    """
    angle = jnp.asarray(angle)
    offset = jnp.asarray(offset)
    heading = 0.5 * math.pi - angle
    heading = heading - math.pi * jnp.round(heading / math.pi)
    if reference_heading is not None:
        reference = jnp.asarray(reference_heading, dtype=heading.dtype)
        step = heading - reference
        heading = canonical_angle(reference + step - math.pi * jnp.round(step / math.pi))
    return heading, offset


# ----------------------------------------------------------------------------------------
# Points, residuals, least squares.


def _valid_points(ranges, beam_angles, mask):
    """Beams that give a point: in the mask, finite positive range, finite angle."""
    return mask & jnp.isfinite(ranges) & (ranges > 0.0) & jnp.isfinite(beam_angles)


def scan_points(ranges: Float[Array, "P"], beam_angles: Float[Array, "P"]) -> Float[Array, "P 2"]:
    """Sensor-frame points ``(R_i cos phi_i, R_i sin phi_i)``, ``[P, 2]``.

    Beams with a non-finite or non-positive range, or a non-finite angle, give
    ``(0, 0)`` rather than NaN or inf.
    """
    ranges, beam_angles, _ = _check_scan(ranges, beam_angles, None)
    return _points(
        ranges, beam_angles, _valid_points(ranges, beam_angles, jnp.ones_like(ranges, bool))
    )


def _points(ranges, beam_angles, valid):
    safe = jnp.where(valid, ranges, 0.0)
    angles = jnp.where(valid, beam_angles, 0.0)
    return jnp.stack([safe * jnp.cos(angles), safe * jnp.sin(angles)], axis=-1)


def _residuals(points, angle, offset):
    """``n . p_i - c`` for lines ``[K]`` and points ``[P, 2]`` -> ``[K, P]``."""
    return (
        jnp.cos(angle)[:, None] * points[None, :, 0]
        + jnp.sin(angle)[:, None] * points[None, :, 1]
        - offset[:, None]
    )


def line_residuals(
    ranges: Float[Array, "P"],
    beam_angles: Float[Array, "P"],
    angle: Float[Array, "K"],
    offset: Float[Array, "K"],
) -> Float[Array, "K P"]:
    """Signed perpendicular distances ``R_i cos(a_k - phi_i) - c_k``, ``[K, P]``
    (positive beyond the line, seen from the sensor; 0 - c_k for invalid beams)."""
    ranges, beam_angles, _ = _check_scan(ranges, beam_angles, None)
    valid = _valid_points(ranges, beam_angles, jnp.ones_like(ranges, bool))
    return _residuals(_points(ranges, beam_angles, valid), jnp.asarray(angle), jnp.asarray(offset))


def assign_inliers(
    ranges: Float[Array, "P"],
    beam_angles: Float[Array, "P"],
    angle: Float[Array, "K"],
    offset: Float[Array, "K"],
    mask: Bool[Array, "P"] | None = None,
    inlier_threshold: float = 0.05,
) -> Bool[Array, "K P"]:
    """Beams within ``inlier_threshold`` (metres) of each line: ``|R_i cos(a_k - phi_i)
    - c_k| <= threshold``, restricted to valid beams (in ``mask``, finite, positive).

    Not exclusive: a point near a corner may be an inlier of two lines
    (:func:`fit_wall_lines` makes them disjoint)."""
    ranges, beam_angles, mask = _check_scan(ranges, beam_angles, mask)
    threshold = static_number("inlier_threshold", inlier_threshold, low=0.0, low_open=True)
    valid = _valid_points(ranges, beam_angles, mask)
    points = _points(ranges, beam_angles, valid)
    residuals = _residuals(points, jnp.asarray(angle), jnp.asarray(offset))
    return valid[None, :] & (jnp.abs(residuals) <= threshold)


def _fit_points(points, weights):
    """Closed form (*) for points ``[P, 2]`` with weights ``[P]``: (angle, offset, rms).

    The scatter matrix is accumulated about the centroid (float32 stays accurate for
    long walls). With fewer than two distinct points the angle is still finite.
    """
    total = jnp.sum(weights)
    count = jnp.maximum(total, 1.0)
    centroid = jnp.sum(weights[:, None] * points, axis=0) / count
    centred = points - centroid[None, :]
    sxx = jnp.sum(weights * centred[:, 0] ** 2)
    syy = jnp.sum(weights * centred[:, 1] ** 2)
    sxy = jnp.sum(weights * centred[:, 0] * centred[:, 1])
    angle = 0.5 * safe_atan2(-2.0 * sxy, syy - sxx)
    offset = centroid[0] * jnp.cos(angle) + centroid[1] * jnp.sin(angle)
    angle, offset = normalize_lines(angle, offset)
    residual = centred[:, 0] * jnp.cos(angle) + centred[:, 1] * jnp.sin(angle)
    mean_square = jnp.sum(weights * residual**2) / count
    positive = mean_square > 0.0
    rms = jnp.where(positive, jnp.sqrt(jnp.where(positive, mean_square, 1.0)), 0.0)
    return angle, offset, rms


def fit_line(
    ranges: Float[Array, "P"],
    beam_angles: Float[Array, "P"],
    inliers: Bool[Array, "P"] | Float[Array, "P"],
) -> tuple[Float[Array, ""], Float[Array, ""], Float[Array, ""]]:
    """Least-squares line (2.2) through the inlier beams, in closed form (*).

    Args:
        ranges, beam_angles: ``[P]`` one scan (sensor frame).
        inliers: ``[P]`` boolean mask or non-negative weights ``w_i``; beams with
            non-finite or non-positive range (or non-finite angle) are ignored.

    Returns:
        ``(angle, offset, rms)`` scalars: the minimiser of
        ``sum_i w_i (R_i cos(a - phi_i) - c)^2`` in the module's convention and the
        weighted root-mean-square perpendicular residual. Vmap over ``inliers [K, P]``
        for several lines. Differentiable in ranges, beam angles and weights.
    """
    ranges, beam_angles, _ = _check_scan(ranges, beam_angles, None)
    inliers = jnp.asarray(inliers)
    if inliers.shape != ranges.shape:
        raise ValueError(
            f"inliers must have the shape of ranges {ranges.shape}, got {inliers.shape}"
        )
    valid = _valid_points(ranges, beam_angles, jnp.ones_like(ranges, bool))
    weights = jnp.where(valid, inliers.astype(ranges.dtype), 0.0)
    return _fit_points(_points(ranges, beam_angles, valid), weights)


# ----------------------------------------------------------------------------------------
# Hough transform.


def _offset_bin_width(num_offsets: int, max_offset: float) -> float:
    return 2.0 * max_offset / num_offsets


def _hough_angles(num_angles: int, dtype):
    return jnp.arange(num_angles, dtype=dtype) * (math.pi / num_angles)


_BATCHING = ("auto", "sequential", "vectorized")


def _sequential(batching) -> bool:
    """Whether a vmap over scans runs the discrete stages as a loop of single scans.

    ``"auto"``: a loop on the CPU backend, one batched computation elsewhere. On XLA's
    CPU backend the batched scatter-add of the votes and the batched [A, C] passes of
    peak picking cost several times more per scan than single scans do; a GPU wants the
    batched form.
    """
    if batching not in _BATCHING:
        raise ValueError(f"batching must be one of {_BATCHING}, got {batching!r}")
    if batching == "auto":
        return jax.default_backend() == "cpu"
    return batching == "sequential"


def _batched(function, sequential: bool):
    """``function`` of arrays, looped over a vmapped axis when ``sequential``."""
    return jax.custom_batching.sequential_vmap(function) if sequential else function


def _make_voter(num_angles: int, num_offsets: int, max_offset: float):
    """``(points [P, 2], valid [P]) -> votes [A, C]`` by one scatter-add (integers:
    nothing to differentiate)."""
    width = _offset_bin_width(num_offsets, max_offset)

    def vote(points, valid):
        normals = _hough_angles(num_angles, points.dtype)
        offsets = (
            jnp.cos(normals)[:, None] * points[None, :, 0]
            + jnp.sin(normals)[:, None] * points[None, :, 1]
        )
        bins = jnp.floor((offsets + max_offset) / width).astype(jnp.int32)
        inside = valid[None, :] & (bins >= 0) & (bins < num_offsets)
        # Out-of-range and invalid points vote into a spare column that is dropped.
        flat = jnp.arange(num_angles, dtype=jnp.int32)[:, None] * (num_offsets + 1) + jnp.where(
            inside, bins, num_offsets
        )
        votes = jnp.zeros((num_angles * (num_offsets + 1),), jnp.int32).at[flat.ravel()].add(1)
        return votes.reshape(num_angles, num_offsets + 1)[:, :num_offsets]

    return vote


def hough_accumulator(
    ranges: Float[Array, "P"],
    beam_angles: Float[Array, "P"],
    mask: Bool[Array, "P"] | None = None,
    num_angles: int = 180,
    num_offsets: int = 400,
    max_offset: float = 10.0,
    batching: str = "auto",
) -> Int[Array, "A C"]:
    """Hough votes ``[A, C]`` of the valid scan points for lines in normal form.

    Cell ``(j, k)`` counts the points with ``x cos a_j + y sin a_j`` in
    ``[-max_offset + k w, -max_offset + (k + 1) w)``, ``a_j = j pi / A``,
    ``w = 2 max_offset / C`` (a signed offset, so ``[0, pi)`` covers every normal).
    Points outside the offset range vote for nothing at that angle. ``batching``:
    how a vmap over scans runs (``"auto"``, ``"sequential"``, ``"vectorized"``; see
    :func:`fit_wall_lines`).
    """
    ranges, beam_angles, mask = _check_scan(ranges, beam_angles, mask)
    num_angles = static_number("num_angles", num_angles, low=2, integer=True)
    num_offsets = static_number("num_offsets", num_offsets, low=1, integer=True)
    max_offset = static_number("max_offset", max_offset, low=0.0, low_open=True)
    sequential = _sequential(batching)
    valid = _valid_points(ranges, beam_angles, mask)
    points = jax.lax.stop_gradient(_points(ranges, beam_angles, valid))
    vote = _make_voter(num_angles, num_offsets, max_offset)
    return _batched(vote, sequential)(points, valid)


class _Cells(NamedTuple):
    """Centres of the accumulator cells: ``angle [A, 1]`` in ``[0, pi)``, signed
    ``offset [1, C]``, and the suppression half-widths (a cell within half a bin of
    the window counts as inside it)."""

    angle: Float[Array, "A 1"]
    offset: Float[Array, "1 C"]
    angle_window: float
    offset_window: float


def _checked_grid(
    num_angles, num_offsets, max_offset, suppression_angle, suppression_offset, dtype
):
    """The accumulator's checked sizes and its :class:`_Cells`:
    ``(num_angles, num_offsets, max_offset, cells)``."""
    num_angles = static_number("num_angles", num_angles, low=2, integer=True)
    num_offsets = static_number("num_offsets", num_offsets, low=1, integer=True)
    max_offset = static_number("max_offset", max_offset, low=0.0, low_open=True)
    suppression_angle = static_number("suppression_angle", suppression_angle, low=0.0)
    suppression_offset = static_number("suppression_offset", suppression_offset, low=0.0)
    width = _offset_bin_width(num_offsets, max_offset)
    cells = _Cells(
        angle=_hough_angles(num_angles, dtype)[:, None],
        offset=(-max_offset + (jnp.arange(num_offsets, dtype=dtype) + 0.5) * width)[None, :],
        angle_window=suppression_angle + 0.5 * math.pi / num_angles,
        offset_window=suppression_offset + 0.5 * width,
    )
    return num_angles, num_offsets, max_offset, cells


def _top_cell(votes, cells):
    """The highest cell of ``votes [A, C]``: (signed angle, offset, votes, near [A, C]).

    ``near`` marks the cells within the suppression window of the peak, across the
    wrap ``(a, c) == (a - pi, -c)`` (compared with the mirrored offset).
    """
    num_offsets = votes.shape[1]
    flat = jnp.argmax(votes)
    row, column = flat // num_offsets, flat % num_offsets
    peak_angle = cells.angle[row, 0]
    peak_offset = cells.offset[0, column]
    # Separable: the angle test is per row, the offset test per column (mirrored on
    # the rows across the wrap), so only the final combination touches [A, C].
    step = cells.angle[:, 0] - peak_angle
    wrapped = jnp.abs(step) > 0.5 * math.pi
    step = step - math.pi * jnp.sign(step) * wrapped
    rows_near = jnp.abs(step) <= cells.angle_window
    columns_near = jnp.abs(cells.offset[0] - peak_offset) <= cells.offset_window
    mirrored_near = jnp.abs(-cells.offset[0] - peak_offset) <= cells.offset_window
    near = rows_near[:, None] & jnp.where(
        wrapped[:, None], mirrored_near[None, :], columns_near[None, :]
    )
    return peak_angle, peak_offset, jnp.maximum(votes[row, column], 0), near


def _hough_peaks(votes, max_lines, min_votes, cells):
    """Greedy non-maximum suppression on ``votes [A, C]``: ``max_lines`` peaks."""

    def pick(remaining, _):
        angle, offset, peak_votes, near = _top_cell(remaining, cells)
        return jnp.where(near, -1, remaining), (angle, offset, peak_votes)

    _, (angle, offset, peak_votes) = jax.lax.scan(pick, votes, None, length=max_lines)
    valid = peak_votes >= min_votes
    angle, offset = normalize_lines(angle, offset)
    return HoughLines(
        angle=jnp.where(valid, angle, 0.0),
        offset=jnp.where(valid, offset, 0.0),
        votes=peak_votes.astype(jnp.int32),
        valid=valid,
    )


def hough_lines(
    ranges: Float[Array, "P"],
    beam_angles: Float[Array, "P"],
    mask: Bool[Array, "P"] | None = None,
    num_angles: int = 180,
    num_offsets: int = 400,
    max_offset: float = 10.0,
    max_lines: int = 4,
    min_votes: int = 10,
    suppression_angle: float = math.radians(5.0),
    suppression_offset: float = 0.2,
    batching: str = "auto",
) -> HoughLines:
    """The ``max_lines`` strongest Hough lines of a scan, with non-maximum suppression.

    Peaks are taken greedily from :func:`hough_accumulator`; after each, every cell
    within ``suppression_angle`` (radians) and ``suppression_offset`` (metres) of it
    is removed, across the ``a = 0 / pi`` wrap too. A peak with fewer than
    ``min_votes`` votes is invalid (its angle and offset are zero). Resolution: the
    angle bin is ``pi / num_angles``, the offset bin ``2 max_offset / num_offsets``
    (defaults: 1 degree, 5 cm, offsets up to 10 m).

    One accumulator serves all peaks, so a near wall, whose votes spread over many
    cells, can also fill later slots with ghost peaks beyond the suppression window;
    :func:`fit_wall_lines` re-votes after each wall instead.

    Returns:
        :class:`HoughLines` ``[max_lines]``, strongest first, in the module's
        convention (``offset >= 0``, ``angle`` in ``(-pi, pi]``).
    """
    ranges, beam_angles, mask = _check_scan(ranges, beam_angles, mask)
    num_angles, num_offsets, max_offset, cells = _checked_grid(
        num_angles, num_offsets, max_offset, suppression_angle, suppression_offset, ranges.dtype
    )
    max_lines = static_number("max_lines", max_lines, low=1, integer=True)
    min_votes = static_number("min_votes", min_votes, low=1, integer=True)
    sequential = _sequential(batching)
    valid = _valid_points(ranges, beam_angles, mask)
    points = jax.lax.stop_gradient(_points(ranges, beam_angles, valid))
    vote = _make_voter(num_angles, num_offsets, max_offset)

    def peaks(points, valid):
        return tuple(_hough_peaks(vote(points, valid), max_lines, min_votes, cells))

    return HoughLines(*_batched(peaks, sequential)(points, valid))


# ----------------------------------------------------------------------------------------
# The wall-line pipeline.


def _extract_inliers(
    points,
    valid_points,
    max_lines,
    min_points,
    threshold,
    num_iterations,
    num_candidates,
    num_angles,
    num_offsets,
    max_offset,
    cells,
):
    """The discrete stages for one scan: disjoint inliers ``[N, P]`` and kept ``[N]``.

    Sequential Hough: each round votes with the points no line has taken yet (so the
    vote spread of a near wall, its ghost peaks, leaves with its points), takes the
    top cell outside the windows of earlier rounds, fits and re-assigns inliers
    ``num_iterations`` times, and keeps the line if it still has ``min_points``.
    Rounds stop at ``num_candidates``, at ``max_lines`` kept lines, or when the best
    cell has fewer than ``min_points`` votes (votes only fall from round to round, so
    nothing is left). Then each point goes to its nearest kept line.
    """
    dtype = points.dtype
    vote = _make_voter(num_angles, num_offsets, max_offset)

    def near(angle, offset, allowed):
        residual = _residuals(points, angle[None], offset[None])[0]
        return allowed & (jnp.abs(residual) <= threshold)

    def extract(state):
        index, num_kept, _, claimed, blocked, angles, offsets, kept = state
        available = valid_points & ~claimed
        angle, offset, peak_votes, window = _top_cell(
            jnp.where(blocked, -1, vote(points, available)), cells
        )
        exhausted = peak_votes < min_points
        inliers = near(angle, offset, available)
        # Never fit a handful of points: their direction is noise, and the refit
        # could wander onto part of another wall.
        enough = ~exhausted & (jnp.sum(inliers) >= min_points)
        for _ in range(num_iterations):
            angle, offset, _ = _fit_points(points, inliers.astype(dtype))
            inliers = near(angle, offset, available)
        keep = enough & (jnp.sum(inliers) >= min_points)
        return (
            index + 1,
            num_kept + keep,
            exhausted,
            claimed | (inliers & keep),
            blocked | window,
            angles.at[index].set(angle),
            offsets.at[index].set(offset),
            kept.at[index].set(keep),
        )

    def more(state):
        index, num_kept, exhausted = state[:3]
        return (index < num_candidates) & (num_kept < max_lines) & ~exhausted

    initial = (
        jnp.int32(0),
        jnp.int32(0),
        jnp.bool_(False),
        jnp.zeros_like(valid_points),
        jnp.zeros((num_angles, num_offsets), bool),
        jnp.zeros((num_candidates,), dtype),
        jnp.zeros((num_candidates,), dtype),
        jnp.zeros((num_candidates,), bool),
    )
    *_, angle, offset, kept = jax.lax.while_loop(more, extract, initial)

    # Each point to its nearest kept line: settles corner points taken by the
    # earlier wall and keeps the inlier sets disjoint.
    distance = jnp.where(kept[:, None], jnp.abs(_residuals(points, angle, offset)), jnp.inf)
    nearest = jnp.argmin(distance, axis=0)
    assigned = valid_points & (jnp.min(distance, axis=0) <= threshold)
    inliers = assigned[None, :] & (nearest[None, :] == jnp.arange(num_candidates)[:, None])
    return inliers, kept


def fit_wall_lines(
    ranges: Float[Array, "P"],
    beam_angles: Float[Array, "P"],
    mask: Bool[Array, "P"] | None = None,
    max_lines: int = 4,
    min_points: int = 10,
    inlier_threshold: float = 0.05,
    num_iterations: int = 3,
    num_candidates: int | None = None,
    num_angles: int = 180,
    num_offsets: int = 400,
    max_offset: float = 10.0,
    suppression_angle: float = math.radians(5.0),
    suppression_offset: float = 0.2,
    batching: str = "auto",
) -> WallLines:
    """Wall lines of one laser scan: Hough candidates refined by least squares (2.2).

    Args:
        ranges: ``[P]`` metres; ``inf`` / NaN / ``<= 0`` readings (and beams with a
            non-finite angle) are ignored.
        beam_angles: ``[P]`` radians, sensor frame.
        mask: optional ``[P]`` boolean, beams to use (e.g. ``LaserScan.mask``).
        max_lines: ``K``, the number of lines returned.
        min_points: a line needs at least this many inliers (``>= 2``), both at the
            Hough peak (before the first fit) and after the last refit.
        inlier_threshold: metres; a point is an inlier of a line within this
            perpendicular distance.
        num_iterations: rounds of (refit, re-assign inliers) per candidate.
        num_candidates: at most this many extraction rounds (default ``2 K``); a
            round whose peak makes no line (clutter, the remnant of a wall already
            taken) is spent, so spare rounds keep ``K`` real walls.
        num_angles, num_offsets, max_offset: the Hough accumulator
            (:func:`hough_accumulator`).
        suppression_angle, suppression_offset: radians and metres; the window
            around each round's peak that later rounds may not pick.
        batching: how a ``vmap`` over scans runs the discrete stages: ``"auto"``
            (a loop of single scans on the CPU backend, where that is faster, one
            batched computation elsewhere), ``"sequential"`` or ``"vectorized"``.
            The results are the same.

    All settings are static Python values (under ``jax.jit`` pass them through
    ``functools.partial`` or ``static_argnames``); jit and vmap over scans.

    Returns:
        :class:`WallLines` with ``[K]`` fields (``inliers [K, P]``), valid lines
        first in decreasing number of inliers, invalid ones zero-filled. A scan with
        fewer than ``min_points`` usable beams gives no valid line and no NaN.
    """
    ranges, beam_angles, mask = _check_scan(ranges, beam_angles, mask)
    max_lines = static_number("max_lines", max_lines, low=1, integer=True)
    min_points = static_number("min_points", min_points, low=2, integer=True)
    threshold = static_number("inlier_threshold", inlier_threshold, low=0.0, low_open=True)
    num_iterations = static_number("num_iterations", num_iterations, low=1, integer=True)
    if num_candidates is None:
        num_candidates = 2 * max_lines
    num_candidates = static_number("num_candidates", num_candidates, low=max_lines, integer=True)
    num_angles, num_offsets, max_offset, cells = _checked_grid(
        num_angles, num_offsets, max_offset, suppression_angle, suppression_offset, ranges.dtype
    )
    sequential = _sequential(batching)
    valid_points = _valid_points(ranges, beam_angles, mask)
    points = _points(ranges, beam_angles, valid_points)

    def extract(fixed_points, valid_points):
        return _extract_inliers(
            fixed_points,
            valid_points,
            max_lines,
            min_points,
            threshold,
            num_iterations,
            num_candidates,
            num_angles,
            num_offsets,
            max_offset,
            cells,
        )

    # Extraction only decides which points belong to which line: no gradient.
    inliers, kept = _batched(extract, sequential)(jax.lax.stop_gradient(points), valid_points)

    # The differentiable part: the closed-form fit (*) on the final inliers.
    angle, offset, rms = jax.vmap(_fit_points, in_axes=(None, 0))(
        points, inliers.astype(points.dtype)
    )
    num_inliers = jnp.sum(inliers, axis=1, dtype=jnp.int32)
    valid = kept & (num_inliers >= min_points)
    order = jnp.argsort(-jnp.where(valid, num_inliers, -1), stable=True)[:max_lines]
    valid = valid[order]
    return WallLines(
        angle=jnp.where(valid, angle[order], 0.0),
        offset=jnp.where(valid, offset[order], 0.0),
        inliers=inliers[order] & valid[:, None],
        valid=valid,
        num_inliers=jnp.where(valid, num_inliers[order], 0),
        rms=jnp.where(valid, rms[order], 0.0),
    )
