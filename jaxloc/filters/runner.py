"""The host-side filter runner: :func:`run` in compiled chunks, with a progress bar and timers.

``run_chunked(pf, key, state, controls, observations, world, chunk_size)`` computes
exactly what :func:`jaxloc.filters.run` computes for the same key, whatever
``chunk_size``: the ``T`` per-step keys are ``jax.random.split(key, T)`` as in ``run``,
and chunk ``c`` runs steps ``[c * chunk_size, (c + 1) * chunk_size)`` with its slice of
them (:func:`~jaxloc.filters.particle_filter.run_with_keys`). The time axis is padded
to whole chunks by repeating the last step and the padded steps are masked (they leave
the state unchanged), so one program, compiled ahead of time, serves every chunk.

The filter, the world and the inputs are arguments of that program, not constants
baked into it: the filter's array leaves (model parameters, a sensor's precomputed
likelihood table) are traced, and only its static configuration (resampler, ESS
threshold, estimator, the models' static fields) is part of the compilation key
(:func:`jaxloc.batching.split_static`). The compiled program is cached, so a second run
with a filter of the same structure and the same shapes (for example
``pf.replace(sensor_model=fitted)``) does not compile again.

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
    >>> particles = start[None] + 0.1 * jax.random.normal(jax.random.key(0), (200, 3))
    >>> state = pf.init(jax.random.key(0), particles)
    >>> result = run_chunked(pf, jax.random.key(1), state, increments, scans, grid,
    ...                      chunk_size=4, progress=False, snapshot_every=4)
    >>> type(result.infos.mean).__name__, result.infos.mean.shape   # NumPy [T, 3]
    ('ndarray', (6, 3))
    >>> [step for step, particles, log_weights in result.snapshots]  # after steps 4 and 6
    [4, 6]
"""

from __future__ import annotations

import time
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import PRNGKeyArray

from jaxloc import batching
from jaxloc._validation import check_key
from jaxloc.filters.particle_filter import (
    ParticleFilterInfo,
    ParticleFilterState,
    _num_steps,
    run_with_keys,
)

__all__ = ["ChunkedRun", "run_chunked"]


class ChunkedRun(NamedTuple):
    """The result of :func:`run_chunked`.

    Fields:
        state: the final filter state (device arrays).
        infos: :class:`~jaxloc.filters.ParticleFilterInfo` as NumPy arrays with a
            leading ``T`` axis.
        snapshots: ``(step, particles [N, D], log_weights [N])`` NumPy tuples taken
            at chunk ends (see ``snapshot_every``).
        compile_time_s: seconds spent compiling in this call (about 0 when the
            program was cached).
        wall_time_s: seconds of the run after compilation.
    """

    state: ParticleFilterState
    infos: ParticleFilterInfo
    snapshots: list
    compile_time_s: float
    wall_time_s: float


def _run_chunk(static, pf_arrays, keys, state, controls, observations, world, valid):
    """``chunk_size`` steps of the filter rebuilt from its traced arrays."""
    pf = batching.merge_static(pf_arrays, static)
    final, infos, _ = run_with_keys(pf, keys, state, controls, observations, world, valid)
    return final, infos


# Built once: jax caches one compiled program per (filter structure, static
# configuration, argument shapes and dtypes).
_run_chunk_jit = jax.jit(_run_chunk, static_argnums=0)


def run_chunked(
    pf: Any,
    key: PRNGKeyArray,
    state: ParticleFilterState,
    controls: Any,
    observations: Any,
    world: Any = None,
    chunk_size: int = 100,
    progress: bool = True,
    description: str = "filter",
    snapshot_every: int = 0,
) -> ChunkedRun:
    """:func:`~jaxloc.filters.run` in compiled chunks of ``chunk_size`` steps, with a
    progress bar (tqdm, if installed).

    Args:
        pf: a :class:`~jaxloc.filters.ParticleFilter` or
            :func:`~jaxloc.filters.batch_filter` of one.
        key, state, controls, observations, world: as for :func:`~jaxloc.filters.run`
            (``controls`` and ``observations`` with a leading time axis ``T``).
        chunk_size: steps per compiled call, ``>= 1`` (capped at ``T``). The result
            does not depend on it.
        progress: show a progress bar over the steps.
        description: the bar's label.
        snapshot_every: take ``(step, particles, log_weights)`` at the first chunk's
            end and at every chunk end that crosses a multiple of ``snapshot_every``
            steps (0: none).

    Returns:
        A :class:`ChunkedRun`; its ``state`` and ``infos`` equal
        ``run(pf, key, state, controls, observations, world)[:2]``.

    Raises:
        ValueError: ``chunk_size`` below 1, ``key`` not a PRNG key, or the arrays of
            ``controls`` and ``observations`` without one common leading axis ``T``
            (checked before the time axis is padded); the filter's own checks as in
            :func:`~jaxloc.filters.run`.
    """
    num_steps = _num_steps(controls, observations)
    check_key("key", key)
    if chunk_size < 1:
        raise ValueError(f"chunk_size must be >= 1, got {chunk_size}")
    chunk_size = min(int(chunk_size), num_steps)
    num_chunks = -(-num_steps // chunk_size)
    padded = num_chunks * chunk_size

    keys = jax.random.split(key, num_steps)
    keys, controls, observations = (
        batching.pad(tree, padded) for tree in (keys, controls, observations)
    )
    valid = jnp.arange(padded) < num_steps
    pf_arrays, static = batching.split_static(pf)

    def window(c):
        part = slice(c * chunk_size, (c + 1) * chunk_size)
        return jax.tree_util.tree_map(lambda x: x[part], (keys, controls, observations, valid))

    start = time.perf_counter()
    first_keys, first_controls, first_observations, first_valid = window(0)
    compiled = _run_chunk_jit.lower(
        static, pf_arrays, first_keys, state, first_controls, first_observations, world, first_valid
    ).compile()
    compile_time = time.perf_counter() - start

    chunks = []
    snapshots = []
    bar = batching.progress_bar(num_steps, description, progress)
    start = time.perf_counter()
    for c in range(num_chunks):
        chunk_keys, chunk_controls, chunk_observations, chunk_valid = window(c)
        state, infos = compiled(
            pf_arrays, chunk_keys, state, chunk_controls, chunk_observations, world, chunk_valid
        )
        chunks.append(jax.tree_util.tree_map(np.asarray, infos))
        done = min((c + 1) * chunk_size, num_steps)
        if snapshot_every and (
            c == 0 or done // snapshot_every > (done - chunk_size) // snapshot_every
        ):
            snapshots.append((done, np.asarray(state.particles), np.asarray(state.log_weights)))
        bar.update(done - c * chunk_size)
    jax.block_until_ready(state)
    wall_time = time.perf_counter() - start
    bar.close()
    infos = jax.tree_util.tree_map(lambda *xs: np.concatenate(xs)[:num_steps], *chunks)
    return ChunkedRun(state, infos, snapshots, compile_time, wall_time)
