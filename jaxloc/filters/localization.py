"""Pose tracking and global localization, each one :func:`~jaxloc.filters.run_chunked` call.

:func:`run_tracking` starts the filter around a known pose: ``key`` is split into
``(key_init, key_run)``, the particles are
:func:`~jaxloc.filters.gaussian_pose_particles` ``(key_init, start_pose, num_particles,
init_std)`` with uniform weights (``pf.init(key_init, ...)``), and the run uses
``key_run``.

:func:`run_global_localization` runs ``B`` independent filters
(:func:`~jaxloc.filters.batch_filter`) over the same controls and observations, each
started uniformly over the free space of the map (Thrun, Burgard and Fox,
*Probabilistic Robotics*, section 8.3): ``key`` is split into ``(key_init, key_run)``,
member ``b`` starts from :func:`jaxloc.maps.sample_free_poses` ``(init_keys[b], grid,
num_particles)`` with ``init_keys = jax.random.split(key_init, B)``, and at step ``t``
member ``b`` uses ``jax.random.split(step_key_t, B)[b]``, where ``step_key_t`` is step
``t``'s key of ``key_run`` (as in :func:`~jaxloc.filters.run`).

Both return the :class:`~jaxloc.filters.ChunkedRun` of :func:`run_chunked`, whose other
keyword options (``chunk_size``, ``progress``, ``description``, ``snapshot_every``) they
pass on; the result does not depend on ``chunk_size``. Their counts, spreads and start
pose are checked first (a one-line ``ValueError``).

Example:
    >>> from jaxloc import maps, sim
    >>> from jaxloc.filters import particle_filter
    >>> from jaxloc.motion import OdometryMotionModel
    >>> from jaxloc.sensors import LaserScan, LikelihoodFieldModel
    >>> grid = sim.corridor_grid(10.0, 4.0, 0.1)                    # a 10 x 4 m room
    >>> start, step = jnp.array([2.0, 2.0, 0.0]), jnp.array([0.2, 0.0, 0.0])
    >>> truth = start[None] + step[None] * jnp.arange(1.0, 7.0)[:, None]  # [T, 3]
    >>> angles = jnp.linspace(-jnp.pi / 2, jnp.pi / 2, 19)
    >>> ranges = maps.raycast(grid, truth, angles, 8.0)              # [T, 19]
    >>> scans = LaserScan(ranges, jnp.broadcast_to(angles, ranges.shape), ranges < 8.0)
    >>> pf = particle_filter(OdometryMotionModel.create(),
    ...                      LikelihoodFieldModel.create(max_range=8.0))
    >>> tracked = run_tracking(pf, jax.random.key(0), start, 200, (0.1, 0.1, 0.05),
    ...                        jnp.tile(step, (6, 1)), scans, grid, progress=False)
    >>> tracked.infos.mean.shape                                     # [T, 3]
    (6, 3)
    >>> found = run_global_localization(pf, jax.random.key(1), 2, 300,
    ...                                 jnp.tile(step, (6, 1)), scans, grid, progress=False)
    >>> found.infos.mean.shape                                       # [T, B, 3]
    (6, 2, 3)
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import jax
from jaxtyping import Array, Float, PRNGKeyArray

from jaxloc import maps
from jaxloc._validation import check_shape, static_int
from jaxloc.filters.initialization import gaussian_pose_particles
from jaxloc.filters.particle_filter import batch_filter
from jaxloc.filters.runner import ChunkedRun, run_chunked

__all__ = ["run_global_localization", "run_tracking"]


def _check_cloud(num_particles: int, init_std: Sequence[float]) -> tuple[int, tuple]:
    """``num_particles`` (``>= 1``) and ``init_std`` (three spreads ``>= 0``, m, m, rad) as
    an ``int`` and a tuple of floats; a one-line ``ValueError`` naming the bad one."""
    num_particles = static_int("num_particles", num_particles)
    try:
        spread = tuple(float(s) for s in init_std)
    except (TypeError, ValueError):
        raise ValueError(f"init_std must be 3 numbers (m, m, rad), got {init_std!r}") from None
    if len(spread) != 3:
        raise ValueError(f"init_std must have 3 entries (m, m, rad), got {list(spread)}")
    if not all(0.0 <= s < float("inf") for s in spread):
        raise ValueError(f"init_std must be finite and >= 0 (m, m, rad), got {list(spread)}")
    return num_particles, spread


def run_tracking(
    pf: Any,
    key: PRNGKeyArray,
    start_pose: Float[Array, "3"],
    num_particles: int,
    init_std: Sequence[float],
    controls: Any,
    observations: Any,
    world: Any = None,
    **options: Any,
) -> ChunkedRun:
    """Pose tracking: ``pf`` started from ``num_particles`` particles around
    ``start_pose`` (spread ``init_std``, m, m, rad) and run over ``T`` steps.

    Args:
        pf: a :class:`~jaxloc.filters.ParticleFilter` over SE(2) poses.
        key: PRNG key, split into the initialisation and the run key.
        start_pose: ``[3]`` the pose the filter starts around.
        num_particles: particles of the filter.
        init_std: ``[3]`` spread of the initial particles (see
            :func:`~jaxloc.filters.gaussian_pose_particles`).
        controls, observations: pytrees with a leading time axis ``T``.
        world: the map, passed to the sensor model.
        **options: passed on to :func:`~jaxloc.filters.run_chunked`.

    Returns:
        The :class:`~jaxloc.filters.ChunkedRun` (``infos`` with a leading ``T`` axis).

    Raises:
        ValueError: ``start_pose`` not ``[3]``, ``num_particles`` below 1, ``init_std``
            not three numbers ``>= 0``; the checks of :func:`~jaxloc.filters.run_chunked`.
    """
    check_shape("start_pose", start_pose, "3", dtype="real", note="(x, y, theta)")
    num_particles, _ = _check_cloud(num_particles, init_std)
    key_init, key_run = jax.random.split(key)
    particles = gaussian_pose_particles(key_init, start_pose, num_particles, init_std)
    state = pf.init(key_init, particles)
    return run_chunked(pf, key_run, state, controls, observations, world, **options)


def run_global_localization(
    pf: Any,
    key: PRNGKeyArray,
    num_runs: int,
    num_particles: int,
    controls: Any,
    observations: Any,
    grid: maps.OccupancyGrid,
    **options: Any,
) -> ChunkedRun:
    """Global localization: ``num_runs`` (``B``) filters, each started uniformly over the
    free space of ``grid``, batched with ``vmap`` over the same ``T`` steps.

    Args:
        pf: a :class:`~jaxloc.filters.ParticleFilter` over SE(2) poses (an estimator
            that reports the heaviest mode suits multi-modal particle sets).
        key: PRNG key, split into the initialisation and the run key.
        num_runs: independent filters ``B``.
        num_particles: particles of each filter.
        controls, observations: pytrees with a leading time axis ``T``, shared by all.
        grid: the map, where the particles start and the world of the sensor model.
        **options: passed on to :func:`~jaxloc.filters.run_chunked`.

    Returns:
        The :class:`~jaxloc.filters.ChunkedRun` of the batch: ``infos`` fields
        ``[T, B, ...]``, ``state`` fields ``[B, ...]``.

    Raises:
        ValueError: ``num_runs`` or ``num_particles`` below 1; the checks of
            :func:`~jaxloc.maps.sample_free_poses` and :func:`~jaxloc.filters.run_chunked`.
    """
    num_runs = static_int("num_runs", num_runs)
    num_particles = static_int("num_particles", num_particles)
    batched = batch_filter(pf)
    key_init, key_run = jax.random.split(key)
    init_keys = jax.random.split(key_init, num_runs)
    particles = jax.vmap(lambda k: maps.sample_free_poses(k, grid, num_particles))(init_keys)
    state = batched.init(init_keys, particles)
    return run_chunked(batched, key_run, state, controls, observations, grid, **options)
