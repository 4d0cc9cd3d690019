"""jaxloc.filters.mean_trajectory: the mean estimates of a linear-Gaussian run against an
exact Kalman filter (NumPy), exactly those of filters.run for the same key, and one
compilation for filters that differ only in their parameters."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct

from jaxloc import filters

A, Q, R, T, N = 0.9, 0.5, 0.3, 12, 4000


@struct.dataclass
class LinearGaussianMotion:  # x_t = A x_(t-1) + u_t + N(0, Q)
    def sample(self, key, particles, control):
        return A * particles + control + math.sqrt(Q) * jax.random.normal(key, particles.shape)


@struct.dataclass
class GaussianObservation:  # y_t = x_t + N(0, r)
    r: jax.Array

    def log_likelihood(self, observation, particles, world):
        return -0.5 * (observation - particles[:, 0]) ** 2 / self.r - 0.5 * jnp.log(self.r)


def mean_estimator(particles, log_weights):
    w = jnp.exp(log_weights)
    mean = w @ particles
    centred = particles - mean[None, :]
    return mean, (centred * w[:, None]).T @ centred


def kalman_means(ys, us, m=0.0, p=1.0):
    means = []
    for y, u in zip(ys, us, strict=True):
        m, p = A * m + u, A * A * p + Q
        gain = p / (p + R)
        m, p = m + gain * (y - m), (1 - gain) * p
        means.append(m)
    return np.array(means)


def problem(r=R):
    rng = np.random.default_rng(0)
    us = rng.normal(0.0, 0.5, T)
    x, ys = rng.normal(), []
    for u in us:
        x = A * x + u + rng.normal(0.0, math.sqrt(Q))
        ys.append(x + rng.normal(0.0, math.sqrt(R)))
    pf = filters.particle_filter(
        LinearGaussianMotion(), GaussianObservation(jnp.float32(r)), "systematic", 0.5,
        estimator=mean_estimator,
    )  # fmt: skip
    particles = jax.random.normal(jax.random.key(1), (N, 1))
    return pf, particles, jnp.asarray(us, jnp.float32), jnp.asarray(ys, jnp.float32), ys, us


def test_the_means_follow_the_kalman_filter():
    pf, particles, controls, observations, ys, us = problem()
    means = filters.mean_trajectory(pf, jax.random.key(2), particles, controls, observations)
    assert means.shape == (T, 1)
    np.testing.assert_allclose(np.asarray(means)[:, 0], kalman_means(ys, us), atol=0.05)


@pytest.mark.slow
def test_equals_run_and_compiles_once_per_filter_structure():
    pf, particles, controls, observations, _, _ = problem()
    key = jax.random.key(3)
    means = filters.mean_trajectory(pf, key, particles, controls, observations)
    reference = filters.run(pf, key, pf.init(key, particles), controls, observations)[1].mean
    np.testing.assert_array_equal(np.asarray(means), np.asarray(reference))
    compiled = filters.mean_trajectory._cache_size()
    other = pf.replace(sensor_model=GaussianObservation(jnp.float32(0.8)))
    changed = filters.mean_trajectory(other, key, particles, controls, observations)
    assert filters.mean_trajectory._cache_size() == compiled
    assert not np.array_equal(np.asarray(changed), np.asarray(means))
