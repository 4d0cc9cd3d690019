"""Seeded NumPy builders of the experiments' worlds: a campus of coloured buildings
(:func:`building_world`), rooms with coloured walls (:func:`room_world`) and a corridor with
doors and posters (:func:`corridor_world`)."""

from __future__ import annotations

import colorsys
import math

import jax.numpy as jnp
import numpy as np
from jaxtyping import PRNGKeyArray

from jaxloc._validation import static_number
from jaxloc.sim.panorama.regions import _numpy_rng
from jaxloc.sim.panorama.textures import (
    _door,
    _floor_tiles,
    _plain,
    _poster,
    _soften,
    _speckle,
    _wallpaper,
    _window_bay,
)
from jaxloc.sim.panorama.world import PanoramaScene, PanoramaWorld

__all__ = ["building_world", "room_world", "corridor_world"]

_TWO_PI = 2.0 * math.pi


class _Walls:
    """Collects segments for a builder."""

    def __init__(self):
        self.rows: list[list[float]] = []

    def add(self, x0, y0, x1, y1, height, colour, texture=0, size=(1.0, 1.0), bottom=0.0):
        self.rows.append([x0, y0, x1, y1, height, bottom, *colour, texture, *size])

    def box(self, x0, y0, x1, y1, height, colour, texture=0, size=(1.0, 1.0)):
        """Four faces of an axis-aligned box, counter-clockwise."""
        corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
        for (ax, ay), (bx, by) in zip(corners, corners[1:] + corners[:1], strict=True):
            self.add(ax, ay, bx, by, height, colour, texture, size)

    def world(self, textures, **kwargs) -> PanoramaWorld:
        rows = np.asarray(self.rows, dtype=np.float64)
        return PanoramaWorld.create(
            segments=rows[:, 0:4],
            heights=rows[:, 4],
            bottoms=rows[:, 5],
            colours=np.clip(rows[:, 6:9], 0.0, 1.0),
            texture_ids=rows[:, 9].astype(np.int64),
            texture_sizes=rows[:, 10:12],
            textures=np.clip(np.stack(textures), 0.0, 1.0),
            **kwargs,
        )


def _hsv(hue, saturation, value) -> tuple[float, float, float]:
    return colorsys.hsv_to_rgb(float(hue) % 1.0, float(saturation), float(value))


def _range_pair(name: str, value, low: float = 0.0) -> tuple[float, float]:
    try:
        a, b = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a (min, max) pair, got {value!r}") from None
    if not (math.isfinite(a) and math.isfinite(b)) or a <= low or b < a:
        raise ValueError(f"{name} must be (min, max) with {low:g} < min <= max, got {value!r}")
    return a, b


def _scene(world, boxes, obstacles) -> PanoramaScene:
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    centres = 0.5 * (boxes[:, :2] + boxes[:, 2:])
    return PanoramaScene(
        world=world,
        region_boxes=jnp.asarray(boxes, jnp.float32),
        region_centres=jnp.asarray(centres, jnp.float32),
        obstacles=jnp.asarray(np.asarray(obstacles, np.float64).reshape(-1, 4), jnp.float32),
    )


def building_world(
    key: PRNGKeyArray,
    num_regions: int = 8,
    regions_per_row: int = 4,
    region_size: float = 30.0,
    buildings_per_region: int = 3,
    building_size: tuple[float, float] = (5.0, 10.0),
    building_height: tuple[float, float] = (6.0, 20.0),
    min_gap: float = 4.0,
    camera_height: float = 1.0,
    texture_resolution: int = 16,
) -> PanoramaScene:
    """An outdoor campus: regions on a grid, each with a few coloured buildings.

    Region ``r`` is the square cell ``(r % regions_per_row, r // regions_per_row)`` of side
    ``region_size``. Each region has a hue of its own (hues spread evenly around the colour
    circle, shuffled); its buildings take colours near that hue (hue +- 0.04, saturation
    0.3-0.75, value 0.5-0.9), so regions differ in colour but overlap, and buildings of
    neighbouring regions are in view. A building is an axis-aligned box (4 segments) of
    side ``building_size``, height ``building_height``, with a facade of window bays
    (2.5-4 m wide, 3-3.5 m storeys) or plain stucco, at least ``min_gap`` from the other
    buildings and ``min_gap / 2`` from its region's edges (streets between regions).
    Buildings that do not fit after 200 tries are dropped. Grass-grey ground, blue sky,
    a sun at a random bearing (ambient 0.55) and a light haze. NumPy, outside ``jit``.

    Returns:
        :class:`PanoramaScene` with the region cells as ``region_boxes`` and the
        buildings as ``obstacles``.
    """
    num_regions = static_number("num_regions", num_regions, low=1, integer=True)
    per_row = static_number("regions_per_row", regions_per_row, low=1, integer=True)
    region_size = static_number("region_size", region_size, low=0.0, low_open=True)
    per_region = static_number("buildings_per_region", buildings_per_region, low=1, integer=True)
    size_low, size_high = _range_pair("building_size", building_size)
    height_low, height_high = _range_pair("building_height", building_height)
    min_gap = static_number("min_gap", min_gap, low=0.0)
    resolution = static_number("texture_resolution", texture_resolution, low=4, integer=True)
    if size_high + min_gap > region_size:
        raise ValueError(
            f"building_size max {size_high} + min_gap {min_gap} must fit in region_size "
            f"{region_size}"
        )
    rng = _numpy_rng(key)
    num_facades = 4
    textures = [_plain(resolution), _speckle(rng, resolution, 0.15)]
    textures += [_window_bay(rng, resolution) for _ in range(num_facades)]
    hues = rng.permutation((rng.uniform() + np.arange(num_regions) / num_regions) % 1.0)

    walls, boxes, obstacles = _Walls(), [], []
    for region in range(num_regions):
        x0 = (region % per_row) * region_size
        y0 = (region // per_row) * region_size
        boxes.append([x0, y0, x0 + region_size, y0 + region_size])
        placed: list[list[float]] = []
        for _ in range(per_region):
            for _ in range(200):
                width, depth = rng.uniform(size_low, size_high, size=2)
                margin = 0.5 * min_gap
                bx = rng.uniform(x0 + margin, x0 + region_size - margin - width)
                by = rng.uniform(y0 + margin, y0 + region_size - margin - depth)
                candidate = [bx, by, bx + width, by + depth]
                clear = all(
                    candidate[0] >= other[2] + min_gap
                    or candidate[2] <= other[0] - min_gap
                    or candidate[1] >= other[3] + min_gap
                    or candidate[3] <= other[1] - min_gap
                    for other in placed
                )
                if clear:
                    placed.append(candidate)
                    break
        for building in placed:
            colour = _hsv(
                hues[region] + rng.normal(0.0, 0.04), rng.uniform(0.3, 0.75), rng.uniform(0.5, 0.9)
            )
            if rng.uniform() < 0.75:
                texture = 2 + int(rng.integers(num_facades))
                tile = (rng.uniform(2.5, 4.0), rng.uniform(3.0, 3.5))
            else:
                texture, tile = 1, (1.5, 1.5)
            walls.box(*building, rng.uniform(height_low, height_high), colour, texture, tile)
            obstacles.append(building)
    textures.append(_speckle(rng, resolution, 0.25))  # ground
    sun = rng.uniform(0.0, _TWO_PI)
    world = walls.world(
        textures,
        ground_colour=(0.42, 0.47, 0.38),
        ground_texture_id=len(textures) - 1,
        ground_texture_size=2.0,
        sky_horizon=(0.80, 0.85, 0.92),
        sky_zenith=(0.38, 0.56, 0.86),
        camera_height=camera_height,
        haze=0.004,
        sun_direction=(math.cos(sun), math.sin(sun)),
        ambient=0.55,
    )
    return _scene(world, boxes, obstacles)


def room_world(
    key: PRNGKeyArray,
    num_rooms: int = 12,
    rooms_per_row: int = 4,
    room_size: tuple[float, float] = (5.0, 4.0),
    wall_height: float = 2.6,
    door_width: float = 0.9,
    door_height: float = 2.1,
    extra_door_probability: float = 0.3,
    furniture_per_room: int = 2,
    pictures_per_room: int = 1,
    wall_thickness: float = 0.1,
    camera_height: float = 1.0,
    texture_resolution: int = 16,
    num_hues: int | None = None,
    uniform_decor: bool = False,
) -> PanoramaScene:
    """An indoor floor: rooms on a grid joined by doors; each room its own colours.

    Room ``r`` fills the cell ``(r % rooms_per_row, r // rooms_per_row)`` of size
    ``room_size = (x, y)``; its four walls stand ``wall_thickness / 2`` inside the cell, so
    the two faces of a wall between rooms are separate segments in the two rooms' colours.
    Doors (``door_width`` wide, a header above ``door_height``, jambs across the wall
    thickness) join the rooms along a random spanning tree (every room reachable), plus
    every other neighbouring pair with probability ``extra_door_probability``. Each room
    has a hue of its own (hues spread around the colour circle, shuffled), or, with
    ``num_hues = k``, one of ``k`` shared hues (a building painted from a small palette:
    rooms then differ by furniture, pictures, wallpaper and shape of view, not by colour
    alone); its walls vary around it, some with striped wallpaper.
    ``furniture_per_room`` (at most 4) boxes stand in distinct corners (0.4-0.9 m wide,
    0.5-1.2 m high) and ``pictures_per_room`` framed pictures hang on walls. The "sky"
    is a white ceiling, the ground a tiled floor, a mild directional light (ambient 0.8)
    shades the walls. NumPy, outside ``jit``.

    ``uniform_decor=True`` (needs ``num_hues``) decorates every room of one hue alike, as
    an office floor fitted out in one go: one wall shade and wallpaper for all four walls,
    one furniture colour and one picture per hue. Rooms of a hue then differ only by
    their layout (doors, which corners hold furniture, where the picture hangs), the
    look-alike rooms that make indoor colour-histogram localization fail.

    Returns:
        :class:`PanoramaScene` with each room's interior as its region (regions = rooms)
        and the furniture as ``obstacles``.
    """
    num_rooms = static_number("num_rooms", num_rooms, low=1, integer=True)
    per_row = static_number("rooms_per_row", rooms_per_row, low=1, integer=True)
    try:
        room_x, room_y = (float(v) for v in room_size)
    except (TypeError, ValueError):
        raise ValueError(f"room_size must be an (x, y) pair, got {room_size!r}") from None
    if not (room_x > 0 and room_y > 0 and math.isfinite(room_x + room_y)):
        raise ValueError(f"room_size must be two positive lengths, got {room_size!r}")
    wall_height = static_number("wall_height", wall_height, low=0.0, low_open=True)
    door_width = static_number("door_width", door_width, low=0.0, low_open=True)
    door_height = static_number(
        "door_height", door_height, low=0.0, high=wall_height, low_open=True
    )
    extra = static_number("extra_door_probability", extra_door_probability, low=0.0, high=1.0)
    furniture = static_number("furniture_per_room", furniture_per_room, low=0, high=4, integer=True)
    pictures = static_number("pictures_per_room", pictures_per_room, low=0, integer=True)
    thickness = static_number("wall_thickness", wall_thickness, low=0.0, low_open=True)
    resolution = static_number("texture_resolution", texture_resolution, low=4, integer=True)
    if num_hues is not None:
        num_hues = static_number("num_hues", num_hues, low=1, integer=True)
    if uniform_decor and num_hues is None:
        raise ValueError("uniform_decor=True needs num_hues (the decor is shared per hue)")
    max_box = 0.9
    corner = 0.2 + max_box + 0.5 * door_width  # door centres stay clear of the furniture
    if min(room_x, room_y) - thickness < 2 * corner:
        raise ValueError(
            f"room_size {tuple(room_size)} is too small for doors of width {door_width} "
            f"beside furniture: each side must be at least {2 * corner + thickness:.2f} m"
        )
    rng = _numpy_rng(key)
    textures = [_plain(resolution), _floor_tiles(resolution)]
    textures += [_wallpaper(rng, resolution) for _ in range(3)]
    textures += [_poster(rng, resolution) for _ in range(4)]
    first_paper, first_picture = 2, 5

    cells = [((r % per_row) * room_x, (r // per_row) * room_y) for r in range(num_rooms)]
    # Neighbouring pairs (a, b, horizontal): b right of a (horizontal) or above a.
    pairs = [
        (r, r + 1, True)
        for r in range(num_rooms)
        if r % per_row < per_row - 1 and r + 1 < num_rooms
    ]
    pairs += [(r, r + per_row, False) for r in range(num_rooms) if r + per_row < num_rooms]
    parent = list(range(num_rooms))

    def root(r):
        while parent[r] != r:
            parent[r] = parent[parent[r]]
            r = parent[r]
        return r

    doors = []  # (room a, room b, horizontal, centre along the shared wall)
    for index in rng.permutation(len(pairs)):
        a, b, horizontal = pairs[index]
        joins = root(a) != root(b)
        if joins or rng.uniform() < extra:
            parent[root(a)] = root(b)
            side = room_y if horizontal else room_x
            doors.append((a, b, horizontal, rng.uniform(corner, side - corner)))

    # Door gaps per room side: side 0 = y low, 1 = x high, 2 = y high, 3 = x low.
    gaps: dict[tuple[int, int], list[float]] = {}
    jambs = []
    for a, b, horizontal, centre in doors:
        gaps.setdefault((a, 1 if horizontal else 2), []).append(centre)
        gaps.setdefault((b, 3 if horizontal else 0), []).append(centre)
        jambs.append((b, centre, horizontal))

    hues = rng.permutation((rng.uniform() + np.arange(num_rooms) / num_rooms) % 1.0)
    if num_hues is not None:
        # Drawn after the default hues, so the rest of the world is the same.
        palette = (rng.uniform() + np.arange(num_hues) / num_hues) % 1.0
        design = rng.permutation(np.arange(num_rooms) % num_hues)
        hues = palette[design]
    if uniform_decor:
        decor = {
            "saturation": rng.uniform(0.2, 0.6, num_hues),
            "value": rng.uniform(0.6, 0.95, num_hues),
            "texture": np.where(
                rng.uniform(size=num_hues) < 0.3, first_paper + rng.integers(3, size=num_hues), 0
            ),
            "furniture": [
                _hsv(rng.uniform(0.05, 0.12), rng.uniform(0.2, 0.6), rng.uniform(0.25, 0.7))
                for _ in range(num_hues)
            ],
            "picture": first_picture + rng.integers(4, size=num_hues),
            "picture_colour": [
                _hsv(rng.uniform(), rng.uniform(0.0, 0.4), rng.uniform(0.8, 1.0))
                for _ in range(num_hues)
            ],
        }
    walls, boxes, obstacles = _Walls(), [], []
    half = 0.5 * thickness
    half_door = 0.5 * door_width
    frame_colour = (0.45, 0.33, 0.22)
    for room, (cx, cy) in enumerate(cells):
        x0, y0, x1, y1 = cx + half, cy + half, cx + room_x - half, cy + room_y - half
        boxes.append([x0, y0, x1, y1])
        corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
        for side in range(4):
            (ax, ay), (bx, by) = corners[side], corners[(side + 1) % 4]
            colour = _hsv(
                hues[room] + rng.normal(0.0, 0.03), rng.uniform(0.2, 0.6), rng.uniform(0.6, 0.95)
            )
            paper = rng.uniform() < 0.3
            texture = first_paper + int(rng.integers(3)) if paper else 0
            if uniform_decor:
                d = design[room]
                colour = _hsv(hues[room], decor["saturation"][d], decor["value"][d])
                texture = int(decor["texture"][d])
            tile = (0.5, wall_height)
            side_length = math.hypot(bx - ax, by - ay)
            # Door centres are measured from the cell's low corner; convert to this side's
            # direction (sides 2 and 3 run from high to low).
            cuts = []
            for centre in gaps.get((room, side), []):
                along = centre - half if side in (0, 1) else side_length - (centre - half)
                cuts.append((along - half_door, along + half_door))
            cuts.sort()
            position = 0.0
            ux, uy = (bx - ax) / side_length, (by - ay) / side_length
            for low, high in [*cuts, (side_length, side_length)]:
                if low > position + 1e-6:
                    walls.add(
                        ax + ux * position, ay + uy * position, ax + ux * low, ay + uy * low,
                        wall_height, colour, texture, tile,
                    )  # fmt: skip
                if high < side_length:
                    walls.add(
                        ax + ux * low, ay + uy * low, ax + ux * high, ay + uy * high,
                        wall_height, colour, texture, tile, bottom=door_height,
                    )  # fmt: skip
                position = high

        # Furniture in distinct corners.
        for corner_index in rng.permutation(4)[:furniture]:
            width, depth = rng.uniform(0.4, max_box, size=2)
            fx = x0 + 0.05 if corner_index in (0, 3) else x1 - 0.05 - width
            fy = y0 + 0.05 if corner_index in (0, 1) else y1 - 0.05 - depth
            colour = _hsv(rng.uniform(0.05, 0.12), rng.uniform(0.2, 0.6), rng.uniform(0.25, 0.7))
            if uniform_decor:
                colour = decor["furniture"][design[room]]
            walls.box(fx, fy, fx + width, fy + depth, rng.uniform(0.5, 1.2), colour)
            obstacles.append([fx, fy, fx + width, fy + depth])

        # Pictures, hung 2 cm in front of a wall, away from the corners (and so the doors'
        # centres' margin keeps most of them off doors; a picture over a door is harmless).
        for _ in range(pictures):
            side = int(rng.integers(4))
            (ax, ay), (bx, by) = corners[side], corners[(side + 1) % 4]
            side_length = math.hypot(bx - ax, by - ay)
            ux, uy = (bx - ax) / side_length, (by - ay) / side_length
            nx, ny = -uy, ux  # inward normal of a counter-clockwise room
            width = rng.uniform(0.5, 1.0)
            start = rng.uniform(0.3, side_length - 0.3 - width)
            bottom = rng.uniform(1.1, 1.4)
            px, py = ax + ux * start + 0.02 * nx, ay + uy * start + 0.02 * ny
            picture = first_picture + int(rng.integers(4))
            colour = _hsv(rng.uniform(), rng.uniform(0.0, 0.4), rng.uniform(0.8, 1.0))
            if uniform_decor:
                picture = int(decor["picture"][design[room]])
                colour = decor["picture_colour"][design[room]]
            top = bottom + rng.uniform(0.4, 0.8)
            walls.add(
                px, py, px + ux * width, py + uy * width, top,
                colour, picture, (width, top - bottom), bottom=bottom,
            )  # fmt: skip

    for b, centre, horizontal in jambs:
        cx, cy = cells[b]
        for edge in (centre - half_door, centre + half_door):
            if horizontal:  # wall at x = cx between rooms a (left) and b (right)
                walls.add(cx - half, cy + edge, cx + half, cy + edge, wall_height, frame_colour)
            else:
                walls.add(cx + edge, cy - half, cx + edge, cy + half, wall_height, frame_colour)
    light = rng.uniform(0.0, _TWO_PI)
    world = walls.world(
        textures,
        ground_colour=(0.55, 0.50, 0.44),
        ground_texture_id=1,
        ground_texture_size=0.5,
        sky_horizon=(0.86, 0.86, 0.84),
        sky_zenith=(0.95, 0.95, 0.93),
        camera_height=camera_height,
        haze=0.0,
        sun_direction=(math.cos(light), math.sin(light)),
        ambient=0.8,
    )
    return _scene(world, boxes, obstacles)


def corridor_world(
    key: PRNGKeyArray,
    length: float = 30.0,
    width: float = 2.0,
    wall_height: float = 2.6,
    contrast: float = 1.0,
    door_probability: float = 0.35,
    poster_probability: float = 0.35,
    plain_length: tuple[float, float] = (0.5, 2.5),
    camera_height: float = 1.0,
    texture_resolution: int = 32,
) -> PanoramaScene:
    """A straight corridor along x, ``[0, length] x [0, width]``, with textured walls.

    Along each long wall, plain stretches (``plain_length`` metres, uniform) alternate with
    a feature: a panelled door (0.9 m wide, 2.1 m high, probability
    ``door_probability``), a poster (0.5-1.0 m wide, 0.5-0.9 m high, bottom at 1.0-1.4 m,
    ``poster_probability``) or another plain stretch. Features are segments 1 cm in front
    of the wall, one texture tile each. ``contrast in [0, 1]`` scales how much features
    stand out: texture ``1 - contrast (1 - t)`` and colour ``wall + contrast (c - wall)``;
    ``contrast = 0`` is the textureless corridor (uniform walls, where along-wall
    matching must fail). End walls close the corridor. NumPy, outside ``jit``.

    Returns:
        :class:`PanoramaScene` with one region (the corridor) and no obstacles.
    """
    length = static_number("length", length, low=0.0, low_open=True)
    width = static_number("width", width, low=0.0, low_open=True)
    wall_height = static_number("wall_height", wall_height, low=2.2)
    contrast = static_number("contrast", contrast, low=0.0, high=1.0)
    door_probability = static_number("door_probability", door_probability, low=0.0, high=1.0)
    poster_probability = static_number("poster_probability", poster_probability, low=0.0, high=1.0)
    if door_probability + poster_probability > 1.0:
        raise ValueError(
            "door_probability + poster_probability must be at most 1, got "
            f"{door_probability} + {poster_probability}"
        )
    plain_low, plain_high = _range_pair("plain_length", plain_length)
    resolution = static_number("texture_resolution", texture_resolution, low=4, integer=True)
    rng = _numpy_rng(key)
    num_posters = 4
    textures = [_plain(resolution), _door(resolution)]
    textures += [_poster(rng, resolution) for _ in range(num_posters)]
    textures = [textures[0]] + [_soften(t, contrast) for t in textures[1:]]
    textures.append(_floor_tiles(resolution))

    wall = np.array([0.85, 0.83, 0.78])

    def feature_colour(colour):
        return tuple(wall + contrast * (np.asarray(colour) - wall))

    walls = _Walls()
    walls.add(0.0, 0.0, length, 0.0, wall_height, tuple(wall))
    walls.add(length, width, 0.0, width, wall_height, tuple(wall))
    walls.add(length, 0.0, length, width, wall_height, tuple(wall * 0.92))
    walls.add(0.0, width, 0.0, 0.0, wall_height, tuple(wall * 0.92))
    for y, inward in ((0.0, 0.01), (width, -0.01)):
        position = rng.uniform(0.0, plain_high)
        while position < length:
            position += rng.uniform(plain_low, plain_high)
            choice = rng.uniform()
            if choice < door_probability:
                size, bottom, top = 0.9, 0.0, 2.1
                colour = _hsv(0.08, rng.uniform(0.4, 0.6), rng.uniform(0.35, 0.6))
                texture = 1
            elif choice < door_probability + poster_probability:
                size, bottom = rng.uniform(0.5, 1.0), rng.uniform(1.0, 1.4)
                top = bottom + rng.uniform(0.5, 0.9)
                colour = _hsv(rng.uniform(), rng.uniform(0.3, 0.9), rng.uniform(0.6, 1.0))
                texture = 2 + int(rng.integers(num_posters))
            else:
                continue
            if position + size > length - 0.2:
                break
            # Segments run so that u grows with x on both walls.
            walls.add(
                position, y + inward, position + size, y + inward, top,
                feature_colour(colour), texture, (size, top - bottom), bottom=bottom,
            )  # fmt: skip
            position += size
    world = walls.world(
        textures,
        ground_colour=(0.50, 0.48, 0.45),
        ground_texture_id=len(textures) - 1,
        ground_texture_size=0.6,
        sky_horizon=(0.88, 0.88, 0.86),
        sky_zenith=(0.95, 0.95, 0.94),
        camera_height=camera_height,
        haze=0.0,
        sun_direction=(0.0, 1.0),
        ambient=0.85,
    )
    return _scene(world, [[0.0, 0.0, length, width]], np.zeros((0, 4)))
