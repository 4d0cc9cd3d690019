"""Many independent filter runs at once, each with its own key and inputs, in compiled chunks.

A Monte Carlo study runs ``B`` filters that share nothing but the map: run ``b`` has
its own initial state, controls ``[T, ...]`` and observations ``[T, ...]``, and its
step ``t`` draws from ``jax.random.fold_in(keys[b], t)``. :func:`run_independent`
runs them as one ``vmap`` over the runs, ``chunk_size`` steps per compiled call (the
time axis padded to whole chunks by repeating the last step; the padded steps leave
the state unchanged). A run's numbers therefore depend on its key and inputs alone:
not on ``B``, on ``chunk_size``, or on how the batch is sharded over devices
(:func:`jaxloc.sharding.shard_batch` the inputs first to split the runs).

The filter is an argument of the compiled program (its arrays traced, its static
configuration part of the compilation key, :func:`jaxloc.batching.split_static`), and
only the ``fields`` of :class:`~jaxloc.filters.ParticleFilterInfo` asked for are kept
(``ancestors`` alone would be ``[B, T, N]``).

Example:
    >>> from jaxloc import maps, sim
    >>> from jaxloc.motion import OdometryMotionModel
    >>> from jaxloc.sensors import LaserScan, LikelihoodFieldModel
    >>> grid = sim.corridor_grid(10.0, 4.0, 0.1)                    # a 10 x 4 m room
    >>> start, step = jnp.array([2.0, 2.0, 0.0]), jnp.array([0.2, 0.0, 0.0])
    >>> truth = start[None] + step[None] * jnp.arange(1.0, 7.0)[:, None]  # [T, 3], each step
    >>> angles = jnp.linspace(-jnp.pi / 2, jnp.pi / 2, 19)
    >>> ranges = maps.raycast(grid, truth, angles, 8.0)              # [T, 19], noise-free
    >>> scans = LaserScan(ranges, jnp.broadcast_to(angles, ranges.shape), ranges < 8.0)
    >>> increments = jnp.tile(step, (6, 1))                          # odometry [T, 3]
    >>> from jaxloc.filters import particle_filter
    >>> pf = particle_filter(OdometryMotionModel.create(),
    ...                      LikelihoodFieldModel.create(max_range=8.0))
    >>> keys = jax.random.split(jax.random.key(0), 3)                     # B = 3 runs
    >>> noise = 0.1 * jax.random.normal(jax.random.key(1), (3, 200, 3))
    >>> states = jax.vmap(pf.init)(keys, start[None, None] + noise)       # [B] states
    >>> batch = lambda tree: jax.tree_util.tree_map(lambda x: jnp.stack([x] * 3), tree)
    >>> result = run_independent(pf, keys, states, batch(increments), batch(scans), grid,
    ...                          chunk_size=4, fields=("mean", "num_injected"))
    >>> result.infos["mean"].shape                                        # NumPy [B, T, 3]
    (3, 6, 3)
"""

from __future__ import annotations

import functools
import time
from collections.abc import Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import PRNGKeyArray

from jaxloc import batching
from jaxloc.filters.particle_filter import ParticleFilterInfo, ParticleFilterState, run_with_keys

__all__ = ["IndependentRuns", "run_independent"]


class IndependentRuns(NamedTuple):
    """The result of :func:`run_independent`.

    Fields:
        states: the final states, batched ``[B, ...]`` (device arrays).
        infos: ``{field: NumPy [B, T, ...]}`` for the requested info fields.
        compile_time_s: seconds spent compiling the chunk program.
        wall_time_s: seconds of the runs after compilation.
    """

    states: ParticleFilterState
    infos: dict[str, np.ndarray]
    compile_time_s: float
    wall_time_s: float


@functools.partial(jax.jit, static_argnums=0, static_argnames=("chunk_size", "num_steps", "fields"))
def _chunk(
    static,
    pf_arrays,
    states,
    keys,
    controls,
    observations,
    world,
    first_step,
    *,
    chunk_size,
    num_steps,
    fields,
):
    """``chunk_size`` steps of every run from ``first_step``."""
    pf = batching.merge_static(pf_arrays, static)

    def one_run(state, key, controls, observations):
        window = jax.tree_util.tree_map(
            lambda x: jax.lax.dynamic_slice_in_dim(x, first_step, chunk_size, axis=0),
            (controls, observations),
        )
        steps = first_step + jnp.arange(chunk_size, dtype=jnp.int32)
        step_keys = jax.vmap(lambda step: jax.random.fold_in(key, step))(steps)
        final, infos, _ = run_with_keys(pf, step_keys, state, *window, world, steps < num_steps)
        return final, tuple(getattr(infos, name) for name in fields)

    return jax.vmap(one_run)(states, keys, controls, observations)


def run_independent(
    pf: Any,
    keys: PRNGKeyArray,
    states: ParticleFilterState,
    controls: Any,
    observations: Any,
    world: Any = None,
    chunk_size: int = 100,
    fields: Sequence[str] = ("mean",),
    progress: bool = False,
    description: str = "runs",
) -> IndependentRuns:
    """Run ``B`` independent copies of ``pf`` for ``T`` steps, in compiled chunks.

    Args:
        pf: a :class:`~jaxloc.filters.ParticleFilter` (one run's filter).
        keys: ``[B]`` run keys; run ``b``'s step ``t`` uses ``fold_in(keys[b], t)``.
        states: ``[B]`` batched initial states (e.g. ``jax.vmap(pf.init)(keys, particles)``).
        controls, observations: pytrees with leading axes ``[B, T]``.
        world: the map, shared by every run.
        chunk_size: steps per compiled call, ``>= 1`` (capped at ``T``); the result
            does not depend on it.
        fields: the :class:`~jaxloc.filters.ParticleFilterInfo` fields to keep.
        progress: a progress bar over the chunks (tqdm, if installed).
        description: the bar's label.

    Returns:
        :class:`IndependentRuns` (final states, ``{field: [B, T, ...]}``, times).

    Raises:
        ValueError: ``chunk_size`` below 1, or an unknown field.
    """
    if chunk_size < 1:
        raise ValueError(f"chunk_size must be >= 1, got {chunk_size}")
    unknown = [name for name in fields if name not in ParticleFilterInfo._fields]
    if unknown:
        known = ", ".join(ParticleFilterInfo._fields)
        raise ValueError(f"fields: unknown info field {unknown[0]!r}; known: {known}")
    num_steps = jax.tree_util.tree_leaves(controls)[0].shape[1]
    chunk_size = min(int(chunk_size), num_steps)
    num_chunks = -(-num_steps // chunk_size)
    controls, observations = jax.vmap(lambda tree: batching.pad(tree, num_chunks * chunk_size))(
        (controls, observations)
    )
    pf_arrays, static = batching.split_static(pf)
    sizes = {"chunk_size": chunk_size, "num_steps": num_steps, "fields": tuple(fields)}
    start = time.perf_counter()
    compiled = _chunk.lower(
        static, pf_arrays, states, keys, controls, observations, world, jnp.int32(0), **sizes
    ).compile()
    compile_time = time.perf_counter() - start

    bar = batching.progress_bar(num_chunks, description, progress, unit="chunk")
    parts = []
    start = time.perf_counter()
    for c in range(num_chunks):
        states, outputs = compiled(
            pf_arrays, states, keys, controls, observations, world, jnp.int32(c * chunk_size)
        )
        parts.append(jax.tree_util.tree_map(np.asarray, outputs))
        bar.update(1)
    jax.block_until_ready(states)
    wall_time = time.perf_counter() - start
    bar.close()
    infos = {
        name: np.concatenate(chunks, axis=1)[:, :num_steps]
        for name, chunks in zip(fields, zip(*parts, strict=True), strict=True)
    }
    return IndependentRuns(states, infos, compile_time, wall_time)
