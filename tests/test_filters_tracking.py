"""jaxloc.filters.track_from_starts: a batch of drives tracked from known starts equals the
per-drive loop of filters.run with the documented keys, follows an accurate position
sensor, and compiles once for sensor models that differ only in their parameters;
track_conditions gives every condition its drive's keys, start and controls."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct

from jaxloc import filters
from jaxloc.filters import tracking
from jaxloc.motion import OdometryMotionModel

B, T, N, STD = 3, 10, 256, (0.3, 0.3, 0.05)


@struct.dataclass
class PositionSensor:  # z = (x, y) + N(0, sigma^2 I)
    sigma: jax.Array

    def log_likelihood(self, observation, particles, world):
        return (
            -0.5 * jnp.sum((particles[:, :2] - observation[None, :]) ** 2, axis=1) / self.sigma**2
        )


def drives():
    """Straight drives with a turn: true poses [B, T, 3], increments [B, T, 3] and noisy
    position observations [B, T, 2]."""
    rng = np.random.default_rng(0)
    truth = np.zeros((B, T, 3))
    for b in range(B):
        pose = np.array([b, -b, 0.3 * b])
        for t in range(T):
            truth[b, t] = pose
            pose = pose + np.array([0.5 * np.cos(pose[2]), 0.5 * np.sin(pose[2]), 0.05])
    increments = np.zeros_like(truth)
    for b in range(B):
        for t in range(1, T):
            d = truth[b, t] - truth[b, t - 1]
            c, s = np.cos(truth[b, t - 1, 2]), np.sin(truth[b, t - 1, 2])
            increments[b, t] = [c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2]]
    observations = truth[..., :2] + rng.normal(0.0, 0.05, (B, T, 2))
    return tuple(jnp.asarray(x, jnp.float32) for x in (truth, increments, observations))


def make_filter(sigma=0.1):
    motion = OdometryMotionModel.create(alphas=(0.01, 0.01, 0.01, 0.01))
    return filters.particle_filter(motion, PositionSensor(jnp.float32(sigma)), "systematic", 0.5)


@pytest.mark.slow
def test_equals_the_per_drive_loop_of_run():
    truth, increments, observations = drives()
    pf, keys = make_filter(), jax.random.split(jax.random.key(3), B)
    means = filters.track_from_starts(pf, keys, truth[:, 0], increments, observations, None, N, STD)
    assert means.shape == (B, T, 3)
    for b in range(B):
        key_init, key_run = jax.random.split(keys[b])
        particles = filters.gaussian_pose_particles(key_init, truth[b, 0], N, STD)
        state = pf.init(key_init, particles)
        _, infos, _ = filters.run(pf, key_run, state, increments[b], observations[b])
        np.testing.assert_allclose(means[b], infos.mean, atol=1e-4)


@pytest.mark.slow
def test_follows_an_accurate_position_sensor():
    truth, increments, observations = drives()
    keys = jax.random.split(jax.random.key(4), B)
    means = filters.track_from_starts(
        make_filter(0.05), keys, truth[:, 0], increments, observations, None, N, STD
    )
    errors = np.linalg.norm(np.asarray(means[..., :2]) - np.asarray(truth[..., :2]), axis=-1)
    assert errors.mean() < 0.1  # the sensor's noise is 0.05 m per axis


@pytest.mark.slow
def test_one_compilation_for_models_of_one_structure():
    truth, increments, observations = drives()
    keys = jax.random.split(jax.random.key(5), B)
    pf = make_filter(0.1)
    first = filters.track_from_starts(pf, keys, truth[:, 0], increments, observations, None, N, STD)
    compiled = tracking._track._cache_size()
    other = pf.replace(sensor_model=PositionSensor(jnp.float32(0.5)))
    second = filters.track_from_starts(
        other, keys, truth[:, 0], increments, observations, None, N, STD
    )
    assert tracking._track._cache_size() == compiled
    assert not np.allclose(first, second)  # the parameters are arguments, not constants


@pytest.mark.slow
def test_conditions_share_the_keys_starts_and_controls_of_their_drive():
    truth, increments, observations = drives()
    keys = jax.random.split(jax.random.key(7), B)
    shifted = jnp.stack([observations, observations + 0.2])  # [C = 2, B, T, 2]
    paired = filters.track_conditions(
        make_filter(), keys, truth[:, 0], increments, shifted, None, N, STD
    )
    assert paired.shape == (2, B, T, 3)
    for c in range(2):
        alone = filters.track_from_starts(
            make_filter(), keys, truth[:, 0], increments, shifted[c], None, N, STD
        )
        np.testing.assert_allclose(paired[c], alone, atol=1e-4)


@pytest.mark.parametrize(
    "num_particles, init_std, message",
    [
        (0, STD, "num_particles must be >= 1, got 0"),
        (N, (0.1, 0.1), r"init_std must have 3 entries \(m, m, rad\), got \[0.1, 0.1\]"),
    ],
)
def test_bad_sizes_raise(num_particles, init_std, message):
    truth, increments, observations = drives()
    keys = jax.random.split(jax.random.key(6), B)
    with pytest.raises(ValueError, match=message):
        filters.track_from_starts(
            make_filter(), keys, truth[:, 0], increments, observations, None, num_particles,
            init_std,
        )  # fmt: skip
