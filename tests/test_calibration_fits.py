"""jaxloc.calibration's fitting recipes (laser, run_losses, through_filter) and
metrics.finite_or_none_tree, each against an independent computation:

- ``beam_nlls`` against NumPy's masked mean of the model's own beam log-density;
- ``fit_beam_intrinsics`` against ``fit`` and ``em_beam_intrinsics`` called directly, and
  gradient descent recovering the beam model that drew the beams;
- ``laser_parameters`` against the readable values the models were created with;
- ``run_evidence_loss`` / ``run_tracking_loss`` against a loop over the documented keys
  of ``negative_log_evidence`` / ``tracking_loss``, and their gradients;
- ``fit_through_filter`` against ``filter_windows`` + ``fit`` by hand, for each thing
  it learns, and its one-line errors.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from jaxloc import calibration, maps, metrics
from jaxloc.calibration import TrainingLog
from jaxloc.filters import gaussian_pose_particles, particle_filter, run
from jaxloc.filters.differentiable import Soft, StopGradient
from jaxloc.motion import OdometryMotionModel
from jaxloc.sensors import BeamModel, LaserScan, LikelihoodFieldModel, Tempered

TRUE_BEAM = {"z_hit": 0.7, "z_short": 0.15, "z_max": 0.05, "z_rand": 0.1}


@pytest.fixture(scope="module")
def beams():
    """8,000 readings drawn from a known beam model at ranges ``z*`` in [0.5, 7] m."""
    true = BeamModel.create(**TRUE_BEAM, sigma_hit=0.1, lambda_short=1.0, max_range=8.0)
    expected = jax.random.uniform(jax.random.key(0), (8000,), minval=0.5, maxval=7.0)
    ranges = true.sample_ranges(jax.random.key(1), expected)
    mask = jnp.ones(ranges.shape, bool).at[::5].set(False)
    return true, (ranges, expected, mask)


@pytest.mark.slow
def test_beam_nlls_is_the_masked_mean_log_density(beams):
    true, (ranges, expected, mask) = beams
    start = BeamModel.create(0.4, 0.2, 0.2, 0.2, sigma_hit=0.4, lambda_short=3.0, max_range=8.0)
    values = calibration.beam_nlls({"true": true, "start": start}, (ranges, expected, mask))
    for name, model in (("true", true), ("start", start)):
        density = np.asarray(model.beam_log_density(ranges, expected), np.float64)
        reference = -np.mean(density[np.asarray(mask)])
        assert values[name] == pytest.approx(reference, rel=1e-5), name
    assert values["true"] < values["start"]
    assert calibration.beam_data_nll(true, (ranges, expected, mask)) == pytest.approx(
        values["true"], rel=1e-6
    )


@pytest.mark.slow
def test_fit_beam_intrinsics_is_fit_and_em_on_the_same_beams(beams):
    true, data = beams
    start = BeamModel.create(0.4, 0.2, 0.2, 0.2, sigma_hit=0.4, lambda_short=3.0, max_range=8.0)
    optimizer = optax.adam(0.05)
    fits = calibration.fit_beam_intrinsics(
        start, data, optimizer, 300, em_iterations=50, em_tol=1e-7
    )
    direct = calibration.fit(start, calibration.beam_data_nll, data, optimizer, 300)
    np.testing.assert_array_equal(fits.gd.losses, direct.losses)
    assert fits.gd.final_loss == direct.final_loss
    em = jax.jit(calibration.em_beam_intrinsics, static_argnames=("num_iterations", "tol"))(
        start, *data, num_iterations=50, tol=1e-7
    )
    assert int(fits.em.iterations) == int(em.iterations)
    np.testing.assert_array_equal(
        np.asarray(fits.em.model.mixture_logits), np.asarray(em.model.mixture_logits)
    )
    assert fits.em_wall_time_s >= 0.0 and fits.em_compile_time_s >= 0.0
    # Gradient descent on the exact likelihood recovers the model that drew the beams.
    learned = calibration.beam_parameters(fits.gd.params)
    for name, value in TRUE_BEAM.items():
        assert learned[name] == pytest.approx(value, abs=0.02), name
    assert learned["sigma_hit"] == pytest.approx(0.1, rel=0.1)
    nll = calibration.beam_nlls({"gd": fits.gd.params, "em": fits.em.model}, data)
    assert nll["gd"] <= nll["em"] + 1e-3


def test_laser_parameters_are_the_readable_values():
    beam = BeamModel.create(**TRUE_BEAM, sigma_hit=0.1, lambda_short=1.0, max_range=15.0)
    values = calibration.laser_parameters(beam.replace(temperature=0.3))
    expected = {**TRUE_BEAM, "sigma_hit": 0.1, "lambda_short": 1.0}
    assert set(values) == {*expected, "max_range", "temperature"}
    for name, value in {**expected, "max_range": 15.0, "temperature": 0.3}.items():
        assert values[name] == pytest.approx(value, rel=1e-5), name
    field = LikelihoodFieldModel.create(0.9, 0.1, sigma=0.2, max_range=8.0, temperature=0.5)
    values = calibration.laser_parameters(field)
    assert values == pytest.approx(
        {"z_hit": 0.9, "z_rand": 0.1, "sigma": 0.2, "max_range": 8.0, "temperature": 0.5}
    )
    assert all(isinstance(v, float) for v in values.values())
    with pytest.raises(TypeError, match="^laser_parameters: expected a BeamModel or "):
        calibration.laser_parameters(OdometryMotionModel.create(alphas=(0.1, 0.1, 0.1, 0.1)))


class _PositionSensor:
    """``log p(z | x) = -|x_xy - z|^2 / 2``: a sensor without parameters of its own."""

    def log_likelihood(self, observation, particles, world):
        del world
        return -0.5 * jnp.sum((particles[:, :2] - observation[None, :]) ** 2, axis=1)


@pytest.fixture(scope="module")
def straight_run():
    """Eight steps of 0.3 m along x from the origin: controls, observed positions, poses."""
    steps = 8
    controls = jnp.tile(jnp.array([[0.3, 0.0, 0.0]]), (steps, 1))
    t = jnp.arange(1, steps + 1, dtype=jnp.float32)[:, None]
    poses = jnp.concatenate([0.3 * t, jnp.zeros((steps, 2))], axis=1)
    return controls, poses[:, :2] + 0.05, poses


@pytest.mark.slow
def test_run_evidence_loss_is_the_mean_over_the_documented_keys(straight_run):
    controls, observations, poses = straight_run
    motion = OdometryMotionModel.create(alphas=(0.1, 0.05, 0.1, 0.05))
    sensor, std, key = _PositionSensor(), (0.1, 0.1, 0.05), jax.random.key(4)
    data = (controls, observations, (sensor, None, poses), std, 32, 3)
    loss = calibration.run_evidence_loss(motion, data, key)
    reference = []
    for run_key in jax.random.split(key, 3):
        particles = gaussian_pose_particles(run_key, poses[0], 32, std)
        nle = calibration.negative_log_evidence(
            motion, sensor, run_key, particles, controls, observations, None, StopGradient()
        )
        reference.append(float(nle))
    assert float(loss) == pytest.approx(np.mean(reference), rel=1e-5)
    assert len(set(reference)) == 3  # three different runs
    grads = jax.grad(calibration.run_evidence_loss)(motion, data, key)
    assert np.all(np.isfinite(np.asarray(grads.raw_alphas)))
    assert np.any(np.asarray(grads.raw_alphas) != 0.0)


@pytest.mark.slow
def test_run_tracking_loss_is_the_tracking_loss_from_the_start_pose(straight_run):
    controls, observations, poses = straight_run
    motion = OdometryMotionModel.create(alphas=(0.1, 0.05, 0.1, 0.05))
    std, key = (0.1, 0.1, 0.05), jax.random.key(5)
    data = (controls, observations, (motion, None, poses), std, 32, 0.5)
    loss = calibration.run_tracking_loss(_PositionSensor(), data, key)
    particles = gaussian_pose_particles(key, poses[0], 32, std)
    reference = calibration.tracking_loss(
        motion, _PositionSensor(), key, particles, controls, observations, poses, None, Soft(0.5)
    )
    assert float(loss) == pytest.approx(float(reference), rel=1e-6)
    # By hand: the squared error of the weighted mean the filter reports at each step.
    pf = particle_filter(motion, _PositionSensor(), Soft(0.5), ess_threshold=1.0)
    _, infos, _ = run(pf, key, pf.init(key, particles), controls, observations)
    mean = np.asarray(infos.mean, np.float64)
    truth = np.asarray(poses, np.float64)
    heading = (mean[:, 2] - truth[:, 2] + np.pi) % (2 * np.pi) - np.pi
    by_hand = np.mean(np.sum((mean[:, :2] - truth[:, :2]) ** 2, axis=1) + heading**2)
    assert float(loss) == pytest.approx(by_hand, rel=1e-4)


@pytest.fixture(scope="module")
def box_logs():
    """A 6 m box room and two short logs with their likelihood-field scans."""
    data = np.zeros((60, 60), np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    grid = maps.OccupancyGrid.create(data, resolution=0.1)
    angles = jnp.linspace(-np.pi, np.pi, 16, endpoint=False, dtype=jnp.float32)
    logs = []
    for steps, move in ((10, (0.2, 0.0)), (9, (0.0, 0.25))):
        t = jnp.arange(steps, dtype=jnp.float32)[:, None]
        poses = jnp.concatenate([1.5 + t * move[0], 1.5 + t * move[1], jnp.zeros((steps, 1))], 1)
        # Heading 0: each odometry increment is the move itself (row 0 is never used).
        controls = jnp.tile(jnp.array([[move[0], move[1], 0.0]]), (steps, 1))
        ranges = maps.raycast(grid, poses, angles, 8.0)
        ranges = ranges + 0.02 * jax.random.normal(jax.random.key(steps), ranges.shape)
        scans = LaserScan(
            ranges, jnp.broadcast_to(angles, ranges.shape), jnp.ones_like(ranges, bool)
        )
        logs.append(TrainingLog(controls, scans, poses, grid))
    motion = OdometryMotionModel.create(alphas=(0.05, 0.05, 0.05, 0.05))
    field = LikelihoodFieldModel.create(0.8, 0.2, sigma=0.2, max_range=8.0, temperature=0.5)
    return tuple(logs), motion, field


SETTINGS = {"init_std": (0.05, 0.05, 0.02), "window": 4, "num_particles": 16}


@pytest.mark.slow
@pytest.mark.parametrize(
    "learn, objective, noise",
    [("tempered", "tracking", (0.0, 1.0)), ("motion", "evidence", 0.0)],
)
def test_fit_through_filter_is_windows_and_fit_by_hand(box_logs, learn, objective, noise):
    logs, motion, field = box_logs
    optimizer, key = optax.adam(0.05), jax.random.key(17)
    model, result = calibration.fit_through_filter(
        logs,
        motion,
        field,
        *SETTINGS.values(),
        optimizer,
        3,
        key=key,
        objective=objective,
        learn=learn,
        soft_alpha=0.5,
        odometry_noise=noise,
    )
    bilinear = field.replace(interpolation="bilinear")
    resampler = Soft(0.5) if objective == "tracking" else StopGradient()
    train = "motion" if learn == "motion" else "sensor"
    windows = calibration.filter_windows(
        logs,
        motion,
        bilinear,
        *SETTINGS.values(),
        objective,
        resampler=resampler,
        train=train,
        odometry_noise=noise,
    )
    start = motion if learn == "motion" else Tempered.create(field)
    trainable = (
        ("raw_alphas",) if learn == "motion" else ("mixture_logits", "log_sigma", "log_temperature")
    )
    direct = calibration.fit(
        start,
        calibration.windowed_filter_loss,
        windows,
        optimizer,
        3,
        key=key,
        trainable=trainable,
    )
    np.testing.assert_array_equal(result.losses, direct.losses)
    if learn == "motion":
        assert isinstance(model, OdometryMotionModel)
        np.testing.assert_array_equal(np.asarray(model.alphas), np.asarray(direct.params.alphas))
        assert np.any(np.asarray(model.alphas) != np.asarray(motion.alphas))  # they moved
    else:
        # The Tempered wrapper comes back as a field with the learned temperature.
        assert isinstance(model, LikelihoodFieldModel) and model.interpolation == "nearest"
        assert model.temperature == pytest.approx(float(direct.params.temperature))
        assert model.temperature != pytest.approx(0.5, abs=1e-6)
        assert float(model.sigma) == pytest.approx(float(direct.params.sensor.sigma))


@pytest.mark.slow
def test_fit_through_filter_errors_are_one_line(box_logs):
    logs, motion, field = box_logs
    args = (logs, motion, field, *SETTINGS.values(), optax.adam(0.1), 1)
    key = jax.random.key(0)
    with pytest.raises(ValueError, match="^learn must be one of sensor, tempered, motion, "):
        calibration.fit_through_filter(*args, key=key, learn="beam")
    with pytest.raises(ValueError, match="^sensor must be a LikelihoodFieldModel, got BeamModel$"):
        beam = BeamModel.create(**TRUE_BEAM, sigma_hit=0.1, lambda_short=1.0, max_range=8.0)
        calibration.fit_through_filter(*args[:2], beam, *args[3:], key=key)
    with pytest.raises(ValueError, match="^learn='motion' needs an OdometryMotionModel, got"):
        calibration.fit_through_filter(*args[:1], field, *args[2:], key=key, learn="motion")
    with pytest.raises(ValueError, match=r"^window must be <= 8 \(log 0 has 10 steps\), got 50$"):
        calibration.fit_through_filter(logs, motion, field, (0.1,) * 3, 50, 16, *args[-2:], key=key)


def test_finite_or_none_tree_replaces_non_finite_floats():
    tree = {"a": float("nan"), "b": [1.0, float("-inf"), (2, float("inf"))], "c": "x", "d": 3}
    assert metrics.finite_or_none_tree(tree) == {
        "a": None,
        "b": [1.0, None, [2, None]],
        "c": "x",
        "d": 3,
    }
    assert metrics.finite_or_none_tree(math.pi) == math.pi
