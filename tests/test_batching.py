"""jaxloc.batching: ``map_batched`` equals a plain ``jax.vmap`` for every method and
batch size; padding, unpadding and the static/traced split; compiled once per shape."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxloc import batching, sharding

B, D = 10, 5


def item(x, weights, key):
    """One item: a pytree out, a reduction over the item, a draw from its own key."""
    noise = jax.random.normal(key, ())
    return {"score": jnp.sum(jnp.sin(x) * weights) + noise, "twice": 2.0 * x}


@pytest.fixture(scope="module")
def inputs():
    x = jax.random.normal(jax.random.key(0), (B, D))
    weights = jnp.linspace(-1.0, 1.0, D)
    keys = jax.random.split(jax.random.key(1), B)
    expected = jax.jit(jax.vmap(item, in_axes=(0, None, 0)))(x, weights, keys)
    return x, weights, keys, expected


def _numbers(x):
    if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
        return np.asarray(jax.random.key_data(x))
    return np.asarray(x)


def _assert_equal(actual, expected):
    for a, e in zip(
        jax.tree_util.tree_leaves(actual), jax.tree_util.tree_leaves(expected), strict=True
    ):
        assert np.shape(a) == np.shape(e)
        np.testing.assert_array_equal(_numbers(a), _numbers(e))


@pytest.mark.parametrize("method", batching.METHODS)
@pytest.mark.parametrize("batch_size", [1, 4, 10, 16])
def test_map_batched_equals_vmap(inputs, method, batch_size):
    x, weights, keys, expected = inputs
    out = batching.map_batched(
        item, x, weights, keys, batch_size=batch_size, method=method, in_axes=(0, None, 0)
    )
    _assert_equal(out, expected)


@pytest.mark.slow
def test_vectorized_unjitted_and_inside_jit(inputs):
    x, weights, keys, expected = inputs
    chunk = jax.jit(jax.vmap(item, in_axes=(0, None, 0)))
    for method in batching.METHODS:
        out = batching.map_batched(
            chunk, x, weights, keys, batch_size=3, method=method, in_axes=(0, None, 0),
            vectorized=True, jit=False,
        )  # fmt: skip
        _assert_equal(out, expected)

    @jax.jit
    def inside(x, weights, keys):
        return batching.map_batched(
            item, x, weights, keys, batch_size=3, in_axes=(0, None, 0), jit=False
        )

    _assert_equal(inside(x, weights, keys), expected)
    # Differentiable through lax.map: the gradient of the summed scores is that of vmap.
    total = lambda w, method: jnp.sum(
        batching.map_batched(item, x, w, keys, batch_size=3, method=method, in_axes=(0, None, 0))[
            "score"
        ]
    )
    np.testing.assert_allclose(
        jax.grad(total)(weights, "map"), jnp.sum(jnp.sin(x), axis=0), rtol=1e-6
    )


def test_loop_to_host_with_a_shared_bar_and_one_compilation(inputs):
    x, weights, keys, expected = inputs
    traces = []

    def counted(x, weights, key):
        traces.append(1)
        return item(x, weights, key)

    class Bar:
        count = 0

        def update(self, n):
            self.count += n

    bar = Bar()
    out = batching.map_batched(
        counted, x, weights, keys, batch_size=4, method="loop", in_axes=(0, None, 0),
        to_host=True, progress=bar,
    )  # fmt: skip
    assert isinstance(out["score"], np.ndarray) and bar.count == 3  # ceil(10 / 4) chunks
    _assert_equal(out, expected)
    # Another count, new weights: the same chunk shape, so no new trace.
    traced = len(traces)
    again = batching.map_batched(
        counted, x[:7], weights + 1.0, keys[:7], batch_size=4, method="loop", in_axes=(0, None, 0)
    )
    assert len(traces) == traced
    vmapped = jax.jit(jax.vmap(item, in_axes=(0, None, 0)))
    _assert_equal(again, vmapped(x[:7], weights + 1.0, keys[:7]))


def test_padding_helpers():
    tree = {"a": jnp.arange(3.0), "k": jax.random.split(jax.random.key(0), 3)}
    padded, count = batching.pad_to_multiple(tree, 4)
    assert count == 3 and batching.leading_size(padded) == 4
    np.testing.assert_array_equal(padded["a"], [0.0, 1.0, 2.0, 2.0])
    np.testing.assert_array_equal(
        jax.random.key_data(padded["k"][3]), jax.random.key_data(tree["k"][2])
    )
    _assert_equal(batching.unpad(padded, count), tree)
    assert batching.pad(tree, 3) is tree
    assert batching.round_up(9, 4) == 12 and batching.round_up(8, 4) == 8
    # sharding.pad_batch is the same padding.
    np.testing.assert_array_equal(sharding.pad_batch(tree, 4)["a"], padded["a"])
    with pytest.raises(ValueError, match="size must be >= the batch size 3"):
        batching.pad(tree, 2)
    with pytest.raises(ValueError, match="leading batch axis"):
        batching.pad({"a": jnp.zeros(3), "b": jnp.zeros(4)}, 5)


def test_split_static_round_trip_and_hash():
    class Unhashable:
        __hash__ = None

    odd = Unhashable()
    tree = {"w": jnp.ones(3), "n": np.zeros(2), "scale": 0.5, "name": "lf", "odd": odd}
    arrays, static = batching.split_static(tree)
    assert len(arrays) == 2  # the jax and the NumPy array; the rest is static
    rebuilt = batching.merge_static([a + 1 for a in arrays], static)
    assert rebuilt["scale"] == 0.5 and rebuilt["name"] == "lf" and rebuilt["odd"] is odd
    np.testing.assert_array_equal(rebuilt["w"], 2.0 * np.ones(3))
    _, same = batching.split_static({**tree, "w": jnp.zeros(3)})
    _, other = batching.split_static({**tree, "scale": 0.25})
    assert static == same and hash(static) == hash(same) and static != other


@pytest.mark.parametrize(
    "options, match",
    [
        ({"batch_size": 0}, "batch_size"),
        ({"batch_size": 2.0}, "batch_size"),
        ({"batch_size": 2, "method": "pmap"}, "method"),
        ({"batch_size": 2, "in_axes": (0, 1)}, "in_axes"),
        ({"batch_size": 2, "in_axes": (None, None)}, "mapped"),
        ({"batch_size": 2, "in_axes": (0,)}, "one entry per argument"),
        ({"batch_size": 2, "to_host": True}, "method='loop'"),
    ],
)
def test_map_batched_rejects_bad_options(options, match):
    with pytest.raises(ValueError, match=match):
        batching.map_batched(lambda a, b: a + b, jnp.zeros(3), jnp.zeros(3), **options)


def test_map_batched_rejects_mismatched_or_empty_batches():
    with pytest.raises(ValueError, match="leading batch axis"):
        batching.map_batched(lambda a, b: a + b, jnp.zeros(3), jnp.zeros(4), batch_size=2)
    with pytest.raises(ValueError, match="empty"):
        batching.map_batched(lambda a: a, jnp.zeros((0, 2)), batch_size=2)


class _RecordingBar:
    def __init__(self):
        self.calls = []

    def update(self, n=1):
        self.calls.append(("update", n))

    def set_postfix(self, **values):
        self.calls.append(("postfix", values["stage"]))


def test_stages_add_up_wall_time_and_tick_the_bar(monkeypatch):
    clock = iter([0.0, 2.0, 10.0, 10.5, 20.0, 21.0, 30.0, 34.0, 40.0, 41.0, 50.0, 51.0])
    monkeypatch.setattr(batching.time, "perf_counter", lambda: next(clock))
    bar = _RecordingBar()
    stages = batching.Stages(bar)
    with stages("render"):  # 2 s
        pass
    with stages("render", ticks=3):  # 0.5 s more
        pass
    assert list(stages.iterate("load", "ab")) == ["a", "b"]  # advances of 1, 4 and 1 s
    assert stages.times == {"render": 2.5, "load": 6.0}
    assert bar.calls == [
        ("postfix", "render"), ("update", 1), ("postfix", "render"), ("update", 3),
        ("postfix", "load"), ("update", 0), ("postfix", "load"), ("update", 0),
        ("postfix", "load"), ("update", 0),
    ]  # fmt: skip
    with pytest.raises(KeyError), stages("fails"):
        raise KeyError("a failing stage")
    assert "fails" not in stages.times
