"""Correlative scan matching (jaxloc.solvers.scan_matching) against a NumPy loop over the
candidates, the likelihood-field model, NumPy moments, scipy's distance transform, analytic
ray casting, finite differences and the corrected CARMEN intel poses."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import ndimage

from jaxloc import geometry, io, maps, sensors, sim
from jaxloc.solvers import (
    CorrelativeScanMatcher,
    ScoreGrid,
    local_score_grid,
    map_score_grid,
    scan_matching,
    score_pyramid,
)

RES = 0.05
# 4 m x 8 m: every test grid has this shape, so each jitted function compiles once.
SHAPE = (80, 160)
ORIGIN = (-0.5, -0.5, 0.0)
MAX_RANGE = 8.0
STEP = math.radians(1.0)
ANGLES = np.asarray(sim.laser_beam_angles(181))
MODEL = sensors.LikelihoodFieldModel.create(sigma=0.1, max_range=MAX_RANGE)
MATCHER = CorrelativeScanMatcher.create(window=(0.3, 0.3, math.radians(6.0)), max_range=MAX_RANGE)
FACTOR = 3  # 13 translations per axis: 5 blocks, the last one partly outside the window
# A room with a box, a wall stub and a slanted wall, as segments (metres).
ROOM = [
    ((0.0, 0.0), (7.0, 0.0)),
    ((7.0, 0.0), (7.0, 3.0)),
    ((7.0, 3.0), (0.0, 3.0)),
    ((0.0, 3.0), (0.0, 0.0)),
    ((2.0, 0.8), (2.6, 0.8)),
    ((2.6, 0.8), (2.6, 1.2)),
    ((2.6, 1.2), (2.0, 1.2)),
    ((2.0, 1.2), (2.0, 0.8)),
    ((5.0, 3.0), (5.0, 2.2)),
    ((4.0, 0.0), (4.5, 0.6)),
]
CORRIDOR = [((-0.5, 0.5), (7.5, 0.5)), ((-0.5, 2.5), (7.5, 2.5))]
TRUTHS = np.array([[1.2, 1.9, 0.3], [3.5, 2.0, -2.0], [5.8, 1.0, 2.6], [3.0, 0.45, 1.2]])
PERTURBATIONS = np.array(
    [[0.17, -0.12, 0.07], [-0.22, 0.08, -0.09], [0.05, 0.26, 0.045], [-0.1, -0.2, -0.058]]
)


def cell_centres(origin=ORIGIN):
    rows, cols = np.mgrid[0 : SHAPE[0], 0 : SHAPE[1]]
    u, v = (cols + 0.5) * RES, (rows + 0.5) * RES
    c, s = math.cos(origin[2]), math.sin(origin[2])
    return np.stack([origin[0] + c * u - s * v, origin[1] + s * u + c * v], -1)


def segment_distance(points, segments):
    """Distance from points ``[..., 2]`` to the nearest segment (float64)."""
    best = np.full(points.shape[:-1], np.inf)
    for a, b in segments:
        a, b = np.asarray(a), np.asarray(b)
        t = np.clip(((points - a) @ (b - a)) / ((b - a) @ (b - a)), 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(points - a - t[..., None] * (b - a), axis=-1))
    return best


def occupancy(segments, origin=ORIGIN):
    """Cells whose centre lies within half a cell of a segment are occupied."""
    near = segment_distance(cell_centres(origin), segments) <= 0.5 * RES
    return maps.OccupancyGrid.create(np.where(near, 100, 0).astype(np.int8), RES, origin)


def analytic_ranges(pose, segments, max_range=MAX_RANGE):
    """Exact ray-segment intersections from ``pose`` (no return as inf), float64."""
    directions = pose[2] + ANGLES
    d = np.stack([np.cos(directions), np.sin(directions)], -1)
    ranges = np.full(ANGLES.shape, np.inf)
    for a, b in segments:
        a, e = np.asarray(a) - pose[:2], np.asarray(b) - np.asarray(a)
        denominator = d[:, 0] * e[1] - d[:, 1] * e[0]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (a[0] * e[1] - a[1] * e[0]) / denominator
            u = (a[0] * d[:, 1] - a[1] * d[:, 0]) / denominator
        hit = (np.abs(denominator) > 1e-12) & (t > 0) & (u >= 0) & (u <= 1)
        ranges = np.where(hit, np.minimum(ranges, t), ranges)
    return np.where(ranges < max_range, ranges, np.inf)


def simulated_ranges(grid, pose, max_range=MAX_RANGE):
    ranges = maps.raycast(grid, jnp.asarray(pose, jnp.float32)[None], ANGLES, max_range)[0]
    return np.where(np.asarray(ranges) < max_range, np.asarray(ranges), np.inf)


def numpy_volume(score_grid, ranges, prior, matcher=MATCHER):
    """Mean log-score of every candidate: a plain loop, float64, from the module's definition."""
    cells, outside = np.asarray(score_grid.cells, np.float64), float(score_grid.outside)
    ox, oy, yaw = np.asarray(score_grid.origin, np.float64)
    headings, shift_x, shift_y = (np.asarray(x) for x in matcher.candidate_offsets(score_grid))
    valid = np.isfinite(ranges) & (ranges > 0) & (ranges < matcher.max_range)
    local = np.stack([np.cos(ANGLES), np.sin(ANGLES)], -1)[valid] * ranges[valid, None]
    c, s = math.cos(yaw), math.sin(yaw)
    volume = np.zeros((len(headings), len(shift_x), len(shift_y)))
    for a, heading in enumerate(headings):
        theta = prior[2] + heading
        rotated = local @ np.array(
            [[math.cos(theta), math.sin(theta)], [-math.sin(theta), math.cos(theta)]]
        )
        for i, kx in enumerate(shift_x):
            for j, ky in enumerate(shift_y):
                x = prior[0] + (c * kx - s * ky) * RES + rotated[:, 0] - ox
                y = prior[1] + (s * kx + c * ky) * RES + rotated[:, 1] - oy
                col, row = np.floor((c * x + s * y) / RES), np.floor((c * y - s * x) / RES)
                inside = (col >= 0) & (col < SHAPE[1]) & (row >= 0) & (row < SHAPE[0])
                values = cells[
                    np.clip(row, 0, SHAPE[0] - 1).astype(int),
                    np.clip(col, 0, SHAPE[1] - 1).astype(int),
                ]
                volume[a, i, j] = np.where(inside, values, outside).mean() if valid.any() else 0.0
    return volume


def numpy_coarse_bounds(score_grid, ranges, prior, factor=FACTOR):
    """Upper bounds of the multi-resolution search: per heading and block of ``factor x
    factor`` shifts, the mean over beams of the block's largest cell (float64 loop; the
    grid's yaw is 0)."""
    cells, outside = np.asarray(score_grid.cells, np.float64), float(score_grid.outside)
    headings, shift_x, shift_y = (np.asarray(x) for x in MATCHER.candidate_offsets(score_grid))
    valid = np.isfinite(ranges) & (ranges > 0) & (ranges < MATCHER.max_range)
    padded = np.pad(cells, 2 * SHAPE[1], constant_values=outside)
    blocks = np.arange(factor)
    bounds = np.zeros((len(headings), len(shift_x[::factor]), len(shift_y[::factor])))
    for a, heading in enumerate(headings):
        theta = prior[2] + heading + ANGLES[valid]
        x = prior[0] + ranges[valid] * np.cos(theta) - float(score_grid.origin[0])
        y = prior[1] + ranges[valid] * np.sin(theta) - float(score_grid.origin[1])
        col, row = np.floor(x / RES).astype(int), np.floor(y / RES).astype(int)
        for i, kx in enumerate(shift_x[::factor]):
            for j, ky in enumerate(shift_y[::factor]):
                rows = row[:, None, None] + ky + blocks[None, None, :] + 2 * SHAPE[1]
                cols = col[:, None, None] + kx + blocks[None, :, None] + 2 * SHAPE[1]
                bounds[a, i, j] = padded[rows, cols].max(axis=(1, 2)).mean()
    return bounds


def off_cell_boundaries(score_grid, ranges, prior, margin=1e-3):
    """``ranges`` with NaN for beams whose end point lies within ``margin`` cells of a cell
    boundary at some candidate heading, where float32 and float64 may floor differently."""
    ox, oy, yaw = np.asarray(score_grid.origin, np.float64)
    keep = np.ones(ranges.shape, bool)
    for heading in np.asarray(MATCHER.candidate_offsets(score_grid)[0], np.float64):
        theta = prior[2] + heading + ANGLES
        x = prior[0] + ranges * np.cos(theta) - ox
        y = prior[1] + ranges * np.sin(theta) - oy
        for value in (
            (math.cos(yaw) * x + math.sin(yaw) * y),
            (math.cos(yaw) * y - math.sin(yaw) * x),
        ):
            fraction = value / RES - np.floor(value / RES)
            keep &= ~np.isfinite(fraction) | ((fraction > margin) & (fraction < 1 - margin))
    return np.where(keep, ranges, np.nan)


@pytest.fixture(scope="module")
def room():
    return map_score_grid(occupancy(ROOM), MODEL)


@pytest.fixture(scope="module")
def room_grid():
    return occupancy(ROOM)


@pytest.fixture(scope="module")
def jitted():
    """The matcher's entry points, jitted once with the score grid as an argument."""
    pyramid = lambda grid: score_pyramid(grid, FACTOR)
    return {
        "volume": jax.jit(lambda g, r, p: MATCHER.score_volume(g, r, ANGLES, p)),
        "match": jax.jit(lambda g, r, p: MATCHER.match(g, r, ANGLES, p)),
        "fast": jax.jit(lambda g, r, p: MATCHER.match_multi_resolution(pyramid(g), r, ANGLES, p)),
        "fast_all": jax.jit(
            lambda g, r, p: MATCHER.replace(top_k=10**6).match_multi_resolution(
                pyramid(g), r, ANGLES, p
            )
        ),
        "batch": jax.jit(jax.vmap(lambda g, r, p: MATCHER.match(g, r, ANGLES, p), (None, 0, 0))),
    }


def scans_and_priors(grid):
    ranges = np.stack([simulated_ranges(grid, truth) for truth in TRUTHS])
    return ranges.astype(np.float32), (TRUTHS + PERTURBATIONS).astype(np.float32)


@pytest.mark.parametrize("yaw", [0.0, 0.4])
def test_score_volume_equals_a_numpy_loop_over_candidates(jitted, yaw):
    # A grid whose origin is rotated checks the conventions of grid axes and shifts.
    grid = map_score_grid(occupancy(ROOM, (-0.5, -0.5, yaw)), MODEL)
    truth = np.array([3.0, 1.9 + 1.5 * yaw, 0.3])
    prior = (truth + PERTURBATIONS[0]).astype(np.float32)
    ranges = off_cell_boundaries(grid, analytic_ranges(truth, ROOM), prior).astype(np.float32)
    ranges[:3] = [np.nan, np.inf, 9.0]  # not scored: NaN, no return, beyond max_range
    expected = numpy_volume(grid, ranges.astype(np.float64), prior.astype(np.float64))
    volume = np.asarray(jitted["volume"](grid, ranges, prior))
    np.testing.assert_allclose(volume, expected, rtol=1e-5, atol=1e-5)
    assert np.argmax(volume) == np.argmax(expected)
    match = jitted["match"](grid, ranges, prior)
    np.testing.assert_allclose(float(match.score), expected.max(), rtol=1e-5)
    assert int(match.num_valid) == int(np.sum(np.isfinite(ranges) & (ranges < MAX_RANGE)))


def test_prior_candidate_scores_like_the_likelihood_field_model(room, room_grid, jitted):
    ranges, priors = scans_and_priors(room_grid)
    # The last prior puts most end points beyond the grid's right edge.
    ranges = np.concatenate([ranges, ranges[:1]])
    priors = np.concatenate([priors, priors[:1] + np.float32([6.5, 0.0, 0.0])])
    for scan, prior in zip(ranges, priors, strict=True):
        volume = jitted["volume"](room, scan, prior)
        valid = np.isfinite(scan)
        observation = sensors.LaserScan(jnp.where(valid, scan, 0.0), ANGLES, jnp.asarray(valid))
        log_likelihood = MODEL.log_likelihood(observation, jnp.asarray(prior)[None], room_grid)
        centre = tuple(size // 2 for size in volume.shape)
        np.testing.assert_allclose(volume[centre] * valid.sum(), log_likelihood[0], rtol=1e-5)


def test_score_pyramid_is_the_block_max():
    cells = np.random.default_rng(0).normal(size=(7, 9)).astype(np.float32)
    grid = ScoreGrid(jnp.asarray(cells), jnp.zeros(3), jnp.float32(-5.0), RES)
    coarse = np.asarray(score_pyramid(grid, 3).coarse)
    padded = np.pad(cells, 2, constant_values=-5.0)
    expected = np.array([[padded[r : r + 3, c : c + 3].max() for c in range(11)] for r in range(9)])
    np.testing.assert_array_equal(
        coarse, expected
    )  # coarse[r + 2, c + 2] = max cells[r:r+3, c:c+3]


def test_multi_resolution_finds_the_exhaustive_optimum(room, room_grid, jitted):
    ranges, priors = scans_and_priors(room_grid)
    rng = np.random.default_rng(1)
    # The last two priors put the truth 7 cells off along x or y, beyond the window's 6: the
    # last coarse block's shifts 7 and 8 lie outside it and must not be taken.
    beyond = TRUTHS[:1] - np.array([[7 * RES, 0.0, 0.0], [0.0, 7 * RES, 0.0]])
    priors = np.concatenate([priors, priors + rng.uniform(-0.1, 0.1, priors.shape), beyond])
    priors = priors.astype(np.float32)
    ranges = np.concatenate([ranges, ranges, ranges[:1], ranges[:1]])
    certified = 0
    for scan, prior in zip(ranges, priors, strict=True):
        exhaustive = jitted["match"](room, scan, prior)
        for name in ("fast", "fast_all"):
            fast = jitted[name](room, scan, prior)
            moved = np.abs(np.asarray(fast.pose) - prior)
            assert np.all(moved <= np.array(MATCHER.window) + 1e-5), (name, moved)
            if name == "fast_all":
                assert bool(fast.optimal)  # every coarse candidate refined
            if bool(fast.optimal):
                certified += 1
                np.testing.assert_array_equal(np.asarray(fast.pose), np.asarray(exhaustive.pose))
                np.testing.assert_allclose(float(fast.score), float(exhaustive.score), rtol=1e-6)
            else:
                assert float(fast.score) <= float(exhaustive.score) + 1e-6
    assert certified >= len(priors) + len(priors) // 2  # top_k = 16 of 325 is enough mostly


def test_coarse_bounds_and_the_optimality_certificate(room):
    """The coarse scores bound the fine ones; with top_k = 1, ``optimal`` holds exactly when
    the refined block's best reaches the second-best bound."""
    matcher = MATCHER.replace(top_k=1)
    one_block = jax.jit(
        lambda g, r, p: matcher.match_multi_resolution(score_pyramid(g, FACTOR), r, ANGLES, p)
    )
    rng = np.random.default_rng(3)
    certified = []
    for truth in TRUTHS:
        for _ in range(2):
            prior = (truth + rng.uniform(-0.25, 0.25, 3) * [1, 1, 0.4]).astype(np.float32)
            ranges = off_cell_boundaries(room, analytic_ranges(truth, ROOM), prior)
            volume = numpy_volume(room, ranges, prior.astype(np.float64))
            bounds = numpy_coarse_bounds(room, ranges, prior.astype(np.float64))
            padded = np.pad(volume, ((0, 0), (0, 2), (0, 2)), constant_values=-np.inf)
            block_max = padded.reshape(volume.shape[0], 5, FACTOR, 5, FACTOR).max(axis=(2, 4))
            assert np.all(bounds >= block_max - 1e-9)
            match = one_block(room, ranges.astype(np.float32), prior)
            top = np.unravel_index(np.argmax(bounds), bounds.shape)
            np.testing.assert_allclose(float(match.score), block_max[top], rtol=1e-5)
            second = np.sort(bounds.reshape(-1))[-2]
            if abs(float(match.score) - second) > 1e-5:
                assert bool(match.optimal) == (float(match.score) > second)
                certified.append(bool(match.optimal))
            if bool(match.optimal):
                assert np.isclose(float(match.score), volume.max(), rtol=1e-5)
    assert any(certified) and not all(certified)  # both outcomes are exercised


def test_recovers_known_poses_from_simulated_scans(room, room_grid, jitted):
    ranges, priors = scans_and_priors(room_grid)
    for name in ("match", "fast"):
        for scan, prior, truth in zip(ranges, priors, TRUTHS, strict=True):
            match = jitted[name](room, scan, prior)
            assert not bool(match.no_match)
            error = np.asarray(match.pose) - truth
            assert np.all(np.abs(error[:2]) <= RES + 1e-4), (name, error)
            assert abs(geometry.wrap_angle_np(error[2])) <= STEP + 1e-4, (name, error)


def test_vmap_over_scans_equals_per_scan_calls(room, room_grid, jitted):
    ranges, priors = scans_and_priors(room_grid)
    ranges[1, ::2] = np.inf  # a different valid set per scan
    batch = jitted["batch"](room, ranges, priors)
    for index in range(len(priors)):
        single = jitted["match"](room, ranges[index], priors[index])
        for field, value in zip(single._fields, single, strict=True):
            np.testing.assert_allclose(
                np.asarray(getattr(batch, field)[index]),
                np.asarray(value),
                rtol=1e-6,
                err_msg=field,
            )


def test_covariance_is_the_weighted_moment_of_the_score_surface(room, room_grid, jitted):
    matcher = MATCHER.replace(temperature=0.02)  # weights spread over many candidates
    ranges, priors = scans_and_priors(room_grid)
    scan, prior = ranges[0], priors[0]
    match = jax.jit(lambda g, r, p: matcher.match(g, r, ANGLES, p))(room, scan, prior)
    volume = np.asarray(jitted["volume"](room, scan, prior), np.float64)
    headings, shift_x, shift_y = (
        np.asarray(x, np.float64) for x in MATCHER.candidate_offsets(room)
    )
    offsets = np.stack(np.meshgrid(headings, shift_x * RES, shift_y * RES, indexing="ij"), -1)
    offsets = offsets.reshape(-1, 3)[:, [1, 2, 0]]  # (x, y, theta); the grid's yaw is 0
    weights = np.exp(0.02 * int(match.num_valid) * (volume.reshape(-1) - volume.max()))
    mean = weights @ offsets / weights.sum()
    second = (offsets - mean).T @ ((offsets - mean) * weights[:, None]) / weights.sum()
    expected = second + np.diag([RES**2, RES**2, STEP**2]) / 12
    assert expected[0, 0] > 2 * RES**2  # the weights are spread, not one-hot
    np.testing.assert_allclose(np.asarray(match.covariance), expected, rtol=1e-3, atol=1e-9)


def test_corridor_is_flat_along_its_axis(jitted):
    corridor = map_score_grid(occupancy(CORRIDOR), MODEL)
    truth = np.array([3.5, 1.5, 0.02])
    ranges = simulated_ranges(occupancy(CORRIDOR), truth, max_range=3.0).astype(np.float32)
    prior = (truth + [0.12, 0.07, 0.05]).astype(np.float32)
    for name in ("match", "fast"):
        match = jitted[name](corridor, ranges, prior)
        assert not bool(match.no_match)
        variance = np.diag(np.asarray(match.covariance))
        assert abs(float(match.pose[1]) - truth[1]) <= RES + 1e-4
        assert variance[0] > 20 * variance[1], variance
    # Exhaustive: the weight is uniform along x over the window's 13 shifts. Of the tied
    # candidates along x, both searches return the first.
    match = jitted["match"](corridor, ranges, prior)
    np.testing.assert_array_equal(
        np.asarray(jitted["fast_all"](corridor, ranges, prior).pose), np.asarray(match.pose)
    )
    assert abs(float(match.pose[0]) - (prior[0] - 0.3)) < 1e-5
    np.testing.assert_allclose(float(match.covariance[0, 0]), 13**2 * RES**2 / 12, rtol=1e-4)


@pytest.mark.parametrize(
    "case",
    ["no return", "all NaN", "at max range", "too few beams", "outside the map", "NaN prior"],
)
def test_featureless_scans_give_no_match_and_no_nan(room, jitted, case):
    ranges = np.full(ANGLES.shape, 2.0, np.float32)
    prior = np.array([3.0, 1.5, 0.1], np.float32)
    if case == "no return":
        ranges[:] = np.inf
    elif case == "all NaN":
        ranges[:] = np.nan
    elif case == "at max range":
        ranges[:] = MAX_RANGE
    elif case == "too few beams":
        ranges[9:] = np.nan  # 9 < min_points = 10
    elif case == "outside the map":
        prior = np.array([40.0, -30.0, 0.1], np.float32)  # every candidate scores the same
    else:
        prior[1] = np.nan
    # Beams scored: none but for the thin scan's 9 and the whole scan outside the map.
    scored = {"too few beams": 9, "outside the map": len(ANGLES)}.get(case, 0)
    for name in ("match", "fast"):
        match = jitted[name](room, ranges, prior)
        assert bool(match.no_match), name
        assert int(match.num_valid) == scored, (name, int(match.num_valid))
        np.testing.assert_array_equal(np.asarray(match.pose), prior)
        for field in ("score", "covariance"):
            assert np.all(np.isfinite(np.asarray(getattr(match, field)))), (name, field)


@pytest.mark.slow
def test_empty_scan_gives_no_match(room):
    prior = jnp.array([3.0, 1.5, 0.1])
    for match in (
        MATCHER.match(room, jnp.zeros(0), jnp.zeros(0), prior),
        MATCHER.match_multi_resolution(
            score_pyramid(room, FACTOR), jnp.zeros(0), jnp.zeros(0), prior
        ),
    ):
        assert bool(match.no_match) and int(match.num_valid) == 0
        np.testing.assert_array_equal(np.asarray(match.pose), np.asarray(prior))
        assert float(match.score) == 0.0
        assert np.all(np.isfinite(np.asarray(match.covariance)))


@pytest.mark.parametrize(
    "call, message",
    [
        (
            lambda g: MATCHER.match(g, jnp.zeros((181, 1)), ANGLES, jnp.zeros(3)),
            r"ranges must have shape \[B\]",
        ),
        (
            lambda g: MATCHER.match(g, jnp.zeros(180), ANGLES, jnp.zeros(3)),
            r"beam_angles must have shape \[B\] with B = 180",
        ),
        (
            lambda g: MATCHER.match(g, jnp.zeros(181), ANGLES, jnp.zeros(2)),
            r"prior must have shape \[3\]",
        ),
        (
            lambda g: MATCHER.match(g.cells, jnp.zeros(181), ANGLES, jnp.zeros(3)),
            "score_grid must be a ScoreGrid",
        ),
        (
            lambda g: MATCHER.match_multi_resolution(g, jnp.zeros(181), ANGLES, jnp.zeros(3)),
            "pyramid must be a ScorePyramid",
        ),
        (lambda g: CorrelativeScanMatcher.create(window=(0.3, 0.3)), "window must be"),
        (
            lambda g: CorrelativeScanMatcher.create(angular_step=0.0),
            "angular_step must be a positive number",
        ),
        (lambda g: CorrelativeScanMatcher.create(top_k=0), "top_k must be an int >= 1"),
        (lambda g: score_pyramid(g, 0), "factor must be an int >= 1"),
        (
            lambda g: MATCHER.match(
                g.replace(resolution=-RES), jnp.zeros(181), ANGLES, jnp.zeros(3)
            ),
            "score_grid.resolution must be a positive number, got -0.05",
        ),
        (
            lambda g: MATCHER.candidate_offsets(g.replace(resolution=0.0)),
            "score_grid.resolution must be a positive number, got 0.0",
        ),
        (
            lambda g: score_pyramid(g.replace(resolution=math.nan)),
            "score_grid.resolution must be finite, got nan",
        ),
        (
            lambda g: MATCHER.match_multi_resolution(
                score_pyramid(g, FACTOR).replace(factor=FACTOR + 1),
                jnp.zeros(181),
                ANGLES,
                jnp.zeros(3),
            ),
            r"pyramid.coarse must have shape \(83, 163\) .*, got \(82, 162\)",
        ),
        (
            lambda g: CorrelativeScanMatcher.create(window=(0.3, math.nan, 0.1)),
            r"window\[1\] must be finite, got nan",
        ),
        (
            lambda g: CorrelativeScanMatcher.create(window=(-0.3, 0.3, 0.1)),
            r"window\[0\] must be a non-negative number, got -0.3",
        ),
        (
            lambda g: CorrelativeScanMatcher.create(min_range=2.0, max_range=1.0),
            "min_range must be below max_range 1.0, got 2.0",
        ),
        (
            lambda g: local_score_grid(
                jnp.zeros((1, 181)),
                ANGLES,
                jnp.zeros((1, 3)),
                MODEL,
                SHAPE,
                RES,
                max_range=math.nan,
            ),
            "max_range must be finite, got nan",
        ),
        (
            lambda g: local_score_grid(
                jnp.zeros((1, 181)), ANGLES, jnp.zeros((1, 3)), MODEL, SHAPE, RES, min_range=-1.0
            ),
            "min_range must be a non-negative number, got -1.0",
        ),
        (
            lambda g: local_score_grid(
                jnp.zeros((1, 181)), ANGLES, jnp.zeros((1, 3)), MODEL, SHAPE, -RES
            ),
            "resolution must be a positive number, got -0.05",
        ),
        (
            lambda g: local_score_grid(
                jnp.zeros(181), ANGLES, jnp.zeros((1, 3)), MODEL, SHAPE, RES
            ),
            r"ranges must have shape \[K, B\]",
        ),
    ],
)
def test_bad_arguments_raise_one_line_errors(room, call, message):
    with pytest.raises(ValueError, match=message) as error:
        call(room)
    assert "\n" not in str(error.value)


def analytic_score_grid(segments, dtype=jnp.float32):
    """The likelihood field of the exact walls at the cell centres (no rasterisation)."""
    distance = jnp.asarray(np.minimum(segment_distance(cell_centres(), segments), 4.0), jnp.float32)
    outside = MODEL.log_density_of_distance(jnp.float32(4.0))
    cells = MODEL.log_density_of_distance(distance)
    return ScoreGrid(cells.astype(dtype), jnp.asarray(ORIGIN, dtype), outside.astype(dtype), RES)


@pytest.mark.slow
def test_refinement_reaches_sub_cell_accuracy(jitted):
    grid = analytic_score_grid(ROOM)
    matcher = MATCHER.replace(refine_steps=8)
    refined_match = jax.jit(lambda g, r, p: matcher.match(g, r, ANGLES, p))
    discrete_errors, refined_errors = [], []
    for truth, perturbation in zip(TRUTHS, PERTURBATIONS, strict=True):
        ranges = analytic_ranges(truth, ROOM).astype(np.float32)
        prior = (truth + perturbation).astype(np.float32)
        discrete = jitted["match"](grid, ranges, prior)
        refined = refined_match(grid, ranges, prior)
        # match = refine(discrete best): one definition, two routes.
        np.testing.assert_allclose(
            np.asarray(refined.pose),
            np.asarray(matcher.refine(grid, ranges, ANGLES, discrete.pose)),
            atol=1e-6,
        )
        for errors, pose in ((discrete_errors, discrete.pose), (refined_errors, refined.pose)):
            error = np.asarray(pose, np.float64) - truth
            errors.append([np.hypot(error[0], error[1]), abs(geometry.wrap_angle_np(error[2]))])
        # From four cells off, one candidate step at most.
        start = discrete.pose + jnp.array([4 * RES, 0.0, 0.0])
        moved = np.asarray(matcher.refine(grid, ranges, ANGLES, start) - start)
        np.testing.assert_allclose(moved[0], -RES, rtol=1e-4)
    discrete_errors, refined_errors = np.array(discrete_errors), np.array(refined_errors)
    assert refined_errors[:, 0].max() < 0.25 * RES, refined_errors
    assert refined_errors[:, 1].max() < 0.25 * STEP, refined_errors
    assert refined_errors.mean(axis=0)[0] < 0.5 * discrete_errors.mean(axis=0)[0]


@pytest.mark.slow
def test_refinement_gradient_matches_finite_differences():
    matcher = MATCHER.replace(refine_steps=4)
    truth = TRUTHS[0]
    rng = np.random.default_rng(2)
    with jax.enable_x64(True):
        grid = analytic_score_grid(ROOM, jnp.float64)
        ranges = jnp.asarray(analytic_ranges(truth, ROOM))  # every beam hits a wall
        angles = jnp.asarray(ANGLES, jnp.float64)
        start = jnp.asarray(truth + [0.02, -0.015, 0.006])
        weights = jnp.asarray([1.0, -2.0, 0.5])  # a scalar of all three pose components
        loss = jax.jit(lambda r, a: weights @ matcher.refine(grid, r, a, start))
        gradient = jax.jit(jax.grad(loss, argnums=(0, 1)))(ranges, angles)
        assert float(jnp.abs(gradient[0]).max()) > 1e-3  # the pose does depend on the ranges
        step = 1e-6
        for _ in range(3):
            dr, da = rng.normal(size=(2,) + ranges.shape) * [[1.0], [1e-2]]
            difference = (
                loss(ranges + step * dr, angles + step * da)
                - loss(ranges - step * dr, angles - step * da)
            ) / (2 * step)
            expected = gradient[0] @ dr + gradient[1] @ da
            np.testing.assert_allclose(float(difference), float(expected), rtol=1e-5, atol=1e-8)


def test_local_score_grid_matches_scipy_distance_transform():
    poses = TRUTHS[:2].astype(np.float32)
    ranges = np.stack([analytic_ranges(pose, ROOM) for pose in poses]).astype(np.float32)
    ranges[0, :5] = np.nan
    theta = poses[:, 2:].astype(np.float64) + ANGLES
    points = poses[:, None, :2] + ranges[..., None] * np.stack([np.cos(theta), np.sin(theta)], -1)
    cells = (points - np.asarray(ORIGIN[:2])) / RES
    # End points on a cell boundary (walls at whole cells) may floor either way in float32.
    fraction = cells - np.floor(cells)
    ranges[np.any((fraction < 1e-3) | (fraction > 1 - 1e-3), axis=-1)] = np.nan
    valid = np.isfinite(ranges)
    cells = np.floor(cells[valid]).astype(int)
    inside = (
        (cells[:, 0] >= 0)
        & (cells[:, 0] < SHAPE[1])
        & (cells[:, 1] >= 0)
        & (cells[:, 1] < SHAPE[0])
    )
    hits = np.zeros(SHAPE, bool)
    hits[cells[inside, 1], cells[inside, 0]] = True
    distance = np.minimum(ndimage.distance_transform_edt(~hits) * RES, 1.0).astype(np.float32)
    expected = MODEL.log_density_of_distance(jnp.asarray(distance))
    grid = local_score_grid(ranges, ANGLES, poses, MODEL, SHAPE, RES, center=(3.5, 1.5))
    np.testing.assert_allclose(np.asarray(grid.origin), ORIGIN, atol=1e-6)
    np.testing.assert_allclose(np.asarray(grid.cells), np.asarray(expected), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(float(grid.outside), float(MODEL.log_density_of_distance(1.0)))


@pytest.mark.parametrize("motion", [(0.25, 0.1, 0.05), (0.1, -0.2, -0.1), (0.3, 0.0, 0.0)])
def test_scan_to_scan_match_recovers_the_motion(jitted, motion):
    # The first scan, in its own frame, is the map; a one-cell kernel suits rasterised points.
    model = sensors.LikelihoodFieldModel.create(sigma=RES, max_range=MAX_RANGE)
    first, motion = TRUTHS[0], np.array(motion)
    ranges = analytic_ranges(first, ROOM)[None].astype(np.float32)
    previous = local_score_grid(ranges, ANGLES, np.zeros((1, 3)), model, SHAPE, RES, (2.0, 0.0))
    second = np.asarray(geometry.compose(jnp.asarray(first), jnp.asarray(motion)), np.float64)
    ranges = analytic_ranges(second, ROOM).astype(np.float32)
    prior = (motion + [-0.13, 0.11, -0.06]).astype(np.float32)
    for name in ("match", "fast"):
        match = jitted[name](previous, ranges, prior)
        error = np.asarray(match.pose) - motion
        assert not bool(match.no_match)
        assert np.all(np.abs(error[:2]) <= RES + 1e-4) and abs(error[2]) <= STEP + 1e-4, error


@pytest.mark.slow
def test_intel_scans_match_the_corrected_poses(data_subdir):
    log_path, map_path = io.carmen_paths("intel", data_subdir("carmen"))
    log = io.load_carmen(log_path)
    score = map_score_grid(maps.OccupancyGrid.from_ros_yaml(map_path), MODEL)
    matcher = CorrelativeScanMatcher.create(window=(0.5, 0.5, math.radians(10.0)))
    scans = np.array([100, 101, 400, 401, 700, 701])
    # Priors: the previous corrected pose moved by the (honest) wheel-odometry increment.
    priors = geometry.compose(
        jnp.asarray(log.poses[scans - 1]), jnp.asarray(log.odometry_increments[scans])
    )
    match = jax.jit(jax.vmap(lambda r, p: matcher.match(score, r, log.beam_angles, p)))(
        jnp.asarray(log.ranges[scans]), priors
    )
    assert not bool(match.no_match.any())
    error = np.asarray(match.pose, np.float64) - log.poses[scans]
    assert np.hypot(error[:, 0], error[:, 1]).max() < 0.1, error
    assert np.abs(geometry.wrap_angle_np(error[:, 2])).max() < math.radians(2.0), error
    # Relative pose of each consecutive pair against the corrected one.
    found = geometry.relative_pose(match.pose[0::2], match.pose[1::2])
    truth = geometry.relative_pose(
        jnp.asarray(log.poses[scans[0::2]]), jnp.asarray(log.poses[scans[1::2]])
    )
    assert np.abs(np.asarray(found - truth)[:, :2]).max() < 0.1


def test_large_windows_are_scored_a_few_headings_at_a_time(room, room_grid, jitted, monkeypatch):
    ranges, priors = scans_and_priors(room_grid)
    whole = jitted["volume"](room, ranges[0], priors[0])
    # Four headings per batch: 13 headings give three batches and a remainder of one.
    monkeypatch.setattr(scan_matching, "_MAX_GATHER", 4 * 13 * 13 * len(ANGLES))
    chunked = jax.jit(lambda g, r, p: MATCHER.score_volume(g, r, ANGLES, p))(
        room, ranges[0], priors[0]
    )
    np.testing.assert_allclose(np.asarray(chunked), np.asarray(whole), rtol=1e-6)


def test_end_points_far_off_the_low_side_score_outside():
    """A beam ending 30 rows below row 0 (beyond the padding) reads ``outside`` at every
    candidate, not cells from the far side of the grid."""
    cells = jnp.arange(100 * 100, dtype=jnp.float32).reshape(100, 100) / 1e4  # all > outside
    grid = ScoreGrid(cells, jnp.zeros(3), jnp.float32(-5.0), 0.05)
    matcher = CorrelativeScanMatcher.create(window=(0.1, 0.1, 0.0), min_points=1)
    for angle, prior in ((-np.pi / 2, [2.5, 0.5, 0.0]), (np.pi, [0.5, 2.5, 0.0])):
        volume = matcher.score_volume(grid, jnp.array([2.0]), jnp.array([angle]), jnp.array(prior))
        np.testing.assert_array_equal(np.asarray(volume), -5.0)
