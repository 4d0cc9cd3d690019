"""jaxloc.random against jax.random: the same numbers, bit for bit."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxloc import random as jl_random

normal_jit = jax.jit(jl_random.normal, static_argnums=(1, 2))
columns_jit = jax.jit(jl_random.normal_columns, static_argnums=(1, 2, 3))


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


def test_columns_equal_the_columns_of_a_2d_draw():
    key = jax.random.key(11)
    expected = jax.random.normal(key, (1000, 3))
    for got in (jl_random.normal_columns(key, 1000, 3), columns_jit(key, 1000, 3)):
        assert len(got) == 3
        for j in range(3):
            _same(got[j], expected[:, j])


def test_vmap_over_keys_raw_keys_and_float64():
    keys = jax.random.split(jax.random.key(3), 6)
    _same(
        jax.jit(jax.vmap(lambda k: jl_random.normal(k, (257,))))(keys),
        jax.vmap(lambda k: jax.random.normal(k, (257,)))(keys),
    )
    stacked = jax.jit(jax.vmap(lambda k: jnp.stack(jl_random.normal_columns(k, 50, 4), -1)))
    _same(stacked(keys), jax.vmap(lambda k: jax.random.normal(k, (50, 4)))(keys))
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
    columns = jl_random.normal_columns(rbg, 10, 2)
    _same(jnp.stack(columns, -1), jax.random.normal(rbg, (10, 2)))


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


def test_odometry_fused_draws_sample_the_same_motion():
    from jaxloc.motion import OdometryMotionModel

    plain = OdometryMotionModel.create(alphas=(0.05, 0.02, 0.05, 0.02))
    fused = OdometryMotionModel.create(alphas=(0.05, 0.02, 0.05, 0.02), fused_draws=True)
    poses = jax.random.normal(jax.random.key(1), (500, 3))
    control = jnp.array([0.3, 0.02, 0.1])
    key = jax.random.key(4)
    a = jax.jit(plain.sample)(key, poses, control)
    b = jax.jit(fused.sample)(key, poses, control)
    # The same draws; only XLA's rounding of the arithmetic around them may differ.
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=0, atol=1e-5)
    assert not np.allclose(np.asarray(a), np.asarray(poses), atol=1e-3)
