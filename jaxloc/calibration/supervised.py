"""Supervised calibration data from several recorded logs at their reference poses.

A recorded log with reference (e.g. SLAM-corrected) poses ``x*_t`` gives what the
supervised fits need, without running a filter:

* :func:`evenly_spaced`: at most ``K`` evenly spaced scans of a log (a bounded, even
  sample of a long log);
* :func:`beam_training_data`: the readings ``z``, the ranges ``z*`` ray-cast from
  ``x*_t`` along the same beams and a mask of the scored beams, flattened over every
  scan of every log: the inputs of :func:`~jaxloc.calibration.em_beam_intrinsics`
  (Prob. Rob. table 6.2) and :func:`~jaxloc.calibration.beam_nll`;
* :func:`pooled_measurement_nll`: the measurement NLL of a sensor model per scan, all
  logs pooled (each log weighted by its number of scans);
* :func:`fit_field_at_poses`: a likelihood field fitted to that NLL, with its record;
  :func:`fit_laser_at_poses`: that and the beam model by EM and by gradient descent
  (:func:`~jaxloc.calibration.fit_beam_intrinsics`) from the same data.

Both take ``logs`` as a sequence of ``(observations, poses, world)``: observations a
pytree with a leading scan axis ``S_l`` (a :class:`~jaxloc.sensors.LaserScan`), poses
``[S_l, 3]`` and the log's map.

Example:
    >>> from jaxloc.calibration import em_beam_intrinsics
    >>> from jaxloc.io import carmen_paths, default_data_root, load_carmen
    >>> from jaxloc.maps import OccupancyGrid
    >>> from jaxloc.sensors import BeamModel, select_beams
    >>> log_path, map_path = carmen_paths("intel", default_data_root())  # doctest: +SKIP
    >>> log, grid = load_carmen(log_path), OccupancyGrid.from_ros_yaml(map_path)  # doctest: +SKIP
    >>> beam = BeamModel.create(max_range=20.0)
    >>> pick = evenly_spaced(log.num_scans, 200)  # doctest: +SKIP
    >>> scans = jax.vmap(lambda r: select_beams(r, log.beam_angles, 60, 0.1, 20.0, True))(
    ...     jnp.asarray(log.ranges[pick]))  # doctest: +SKIP
    >>> data = [(scans, log.poses[pick], grid)]  # doctest: +SKIP
    >>> ranges, expected, mask = beam_training_data(beam, data)  # doctest: +SKIP
    >>> ranges.shape                                     # 200 scans of 60 beams  # doctest: +SKIP
    (12000,)
    >>> em = em_beam_intrinsics(beam, ranges, expected, mask)  # doctest: +SKIP
    >>> round(float(em.model.sigma_hit), 3)              # metres, from 0.2  # doctest: +SKIP
    0.063
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jaxtyping import Array, Bool, Float, Scalar

from jaxloc import batching
from jaxloc.calibration.fit import FitResult, fit
from jaxloc.calibration.laser import BeamFits, beam_nlls, fit_beam_intrinsics
from jaxloc.calibration.losses import measurement_nll, uncached

__all__ = [
    "LaserFits",
    "beam_training_data",
    "evenly_spaced",
    "fit_field_at_poses",
    "fit_laser_at_poses",
    "pooled_measurement_nll",
]


def evenly_spaced(count: int, max_count: int) -> np.ndarray:
    """At most ``max_count`` evenly spaced indices of ``range(count)``, first and last
    included: every index if ``count <= max_count``, else the distinct roundings of
    ``linspace(0, count - 1, max_count)``.

    Example:
        >>> evenly_spaced(1000, 5).tolist()
        [0, 250, 500, 749, 999]
    """
    if count <= max_count:
        return np.arange(count)
    return np.unique(np.round(np.linspace(0, count - 1, max_count)).astype(np.int64))


def _expected_ranges(pose, beam_angles, model, world):
    return model.expected_ranges(pose[None, :], beam_angles, world)[0]


def beam_training_data(
    model: Any, logs: Sequence[tuple], batch_size: int = 256
) -> tuple[Float[Array, "K"], Float[Array, "K"], Bool[Array, "K"]]:
    """Readings, ray-cast ranges and mask of every beam of every scan, flattened.

    ``z*`` comes from ``model.expected_ranges`` (so the model's mounting ``laser_pose``,
    ``max_range`` and ray caster apply) at each reference pose along that scan's beams,
    ``batch_size`` scans per compiled call (:func:`jaxloc.batching.map_batched`). A beam
    is kept where the scan's mask is set and ``z*`` is finite.

    Args:
        model: a :class:`~jaxloc.sensors.BeamModel`.
        logs: ``(scans, poses [S_l, 3], world)`` per log, ``scans`` a
            :class:`~jaxloc.sensors.LaserScan` ``[S_l, M]``.
        batch_size: scans per ray-casting call.

    Returns:
        ``ranges [K]`` float32, ``expected [K]`` float32 and ``mask [K]`` bool,
        ``K = sum_l S_l M``, in log, scan, beam order.
    """
    ranges, expected, masks = [], [], []
    for scans, poses, world in logs:
        z_star = batching.map_batched(
            _expected_ranges,
            np.asarray(poses, np.float32),
            scans.beam_angles,
            model,
            world,
            batch_size=batch_size,
            method="loop",
            in_axes=(0, 0, None, None),
            to_host=True,
        )
        ranges.append(np.asarray(scans.ranges).reshape(-1))
        expected.append(z_star.reshape(-1))
        masks.append(np.asarray(scans.mask).reshape(-1))
    expected = np.concatenate(expected)
    mask = np.concatenate(masks) & np.isfinite(expected)
    return (
        jnp.asarray(np.concatenate(ranges), jnp.float32),
        jnp.asarray(expected, jnp.float32),
        jnp.asarray(mask),
    )


def pooled_measurement_nll(sensor: Any, logs: Sequence[tuple]) -> Float[Scalar, ""]:
    """The scan-weighted mean of :func:`~jaxloc.calibration.measurement_nll` over logs,
    ``sum_l (S_l / S) NLL_l`` with ``S_l`` the scans of log ``l`` and ``S = sum_l S_l``:
    the NLL per scan of all the logs pooled (differentiable in ``sensor``).

    Args:
        sensor: the sensor model (scored without a cached table).
        logs: ``(observations [S_l, ...], poses [S_l, 3], world)`` per log.

    Example:
        >>> import optax
        >>> from jaxloc import maps, sim
        >>> from jaxloc.calibration import fit, uncached
        >>> from jaxloc.sensors import LaserScan, LikelihoodFieldModel
        >>> grid = sim.corridor_grid(10.0, 4.0, 0.05)                   # a 10 x 4 m room
        >>> poses = jnp.stack([jnp.linspace(1.0, 9.0, 20), jnp.full(20, 2.0), jnp.zeros(20)], 1)
        >>> angles = jnp.linspace(-jnp.pi / 2, jnp.pi / 2, 31)
        >>> noise = 0.05 * jax.random.normal(jax.random.key(0), (20, 31))  # 5 cm range noise
        >>> ranges = maps.raycast(grid, poses, angles, 8.0) + noise
        >>> scans = LaserScan(ranges, jnp.broadcast_to(angles, ranges.shape), ranges < 8.0)
        >>> logs = [(scans, poses, grid)]                               # one log
        >>> sensor = LikelihoodFieldModel.create(sigma=0.3, max_range=8.0)
        >>> result = fit(uncached(sensor), pooled_measurement_nll, logs, optax.adam(0.02), 300)
        >>> round(float(result.params.sigma), 3)                        # from 0.3
        0.046
    """
    total = sum(int(poses.shape[0]) for _, poses, _ in logs)
    loss = jnp.float32(0.0)
    for observations, poses, world in logs:
        weight = jnp.float32(poses.shape[0] / total)
        loss = loss + weight * measurement_nll(sensor, observations, poses, world)
    return loss


_pooled_nll = jax.jit(pooled_measurement_nll)


def fit_field_at_poses(
    field: Any,
    logs: Sequence[tuple],
    optimizer: optax.GradientTransformation,
    steps: int,
    *,
    progress: bool = False,
) -> tuple[FitResult, dict]:
    """``steps`` updates of ``optimizer`` on :func:`pooled_measurement_nll` from ``field``
    (a :class:`~jaxloc.sensors.LikelihoodFieldModel`), uncached and untempered
    (``temperature = 1``: a constant factor on the loss does not move its minimiser).

    Args:
        field: the start; its cached table and tempering factor are dropped.
        logs: ``(observations [S_l, ...], poses [S_l, 3], world)`` per log, the
            observations :class:`~jaxloc.sensors.LaserScan` s (their ``mask`` counts
            the scored beams).
        optimizer, steps: the optax transformation and the number of updates.
        progress: show :func:`~jaxloc.calibration.fit`'s progress bar.

    Returns:
        ``(result, record)``: the :class:`~jaxloc.calibration.FitResult` (its ``params``
        untempered) and, as Python numbers, ``start_nll_per_scan``,
        ``final_nll_per_scan``, ``final_nll_per_beam`` (over the mean number of scored
        beams per scan of the logs), ``wall_time_s``, ``compile_time_s``, ``iterations``
        and ``skipped_steps``.

    Raises:
        ValueError: ``logs`` is empty, or from :func:`~jaxloc.calibration.fit`.
    """
    if len(logs) == 0:
        raise ValueError("logs must hold at least one (observations, poses, world), got none")
    start = uncached(field).replace(temperature=1.0)
    result = fit(start, pooled_measurement_nll, logs, optimizer, steps, progress=progress)
    beams = np.mean([float(np.sum(s.mask)) / s.mask.shape[0] for s, _, _ in logs])
    return result, {
        "start_nll_per_scan": float(_pooled_nll(start, logs)),
        "final_nll_per_scan": float(result.final_loss),
        "final_nll_per_beam": float(result.final_loss) / float(beams),
        "wall_time_s": float(result.wall_time_s),
        "compile_time_s": float(result.compile_time_s),
        "iterations": steps,
        "skipped_steps": int(result.skipped),
    }


class LaserFits(NamedTuple):
    """The fits of :func:`fit_laser_at_poses` and their record (Python numbers)."""

    beam: BeamFits  # EM and gradient descent on the beam model
    field: FitResult  # gradient descent on the likelihood field, untempered
    record: dict


def fit_laser_at_poses(
    start_beam: Any,
    beam_data: tuple,
    field: Any,
    field_logs: Sequence[tuple],
    optimizer: optax.GradientTransformation,
    steps: int,
    *,
    em_iterations: int,
    em_tol: float,
    progress: bool = False,
) -> LaserFits:
    """Both laser models fitted at reference poses, ``steps`` updates of ``optimizer``
    each: the beam model from ``start_beam`` on ``beam_data = (ranges, expected, mask)``
    (:func:`beam_training_data`) by gradient descent and by EM
    (:func:`~jaxloc.calibration.fit_beam_intrinsics`), and the likelihood field from
    ``field`` on ``field_logs`` (:func:`fit_field_at_poses`).

    The ``record`` holds the beam NLLs per beam, untempered: ``start_nll``,
    ``em_final_nll``, ``gd_final_nll`` and ``gd_beats_em`` (gradient descent at or below
    EM's fixed point), the :meth:`~jaxloc.calibration.BeamFits.timings`,
    ``em_nll_history`` (EM's NLL per iteration run), ``gd_skipped_steps`` and, under
    ``gd_likelihood_field``, the record of :func:`fit_field_at_poses`.
    """
    fits = fit_beam_intrinsics(
        start_beam,
        beam_data,
        optimizer,
        steps,
        em_iterations=em_iterations,
        em_tol=em_tol,
        progress=progress,
    )
    nll = beam_nlls({"start": start_beam, "em": fits.em.model}, beam_data)
    field_fit, field_record = fit_field_at_poses(
        field, field_logs, optimizer, steps, progress=progress
    )
    history = np.asarray(fits.em.nll_history)
    record = {
        "start_nll": nll["start"],
        "em_final_nll": nll["em"],
        "gd_final_nll": float(fits.gd.final_loss),
        "gd_beats_em": bool(fits.gd.final_loss <= nll["em"]),
        **fits.timings(),
        "em_nll_history": [float(v) for v in history[np.isfinite(history)]],
        "gd_skipped_steps": int(fits.gd.skipped),
        "gd_likelihood_field": field_record,
    }
    return LaserFits(fits, field_fit, record)
