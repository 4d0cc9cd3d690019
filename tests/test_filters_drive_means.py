"""jaxloc.filters.mean_trajectories: each drive's means equal mean_trajectory from the
world-frame Gaussian cloud drawn by hand with the drive's split key, follow an exact
Kalman filter on a linear-Gaussian problem, and bad arguments raise one-line errors."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct

from jaxloc import filters

A, Q, R, T = 1.0, 0.04, 0.09, 10


@struct.dataclass
class RandomWalk:  # x_t = A x_(t-1) + u_t + N(0, Q), on every coordinate of the pose
    def sample(self, key, particles, control):
        noise = math.sqrt(Q) * jax.random.normal(key, particles.shape)
        return A * particles + control[None, :] + noise


@struct.dataclass
class ObserveX:  # y_t = x_t + N(0, R), the first coordinate only
    def log_likelihood(self, observation, particles, world):
        return -0.5 * (observation - particles[:, 0]) ** 2 / R


def mean_estimator(particles, log_weights):
    w = jnp.exp(log_weights)
    mean = w @ particles
    centred = particles - mean[None, :]
    return mean, (centred * w[:, None]).T @ centred


def drives(count):
    rng = np.random.default_rng(0)
    out = []
    for _ in range(count):
        us = rng.normal(0.0, 0.2, (T, 3))
        xs = np.cumsum(us[:, 0] + rng.normal(0.0, math.sqrt(Q), T))
        ys = xs + rng.normal(0.0, math.sqrt(R), T)
        out.append((jnp.asarray(us, jnp.float32), jnp.asarray(ys, jnp.float32)))
    return out


PF = filters.particle_filter(RandomWalk(), ObserveX(), "systematic", 0.5, estimator=mean_estimator)
START = jnp.array([0.0, 1.0, 0.5])
STD = (0.3, 0.2, 0.1)


@pytest.mark.slow
def test_each_drive_is_mean_trajectory_from_a_world_frame_cloud():
    runs = drives(2)
    keys = list(jax.random.split(jax.random.key(3), 2))
    means = filters.mean_trajectories(PF, keys, START, 256, STD, runs, None)
    assert len(means) == 2 and all(isinstance(m, np.ndarray) for m in means)
    for key, (controls, observations), got in zip(keys, runs, means, strict=True):
        key_init, key_run = jax.random.split(key)
        noise = np.asarray(jax.random.normal(key_init, (256, 3)))
        particles = np.asarray(START)[None, :] + noise * np.asarray(STD, np.float32)[None, :]
        expected = filters.mean_trajectory(
            PF, key_run, jnp.asarray(particles), controls, observations
        )
        np.testing.assert_allclose(got, np.asarray(expected), rtol=0, atol=1e-6)
        assert got.shape == (T, 3)
    assert not np.allclose(means[0], means[1])  # two drives, two answers


@pytest.mark.slow
def test_the_x_estimate_follows_the_kalman_filter():
    ((controls, observations),) = drives(1)
    got = filters.mean_trajectories(PF, [jax.random.key(5)], START, 8000, STD,
                                    [(controls, observations)])[0]  # fmt: skip
    m, p, reference = float(START[0]), STD[0] ** 2, []
    for u, y in zip(np.asarray(controls)[:, 0], np.asarray(observations), strict=True):
        m, p = A * m + u, A * A * p + Q
        gain = p / (p + R)
        m, p = m + gain * (y - m), (1 - gain) * p
        reference.append(m)
    np.testing.assert_allclose(got[:, 0], reference, atol=0.02)


def test_bad_arguments_raise_one_line():
    runs = drives(2)
    with pytest.raises(ValueError, match=r"keys must have one key per drive \(2\), got 1"):
        filters.mean_trajectories(PF, [jax.random.key(0)], START, 16, STD, runs)
    keys = [jax.random.key(0)] * 2
    with pytest.raises(ValueError, match=r"init_std must have 3 entries \(m, m, rad\), got"):
        filters.mean_trajectories(PF, keys, START, 16, (0.1, 0.1), runs)
    with pytest.raises(ValueError, match=r"init_std must be finite and >= 0 .*nan"):
        filters.mean_trajectories(PF, keys, START, 16, (0.1, float("nan"), 0.1), runs)
    with pytest.raises(ValueError, match=r"num_particles must be an int >= 1 .*got 0"):
        filters.mean_trajectories(PF, keys, START, 0, STD, runs)
    with pytest.raises(
        ValueError, match=r"start must have shape \[3\] \(x, y, theta\), got \(2,\)"
    ):
        filters.mean_trajectories(PF, keys, START[:2], 16, STD, runs)
