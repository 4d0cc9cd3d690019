"""The motion of a CARMEN log for ``motion.source``: the wheel odometry (with the seeded
held-out conditions of ``experiment=carmen``) and the laser motion prior of
``motion.laser`` (:mod:`jaxloc.solvers.laser_odometry`, :mod:`jaxloc.motion.fused`)."""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from omegaconf import DictConfig

from experiments.common import motion_source
from experiments.config import ConfigError, config_errors
from jaxloc import solvers
from jaxloc.motion import (
    FusedMotionModel,
    MissingOdometryMotionModel,
    OdometryMotionModel,
    agreeing_steps,
    drop_increments,
    last_read_increments,
    motion_priors,
)
from jaxloc.sim.log_faults import corrupt_increments, fault_stretches, mask_corridor_beams

# The keys of ``motion.laser`` passed to :meth:`jaxloc.solvers.LaserOdometry.create` as they are.
LASER_ODOMETRY_OPTIONS = (
    "resolution",
    "sigma",
    "reach",
    "num_previous",
    "multi_resolution",
    "top_k",
    "refine_steps",
    "min_contrast",
    "temperature",
    "min_valid_fraction",
    "wide_margin",
)


def build_laser_odometry(cfg: DictConfig) -> solvers.LaserOdometry:
    """The :class:`~jaxloc.solvers.LaserOdometry` of ``motion.laser`` (windows as
    ``(x m, y m, theta deg)`` half-widths; :meth:`~jaxloc.solvers.LaserOdometry.create`
    checks the values)."""
    laser = cfg.motion.laser
    windows = {}
    for name in ("window", "wide_window"):
        if not isinstance(laser[name], Sequence) or len(laser[name]) != 3:
            raise ConfigError(
                f"motion.laser.{name} must be (x m, y m, theta deg), got {laser[name]}"
            )
        x, y, theta = (float(v) for v in laser[name])
        windows[name] = (x, y, math.radians(theta))
    try:  # create() names the argument: "reach must be ..." -> "motion.laser.reach must be"
        return solvers.LaserOdometry.create(
            **windows,
            angular_step=math.radians(float(laser.angular_step_deg)),
            **{key: laser[key] for key in LASER_ODOMETRY_OPTIONS},
        )
    except (TypeError, ValueError) as error:
        raise ConfigError(f"motion.laser.{error}") from None


def _stretches(cfg: DictConfig, name: str, num_steps: int, seed: int):
    """``experiment.NAME`` and its seeded ``[T]`` stretches
    (:func:`jaxloc.sim.log_faults.fault_stretches`); ``None`` when absent or ``count`` 0."""
    node = cfg.experiment.get(name)
    if node is None or int(node.count) == 0:
        return None
    with config_errors(f"experiment.{name}"):
        return node, fault_stretches(num_steps, int(node.count), int(node.length), seed)


def corridor_ranges(cfg: DictConfig, log) -> tuple[np.ndarray, int]:
    """The log's scans with the beams of ``experiment.corridor_stretches`` removed
    (:func:`jaxloc.sim.log_faults.mask_corridor_beams`, seeded by ``seed + 1``) and the
    number of scans cut; the scans unchanged and 0 without corridor stretches."""
    found = _stretches(cfg, "corridor_stretches", int(log.num_scans), cfg.seed + 1)
    if found is None:
        return log.ranges, 0
    node, stretches = found
    with config_errors("experiment.corridor_stretches"):
        half_width = math.radians(float(node.half_width_deg))
        ranges = mask_corridor_beams(log.ranges, log.beam_angles, stretches, half_width)
    return ranges, int(stretches.sum())


class CarmenMotion(NamedTuple):
    """:func:`carmen_motion`: the filter's ``controls`` and ``motion`` model, the number of
    dropped odometry readings and the motion source's counts for ``metrics.json``."""

    controls: Any
    motion: Any
    num_dropped: int
    stats: dict


def carmen_motion(cfg: DictConfig, log, motion, ranges=None) -> CarmenMotion:
    """Controls and motion model of a log for ``motion.source``.

    The wheel increments get ``experiment.odometry_faults``
    (:func:`jaxloc.sim.log_faults.corrupt_increments`, seeded by ``seed``), then
    ``experiment.odometry_dropout`` (:func:`jaxloc.motion.drop_increments`); with
    ``missing_odometry.constant_velocity`` a missing one is guessed as the last one read
    (for ``wheel`` only when the walk is enabled; the laser sources use the
    guess wherever the scans do not match).

    - ``wheel``: the increments, with the missing-odometry random walk when
      ``missing_odometry.enabled``.
    - ``laser``, ``fused``: :meth:`jaxloc.solvers.LaserOdometry.match_log` of ``motion.laser``
      on ``ranges`` (default the log's) around the wheel increments, its covariances
      widened by ``wide_floor_std`` where it searched the wide window, turned into
      :func:`jaxloc.motion.motion_priors` (``gate``) for a
      :class:`~jaxloc.motion.FusedMotionModel` (``inflation``, ``floor_std``) around the
      :class:`~jaxloc.motion.MissingOdometryMotionModel` of ``missing_odometry``.
      ``stats["laser_odometry_time_s"]`` is the matching's wall time, compilation included.
    """
    source, exp, laser = motion_source(cfg), cfg.experiment, cfg.motion.get("laser")
    increments, stats = log.odometry_increments, {}
    faults = _stretches(cfg, "odometry_faults", len(increments), cfg.seed)
    if faults is not None:
        node, stretches = faults
        with config_errors("experiment.odometry_faults"):
            increments = corrupt_increments(increments, stretches, node.mode, float(node.scale))
        stats["odometry_fault_steps"] = int(stretches.sum())
    dropout = float(exp.get("odometry_dropout", 0.0))
    increments, missing, dropped = drop_increments(
        increments, log.odometry_missing, dropout, cfg.seed
    )
    num_dropped, walk = int(dropped.sum()), cfg.missing_odometry
    if walk.constant_velocity and (walk.enabled or source != "wheel"):
        increments = last_read_increments(increments, missing)
    if source == "wheel" and not walk.enabled:
        return CarmenMotion(jnp.asarray(increments), motion, num_dropped, stats)
    with config_errors("missing_odometry"):
        wrapped = MissingOdometryMotionModel.create(motion, list(walk.walk_std))
    if source == "wheel":
        controls = (jnp.asarray(increments), jnp.asarray(missing))
        return CarmenMotion(controls, wrapped, num_dropped, stats)

    if not isinstance(motion, OdometryMotionModel):
        raise ConfigError(
            f"motion.source={source} needs an OdometryMotionModel motion._target_, "
            f"got {type(motion).__name__}"
        )
    odometry = build_laser_odometry(cfg)
    start = time.perf_counter()
    with config_errors("motion.laser"):
        fused = FusedMotionModel.create(
            wrapped, float(laser.inflation), list(laser.floor_std), float(laser.base_fraction)
        )
        match = jax.jit(odometry.match_log, static_argnames="search")
        found = match(
            jnp.asarray(log.ranges if ranges is None else ranges, jnp.float32),
            jnp.asarray(log.beam_angles, jnp.float32),
            jnp.asarray(increments, jnp.float32),
            jnp.asarray(missing),
            search=str(laser.search),
        ).widened(list(laser.wide_floor_std))
        jax.block_until_ready(found)
        laser_time_s = time.perf_counter() - start
        priors_args = (
            jnp.asarray(increments, jnp.float32),
            jnp.asarray(missing),
            *(found.increments, found.covariances, found.no_match),
        )
        priors = motion_priors(*priors_args, motion, source, float(laser.gate), str(laser.agreed))
    if not walk.enabled:
        # Without the random walk a step with neither source is "stood still", as for wheel.
        priors = priors._replace(missing=jnp.zeros_like(priors.missing))
    # Counted over the scan gaps (row 0 is the first scan).
    agreed = np.zeros(found.no_match.shape, bool)
    if source == "fused":
        agreed = np.asarray(agreeing_steps(*priors_args, motion, float(laser.gate)))
    matched, agreed = ~np.asarray(found.no_match)[1:], agreed[1:]
    stats.update(
        laser_no_match_steps=int(np.sum(~matched)),
        laser_steps=int(np.sum(matched & ~agreed)),
        laser_agreed_steps=int(agreed.sum()),
        laser_wide_window_steps=int(np.sum(np.asarray(found.wide)[1:])),
        laser_odometry_time_s=laser_time_s,
    )
    return CarmenMotion(priors, fused, num_dropped, stats)


def carmen_controls(cfg: DictConfig, log, motion):
    """Odometry controls for a log: increments, optionally with a seeded fraction of the
    scan gaps' odometry removed (``experiment.odometry_dropout``, a robustness study on
    development logs), and with the missing-odometry random walk when
    ``missing_odometry.enabled``; ``motion.source`` ``laser`` or ``fused`` gives the
    laser motion prior instead (:func:`carmen_motion`). Returns
    ``(controls, motion_model, num_dropped)``."""
    found = carmen_motion(cfg, log, motion)
    return found.controls, found.motion, found.num_dropped
