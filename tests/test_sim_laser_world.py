"""jaxloc.sim.laser_world: tours of an indoor world with odometry and scans, against NumPy
references (arc length along the polyline, the true increments) and under jit / vmap."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxloc import geometry, maps, sim
from jaxloc.motion import OdometryMotionModel
from jaxloc.sensors import BeamModel
from jaxloc.sim import laser_world

OPTIONS = {"rooms_per_side": 2, "resolution": 0.1}
SPEED, DT = 1.0, 0.3


@pytest.fixture(scope="module")
def world():
    return sim.build_indoor_world(jax.random.key(0), **OPTIONS)


@pytest.fixture(scope="module")
def models():
    quiet = OdometryMotionModel.create(alphas=[1e-8] * 4)
    beam = BeamModel.create(
        z_hit=0.85, z_short=0.08, z_max=0.02, z_rand=0.05, sigma_hit=0.05, max_range=20.0
    )
    return quiet, beam


def _point_at(waypoints, s):
    """NumPy reference: the point at arc length ``s`` along a polyline (clamped)."""
    waypoints = np.asarray(waypoints, np.float64)
    cumulative = np.concatenate(
        [[0.0], np.cumsum(np.linalg.norm(np.diff(waypoints, axis=0), axis=1))]
    )
    return np.stack(
        [np.interp(s, cumulative, waypoints[:, 0]), np.interp(s, cumulative, waypoints[:, 1])], -1
    )


def _assert_increments(increments, poses):
    """Odometry increments ~ the true relative poses (heading residuals wrapped)."""
    relative = np.asarray(geometry.relative_pose(poses[:-1], poses[1:]))
    residual = np.asarray(increments[1:]) - relative
    residual[:, 2] = np.asarray(geometry.wrap_angle(residual[:, 2]))
    np.testing.assert_allclose(residual, 0.0, atol=1e-2)  # 0.3 m steps
    np.testing.assert_array_equal(increments[0], 0.0)


def _length(waypoints):
    return float(np.sum(np.linalg.norm(np.diff(np.asarray(waypoints, np.float64), axis=0), axis=1)))


@pytest.mark.slow
def test_build_indoor_world_is_the_generator_compiled_once(world):
    eager = sim.indoor_world(jax.random.key(0), **OPTIONS)
    np.testing.assert_array_equal(world.grid.data, eager.grid.data)
    np.testing.assert_allclose(world.waypoints, eager.waypoints, atol=1e-5)
    before = laser_world._indoor_world_jit._cache_size()
    again = sim.build_indoor_world(jax.random.key(1), **OPTIONS)
    assert laser_world._indoor_world_jit._cache_size() == before  # same options: no compile
    assert not np.array_equal(again.grid.data, world.grid.data)  # another key, another world


def test_build_indoor_world_rejects_an_unknown_option():
    with pytest.raises(ValueError) as info:
        sim.build_indoor_world(jax.random.key(0), rooms=2)
    assert str(info.value).startswith("world option 'rooms' is unknown; known: rooms_per_side, ")


def test_tour_length_and_steps_per_lap(world):
    length = _length(world.waypoints)
    assert sim.tour_length(world.waypoints) == pytest.approx(length, rel=1e-6)
    assert sim.steps_per_lap(world.waypoints, SPEED, DT) == int(length / (SPEED * DT))
    assert sim.steps_per_lap(world.waypoints, 1e3, 1.0) == 1  # at least one step


@pytest.mark.slow
def test_simulate_laser_tour_follows_the_tour(world, models):
    quiet, beam = models
    angles = sim.laser_beam_angles(31)
    key_odometry, key_scan = jax.random.split(jax.random.key(2))
    tour = sim.simulate_laser_tour(key_odometry, key_scan, world, quiet, beam, angles, SPEED, DT)
    num_steps = int(_length(world.waypoints) / (SPEED * DT)) + 1
    assert tour.truth.shape == (num_steps, 3) and tour.increments.shape == (num_steps, 3)
    assert tour.ranges.shape == (num_steps, 31) and tour.grid is world.grid
    # Positions at arc length k * speed * dt along the waypoints.
    s = np.arange(num_steps) * SPEED * DT
    np.testing.assert_allclose(tour.truth[:, :2], _point_at(world.waypoints, s), atol=1e-4)
    # Odometry of a nearly noise-free model: about the true increments.
    _assert_increments(tour.increments, tour.truth)
    # The scans are the beam model's draws at the ray-cast ranges.
    expected = maps.raycast(world.grid, tour.truth, angles, beam.max_range)
    np.testing.assert_array_equal(tour.ranges, beam.sample_ranges(key_scan, expected))


@pytest.mark.slow
def test_loop_trajectories_drive_the_tour_both_ways(world):
    laps = 3
    trajectories, per_lap = sim.loop_trajectories(world.waypoints, laps, SPEED, DT)
    assert per_lap == sim.steps_per_lap(world.waypoints, SPEED, DT)
    assert trajectories.shape == (2, laps * per_lap + 1, 3)
    s = np.arange(trajectories.shape[1]) * SPEED * DT % _length(world.waypoints)
    forwards = _point_at(world.waypoints, s)
    backwards = _point_at(np.asarray(world.waypoints)[::-1], s)
    np.testing.assert_allclose(trajectories[0, :, :2], forwards, atol=2e-3)
    np.testing.assert_allclose(trajectories[1, :, :2], backwards, atol=2e-3)


@pytest.mark.parametrize("num_steps", [1, 7, 60])
def test_loop_tour_fits_the_window_from_every_start(world, num_steps):
    tour = sim.loop_tour(world.waypoints, num_steps, SPEED, DT)
    assert isinstance(tour.steps_per_lap, int)
    assert tour.trajectories.shape[1] - tour.steps_per_lap >= num_steps
    assert jax.tree_util.tree_leaves(tour) == [tour.trajectories]  # steps_per_lap is static


def test_loop_tour_rejects_no_steps(world):
    with pytest.raises(ValueError, match="^num_steps must be >= 1, got 0$"):
        sim.loop_tour(world.waypoints, 0, SPEED, DT)


@pytest.mark.slow
def test_simulate_loop_run_is_a_window_of_the_loop(world, models):
    quiet, beam = models
    num_steps, angles = 12, sim.laser_beam_angles(15)
    tour = sim.loop_tour(world.waypoints, num_steps, SPEED, DT)
    keys = jax.random.split(jax.random.key(3), 8)

    def one(key):
        return sim.simulate_loop_run(
            jax.random.split(key, 4), tour, num_steps, world.grid, angles, quiet, beam
        )

    runs = jax.jit(jax.vmap(one))(keys)
    assert runs.truth.shape == (8, num_steps, 3) and runs.ranges.shape == (8, num_steps, 15)
    starts, directions = np.asarray(runs.start), np.asarray(runs.direction)
    assert ((starts >= 0) & (starts < tour.steps_per_lap)).all()
    assert set(directions) <= {0, 1} and len(set(starts)) > 1
    for b in range(8):
        window = tour.trajectories[directions[b], starts[b] : starts[b] + num_steps]
        np.testing.assert_array_equal(runs.truth[b], window)
        _assert_increments(runs.increments[b], window)
    # One run: the same under vmap and alone, and with the keys as a tuple.
    single = one(keys[5])
    np.testing.assert_array_equal(single.truth, runs.truth[5])
    np.testing.assert_allclose(single.ranges, runs.ranges[5], rtol=1e-6)
    as_tuple = sim.simulate_loop_run(
        tuple(jax.random.split(keys[5], 4)), tour, num_steps, world.grid, angles, quiet, beam
    )
    np.testing.assert_array_equal(as_tuple.truth, single.truth)


def test_simulate_loop_run_rejects_a_short_tour(world, models):
    quiet, beam = models
    tour = sim.loop_tour(world.waypoints, 5, SPEED, DT)
    too_long = tour.trajectories.shape[1] - tour.steps_per_lap + 1
    with pytest.raises(ValueError, match=f"^num_steps={too_long} does not fit the looped tour"):
        sim.simulate_loop_run(
            jax.random.split(jax.random.key(0), 4),
            tour,
            too_long,
            world.grid,
            jnp.zeros(3),
            quiet,
            beam,
        )
