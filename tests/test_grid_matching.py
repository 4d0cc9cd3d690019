"""NCC and CMAD grid matching (jaxloc.solvers.grid_matching) against a NumPy loop over the
candidates and cells, analytic properties (NCC's invariance to affine changes of intensity,
CMAD of identical grids), recovery of a known pose from a ray-cast scan, and the flags of
empty and flat grids."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxloc import maps, solvers
from jaxloc.solvers import GridMatcher, ValueGrid, cmad, ncc, rasterize_points

RES = 0.1
THRESHOLD = 0.5
# A map whose axes are turned from the world's, and a local grid that is not square, turned
# in the sensor frame: every axis convention is exercised.
MAP_SHAPE = (24, 24)
MAP_ORIGIN = (-0.3, 0.2, 0.1)
LOCAL_SHAPE = (8, 10)
LOCAL_ORIGIN = (-0.4, -0.5, 0.05)
PRIOR = np.array([1.1, 1.3, 0.4])
EDGE_PRIOR = np.array([-0.8, 0.6, -2.5])  # part of the window sees only the outside
NCC = GridMatcher.create(window=(0.2, 0.3, 0.06), angular_step=0.03, metric="ncc")
CMAD = GridMatcher.create(window=(0.2, 0.3, 0.06), angular_step=0.03, metric="cmad")
MATCH = {"ncc": jax.jit(NCC.match), "cmad": jax.jit(CMAD.match)}
VOLUME = {"ncc": jax.jit(NCC.score_volume), "cmad": jax.jit(CMAD.score_volume)}
SCORE = {"ncc": jax.jit(NCC.score), "cmad": jax.jit(CMAD.score)}


def random_map(seed=0, shape=MAP_SHAPE, origin=MAP_ORIGIN):
    """Walls, a box and scattered occupied cells, with continuous values (no ties)."""
    rng = np.random.default_rng(seed)
    occupied = rng.random(shape) < 0.15
    occupied[2, 2:20] = occupied[3:22, 18] = occupied[9:13, 6:9] = True
    cells = np.where(occupied, 0.6 + 0.4 * rng.random(shape), 0.3 * rng.random(shape))
    return ValueGrid(
        jnp.asarray(cells, jnp.float32), jnp.asarray(origin, jnp.float32), jnp.float32(0.25), RES
    )


def random_local(seed=1, shape=LOCAL_SHAPE, origin=LOCAL_ORIGIN):
    rng = np.random.default_rng(seed)
    occupied = rng.random(shape) < 0.3
    cells = np.where(occupied, 0.55 + 0.45 * rng.random(shape), 0.4 * rng.random(shape))
    return ValueGrid(
        jnp.asarray(cells, jnp.float32), jnp.asarray(origin, jnp.float32), jnp.float32(0.0), RES
    )


def numpy_place(world, local, pose):
    """Map values under the local cell centres at ``pose``: float64, from the definition."""
    cells = np.asarray(world.cells, np.float64)
    height, width = cells.shape
    mx, my, myaw = np.asarray(world.origin, np.float64)
    ox, oy, oyaw = np.asarray(local.origin, np.float64)
    rows, cols = np.mgrid[0 : local.cells.shape[0], 0 : local.cells.shape[1]]
    u, v = (cols + 0.5) * local.resolution, (rows + 0.5) * local.resolution
    sx = ox + math.cos(oyaw) * u - math.sin(oyaw) * v
    sy = oy + math.sin(oyaw) * u + math.cos(oyaw) * v
    wx = pose[0] + math.cos(pose[2]) * sx - math.sin(pose[2]) * sy - mx
    wy = pose[1] + math.sin(pose[2]) * sx + math.cos(pose[2]) * sy - my
    col = np.floor((math.cos(myaw) * wx + math.sin(myaw) * wy) / world.resolution).astype(int)
    row = np.floor((math.cos(myaw) * wy - math.sin(myaw) * wx) / world.resolution).astype(int)
    inside = (col >= 0) & (col < width) & (row >= 0) & (row < height)
    values = cells[np.clip(row, 0, height - 1), np.clip(col, 0, width - 1)]
    return np.where(inside, values, float(world.outside))


def numpy_ncc(local, patch):
    """(value, flat) by the formula, in a loop-free float64 form."""
    lv, mv = np.asarray(local, np.float64).ravel(), np.asarray(patch, np.float64).ravel()
    if lv.max() == lv.min() or mv.max() == mv.min():
        return 0.0, True
    dl, dm = lv - lv.mean(), mv - mv.mean()
    return float(np.sum(dl * dm) / math.sqrt(np.sum(dl**2) * np.sum(dm**2))), False


def numpy_cmad(local, patch, threshold=THRESHOLD):
    """(value, flat): the two directed means of |l - m|, averaged over the defined ones."""
    lv, mv = np.asarray(local, np.float64).ravel(), np.asarray(patch, np.float64).ravel()
    means = []
    for cells in (lv > threshold, mv > threshold):
        if cells.any():
            means.append(np.mean(np.abs(lv - mv)[cells]))
    value = float(np.mean(means)) if means else 0.0
    return value, bool(lv.max() == lv.min() or mv.max() == mv.min())


def numpy_volume(world, local, prior, matcher):
    """Every candidate's score and flat flag: a plain loop over candidate poses."""
    headings, shift_x, shift_y = (np.asarray(x) for x in matcher.candidate_offsets(world))
    myaw = float(world.origin[2])
    score = numpy_ncc if matcher.metric == "ncc" else numpy_cmad
    values = np.zeros((len(headings), len(shift_x), len(shift_y)))
    flat = np.zeros(values.shape, bool)
    for a, heading in enumerate(headings):
        for i, kx in enumerate(shift_x):
            for j, ky in enumerate(shift_y):
                dx = (math.cos(myaw) * kx - math.sin(myaw) * ky) * world.resolution
                dy = (math.sin(myaw) * kx + math.cos(myaw) * ky) * world.resolution
                pose = (prior[0] + dx, prior[1] + dy, prior[2] + float(heading))
                values[a, i, j], flat[a, i, j] = score(local.cells, numpy_place(world, local, pose))
    return values, flat


def numpy_best(values, flat, metric):
    ranked = values if metric == "ncc" else -values
    if not flat.all():
        ranked = np.where(flat, -np.inf, ranked)
    return np.unravel_index(np.argmax(ranked), values.shape)


@pytest.fixture(scope="module")
def world():
    return random_map()


@pytest.fixture(scope="module")
def local():
    return random_local()


@pytest.mark.parametrize("metric", ["ncc", "cmad"])
@pytest.mark.parametrize("prior", [PRIOR, EDGE_PRIOR], ids=["inside", "edge"])
def test_volume_and_best_match_numpy_loop(world, local, metric, prior):
    matcher = NCC if metric == "ncc" else CMAD
    expected, expected_flat = numpy_volume(world, local, prior, matcher)
    got = VOLUME[metric](world, local, jnp.asarray(prior, jnp.float32))
    assert got.value.shape == expected.shape == (5, 5, 7)
    np.testing.assert_allclose(np.asarray(got.value), expected, atol=2e-6)
    np.testing.assert_array_equal(np.asarray(got.flat), expected_flat)
    match = MATCH[metric](world, local, jnp.asarray(prior, jnp.float32))
    best = numpy_best(expected, expected_flat, metric)
    index = tuple(int(i) for i in np.asarray(match.index))
    # The same optimum; near the edge, placements that see one map cell tie exactly (NCC
    # does not depend on that cell's value), and float32 picks any one of them.
    np.testing.assert_allclose(expected[index], expected[best], atol=2e-6)
    assert not expected_flat[index]
    ranked = np.sort(
        np.where(expected_flat, np.inf, -expected if metric == "ncc" else expected), None
    )
    unique = ranked[1] - ranked[0] > 1e-5
    assert unique or prior is EDGE_PRIOR
    if unique:
        assert index == best
    best = index
    np.testing.assert_allclose(float(match.score), expected[best], atol=2e-6)
    np.testing.assert_array_equal(np.asarray(match.scores), np.asarray(got.value))
    headings, shift_x, shift_y = (np.asarray(x) for x in matcher.candidate_offsets(world))
    kx, ky, yaw = shift_x[best[1]], shift_y[best[2]], MAP_ORIGIN[2]
    pose = prior + np.array(
        [
            RES * (math.cos(yaw) * kx - math.sin(yaw) * ky),
            RES * (math.sin(yaw) * kx + math.cos(yaw) * ky),
            headings[best[0]],
        ]
    )
    np.testing.assert_allclose(np.asarray(match.pose), pose, atol=1e-5)
    assert not bool(match.no_match)


def test_edge_prior_has_flat_candidates(world, local):
    """The second prior of the loop test puts part of the window off the map."""
    _, flat = numpy_volume(world, local, EDGE_PRIOR, NCC)
    assert flat.any() and not flat.all()


@pytest.mark.parametrize("metric", ["ncc", "cmad"])
@pytest.mark.parametrize("pose", [[0.93, 1.41, -0.7], [0.2, 0.4, 2.6]], ids=["inside", "edge"])
def test_one_placement_matches_numpy(world, local, metric, pose):
    pose = jnp.asarray(pose, jnp.float32)  # "edge": a fifth of the cells off the map
    patch = numpy_place(world, local, np.asarray(pose, np.float64))
    np.testing.assert_array_equal(np.asarray(jax.jit(NCC.place)(world, local, pose)), patch)
    value, flat = (numpy_ncc if metric == "ncc" else numpy_cmad)(local.cells, patch)
    got = SCORE[metric](world, local, pose)
    np.testing.assert_allclose(float(got.value), value, atol=2e-6)
    assert bool(got.flat) == flat and not bool(got.empty)
    direct = (ncc if metric == "ncc" else cmad)(local.cells, patch.astype(np.float32))
    np.testing.assert_allclose(float(direct.value), value, atol=2e-6)


def test_ncc_invariant_to_affine_intensity(world, local):
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=(6, 7)), rng.normal(size=(6, 7))
    reference = float(ncc(a, b).value)
    assert abs(reference) > 0.05
    np.testing.assert_allclose(reference, numpy_ncc(a, b)[0], atol=1e-6)
    np.testing.assert_allclose(
        float(ncc(3.0 * a + 7.0, 0.2 * b - 40.0).value), reference, atol=1e-5
    )
    np.testing.assert_allclose(float(ncc(-2.0 * a + 1.0, b).value), -reference, atol=1e-5)
    np.testing.assert_allclose(float(ncc(a, a).value), 1.0, atol=1e-6)
    # Over a whole window: the map and the local grid rescaled and shifted.
    base = VOLUME["ncc"](world, local, jnp.asarray(PRIOR, jnp.float32))
    world2 = ValueGrid(4.0 * world.cells + 100.0, world.origin, 4.0 * world.outside + 100.0, RES)
    local2 = ValueGrid(0.5 * local.cells - 3.0, local.origin, local.outside, RES)
    moved = VOLUME["ncc"](world2, local2, jnp.asarray(PRIOR, jnp.float32))
    np.testing.assert_allclose(np.asarray(moved.value), np.asarray(base.value), atol=1e-4)
    np.testing.assert_array_equal(np.asarray(moved.flat), np.asarray(base.flat))


def test_identical_grids_cmad_zero_and_recovered(world):
    grid = np.asarray(world.cells)
    assert float(cmad(grid, grid).value) == 0.0
    # Every cell 0.1 off: both directed means are 0.1.
    np.testing.assert_allclose(float(cmad(grid, grid + 0.1).value), 0.1, rtol=1e-5)
    # A block of the map as the local grid: placed where it was cut, CMAD is 0 and NCC 1.
    row, col = 7, 5
    local = ValueGrid(world.cells[row : row + 8, col : col + 10], jnp.zeros(3), jnp.float32(0), RES)
    yaw = MAP_ORIGIN[2]
    corner = np.array(MAP_ORIGIN[:2]) + RES * np.array(
        [math.cos(yaw) * col - math.sin(yaw) * row, math.sin(yaw) * col + math.cos(yaw) * row]
    )
    truth = np.array([corner[0], corner[1], yaw])
    assert float(SCORE["cmad"](world, local, jnp.asarray(truth, jnp.float32)).value) == 0.0
    np.testing.assert_allclose(
        float(SCORE["ncc"](world, local, jnp.asarray(truth, jnp.float32)).value), 1.0, atol=1e-6
    )
    # Start one lattice step off on every axis: both searches land on the cut. (Headings
    # 0.15 apart: turned by much less, this small grid reads the same cells.)
    step = np.array(
        [
            RES * math.cos(yaw) + RES * math.sin(yaw),
            RES * math.sin(yaw) - RES * math.cos(yaw),
            -0.15,
        ]
    )
    for metric, best in (("cmad", 0.0), ("ncc", 1.0)):
        matcher = GridMatcher.create(window=(0.2, 0.3, 0.3), angular_step=0.15, metric=metric)
        match = jax.jit(matcher.match)(world, local, jnp.asarray(truth - step, jnp.float32))
        np.testing.assert_allclose(np.asarray(match.pose), truth, atol=1e-5)
        np.testing.assert_allclose(float(match.score), best, atol=1e-6)


@pytest.mark.slow
@pytest.mark.parametrize("metric", ["ncc", "cmad"])
def test_recovers_pose_from_raycast_scan(metric):
    """A scan cast in a 4 m room with boxes, rasterised, is matched back to its pose."""
    data = np.zeros((40, 40), np.int8)
    data[[0, -1], :] = data[:, [0, -1]] = 100
    data[8:14, 24:30] = data[26:28, 6:18] = data[20:36, 32] = 100
    grid = maps.OccupancyGrid.create(data, RES)
    world = ValueGrid.from_occupancy(grid)
    beam_angles = jnp.linspace(-math.pi, math.pi, 180, endpoint=False)
    truth = jnp.array([1.63, 2.07, 0.35])
    ranges = maps.raycast(grid, truth[None], beam_angles, 6.0)[0]
    points = solvers.scan_points(jnp.where(ranges < 6.0, ranges, jnp.inf), beam_angles)
    local = rasterize_points(points, (40, 40), RES)
    matcher = GridMatcher.create(window=(0.3, 0.3, 0.1), angular_step=0.02, metric=metric)
    prior = truth + jnp.array([0.2, -0.1, -0.06])  # on the candidate lattice, off the truth
    match = jax.jit(matcher.match)(world, local, prior)
    assert not bool(match.no_match)
    error = np.abs(np.asarray(match.pose) - np.asarray(truth))
    assert np.all(error <= np.array([RES, RES, 0.02]) + 1e-4), error
    # The truth scores better than the prior.
    at_truth = float(matcher.score(world, local, truth).value)
    at_prior = float(matcher.score(world, local, prior).value)
    assert (at_truth > at_prior) if metric == "ncc" else (at_truth < at_prior)


def test_empty_local_grid_is_flagged_never_nan(world):
    prior = jnp.asarray(PRIOR, jnp.float32)
    for cells in (np.zeros(LOCAL_SHAPE), np.full(LOCAL_SHAPE, 0.2)):  # blank, or constant
        local = ValueGrid(jnp.asarray(cells, jnp.float32), jnp.zeros(3), jnp.float32(0), RES)
        for metric in ("ncc", "cmad"):
            volume = VOLUME[metric](world, local, prior)
            match = MATCH[metric](world, local, prior)
            assert bool(volume.empty) and bool(jnp.all(volume.flat))
            assert bool(jnp.all(jnp.isfinite(volume.value)))
            assert bool(match.no_match) and bool(match.empty)
            np.testing.assert_array_equal(np.asarray(match.pose), np.asarray(prior))
        assert bool(jnp.all(VOLUME["ncc"](world, local, prior).value == 0.0))
    # A scan whose every beam is NaN rasterises to a blank grid: empty, no match.
    blank = rasterize_points(jnp.full((30, 2), jnp.nan), LOCAL_SHAPE, RES)
    for metric in ("ncc", "cmad"):
        match = MATCH[metric](world, blank, prior)
        assert bool(match.empty) and bool(match.no_match)
        np.testing.assert_array_equal(np.asarray(match.pose), np.asarray(prior))
    # Below the threshold but not constant: empty, yet NCC still correlates.
    faint = random_local()
    faint = ValueGrid(0.4 * faint.cells, faint.origin, faint.outside, RES)
    volume = VOLUME["ncc"](world, faint, prior)
    assert bool(volume.empty) and not bool(jnp.any(volume.flat))
    assert bool(jnp.all(jnp.isfinite(volume.value))) and float(jnp.max(jnp.abs(volume.value))) > 0


def test_flat_map_is_flagged_never_nan(local):
    prior = jnp.asarray(PRIOR, jnp.float32)
    flat_map = ValueGrid(jnp.full(MAP_SHAPE, 0.7), jnp.zeros(3), jnp.float32(0.7), RES)
    for metric in ("ncc", "cmad"):
        match = MATCH[metric](flat_map, local, prior)
        assert bool(match.flat) and bool(match.no_match) and not bool(match.empty)
        assert bool(jnp.all(jnp.isfinite(match.scores)))
        np.testing.assert_array_equal(np.asarray(match.pose), np.asarray(prior))
    assert bool(jnp.all(MATCH["ncc"](flat_map, local, prior).scores == 0.0))
    expected, _ = numpy_cmad(local.cells, np.full(LOCAL_SHAPE, 0.7))
    np.testing.assert_allclose(
        np.asarray(MATCH["cmad"](flat_map, local, prior).scores), expected, atol=1e-6
    )
    # Scores of a constant pair, and of values too small or large to square in float32.
    assert not np.isnan(float(ncc(np.ones((3, 3)), np.ones((3, 3))).value))
    assert bool(ncc(np.ones((3, 3)), np.ones((3, 3))).flat)
    tiny = np.array([0.0, 1e-30, 3e-30, 2e-30], np.float32)
    np.testing.assert_allclose(float(ncc(tiny, tiny).value), 1.0, atol=1e-6)
    huge = np.array([0.0, 1e37, 3e37, 2e37], np.float32)
    np.testing.assert_allclose(float(ncc(huge, huge).value), 1.0, atol=1e-6)


def test_window_off_the_map_reads_outside(world, local):
    """Placements well below the map's first row read only ``outside``: all flat."""
    prior = np.array([1.0, -1.6, 0.0])
    for metric, matcher in (("ncc", NCC), ("cmad", CMAD)):
        expected, expected_flat = numpy_volume(world, local, prior, matcher)
        assert expected_flat.all()
        match = MATCH[metric](world, local, jnp.asarray(prior, jnp.float32))
        np.testing.assert_allclose(np.asarray(match.scores), expected, atol=2e-6)
        assert bool(match.flat) and bool(match.no_match)


def test_non_finite_prior_is_no_match(world, local):
    """A NaN or infinite prior, or local grid origin, places the grid nowhere: no match, and
    the prior comes back as it was."""
    nan_origin = ValueGrid(local.cells, jnp.array([0.0, jnp.nan, 0.0]), local.outside, RES)
    cases = [(local, [np.nan, 1.0, 0.0]), (local, [1.0, np.inf, 0.0]), (nan_origin, PRIOR)]
    for grid, prior in cases:
        for metric in ("ncc", "cmad"):
            match = MATCH[metric](world, grid, jnp.asarray(prior, jnp.float32))
            assert bool(match.no_match) and bool(match.flat) and not bool(match.empty)
            assert bool(jnp.all(jnp.isfinite(match.scores)))
            np.testing.assert_array_equal(np.asarray(match.pose), np.float32(prior))


def test_best_skips_flat_candidates():
    """Away from the one occupied cell the patch is flat (NCC 0); where the cell is seen but
    misses the local grid's occupied corner NCC is negative, and the best is among those."""
    cells = np.zeros((20, 20), np.float32)
    cells[10, 10] = 1.0
    world = ValueGrid(jnp.asarray(cells), jnp.zeros(3), jnp.float32(0.0), RES)
    local_cells = np.zeros((4, 4), np.float32)
    local_cells[3, 3] = 1.0
    local = ValueGrid(jnp.asarray(local_cells), jnp.zeros(3), jnp.float32(0.0), RES)
    matcher = GridMatcher.create(window=(0.2, 0.2, 0.0), angular_step=0.01, metric="ncc")
    prior = np.array([1.0, 1.0, 0.0])
    match = jax.jit(matcher.match)(world, local, jnp.asarray(prior, jnp.float32))
    values, flat = numpy_volume(world, local, prior, matcher)
    np.testing.assert_allclose(np.asarray(match.scores), values, atol=1e-6)
    assert flat.any() and not flat.all() and np.all(values[~flat] < 0) and np.all(values[flat] == 0)
    assert not bool(flat[tuple(np.asarray(match.index))])
    np.testing.assert_allclose(float(match.score), values[~flat].max(), atol=1e-6)
    assert not bool(match.no_match)


def test_rasterize_points_matches_numpy():
    rng = np.random.default_rng(4)
    points = rng.uniform(-0.8, 0.8, size=(60, 2)).astype(np.float32)
    points[:3] = [[np.nan, 0.0], [0.0, np.inf], [5.0, 0.0]]  # dropped
    weights = rng.uniform(0.1, 0.9, size=60).astype(np.float32)
    weights[:3] = 1.0  # the largest, so a dropped point kept anywhere would show
    shape, center = (6, 9), np.array([0.1, -0.05], np.float32)
    got = jax.jit(rasterize_points, static_argnums=(1, 2))(points, shape, RES, center, weights)
    corner = center - np.array([shape[1], shape[0]]) * RES / 2
    expected = np.zeros(shape)
    for (x, y), w in zip(points.astype(np.float64), weights, strict=True):
        if not (np.isfinite(x) and np.isfinite(y)):
            continue
        col, row = int(np.floor((x - corner[0]) / RES)), int(np.floor((y - corner[1]) / RES))
        if 0 <= row < shape[0] and 0 <= col < shape[1]:
            expected[row, col] = max(expected[row, col], w)
    np.testing.assert_allclose(np.asarray(got.cells), expected, rtol=0, atol=0)
    np.testing.assert_allclose(np.asarray(got.origin), [corner[0], corner[1], 0.0], atol=1e-7)
    assert float(got.outside) == 0.0 and got.resolution == RES
    occupancy = rasterize_points(points, shape, RES, center)
    np.testing.assert_array_equal(np.asarray(occupancy.cells), (expected > 0).astype(np.float32))


def test_from_occupancy_values():
    data = np.array([[-1, 0], [50, 100]], np.int8)
    grid = ValueGrid.from_occupancy(maps.OccupancyGrid.create(data, RES, (1.0, 2.0, 0.3)))
    np.testing.assert_allclose(np.asarray(grid.cells), [[0.5, 0.0], [0.5, 1.0]])
    np.testing.assert_allclose(np.asarray(grid.origin), [1.0, 2.0, 0.3])
    assert float(grid.outside) == 0.5 and grid.resolution == RES


@pytest.mark.slow
def test_jit_matches_eager_and_vmap_over_scans(world):
    rng = np.random.default_rng(5)
    points = jnp.asarray(rng.uniform(-0.5, 0.5, size=(3, 30, 2)), jnp.float32)
    locals_ = jax.vmap(lambda p: rasterize_points(p, LOCAL_SHAPE, RES))(points)
    priors = jnp.asarray(PRIOR + rng.normal(scale=0.05, size=(3, 3)), jnp.float32)
    assert locals_.cells.shape == (3,) + LOCAL_SHAPE and locals_.origin.shape == (3, 3)
    batched = jax.jit(jax.vmap(CMAD.match, in_axes=(None, 0, 0)))(world, locals_, priors)
    assert batched.scores.shape == (3, 5, 5, 7)
    for n in range(3):
        one = jax.tree.map(lambda x: x[n], locals_)  # noqa: B023
        single = MATCH["cmad"](world, one, priors[n])
        np.testing.assert_allclose(
            np.asarray(batched.scores[n]), np.asarray(single.scores), atol=1e-6
        )
        np.testing.assert_array_equal(np.asarray(batched.index[n]), np.asarray(single.index))
    eager = CMAD.match(world, jax.tree.map(lambda x: x[0], locals_), priors[0])
    np.testing.assert_allclose(np.asarray(eager.scores), np.asarray(batched.scores[0]), atol=1e-6)
    np.testing.assert_allclose(np.asarray(eager.pose), np.asarray(batched.pose[0]), atol=1e-6)
    assert eager.scores.dtype == jnp.float32 and eager.pose.dtype == jnp.float32


@pytest.mark.slow
def test_chunked_volume_matches_one_shot(world, local, monkeypatch):
    """A volume too large to gather at once goes a few headings at a time, unchanged."""
    from jaxloc.solvers import grid_matching

    whole = VOLUME["ncc"](world, local, jnp.asarray(PRIOR, jnp.float32))
    monkeypatch.setattr(grid_matching, "_MAX_GATHER", 2 * 5 * 7 * 80)
    chunked = NCC.score_volume(world, local, jnp.asarray(PRIOR, jnp.float32))
    np.testing.assert_allclose(np.asarray(chunked.value), np.asarray(whole.value), atol=1e-6)
    np.testing.assert_array_equal(np.asarray(chunked.flat), np.asarray(whole.flat))


WORLD, LOCAL = random_map(), random_local()
POSE = jnp.zeros(3)
NO_CELLS = ValueGrid(jnp.zeros((0, 3)), jnp.zeros(3), jnp.float32(0), RES)


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda: GridMatcher.create(metric="sad"), "metric must be one of ncc, cmad, got 'sad'"),
        (lambda: GridMatcher.create(window=(0.1, 0.1)), "window must be"),
        (lambda: GridMatcher.create(window=(np.nan, 0.1, 0.1)), r"window\[0\] must be finite"),
        (
            lambda: GridMatcher.create(window=(0.1, -0.1, 0.1)),
            r"window\[1\] must be a non-negative number, got -0.1",
        ),
        (lambda: GridMatcher.create(window=(0.1, 0.1, 4.0)), r"window\[2\] must be a number in"),
        (lambda: GridMatcher.create(angular_step=0.0), "angular_step must be a positive number"),
        (lambda: GridMatcher.create(threshold=np.inf), "threshold must be finite"),
        (
            lambda: NCC.match(
                maps.OccupancyGrid.create(np.zeros((4, 4), np.int8), RES), LOCAL, POSE
            ),
            "world must be a ValueGrid",
        ),
        (
            lambda: NCC.match(
                ValueGrid(jnp.zeros(16), jnp.zeros(3), jnp.float32(0), RES), LOCAL, POSE
            ),
            r"world.cells must have shape \[H, W\]",
        ),
        (
            lambda: NCC.match(
                ValueGrid(WORLD.cells, WORLD.origin, WORLD.outside, -RES), LOCAL, POSE
            ),
            "world.resolution must be a positive number, got -0.1",
        ),
        (
            lambda: CMAD.score(
                WORLD, ValueGrid(LOCAL.cells, LOCAL.origin, LOCAL.outside, 0.0), POSE
            ),
            "local.resolution must be a positive number, got 0.0",
        ),
        (
            lambda: NCC.candidate_offsets(
                ValueGrid(WORLD.cells, WORLD.origin, WORLD.outside, -RES)
            ),
            "world.resolution must be a positive number",
        ),
        (
            lambda: NCC.match(
                WORLD, ValueGrid(LOCAL.cells, jnp.zeros(2), LOCAL.outside, RES), POSE
            ),
            r"local.origin must have shape \[3\]",
        ),
        (lambda: NCC.score_volume(WORLD, LOCAL, jnp.zeros(2)), r"pose must have shape \[3\]"),
        (lambda: NCC.place(WORLD, LOCAL, jnp.zeros(3, complex)), "pose must be real numbers"),
        (lambda: NCC.match(WORLD, NO_CELLS, POSE), "must hold at least one cell"),
        (
            lambda: ncc(np.zeros((3, 4)), np.zeros((4, 3))),
            r"map_values must have shape \[D0, D1\] with D0 = 3",
        ),
        (lambda: ncc(1.0, 2.0), r"local_values must hold at least one cell, got shape \(\)"),
        (lambda: cmad(np.zeros(3), np.zeros(3), threshold=math.nan), "threshold must be finite"),
        (
            lambda: rasterize_points(np.zeros((5, 3)), (4, 4), RES),
            r"points must have shape \[P, 2\]",
        ),
        (
            lambda: rasterize_points(np.zeros((5, 2)), (4, 4), RES, weights=np.ones(4)),
            r"weights must have shape \[P\] with P = 5",
        ),
        (
            lambda: rasterize_points(np.zeros((5, 2)), (0, 4), RES),
            r"shape\[0\] must be an int >= 1",
        ),
        (lambda: rasterize_points(np.zeros((5, 2)), 4, RES), "shape must be \\(height, width\\)"),
        (
            lambda: rasterize_points(np.zeros((5, 2)), (4, 4), -RES),
            "resolution must be a positive number, got -0.1",
        ),
        (lambda: rasterize_points(np.zeros((5, 2)), (4, 4), np.nan), "resolution must be finite"),
        (
            lambda: ValueGrid.from_occupancy(
                maps.OccupancyGrid.create(np.zeros((4, 4), np.int8), RES), unknown=2.0
            ),
            r"unknown must be a number in \[0, 1\], got 2.0",
        ),
    ],
)
def test_bad_input_raises_one_line_value_error(call, message):
    with pytest.raises(ValueError, match=message) as error:
        call()
    assert "\n" not in str(error.value)
