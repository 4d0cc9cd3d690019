"""Wall lines from laser scans (seed 003, section 2) against analytic corridors, NumPy SVD,
scipy minimisation of the paper's error (2.2) and a NumPy Hough accumulator."""

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import optimize

from jaxloc import geometry, solvers

NUM_BEAMS = 361
MAX_RANGE = 8.0
NOISE = 0.01  # 1 cm Gaussian range noise
CORRIDOR_WIDTH = 2.0
END_WALL = 4.0  # metres ahead of the robot along the corridor
TRIALS = 50


def beam_angles(field_of_view_deg):
    """361 beams: SICK-like 0.5 degree steps over 180 degrees, or 360 degrees evenly."""
    if field_of_view_deg >= 360.0:
        return -np.pi + 2.0 * np.pi * np.arange(NUM_BEAMS) / NUM_BEAMS
    half = np.deg2rad(field_of_view_deg) / 2
    return np.linspace(-half, half, NUM_BEAMS)


def corridor_walls(distance, heading):
    """True walls in the sensor frame, normal form (a, c): left wall, right wall, end wall.

    The robot stands at the world origin with ``heading``; the corridor runs along the
    world x axis with the left wall at y = ``distance`` and the end wall at x = END_WALL.
    """
    world = [(np.pi / 2, distance), (-np.pi / 2, CORRIDOR_WIDTH - distance), (0.0, END_WALL)]
    return [(float(np.angle(np.exp(1j * (a - heading)))), c) for a, c in world]


def corridor_scan(rng, distance, heading, angles, clutter=0.0):
    """Ray-wall intersections with Gaussian range noise; beyond MAX_RANGE is no return."""
    ranges = np.full(angles.shape, np.inf)
    for a, c in corridor_walls(distance, heading):
        along_normal = np.cos(angles - a)
        with np.errstate(divide="ignore"):
            hit = np.where(along_normal > 1e-9, c / along_normal, np.inf)
        ranges = np.minimum(ranges, hit)
    ranges = ranges + NOISE * rng.standard_normal(angles.shape)
    if clutter > 0.0:
        # People, chairs, boxes: short returns anywhere in front of the walls.
        hit = rng.uniform(size=angles.shape) < clutter
        ranges = np.where(
            hit, rng.uniform(0.2, 0.9, angles.shape) * np.minimum(ranges, 6.0), ranges
        )
    ranges[ranges > MAX_RANGE] = np.inf
    return ranges


def angle_error(a, b):
    return np.abs(np.angle(np.exp(1j * (np.asarray(a) - np.asarray(b)))))


def match_wall(lines, wall):
    """Index of the valid fitted line nearest to the true wall ``(a, c)`` per scan."""
    a, c = wall
    cost = angle_error(np.asarray(lines.angle), a) + np.abs(np.asarray(lines.offset) - c)
    cost = np.where(np.asarray(lines.valid), cost, np.inf)
    return np.argmin(cost, axis=-1)


def numpy_total_least_squares(points):
    """Line normal = right singular vector of the centred points with the smaller value."""
    points = np.asarray(points, np.float64)
    centroid = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centroid)
    normal = vt[-1]
    offset = normal @ centroid
    if offset < 0:
        normal, offset = -normal, -offset
    return math.atan2(normal[1], normal[0]), offset


@pytest.fixture(scope="module")
def fit():
    return jax.jit(solvers.fit_wall_lines)


@pytest.fixture(scope="module")
def hough():
    return jax.jit(functools.partial(solvers.hough_lines, max_lines=10))


@pytest.fixture(scope="module")
def fit_batch():
    return jax.jit(jax.vmap(solvers.fit_wall_lines))


CONFIGS = [
    (fov, distance, heading)
    for fov in (180.0, 360.0)
    for distance in (0.5, 1.0, 1.5)
    for heading in (-30.0, -10.0, 0.0, 5.0, 20.0, 40.0)
]


@pytest.fixture(scope="module")
def corridor_scans():
    """TRIALS seeded scans per configuration: ranges and beam angles ``[configs, T, P]``."""
    rng = np.random.default_rng(2007)
    ranges, angles = [], []
    for fov, distance, heading in CONFIGS:
        beams = beam_angles(fov)
        ranges.append(
            [corridor_scan(rng, distance, np.deg2rad(heading), beams) for _ in range(TRIALS)]
        )
        angles.append(np.broadcast_to(beams, (TRIALS, NUM_BEAMS)))
    return np.asarray(ranges, np.float32), np.asarray(angles, np.float32)


@pytest.fixture(scope="module")
def corridor_results(fit_batch, corridor_scans):
    """One vmapped call over every configuration x TRIALS scans, as NumPy arrays."""
    ranges, angles = (jnp.asarray(x.reshape(-1, NUM_BEAMS)) for x in corridor_scans)
    lines = jax.tree_util.tree_map(np.asarray, fit_batch(ranges, angles))
    shape = (len(CONFIGS), TRIALS)
    return jax.tree_util.tree_map(lambda x: x.reshape(shape + x.shape[1:]), lines)


@pytest.mark.slow
def test_corridor_heading_and_offset_accuracy(corridor_results):
    """The paper's claim at a realistic noise: heading error < 0.3 deg, offset < 1 cm."""
    worst_heading, worst_offset, worst_end = 0.0, 0.0, 0.0
    print("\nfov  dist  heading | wall at dist: max/p95 heading err (deg), max/p95 offset err (cm)")
    for index, (fov, distance, heading_deg) in enumerate(CONFIGS):
        lines = jax.tree_util.tree_map(lambda x, i=index: x[i], corridor_results)
        heading = np.deg2rad(heading_deg)
        walls = corridor_walls(distance, heading)
        rows = np.arange(TRIALS)
        for wall_index, wall in enumerate(walls):
            k = match_wall(lines, wall)
            assert lines.valid[rows, k].all(), (fov, distance, heading_deg, wall_index)
            heading_error = np.rad2deg(angle_error(lines.angle[rows, k], wall[0]))
            offset_error = 100.0 * np.abs(lines.offset[rows, k] - wall[1])
            if wall_index == 2:
                # The end wall, 4 m ahead and 2 m wide, is noise-limited at about
                # 0.13 deg (1 sigma): a looser bound; the claim is about the side walls.
                assert heading_error.max() < 0.8 and offset_error.max() < 1.0
                worst_end = max(worst_end, heading_error.max())
                continue
            assert heading_error.max() < 0.3, (fov, distance, heading_deg, wall_index)
            assert offset_error.max() < 1.0, (fov, distance, heading_deg, wall_index)
            worst_heading = max(worst_heading, heading_error.max())
            worst_offset = max(worst_offset, offset_error.max())
        # The wall at `distance` through the corridor helper: heading and distance.
        k = match_wall(lines, walls[0])
        robot_heading, wall_distance = solvers.wall_heading_and_distance(
            lines.angle[rows, k], lines.offset[rows, k], reference_heading=heading
        )
        heading_error = np.rad2deg(angle_error(np.asarray(robot_heading), heading))
        offset_error = 100.0 * np.abs(np.asarray(wall_distance) - distance)
        assert heading_error.max() < 0.3 and offset_error.max() < 1.0
        print(
            f"{fov:4.0f} {distance:5.1f} {heading_deg:7.1f} | "
            f"{heading_error.max():.3f} / {np.percentile(heading_error, 95):.3f} deg, "
            f"{offset_error.max():.3f} / {np.percentile(offset_error, 95):.3f} cm"
        )
    print(
        f"worst over both side walls: heading {worst_heading:.3f} deg, "
        f"offset {worst_offset:.3f} cm; end wall heading {worst_end:.3f} deg"
    )
    # Every corridor scan shows exactly its three walls (no duplicate or ghost line).
    assert (corridor_results.valid.sum(axis=-1) == 3).all()


@pytest.mark.slow
def test_outputs_follow_the_convention(corridor_results):
    lines = corridor_results
    valid = lines.valid
    assert (lines.offset[valid] > 0).all()
    assert (lines.angle > -np.pi).all() and (lines.angle <= np.pi).all()
    assert (lines.rms[valid] > 0.3 * NOISE).all() and (lines.rms[valid] < 3 * NOISE).all()
    assert (lines.num_inliers == lines.inliers.sum(axis=-1)).all()
    # Disjoint inlier sets, valid lines first and in decreasing size.
    assert (lines.inliers.sum(axis=-2) <= 1).all()
    assert (np.diff(lines.valid.astype(int), axis=-1) <= 0).all()
    assert (np.diff(lines.num_inliers, axis=-1) <= 0).all()
    # Invalid slots are zero-filled.
    for field in (lines.angle, lines.offset, lines.rms, lines.num_inliers):
        assert (field[~valid] == 0).all()
    assert not lines.inliers[~valid].any()


def test_normal_points_from_sensor_to_wall(fit):
    rng = np.random.default_rng(3)
    angles = beam_angles(360.0)
    ranges = corridor_scan(rng, 0.7, 0.3, angles)
    lines = fit(jnp.asarray(ranges, jnp.float32), jnp.asarray(angles, jnp.float32))
    points = np.stack([ranges * np.cos(angles), ranges * np.sin(angles)], axis=-1)
    for k in np.nonzero(np.asarray(lines.valid))[0]:
        normal = np.array([np.cos(lines.angle[k]), np.sin(lines.angle[k])])
        along_normal = points[np.asarray(lines.inliers[k])] @ normal
        # Every inlier lies beyond the sensor along the normal, at distance ~ offset.
        assert (along_normal > 0).all()
        np.testing.assert_allclose(along_normal.mean(), float(lines.offset[k]), atol=1e-4)


def random_wall_points(rng, num_points=80, noise=NOISE):
    """Beams hitting one wall (a, c) with range noise; (ranges, angles, a, c)."""
    a = rng.uniform(-np.pi, np.pi)
    c = rng.uniform(0.3, 3.0)
    angles = a + rng.uniform(-1.2, 1.2, num_points)
    ranges = c / np.cos(angles - a) + noise * rng.standard_normal(num_points)
    return ranges, angles, a, c


@pytest.fixture(scope="module")
def fit_line():
    return jax.jit(solvers.fit_line)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_least_squares_matches_svd_scipy_and_grid(fit_line, seed):
    rng = np.random.default_rng(seed)
    ranges, angles, _, _ = random_wall_points(rng)
    inliers = rng.uniform(size=ranges.shape) < 0.8
    angle, offset, rms = fit_line(
        jnp.asarray(ranges, jnp.float32), jnp.asarray(angles, jnp.float32), jnp.asarray(inliers)
    )
    r, phi = ranges[inliers], angles[inliers]
    points = np.stack([r * np.cos(phi), r * np.sin(phi)], axis=-1)

    # NumPy SVD: the principal-axis (total least squares) line.
    svd_angle, svd_offset = numpy_total_least_squares(points)
    assert angle_error(float(angle), svd_angle) < 2e-5
    assert abs(float(offset) - svd_offset) < 2e-5

    # scipy: minimise the paper's delta = sum (R cos(a - phi) - c)^2 directly.
    delta = lambda p: np.sum((r * np.cos(p[0] - phi) - p[1]) ** 2)
    start = np.array([svd_angle + 0.05, svd_offset + 0.05])
    result = optimize.minimize(delta, start, method="Nelder-Mead", options={"xatol": 1e-10})
    best_angle, best_offset = result.x
    if best_offset < 0:
        best_angle, best_offset = best_angle + np.pi, -best_offset
    assert angle_error(float(angle), best_angle) < 5e-5
    assert abs(float(offset) - best_offset) < 5e-5

    # Brute force: on a fine grid of a (c at its optimum n . centroid) none does better.
    grid = float(angle) + np.linspace(-0.01, 0.01, 2001)
    centroid = points.mean(axis=0)
    grid_delta = [delta((g, centroid @ np.array([np.cos(g), np.sin(g)]))) for g in grid[::-1]]
    ours = delta((float(angle), float(offset)))
    assert ours <= min(grid_delta) * (1 + 1e-4)
    np.testing.assert_allclose(float(rms), math.sqrt(ours / len(r)), rtol=1e-3)


def test_residuals_and_inliers_match_numpy():
    rng = np.random.default_rng(6)
    ranges, angles, a, c = random_wall_points(rng, 40, noise=0.05)
    ranges[:3] = [np.inf, np.nan, -1.0]
    mask = np.arange(40) % 7 != 0
    line_angle = np.array([a, a + 0.3], np.float32)
    line_offset = np.array([c, c + 0.1], np.float32)
    args = [jnp.asarray(x, jnp.float32) for x in (ranges, angles, line_angle, line_offset)]
    residuals = np.asarray(solvers.line_residuals(*args))
    inliers = np.asarray(solvers.assign_inliers(*args, jnp.asarray(mask), inlier_threshold=0.04))
    usable = np.isfinite(ranges) & (ranges > 0)
    safe = np.where(usable, ranges, 0.0)
    expected = safe[None] * np.cos(line_angle[:, None] - angles[None]) - line_offset[:, None]
    np.testing.assert_allclose(residuals, expected, atol=1e-5)
    # Away from the threshold, the inliers are exactly the near, usable, unmasked beams.
    clear = np.abs(np.abs(expected) - 0.04) > 1e-4
    reference = (np.abs(expected) <= 0.04) & (usable & mask)[None]
    np.testing.assert_array_equal(inliers[clear], reference[clear])
    assert inliers[0].sum() > 10
    points = np.asarray(solvers.scan_points(args[0], args[1]))
    np.testing.assert_array_equal(points[:3], 0.0)
    np.testing.assert_allclose(points[3:, 0], ranges[3:] * np.cos(angles[3:]), rtol=1e-5, atol=1e-6)


def test_fitted_lines_are_least_squares_on_their_inliers(corridor_scans, corridor_results):
    """Each returned line is the NumPy SVD solution on its own returned inliers."""
    ranges, angles = (x.reshape(-1, NUM_BEAMS).astype(np.float64) for x in corridor_scans)
    lines = jax.tree_util.tree_map(lambda x: x.reshape((-1,) + x.shape[2:]), corridor_results)
    points = np.stack([ranges * np.cos(angles), ranges * np.sin(angles)], axis=-1)
    checked = 0
    for scan in np.random.default_rng(5).choice(len(ranges), 40, replace=False):
        for k in np.nonzero(lines.valid[scan])[0]:
            svd_angle, svd_offset = numpy_total_least_squares(points[scan][lines.inliers[scan, k]])
            assert angle_error(lines.angle[scan, k], svd_angle) < 2e-5
            assert abs(lines.offset[scan, k] - svd_offset) < 2e-5
            checked += 1
    assert checked >= 100


@pytest.mark.slow
def test_jit_and_vmap_match_single_calls(fit, fit_batch):
    rng = np.random.default_rng(11)
    beams = beam_angles(180.0)
    ranges = np.stack(
        [corridor_scan(rng, d, h, beams) for d, h in [(0.5, 0.1), (1.2, -0.4), (1.5, 0.7)]]
    )
    ranges[2, :352] = np.inf  # nine beams left: fewer than min_points
    ranges = jnp.asarray(ranges, jnp.float32)
    angles = jnp.broadcast_to(jnp.asarray(beams, jnp.float32), ranges.shape)
    batched = fit_batch(ranges, angles)
    for i in range(ranges.shape[0]):
        single = fit(ranges[i], angles[i])
        np.testing.assert_array_equal(batched.valid[i], single.valid)
        np.testing.assert_array_equal(batched.inliers[i], single.inliers)
        np.testing.assert_array_equal(batched.num_inliers[i], single.num_inliers)
        for name in ("angle", "offset", "rms"):
            np.testing.assert_allclose(getattr(batched, name)[i], getattr(single, name), atol=2e-5)
    # The batched (GPU-style) and looped (CPU) forms of the vmap agree.
    vectorized = jax.jit(
        jax.vmap(functools.partial(solvers.fit_wall_lines, batching="vectorized"))
    )(ranges, angles)
    np.testing.assert_array_equal(vectorized.inliers, batched.inliers)
    np.testing.assert_allclose(vectorized.offset, batched.offset, atol=2e-5)
    assert not bool(batched.valid[2].any())


@pytest.mark.slow
def test_too_few_points_are_invalid_without_nan(fit, hough):
    beams = jnp.asarray(beam_angles(180.0), jnp.float32)
    rng = np.random.default_rng(4)
    wall = corridor_scan(rng, 1.0, 0.0, beam_angles(180.0))
    few = np.full(NUM_BEAMS, np.inf)
    few[200:209] = wall[200:209]  # nine collinear points < min_points = 10
    cases = {
        "nine points": few,
        "no return": np.full(NUM_BEAMS, np.inf),
        "all NaN": np.full(NUM_BEAMS, np.nan),
        "zeros and negatives": np.where(np.arange(NUM_BEAMS) % 2 == 0, 0.0, -1.0),
    }
    for name, ranges in cases.items():
        lines = fit(jnp.asarray(ranges, jnp.float32), beams)
        assert not bool(lines.valid.any()), name
        for leaf in jax.tree_util.tree_leaves(lines):
            assert np.isfinite(np.asarray(leaf, np.float64)).all(), name
        assert float(jnp.abs(lines.angle).sum() + lines.offset.sum() + lines.rms.sum()) == 0.0
    # The same nine points with a lower min_points make a line; a masked-out scan none.
    lines = jax.jit(functools.partial(solvers.fit_wall_lines, min_points=5))(
        jnp.asarray(few, jnp.float32), beams
    )
    assert int(lines.valid.sum()) == 1 and int(lines.num_inliers[0]) == 9
    lines = fit(jnp.asarray(wall, jnp.float32), beams, jnp.zeros(NUM_BEAMS, bool))
    assert not bool(lines.valid.any())
    peaks = hough(jnp.full(NUM_BEAMS, jnp.inf), beams)
    assert not bool(peaks.valid.any()) and np.isfinite(np.asarray(peaks.angle)).all()


@pytest.mark.slow
def test_clutter_and_bad_readings_do_not_break_the_fit(fit_batch):
    rng = np.random.default_rng(21)
    beams = beam_angles(180.0)
    settings = [(d, np.deg2rad(h)) for d in (0.5, 1.0, 1.5) for h in (-20.0, 10.0)]
    ranges, truth = [], []
    for distance, heading in settings:
        for _ in range(20):
            scan = corridor_scan(rng, distance, heading, beams, clutter=0.15)
            bad = rng.choice(NUM_BEAMS, 10, replace=False)
            scan[bad[:4]], scan[bad[4:7]], scan[bad[7:]] = np.nan, 0.0, -2.0
            ranges.append(scan)
            truth.append(corridor_walls(distance, heading))
    ranges = jnp.asarray(np.stack(ranges), jnp.float32)
    angles = np.broadcast_to(beams, ranges.shape).copy()
    angles[:, 17] = np.nan  # a corrupt beam angle
    lines = fit_batch(ranges, jnp.asarray(angles, jnp.float32))
    lines = jax.tree_util.tree_map(np.asarray, lines)
    for leaf in jax.tree_util.tree_leaves(lines):
        assert np.isfinite(leaf.astype(np.float64)).all()
    heading_errors, offset_errors = [], []
    for i, walls in enumerate(truth):
        one = jax.tree_util.tree_map(lambda x, i=i: x[i], lines)
        for wall in walls[:2]:  # the two side walls
            k = match_wall(one, wall)
            assert one.valid[k]
            heading_errors.append(np.rad2deg(angle_error(one.angle[k], wall[0])))
            offset_errors.append(100.0 * abs(one.offset[k] - wall[1]))
    print(
        f"\nwith 15% clutter: max heading err {max(heading_errors):.3f} deg, "
        f"max offset err {max(offset_errors):.3f} cm"
    )
    assert max(heading_errors) < 0.3 and max(offset_errors) < 1.0


def numpy_hough(ranges, angles, num_angles, num_offsets, max_offset):
    ranges = np.where(np.isfinite(ranges), ranges, 0.0)
    x, y = ranges * np.cos(angles), ranges * np.sin(angles)
    normals = np.arange(num_angles, dtype=np.float32) * np.float32(np.pi / num_angles)
    offsets = np.cos(normals)[:, None] * x[None] + np.sin(normals)[:, None] * y[None]
    bins = np.floor((offsets + max_offset) / (2 * max_offset / num_offsets)).astype(int)
    votes = np.zeros((num_angles, num_offsets), int)
    rows = np.broadcast_to(np.arange(num_angles)[:, None], bins.shape)
    inside = (ranges > 0)[None] & (bins >= 0) & (bins < num_offsets)
    np.add.at(votes, (rows[inside], bins[inside]), 1)
    return votes


def test_hough_accumulator_matches_numpy_and_vmaps():
    rng = np.random.default_rng(8)
    beams = beam_angles(360.0)
    scans = np.stack([corridor_scan(rng, 0.8, h, beams) for h in (0.0, 0.6)]).astype(np.float32)
    angles = jnp.asarray(beams, jnp.float32)
    accumulate = functools.partial(
        solvers.hough_accumulator, num_angles=90, num_offsets=100, max_offset=5.0
    )
    batched = np.asarray(jax.jit(jax.vmap(accumulate, in_axes=(0, None)))(scans, angles))
    for i in range(2):
        votes = np.asarray(accumulate(jnp.asarray(scans[i]), angles))
        np.testing.assert_array_equal(batched[i], votes)
        reference = numpy_hough(scans[i].astype(np.float64), beams, 90, 100, 5.0)
        # Points on a bin edge may round into the neighbouring bin in float32.
        assert np.abs(votes - reference).sum() <= 0.002 * reference.sum()
        assert abs(int(votes.sum()) - int(reference.sum())) <= 2


def test_hough_lines_find_the_walls_with_suppression(hough):
    rng = np.random.default_rng(9)
    beams = beam_angles(360.0)
    heading = np.deg2rad(12.0)
    ranges = corridor_scan(rng, 1.0, heading, beams)
    # The near walls' vote spread leaves ghost peaks just outside the window (at
    # +-6 degrees here), so the 4 m end wall is only about the ninth peak.
    peaks = hough(jnp.asarray(ranges, jnp.float32), jnp.asarray(beams, jnp.float32))
    angle, offset, votes = (np.asarray(x) for x in (peaks.angle, peaks.offset, peaks.votes))
    assert (np.diff(votes) <= 0).all() and peaks.valid[:3].all()
    for wall_angle, wall_offset in corridor_walls(1.0, heading):
        close = (angle_error(angle, wall_angle) <= np.deg2rad(1.5)) & (
            np.abs(offset - wall_offset) <= 0.1
        )
        assert close[peaks.valid].any(), (wall_angle, wall_offset)
    # No two valid peaks inside one suppression window, across the a = 0 / pi wrap too:
    # compare in the accumulator's own parametrisation, a in [0, pi) and a signed offset.
    in_half_turn = np.mod(angle, 2 * np.pi) < np.pi
    signed_angle = np.mod(angle, np.pi)
    signed_offset = np.where(in_half_turn, offset, -offset)
    found = np.nonzero(np.asarray(peaks.valid))[0]
    for i in found:
        for j in found[found < i]:
            step = signed_angle[i] - signed_angle[j]
            other = signed_offset[j]
            if abs(step) > np.pi / 2:
                step, other = step - np.pi * np.sign(step), -other
            assert abs(step) > np.deg2rad(5.0) or abs(signed_offset[i] - other) > 0.2


def test_frames_round_trip_and_match_transformed_points():
    rng = np.random.default_rng(12)
    angle = jnp.asarray(rng.uniform(-np.pi, np.pi, 5), jnp.float32)
    offset = jnp.asarray(rng.uniform(0.1, 4.0, 5), jnp.float32)
    pose = jnp.asarray([1.3, -0.7, 2.4], jnp.float32)
    world_angle, world_offset = solvers.lines_to_world(angle, offset, pose)
    assert (np.asarray(world_offset) >= 0).all()
    back_angle, back_offset = solvers.lines_to_sensor(world_angle, world_offset, pose)
    np.testing.assert_allclose(angle_error(back_angle, angle), 0.0, atol=1e-5)
    np.testing.assert_allclose(back_offset, offset, atol=1e-5)
    # Two points on each sensor-frame line, mapped by the pose, lie on the world line.
    normal = jnp.stack([jnp.cos(angle), jnp.sin(angle)], axis=-1)
    along = jnp.stack([-jnp.sin(angle), jnp.cos(angle)], axis=-1)
    for t in (-2.0, 3.0):
        points = geometry.transform_points(pose, offset[:, None] * normal + t * along)
        on_line = points[:, 0] * jnp.cos(world_angle) + points[:, 1] * jnp.sin(world_angle)
        np.testing.assert_allclose(on_line, world_offset, atol=1e-5)
    # Under jit and vmap over poses.
    poses = jnp.asarray(rng.normal(size=(4, 3)), jnp.float32)
    batched = jax.jit(jax.vmap(solvers.lines_to_world, in_axes=(None, None, 0)))(
        angle, offset, poses
    )
    np.testing.assert_allclose(
        batched[1][2], solvers.lines_to_world(angle, offset, poses[2])[1], atol=1e-5
    )


@pytest.mark.parametrize("heading_deg", [-170.0, -60.0, 0.0, 25.0, 89.0, 135.0])
def test_heading_and_distance_from_corridor_walls(heading_deg):
    heading = np.deg2rad(heading_deg)
    for wall_angle, wall_offset in corridor_walls(0.8, heading)[:2]:
        angle, offset = solvers.normalize_lines(jnp.float32(wall_angle), jnp.float32(wall_offset))
        modulo_pi, distance = solvers.wall_heading_and_distance(angle, offset)
        assert -np.pi / 2 <= float(modulo_pi) <= np.pi / 2
        assert angle_error(2 * float(modulo_pi), 2 * heading) < 1e-5
        resolved, _ = solvers.wall_heading_and_distance(
            angle, offset, reference_heading=heading + 0.4
        )
        assert angle_error(float(resolved), heading) < 1e-5
        assert abs(float(distance) - wall_offset) < 1e-6


def test_normalize_lines_convention():
    angle, offset = solvers.normalize_lines(
        jnp.asarray([0.0, 0.5, -3.0, np.pi, -np.pi, 7.0]),
        jnp.asarray([-1.0, 2.0, -0.5, 1.0, 1.0, 1.0]),
    )
    np.testing.assert_allclose(offset, [1.0, 2.0, 0.5, 1.0, 1.0, 1.0])
    np.testing.assert_allclose(
        angle, [np.pi, 0.5, -3.0 + np.pi, np.pi, np.pi, 7.0 - 2 * np.pi], atol=1e-6
    )


@pytest.mark.slow
def test_gradients_match_finite_differences(fit):
    """(a, c) are differentiable in the ranges with the inliers held fixed."""
    rng = np.random.default_rng(13)
    ranges, angles, _, _ = random_wall_points(rng, 60)
    ranges = jnp.asarray(ranges, jnp.float32)
    angles = jnp.asarray(angles, jnp.float32)
    inliers = jnp.ones(ranges.shape, bool)

    @jax.jit
    def line(r):
        angle, offset, rms = solvers.fit_line(r, angles, inliers)
        return jnp.stack([jnp.sin(angle), offset, rms])

    direction = jnp.asarray(rng.normal(size=ranges.shape), jnp.float32)
    _, tangent = jax.jit(lambda r, d: jax.jvp(line, (r,), (d,)))(ranges, direction)
    eps = 1e-3
    finite = (line(ranges + eps * direction) - line(ranges - eps * direction)) / (2 * eps)
    np.testing.assert_allclose(tangent, finite, rtol=2e-2, atol=1e-4)

    # Through the whole pipeline: the same gradient as fit_line on the returned inliers.
    beams = jnp.asarray(beam_angles(180.0), jnp.float32)
    scan = jnp.asarray(corridor_scan(rng, 1.0, 0.2, beam_angles(180.0)), jnp.float32)
    lines = fit(scan, beams)
    pipeline = jax.jit(jax.grad(lambda r: fit(r, beams).offset[0]))(scan)
    direct = jax.jit(jax.grad(lambda r: solvers.fit_line(r, beams, lines.inliers[0])[1]))(scan)
    assert np.isfinite(np.asarray(pipeline)).all()
    np.testing.assert_allclose(pipeline, direct, atol=1e-6)


def test_bad_input_raises_value_errors():
    ranges = jnp.ones(10)
    angles = jnp.linspace(-1.0, 1.0, 10)
    fit = solvers.fit_wall_lines
    bad_calls = {
        "ranges": lambda: fit(jnp.ones((2, 10)), jnp.ones((2, 10))),
        "beam_angles": lambda: fit(ranges, jnp.ones(9)),
        "mask must have": lambda: fit(ranges, angles, jnp.ones(9, bool)),
        "mask must be boolean": lambda: fit(ranges, angles, jnp.ones(10)),
        "num_angles": lambda: fit(ranges, angles, num_angles=0),
        "num_offsets": lambda: fit(ranges, angles, num_offsets=-3),
        "max_offset": lambda: fit(ranges, angles, max_offset=0.0),
        "max_lines": lambda: fit(ranges, angles, max_lines=0),
        "min_points": lambda: fit(ranges, angles, min_points=1),
        "inlier_threshold": lambda: fit(ranges, angles, inlier_threshold=-0.1),
        "num_iterations": lambda: fit(ranges, angles, num_iterations=0),
        "num_candidates": lambda: fit(ranges, angles, max_lines=4, num_candidates=2),
        "suppression_offset": lambda: fit(ranges, angles, suppression_offset=float("nan")),
        "max_lines must be an integer": lambda: fit(ranges, angles, max_lines=2.5),
        "Python number": lambda: jax.jit(lambda t: fit(ranges, angles, inlier_threshold=t))(0.1),
        "inliers": lambda: solvers.fit_line(ranges, angles, jnp.ones(3, bool)),
        "pose": lambda: solvers.lines_to_world(angles, ranges, jnp.zeros((2, 3))),
        "batching": lambda: fit(ranges, angles, batching="gpu"),
        "min_votes": lambda: solvers.hough_lines(ranges, angles, min_votes=0),
    }
    for field, call in bad_calls.items():
        with pytest.raises(ValueError, match=field.split()[0]) as error:
            call()
        assert field in str(error.value), (field, str(error.value))
