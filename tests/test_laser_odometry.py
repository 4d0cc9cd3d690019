"""Laser odometry (jaxloc.solvers.laser_odometry): known motions in a ray-cast room, a Python
loop of single scan matches against local grids built step by step, featureless scans, vmap
over logs, and CARMEN intel scan pairs against the corrected poses."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxloc import geometry, io, maps, sim
from jaxloc.solvers import (
    LaserOdometry,
    better_matches,
    local_score_grid,
    relative_pose_errors,
    score_pyramid,
)

RES = 0.05
STEP = math.radians(1.0)
REACH = 8.0
ANGLES = np.asarray(sim.laser_beam_angles(181))
# Searches: around the wheel increment, and around zero motion where it is missing.
WINDOW = (0.25, 0.25, 0.15)
WIDE = (0.6, 0.6, 0.35)
# True motions (frame of the previous scan) and the wheel odometry's errors on them.
MOTIONS = np.array(
    [
        [0.0, 0.0, 0.0],
        [0.30, 0.05, 0.10],
        [0.25, -0.08, -0.12],
        [0.35, 0.00, 0.05],
        [0.20, 0.10, 0.20],
        [0.30, -0.05, -0.08],
        [0.15, 0.02, 0.30],
        [0.30, 0.04, -0.05],
    ]
)
WHEEL_ERRORS = np.array(
    [
        [0.0, 0.0, 0.0],
        [0.12, -0.08, 0.06],
        [-0.15, 0.10, -0.09],
        [0.08, 0.14, 0.10],
        [-0.10, -0.12, -0.05],
        [0.05, 0.05, 0.12],
        [-0.12, 0.09, -0.11],
        [0.14, -0.10, 0.04],
    ]
)
MISSING = np.array([False, False, False, True, False, False, True, False])
START = np.array([1.2, 1.1, 0.3])


def room():
    """A 7 m x 5 m room with a box, a pillar and a wall stub (5 cm cells)."""
    data = np.zeros((100, 140), np.int8)
    data[[0, -1], :] = 100
    data[:, [0, -1]] = 100
    data[30:48, 60:70] = 100
    data[70:76, 25:31] = 100
    data[60:, 100:103] = 100
    data[:25, 110:113] = 100
    return maps.OccupancyGrid.create(data, resolution=RES)


def simulated_log(motions=MOTIONS):
    truth = io.chain_increments(START, motions).astype(np.float32)
    ranges = maps.raycast(room(), jnp.asarray(truth), ANGLES, REACH)
    ranges = np.where(np.asarray(ranges) < REACH, np.asarray(ranges), np.inf).astype(np.float32)
    wheel = (motions + WHEEL_ERRORS).astype(np.float32)
    # Where odometry is missing, the increments hold garbage far outside the window.
    wheel[MISSING] = [1.0, -1.0, 0.6]
    return truth, ranges, wheel


def odometry(num_previous=1, **options):
    return LaserOdometry.create(WINDOW, WIDE, reach=REACH, num_previous=num_previous, **options)


@pytest.fixture(scope="module")
def run():
    """``run(odometry, ranges, wheel, missing)``, jitted once per odometry configuration."""
    return jax.jit(lambda o, r, w, m: o.match_log(r, ANGLES, w, m))


@pytest.mark.slow
@pytest.mark.parametrize("num_previous", [1, 3])
def test_recovers_known_motions_from_simulated_scans(run, num_previous):
    truth, ranges, wheel = simulated_log()
    found = run(odometry(num_previous), ranges, wheel, MISSING)
    assert not bool(found.no_match.any())
    np.testing.assert_array_equal(np.asarray(found.wide), MISSING)
    error = np.asarray(found.increments, np.float64) - MOTIONS
    assert np.all(np.abs(error[:, :2]) <= RES + 1e-4), error
    assert np.all(np.abs(geometry.wrap_angle_np(error[:, 2])) <= 1.5 * STEP), error
    errors = np.asarray(relative_pose_errors(found.increments, truth))
    wheel_errors = np.asarray(relative_pose_errors(wheel, truth))
    assert np.median(errors, axis=0)[0] < 0.25 * np.median(wheel_errors, axis=0)[0]
    np.testing.assert_array_equal(np.asarray(found.increments[0]), np.zeros(3))
    # A peaked surface: each covariance is a small, symmetric, positive definite matrix.
    covariances = np.asarray(found.covariances[1:], np.float64)
    np.testing.assert_allclose(covariances, covariances.transpose(0, 2, 1), atol=1e-9)
    assert np.all(np.linalg.eigvalsh(covariances) > 0)
    assert np.all(np.sqrt(covariances[:, [0, 1], [0, 1]]) < 2 * RES)


@pytest.mark.slow
def test_equals_a_loop_of_single_matches_against_local_grids(run):
    """The scan's carried history against grids rebuilt from scratch at every step: the
    last K scans at the poses chained from the increments found so far."""
    num_previous = 3
    config = odometry(num_previous)
    _, ranges, wheel = simulated_log()
    found = run(config, ranges, wheel, MISSING)

    def single(matcher, factor, grid_ranges, poses, scan, prior):
        grid = local_score_grid(
            grid_ranges,
            ANGLES,
            poses,
            config.model,
            config.grid_shape,
            RES,
            max_range=REACH,
            max_distance=config.max_distance,
        )
        return matcher.match_multi_resolution(score_pyramid(grid, factor), scan, ANGLES, prior)

    narrow = jax.jit(lambda *args: single(config.matcher, config.factor, *args))
    wide = jax.jit(lambda *args: single(config.wide_matcher, config.wide_factor, *args))
    increments = [np.zeros(3)]
    for k in range(1, len(ranges)):
        world = io.chain_increments(np.zeros(3), np.array(increments))  # frame of scan 0
        previous = list(range(max(0, k - num_previous), k))
        poses = io.relative_poses(world[k - 1], world[previous])
        grid_ranges = np.full((num_previous, len(ANGLES)), np.nan, np.float32)
        grid_poses = np.full((num_previous, 3), np.nan, np.float32)
        grid_ranges[-len(previous) :], grid_poses[-len(previous) :] = ranges[previous], poses
        prior = np.zeros(3, np.float32) if MISSING[k] else wheel[k]
        match = (wide if MISSING[k] else narrow)(grid_ranges, grid_poses, ranges[k], prior)
        increments.append(np.asarray(match.pose, np.float64))
        np.testing.assert_allclose(
            np.asarray(found.covariances[k]), np.asarray(match.covariance), rtol=1e-3, atol=1e-7
        )
        assert bool(found.no_match[k]) == bool(match.no_match)
    np.testing.assert_allclose(np.asarray(found.increments), np.array(increments), atol=1e-5)


@pytest.mark.slow
def test_featureless_scans_give_no_match_and_no_nan(run):
    truth, ranges, wheel = simulated_log()
    ranges[2] = np.inf  # no return at all
    ranges[5] = np.nan
    config = odometry()
    found = run(config, ranges, wheel, MISSING)
    # Scan-to-scan: the scans after an empty one have nothing to match against either.
    expected = np.zeros(len(ranges), bool)
    expected[[2, 3, 5, 6]] = True
    np.testing.assert_array_equal(np.asarray(found.no_match), expected)
    for field in found:
        assert np.all(np.isfinite(np.asarray(field, np.float64)))
    priors = np.where(MISSING[:, None], 0.0, wheel)
    np.testing.assert_array_equal(np.asarray(found.increments)[expected], priors[expected])
    for k, window in ((2, WINDOW), (3, WIDE)):  # the covariance of a pose uniform in the window
        np.testing.assert_allclose(
            np.asarray(found.covariances[k]), np.diag((2 * np.array(window)) ** 2 / 12), rtol=1e-6
        )
    error = np.asarray(found.increments, np.float64) - MOTIONS
    assert np.all(np.abs(error[~expected, :2]) <= RES + 1e-4), error


def test_scans_below_the_valid_fraction_give_no_match(run):
    """Scan 4 keeps 40 % of its beams: matched with no fraction set; with
    ``min_valid_fraction=0.5`` no match (the prior and the window's uniform covariance)
    for it and for scan 5, matched against it; the others as before."""
    _, ranges, wheel = simulated_log()
    ranges[4, : int(0.6 * len(ANGLES))] = np.nan
    plain = run(odometry(), ranges, wheel, MISSING)
    assert not bool(plain.no_match.any())
    found = run(odometry(min_valid_fraction=0.5), ranges, wheel, MISSING)
    assert np.flatnonzero(np.asarray(found.no_match)).tolist() == [4, 5]
    np.testing.assert_array_equal(np.asarray(found.increments[4:6]), wheel[4:6])
    for k in (4, 5):
        np.testing.assert_allclose(
            np.asarray(found.covariances[k]), np.diag((2 * np.array(WINDOW)) ** 2 / 12), rtol=1e-6
        )
    others = ~np.isin(np.arange(len(ranges)), [4, 5])
    np.testing.assert_array_equal(
        np.asarray(found.increments)[others], np.asarray(plain.increments)[others]
    )


@pytest.mark.slow
def test_vmap_over_logs_equals_per_log_calls(run):
    config = odometry()
    _, ranges, wheel = simulated_log()
    _, other_ranges, other_wheel = simulated_log(MOTIONS[[0, 2, 1, 4, 3, 6, 5, 7]])
    ranges_batch = np.stack([ranges, other_ranges])
    wheel_batch = np.stack([wheel, other_wheel])
    missing_batch = np.stack([MISSING, ~MISSING])
    batch = jax.jit(jax.vmap(lambda r, w, m: config.match_log(r, ANGLES, w, m)))(
        ranges_batch, wheel_batch, missing_batch
    )
    for index in range(2):
        single = run(config, ranges_batch[index], wheel_batch[index], missing_batch[index])
        for name, value in zip(single._fields, single, strict=True):
            np.testing.assert_allclose(
                np.asarray(getattr(batch, name)[index]),
                np.asarray(value),
                rtol=1e-4,
                atol=1e-9,
                err_msg=name,
            )


@pytest.mark.slow
def test_without_odometry_every_scan_is_searched_around_zero_motion():
    # Motions inside the wide window: recovered with no wheel odometry at all.
    truth, ranges, _ = simulated_log()
    found = jax.jit(lambda o, r: o.match_log(r, ANGLES))(odometry(), ranges)
    assert bool(found.wide[1:].all()) and not bool(found.no_match.any())
    error = np.asarray(relative_pose_errors(found.increments, truth))
    assert error[:, 0].max() <= math.sqrt(2) * RES and error[:, 1].max() <= 1.5 * STEP, error


@pytest.mark.slow
@pytest.mark.parametrize("margin", [0.0, 1.0])
def test_search_both_keeps_the_better_scoring_match_per_scan(margin):
    """``search="both"`` against the two searches run separately and merged by hand, and
    :func:`better_matches` against the same merge: a
    wheel increment reversed on scans 2 and 5 puts the true motion outside the window
    around it, and the wide search around zero motion finds it there."""
    truth, ranges, wheel = simulated_log()
    reversed_wheel = wheel.copy()
    reversed_wheel[[2, 5], :2] *= -1.0
    config = odometry(wide_margin=margin)
    match = jax.jit(config.match_log, static_argnames="search")
    around_wheel = match(ranges, ANGLES, reversed_wheel, MISSING)
    around_zero = match(ranges, ANGLES, None, None)
    both = match(ranges, ANGLES, reversed_wheel, MISSING, search="both")
    better = ~np.asarray(around_zero.no_match) & (
        np.asarray(around_wheel.no_match)
        | (np.asarray(around_zero.scores) > np.asarray(around_wheel.scores) + margin)
    )
    # The margin keeps the wheel window's match where the wide one wins by little.
    assert better[[2, 5]].all() if margin == 0 else better[[2, 5]].any() and better.sum() <= 2
    merged = better_matches(around_wheel, around_zero, margin)
    for name, got in both._asdict().items():
        first = np.asarray(getattr(around_wheel, name))
        second = np.asarray(getattr(around_zero, name))
        expected = np.where(better.reshape((-1,) + (1,) * (first.ndim - 1)), second, first)
        np.testing.assert_array_equal(np.asarray(got), expected, err_msg=name)
        np.testing.assert_array_equal(np.asarray(getattr(merged, name)), expected, err_msg=name)
    error = np.asarray(relative_pose_errors(both.increments, truth))
    assert error[np.flatnonzero(better) - 1, 0].max() <= math.sqrt(2) * RES, error
    with pytest.raises(ValueError, match="search must be one of wheel, both, got 'x'"):
        config.match_log(ranges, ANGLES, search="x")


@pytest.mark.slow
def test_widened_adds_the_floor_to_wide_window_matches_only():
    _, ranges, wheel = simulated_log()
    found = jax.jit(odometry().match_log)(ranges, ANGLES, wheel, MISSING)
    std = np.array([0.3, 0.2, 0.1], np.float32)
    widened = found.widened(std)
    added = np.asarray(widened.covariances) - np.asarray(found.covariances)
    expected = np.where(MISSING[:, None, None], np.diag(std * std), 0.0)
    np.testing.assert_allclose(added, expected, atol=1e-7)
    np.testing.assert_array_equal(np.asarray(widened.increments), np.asarray(found.increments))
    with pytest.raises(ValueError, match=r"wide_floor_std must have shape \[3\]"):
        found.widened([0.1, 0.1])


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda o: o.match_log(np.zeros(181), ANGLES), r"ranges must have shape \[S, B\]"),
        (
            lambda o: o.match_log(np.zeros((4, 180)), ANGLES),
            r"beam_angles must have shape \[B\] with B = 180",
        ),
        (
            lambda o: o.match_log(np.zeros((4, 181)), ANGLES, np.zeros((5, 3))),
            r"odometry_increments must have shape \[S, 3\] with S = 4",
        ),
        (
            lambda o: o.match_log(np.zeros((4, 181)), ANGLES, np.zeros((4, 3)), np.zeros(4)),
            "odometry_missing must be boolean",
        ),
        (lambda o: LaserOdometry.create(reach=0.0), "reach must be a positive number"),
        (lambda o: LaserOdometry.create(num_previous=0), "num_previous must be an int >= 1"),
        (lambda o: LaserOdometry.create(wide_window=(1.0, 1.0)), "wide_window must be"),
        (lambda o: LaserOdometry.create(min_valid_fraction=1.5), "min_valid_fraction must be"),
    ],
)
def test_bad_arguments_raise_one_line_errors(call, message):
    with pytest.raises(ValueError, match=message) as error:
        call(odometry())
    assert "\n" not in str(error.value)


@pytest.mark.slow
def test_intel_scan_pairs_match_the_corrected_poses(data_subdir):
    """40 consecutive pairs of the development log intel: the laser increments beat the
    wheel odometry's against the corrected poses."""
    log = io.load_carmen(io.carmen_paths("intel", data_subdir("carmen"))[0])
    scans = slice(200, 241)
    config = LaserOdometry.create(reach=8.0)
    found = jax.jit(lambda o, r, w: o.match_log(r, log.beam_angles, w))(
        config, log.ranges[scans], log.odometry_increments[scans]
    )
    assert not bool(found.no_match.any())
    laser = np.asarray(relative_pose_errors(found.increments, log.poses[scans]))
    wheel = np.asarray(relative_pose_errors(log.odometry_increments[scans], log.poses[scans]))
    median, wheel_median = np.median(laser, axis=0), np.median(wheel, axis=0)
    assert median[0] < 0.04 and median[1] < math.radians(1.0), median
    assert median[0] < 0.8 * wheel_median[0] and median[1] < 0.5 * wheel_median[1]
    assert np.mean(laser[:, 0] < 0.1) >= 0.9, laser


def test_relative_pose_errors_against_numpy():
    rng = np.random.default_rng(0)
    poses = rng.uniform(-3, 3, (6, 3)).astype(np.float32)
    increments = rng.uniform(-1, 1, (6, 3)).astype(np.float32)
    error = io.relative_poses(io.relative_poses(poses[:-1], poses[1:]), increments[1:])
    expected = np.stack([np.hypot(error[:, 0], error[:, 1]), np.abs(error[:, 2])], -1)
    found = jax.jit(relative_pose_errors)(increments, poses)
    np.testing.assert_allclose(np.asarray(found), expected, rtol=1e-4, atol=1e-5)
