"""Judging a parameter set by pose tracking on a recorded log from several seeds.

:func:`track_seeds` runs one filter (one parameter set) over a log once per key with
:func:`~jaxloc.filters.run_tracking` (chunked, host side), scores each run against the
reference poses by :func:`~jaxloc.metrics.tracking_summary` and combines the seeds by
:func:`~jaxloc.metrics.seed_summary` (median RMSE, mean diverged fraction, tracked
seeds), with the filter's degenerate steps and its timing.

Example:
    >>> from jaxloc.filters import particle_filter
    >>> from jaxloc.motion import LinearGaussianMotionModel
    >>> from jaxloc.sensors import LinearGaussianSensor
    >>> pf = particle_filter(LinearGaussianMotionModel.create(jnp.eye(3), noise_std=0.05),
    ...                      LinearGaussianSensor.create(jnp.eye(2, 3), noise_std=0.1))
    >>> step = jnp.array([0.2, 0.0, 0.0])                   # the control; (x, y) observed
    >>> poses = jnp.array([[2.0, 2.0, 0.0]]) + step[None] * jnp.arange(7.0)[:, None]  # start, T = 6
    >>> keys = [jax.random.key(s) for s in range(2)]
    >>> result = track_seeds(pf, keys, poses[0], 200, (0.1, 0.1, 0.05), jnp.tile(step, (6, 1)),
    ...                      poses[1:, :2], None, poses[1:], progress=False)
    >>> result["seeds"], result["steps"], result["tracked_seeds"]
    (2, 6, 2)
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from jaxtyping import Array, Float, PRNGKeyArray

from jaxloc import batching, metrics
from jaxloc._validation import check_shape
from jaxloc.filters.localization import run_tracking

__all__ = ["track_seeds"]


def track_seeds(
    pf: Any,
    keys: Sequence[PRNGKeyArray],
    start_pose: Float[Array, "3"],
    num_particles: int,
    init_std: Sequence[float],
    controls: Any,
    observations: Any,
    world: Any,
    reference: Float[Array, "T 3"],
    *,
    tracked_below: float = 0.05,
    description: str = "tracking",
    **options: Any,
) -> dict:
    """Pose tracking with ``pf`` from ``start_pose`` once per key, combined over the seeds.

    Args:
        pf: the :class:`~jaxloc.filters.ParticleFilter` (one parameter set).
        keys: one key per seed, each the ``key`` of :func:`~jaxloc.filters.run_tracking`.
        start_pose, num_particles, init_std: the start of every run.
        controls, observations: pytrees with a leading time axis ``T``.
        world: the map.
        reference: ``[T, 3]`` poses the estimates are scored against.
        tracked_below: a seed is tracked when its ``diverged_fraction`` is below it.
        description: the progress label; seed ``s`` runs as ``"{description} seed {s}"``.
        **options: passed on to :func:`~jaxloc.filters.run_chunked` (``chunk_size``,
            ``progress``, ``snapshot_every``).

    Returns:
        The :func:`~jaxloc.metrics.seed_summary` of the per-seed
        :func:`~jaxloc.metrics.tracking_summary` (with ``degenerate_steps``, the steps
        whose weights all underflowed), ``seeds``, ``steps`` (``T``),
        ``num_particles``, ``wall_time_s`` and ``compile_time_s`` summed over the seeds
        and ``ms_per_step`` (the mean wall time per step).

    Raises:
        ValueError: no key, ``reference`` not ``[T, 3]`` with the ``T`` of ``controls``;
            the checks of :func:`~jaxloc.filters.run_tracking`.
    """
    if len(keys) == 0:
        raise ValueError("keys must hold one key per seed, got none")
    steps = batching.leading_size(controls, "controls")
    check_shape("reference", reference, "T 3", dtype="real", sizes={"T": (steps, "controls")})
    runs, wall, compile_time = [], [], []
    for seed, key in enumerate(keys):
        tracked = run_tracking(
            pf,
            key,
            start_pose,
            num_particles,
            init_std,
            controls,
            observations,
            world,
            description=f"{description} seed {seed}",
            **options,
        )
        summary = metrics.tracking_summary(tracked.infos.mean, reference)
        runs.append(
            {
                **{name: float(value) for name, value in summary.items()},
                "degenerate_steps": int(np.sum(tracked.infos.degenerate)),
            }
        )
        wall.append(float(tracked.wall_time_s))
        compile_time.append(float(tracked.compile_time_s))
    return {
        **metrics.seed_summary(runs, tracked_below),
        "seeds": len(runs),
        "steps": steps,
        "num_particles": int(num_particles),
        "wall_time_s": float(sum(wall)),
        "compile_time_s": float(sum(compile_time)),
        "ms_per_step": 1e3 * float(np.mean(wall)) / steps,
    }
