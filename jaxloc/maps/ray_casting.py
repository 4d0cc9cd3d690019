"""Ray casting in an :class:`~jaxloc.maps.grid.OccupancyGrid`.

Two ray casters, both ``[N, 3]`` poses x ``[B]`` beam angles -> ``[N, B]`` ranges
in metres, beam ``b`` of pose ``(x, y, theta)`` pointing along ``theta + beam_angles[b]``:

- :func:`raycast` is **exact**: the distance to the point where the ray enters
  the first occupied cell (unknown cells count as free, leaving the map counts
  as no hit), ``max_range`` when nothing is hit closer. It is an
  Amanatides-Woo grid traversal ("A fast voxel traversal algorithm", 1987)
  accelerated by distance-field skipping: from a free cell whose centre is ``D``
  from the nearest occupied centre, no occupied cell is closer than
  ``D - sqrt(2) resolution`` to any point of the cell, so the ray jumps that far
  and resumes the traversal. All rays advance together, one step per
  iteration, until every ray is done. Piecewise constant in the pose, so its
  gradient is zero: use it for the likelihood, not for gradients.
- :func:`raycast_differentiable` is sphere tracing on the bilinearly
  interpolated distance field, converging to its ``resolution / 2`` level set
  (the cell surfaces of walls; convex corners are rounded by up to half a cell).
  One Newton step on that level set at the end gives the implicit-function
  gradient ``d t / d p = -grad f / (grad f . d)``, so ranges are smooth in the pose.

``max_range`` and ``num_iterations`` are static (Python numbers); both functions
``jit`` and ``vmap`` (e.g. over a batch of grids of one shape).
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax
from jaxtyping import Array, Bool, Float, Int

from jaxloc._validation import check_shape
from jaxloc.maps.grid import OccupancyGrid, check_grid, lookup_distance, world_to_grid

__all__ = ["raycast", "raycast_differentiable"]


def _check_max_range(max_range) -> float:
    if isinstance(max_range, jax.core.Tracer):
        raise ValueError("raycast max_range must be a static Python float, got a traced value")
    max_range = float(max_range)
    if not math.isfinite(max_range) or max_range <= 0:
        raise ValueError(f"raycast max_range must be a positive finite number, got {max_range}")
    return max_range


def _check_rays(grid, poses, beam_angles) -> None:
    check_grid(grid)
    check_shape("poses", poses, "N 3", note="(x, y, theta)")
    check_shape("beam_angles", beam_angles, "B")


def _beam_world_angles(
    poses: Float[Array, "N 3"], beam_angles: Float[Array, " B"]
) -> Float[Array, "N B"]:
    """World angle of every beam of every pose."""
    return poses[:, 2:3] + jnp.asarray(beam_angles, dtype=poses.dtype)[None, :]


class _Rays(NamedTuple):
    """Rays in the grid frame, lengths in cells: ``start + t * direction``."""

    start_x: Float[Array, " R"]
    start_y: Float[Array, " R"]
    dir_x: Float[Array, " R"]
    dir_y: Float[Array, " R"]
    inv_x: Float[Array, " R"]  # 1 / dir_x (inf where dir_x == 0): no division per step
    inv_y: Float[Array, " R"]


class _Trace(NamedTuple):
    """Traversal state of each ray: parameter ``t`` at the entry of cell ``(cell_x, cell_y)``."""

    t: Float[Array, " R"]
    cell_x: Float[Array, " R"]
    cell_y: Float[Array, " R"]
    done: Bool[Array, " R"]
    hit: Bool[Array, " R"]


def _axis_crossing(start, direction, inverse, cells):
    """Ray parameter where the ray crosses this axis' next cell boundary."""
    boundary = jnp.where(direction > 0.0, cells + 1.0, cells)
    return jnp.where(direction != 0.0, (boundary - start) * inverse, jnp.inf)


def _slab(start, direction, size):
    """Ray parameters ``[t_low, t_high]`` where the ray is inside ``[0, size]`` on this axis."""
    moving = direction != 0.0
    safe = jnp.where(moving, direction, 1.0)
    low, high = (0.0 - start) / safe, (size - start) / safe
    inside = (start >= 0.0) & (start < size)
    t_low = jnp.where(moving, jnp.minimum(low, high), jnp.where(inside, -jnp.inf, jnp.inf))
    t_high = jnp.where(moving, jnp.maximum(low, high), jnp.where(inside, jnp.inf, -jnp.inf))
    return t_low, t_high


def _start_trace(rays: _Rays, height: int, width: int, max_cells: float) -> _Trace:
    """Clip each ray to the grid's box; rays from outside start on its boundary."""
    low_x, high_x = _slab(rays.start_x, rays.dir_x, width)
    low_y, high_y = _slab(rays.start_y, rays.dir_y, height)
    t_enter = jnp.maximum(jnp.maximum(low_x, low_y), 0.0)
    misses_grid = (t_enter >= jnp.minimum(high_x, high_y)) | (t_enter >= max_cells)
    cell_x = jnp.clip(jnp.floor(rays.start_x + t_enter * rays.dir_x), 0, width - 1)
    cell_y = jnp.clip(jnp.floor(rays.start_y + t_enter * rays.dir_y), 0, height - 1)
    return _Trace(t_enter, cell_x, cell_y, misses_grid, jnp.zeros_like(misses_grid))


def _traversal_step(
    clearance: Float[Array, "H W"], max_cells: float, rays: _Rays, trace: _Trace
) -> _Trace:
    """One Amanatides-Woo step (or a clearance jump) of every ray that is not done."""
    height, width = clearance.shape
    t, cell_x, cell_y, done, hit = trace
    inside = (cell_x >= 0) & (cell_x < width) & (cell_y >= 0) & (cell_y < height)
    row = jnp.clip(cell_y, 0, height - 1).astype(jnp.int32)
    col = jnp.clip(cell_x, 0, width - 1).astype(jnp.int32)
    skip = clearance[row, col]
    hit_now = inside & (skip < 0.0)
    stop = hit_now | ~inside | (t >= max_cells)
    # Cross the nearer of the two next cell boundaries (one axis at a time, so a ray
    # through a corner still checks a side cell and cannot slip through a diagonal wall) ...
    crossing_x = _axis_crossing(rays.start_x, rays.dir_x, rays.inv_x, cell_x)
    crossing_y = _axis_crossing(rays.start_y, rays.dir_y, rays.inv_y, cell_y)
    along_x = crossing_x < crossing_y
    t_cross = jnp.maximum(jnp.minimum(crossing_x, crossing_y), t)
    next_x = jnp.where(along_x, cell_x + jnp.where(rays.dir_x > 0.0, 1.0, -1.0), cell_x)
    next_y = jnp.where(along_x, cell_y, cell_y + jnp.where(rays.dir_y > 0.0, 1.0, -1.0))
    # ... unless the clearance lets the ray jump farther; then find its cell afresh
    # (only for jumps of a cell or more: re-flooring after a tiny jump could undo the
    # entry clipping of a ray that starts on the grid's boundary).
    t_jump = t + skip
    jump = (skip >= 1.0) & (t_jump > t_cross)
    next_x = jnp.where(jump, jnp.floor(rays.start_x + t_jump * rays.dir_x), next_x)
    next_y = jnp.where(jump, jnp.floor(rays.start_y + t_jump * rays.dir_y), next_y)
    moving = ~(done | stop)
    return _Trace(
        t=jnp.where(moving, jnp.where(jump, t_jump, t_cross), t),
        cell_x=jnp.where(moving, next_x, cell_x),
        cell_y=jnp.where(moving, next_y, cell_y),
        done=done | stop,
        hit=hit | (~done & hit_now),
    )


def _advance(clearance, max_cells: float, rays: _Rays, trace: _Trace, max_iterations: int):
    """Step all rays until every one is done, at most ``max_iterations`` times."""

    def not_finished(state):
        iteration, trace = state
        return (iteration < max_iterations) & ~jnp.all(trace.done)

    def body(state):
        iteration, trace = state
        return iteration + 1, _traversal_step(clearance, max_cells, rays, trace)

    return lax.while_loop(not_finished, body, (jnp.int32(0), trace))[1]


def _advance_unfinished(
    clearance, max_cells: float, rays: _Rays, trace: _Trace, capacity: int, max_iterations: int
) -> tuple[_Trace, Int[Array, " C"]]:
    """Advance up to ``capacity`` rays that are not done, gathered into a dense batch
    so that the loop does not spend its steps on finished rays."""
    num_rays = trace.t.shape[0]
    # The first `capacity` unfinished rays, padded with `num_rays`: jnp.nonzero(size=...)
    # written out, which XLA compiles in about half the time.
    going = ~trace.done
    slot = jnp.where(going, jnp.cumsum(going, dtype=jnp.int32) - 1, capacity)
    index = jnp.full(capacity, num_rays, jnp.int32)
    index = index.at[slot].set(jnp.arange(num_rays, dtype=jnp.int32), mode="drop")
    # Padding slots read as done (mode="fill") and are not written back (mode="drop").
    pick = lambda values, fill: values.at[index].get(mode="fill", fill_value=fill)
    picked_rays = _Rays(*(pick(values, 0.0) for values in rays))
    picked = _Trace(
        pick(trace.t, 0.0),
        pick(trace.cell_x, 0.0),
        pick(trace.cell_y, 0.0),
        pick(trace.done, True),
        pick(trace.hit, False),
    )
    picked = _advance(clearance, max_cells, picked_rays, picked, max_iterations)
    trace = _Trace(
        *(old.at[index].set(new, mode="drop") for old, new in zip(trace, picked, strict=True))
    )
    return trace, index


# (fraction of the rays, steps) of the compaction rounds that follow a first round of
# _FIRST_STEPS steps over all rays. Ray lengths in steps have a roughly geometric tail
# (on indoor maps: median 9, 1 % above 50), so each round works on a quarter of the
# previous batch. They only tune speed; every ray is traced to its end. Below
# _COMPACTION_MIN_RAYS rays one plain loop is as fast and compiles much faster.
_FIRST_STEPS = 16
_ROUNDS = ((4, 16), (16, 32))
_LAST_FRACTION = 64
_COMPACTION_MIN_RAYS = 1024


def raycast(
    grid: OccupancyGrid,
    poses: Float[Array, "N 3"],
    beam_angles: Float[Array, " B"],
    max_range: float,
) -> Float[Array, "N B"]:
    """Exact range to the first occupied cell along every beam (see the module doc).

    Rays from outside the grid start where they enter it. Each ray takes at
    most ``ceil(max_range / resolution * sqrt(2)) + 4`` traversal steps. Rays
    are stepped together; from 1024 rays on, in rounds over shrinking dense
    batches of the rays still going, so the cost follows the mean ray, not
    the longest one.

    Example:
        >>> from jaxloc import sim
        >>> grid = sim.corridor_grid(10.0, 4.0, 0.1)                   # a 10 x 4 m room
        >>> particles = jnp.array([[5.0, 2.0, 0.0], [5.0, 1.0, 0.0]])   # [N, 3]
        >>> ranges = raycast(grid, particles, jnp.linspace(-jnp.pi / 2, jnp.pi / 2, 181), 30.0)
        >>> ranges.shape, ranges[:, 0].tolist(), ranges[:, 90].tolist()  # right, ahead
        ((2, 181), [2.0, 1.0], [5.0, 5.0])
    """
    _check_rays(grid, poses, beam_angles)
    return _raycast(grid, poses, beam_angles, max_range=_check_max_range(max_range))


# Jitted inside, so that eager calls compile once per shape (the loop bodies are closures,
# which eager while_loops would otherwise recompile on every call).
@functools.partial(jax.jit, static_argnames=("max_range",))
def _raycast(grid, poses, beam_angles, max_range):
    poses = jnp.asarray(poses, dtype=jnp.float32)
    num_poses, num_beams = poses.shape[0], jnp.shape(beam_angles)[0]
    num_rays = num_poses * num_beams
    height, width = grid.shape
    max_cells = max_range / grid.resolution
    max_steps = math.ceil(max_cells * math.sqrt(2.0)) + 4

    # Directions in the grid frame by the angle-sum formula: N + B sines, not N B.
    headings = (poses[:, 2] - grid.origin[2])[:, None]
    beam_angles = jnp.asarray(beam_angles, jnp.float32)[None, :]
    cos_h, sin_h, cos_b, sin_b = (
        jnp.cos(headings),
        jnp.sin(headings),
        jnp.cos(beam_angles),
        jnp.sin(beam_angles),
    )
    dir_x = (cos_h * cos_b - sin_h * sin_b).reshape(-1)
    dir_y = (sin_h * cos_b + cos_h * sin_b).reshape(-1)
    start = world_to_grid(grid, poses[:, :2])
    rays = _Rays(
        start_x=jnp.broadcast_to(start[:, :1], (num_poses, num_beams)).reshape(-1),
        start_y=jnp.broadcast_to(start[:, 1:], (num_poses, num_beams)).reshape(-1),
        dir_x=dir_x,
        dir_y=dir_y,
        inv_x=1.0 / dir_x,
        inv_y=1.0 / dir_y,
    )
    # Occupied: -1; free or unknown: how far (cells) a ray may jump from anywhere in the cell.
    clearance = jnp.where(
        grid.occupied,
        -1.0,
        jnp.maximum(grid.distance / grid.resolution - math.sqrt(2.0), 0.0),
    ).astype(jnp.float32)

    trace = _start_trace(rays, height, width, max_cells)
    if num_rays < _COMPACTION_MIN_RAYS:
        trace = _advance(clearance, max_cells, rays, trace, max_steps)
        return _ranges(trace, grid.resolution, max_range).reshape(num_poses, num_beams)
    trace = _advance(clearance, max_cells, rays, trace, min(_FIRST_STEPS, max_steps))
    for fraction, steps in _ROUNDS:
        capacity = -(-num_rays // fraction)
        trace, _ = _advance_unfinished(clearance, max_cells, rays, trace, capacity, steps)

    def some_unfinished(trace):
        return ~jnp.all(trace.done)

    def last_round(trace):
        capacity = -(-num_rays // _LAST_FRACTION)
        trace, index = _advance_unfinished(clearance, max_cells, rays, trace, capacity, max_steps)
        # A ray that used up its steps is finished too (guarantees termination).
        return trace._replace(done=trace.done.at[index].set(True, mode="drop"))

    trace = lax.while_loop(some_unfinished, last_round, trace)
    return _ranges(trace, grid.resolution, max_range).reshape(num_poses, num_beams)


def _ranges(trace: _Trace, resolution: float, max_range: float) -> Float[Array, " R"]:
    ranges = jnp.where(trace.hit, jnp.minimum(trace.t * resolution, max_range), max_range)
    return ranges.astype(jnp.float32)


def raycast_differentiable(
    grid: OccupancyGrid,
    poses: Float[Array, "N 3"],
    beam_angles: Float[Array, " B"],
    max_range: float,
    num_iterations: int = 48,
) -> Float[Array, "N B"]:
    """Range to the ``resolution / 2`` level set of the bilinear distance field.

    Sphere tracing ``t <- t + max(f(o + t d) - resolution / 2, 0)`` for
    ``num_iterations`` steps (no gradient flows through the loop), then one
    Newton step ``t* = t + (f - r) / (-grad f . d)`` whose gradient is the
    implicit-function gradient of the hit point. A ray counts as a hit when it
    ends within one cell of the level set before ``max_range``; other rays, and
    rays grazing the surface (``-grad f . d < 0.05``, no Newton step), get no
    gradient from the correction. Non-hits return ``max_range``.

    Agrees with :func:`raycast` to within about a cell except at grazing
    incidence and on convex corners; its gradients are finite everywhere.
    """
    _check_rays(grid, poses, beam_angles)
    max_range = _check_max_range(max_range)
    if isinstance(num_iterations, jax.core.Tracer) or int(num_iterations) < 1:
        raise ValueError(f"num_iterations must be a positive Python int, got {num_iterations!r}")
    return _raycast_differentiable(
        grid, poses, beam_angles, max_range=max_range, num_iterations=int(num_iterations)
    )


@functools.partial(jax.jit, static_argnames=("max_range", "num_iterations"))
def _raycast_differentiable(grid, poses, beam_angles, max_range, num_iterations):
    poses = jnp.asarray(poses)
    poses = poses.astype(jnp.result_type(poses.dtype, jnp.float32))  # float64 stays
    num_poses, num_beams = poses.shape[0], jnp.shape(beam_angles)[0]
    level = 0.5 * grid.resolution

    angles = _beam_world_angles(poses, beam_angles)
    direction = jnp.stack([jnp.cos(angles), jnp.sin(angles)], axis=-1)
    origin = jnp.broadcast_to(poses[:, None, :2], direction.shape)

    def field(points):
        return lookup_distance(grid, points, interpolation="bilinear")

    frozen_origin = lax.stop_gradient(origin)
    frozen_direction = lax.stop_gradient(direction)

    def trace(_, t):
        distance = field(frozen_origin + t[..., None] * frozen_direction)
        return jnp.minimum(t + jnp.maximum(distance - level, 0.0), max_range)

    t = lax.fori_loop(0, num_iterations, trace, jnp.zeros(angles.shape, dtype=origin.dtype))
    t = lax.stop_gradient(t)

    hit_point = origin + t[..., None] * direction
    distance, slope = jax.jvp(field, (hit_point,), (lax.stop_gradient(direction),))
    approaching = -slope > 0.05
    denominator = lax.stop_gradient(jnp.where(approaching, -slope, 1.0))
    correction = jnp.where(approaching, (distance - level) / denominator, 0.0)
    correction = jnp.clip(correction, -grid.resolution, grid.resolution)
    hit = (distance - level < grid.resolution) & (t < max_range)
    ranges = jnp.where(hit, jnp.clip(t + correction, 0.0, max_range), max_range)
    return ranges.reshape(num_poses, num_beams)
