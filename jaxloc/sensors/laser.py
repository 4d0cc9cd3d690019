"""Laser scans as observations, and the invalid-return policy shared by the laser models.

A scan enters the filter as a :class:`LaserScan` of fixed size ``M``: ranges,
beam angles in the robot frame, and a boolean ``mask`` of beams to score.
:func:`select_beams` builds it from a raw scan of ``B`` beams.

Invalid-return policy (both laser models):

* ``NaN`` and readings ``<= min_range`` are dropped (the sensor saw nothing usable);
* ``inf`` and readings ``>= max_range`` are *no return*: the likelihood-field
  model drops them (Prob. Rob. 6.4 skips max-range readings); the beam model keeps
  them when ``keep_no_return=True`` and scores them with its max-range term;
* the remaining beams are subsampled to at most ``M`` evenly spaced beams
  *after* the invalid ones are dropped, so a scan with many bad returns still
  contributes ``M`` beams when it has them.

All of it is static-shape (masks, no boolean indexing), so it runs under jit and vmap.
"""

from __future__ import annotations

import jax.numpy as jnp
from flax import struct
from jaxtyping import Array, Bool, Float

from jaxloc._validation import check_shape, static_number

__all__ = ["LaserScan", "check_scan", "select_beams", "valid_beams"]


@struct.dataclass
class LaserScan:
    """One laser observation: ``ranges [M]`` (metres; no-return as ``inf``),
    ``beam_angles [M]`` (radians, robot frame) and ``mask [M]`` (beams to score)."""

    ranges: Float[Array, "M"]
    beam_angles: Float[Array, "M"]
    mask: Bool[Array, "M"]


def check_scan(observation, sizes: dict | None = None, name: str = "observation") -> None:
    """Check a laser model's ``observation`` at trace time: a :class:`LaserScan` whose
    ``ranges``, ``beam_angles`` and ``mask`` are ``[M]`` (floats, floats, booleans).

    ``sizes``: a dict shared with the caller's other shape checks; it receives ``M``.
    ``name``: the argument, as the caller's user knows it (it starts the messages).

    Raises:
        ValueError: naming the field, e.g. ``observation.beam_angles must have shape [M]
            with M = 60 (as observation.ranges), got (59,)``.
    """
    if not isinstance(observation, LaserScan):
        raise ValueError(
            f"{name} must be a LaserScan (select_beams(ranges, beam_angles, max_beams)), "
            f"got {type(observation).__name__}"
        )
    sizes = {} if sizes is None else sizes
    check_shape(f"{name}.ranges", observation.ranges, "M", sizes=sizes)
    check_shape(f"{name}.beam_angles", observation.beam_angles, "M", sizes=sizes)
    check_shape(f"{name}.mask", observation.mask, "M", dtype="bool", sizes=sizes)


def valid_beams(
    ranges: Float[Array, "B"], min_range: float, max_range: float, keep_no_return: bool
) -> Bool[Array, "B"]:
    """The policy above as a mask: which raw beams may be scored."""
    ranges = jnp.asarray(ranges)
    finite_hit = jnp.isfinite(ranges) & (ranges > min_range) & (ranges < max_range)
    if not keep_no_return:
        return finite_hit
    no_return = (ranges >= max_range) & ~jnp.isnan(ranges)
    return finite_hit | no_return


def select_beams(
    ranges: Float[Array, "B"],
    beam_angles: Float[Array, "B"],
    max_beams: int,
    min_range: float = 0.0,
    max_range: float = jnp.inf,
    keep_no_return: bool = False,
) -> LaserScan:
    """Drop invalid beams, then keep at most ``max_beams`` evenly spaced valid ones.

    With ``V`` valid beams the ``j``-th kept beam is the ``floor(j V / M)``-th valid
    one (``j < min(V, M)``); the rest of the ``M`` slots are masked out. O(B).

    Args:
        ranges: ``[B]`` raw ranges in metres.
        beam_angles: ``[B]`` beam angles in the robot frame.
        max_beams: ``M``, the static size of the result.
        min_range, max_range: sensor limits of the policy.
        keep_no_return: keep no-return beams (as ``max_range``) for the beam model.

    Returns:
        A :class:`LaserScan` with ``[M]`` fields; no-return ranges are ``inf``.
    """
    sizes = {}
    check_shape("ranges", ranges, "B", sizes=sizes)
    check_shape("beam_angles", beam_angles, "B", sizes=sizes)
    max_beams = static_number("select_beams max_beams", max_beams, low=1, integer=True)
    ranges = jnp.asarray(ranges)
    beam_angles = jnp.asarray(beam_angles, dtype=ranges.dtype)
    num_raw = ranges.shape[0]
    if num_raw == 0:  # an empty scan: every slot masked out
        empty = jnp.full((max_beams,), jnp.inf, ranges.dtype)
        return LaserScan(ranges=empty, beam_angles=jnp.zeros_like(empty), mask=empty < 0)
    valid = valid_beams(ranges, min_range, max_range, keep_no_return)
    rank = jnp.cumsum(valid) - 1
    num_valid = rank[-1] + 1
    # index_of_rank[r] = raw index of the r-th valid beam (scatter, O(B)).
    index_of_rank = (
        jnp.zeros((num_raw,), dtype=jnp.int32)
        .at[jnp.where(valid, rank, num_raw)]
        .set(jnp.arange(num_raw, dtype=jnp.int32), mode="drop")
    )
    slots = jnp.arange(max_beams)
    kept = slots < jnp.minimum(num_valid, max_beams)
    pick = jnp.where(num_valid > max_beams, (slots * num_valid) // max_beams, slots)
    raw_index = index_of_rank[jnp.clip(pick, 0, num_raw - 1)]
    selected = ranges[raw_index]
    selected = jnp.where(selected >= max_range, jnp.inf, selected)
    return LaserScan(
        ranges=jnp.where(kept, selected, jnp.inf),
        beam_angles=beam_angles[raw_index],
        mask=kept,
    )
