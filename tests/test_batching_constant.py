"""jaxloc.batching.Constant: compared and hashed by value (PRNG keys by their key data),
traced as compile-time constants (one compilation per value, the same numbers as a program
that closes over the values); a traced value is refused with a one-line error."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxloc.batching import Constant


def test_equal_by_value_and_hashable():
    a = Constant({"w": jnp.arange(3.0), "n": 2})
    assert a == Constant({"w": jnp.arange(3.0), "n": 2})
    assert hash(a) == hash(Constant({"w": jnp.arange(3.0), "n": 2}))
    assert a != Constant({"w": jnp.arange(3.0) + 1, "n": 2})
    assert a != Constant({"w": jnp.arange(3.0), "n": 3})
    assert a != Constant({"w": jnp.arange(3, dtype=jnp.int32), "n": 2})  # another dtype
    assert jax.tree_util.tree_leaves(a) == []
    np.testing.assert_array_equal(a.value["w"], np.arange(3.0))


def test_one_compilation_per_value_and_the_closed_over_numbers():
    traces = []

    @jax.jit
    def affine(x, constant):
        traces.append(1)
        weights, bias = constant
        return jnp.tanh(x @ weights + bias[None])

    rng = np.random.default_rng(0)
    x = jnp.asarray(rng.normal(size=(4, 3)), jnp.float32)
    weights = jnp.asarray(rng.normal(size=(3, 2)), jnp.float32)
    bias = jnp.asarray(rng.normal(size=2), jnp.float32)
    first = affine(x, Constant((weights, bias)))
    again = affine(x, Constant((jnp.array(weights), jnp.array(bias))))  # equal values
    assert len(traces) == 1
    np.testing.assert_array_equal(first, again)
    closed = jax.jit(lambda x: jnp.tanh(x @ weights + bias[None]))(x)
    np.testing.assert_array_equal(first, closed)
    affine(x, Constant((weights, bias + 1)))
    assert len(traces) == 2


def test_keys_by_their_data_and_traced_values_refused():
    key = jax.random.key(3)
    assert Constant((key, 1.0)) == Constant((jax.random.key(3), 1.0))
    assert Constant((key, 1.0)) != Constant((jax.random.key(4), 1.0))
    draw = jax.jit(lambda c: jax.random.normal(c[0], (2,)) * c[1])
    np.testing.assert_array_equal(draw(Constant((key, 2.0))), jax.random.normal(key, (2,)) * 2.0)
    with pytest.raises(ValueError, match=r"Constant holds concrete values .*shape \(2,\)"):
        jax.jit(lambda x: Constant(x).value)(jnp.ones(2))
