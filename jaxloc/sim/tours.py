"""Random drives on a lane lattice through a panorama scene, with drifting odometry.

A robot that does not keep to the paths it mapped (Schenderlein et al. 2007 drove
anywhere on the campus) is modelled as a random walk on a square *lane lattice*:

1. :func:`lane_lattice`: nodes every ``spacing`` metres over the scene's regions (the
   first half a spacing in from the corner of :func:`free_grid_positions`' lattice of
   the same spacing, so the lanes run half-way between its reference rows); a node is
   usable where it is free (:func:`free_space_mask` with ``clearance``), an edge
   between two neighbours where both ends and its points at 1/4, 1/2 and 3/4 are free;
2. :func:`random_tour`: from a random crossing (a node with at least two usable
   edges), at each node straight on with probability ``straight_probability``, else a
   random other usable edge; back only at a dead end;
3. :func:`lane_drive`: the tour driven at constant speed
   (:func:`waypoint_trajectory`), and its odometry: the odometry model's noise
   (:func:`noisy_odometry`), then a systematic drift (:func:`drifting_odometry`);
   :func:`lane_drives`: several seeded drives, stacked.

The tours are drawn on the host with a NumPy generator (the path length is data
dependent); the odometry noise is seeded by a JAX key.

Example:
    >>> import math
    >>> from jaxloc import sim
    >>> from jaxloc.motion import OdometryMotionModel
    >>> scene = sim.building_world(jax.random.key(0))
    >>> lanes = sim.lane_lattice(scene, spacing=2.0, clearance=1.0)
    >>> motion = OdometryMotionModel.create(alphas=[0.005, 0.002, 0.005, 0.002])
    >>> truth, odometry = sim.lane_drive(
    ...     np.random.default_rng(0), jax.random.key(1), lanes, num_steps=300, speed=1.0,
    ...     dt=0.5, straight_probability=0.6, motion=motion, scale_error=0.02,
    ...     heading_drift_rad_per_m=math.radians(0.3))
    >>> truth.shape, odometry.shape                          # poses and increments [T, 3]
    ((300, 3), (300, 3))
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, PRNGKeyArray

from jaxloc._validation import static_number
from jaxloc.sim.panorama import PanoramaScene, free_space_mask
from jaxloc.sim.trajectories import noisy_odometry, waypoint_trajectory

__all__ = [
    "LaneLattice",
    "drifting_odometry",
    "lane_drive",
    "lane_drives",
    "lane_lattice",
    "random_tour",
    "usable_moves",
]

_MOVES = ((1, 0), (0, 1), (-1, 0), (0, -1))


class LaneLattice(NamedTuple):
    """A square lattice of lanes (NumPy arrays, host side).

    ``nodes`` ``[nx, ny, 2]`` positions (m), ``node_free`` ``[nx, ny]``, ``right``
    ``[nx - 1, ny]`` (edge from node ``(i, j)`` to ``(i + 1, j)`` usable), ``up``
    ``[nx, ny - 1]`` (edge to ``(i, j + 1)``), and the ``spacing`` (m).
    """

    nodes: np.ndarray
    node_free: np.ndarray
    right: np.ndarray
    up: np.ndarray
    spacing: float


def lane_lattice(scene: PanoramaScene, spacing: float, clearance: float) -> LaneLattice:
    """The lane lattice of ``scene`` with nodes ``spacing`` metres apart (see the module
    docstring); nodes and edges within ``clearance`` metres of a wall or an obstacle are
    not usable."""
    spacing = static_number("spacing", spacing, low=0.0, low_open=True)
    boxes = np.asarray(scene.region_boxes, np.float64)
    low, high = boxes[:, :2].min(axis=0), boxes[:, 2:].max(axis=0)
    xs = np.arange(low[0] + spacing, high[0] - 1e-6, spacing)
    ys = np.arange(low[1] + spacing, high[1] - 1e-6, spacing)
    nodes = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1)

    def free(points):
        flat = np.asarray(free_space_mask(scene, points.reshape(-1, 2), clearance))
        return flat.reshape(points.shape[:-1])

    node_free = free(nodes)
    fractions = np.array([0.25, 0.5, 0.75])[:, None]

    def edge_free(a, b):
        inner = a[..., None, :] + fractions * (b - a)[..., None, :]
        return free(inner).all(axis=-1)

    right = node_free[:-1] & node_free[1:] & edge_free(nodes[:-1], nodes[1:])
    up = node_free[:, :-1] & node_free[:, 1:] & edge_free(nodes[:, :-1], nodes[:, 1:])
    return LaneLattice(nodes, node_free, right, up, spacing)


def usable_moves(lanes: LaneLattice, i: int, j: int) -> list[tuple[int, int]]:
    """The lattice steps ``(di, dj)`` out of node ``(i, j)`` along usable edges, in the
    order right, up, left, down."""
    nx, ny = lanes.nodes.shape[:2]
    usable = []
    for di, dj in _MOVES:
        if di == 1 and i < nx - 1 and lanes.right[i, j]:
            usable.append((di, dj))
        elif di == -1 and i > 0 and lanes.right[i - 1, j]:
            usable.append((di, dj))
        elif dj == 1 and j < ny - 1 and lanes.up[i, j]:
            usable.append((di, dj))
        elif dj == -1 and j > 0 and lanes.up[i, j - 1]:
            usable.append((di, dj))
    return usable


def random_tour(
    rng: np.random.Generator, lanes: LaneLattice, length_m: float, straight_probability: float
) -> Float[np.ndarray, "K 2"]:
    """Waypoints ``[K, 2]`` of a random drive of at least ``length_m`` metres plus one
    lane spacing: it starts at a random crossing, goes straight on at a node with
    probability ``straight_probability``, else takes a random other usable edge, and
    turns back only at a dead end.

    Raises:
        ValueError: the lattice has no crossing (no node with two usable edges).
    """
    starts = [
        (int(i), int(j))
        for i, j in np.argwhere(lanes.node_free)
        if len(usable_moves(lanes, i, j)) >= 2
    ]
    if not starts:
        raise ValueError("the lane lattice has no crossing (lower its spacing or clearance)")
    i, j = starts[rng.integers(len(starts))]
    options = usable_moves(lanes, i, j)
    direction = options[rng.integers(len(options))]
    path = [(i, j)]
    while (len(path) - 1) * lanes.spacing < length_m + lanes.spacing:
        back = (-direction[0], -direction[1])
        forward = [m for m in usable_moves(lanes, i, j) if m != back]
        if not forward:
            direction = back
        elif not (direction in forward and rng.uniform() < straight_probability):
            turns = [m for m in forward if m != direction] or forward
            direction = turns[rng.integers(len(turns))]
        i, j = i + direction[0], j + direction[1]
        path.append((i, j))
    return np.array([lanes.nodes[a, b] for a, b in path])


def drifting_odometry(
    key: PRNGKeyArray,
    truth: Float[Array, "T 3"],
    motion,
    scale_error: float,
    heading_drift_rad_per_m: float,
) -> Float[Array, "T 3"]:
    """Odometry increments ``[T, 3]`` of the true poses ``truth`` with a systematic drift.

    First the motion model's noise (:func:`noisy_odometry`), then a wheel-scale error
    and a heading bias per metre driven:
    ``(dx, dy) <- (1 + scale_error) (dx, dy)``,
    ``dtheta <- dtheta + heading_drift_rad_per_m * hypot(dx, dy)`` (the distance of
    the noisy increment before scaling).
    """
    noisy = noisy_odometry(key, truth, motion)
    travelled = jnp.hypot(noisy[:, 0], noisy[:, 1])
    noisy = noisy.at[:, :2].multiply(1.0 + scale_error)
    return noisy.at[:, 2].add(heading_drift_rad_per_m * travelled)


def lane_drive(
    rng: np.random.Generator,
    key: PRNGKeyArray,
    lanes: LaneLattice,
    num_steps: int,
    speed: float,
    dt: float,
    straight_probability: float,
    motion,
    scale_error: float = 0.0,
    heading_drift_rad_per_m: float = 0.0,
) -> tuple[Float[Array, "T 3"], Float[Array, "T 3"]]:
    """One random drive on ``lanes``: true poses ``[T, 3]`` (``T = num_steps``, one every
    ``dt`` s at ``speed`` m/s along a :func:`random_tour` drawn with ``rng``) and their
    :func:`drifting_odometry` increments ``[T, 3]`` (noise seeded by ``key``)."""
    waypoints = random_tour(rng, lanes, num_steps * speed * dt, straight_probability)
    truth = waypoint_trajectory(jnp.asarray(waypoints, jnp.float32), num_steps, speed, dt)
    increments = drifting_odometry(key, truth, motion, scale_error, heading_drift_rad_per_m)
    return truth, increments


def lane_drives(
    key: PRNGKeyArray,
    seed,
    lanes: LaneLattice,
    num_runs: int,
    num_steps: int,
    speed: float,
    dt: float,
    straight_probability: float,
    motion,
    scale_error: float = 0.0,
    heading_drift_rad_per_m: float = 0.0,
) -> tuple[Float[Array, "B T 3"], Float[Array, "B T 3"]]:
    """``num_runs`` seeded :func:`lane_drive` s: true poses and odometry ``[B, T, 3]``.

    Drive ``b`` draws its tour with ``np.random.default_rng((*seed, b))`` (``seed``: an
    int or a tuple of ints, e.g. ``(experiment_seed, stream)``) and its odometry noise
    with ``jax.random.fold_in(key, b)``, so a drive does not depend on ``num_runs``.
    """
    seed = tuple(seed) if isinstance(seed, tuple | list) else (int(seed),)
    drives = [
        lane_drive(
            np.random.default_rng((*seed, run)),
            jax.random.fold_in(key, run),
            lanes,
            num_steps,
            speed,
            dt,
            straight_probability,
            motion,
            scale_error,
            heading_drift_rad_per_m,
        )  # fmt: skip
        for run in range(num_runs)
    ]
    truth, increments = zip(*drives, strict=True)
    return jnp.stack(truth), jnp.stack(increments)
