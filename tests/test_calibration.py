"""Tests for jaxloc.calibration.fit and the calibration losses.

- ``fit`` reaches the analytic minimiser of a quadratic, leaves frozen leaves bit
  for bit unchanged, uses a fresh key per step for stochastic losses, skips
  non-finite gradients, and takes its data as a jit argument (compiled once);
- ``measurement_nll`` equals the sensor's own log-likelihood summed by hand, and
  gradient descent on it recovers the beam-model parameters of simulated beams;
- ``negative_log_evidence`` equals the filter's own log-evidence.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from jaxloc import calibration, maps
from jaxloc.calibration import fit, measurement_nll, negative_log_evidence
from jaxloc.motion import OdometryMotionModel
from jaxloc.sensors import BeamModel, LaserScan


def test_fit_reaches_the_quadratic_minimum_and_freezes():
    target = {"a": jnp.array([1.0, -2.0]), "b": jnp.array(3.0)}
    params = {"a": jnp.zeros(2), "b": jnp.array(0.5)}
    loss = lambda p, d: jnp.sum((p["a"] - d["a"]) ** 2) + (p["b"] - d["b"]) ** 2
    result = fit(params, loss, target, optax.adam(0.1), 300)
    np.testing.assert_allclose(np.asarray(result.params["a"]), [1.0, -2.0], atol=1e-3)
    assert result.losses.shape == (300,) and result.losses[0] > result.final_loss
    assert result.final_loss < 1e-5 and result.skipped == 0

    frozen = fit(params, loss, target, optax.adam(0.1), 50, trainable=("a",))
    assert float(frozen.params["b"]) == 0.5
    with pytest.raises(ValueError, match="no parameter named"):
        fit(params, loss, target, optax.adam(0.1), 5, trainable=("c",))
    with pytest.raises(ValueError, match="steps"):
        fit(params, loss, target, optax.adam(0.1), 0)


def test_fit_with_a_key_and_a_non_finite_step():
    seen = []

    def loss(p, data, key):
        noise = jax.random.normal(key, ())
        jax.debug.callback(lambda n: seen.append(float(n)), noise)
        # sqrt of a negative number below p = -2: a NaN gradient, so the step is skipped.
        return (p - data) ** 2 + jnp.sqrt(p + 2.0) + 0.0 * noise

    result = fit(jnp.array(-3.0), loss, jnp.array(1.0), optax.sgd(0.1), 5, key=jax.random.key(0))
    assert result.skipped == 5  # every gradient is NaN: the params never move
    assert float(result.params) == -3.0
    assert len(set(seen)) >= 5  # a fresh key each step


def test_fit_passes_data_as_an_argument_and_compiles_once():
    traces = []

    def loss(p, d):
        traces.append(1)
        return d["scale"] * jnp.sum((p - d["target"]) ** 2)

    optimizer = optax.sgd(0.1)
    first = fit(jnp.zeros(3), loss, {"target": jnp.ones(3), "scale": 0.5}, optimizer, 20)
    traced = len(traces)
    # New data of the same shape: the cached programs run it, nothing is traced again.
    second = fit(jnp.zeros(3), loss, {"target": 2.0 * jnp.ones(3), "scale": 0.5}, optimizer, 20)
    assert len(traces) == traced
    # Gradient descent on 0.5 |p - t|^2 from 0: p_k = t (1 - 0.9^k).
    np.testing.assert_allclose(np.asarray(first.params), 1.0 - 0.9**20, rtol=1e-5)
    np.testing.assert_allclose(np.asarray(second.params), 2.0 * (1.0 - 0.9**20), rtol=1e-5)
    # A Python number in the data is a compile-time constant: a new value compiles again.
    fit(jnp.zeros(3), loss, {"target": jnp.ones(3), "scale": 0.25}, optimizer, 20)
    assert len(traces) > traced


@pytest.fixture(scope="module")
def beam_data():
    """Beams drawn from a known beam model at known poses in a box room."""
    data = np.zeros((60, 60), np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    grid = maps.OccupancyGrid.create(data, resolution=0.1)
    true = BeamModel.create(0.7, 0.15, 0.05, 0.1, sigma_hit=0.1, lambda_short=2.0, max_range=8.0)
    key = jax.random.key(0)
    poses = jnp.concatenate(
        [jax.random.uniform(key, (40, 2), minval=1.0, maxval=5.0), jnp.zeros((40, 1))], axis=1
    )
    angles = jnp.linspace(-np.pi, np.pi, 90, endpoint=False, dtype=jnp.float32)
    expected = maps.raycast(grid, poses, angles, true.max_range)
    ranges = true.sample_ranges(jax.random.key(1), expected)
    scans = LaserScan(ranges, jnp.broadcast_to(angles, ranges.shape), jnp.ones(ranges.shape, bool))
    return grid, true, poses, scans


@pytest.mark.slow
def test_measurement_nll_is_the_sensor_likelihood(beam_data):
    grid, true, poses, scans = beam_data
    value = jax.jit(measurement_nll)(true, scans, poses, grid)
    manual = [
        float(
            true.log_likelihood(
                jax.tree_util.tree_map(lambda x, t=t: x[t], scans), poses[t : t + 1], grid
            )[0]
        )
        for t in range(3)
    ]
    first3 = jax.jit(measurement_nll)(
        true, jax.tree_util.tree_map(lambda x: x[:3], scans), poses[:3], grid
    )
    np.testing.assert_allclose(float(first3), -np.mean(manual), rtol=1e-5)
    assert np.isfinite(float(value))
    with pytest.raises(ValueError, match="leading size"):
        measurement_nll(true, scans, poses[:5], grid)


@pytest.mark.slow
def test_gradient_descent_recovers_the_beam_model(beam_data):
    grid, true, poses, scans = beam_data
    start = BeamModel.create(0.4, 0.3, 0.1, 0.2, sigma_hit=0.3, lambda_short=1.5, max_range=8.0)
    result = fit(
        start, lambda m, d: measurement_nll(m, d, poses, grid), scans, optax.adam(0.05), 400
    )
    learned = result.params
    np.testing.assert_allclose(np.asarray(learned.weights), np.asarray(true.weights), atol=0.02)
    np.testing.assert_allclose(float(learned.sigma_hit), 0.1, rtol=0.1)
    # lambda_short is the least identifiable (540 short readings here): 2.21 was seen.
    np.testing.assert_allclose(float(learned.lambda_short), 2.0, rtol=0.15)
    # The optimum of this sample's likelihood is at least as good as the truth.
    assert result.final_loss <= float(measurement_nll(true, scans, poses, grid)) + 1e-4


@pytest.mark.slow
def test_negative_log_evidence_is_the_filters_evidence():
    from jaxloc.filters import particle_filter, run

    class Sensor:
        def log_likelihood(self, observation, particles, world):
            return -0.5 * jnp.sum((particles[:, :2] - observation[None, :]) ** 2, axis=1)

    motion = OdometryMotionModel.create(alphas=(0.1, 0.1, 0.1, 0.1))
    controls = jnp.tile(jnp.array([[0.3, 0.0, 0.1]]), (5, 1))
    observations = jnp.cumsum(jnp.tile(jnp.array([[0.3, 0.0]]), (5, 1)), axis=0)
    particles = jnp.zeros((64, 3))
    key = jax.random.key(3)
    loss = negative_log_evidence(motion, Sensor(), key, particles, controls, observations)
    pf = particle_filter(motion, Sensor(), "systematic", ess_threshold=1.0)
    final, _, _ = run(pf, key, pf.init(key, particles), controls, observations)
    np.testing.assert_allclose(float(loss), -float(final.log_evidence) / 5, rtol=1e-6)
    grad = jax.grad(negative_log_evidence)(motion, Sensor(), key, particles, controls, observations)
    assert np.all(np.isfinite(np.asarray(grad.raw_alphas)))
    assert calibration.fit is fit
