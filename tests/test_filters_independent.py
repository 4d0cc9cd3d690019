"""jaxloc.filters.run_independent: B independent runs in chunks equal single runs with the
keys fold_in(key_b, t), whatever the chunk size."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxloc import filters
from jaxloc.filters import independent
from jaxloc.motion.linear import LinearGaussianMotionModel
from jaxloc.sensors.linear import LinearGaussianSensor

B, T, N = 3, 11, 64


def _moments(particles, log_weights):
    w = jnp.exp(log_weights)
    mean = w @ particles
    centred = particles - mean[None, :]
    return mean, (centred * w[:, None]).T @ centred


@pytest.fixture(scope="module")
def problem():
    motion = LinearGaussianMotionModel.create(jnp.array([[0.9]]), noise_std=0.5)
    sensor = LinearGaussianSensor.create(jnp.array([[1.0]]), noise_std=0.7)
    pf = filters.particle_filter(motion, sensor, "systematic", 0.5, estimator=_moments)
    rng = np.random.default_rng(0)
    observations = jnp.asarray(rng.normal(size=(B, T, 1)), jnp.float32)
    controls = jnp.zeros((B, T, 1))
    keys = jax.random.split(jax.random.key(0), B)
    particles = jax.vmap(lambda k: jax.random.normal(k, (N, 1)))(keys)
    states = jax.vmap(pf.init)(keys, particles)
    return pf, keys, states, controls, observations


def _single(pf, key, state, controls, observations):
    step_keys = jax.vmap(lambda t: jax.random.fold_in(key, t))(jnp.arange(T, dtype=jnp.int32))
    return jax.jit(filters.run_with_keys)(pf, step_keys, state, controls, observations)


@pytest.mark.slow
@pytest.mark.parametrize("chunk_size", [1, 4, T, 100])
def test_runs_equal_single_runs_whatever_the_chunk_size(problem, chunk_size):
    pf, keys, states, controls, observations = problem
    result = filters.run_independent(
        pf, keys, states, controls, observations, chunk_size=chunk_size, fields=("mean", "ess")
    )
    assert set(result.infos) == {"mean", "ess"}
    assert result.infos["mean"].shape == (B, T, 1) and result.infos["ess"].shape == (B, T)
    for b in range(B):
        state = jax.tree_util.tree_map(lambda x, b=b: x[b], states)
        final, infos, _ = _single(pf, keys[b], state, controls[b], observations[b])
        np.testing.assert_allclose(result.infos["mean"][b], infos.mean, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(result.infos["ess"][b], infos.ess, rtol=1e-5)
        np.testing.assert_allclose(
            result.states.particles[b], final.particles, rtol=1e-5, atol=1e-6
        )


@pytest.mark.slow
def test_chunk_size_does_not_change_a_bit(problem):
    pf, keys, states, controls, observations = problem
    one, many = (
        filters.run_independent(pf, keys, states, controls, observations, chunk_size=c)
        for c in (T, 3)
    )
    np.testing.assert_array_equal(one.infos["mean"], many.infos["mean"])
    np.testing.assert_array_equal(one.states.particles, many.states.particles)
    assert one.compile_time_s >= 0 and one.wall_time_s >= 0


def test_the_filter_is_an_argument_of_one_program(problem):
    pf, keys, states, controls, observations = problem
    filters.run_independent(pf, keys, states, controls, observations, chunk_size=4)
    before = independent._chunk._cache_size()
    other = pf.replace(motion_model=pf.motion_model.replace(log_noise_std=jnp.log(jnp.ones(1))))
    filters.run_independent(other, keys, states, controls, observations, chunk_size=4)
    assert independent._chunk._cache_size() == before


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"chunk_size": 0}, "chunk_size must be >= 1, got 0"),
        ({"fields": ("mean", "median")}, "fields: unknown info field 'median'; known: ess, "),
    ],
)
def test_bad_arguments_raise(problem, kwargs, message):
    pf, keys, states, controls, observations = problem
    with pytest.raises(ValueError) as info:
        filters.run_independent(pf, keys, states, controls, observations, **kwargs)
    assert str(info.value).startswith(message)
