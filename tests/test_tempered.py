"""Tests for jaxloc.sensors.Tempered: the learnable tempering factor.

- equals the wrapped model with that static temperature, cached table or not;
- d/d log_tau of the log-likelihood is the analytic ``tau * log p_1``;
- ``fit`` through the filter's log-evidence moves ``log_tau`` and the wrapped
  sensor's parameters together, and ``to_sensor`` returns a plain model.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from jaxloc import calibration, maps
from jaxloc.sensors import LaserScan, LikelihoodFieldModel, Tempered


@pytest.fixture(scope="module")
def room():
    data = np.zeros((40, 40), np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    grid = maps.OccupancyGrid.create(data, resolution=0.1)
    angles = jnp.linspace(-np.pi, np.pi, 24, endpoint=False, dtype=jnp.float32)
    pose = jnp.array([[1.5, 2.0, 0.3]])
    ranges = maps.raycast(grid, pose, angles, 8.0)[0]
    scan = LaserScan(ranges, angles, jnp.ones_like(ranges, bool))
    particles = pose + jnp.asarray(np.random.default_rng(0).normal(size=(16, 3)) * 0.1, jnp.float32)
    return grid, scan, particles


@pytest.mark.slow
def test_tempered_equals_the_static_temperature(room):
    grid, scan, particles = room
    model = LikelihoodFieldModel.create(sigma=0.1, max_range=8.0, temperature=0.3)
    wrapped = Tempered.create(model)
    np.testing.assert_allclose(
        np.asarray(wrapped.log_likelihood(scan, particles, grid)),
        np.asarray(model.log_likelihood(scan, particles, grid)),
        rtol=1e-5,
    )
    cached = Tempered.create(model.precompute(grid), temperature=0.5)
    np.testing.assert_allclose(
        np.asarray(cached.log_likelihood(scan, particles, grid)),
        np.asarray(model.replace(temperature=0.5).log_likelihood(scan, particles, grid)),
        rtol=1e-4,
    )
    assert calibration.uncached(cached).sensor.table is None
    assert cached.to_sensor().temperature == pytest.approx(0.5)
    with pytest.raises(ValueError, match="temperature"):
        Tempered.create(model, temperature=-1.0)


@pytest.mark.slow
def test_gradient_in_log_temperature_is_analytic(room):
    grid, scan, particles = room
    wrapped = Tempered.create(LikelihoodFieldModel.create(sigma=0.1, max_range=8.0), 0.4)
    grad = jax.grad(lambda m: jnp.sum(m.log_likelihood(scan, particles, grid)))(wrapped)
    untempered = jnp.sum(wrapped.sensor.log_likelihood(scan, particles, grid))
    np.testing.assert_allclose(float(grad.log_temperature), 0.4 * float(untempered), rtol=1e-4)
    assert np.isfinite(float(grad.sensor.log_sigma))


@pytest.mark.slow
def test_fit_learns_the_temperature_through_the_filter(room):
    grid, scan, particles = room
    from jaxloc.motion import OdometryMotionModel

    motion = OdometryMotionModel.create(alphas=(0.05, 0.05, 0.05, 0.05))
    steps = 6
    scans = jax.tree_util.tree_map(lambda x: jnp.stack([x] * steps), scan)
    controls = jnp.zeros((steps, 3))
    start = Tempered.create(LikelihoodFieldModel.create(sigma=0.1, max_range=8.0), 0.05)

    def loss(model, data, key):
        return calibration.negative_log_evidence(motion, model, key, particles, *data, grid)

    result = calibration.fit(
        start, loss, (controls, scans), optax.adam(0.1), 10, key=jax.random.key(0)
    )
    assert float(result.params.log_temperature) != float(start.log_temperature)
    assert result.final_loss < result.losses[0]
    assert isinstance(result.params.to_sensor(), LikelihoodFieldModel)
