"""A likelihood field or the odometry alphas learned through the particle filter on random
windows of recorded logs.

:func:`fit_through_filter` puts together :func:`~jaxloc.calibration.filter_windows`,
:func:`~jaxloc.calibration.windowed_filter_loss` and :func:`~jaxloc.calibration.fit` for
the three things one learns this way:

* ``learn="sensor"``: the field's mixture weights and ``sigma`` (Prob. Rob. section 6.4);
* ``learn="tempered"``: those and the tempering factor ``1/k`` of correlated beams
  (:class:`~jaxloc.sensors.Tempered`, returned unwrapped as a field with the learned
  ``temperature``);
* ``learn="motion"``: the alphas of an :class:`~jaxloc.motion.OdometryMotionModel`, the
  field frozen and read bilinearly (read at the nearest cell, the evidence has no
  gradient in the particle poses, so the alphas would not move).

The objective is ``"evidence"``, the negative log-evidence per step with stop-gradient
resampling (an unbiased gradient of ``Z_hat``; no ground truth past the window's first
pose), or ``"tracking"``, the squared pose error against the reference poses with soft
resampling (:class:`~jaxloc.filters.Soft` of ``soft_alpha``).

Example:
    >>> import optax
    >>> from jaxloc import maps, sim
    >>> from jaxloc.motion import OdometryMotionModel
    >>> from jaxloc.sensors import LaserScan, LikelihoodFieldModel
    >>> grid = sim.corridor_grid(10.0, 4.0, 0.1)                    # a 10 x 4 m room
    >>> start, step = jnp.array([2.0, 2.0, 0.0]), jnp.array([0.2, 0.0, 0.0])
    >>> poses = start[None] + step[None] * jnp.arange(12.0)[:, None]  # [T, 3] reference
    >>> angles = jnp.linspace(-jnp.pi / 2, jnp.pi / 2, 19)
    >>> noise = 0.05 * jax.random.normal(jax.random.key(0), (12, 19))
    >>> ranges = maps.raycast(grid, poses, angles, 8.0) + noise      # [T, 19]
    >>> scans = LaserScan(ranges, jnp.broadcast_to(angles, ranges.shape), ranges < 8.0)
    >>> increments = jnp.tile(step, (12, 1))                         # odometry [T, 3]
    >>> motion = OdometryMotionModel.create()
    >>> field = LikelihoodFieldModel.create(sigma=0.3, max_range=8.0, temperature=0.5,
    ...                                     interpolation="bilinear")
    >>> logs = (TrainingLog(increments, scans, poses, grid),)
    >>> learned, result = fit_through_filter(logs, motion, field, (0.1, 0.1, 0.05), 6, 32,
    ...                                      optax.adam(0.05), 10, key=jax.random.key(17),
    ...                                      objective="tracking", learn="tempered")
    >>> round(float(learned.sigma), 3), round(float(learned.temperature), 3)  # from 0.3, 0.5
    (0.232, 0.575)
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import optax
from jaxtyping import PRNGKeyArray

from jaxloc.calibration.fit import FitResult, fit
from jaxloc.calibration.losses import uncached
from jaxloc.calibration.windows import TrainingLog, filter_windows, windowed_filter_loss
from jaxloc.filters.differentiable import Soft, StopGradient
from jaxloc.motion import OdometryMotionModel
from jaxloc.sensors import LikelihoodFieldModel, Tempered

__all__ = ["LEARNED", "fit_through_filter"]

LEARNED = ("sensor", "tempered", "motion")
_FIELD = ("mixture_logits", "log_sigma")


def fit_through_filter(
    logs: Sequence[TrainingLog],
    motion: Any,
    sensor: LikelihoodFieldModel,
    init_std,
    window: int,
    num_particles: int,
    optimizer: optax.GradientTransformation,
    steps: int,
    *,
    key: PRNGKeyArray,
    objective: str = "evidence",
    learn: str = "sensor",
    soft_alpha: float = 0.5,
    odometry_noise: float | Sequence[float] = 0.0,
    worst_log: bool = False,
    progress: bool = False,
    description: str = "through the filter",
) -> tuple[Any, FitResult]:
    """``steps`` updates of ``optimizer`` on :func:`~jaxloc.calibration.windowed_filter_loss`
    from ``sensor`` (or ``motion``, with ``learn="motion"``); see the module docstring.

    Args:
        logs: the :class:`~jaxloc.calibration.TrainingLog` s, ``T >= window + 2`` steps each.
        motion: the filter's odometry model (the start when ``learn="motion"``).
        sensor: the likelihood field (the start, or the frozen field); its table is dropped.
        init_std: ``[3]`` spread of the starting particles around the window's first pose.
        window, num_particles: steps per window and particles per filter.
        optimizer, steps: the optax transformation and the number of updates.
        key: the loss's randomness (a fresh ``fold_in(key, step)`` per update).
        objective: ``"evidence"`` or ``"tracking"``.
        learn: ``"sensor"``, ``"tempered"`` or ``"motion"``.
        soft_alpha: the soft resampler's mixing weight (tracking objective).
        odometry_noise, worst_log: as for :func:`~jaxloc.calibration.filter_windows`.
        progress, description: the progress bar of :func:`~jaxloc.calibration.fit`.

    Returns:
        ``(model, result)``: the learned field (a temperature learned with ``"tempered"``)
        or motion model, and the :class:`~jaxloc.calibration.FitResult`.

    Raises:
        ValueError: a bad value (one line naming it), or ``learn="motion"`` without an
            :class:`~jaxloc.motion.OdometryMotionModel`.
    """
    if learn not in LEARNED:
        raise ValueError(f"learn must be one of {', '.join(LEARNED)}, got {learn!r}")
    if not isinstance(sensor, LikelihoodFieldModel):
        raise ValueError(f"sensor must be a LikelihoodFieldModel, got {type(sensor).__name__}")
    start, trainable = uncached(sensor), _FIELD
    frozen = start.replace(interpolation="bilinear")
    if learn == "motion":
        if not isinstance(motion, OdometryMotionModel):
            raise ValueError(
                f"learn='motion' needs an OdometryMotionModel, got {type(motion).__name__}"
            )
        start, trainable = motion, ("raw_alphas",)
    elif learn == "tempered":
        start, trainable = Tempered.create(start), (*_FIELD, "log_temperature")
    resampler = StopGradient() if objective == "evidence" else Soft(soft_alpha)
    windows = filter_windows(
        logs,
        motion,
        frozen,
        init_std,
        window,
        num_particles,
        objective,
        resampler=resampler,
        train="motion" if learn == "motion" else "sensor",
        odometry_noise=odometry_noise,
        worst_log=worst_log,
    )
    result = fit(
        start,
        windowed_filter_loss,
        windows,
        optimizer,
        steps,
        key=key,
        trainable=trainable,
        progress=progress,
        description=description,
    )
    return (result.params.to_sensor() if learn == "tempered" else result.params), result
