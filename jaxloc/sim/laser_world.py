"""Simulated laser runs in an indoor world: a tour, its noisy odometry and its scans.

The data of a simulated Monte Carlo localization study: a robot drives the waypoint
tour of :func:`~jaxloc.sim.indoor_world` at constant speed
(:func:`~jaxloc.sim.waypoint_trajectory`), its odometry is corrupted by a "true"
motion model (:func:`~jaxloc.sim.noisy_odometry`) and its laser scans are drawn from a
"true" beam model (:func:`~jaxloc.sim.simulate_scans`). Two forms:

* :func:`simulate_laser_tour`: one drive around the tour, from its first waypoint
  (``floor(L / (speed dt)) + 1`` poses for a tour of length ``L``);
* :func:`loop_tour` + :func:`simulate_loop_run`: many independent runs on one
  world. The tour is driven as a loop, forwards and backwards, for enough laps that
  a window of ``T`` steps fits from any start; each run picks a random start on the
  first lap and a random direction and simulates its own odometry and scans. Pure
  functions of their keys: ``jax.vmap`` over keys gives a batch of runs.

Example:
    >>> from jaxloc.motion import OdometryMotionModel
    >>> from jaxloc.sensors import BeamModel
    >>> from jaxloc.sim import laser_beam_angles
    >>> world = build_indoor_world(jax.random.key(0), rooms_per_side=2, resolution=0.1)
    >>> true_motion = OdometryMotionModel.create(alphas=(0.02,) * 4)
    >>> true_beam = BeamModel.create(sigma_hit=0.05, max_range=20.0)
    >>> tour = simulate_laser_tour(jax.random.key(1), jax.random.key(2), world, true_motion,
    ...                            true_beam, laser_beam_angles(61), speed=0.5, dt=0.2)
    >>> tour.truth.shape, tour.ranges.shape                # [T, 3], [T, 61]
    ((335, 3), (335, 61))
    >>> loop = loop_tour(world.waypoints, num_steps=50, speed=0.5, dt=0.2)   # for runs of 50
    >>> loop.trajectories.shape[1] >= 50
    True
"""

from __future__ import annotations

import inspect
from collections.abc import Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from flax import struct
from jaxtyping import Array, Float, Int, PRNGKeyArray

from jaxloc.maps import OccupancyGrid
from jaxloc.sim.laser import simulate_scans
from jaxloc.sim.trajectories import noisy_odometry, waypoint_trajectory
from jaxloc.sim.worlds import IndoorWorld, indoor_world

__all__ = [
    "LaserTour",
    "LoopRun",
    "LoopTour",
    "build_indoor_world",
    "loop_tour",
    "loop_trajectories",
    "simulate_laser_tour",
    "simulate_loop_run",
    "steps_per_lap",
    "tour_length",
]

_WORLD_OPTIONS = tuple(inspect.signature(indoor_world).parameters)[1:]

# Compiled once per set of world options (the sizes are static).
_indoor_world_jit = jax.jit(indoor_world, static_argnames=_WORLD_OPTIONS)


def build_indoor_world(key: PRNGKeyArray, **options: Any) -> IndoorWorld:
    """:func:`~jaxloc.sim.indoor_world` under ``jit``, compiled once per set of options.

    Args:
        key: the world's key.
        **options: the keyword arguments of :func:`~jaxloc.sim.indoor_world`
            (``rooms_per_side``, ``resolution``, ...), all static.

    Raises:
        ValueError: an option that ``indoor_world`` does not take.
    """
    unknown = sorted(set(options) - set(_WORLD_OPTIONS))
    if unknown:
        raise ValueError(
            f"world option {unknown[0]!r} is unknown; known: {', '.join(_WORLD_OPTIONS)}"
        )
    return _indoor_world_jit(key, **options)


def tour_length(waypoints: Float[Array, "K 2"]) -> float:
    """Length of the polyline ``waypoints`` in metres (a Python float)."""
    return float(jnp.sum(jnp.linalg.norm(jnp.diff(jnp.asarray(waypoints), axis=0), axis=1)))


def steps_per_lap(waypoints: Float[Array, "K 2"], speed: float, dt: float) -> int:
    """Whole steps of ``speed * dt`` metres in one lap of the tour of length ``L``:
    ``max(1, floor(L / (speed dt)))``."""
    return max(1, int(tour_length(waypoints) / (speed * dt)))


class LaserTour(NamedTuple):
    """One simulated drive (:func:`simulate_laser_tour`)."""

    grid: OccupancyGrid
    truth: Float[Array, "T 3"]  # true poses
    increments: Float[Array, "T 3"]  # noisy odometry increments, row 0 zero
    ranges: Float[Array, "T B"]  # scans, no return as inf
    beam_angles: Float[Array, "B"]


def simulate_laser_tour(
    odometry_key: PRNGKeyArray,
    scan_key: PRNGKeyArray,
    world: IndoorWorld,
    true_motion,
    true_beam,
    beam_angles: Float[Array, "B"],
    speed: float = 0.5,
    dt: float = 0.2,
) -> LaserTour:
    """One drive around ``world``'s tour with noisy odometry and simulated scans.

    The robot drives the tour once at ``speed`` (m/s), a pose every ``dt`` s, ``T =
    floor(L / (speed dt)) + 1`` poses for a tour of length ``L``
    (:func:`~jaxloc.sim.waypoint_trajectory`); its odometry increments carry the noise
    of ``true_motion`` (:func:`~jaxloc.sim.noisy_odometry`) and its scans are drawn from
    ``true_beam`` (:func:`~jaxloc.sim.simulate_scans`, Prob. Rob. table 6.1). ``T``
    depends on the tour, so this runs outside ``jit``.

    Args:
        odometry_key, scan_key: keys of the odometry noise and of the scans.
        world: an :class:`~jaxloc.sim.IndoorWorld` (e.g. :func:`build_indoor_world`).
        true_motion: the motion model that corrupts the odometry
            (e.g. :class:`~jaxloc.motion.OdometryMotionModel`).
        true_beam: the :class:`~jaxloc.sensors.BeamModel` that draws the scans.
        beam_angles: ``[B]`` beam angles (e.g. :func:`~jaxloc.sim.laser_beam_angles`).

    Returns:
        :class:`LaserTour` ``(grid, truth [T, 3], increments [T, 3], ranges [T, B],
        beam_angles [B])``.
    """
    num_steps = int(tour_length(world.waypoints) / (speed * dt)) + 1
    truth = waypoint_trajectory(world.waypoints, num_steps, speed, dt)
    increments = noisy_odometry(odometry_key, truth, true_motion)
    ranges = simulate_scans(scan_key, truth, world.grid, beam_angles, true_beam)
    return LaserTour(world.grid, truth, increments, ranges, beam_angles)


# ------------------------------------------------------------------ looped tours


def loop_trajectories(
    waypoints: Float[Array, "K 2"], laps: int, speed: float, dt: float
) -> tuple[Float[Array, "2 S 3"], int]:
    """The closed tour ``waypoints`` driven ``laps`` times, forwards and backwards.

    Each row is :func:`~jaxloc.sim.waypoint_trajectory` of the tour repeated ``laps``
    times, ``S = laps * steps_per_lap + 1`` poses a ``speed * dt`` apart.

    Args:
        waypoints: ``[K, 2]`` closed tour (first point = last point).
        laps: laps driven, ``>= 1``.

    Returns:
        ``(trajectories [2, S, 3], steps_per_lap)``: row 0 forwards, row 1 backwards.
    """
    waypoints = jnp.asarray(waypoints, jnp.float32)
    per_lap = steps_per_lap(waypoints, speed, dt)
    rows = []
    for tour in (waypoints, waypoints[::-1]):
        looped = jnp.concatenate([tour] + [tour[1:]] * (laps - 1), axis=0)
        rows.append(waypoint_trajectory(looped, laps * per_lap + 1, speed, dt))
    return jnp.stack(rows), per_lap


@struct.dataclass
class LoopTour:
    """A closed tour driven as a loop in both directions (:func:`loop_tour`).

    ``trajectories [2, S, 3]`` (row 0 forwards, row 1 backwards); ``steps_per_lap``
    is static (a window's start is drawn on the first lap).
    """

    trajectories: Float[Array, "2 S 3"]
    steps_per_lap: int = struct.field(pytree_node=False)


def loop_tour(waypoints: Float[Array, "K 2"], num_steps: int, speed: float, dt: float) -> LoopTour:
    """The closed tour looped for enough laps that ``num_steps`` poses fit from any start
    on the first lap: ``1 + ceil(num_steps / steps_per_lap)`` laps (:func:`loop_trajectories`).

    Raises:
        ValueError: ``num_steps`` below 1.
    """
    if num_steps < 1:
        raise ValueError(f"num_steps must be >= 1, got {num_steps}")
    laps = 1 + -(-int(num_steps) // steps_per_lap(waypoints, speed, dt))
    trajectories, per_lap = loop_trajectories(waypoints, laps, speed, dt)
    return LoopTour(trajectories, per_lap)


class LoopRun(NamedTuple):
    """One run of :func:`simulate_loop_run`."""

    truth: Float[Array, "T 3"]  # true poses
    increments: Float[Array, "T 3"]  # noisy odometry increments, row 0 zero
    ranges: Float[Array, "T B"]  # scans, no return as inf
    start: Int[Array, ""]  # index of the first pose on the loop, in [0, steps_per_lap)
    direction: Int[Array, ""]  # 0 forwards, 1 backwards


def simulate_loop_run(
    keys: Sequence[PRNGKeyArray],
    tour: LoopTour,
    num_steps: int,
    grid: OccupancyGrid,
    beam_angles: Float[Array, "B"],
    true_motion,
    true_beam,
) -> LoopRun:
    """One run of ``num_steps`` poses on a looped tour, from a random start and direction.

    The start is uniform over the first lap's steps, the direction forwards or
    backwards with probability 1/2; the poses are the next ``num_steps`` of that row
    of ``tour.trajectories``, with odometry corrupted by ``true_motion`` and scans drawn
    from ``true_beam`` as in :func:`simulate_laser_tour`. Traceable (``jit``, ``vmap``
    over keys).

    Args:
        keys: four keys (start, direction, odometry noise, scans): a tuple, or a
            ``[4]`` key array such as ``jax.random.split(key, 4)``.
        tour: a :class:`LoopTour` with ``S - steps_per_lap >= num_steps``.
        num_steps: ``T``, static.
        grid, beam_angles, true_motion, true_beam: as for :func:`simulate_laser_tour`.

    Returns:
        :class:`LoopRun` ``(truth [T, 3], increments [T, 3], ranges [T, B], start,
        direction)``.

    Raises:
        ValueError: the tour is too short for ``num_steps`` from every start.
    """
    room = tour.trajectories.shape[1] - tour.steps_per_lap
    if num_steps > room:
        raise ValueError(
            f"num_steps={num_steps} does not fit the looped tour from every start "
            f"(at most {room}); loop it for more laps (loop_tour)"
        )
    start_key, direction_key, odometry_key, scan_key = keys
    start = jax.random.randint(start_key, (), 0, tour.steps_per_lap)
    direction = jax.random.randint(direction_key, (), 0, 2)
    path = tour.trajectories[direction]
    truth = jax.lax.dynamic_slice_in_dim(path, start, num_steps, axis=0)
    increments = noisy_odometry(odometry_key, truth, true_motion)
    ranges = simulate_scans(scan_key, truth, grid, beam_angles, true_beam)
    return LoopRun(truth, increments, ranges, start, direction)
