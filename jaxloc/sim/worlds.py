"""Procedural indoor worlds as occupancy grids: two rows of rooms on a corridor.

``indoor_world(key, ...)`` is a pure function of its key with static sizes, so
it runs under ``jit`` and a batch of different worlds is one ``vmap``:

    +-----+-----+-----+      rooms (room_width x room_depth), each with a door
    |  o  |  o  D     |      to the corridor at a random position, a random
    +--D--+---D-+--D--+      door to its neighbour (probability
    |      corridor      |   ``neighbour_door_probability``) and a box of random
    +-D---+--D--+---D-+      size in one of its far corners (furniture)
    |     |     |  o  |
    +-----+-----+-----+

Alongside the grid it returns a tour of waypoints that visits every room from
the corridor (corridor point, door, room centre, door, corridor point), which
stays in free space by construction: boxes sit in the far half of a room, and
the tour only enters a room's near half and centre.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, PRNGKeyArray

from jaxloc._validation import static_number
from jaxloc.maps import OccupancyGrid

__all__ = ["IndoorWorld", "corridor_grid", "indoor_world"]


class IndoorWorld(NamedTuple):
    grid: OccupancyGrid
    waypoints: Float[Array, "K 2"]


def indoor_world(
    key: PRNGKeyArray,
    rooms_per_side: int = 3,
    room_width: float = 4.0,
    room_depth: float = 4.0,
    corridor_width: float = 2.0,
    door_width: float = 1.0,
    wall_thickness: float = 0.1,
    resolution: float = 0.05,
    neighbour_door_probability: float = 0.5,
    max_distance: float = 4.0,
) -> IndoorWorld:
    """A random two-row-of-rooms world and a tour through it (world frame = grid frame).

    Args:
        key: PRNG key; everything random comes from it.
        rooms_per_side: rooms along each side of the corridor (static).
        room_width, room_depth, corridor_width, door_width, wall_thickness,
        resolution: sizes in metres (static).

    Returns:
        ``IndoorWorld(grid, waypoints [5 * 2 * rooms_per_side + 1, 2])``.

    Raises:
        ValueError: a size or count out of range, or a door that does not fit its
            wall (every room side must exceed ``door_width + 0.6`` m).
    """
    static_number("rooms_per_side", rooms_per_side, low=1, integer=True)
    for name, value in (("room_width", room_width), ("room_depth", room_depth),
                        ("corridor_width", corridor_width), ("door_width", door_width),
                        ("resolution", resolution), ("max_distance", max_distance)):  # fmt: skip
        static_number(name, value, low=0, low_open=True)
    static_number("wall_thickness", wall_thickness, low=0)
    static_number("neighbour_door_probability", neighbour_door_probability, low=0, high=1)
    for name, value in (("room_width", room_width), ("room_depth", room_depth)):
        if value <= door_width + 0.6:
            raise ValueError(
                f"{name} must be > door_width + 0.6 = {door_width + 0.6:g} m (a door and "
                f"0.3 m of wall either side), got {value!r}"
            )
    n = rooms_per_side
    width = n * room_width
    height = 2 * room_depth + corridor_width
    cols = int(round(width / resolution)) + 1
    rows = int(round(height / resolution)) + 1
    x = (jnp.arange(cols) + 0.5) * resolution
    y = (jnp.arange(rows) + 0.5) * resolution
    xx, yy = jnp.meshgrid(x, y)  # [rows, cols]
    half = 0.5 * wall_thickness

    keys = jax.random.split(key, 6)
    margin = 0.3 + 0.5 * door_width
    corridor_door = jax.random.uniform(keys[0], (2, n), minval=margin, maxval=room_width - margin)
    side_door = jax.random.uniform(keys[1], (2, n), minval=margin, maxval=room_depth - margin)
    has_side_door = jax.random.uniform(keys[2], (2, n)) < neighbour_door_probability
    box_size = jax.random.uniform(keys[3], (2, n, 2), minval=0.3, maxval=0.25 * room_width)
    box_corner = jax.random.bernoulli(keys[4], 0.5, (2, n))

    def near(value, target):
        return jnp.abs(value - target) <= half + 0.5 * resolution

    walls = near(xx, 0.0) | near(xx, width) | near(yy, 0.0) | near(yy, height)
    corridor_low, corridor_high = room_depth, room_depth + corridor_width
    room_x0 = jnp.arange(n) * room_width
    for side, wall_y in enumerate((corridor_low, corridor_high)):
        door_x = room_x0 + corridor_door[side]
        in_door = jnp.any(
            jnp.abs(xx[..., None] - door_x[None, None, :]) < 0.5 * door_width, axis=-1
        )
        walls = walls | (near(yy, wall_y) & ~in_door)
    for side, (y0, y1) in enumerate(((0.0, corridor_low), (corridor_high, height))):
        in_rows = (yy >= y0) & (yy <= y1)
        for k in range(1, n):
            door_y = jnp.where(side == 0, y1 - side_door[side, k - 1], y0 + side_door[side, k - 1])
            in_door = has_side_door[side, k - 1] & (jnp.abs(yy - door_y) < 0.5 * door_width)
            walls = walls | (in_rows & near(xx, k * room_width) & ~in_door)
        # A box in a far corner of each room (far from the corridor).
        for k in range(n):
            far_y = y0 + wall_thickness if side == 0 else y1 - wall_thickness
            bw, bh = box_size[side, k, 0], box_size[side, k, 1]
            left = room_x0[k] + wall_thickness
            right = room_x0[k] + room_width - wall_thickness
            bx0 = jnp.where(box_corner[side, k], right - bw, left)
            by0 = far_y if side == 0 else far_y - bh
            box = (xx >= bx0) & (xx <= bx0 + bw) & (yy >= by0) & (yy <= by0 + bh)
            walls = walls | box

    data = jnp.where(walls, jnp.int8(100), jnp.int8(0))
    grid = OccupancyGrid.create(data, resolution, (0.0, 0.0, 0.0), max_distance)

    corridor_y = room_depth + 0.5 * corridor_width
    stops = []
    for side in (0, 1):
        order = range(n) if side == 0 else reversed(range(n))
        for k in order:
            door_x = room_x0[k] + corridor_door[side, k]
            door_y = corridor_low if side == 0 else corridor_high
            centre_y = 0.5 * room_depth if side == 0 else corridor_high + 0.5 * room_depth
            centre_x = room_x0[k] + 0.5 * room_width
            inside_y = door_y - 0.6 if side == 0 else door_y + 0.6
            stops += [
                jnp.stack([door_x, corridor_y]),
                jnp.stack([door_x, jnp.asarray(inside_y)]),
                jnp.stack([centre_x, jnp.asarray(centre_y)]),
                jnp.stack([door_x, jnp.asarray(inside_y)]),
                jnp.stack([door_x, corridor_y]),
            ]
    stops.append(stops[0])
    return IndoorWorld(grid, jnp.stack(stops).astype(jnp.float32))


def corridor_grid(
    length: float, width: float, resolution: float, margin: float = 0.2
) -> OccupancyGrid:
    """Occupancy grid of the free rectangle ``(0, length) x (0, width)`` (metres), walls
    all around: cells whose centre lies strictly inside are free (0), the others occupied
    (100), over ``[-margin, length + margin] x [-margin, width + margin]``, origin at
    ``(-margin, -margin)``. The laser twin of :func:`jaxloc.sim.corridor_world`'s walls.
    NumPy, outside ``jit``."""
    values = [float(v) for v in (length, width, resolution, margin)]
    if not all(np.isfinite(values)) or min(values[:3]) <= 0 or values[3] < 0:
        raise ValueError(
            "corridor_grid: length, width and resolution must be > 0 and margin >= 0, got "
            f"{length}, {width}, {resolution}, {margin}"
        )
    cols = int(round((length + 2 * margin) / resolution))
    rows = int(round((width + 2 * margin) / resolution))
    x = -margin + (np.arange(cols) + 0.5) * resolution
    y = -margin + (np.arange(rows) + 0.5) * resolution
    inside = (x[None, :] > 0) & (x[None, :] < length) & (y[:, None] > 0) & (y[:, None] < width)
    return OccupancyGrid.create(
        np.where(inside, 0, 100).astype(np.int8), resolution, (-margin, -margin, 0.0)
    )
