"""jaxloc.random against jax.random: the same numbers, bit for bit."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxloc import random as jl_random

normal_jit = jax.jit(jl_random.normal, static_argnums=(1, 2))


def _same(a, b):
    a, b = np.asarray(a), np.asarray(b)
    assert a.dtype == b.dtype and a.shape == b.shape
    np.testing.assert_array_equal(a.reshape(-1).view(np.uint8), b.reshape(-1).view(np.uint8))


@pytest.mark.parametrize("seed", [0, 7, 2**31 + 5])
@pytest.mark.parametrize("shape", [(), (1,), (5, 3), (4096,), (3, 2, 7)])
def test_normal_equals_jax_random_normal(seed, shape):
    key = jax.random.key(seed)
    expected = jax.random.normal(key, shape)
    _same(jl_random.normal(key, shape), expected)
    _same(normal_jit(key, shape), expected)


@pytest.mark.slow
def test_vmap_over_keys_raw_keys_and_float64():
    keys = jax.random.split(jax.random.key(3), 6)
    _same(
        jax.jit(jax.vmap(lambda k: jl_random.normal(k, (257,))))(keys),
        jax.vmap(lambda k: jax.random.normal(k, (257,)))(keys),
    )
    batched_2d = jax.jit(jax.vmap(lambda k: jl_random.normal(k, (50, 4))))
    _same(batched_2d(keys), jax.vmap(lambda k: jax.random.normal(k, (50, 4)))(keys))
    _same(jl_random.normal(keys[0], (0, 3)), jax.random.normal(keys[0], (0, 3)))
    with pytest.raises(ValueError, match="non-negative"):
        jl_random.normal(keys[0], (-1, 3))
    raw = jax.random.PRNGKey(5)  # a legacy uint32[2] key
    _same(jl_random.normal(raw, (100,)), jax.random.normal(raw, (100,)))
    with jax.enable_x64(True):
        key = jax.random.key(9)
        _same(
            jl_random.normal(key, (300,), jnp.float64),
            jax.random.normal(key, (300,), jnp.float64),
        )


def test_other_key_implementations_and_dtypes_fall_back():
    rbg = jax.random.key(1, impl="rbg")
    _same(jl_random.normal(rbg, (64,)), jax.random.normal(rbg, (64,)))
    key = jax.random.key(2)
    _same(jl_random.normal(key, (64,), jnp.bfloat16), jax.random.normal(key, (64,), jnp.bfloat16))


def test_threefry_matches_jax_bits():
    # jax.random.bits (32-bit, partitionable) XORs the two Threefry words of the flat index.
    key = jax.random.key(123)
    data = jax.random.key_data(key)
    counts = jnp.arange(1000, dtype=jnp.uint32)
    a, b = jl_random.threefry2x32(data[0], data[1], jnp.zeros_like(counts), counts)
    _same(a ^ b, jax.random.bits(key, (1000,), jnp.uint32))


def test_several_keys_are_not_taken_for_one():
    keys = jax.random.split(jax.random.key(0), 2)  # typed, shape (2,): two keys, not one
    with pytest.raises(Exception) as expected:
        jax.random.normal(keys, (3,))
    with pytest.raises(type(expected.value)):
        jl_random.normal(keys, (3,))


def _likelihood_field_run(motion):
    """A jitted 8-step likelihood-field filter run in a 10 x 4 m corridor."""
    from jaxloc import filters
    from jaxloc.sensors import LikelihoodFieldModel, select_beams
    from jaxloc.sim import corridor_grid

    grid = corridor_grid(10.0, 4.0, 0.1)
    sensor = LikelihoodFieldModel.create(sigma=0.2, max_range=10.0).precompute(grid)
    steps = 8
    angles = jnp.linspace(-1.5, 1.5, 9)
    scan = select_beams(jnp.full((9,), 1.9), angles, 9, 0.0, 10.0)
    scans = jax.tree_util.tree_map(lambda x: jnp.stack([x] * steps), scan)
    controls = jnp.tile(jnp.array([[0.2, 0.0, 0.05]]), (steps, 1))
    particles = jnp.array([[3.0, 2.0, 0.0]]) + 0.2 * jax.random.normal(jax.random.key(2), (300, 3))

    def run(key):
        pf = filters.particle_filter(motion, sensor, ess_threshold=1.0)
        final, infos, _ = filters.run(pf, key, pf.init(key, particles), controls, scans, grid)
        return final.log_evidence, infos.mean, infos.covariance

    return jax.jit(run)(jax.random.key(9))


@pytest.mark.slow
def test_filter_with_jaxloc_draws_equals_jax_random_to_the_bit(monkeypatch):
    """A jitted likelihood-field filter run whose odometry noise comes from
    jaxloc.random.normal (the default) gives the log-evidence and estimates of the same
    run drawing with jax.random.normal, bit for bit. (Not guaranteed for every consumer:
    XLA's fused multiply-adds depend on what is fused with what, see jaxloc.random.)"""
    from jaxloc.motion import OdometryMotionModel
    from jaxloc.motion import odometry as odometry_lib

    motion = OdometryMotionModel.create(alphas=(0.05, 0.02, 0.05, 0.02))
    ours = _likelihood_field_run(motion)

    def jax_draws(key, rows, columns, dtype):
        return jax.random.normal(key, (rows * columns,), dtype=dtype).reshape(rows, columns)

    monkeypatch.setattr(odometry_lib, "_flat_normal", jax_draws)
    reference = _likelihood_field_run(motion)
    for a, b in zip(ours, reference, strict=True):
        _same(a, b)
