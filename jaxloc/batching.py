"""Batching: pad a batch to whole chunks, map a function over the chunks, drop the padding.

:func:`map_batched` computes what ``jax.vmap(fn, in_axes)(*args)`` computes, but over
chunks of ``batch_size`` items, so that memory stays bounded and one compiled shape
serves every batch size:

1. pad: the mapped arguments' leading axis ``B`` is padded to ``C * batch_size``
   (``C = ceil(B / batch_size)``) by repeating the last item, so padded items are
   valid inputs (no NaN from zeros) and the compiled shapes depend on
   ``batch_size`` alone;
2. map: ``fn`` runs over the ``C`` chunks, vectorised with ``jax.vmap`` inside a
   chunk, with one of three methods:

   - ``"vmap"``: one ``vmap`` over all ``C * batch_size`` items (no chunking; the
     padding rounds ``B`` up, e.g. to a multiple of the device count before
     :func:`jaxloc.sharding.shard_batch`);
   - ``"map"``: ``lax.map`` over the chunks (a loop inside one XLA program: memory
     of one chunk, and the whole call can sit inside ``jit``, ``grad`` or ``vmap``);
   - ``"loop"``: a Python loop over the chunks, one compiled call each, with an
     optional progress bar and transfer of each chunk's result to the host
     (``to_host=True``), for batches larger than the device memory;

3. unpad: the results (a pytree with a leading axis) are cut back to ``B`` items.

Items are independent, so a padded item never changes a real one. Randomness comes
from per-item keys passed as a mapped argument (``jax.random.split(key, B)``), so it
depends on the item, never on ``batch_size``.

Arguments reach the compiled function as jit arguments, never as closed-over
constants: array leaves (``jax.Array``, ``np.ndarray``) are traced, every other leaf
(Python numbers, strings, callables, static model configuration) is static and part
of the compilation key (:func:`split_static`). The compiled function is built once
per ``(fn, in_axes, method, batch_size)`` and reused across calls.

Example:
    >>> from jaxloc import maps
    >>> data = np.zeros((20, 40), np.int8); data[0, :] = 100       # a wall along y = 0
    >>> grid = maps.OccupancyGrid.create(data, resolution=0.1)
    >>> poses = jnp.array([[1.0, 0.5, 0.0], [2.0, 1.2, 0.0], [0.5, 0.35, 0.0]])  # [B, 3]
    >>> def score(pose, grid):                        # one pose [3] -> a scalar
    ...     return maps.lookup_distance(grid, pose[None, :2])[0]
    >>> map_batched(score, poses, grid, batch_size=2, in_axes=(0, None))   # [B], 2 chunks
    Array([0.5, 1.2, 0.3], dtype=float32)
    >>> map_batched(score, poses, grid, batch_size=2, in_axes=(0, None),
    ...             method="loop", to_host=True, progress=False)   # NumPy [B]
    array([0.5, 1.2, 0.3], dtype=float32)
"""

from __future__ import annotations

import contextlib
import functools
import time
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "METHODS",
    "Constant",
    "Stages",
    "Static",
    "leading_size",
    "map_batched",
    "merge_static",
    "pad",
    "pad_to_multiple",
    "progress_bar",
    "round_up",
    "split_static",
    "unpad",
]

METHODS = ("vmap", "map", "loop")


# ------------------------------------------------------------------ padding


def round_up(count: int, multiple: int) -> int:
    """Smallest multiple of ``multiple`` (``>= 1``) that is ``>= count`` (``>= 0``)."""
    return -(-int(count) // int(multiple)) * int(multiple)


def leading_size(tree: Any, name: str = "tree") -> int:
    """The leading-axis size shared by every leaf of ``tree``.

    Raises:
        ValueError: no array leaf, a scalar leaf, or two different leading sizes.
    """
    leaves = jax.tree_util.tree_leaves(tree)
    if not leaves:
        raise ValueError(f"{name} has no array leaves to batch")
    sizes = {int(np.shape(leaf)[0]) if np.ndim(leaf) else -1 for leaf in leaves}
    if len(sizes) != 1 or -1 in sizes:
        raise ValueError(
            f"{name}: every leaf needs the same leading batch axis, got sizes {sorted(sizes)}"
        )
    return sizes.pop()


def pad(tree: Any, size: int) -> Any:
    """Repeat the last item of every leaf's leading axis up to ``size`` items.

    ``[B, ...] -> [size, ...]`` (typed PRNG key arrays included); the tree is returned
    unchanged if it already has ``size`` items.

    Raises:
        ValueError: ``size`` is smaller than the batch, or the leaves disagree on ``B``.
    """
    num = leading_size(tree)
    if size < num:
        raise ValueError(f"size must be >= the batch size {num}, got {size}")
    if size == num:
        return tree

    def pad_leaf(x):
        x = jnp.asarray(x)
        return jnp.concatenate([x, jnp.repeat(x[-1:], size - num, axis=0)])

    return jax.tree_util.tree_map(pad_leaf, tree)


def pad_to_multiple(tree: Any, multiple: int) -> tuple[Any, int]:
    """``(padded tree, B)``: :func:`pad` to :func:`round_up` ``(B, multiple)`` items."""
    num = leading_size(tree)
    return pad(tree, round_up(num, multiple)), num


def unpad(tree: Any, count: int) -> Any:
    """The first ``count`` items of every leaf (drops the padding)."""
    return jax.tree_util.tree_map(lambda x: x[:count], tree)


# ------------------------------------------------------------------ static / traced split


class _ByIdentity:
    """An unhashable static leaf, compared and hashed by identity."""

    __slots__ = ("value",)

    def __init__(self, value):
        self.value = value

    def __hash__(self):
        return id(self.value)

    def __eq__(self, other):
        return isinstance(other, _ByIdentity) and other.value is self.value


class Static:
    """The non-array part of a pytree: its structure and its non-array leaves.

    Hashable, so it can be a ``static_argnums`` argument of ``jax.jit``: two trees
    with equal structure and equal static leaves share one compilation. Built by
    :func:`split_static`.
    """

    __slots__ = ("_is_array", "_leaves", "_treedef")

    def __init__(self, treedef, is_array: tuple[bool, ...], leaves: tuple):
        self._treedef = treedef
        self._is_array = is_array
        self._leaves = leaves

    def _key(self):
        return (self._treedef, self._is_array, self._leaves)

    def __hash__(self):
        return hash(self._key())

    def __eq__(self, other):
        return isinstance(other, Static) and self._key() == other._key()

    def __repr__(self):
        return f"Static({self._treedef}, {sum(self._is_array)} array leaves)"


def _is_array(leaf) -> bool:
    return isinstance(leaf, jax.Array | np.ndarray)


def _hashable(leaf):
    try:
        hash(leaf)
    except TypeError:
        return _ByIdentity(leaf)
    return leaf


def split_static(tree: Any) -> tuple[list, Static]:
    """Split ``tree`` into its array leaves and a hashable :class:`Static` rest.

    Array leaves (``jax.Array``, tracers and typed keys included, and ``np.ndarray``)
    are what a jitted function should receive as arguments; the rest (Python numbers,
    strings, callables, objects) is configuration that stays a compile-time constant.
    :func:`merge_static` inverts it. A model's table (an array field) therefore
    becomes a traced argument instead of a constant baked into the program.

    Example:
        >>> from jaxloc.sensors import LikelihoodFieldModel
        >>> arrays, static = split_static(LikelihoodFieldModel.create(sigma=0.2))
        >>> [a.shape for a in arrays]                   # mixture_logits, log_sigma
        [(2,), ()]
        >>> sigma = jax.jit(lambda s, a: merge_static(a, s).sigma, static_argnums=0)
        >>> round(float(sigma(static, arrays)), 3)
        0.2
        >>> other = LikelihoodFieldModel.create(sigma=0.3)   # same structure: no new compile
        >>> round(float(sigma(*split_static(other)[::-1])), 3)
        0.3
    """
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    flags = tuple(_is_array(leaf) for leaf in leaves)
    arrays = [leaf for leaf, flag in zip(leaves, flags, strict=True) if flag]
    rest = tuple(
        None if flag else _hashable(leaf) for leaf, flag in zip(leaves, flags, strict=True)
    )
    return arrays, Static(treedef, flags, rest)


def merge_static(arrays: Sequence, static: Static) -> Any:
    """The tree of :func:`split_static` with ``arrays`` (e.g. tracers) at the array leaves."""
    arrays = iter(arrays)
    leaves = []
    for flag, leaf in zip(static._is_array, static._leaves, strict=True):
        if flag:
            leaves.append(next(arrays))
        else:
            leaves.append(leaf.value if isinstance(leaf, _ByIdentity) else leaf)
    return jax.tree_util.tree_unflatten(static._treedef, leaves)


def _value_key(leaf):
    """A hashable stand-in for a :class:`Constant` leaf, equal for equal values: an
    array's dtype, shape and bytes (a typed PRNG key's by its key data), else the leaf
    (by identity if it is unhashable, as in :class:`Static`)."""
    if not _is_array(leaf):
        return _hashable(leaf)
    if isinstance(leaf, jax.core.Tracer):
        raise ValueError(
            "Constant holds concrete values (build it outside jax.jit, vmap or grad), "
            f"got a traced array of shape {leaf.shape}"
        )
    if jnp.issubdtype(leaf.dtype, jax.dtypes.prng_key):
        return (str(leaf.dtype), leaf.shape, np.asarray(jax.random.key_data(leaf)).tobytes())
    return (np.dtype(leaf.dtype).str, leaf.shape, np.asarray(leaf).tobytes())


class Constant:
    """A pytree handed to ``jax.jit`` as compile-time constants, compared by value.

    It flattens to no leaves: the wrapped pytree sits in the tree structure, which jit
    hashes and compares by the arrays' bytes, and unflattening inside the trace gives
    back the pytree itself, so the traced function uses its arrays as constants (as if
    it closed over them) while the jitted function is still built once. Each new value
    compiles a new program, so this is for inputs fixed for a whole study: the "true"
    models that generate the data, the run a calibration is judged on. XLA folds and
    simplifies around constants, so the numbers are those of a program that closes
    over the values, which can differ in the last bits from one that takes them as
    arguments (:func:`split_static` is the way to pass arrays as arguments).

    Example:
        >>> scale = jax.jit(lambda x, c: x * c[0])   # c: a Constant, unflattened in the trace
        >>> float(scale(jnp.float32(2.0), Constant((jnp.float32(3.0),))))
        6.0
        >>> Constant(np.arange(3)) == Constant(np.arange(3))   # equal bytes: one compilation
        True
    """

    def __init__(self, tree):
        self.leaves, self.treedef = jax.tree_util.tree_flatten(tree)
        self._key = (self.treedef, tuple(_value_key(x) for x in self.leaves))

    def __hash__(self):
        return hash(self._key)

    def __eq__(self, other):
        return isinstance(other, Constant) and self._key == other._key

    @property
    def value(self):
        return jax.tree_util.tree_unflatten(self.treedef, self.leaves)


jax.tree_util.register_pytree_node(Constant, lambda c: ((), c), lambda c, _: c.value)

# ------------------------------------------------------------------ progress


class _NoBar:
    """The part of a tqdm bar the loops use, doing nothing."""

    def update(self, n: int = 1) -> None:
        del n

    def set_postfix(self, **values) -> None:
        del values

    def close(self) -> None:
        pass


def progress_bar(total: int, description: str = "", enabled: bool = True, unit: str = "it"):
    """A ``tqdm`` bar (``update``, ``set_postfix``, ``close``) if ``enabled`` and tqdm is
    installed (an optional dependency), else an object with the same methods doing
    nothing."""
    if not enabled:
        return _NoBar()
    try:
        from tqdm.auto import tqdm
    except ImportError:
        return _NoBar()
    return tqdm(total=total, desc=description, unit=unit, leave=False)


class Stages:
    """Named, timed stages of a long run, shown on a progress bar.

    ``with stages("render"): ...`` shows ``stage=render`` on ``bar``, adds the block's
    wall time (seconds) to ``stages.times["render"]`` (a stage entered again adds up)
    and ticks ``bar`` by ``ticks`` when the block ends; :meth:`iterate` times the
    advances of an iterator (a generator doing the work as it yields) the same way. A
    stage that raises is neither timed nor ticked. Block on asynchronous JAX results
    inside the block (``jax.block_until_ready``) to time the work, not its dispatch.

    Example:
        >>> stages = Stages(progress_bar(2, "study", enabled=False))
        >>> with stages("simulate"):
        ...     pass
        >>> list(stages.times)
        ['simulate']
    """

    def __init__(self, bar=None):
        self.bar = _NoBar() if bar is None else bar
        self.times: dict[str, float] = {}

    @contextlib.contextmanager
    def __call__(self, name: str, ticks: int = 1):
        self.bar.set_postfix(stage=name)
        start = time.perf_counter()
        yield
        self.times[name] = self.times.get(name, 0.0) + time.perf_counter() - start
        self.bar.update(ticks)

    def iterate(self, name: str, items):
        """Yield ``items``' elements, timing each advance as stage ``name`` (no tick)."""
        iterator, end = iter(items), object()
        while True:
            with self(name, ticks=0):
                item = next(iterator, end)
            if item is end:
                return
            yield item


# ------------------------------------------------------------------ map_batched


def _normalise_in_axes(in_axes, num_args: int) -> tuple:
    if in_axes is None or isinstance(in_axes, int):
        in_axes = (in_axes,) * num_args
    elif isinstance(in_axes, list | tuple):
        in_axes = tuple(in_axes)
        if len(in_axes) != num_args:
            raise ValueError(
                f"in_axes must have one entry per argument ({num_args}), got {len(in_axes)}"
            )
    else:
        raise ValueError(f"in_axes must be 0, None or a tuple of them, got {in_axes!r}")
    if any(axis not in (0, None) for axis in in_axes):
        raise ValueError(f"in_axes entries must be 0 (mapped) or None (shared), got {in_axes}")
    if 0 not in in_axes:
        raise ValueError("in_axes: at least one argument must be mapped (0)")
    return in_axes


def _chunk_function(fn, in_axes, vectorized):
    return fn if vectorized else jax.vmap(fn, in_axes=in_axes)


def _map_padded(fn, args, in_axes, batch_size: int, method: str, vectorized: bool):
    """Pad, map with ``method`` (``"vmap"`` or ``"map"``), unpad; traceable."""
    mapped = tuple(a for a, axis in zip(args, in_axes, strict=True) if axis == 0)
    count = leading_size(mapped, "mapped arguments")
    size = round_up(count, batch_size)
    args = tuple(pad(a, size) if axis == 0 else a for a, axis in zip(args, in_axes, strict=True))
    chunk_fn = _chunk_function(fn, in_axes, vectorized)
    if method == "vmap":
        return unpad(chunk_fn(*args), count)
    num_chunks = size // batch_size

    def to_chunks(x):
        return x.reshape((num_chunks, batch_size) + x.shape[1:])

    chunks = [
        jax.tree_util.tree_map(to_chunks, a) if axis == 0 else None
        for a, axis in zip(args, in_axes, strict=True)
    ]

    def one_chunk(chunk):
        chunk_args = [
            c if axis == 0 else a for c, a, axis in zip(chunk, args, in_axes, strict=True)
        ]
        return chunk_fn(*chunk_args)

    out = jax.lax.map(one_chunk, chunks)
    out = jax.tree_util.tree_map(lambda x: x.reshape((size,) + x.shape[2:]), out)
    return unpad(out, count)


@functools.lru_cache(maxsize=64)
def _compiled(fn, in_axes, batch_size, method, vectorized):
    """The jitted form of one configuration: arrays traced, the rest static."""
    if method == "loop":

        def run(static, arrays):
            return _chunk_function(fn, in_axes, vectorized)(*merge_static(arrays, static))

    else:

        def run(static, arrays):
            args = merge_static(arrays, static)
            return _map_padded(fn, args, in_axes, batch_size, method, vectorized)

    return jax.jit(run, static_argnums=0)


def _jitted(fn, in_axes, batch_size, method, vectorized):
    try:
        return _compiled(fn, in_axes, batch_size, method, vectorized)
    except TypeError:  # an unhashable fn: compile for this call only
        return _compiled.__wrapped__(fn, in_axes, batch_size, method, vectorized)


def _call(compiled, args):
    arrays, static = split_static(tuple(args))
    return compiled(static, arrays)


def map_batched(
    fn: Callable,
    *args: Any,
    batch_size: int,
    method: str = "map",
    in_axes: int | None | Sequence[int | None] = 0,
    vectorized: bool = False,
    jit: bool = True,
    to_host: bool = False,
    progress: Any = False,
    description: str = "batches",
) -> Any:
    """``jax.vmap(fn, in_axes)(*args)`` over chunks of ``batch_size`` items; see the module
    docstring for the padding and the three methods.

    Args:
        fn: a function of one item (``vmap`` is applied), or of a whole chunk when
            ``vectorized=True`` (it must then map its leading axis item by item).
        *args: pytrees; those mapped (``in_axes`` 0) share a leading axis ``B >= 1``.
        batch_size: items per chunk, ``>= 1``. The batch is padded to a multiple of
            it even when ``B < batch_size``, so one compiled shape serves every ``B``.
        method: ``"vmap"``, ``"map"`` (the default) or ``"loop"``.
        in_axes: per argument, ``0`` (mapped along the leading axis) or ``None``
            (passed whole to every chunk); one value applies to all arguments.
        vectorized: ``fn`` already takes chunks ``[batch_size, ...]``.
        jit: compile (once per configuration, cached across calls). ``False`` calls
            ``fn`` as it is (e.g. an already jitted chunk function, or inside a trace).
        to_host: ``"loop"`` only: copy each chunk's result to NumPy as it is done
            (frees device memory); the result is then NumPy.
        progress: ``"loop"`` only: ``True`` for a bar over the chunks, or an object
            with ``update(n)`` (e.g. a tqdm bar shared by several calls) that gets
            ``update(1)`` per chunk.
        description: the bar's label.

    Returns:
        ``fn``'s outputs stacked over the ``B`` items (leading axis ``B``).

    Raises:
        ValueError: bad ``batch_size``, ``method`` or ``in_axes``; no mapped argument;
            mapped arguments with different leading sizes or empty.
    """
    if isinstance(batch_size, bool) or not isinstance(batch_size, int | np.integer):
        raise ValueError(f"batch_size must be a positive integer, got {batch_size!r}")
    if batch_size < 1:
        raise ValueError(f"batch_size must be a positive integer, got {batch_size!r}")
    batch_size = int(batch_size)
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    in_axes = _normalise_in_axes(in_axes, len(args))
    mapped = tuple(a for a, axis in zip(args, in_axes, strict=True) if axis == 0)
    count = leading_size(mapped, "mapped arguments")
    if count < 1:
        raise ValueError("mapped arguments: the batch is empty (leading size 0)")
    if (to_host or progress) and method != "loop":
        raise ValueError(f"to_host and progress need method='loop', got method={method!r}")

    if method != "loop":
        if not jit:
            return _map_padded(fn, args, in_axes, batch_size, method, vectorized)
        return _call(_jitted(fn, in_axes, batch_size, method, vectorized), args)

    size = round_up(count, batch_size)
    args = tuple(pad(a, size) if axis == 0 else a for a, axis in zip(args, in_axes, strict=True))
    if jit:
        compiled = _jitted(fn, in_axes, batch_size, method, vectorized)
        chunk_fn = lambda *chunk_args: _call(compiled, chunk_args)
    else:
        chunk_fn = _chunk_function(fn, in_axes, vectorized)
    owned = not hasattr(progress, "update")
    if owned:
        bar = progress_bar(size // batch_size, description, bool(progress), unit="chunk")
    else:
        bar = progress
    parts = []
    for start in range(0, size, batch_size):
        window = slice(start, start + batch_size)
        chunk_args = [
            jax.tree_util.tree_map(lambda x, w=window: x[w], a) if axis == 0 else a
            for a, axis in zip(args, in_axes, strict=True)
        ]
        out = chunk_fn(*chunk_args)
        if to_host:
            out = jax.tree_util.tree_map(np.asarray, out)
        parts.append(out)
        bar.update(1)
    if owned:
        bar.close()
    concatenate = np.concatenate if to_host else jnp.concatenate
    return unpad(jax.tree_util.tree_map(lambda *xs: concatenate(xs), *parts), count)
