"""jaxloc.maps: occupancy grids, ROS map files, distance fields and ray casting.

References: scipy / OpenCV exact distance transforms, an exact NumPy ray-box
intersection over every occupied cell, map_server's thresholding rules written
out by hand, analytic ranges and gradients against a straight wall, central
finite differences, and plain NumPy cell look-ups.
"""

from __future__ import annotations

import math
import os

import cv2
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.ndimage as ndi

from jaxloc import maps
from jaxloc.geometry import compose
from jaxloc.maps import OccupancyGrid

RES = 0.1
ORIGIN = (-1.3, 0.7, 0.4)  # nonzero yaw everywhere: the frames must be right
MAX_RANGE = 6.0
BEAMS = np.linspace(-np.pi, np.pi, 32, endpoint=False).astype(np.float32)


# ---------------------------------------------------------------------- helpers


def random_occupancy(rng, shape, density=0.08, unknown=0.05):
    draws = rng.random(shape)
    data = np.zeros(shape, np.int8)
    data[draws < density] = 100
    data[(draws >= density) & (draws < density + unknown)] = -1
    return data


def to_grid_frame(origin, points, resolution=RES):
    """NumPy float64 reference of world -> continuous (col, row) cell coordinates."""
    x0, y0, yaw = (float(v) for v in np.asarray(origin, np.float64))
    c, s = math.cos(yaw), math.sin(yaw)
    dx, dy = points[..., 0] - x0, points[..., 1] - y0
    return np.stack([c * dx + s * dy, -s * dx + c * dy], axis=-1) / resolution


def reference_ranges(data, origin, poses, beams, max_range, resolution=RES):
    """Exact ranges by ray / closed-box intersection with every occupied cell (float64)."""
    poses = np.asarray(poses, np.float64)
    x0, y0, yaw = (float(v) for v in np.asarray(origin, np.float64))
    c, s = math.cos(yaw), math.sin(yaw)
    dx, dy = poses[:, 0] - x0, poses[:, 1] - y0
    start = np.stack([c * dx + s * dy, -s * dx + c * dy], axis=-1) / resolution  # [N, 2]
    angles = poses[:, 2:3] + np.asarray(beams, np.float64)[None, :] - yaw  # [N, B]
    direction = np.stack([np.cos(angles), np.sin(angles)], axis=-1)  # [N, B, 2]
    rows, cols = np.nonzero(np.asarray(data) == 100)
    low = np.stack([cols, rows], axis=-1).astype(np.float64)  # [M, 2]
    origin_rays = np.broadcast_to(start[:, None, :], direction.shape).reshape(-1, 1, 2)
    direction = direction.reshape(-1, 1, 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        inverse = 1.0 / direction
        t1 = (low[None] - origin_rays) * inverse
        t2 = (low[None] + 1.0 - origin_rays) * inverse
        # Axis-parallel rays: inside the slab -> (-inf, inf), outside -> empty.
        parallel = direction == 0.0
        inside = (origin_rays >= low[None]) & (origin_rays <= low[None] + 1.0)
        t_low = np.where(parallel, np.where(inside, -np.inf, np.inf), np.minimum(t1, t2))
        t_high = np.where(parallel, np.where(inside, np.inf, -np.inf), np.maximum(t1, t2))
    enter = np.maximum(t_low.max(axis=-1), 0.0)
    leave = t_high.min(axis=-1)
    enter = np.where(enter <= leave, enter, np.inf).min(axis=-1, initial=np.inf)
    ranges = np.minimum(enter * resolution, max_range)
    return ranges.reshape(poses.shape[0], -1)


def write_map(folder, name, pixels, meta, fmt="P5", comment=True):
    """Write ``name.pgm`` (pixels in file order, row 0 = top) and ``name.yaml``."""
    height, width = pixels.shape
    path = os.path.join(folder, f"{name}.pgm")
    note = "# written by the test\n" if comment else ""
    if fmt == "P5":
        payload = f"P5\n{note}{width} {height}\n255\n".encode() + pixels.astype(np.uint8).tobytes()
    else:
        lines = "\n".join(" ".join(str(int(v)) for v in row) for row in pixels)
        payload = f"P2\n{note}{width} {height}\n# a comment\n255\n{lines}\n".encode()
    with open(path, "wb") as stream:
        stream.write(payload)
    fields = {"image": f"{name}.pgm", **meta}
    text = "".join(f"{key}: {value}\n" for key, value in fields.items())
    yaml_path = os.path.join(folder, f"{name}.yaml")
    with open(yaml_path, "w") as stream:
        stream.write(text)
    return yaml_path


STANDARD = {
    "resolution": 0.5,
    "origin": "[1.0, 2.0, 0.0]",
    "negate": 0,
    "occupied_thresh": 0.65,
    "free_thresh": 0.196,
}


def counting_jit(fn):
    """``jax.jit(fn)`` and a list that grows by one each time ``fn`` is traced."""
    traces = []

    def traced(*args):
        traces.append(None)
        return fn(*args)

    return jax.jit(traced), traces


def assert_trees_close(a, b, **tolerance):
    leaves_a, tree_a = jax.tree.flatten(a)
    leaves_b, tree_b = jax.tree.flatten(b)
    assert tree_a == tree_b
    for x, y in zip(leaves_a, leaves_b, strict=True):
        if jnp.issubdtype(jnp.asarray(x).dtype, jax.dtypes.prng_key):
            x, y = jax.random.key_data(x), jax.random.key_data(y)
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), **tolerance)


# ---------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def world():
    """A random 40 x 52 map with unknown cells, poses (in free, occupied, unknown cells
    and outside the map) and the exact reference ranges."""
    rng = np.random.default_rng(7)
    data = random_occupancy(rng, (40, 52))
    grid = OccupancyGrid.create(data, RES, ORIGIN)
    inside = np.asarray(maps.sample_free_poses(jax.random.key(1), grid, 56))
    cells = np.array([[10.5, 20.5], [51.9, 0.1], [-3.0, 20.0], [60.0, -5.0]])  # (col, row)
    occupied_cell = np.argwhere(data == 100)[0][::-1] + 0.5
    unknown_cell = np.argwhere(data == -1)[0][::-1] + 0.5
    cells = np.concatenate([cells, [occupied_cell, unknown_cell, [-1e-3, 5.0], [52.0, 39.0]]])
    extra = np.asarray(maps.grid_to_world(grid, jnp.asarray(cells, jnp.float32)))
    headings = rng.uniform(-np.pi, np.pi, (len(extra), 1))
    poses = np.concatenate([inside, np.concatenate([extra, headings], 1)]).astype(np.float32)
    expected = reference_ranges(data, ORIGIN, poses, BEAMS, MAX_RANGE)
    return {"data": data, "grid": grid, "poses": poses, "expected": expected}


@pytest.fixture(scope="module")
def raycast_jit():
    return jax.jit(lambda grid, poses: maps.raycast(grid, poses, BEAMS, MAX_RANGE))


@pytest.fixture(scope="module")
def intel(data_dir):
    return OccupancyGrid.from_ros_yaml(os.path.join(data_dir, "carmen", "maps", "intel.yaml"))


# ---------------------------------------------------------------------- distance field


@pytest.mark.parametrize(
    "shape, density, max_distance",
    [
        ((37, 53), 0.02, 1.2),  # cap active
        ((37, 53), 0.002, math.inf),  # no cap: exact everywhere
        ((64, 9), 0.2, 0.35),
        ((5, 70), 0.0, 2.0),  # no occupied cell: all at the cap
        ((11, 12), 1.0, 2.0),  # all occupied: all zero
        ((1, 1), 0.0, math.inf),
    ],
)
def test_distance_field_matches_scipy(shape, density, max_distance):
    rng = np.random.default_rng(shape[0] * shape[1])
    occupied = rng.random(shape) < density
    got = np.asarray(maps.distance_field(jnp.asarray(occupied), RES, max_distance))
    if occupied.any():
        expected = np.minimum(ndi.distance_transform_edt(~occupied) * RES, max_distance)
    else:
        expected = np.full(shape, max_distance)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-4 * RES)
    assert got.dtype == np.float32


def test_distance_field_on_intel_matches_scipy_and_opencv(intel):
    occupied = np.asarray(intel.occupied)
    got = np.asarray(intel.distance)
    scipy_edt = ndi.distance_transform_edt(~occupied) * intel.resolution
    opencv_edt = cv2.distanceTransform(
        (~occupied).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE
    ).astype(np.float64)
    opencv_edt *= intel.resolution
    cap = intel.max_distance
    np.testing.assert_allclose(got, np.minimum(scipy_edt, cap), atol=1e-4 * intel.resolution)
    np.testing.assert_allclose(got, np.minimum(opencv_edt, cap), atol=1e-4 * intel.resolution)
    assert 0.0 < got.mean() < cap and np.all(got[occupied] == 0)


# ---------------------------------------------------------------------- construction


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"data": np.zeros((3, 4, 2), np.int8)}, "2-D"),
        ({"data": np.zeros((0, 4), np.int8)}, "empty"),
        ({"data": np.full((3, 4), 101)}, r"-1 \(unknown\) or 0\.\.100"),
        ({"data": np.full((3, 4), -2)}, "got values in"),
        ({"data": np.full((3, 4), 0.5)}, "from_probabilities"),
        ({"data": np.zeros((3, 4), bool)}, "dtype bool"),
        ({"resolution": 0.0}, "resolution must be a positive number"),
        ({"resolution": float("nan")}, "resolution"),
        ({"resolution": "fine"}, "resolution must be a number"),
        ({"origin": (0.0, 0.0)}, r"origin must be 3 finite numbers"),
        ({"origin": (0.0, np.inf, 0.0)}, "origin"),
        ({"max_distance": -1.0}, "max_distance"),
    ],
)
def test_create_rejects_bad_input(kwargs, message):
    arguments = {"data": np.zeros((3, 4), np.int8), "resolution": 0.1, "origin": (0, 0, 0)}
    arguments.update(kwargs)
    with pytest.raises(ValueError, match=message):
        OccupancyGrid.create(**arguments)


def test_create_fields_and_classification():
    data = np.array([[100, 0, -1], [0, 37, 0]], np.int8)
    grid = OccupancyGrid.create(data, 0.5, (1.0, 2.0, 0.0), max_distance=3.0)
    assert grid.shape == (2, 3) and grid.resolution == 0.5 and grid.max_distance == 3.0
    assert grid.data.dtype == jnp.int8 and grid.distance.dtype == jnp.float32
    # AMCL semantics: only 100 is occupied and only 0 is free; -1 and 37 are unknown.
    np.testing.assert_array_equal(grid.occupied, data == 100)
    np.testing.assert_array_equal(grid.free, data == 0)
    np.testing.assert_array_equal(grid.unknown, (data == -1) | (data == 37))
    np.testing.assert_array_equal(grid.free_cumsum, np.cumsum((data == 0).ravel()))
    np.testing.assert_allclose(grid.distance, [[0, 0.5, 1.0], [0.5, 0.5 * 2**0.5, 5**0.5 / 2]])
    np.testing.assert_allclose(grid.extent, [1.0, 2.5, 2.0, 3.0])


def test_create_rejects_traced_resolution():
    with pytest.raises(ValueError, match="resolution must be a static Python float"):
        jax.jit(lambda r: OccupancyGrid.create(np.zeros((2, 2), np.int8), r).distance)(0.1)


def test_from_probabilities_thresholds():
    probabilities = np.array([[0.0, 0.195, 0.196, 0.5], [0.65, 0.651, 1.0, np.nan]])
    grid = OccupancyGrid.from_probabilities(probabilities, 0.1)
    np.testing.assert_array_equal(grid.data, [[0, 0, -1, -1], [-1, 100, 100, -1]])
    strict = OccupancyGrid.from_probabilities(
        probabilities, 0.1, occupied_thresh=0.9, free_thresh=0.6
    )
    np.testing.assert_array_equal(strict.data, [[0, 0, 0, 0], [-1, -1, 100, -1]])
    with pytest.raises(ValueError, match=r"probabilities must lie in \[0, 1\]"):
        OccupancyGrid.from_probabilities(probabilities + 0.5, 0.1)
    with pytest.raises(ValueError, match="free_thresh"):
        OccupancyGrid.from_probabilities(probabilities, 0.1, occupied_thresh=0.2, free_thresh=0.3)


# ---------------------------------------------------------------------- ROS map files


# A 3 x 4 picture (row 0 = top of the file = largest y) covering the interesting values.
PIXELS = np.array([[0, 254, 205, 100], [255, 50, 166, 30], [128, 200, 10, 250]], np.uint8)


def map_server_reference(pixels, negate, occupied_thresh, free_thresh):
    """map_server's trinary rule, pixel by pixel, flipped to row 0 = lowest y."""
    out = np.zeros(pixels.shape, np.int8)
    for (i, j), v in np.ndenumerate(pixels):
        v = 255 - int(v) if negate else int(v)
        p = (255 - v) / 255.0
        out[i, j] = 100 if p > occupied_thresh else (0 if p < free_thresh else -1)
    return out[::-1]


@pytest.mark.parametrize("fmt", ["P5", "P2"])
@pytest.mark.parametrize(
    "negate, occupied_thresh, free_thresh", [(0, 0.65, 0.196), (1, 0.65, 0.196), (0, 0.5, 0.3)]
)
def test_ros_yaml_trinary(tmp_path, fmt, negate, occupied_thresh, free_thresh):
    meta = dict(STANDARD, negate=negate, occupied_thresh=occupied_thresh, free_thresh=free_thresh)
    path = write_map(tmp_path, "tiny", PIXELS, meta, fmt=fmt)
    grid = OccupancyGrid.from_ros_yaml(path)
    expected = map_server_reference(PIXELS, negate, occupied_thresh, free_thresh)
    np.testing.assert_array_equal(grid.data, expected)
    assert grid.resolution == 0.5
    np.testing.assert_allclose(grid.origin, [1.0, 2.0, 0.0])
    # Spot checks by hand: the file's top-left pixel (0 = black) is the highest row.
    assert grid.data[2, 0] == (0 if negate else 100)  # pixel 0
    assert grid.data[0, 3] == (100 if negate else 0)  # pixel 250, bottom-right


def test_ros_yaml_scale_and_raw_modes(tmp_path):
    scale = OccupancyGrid.from_ros_yaml(
        write_map(tmp_path, "s", PIXELS, dict(STANDARD, mode="scale"))
    )
    # Between the thresholds: 1 + floor(98 (p - free) / (occ - free)); 205 -> p = 50/255.
    p = (255 - 166) / 255.0
    assert scale.data[1, 2] == 1 + math.floor(98 * (p - 0.196) / (0.65 - 0.196))
    assert scale.data[2, 0] == 100 and scale.data[2, 1] == 0
    assert scale.data[2, 2] == 1 + math.floor(98 * (50 / 255 - 0.196) / (0.65 - 0.196))
    raw = OccupancyGrid.from_ros_yaml(write_map(tmp_path, "r", PIXELS, dict(STANDARD, mode="raw")))
    expected = np.where(PIXELS <= 100, PIXELS, -1).astype(np.int8)[::-1]
    np.testing.assert_array_equal(raw.data, expected)
    raw_negated = OccupancyGrid.from_ros_yaml(
        write_map(tmp_path, "rn", PIXELS, dict(STANDARD, mode="raw", negate=1))
    )
    negated = 255 - PIXELS.astype(int)
    np.testing.assert_array_equal(raw_negated.data, np.where(negated <= 100, negated, -1)[::-1])


def test_ros_yaml_origin_yaw_and_world_grid_conversion(tmp_path):
    pixels = np.full((4, 6), 254, np.uint8)
    pixels[0, 5] = 0  # top-right of the picture = row 3, col 5 of the grid
    meta = dict(STANDARD, origin=f"[1.0, 2.0, {math.pi / 2}]")
    grid = OccupancyGrid.from_ros_yaml(write_map(tmp_path, "yaw", pixels, meta))
    assert grid.data[3, 5] == 100 and int(np.sum(grid.occupied)) == 1
    # The grid's x axis points along world +y: cell (row i, col j) centre is at
    # world (1 - (i + 0.5) * 0.5, 2 + (j + 0.5) * 0.5).
    centre = np.array([1.0 - 3.5 * 0.5, 2.0 + 5.5 * 0.5])
    np.testing.assert_allclose(maps.world_to_grid(grid, centre), [5.5, 3.5], atol=1e-5)
    np.testing.assert_allclose(maps.grid_to_world(grid, jnp.array([5.5, 3.5])), centre, atol=1e-5)
    row, col, inside = maps.cell_indices(grid, centre)
    assert (int(row), int(col), bool(inside)) == (3, 5, True)
    assert not maps.is_free(grid, centre) and maps.is_free(grid, centre + np.array([0.5, 0.0]))
    assert float(maps.lookup_distance(grid, centre)) == 0.0
    np.testing.assert_allclose(grid.extent, [1.0 - 2.0, 1.0, 2.0, 2.0 + 3.0], atol=1e-5)


def test_ros_yaml_round_trip(tmp_path):
    rng = np.random.default_rng(3)
    grid = OccupancyGrid.create(random_occupancy(rng, (9, 13), 0.2, 0.2), 0.25, (-3.5, 1.25, 0.3))
    path = os.path.join(tmp_path, "saved.yaml")
    grid.to_ros_yaml(path)
    assert sorted(os.listdir(tmp_path)) == ["saved.pgm", "saved.yaml"]  # no temporaries left
    pixels = cv2.imread(os.path.join(tmp_path, "saved.pgm"), cv2.IMREAD_UNCHANGED)
    expected = np.select([grid.data == 100, grid.data == 0], [0, 254], 205)[::-1]
    np.testing.assert_array_equal(pixels, expected)
    again = OccupancyGrid.from_ros_yaml(path)
    np.testing.assert_array_equal(again.data, grid.data)
    np.testing.assert_array_equal(again.origin, grid.origin)
    assert again.resolution == grid.resolution
    np.testing.assert_array_equal(again.distance, grid.distance)
    grid.to_ros_yaml(path)  # overwriting is fine too
    np.testing.assert_array_equal(OccupancyGrid.from_ros_yaml(path).data, grid.data)


def test_intel_map(intel, data_dir, tmp_path):
    assert intel.shape == (761, 814)  # PGM header: width 814, height 761
    assert intel.resolution == 0.05
    np.testing.assert_allclose(intel.origin, [-20.9, -24.25, 0.0])
    pixels = cv2.imread(os.path.join(data_dir, "carmen", "maps", "intel.pgm"), cv2.IMREAD_UNCHANGED)
    assert set(np.unique(pixels)) <= {0, 205, 254}
    expected = np.select([pixels == 0, pixels == 254], [100, 0], -1)[::-1]
    np.testing.assert_array_equal(intel.data, expected)
    # Uniform sampling on a large map: every sample in a free cell (float64 check).
    poses = np.asarray(maps.sample_free_poses(jax.random.key(0), intel, 20_000))
    cells = np.floor(to_grid_frame(intel.origin, poses[:, :2].astype(np.float64), 0.05))
    assert np.all(expected[cells[:, 1].astype(int), cells[:, 0].astype(int)] == 0)
    intel.to_ros_yaml(os.path.join(tmp_path, "intel.yaml"))
    again = OccupancyGrid.from_ros_yaml(os.path.join(tmp_path, "intel.yaml"))
    np.testing.assert_array_equal(again.data, intel.data)
    np.testing.assert_array_equal(again.origin, intel.origin)


def _yaml_case(tmp_path, name, meta=None, pixels=PIXELS, drop=None, image_bytes=None):
    fields = dict(STANDARD, **(meta or {}))
    if drop:
        del fields[drop]
    path = write_map(tmp_path, name, pixels, fields)
    if image_bytes is not None:
        with open(os.path.join(tmp_path, f"{name}.pgm"), "wb") as stream:
            stream.write(image_bytes)
    return path


@pytest.mark.parametrize(
    "case, message",
    [
        ("missing_yaml", "YAML not found"),
        ("missing_image", "'image' file not found"),
        ("drop_resolution", "missing the key 'resolution'"),
        ("drop_origin", "missing the key 'origin'"),
        ("drop_negate", "missing the key 'negate'"),
        ("drop_free_thresh", "missing the key 'free_thresh'"),
        ("bad_resolution", "'resolution' must be a number"),
        ("negative_resolution", "'resolution' must be positive"),
        ("short_origin", r"'origin' must be \[x, y, yaw\]"),
        ("text_origin", "'origin' must be a number"),
        ("bad_negate", "'negate' must be 0 or 1"),
        ("bad_mode", "'mode' must be one of"),
        ("swapped_thresholds", "free_thresh"),
        ("bad_magic", "magic number must be P2 or P5"),
        ("truncated_pixels", "expected 12 bytes"),
        ("not_a_mapping", "must be a mapping"),
    ],
)
def test_ros_yaml_errors_name_file_and_key(tmp_path, case, message):
    if case == "missing_yaml":
        path = os.path.join(tmp_path, "nothing.yaml")
    elif case == "missing_image":
        path = _yaml_case(tmp_path, case)
        os.remove(os.path.join(tmp_path, f"{case}.pgm"))
    elif case.startswith("drop_"):
        path = _yaml_case(tmp_path, case, drop=case[5:])
    elif case == "not_a_mapping":
        path = os.path.join(tmp_path, "list.yaml")
        with open(path, "w") as stream:
            stream.write("- 1\n- 2\n")
    else:
        meta = {
            "bad_resolution": {"resolution": "fine"},
            "negative_resolution": {"resolution": -0.05},
            "short_origin": {"origin": "[1.0, 2.0]"},
            "text_origin": {"origin": "[1.0, two, 0.0]"},
            "bad_negate": {"negate": 2},
            "bad_mode": {"mode": "fancy"},
            "swapped_thresholds": {"occupied_thresh": 0.1, "free_thresh": 0.9},
        }.get(case)
        image = {
            "bad_magic": b"P6\n4 3\n255\n" + bytes(36),
            "truncated_pixels": b"P5\n4 3\n255\n" + bytes(5),
        }.get(case)
        path = _yaml_case(tmp_path, case, meta=meta, image_bytes=image)
    with pytest.raises(ValueError, match=message) as error:
        OccupancyGrid.from_ros_yaml(path)
    assert os.path.basename(path) in str(error.value)


# ---------------------------------------------------------------------- lookups


def test_world_grid_conversion_matches_numpy(world):
    grid, rng = world["grid"], np.random.default_rng(21)
    points = rng.uniform(-5, 8, (3, 7, 2)).astype(np.float32)
    cells = np.asarray(maps.world_to_grid(grid, points))
    np.testing.assert_allclose(cells, to_grid_frame(ORIGIN, points.astype(np.float64)), atol=1e-4)
    np.testing.assert_allclose(maps.grid_to_world(grid, cells), points, atol=1e-5)
    # Cell centres (j + 0.5, i + 0.5) are those of compose(origin, (x, y)) in metres.
    centre = np.asarray(compose(jnp.asarray(ORIGIN), jnp.array([2.5 * RES, 7.5 * RES, 0.0])))
    np.testing.assert_allclose(
        maps.grid_to_world(grid, jnp.array([2.5, 7.5])), centre[:2], atol=1e-6
    )


def test_lookups_match_numpy(world):
    grid, data, rng = world["grid"], world["data"], np.random.default_rng(22)
    points = np.asarray(
        maps.grid_to_world(grid, jnp.asarray(rng.uniform(-4, 56, (500, 2)), jnp.float32))
    )
    cells = np.floor(to_grid_frame(ORIGIN, points.astype(np.float64))).astype(int)
    height, width = data.shape
    inside = (
        (cells[:, 0] >= 0) & (cells[:, 0] < width) & (cells[:, 1] >= 0) & (cells[:, 1] < height)
    )
    # Points within float32 rounding of a cell boundary may fall either way: skip them.
    fraction = to_grid_frame(ORIGIN, points.astype(np.float64)) % 1.0
    clear = np.all((fraction > 1e-3) & (fraction < 1 - 1e-3), axis=-1)
    row, col = np.clip(cells[:, 1], 0, height - 1), np.clip(cells[:, 0], 0, width - 1)
    distance = np.asarray(grid.distance)
    expected_distance = np.where(inside, distance[row, col], grid.max_distance)
    got = np.asarray(maps.lookup_distance(grid, points))
    np.testing.assert_array_equal(got[clear], expected_distance[clear])
    expected_free = inside & (data[row, col] == 0)
    np.testing.assert_array_equal(
        np.asarray(maps.is_free(grid, points))[clear], expected_free[clear]
    )
    got_row, got_col, got_inside = maps.cell_indices(grid, points)
    np.testing.assert_array_equal(np.asarray(got_inside)[clear], inside[clear])
    np.testing.assert_array_equal(np.asarray(got_row)[clear], row[clear])
    np.testing.assert_array_equal(np.asarray(got_col)[clear], col[clear])
    assert 50 < inside.sum() < 490 and clear.mean() > 0.98
    with pytest.raises(ValueError, match="interpolation must be 'nearest' or 'bilinear'"):
        maps.lookup_distance(grid, points, interpolation="cubic")


def test_bilinear_lookup_values_and_gradients(world):
    grid = world["grid"]
    distance = np.asarray(grid.distance, np.float64)
    height, width = distance.shape
    # At cell centres it equals the field; between two centres it is their mean.
    centres = maps.grid_to_world(grid, jnp.array([[3.5, 4.5], [20.5, 11.5], [51.5, 39.5]]))
    np.testing.assert_allclose(
        maps.lookup_distance(grid, centres, "bilinear"),
        distance[[4, 11, 39], [3, 20, 51]],
        atol=5e-5,  # float32 world coordinates
    )
    middle = maps.grid_to_world(grid, jnp.array([[4.0, 4.5], [3.5, 5.0]]))
    np.testing.assert_allclose(
        maps.lookup_distance(grid, middle, "bilinear"),
        [(distance[4, 3] + distance[4, 4]) / 2, (distance[4, 3] + distance[5, 3]) / 2],
        atol=1e-5,
    )
    # From half a cell outside the grid on it is max_distance; in between it is continuous.
    outside = maps.grid_to_world(grid, jnp.array([[-0.5, 10.5], [width + 3, 5.0], [7.0, -9.0]]))
    np.testing.assert_allclose(maps.lookup_distance(grid, outside, "bilinear"), grid.max_distance)
    edge = maps.grid_to_world(grid, jnp.array([0.0, 10.5]))
    np.testing.assert_allclose(
        maps.lookup_distance(grid, edge, "bilinear"),
        (distance[10, 0] + grid.max_distance) / 2,
        atol=1e-5,
    )
    # Gradients: finite everywhere, and equal to central differences inside cells.
    rng = np.random.default_rng(23)
    cells = rng.uniform(-2, [width + 2, height + 2], (64, 2))
    # Away from the knots (cell centres), where the gradient jumps.
    fraction = (cells - 0.5) % 1.0
    cells = cells[np.all(np.minimum(fraction, 1.0 - fraction) > 0.05, axis=-1)]
    with jax.enable_x64(True):
        points = maps.grid_to_world(grid, jnp.asarray(cells, jnp.float64))
        field = lambda p: maps.lookup_distance(grid, p, "bilinear")
        gradient = jax.vmap(jax.grad(field))(points)
        step = 1e-3 * RES
        numeric = jnp.stack(
            [
                (field(points + step * e) - field(points - step * e)) / (2 * step)
                for e in jnp.eye(2)[:, None]
            ],
            axis=-1,
        )
    assert np.all(np.isfinite(gradient))
    np.testing.assert_allclose(gradient, numeric, atol=1e-6)


def test_sample_free_poses_are_uniform_over_free_cells():
    rng = np.random.default_rng(5)
    data = random_occupancy(rng, (5, 8), density=0.3, unknown=0.2)
    grid = OccupancyGrid.create(data, 0.2, (0.5, -1.0, -0.7))
    num = 24_000
    poses = np.asarray(maps.sample_free_poses(jax.random.key(0), grid, num))
    assert poses.shape == (num, 3) and poses.dtype == np.float32
    cells = to_grid_frame(grid.origin, poses[:, :2].astype(np.float64), 0.2)
    index = np.floor(cells).astype(int)
    fraction = cells - index
    assert np.all(data[index[:, 1], index[:, 0]] == 0)  # every sample in a free cell
    counts = np.bincount(index[:, 1] * 8 + index[:, 0], minlength=40)[(data == 0).ravel()]
    expected = num / np.sum(data == 0)
    chi_square = np.sum((counts - expected) ** 2 / expected)
    dof = counts.size - 1
    assert chi_square < dof + 5 * math.sqrt(2 * dof)  # ~5 sigma
    assert np.all(counts > 0)
    # Positions uniform inside the cells, headings uniform in [-pi, pi).
    np.testing.assert_allclose(fraction.mean(axis=0), 0.5, atol=0.01)
    np.testing.assert_allclose(fraction.var(axis=0), 1 / 12, atol=0.005)
    assert np.all(poses[:, 2] >= -np.pi) and np.all(poses[:, 2] < np.pi)
    np.testing.assert_allclose(np.mean(np.cos(poses[:, 2])), 0.0, atol=0.03)
    # Same key, same result; different key, different result; no free cell: NaN.
    again = maps.sample_free_poses(jax.random.key(0), grid, num)
    np.testing.assert_array_equal(again, poses)
    assert not np.allclose(maps.sample_free_poses(jax.random.key(1), grid, num), poses)
    blocked = OccupancyGrid.create(np.full((5, 8), 100, np.int8), 0.2)
    assert np.all(np.isnan(maps.sample_free_poses(jax.random.key(0), blocked, num)))


# ---------------------------------------------------------------------- ray casting


def test_raycast_matches_exact_reference(world, raycast_jit):
    got = np.asarray(raycast_jit(world["grid"], jnp.asarray(world["poses"])))
    expected = world["expected"]
    error = np.abs(got - expected)
    assert got.shape == expected.shape and got.dtype == np.float32
    assert np.all(error <= RES * math.sqrt(2)), error.max()
    assert np.mean(error < 1e-3) > 0.995  # exact (to float32) but for corner grazes
    # The set covers hits and misses, including rays from outside that enter the map.
    assert 0.2 < np.mean(expected < MAX_RANGE) < 0.98
    from_outside = expected[-6]  # the pose at cell (-3, 20)
    assert np.any(from_outside < MAX_RANGE) and np.any(from_outside == MAX_RANGE)
    np.testing.assert_array_equal(got[-4], 0.0)  # from inside an occupied cell
    # Under 1024 rays the ray caster takes its plain (non-compacting) loop: same ranges.
    few = np.asarray(maps.raycast(world["grid"], world["poses"][-16:], BEAMS, MAX_RANGE))
    np.testing.assert_array_equal(few, got[-16:])


def test_raycast_special_cases():
    data = np.zeros((10, 20), np.int8)
    data[:, 15] = 100
    data[:, 8] = -1  # unknown cells do not stop a ray
    grid = OccupancyGrid.create(data, 0.5)
    beams = jnp.array([0.0, np.pi / 2, np.pi, -np.pi / 2])
    poses = jnp.array(
        [
            [2.0, 2.0, 0.0],  # exactly on a cell corner, axis-aligned beams
            [-3.0, 2.25, 0.0],  # outside the map, pointing into it
            [-3.0, 2.25, np.pi],  # outside, pointing away (but for beam pi)
            [7.6, 4.9, 0.0],  # inside the wall
        ]
    )
    ranges = np.asarray(maps.raycast(grid, poses, beams, 20.0))
    np.testing.assert_allclose(ranges[0], [5.5, 20.0, 20.0, 20.0], atol=1e-5)  # left map = no hit
    np.testing.assert_allclose(ranges[1, 0], 10.5, atol=1e-5)
    np.testing.assert_allclose(ranges[2], [20.0, 20.0, 10.5, 20.0], atol=1e-5)  # beam pi: back in
    np.testing.assert_allclose(ranges[3], 0.0)
    with pytest.raises(ValueError, match="max_range must be a positive finite number"):
        maps.raycast(grid, poses, beams, 0.0)
    with pytest.raises(ValueError, match="max_range must be a static Python float"):
        jax.jit(lambda r: maps.raycast(grid, poses, beams, r))(5.0)


@pytest.fixture(scope="module")
def wall_range_and_gradient():
    """Jitted (float64) ranges and gradient of one beam, compiled once for all cases."""

    def ranges(grid, poses):
        return maps.raycast_differentiable(grid, poses, jnp.zeros(1, poses.dtype), 20.0)[:, 0]

    def gradient(grid, pose):
        return jax.grad(lambda p: ranges(grid, p[None])[0])(pose)

    return jax.jit(ranges), jax.jit(gradient)


@pytest.mark.parametrize("yaw", [0.0, 0.4])
@pytest.mark.parametrize("heading", [0.0, 0.3, -0.9])
def test_raycast_differentiable_wall_range_and_gradient(wall_range_and_gradient, yaw, heading):
    """A wall at grid x = 5 m: range (5 - x) / cos(theta), with analytic gradient."""
    ranges, gradient_of = wall_range_and_gradient
    data = np.zeros((80, 80), np.int8)
    data[:, 50] = 100
    origin = jnp.array([1.5, -2.0, yaw])
    grid = OccupancyGrid.create(data, 0.1, origin)
    local = np.array([2.0, 4.0, heading])
    step = 1e-5
    with jax.enable_x64(True):
        pose = compose(jnp.asarray(origin, jnp.float64), jnp.asarray(local, jnp.float64))
        shifts = np.concatenate([np.zeros((1, 3)), step * np.eye(3), -step * np.eye(3)])
        values = np.asarray(ranges(grid, pose[None] + jnp.asarray(shifts)))
        gradient = np.asarray(gradient_of(grid, pose))
    numeric = (values[1:4] - values[4:7]) / (2 * step)
    cos, sin = math.cos(heading), math.sin(heading)
    np.testing.assert_allclose(values[0], 3.0 / cos, rtol=1e-4)
    # d r / d (local x, y) = (-1 / cos, 0), rotated into the world by the grid's yaw.
    d_local = np.array([-1.0 / cos, 0.0])
    rotation = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
    analytic = np.concatenate([rotation @ d_local, [3.0 * sin / cos**2]])
    np.testing.assert_allclose(gradient, analytic, rtol=0.02, atol=1e-3)
    np.testing.assert_allclose(gradient, numeric, rtol=0.02, atol=1e-3)


@pytest.fixture(scope="module")
def smooth_jit():
    return jax.jit(lambda grid, poses: maps.raycast_differentiable(grid, poses, BEAMS, MAX_RANGE))


def test_raycast_differentiable_agrees_with_exact_and_has_finite_gradients(world, smooth_jit):
    grid, poses = world["grid"], jnp.asarray(world["poses"])
    got = np.asarray(smooth_jit(grid, poses))
    error = np.abs(got - world["expected"])
    # Exact on cell faces, but an isolated cell is a disc of diameter one cell to the
    # smooth caster, so on this map of scattered cells many rays graze past corners.
    assert np.mean(error < 1e-3) > 0.25 and np.mean(error <= RES) > 0.7
    gradient = jax.jit(jax.grad(lambda p: jnp.sum(smooth_jit(grid, p))))(poses)
    assert np.all(np.isfinite(gradient)) and np.any(gradient != 0)
    with pytest.raises(ValueError, match="num_iterations"):
        maps.raycast_differentiable(grid, poses, BEAMS, MAX_RANGE, num_iterations=0)


def test_raycast_differentiable_agrees_with_exact_in_rooms(world, raycast_jit, smooth_jit):
    """Walls, as in buildings (shapes of the random world, so nothing recompiles)."""
    data = np.zeros((40, 52), np.int8)
    data[[0, -1], :] = 100  # outer walls
    data[:, [0, -1]] = 100
    data[:, 20] = 100  # three rooms ...
    data[25, 20:] = 100
    data[10:14, 20] = 0  # ... with doors
    data[25, 33:37] = 0
    data[5:9, 5:8] = 100  # and furniture
    data[30:33, 40:44] = 100
    grid = OccupancyGrid.create(data, RES, ORIGIN)
    poses = maps.sample_free_poses(jax.random.key(3), grid, len(world["poses"]))
    exact = np.asarray(raycast_jit(grid, poses))
    expected = reference_ranges(data, ORIGIN, poses, BEAMS, MAX_RANGE)
    np.testing.assert_allclose(exact, expected, atol=1e-4)
    error = np.abs(np.asarray(smooth_jit(grid, poses)) - exact)
    assert np.median(error) < 1e-3  # wall faces are exact
    assert np.mean(error <= RES) > 0.9


# ---------------------------------------------------------------------- jit / vmap / retracing


def _cases(grid):
    """(function of (grid, x), a maker of x from a seed) for every public function."""
    shape = grid.shape

    def points(seed, n=6):
        cells = np.random.default_rng(seed).uniform(-2, shape[1] + 2, (n, 2))
        return maps.grid_to_world(grid, jnp.asarray(cells, jnp.float32))

    def poses(seed):
        return maps.sample_free_poses(jax.random.key(seed), grid, 5)

    def data(seed):
        return jnp.asarray(random_occupancy(np.random.default_rng(seed), shape))

    def probabilities(seed):
        return jnp.asarray(np.random.default_rng(seed).random(shape), jnp.float32)

    beams = jnp.asarray(BEAMS[:6])
    return {
        "world_to_grid": (maps.world_to_grid, points),
        "grid_to_world": (maps.grid_to_world, points),
        "cell_indices": (maps.cell_indices, points),
        "is_free": (maps.is_free, points),
        "lookup_distance[nearest]": (lambda g, p: maps.lookup_distance(g, p, "nearest"), points),
        "lookup_distance[bilinear]": (lambda g, p: maps.lookup_distance(g, p, "bilinear"), points),
        "sample_free_poses": (lambda g, k: maps.sample_free_poses(k, g, 7), jax.random.key),
        "raycast": (lambda g, p: maps.raycast(g, p, beams, MAX_RANGE), poses),
        "raycast_differentiable": (
            lambda g, p: maps.raycast_differentiable(g, p, beams, MAX_RANGE, 16),
            poses,
        ),
        "distance_field": (lambda g, d: maps.distance_field(d == 100, RES, 1.0), data),
        "create": (lambda g, d: OccupancyGrid.create(d, RES, g.origin, 1.0), data),
        "from_probabilities": (
            lambda g, p: OccupancyGrid.from_probabilities(p, RES, g.origin, max_distance=1.0),
            probabilities,
        ),
        "extent": (lambda g, _: g.extent, points),
    }


@pytest.fixture(scope="module")
def small_world():
    rng = np.random.default_rng(11)
    return OccupancyGrid.create(
        random_occupancy(rng, (12, 15), 0.15), RES, ORIGIN, max_distance=1.0
    )


CASES = [
    "world_to_grid",
    "grid_to_world",
    "cell_indices",
    "is_free",
    "lookup_distance[nearest]",
    "lookup_distance[bilinear]",
    "sample_free_poses",
    "raycast",
    "raycast_differentiable",
    "distance_field",
    "create",
    "from_probabilities",
    "extent",
]


def test_cases_cover_the_public_functions(small_world):
    assert sorted(_cases(small_world)) == sorted(CASES)
    public = set(maps.__all__) - {"DEFAULT_MAX_DISTANCE", "FREE", "OCCUPIED", "UNKNOWN"}
    covered = {name.split("[")[0] for name in CASES}
    assert public - {"OccupancyGrid"} <= covered


@pytest.mark.slow
@pytest.mark.parametrize("name", CASES)
def test_jit_equals_eager_vmaps_and_does_not_retrace(small_world, name):
    grid = small_world
    fn, make = _cases(grid)[name]
    inputs = [make(seed) for seed in (1, 2, 3)]
    jitted, traces = counting_jit(fn)
    outputs = [jitted(grid, x) for x in inputs]
    assert_trees_close(outputs[0], fn(grid, inputs[0]), rtol=1e-6, atol=1e-6)
    assert len(traces) == 1, f"{name} retraced for inputs of the same shapes"
    # A grid with other values (same shapes) does not retrace either.
    jitted(grid.replace(origin=grid.origin + 0.5), inputs[0])
    assert len(traces) == 1
    # vmap over a batch of inputs equals the stack of single calls.
    batch = jax.tree.map(lambda *xs: jnp.stack(xs), *inputs)
    batched = jax.vmap(fn, in_axes=(None, 0))(grid, batch)
    assert_trees_close(
        batched, jax.tree.map(lambda *xs: jnp.stack(xs), *outputs), rtol=1e-6, atol=1e-6
    )


@pytest.mark.slow
def test_vmap_over_grids():
    """Simulated worlds: grids built under vmap, then ray casting, sampling and look-ups
    vmapped over them."""
    rng = np.random.default_rng(13)
    datas = np.stack([random_occupancy(rng, (16, 20), 0.12) for _ in range(3)])
    build = jax.jit(jax.vmap(lambda d: OccupancyGrid.create(d, RES, ORIGIN, 1.0)))
    grids = build(jnp.asarray(datas))
    for k, d in enumerate(datas):
        assert_trees_close(
            jax.tree.map(lambda x, k=k: x[k], grids), OccupancyGrid.create(d, RES, ORIGIN, 1.0)
        )
    # 40 x 32 rays: the compacting ray caster (from 1024 rays on) under vmap.
    cells = rng.uniform(-1, 21, (40, 2))
    first = jax.tree.map(lambda x: x[0], grids)
    points = np.asarray(maps.grid_to_world(first, jnp.asarray(cells, jnp.float32)))
    poses = np.concatenate([points, rng.uniform(-np.pi, np.pi, (40, 1))], 1).astype(np.float32)
    ranges = jax.jit(jax.vmap(lambda g: maps.raycast(g, poses, BEAMS, 3.0)))(grids)
    distance = jax.jit(jax.vmap(lambda g: maps.lookup_distance(g, poses[:, :2])))(grids)
    keys = jax.random.split(jax.random.key(2), 3)
    samples = jax.jit(jax.vmap(lambda key, g: maps.sample_free_poses(key, g, 50)))(keys, grids)
    for k, d in enumerate(datas):
        expected = reference_ranges(d, ORIGIN, poses, BEAMS, 3.0)
        np.testing.assert_allclose(ranges[k], expected, atol=1e-4)
        index = np.floor(to_grid_frame(ORIGIN, poses[:, :2].astype(np.float64))).astype(int)
        inside = np.all((index >= 0) & (index < [20, 16]), axis=-1)
        field = np.asarray(grids.distance[k])[
            np.clip(index[:, 1], 0, 15), np.clip(index[:, 0], 0, 19)
        ]
        np.testing.assert_allclose(distance[k], np.where(inside, field, 1.0))
        sample_cells = np.floor(to_grid_frame(ORIGIN, np.asarray(samples[k, :, :2], np.float64)))
        assert np.all(d[sample_cells[:, 1].astype(int), sample_cells[:, 0].astype(int)] == 0)
