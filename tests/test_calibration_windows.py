"""Calibration over several recorded logs (jaxloc.calibration.supervised and .windows) and
the seed summary of jaxloc.metrics, each against an independent computation:

- ``evenly_spaced`` against the rounding formula it states;
- ``beam_training_data`` against a per-scan ray-casting loop, whatever the batch size;
- ``pooled_measurement_nll`` against per-log ``measurement_nll`` weighted by hand;
- ``corrupt_controls`` against a per-step loop of the motion model's ``sample``;
- ``windowed_filter_loss`` against the filter losses run by hand on the window the
  documented keys draw (evidence and tracking; mean, worst log, corruption levels,
  motion or sensor trained), its gradients, and ``fit`` on it;
- ``filter_windows`` rejects bad settings with one line;
- ``metrics.seed_summary`` against NumPy's median and mean.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from jaxloc import calibration, maps, metrics
from jaxloc.calibration import (
    TrainingLog,
    beam_training_data,
    corrupt_controls,
    evenly_spaced,
    filter_windows,
    measurement_nll,
    negative_log_evidence,
    pooled_measurement_nll,
    tracking_loss,
    windowed_filter_loss,
)
from jaxloc.filters.differentiable import Soft, StopGradient
from jaxloc.motion import OdometryMotionModel
from jaxloc.sensors import BeamModel, LaserScan, LikelihoodFieldModel

WINDOW, PARTICLES, STD = 5, 32, (0.05, 0.05, 0.02)


@pytest.fixture(scope="module")
def world():
    """A 6 m box room, two short logs (along x and along y) with their scans."""
    data = np.zeros((60, 60), np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    grid = maps.OccupancyGrid.create(data, resolution=0.1)
    angles = jnp.linspace(-np.pi, np.pi, 24, endpoint=False, dtype=jnp.float32)
    logs = []
    for steps, move in ((14, (0.2, 0.0)), (11, (0.0, 0.25))):
        t = jnp.arange(steps, dtype=jnp.float32)[:, None]
        poses = jnp.concatenate(
            [1.5 + t * move[0], 1.5 + t * move[1], jnp.full((steps, 1), 0.3)], axis=1
        )
        # Row t moves pose t - 1 to pose t (row 0: no move).
        controls = jax.vmap(_relative)(jnp.concatenate([poses[:1], poses[:-1]]), poses)
        ranges = maps.raycast(grid, poses, angles, 8.0)
        ranges = ranges + 0.02 * jax.random.normal(jax.random.key(steps), ranges.shape)
        mask = jnp.ones(ranges.shape, bool).at[:, ::7].set(False)
        scans = LaserScan(ranges, jnp.broadcast_to(angles, ranges.shape), mask)
        logs.append(TrainingLog(controls, scans, poses, grid))
    motion = OdometryMotionModel.create(alphas=(0.05, 0.05, 0.05, 0.05))
    sensor = LikelihoodFieldModel.create(0.8, 0.2, sigma=0.2, max_range=8.0)
    return grid, tuple(logs), motion, sensor


def _relative(pose, new_pose):
    """The odometry increment ``(dx, dy, dtheta)`` from ``pose`` to ``new_pose`` in the
    frame of ``pose``."""
    c, s = jnp.cos(pose[2]), jnp.sin(pose[2])
    dx, dy = new_pose[0] - pose[0], new_pose[1] - pose[1]
    return jnp.stack([c * dx + s * dy, -s * dx + c * dy, new_pose[2] - pose[2]])


def _window_reference(log, motion, sensor, key, objective, resampler, corruption=None, level=0):
    """One log's loss computed by hand from the documented key use."""
    length = log.poses.shape[0]
    start = int(jax.random.randint(key, (), 0, length - WINDOW - 1))
    window = slice(start + 1, start + 1 + WINDOW)
    noise = jax.random.normal(key, (PARTICLES, 3)) * jnp.asarray(STD, jnp.float32)[None, :]
    particles = log.poses[start][None, :] + noise
    controls = log.controls[window]
    if corruption is not None:
        keys = jax.random.split(jax.random.fold_in(key, 1 + 100 * level), WINDOW)
        controls = jnp.stack(
            [
                corruption.sample(k, jnp.zeros((1, 3)), u)[0]
                for k, u in zip(keys, controls, strict=True)
            ]
        )
    scans = jax.tree_util.tree_map(lambda x: x[window], log.observations)
    run = (motion, sensor, key, particles, controls, scans)
    if objective == "evidence":
        return float(negative_log_evidence(*run, log.world, resampler))
    return float(tracking_loss(*run, log.poses[window], log.world, resampler))


# ------------------------------------------------------------------ supervised data


def test_evenly_spaced_is_the_stated_rounding():
    assert evenly_spaced(10, 20).tolist() == list(range(10))
    assert evenly_spaced(1000, 5).tolist() == [0, 250, 500, 749, 999]
    for count, most in ((910, 30), (17, 16), (5, 1)):
        pick = evenly_spaced(count, most)
        expected = sorted({round(i * (count - 1) / max(most - 1, 1)) for i in range(most)})
        assert pick.tolist() == expected and pick.size <= most and pick[0] == 0


@pytest.mark.slow
def test_beam_training_data_is_the_ray_cast_per_scan(world):
    grid, logs, _, _ = world
    beam = BeamModel.create(0.8, 0.1, 0.05, 0.05, sigma_hit=0.2, lambda_short=0.5, max_range=5.0)
    pairs = [(log.observations, np.asarray(log.poses), grid) for log in logs]
    ranges, expected, mask = beam_training_data(beam, pairs, batch_size=4)  # 14 = 4 * 4 - 2
    casts = [
        beam.expected_ranges(pose[None, :], scans.beam_angles[t], grid)[0]
        for scans, poses, _ in pairs
        for t, pose in enumerate(jnp.asarray(poses))
    ]
    reference = np.concatenate([np.asarray(c) for c in casts])
    np.testing.assert_allclose(np.asarray(expected), reference, rtol=1e-6)
    scans_ranges = np.concatenate([np.asarray(s.ranges).ravel() for s, _, _ in pairs])
    scans_mask = np.concatenate([np.asarray(s.mask).ravel() for s, _, _ in pairs])
    np.testing.assert_array_equal(np.asarray(ranges), scans_ranges)
    np.testing.assert_array_equal(np.asarray(mask), scans_mask & np.isfinite(reference))
    assert ranges.dtype == expected.dtype == jnp.float32 and mask.dtype == jnp.bool_
    # The batch size only changes how the scans are grouped, never a value.
    again = beam_training_data(beam, pairs, batch_size=256)
    for a, b in zip(again, (ranges, expected, mask), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


@pytest.mark.slow
def test_pooled_measurement_nll_weights_the_logs_by_their_scans(world):
    grid, logs, _, sensor = world
    pairs = tuple((log.observations, log.poses, grid) for log in logs)
    per_log = [float(jax.jit(measurement_nll)(sensor, s, p, g)) for s, p, g in pairs]
    expected = (14 * per_log[0] + 11 * per_log[1]) / 25
    np.testing.assert_allclose(
        float(jax.jit(pooled_measurement_nll)(sensor, pairs)), expected, rtol=1e-5
    )
    np.testing.assert_allclose(
        float(jax.jit(pooled_measurement_nll)(sensor, pairs[:1])), per_log[0], rtol=1e-6
    )
    grad = jax.jit(jax.grad(pooled_measurement_nll))(sensor, pairs)
    assert np.all(np.isfinite(np.asarray(grad.log_sigma))) and float(grad.log_sigma) != 0.0


# ------------------------------------------------------------------ filter windows


def test_corrupt_controls_draws_the_motion_model_step_by_step(world):
    _, logs, motion, _ = world
    controls, key = logs[0].controls[1:6], jax.random.key(4)
    out = jax.jit(corrupt_controls)(key, motion, controls)
    keys = jax.random.split(key, 5)
    reference = [
        motion.sample(k, jnp.zeros((1, 3)), u)[0] for k, u in zip(keys, controls, strict=True)
    ]
    np.testing.assert_allclose(np.asarray(out), np.asarray(jnp.stack(reference)), atol=1e-6)
    assert out.shape == (5, 3) and not np.allclose(np.asarray(out), np.asarray(controls))


@pytest.mark.slow
@pytest.mark.parametrize("objective", ["evidence", "tracking"])
def test_windowed_filter_loss_is_the_filter_on_the_drawn_windows(world, objective):
    _, logs, motion, sensor = world
    resampler = StopGradient() if objective == "evidence" else Soft(0.5)
    key = jax.random.key(7)
    refs = [
        _window_reference(log, motion, sensor, jax.random.fold_in(key, i), objective, resampler)
        for i, log in enumerate(logs)
    ]
    options = dict(resampler=resampler)
    mean = filter_windows(logs, motion, None, STD, WINDOW, PARTICLES, objective, **options)
    worst = filter_windows(
        logs, motion, None, STD, WINDOW, PARTICLES, objective, worst_log=True, **options
    )
    loss = jax.jit(windowed_filter_loss)
    np.testing.assert_allclose(float(loss(sensor, mean, key)), np.mean(refs), rtol=1e-5)
    np.testing.assert_allclose(float(loss(sensor, worst, key)), max(refs), rtol=1e-5)
    assert refs[0] != refs[1]


@pytest.mark.slow
def test_windowed_filter_loss_with_corrupted_odometry_and_a_learned_motion(world):
    _, logs, motion, sensor = world
    key, resampler = jax.random.key(11), StopGradient()
    windows = filter_windows(
        logs[:1],
        motion,
        None,
        STD,
        WINDOW,
        PARTICLES,
        resampler=resampler,
        odometry_noise=(0.0, 2.0),
    )
    corruption = OdometryMotionModel.create(alphas=[2.0 * float(a) for a in motion.alphas])
    log_key = jax.random.fold_in(key, 0)
    clean = _window_reference(logs[0], motion, sensor, log_key, "evidence", resampler)
    noisy = _window_reference(
        logs[0], motion, sensor, log_key, "evidence", resampler, corruption, level=1
    )
    value = float(jax.jit(windowed_filter_loss)(sensor, windows, key))
    np.testing.assert_allclose(value, (clean + noisy) / 2, rtol=1e-5)
    assert windows.corruptions[0] is None
    np.testing.assert_allclose(np.asarray(windows.corruptions[1].alphas), 0.1, rtol=1e-5)

    # The motion model trained, the sensor frozen (bilinear: differentiable in the poses).
    frozen = sensor.replace(interpolation="bilinear")
    learn = filter_windows(
        logs, motion, frozen, STD, WINDOW, PARTICLES, resampler=resampler, train="motion"
    )
    refs = [
        _window_reference(log, motion, frozen, jax.random.fold_in(key, i), "evidence", resampler)
        for i, log in enumerate(logs)
    ]
    np.testing.assert_allclose(
        float(windowed_filter_loss(motion, learn, key)), np.mean(refs), rtol=1e-5
    )
    grad = jax.grad(windowed_filter_loss)(motion, learn, key)
    assert np.all(np.isfinite(np.asarray(grad.raw_alphas))) and np.any(grad.raw_alphas != 0.0)


@pytest.mark.slow
def test_fit_through_the_filter_windows(world):
    _, logs, motion, sensor = world
    windows = filter_windows(
        logs, motion, None, STD, WINDOW, PARTICLES, "tracking", resampler=Soft(0.5)
    )
    result = calibration.fit(
        sensor,
        windowed_filter_loss,
        windows,
        optax.adam(0.05),
        3,
        key=jax.random.key(0),
        trainable=("mixture_logits", "log_sigma"),
    )
    assert result.losses.shape == (3,) and np.all(np.isfinite(result.losses))
    assert result.skipped == 0 and float(result.params.sigma) != pytest.approx(0.2, abs=1e-6)
    # Step k's loss is the loss at the parameters before the update with fold_in(key, k).
    first = windowed_filter_loss(sensor, windows, jax.random.fold_in(jax.random.key(0), 0))
    np.testing.assert_allclose(result.losses[0], float(first), rtol=1e-5)


@pytest.mark.parametrize(
    "change, message",
    [
        (
            {"objective": "likelihood"},
            "objective must be one of evidence, tracking, got 'likelihood'",
        ),
        ({"train": "both"}, "train must be one of sensor, motion, got 'both'"),
        ({"window": 0}, "window must be an integer >= 1, got 0"),
        ({"num_particles": 2.5}, "num_particles must be an integer >= 1, got 2.5"),
        ({"window": 10}, "window must be <= 9 (log 1 has 11 steps), got 10"),
        ({"odometry_noise": (0.0, -1.0)}, "odometry_noise must be numbers >= 0, got (0.0, -1.0)"),
        ({"init_std": (0.1, 0.1)}, "init_std must have 3 entries, got shape (2,)"),
        ({"logs": ()}, "logs must hold at least one TrainingLog, got none"),
        (
            {"motion": "velocity", "odometry_noise": 1.0},
            "odometry_noise > 0 needs an OdometryMotionModel, got str",
        ),
    ],
)
def test_filter_windows_rejects_bad_settings(world, change, message):
    _, logs, motion, _ = world
    settings = dict(logs=logs, motion=motion, sensor=None, init_std=STD, window=WINDOW)
    settings.update(num_particles=PARTICLES)
    settings.update(change)
    with pytest.raises(ValueError) as info:
        filter_windows(**settings)
    assert str(info.value) == message


# ------------------------------------------------------------------ seed summary


def test_seed_summary_is_the_median_rmse_and_the_mean_of_the_rest():
    rng = np.random.default_rng(0)
    runs = [
        {
            "position_rmse_m": float(rng.uniform(0.1, 3.0)),
            "heading_rmse_deg": float(rng.uniform(1.0, 5.0)),
            "diverged_fraction": float(d),
            "degenerate_steps": int(rng.integers(0, 4)),
        }
        for d in (0.0, 0.01, 0.3, 0.04, 0.9)
    ]
    summary = metrics.seed_summary(runs, tracked_below=0.05)
    rmse = [r["position_rmse_m"] for r in runs]
    assert summary["position_rmse_m"] == sorted(rmse)[2]
    assert summary["position_rmse_m_per_seed"] == rmse
    assert summary["diverged_fraction_per_seed"] == [0.0, 0.01, 0.3, 0.04, 0.9]
    assert summary["tracked_seeds"] == 3
    for key in ("heading_rmse_deg", "diverged_fraction", "degenerate_steps"):
        assert summary[key] == pytest.approx(sum(r[key] for r in runs) / 5, rel=1e-12)
    assert metrics.seed_summary(runs[:1])["position_rmse_m"] == rmse[0]
    with pytest.raises(ValueError, match="at least one seed"):
        metrics.seed_summary([])
