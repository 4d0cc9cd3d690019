"""jaxloc.calibration.drives: candidate poses against a NumPy composition, both drive losses
against their per-frame and per-drive definitions, scores on held-out keys, and the fit
recipe lowering its own loss."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from flax import struct

from jaxloc import calibration, filters
from jaxloc.motion import OdometryMotionModel

B, T, C, N, STD = 2, 6, 8, 64, (0.2, 0.2, 0.05)


@struct.dataclass
class PositionSensor:  # z = (x, y) + N(0, sigma^2 I), sigma = exp(log_sigma)
    log_sigma: jax.Array

    def log_likelihood(self, observation, particles, world):
        squared = jnp.sum((particles[:, :2] - observation[None, :]) ** 2, axis=1)
        return -0.5 * squared * jnp.exp(-2.0 * self.log_sigma) - 2.0 * self.log_sigma


def drives(sensor_sigma=0.3):
    rng = np.random.default_rng(1)
    headings = rng.uniform(-np.pi, np.pi, (B, 1))
    steps = np.arange(T)[None, :]
    truth = np.stack(
        [0.4 * steps * np.cos(headings), 0.4 * steps * np.sin(headings), np.repeat(headings, T, 1)],
        axis=-1,
    )
    increments = np.zeros_like(truth)
    increments[:, 1:, 0] = 0.4
    observations = truth[..., :2] + rng.normal(0.0, sensor_sigma, (B, T, 2))
    truth, increments, observations = (
        jnp.asarray(x, jnp.float32) for x in (truth, increments, observations)
    )
    motion = OdometryMotionModel.create(alphas=(0.01, 0.01, 0.01, 0.01))
    return calibration.TrackingDrives(
        None, motion, filters.Soft(0.5), N, STD, truth[:, 0], increments, observations, truth
    )


def test_candidate_poses_compose_the_noise_in_the_pose_frame():
    key = jax.random.key(0)
    poses = jnp.asarray([[1.0, 2.0, 0.5], [-1.0, 0.0, 3.0]], jnp.float32)
    candidates = np.asarray(calibration.sample_candidate_poses(key, poses, C, (1.0, 0.5, 0.2)))
    noise = np.asarray(jax.random.normal(key, (2, C, 3))) * np.array([1.0, 0.5, 0.2])
    x, y, th = (np.asarray(poses)[:, None, i] for i in range(3))
    expected_x = x + np.cos(th) * noise[..., 0] - np.sin(th) * noise[..., 1]
    expected_y = y + np.sin(th) * noise[..., 0] + np.cos(th) * noise[..., 1]
    np.testing.assert_allclose(candidates[..., 0], expected_x, atol=1e-5)
    np.testing.assert_allclose(candidates[..., 1], expected_y, atol=1e-5)
    turn = np.remainder(candidates[..., 2] - (th + noise[..., 2]) + np.pi, 2 * np.pi) - np.pi
    np.testing.assert_allclose(turn, 0.0, atol=1e-5)


@pytest.mark.slow
def test_candidate_nll_of_frames_is_the_per_frame_normalised_likelihood():
    data = drives()
    sensor = PositionSensor(jnp.float32(math.log(0.3)))
    poses = data.reference.reshape(-1, 3)
    candidates = calibration.sample_candidate_poses(jax.random.key(2), poses, C, (1.0, 1.0, 0.2))
    frames = calibration.CandidateFrames(None, data.observations.reshape(-1, 2), poses, candidates)
    terms = []
    for z, pose, others in zip(frames.observations, poses, candidates, strict=True):
        scored = np.asarray(sensor.log_likelihood(z, jnp.concatenate([pose[None], others]), None))
        terms.append(np.log(np.sum(np.exp(scored - scored.max()))) + scored.max() - scored[0])
    loss = calibration.evaluate_loss(calibration.frames_candidate_nll, sensor, frames)
    assert loss == pytest.approx(float(np.mean(terms)), rel=1e-5)


@pytest.mark.slow
def test_drives_tracking_loss_is_the_mean_of_the_per_drive_losses():
    data, key = drives(), jax.random.key(3)
    sensor = PositionSensor(jnp.float32(math.log(0.3)))
    per_drive = []
    for b, run_key in enumerate(jax.random.split(key, B)):
        particles = filters.gaussian_pose_particles(run_key, data.starts[b], N, STD)
        loss = calibration.tracking_loss(
            data.motion, sensor, run_key, particles, data.controls[b], data.observations[b],
            data.reference[b], None, data.resampler,
        )  # fmt: skip
        per_drive.append(loss)
    loss = calibration.evaluate_loss(calibration.drives_tracking_loss, sensor, data, key)
    assert loss == pytest.approx(float(np.mean(per_drive)), rel=1e-4)


@pytest.mark.slow
def test_loss_over_keys_is_the_mean_and_standard_error():
    data = drives()
    sensor = PositionSensor(jnp.float32(math.log(0.3)))
    keys = [jax.random.fold_in(jax.random.key(4), i) for i in range(5)]
    values = [
        calibration.evaluate_loss(calibration.drives_tracking_loss, sensor, data, k) for k in keys
    ]
    mean, sem = calibration.loss_over_keys(calibration.drives_tracking_loss, sensor, data, keys)
    assert mean == pytest.approx(np.mean(values))
    assert sem == pytest.approx(np.std(values, ddof=1) / math.sqrt(5))
    one = calibration.loss_over_keys(calibration.drives_tracking_loss, sensor, data, keys[:1])
    assert one == (pytest.approx(values[0]), 0.0)


@pytest.mark.slow
def test_fit_on_drives_lowers_the_likelihood_loss_and_scores_both_models():
    data, key = drives(sensor_sigma=0.3), jax.random.key(5)
    start = PositionSensor(jnp.float32(math.log(3.0)))  # far too flat
    result = calibration.fit_on_drives(
        start, data, "likelihood", optax.adam(0.1), 60, key, num_candidates=C,
        candidate_std=(1.0, 1.0, 0.2), num_eval_keys=4,
    )  # fmt: skip
    assert set(result.losses) == {"start", "learned"}
    for scores in result.losses.values():
        assert set(scores) == {"likelihood_nll", "tracking_loss_m2", "tracking_loss_m2_sem"}
    assert result.losses["learned"]["likelihood_nll"] < result.losses["start"]["likelihood_nll"]
    assert float(jnp.exp(result.fit.params.log_sigma)) < 1.5
    # The start score is the likelihood loss on the documented candidates.
    poses = data.reference.reshape(-1, 3)
    candidates = calibration.sample_candidate_poses(
        jax.random.split(key, 3)[0], poses, C, (1.0, 1.0, 0.2)
    )
    frames = calibration.CandidateFrames(None, data.observations.reshape(-1, 2), poses, candidates)
    expected = calibration.evaluate_loss(calibration.frames_candidate_nll, start, frames)
    assert result.losses["start"]["likelihood_nll"] == expected
    summary = result.summary("hand_set", window=3)
    history = np.asarray(result.fit.losses)
    assert summary["loss_history"] == {
        "first_3_iterations_mean": pytest.approx(history[:3].mean()),
        "last_3_iterations_mean": pytest.approx(history[57:].mean()),
    }
    assert summary["iterations"] == 60 and summary["skipped_steps"] == 0
    assert summary["training_losses"] == {"hand_set": result.losses["start"],
                                          "learned": result.losses["learned"]}  # fmt: skip


@pytest.mark.parametrize(
    "loss, eval_keys, message",
    [
        ("mean", 4, "loss must be one of likelihood, tracking, got 'mean'"),
        ("tracking", 0, "num_eval_keys must be >= 1, got 0"),
    ],
)
def test_fit_on_drives_rejects_bad_options(loss, eval_keys, message):
    with pytest.raises(ValueError, match=message):
        calibration.fit_on_drives(
            PositionSensor(jnp.float32(0.0)), drives(), loss, optax.adam(0.1), 2,
            jax.random.key(0), num_candidates=C, candidate_std=(1.0, 1.0, 0.2),
            num_eval_keys=eval_keys,
        )  # fmt: skip
