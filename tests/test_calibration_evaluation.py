"""jaxloc.calibration.evaluation (beam values, recovery errors, paired tracking runs against a
loop of single filter runs) and jaxloc.filters.gaussian_pose_particles."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxloc import calibration, filters, geometry, sim
from jaxloc.calibration import evaluation
from jaxloc.motion import OdometryMotionModel
from jaxloc.sensors import BeamModel, LikelihoodFieldModel, select_beams

TRUE_BEAM = {"z_hit": 0.75, "z_short": 0.12, "z_max": 0.05, "z_rand": 0.08}


def test_beam_parameters_are_the_readable_values():
    model = BeamModel.create(**TRUE_BEAM, sigma_hit=0.1, lambda_short=1.0, max_range=15.0)
    values = calibration.beam_parameters(model)
    assert list(values) == ["z_hit", "z_short", "z_max", "z_rand", "sigma_hit", "lambda_short"]
    expected = {**TRUE_BEAM, "sigma_hit": 0.1, "lambda_short": 1.0}
    for name, value in expected.items():
        assert values[name] == pytest.approx(value, rel=1e-5), name
    assert all(isinstance(v, float) for v in values.values())


def test_recovery_errors_absolute_and_relative():
    true = {"w": 0.5, "s": 2.0}
    errors = calibration.recovery_errors({"w": 0.45, "s": 2.5, "extra": 1.0}, true, ("s",))
    assert errors == pytest.approx({"w": 0.05, "s": 0.25})
    with pytest.raises(ValueError, match="^learned has no value for 's'; it has \\['w'\\]$"):
        calibration.recovery_errors({"w": 0.5}, true, ("s",))
    with pytest.raises(ValueError, match="^relative error of 's' against a true value of 0$"):
        calibration.recovery_errors({"s": 1.0}, {"s": 0.0}, ("s",))


def test_beam_recovery_against_the_tolerances():
    true = BeamModel.create(**TRUE_BEAM, sigma_hit=0.1, lambda_short=1.0, max_range=15.0)
    same = calibration.beam_recovery(true, true, 0.05, 0.01)
    assert same.recovered and same.max_scale_error < 1e-6 and same.max_weight_error < 1e-6
    wider = BeamModel.create(**TRUE_BEAM, sigma_hit=0.11, lambda_short=1.0, max_range=15.0)
    off = calibration.beam_recovery(wider, true, 0.05, 0.01)
    assert off.max_scale_error == pytest.approx(0.1, rel=1e-4) and not off.recovered
    assert off.errors["sigma_hit"] == off.max_scale_error
    assert calibration.beam_recovery(wider, true, 0.2, 0.01).recovered
    weights = BeamModel.create(0.7, 0.17, 0.05, 0.08, sigma_hit=0.1, max_range=15.0)
    shifted = calibration.beam_recovery(weights, true, 0.05, 0.01)
    assert shifted.max_weight_error == pytest.approx(0.05, abs=1e-5) and not shifted.recovered


def test_gaussian_pose_particles_compose_noise_in_the_robot_frame():
    pose, std = jnp.array([1.0, -2.0, 0.5 * np.pi]), (0.2, 0.05, 0.1)
    particles = filters.gaussian_pose_particles(jax.random.key(0), pose, 20000, std)
    assert particles.shape == (20000, 3) and particles.dtype == jnp.float32
    noise = np.asarray(geometry.relative_pose(jnp.broadcast_to(pose, particles.shape), particles))
    np.testing.assert_allclose(noise.mean(axis=0), 0.0, atol=5e-3)
    np.testing.assert_allclose(noise.std(axis=0), std, rtol=3e-2)
    # Heading pi/2: "along" is the world y axis, "across" the world -x axis.
    world_std = (np.asarray(particles[:, :2]) - np.asarray(pose[:2])).std(axis=0)
    np.testing.assert_allclose(world_std, (0.05, 0.2), rtol=3e-2)
    exact = filters.gaussian_pose_particles(jax.random.key(0), pose, 5, (0.0, 0.0, 0.0))
    np.testing.assert_allclose(exact, np.tile(pose, (5, 1)), atol=1e-6)


@pytest.fixture(scope="module")
def tracking_problem():
    world = sim.build_indoor_world(jax.random.key(0), rooms_per_side=2, resolution=0.1)
    motion = OdometryMotionModel.create(alphas=[0.05, 0.02, 0.05, 0.02])
    beam = BeamModel.create(**TRUE_BEAM, sigma_hit=0.1, lambda_short=1.0, max_range=15.0)
    angles = sim.laser_beam_angles(20)
    tour = sim.simulate_laser_tour(
        jax.random.key(1), jax.random.key(2), world, motion, beam, angles, speed=1.0, dt=0.3
    )
    steps = 10
    scans = jax.vmap(lambda r: select_beams(r, angles, 20, 0.0, 15.0))(tour.ranges[:steps])
    sensors = [
        LikelihoodFieldModel.create(z_hit=0.9, z_rand=0.1, sigma=sigma, max_range=15.0)
        for sigma in (0.1, 0.3)
    ]
    return motion, sensors, tour.truth[:steps], tour.increments[:steps], scans, world.grid


@pytest.mark.slow
def test_track_parameter_sets_equals_single_runs(tracking_problem):
    motion, sensors, truth, increments, scans, grid = tracking_problem
    keys = jax.random.split(jax.random.key(7), 2)
    std = (0.1, 0.1, 0.05)
    estimates = calibration.track_parameter_sets(
        keys, motion, sensors, truth[0], std, 32, increments, scans, grid
    )
    assert estimates.shape == (2, 2, 10, 3)
    for m, sensor in enumerate(sensors):
        for s, key in enumerate(keys):
            pf = filters.particle_filter(motion, sensor, "systematic", 0.5)
            particles = filters.gaussian_pose_particles(key, truth[0], 32, std)
            _, infos, _ = jax.jit(filters.run)(
                pf, key, pf.init(key, particles), increments, scans, grid
            )
            np.testing.assert_allclose(estimates[m, s], infos.mean, atol=1e-4, err_msg=(m, s))
    # Paired: equal models from equal seeds give equal runs; the seeds differ.
    paired = calibration.track_parameter_sets(
        keys, motion, [sensors[0]] * 2, truth[0], std, 32, increments, scans, grid
    )
    np.testing.assert_array_equal(paired[0], paired[1])
    assert not np.array_equal(paired[0, 0], paired[0, 1])


@pytest.mark.slow
def test_track_parameter_sets_compiles_once_per_configuration(tracking_problem):
    motion, sensors, truth, increments, scans, grid = tracking_problem
    keys = jax.random.split(jax.random.key(7), 2)
    args = (truth[0], (0.1, 0.1, 0.05), 16, increments, scans, grid)
    calibration.track_parameter_sets(keys, motion, sensors, *args)
    before = evaluation._track_jit._cache_size()
    other = [s.replace(log_sigma=s.log_sigma + 0.1) for s in sensors]
    calibration.track_parameter_sets(keys, motion, other, *args)
    assert evaluation._track_jit._cache_size() == before
