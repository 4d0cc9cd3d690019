"""Filter runs reduced to their estimates: the weighted mean after every step, compiled once.

:func:`mean_trajectory` is one run, ``run(pf, key, pf.init(key, particles), ...)``
keeping only ``infos.mean`` under ``jax.jit``: the filter is an argument of the program,
so filters that differ only in their parameters share one compilation, and since only
the means leave the program, XLA drops the other diagnostics.

:func:`track_from_starts` tracks a batch of drives, each from its own known start pose.
Drive ``b`` of ``B`` splits its key ``keys[b]`` into ``(key_init, key_run)``, starts from
:func:`~jaxloc.filters.gaussian_pose_particles` ``(key_init, starts[b], num_particles,
init_std)`` (``pf.init(key_init, ...)``, uniform weights) and runs the filter over its own
controls and observations with :func:`~jaxloc.filters.run` ``(pf, key_run, ...)``; the
estimate is the filter's weighted mean after every step. The drives are one ``vmap``
inside one jitted program, built once: the filter (its models' parameters, a sensor's
tables), the keys, the inputs and the world are arguments, and only the filter's static
configuration, ``num_particles`` and ``init_std`` are part of the compilation key, so a
second call with another model of the same structure, such as
``pf.replace(sensor_model=fitted)``, reuses the compiled program.

:func:`track_conditions` tracks the same drives under ``C`` observation conditions (an
occlusion level, a lighting change) with the same keys, starts and controls, so the
conditions are compared on the same filter randomness.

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
    >>> mean_trajectory(pf, jax.random.key(1), particles, increments, scans, grid).shape
    (6, 3)
    >>> batch = lambda tree: jax.tree_util.tree_map(lambda x: jnp.stack([x] * 2), tree)
    >>> keys, starts = jax.random.split(jax.random.key(2), 2), jnp.stack([start] * 2)  # B = 2
    >>> means = track_from_starts(pf, keys, starts, batch(increments), batch(scans), grid,
    ...                           200, (0.1, 0.1, 0.05))
    >>> means.shape                                                     # [B, T, 3]
    (2, 6, 3)
    >>> left_half = scans.replace(mask=scans.mask & (angles < 0)[None])   # a second condition
    >>> by_condition = jax.tree_util.tree_map(lambda *x: jnp.stack(x), batch(scans),
    ...                                       batch(left_half))          # [C, B, T, ...]
    >>> paired = track_conditions(pf, keys, starts, batch(increments), by_condition, grid,
    ...                           200, (0.1, 0.1, 0.05))
    >>> paired.shape, bool(jnp.all(paired[0] == means))   # condition 0: the same runs
    ((2, 2, 6, 3), True)
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, PRNGKeyArray

from jaxloc import batching
from jaxloc.filters.initialization import gaussian_pose_particles
from jaxloc.filters.particle_filter import run

__all__ = ["mean_trajectory", "track_conditions", "track_from_starts"]


@jax.jit
def mean_trajectory(
    pf: Any,
    key: PRNGKeyArray,
    particles: Float[Array, "N D"],
    controls: Any,
    observations: Any,
    world: Any = None,
) -> Float[Array, "T D"]:
    """The filter's mean estimate after each of ``T`` steps, from ``particles`` with
    uniform weights.

    Args:
        pf: a :class:`~jaxloc.filters.ParticleFilter`.
        key: PRNG key of the run (step ``t`` uses ``jax.random.split(key, T)[t]``, as
            :func:`~jaxloc.filters.run`).
        particles: ``[N, D]`` the initial particle set.
        controls, observations: pytrees with a leading time axis ``T``.
        world: the map, passed to the sensor model.

    Returns:
        ``[T, D]``: ``run(pf, key, pf.init(key, particles), controls, observations,
        world)[1].mean``.
    """
    state = pf.init(key, particles)
    return run(pf, key, state, controls, observations, world)[1].mean


@functools.partial(jax.jit, static_argnums=0, static_argnames=("num_particles", "init_std"))
def _track(
    static, pf_arrays, keys, starts, controls, observations, world, *, num_particles, init_std
):
    pf = batching.merge_static(pf_arrays, static)

    def one(key, start, run_controls, run_observations):
        key_init, key_run = jax.random.split(key)
        particles = gaussian_pose_particles(key_init, start, num_particles, init_std)
        state = pf.init(key_init, particles)
        _, infos, _ = run(pf, key_run, state, run_controls, run_observations, world)
        return infos.mean

    return jax.vmap(one)(keys, starts, controls, observations)


def track_from_starts(
    pf: Any,
    keys: PRNGKeyArray,
    starts: Float[Array, "B 3"],
    controls: Any,
    observations: Any,
    world: Any,
    num_particles: int,
    init_std: Sequence[float],
) -> Float[Array, "B T 3"]:
    """The filter's mean estimates ``[B, T, 3]`` of ``B`` drives tracked from known starts.

    Args:
        pf: a :class:`~jaxloc.filters.ParticleFilter` over SE(2) poses.
        keys: ``[B]`` drive keys (each split into an initialisation and a run key).
        starts: ``[B, 3]`` the drives' start poses.
        controls, observations: pytrees with leading axes ``[B, T]``.
        world: the map, shared by every drive.
        num_particles: particles per drive (static).
        init_std: ``[3]`` spread of the initial particles around the start (m, m, rad;
            static; see :func:`~jaxloc.filters.gaussian_pose_particles`).

    Raises:
        ValueError: ``num_particles`` below 1, or ``init_std`` not three numbers.
    """
    if int(num_particles) < 1:
        raise ValueError(f"num_particles must be >= 1, got {num_particles}")
    init_std = tuple(float(s) for s in init_std)
    if len(init_std) != 3:
        raise ValueError(f"init_std must have 3 entries (m, m, rad), got {list(init_std)}")
    pf_arrays, static = batching.split_static(pf)
    return _track(
        static,
        pf_arrays,
        keys,
        starts,
        controls,
        observations,
        world,
        num_particles=int(num_particles),
        init_std=init_std,
    )


def track_conditions(
    pf: Any,
    keys: PRNGKeyArray,
    starts: Float[Array, "B 3"],
    controls: Any,
    observations: Any,
    world: Any,
    num_particles: int,
    init_std: Sequence[float],
) -> Float[Array, "C B T 3"]:
    """:func:`track_from_starts` of the same ``B`` drives under ``C`` conditions.

    ``observations`` has leading axes ``[C, B, T]``: condition ``c`` of drive ``b`` is
    tracked with ``keys[b]``, ``starts[b]`` and ``controls[b]`` (``[B, T, ...]``), so
    every condition sees the same filter randomness (a paired comparison). The ``C * B``
    runs are one call of :func:`track_from_starts`.

    Returns:
        The mean estimates ``[C, B, T, 3]``.
    """
    count, runs = jax.tree_util.tree_leaves(observations)[0].shape[:2]

    def tile(tree):
        return jax.tree_util.tree_map(lambda x: jnp.tile(x, (count,) + (1,) * (x.ndim - 1)), tree)

    estimates = track_from_starts(
        pf,
        keys[jnp.tile(jnp.arange(runs), count)],
        tile(starts),
        tile(controls),
        jax.tree_util.tree_map(lambda x: x.reshape((count * runs,) + x.shape[2:]), observations),
        world,
        num_particles,
        init_std,
    )
    return estimates.reshape((count, runs) + estimates.shape[1:])
