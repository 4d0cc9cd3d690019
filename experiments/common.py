"""Building blocks shared by the experiments: models and filter from the config, laser
observations, the chunked runs, CARMEN logs, the simulated world, summaries and
all-or-nothing output staging (:class:`Outputs`).

Experiment modules import from here and from :mod:`experiments.config`; the entry point
:mod:`experiments.run` imports them. What these helpers compute is a :mod:`jaxloc` call
(:func:`jaxloc.filters.run_tracking`, :func:`jaxloc.filters.run_global_localization`,
:func:`jaxloc.sim.simulate_laser_tour`, ...); here the config becomes its arguments.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
import warnings

import hydra
import jax
import jax.numpy as jnp
from omegaconf import DictConfig, OmegaConf

from experiments.config import ConfigError, config_errors
from jaxloc import filters, io, maps, metrics, sim
from jaxloc.batching import Constant  # noqa: F401  (imported from here by the experiments)
from jaxloc.motion import (
    MOTION_SOURCES,
    OdometryMotionModel,
)
from jaxloc.sensors import BeamModel, LikelihoodFieldModel, select_beams


def _instantiate(node: DictConfig, what: str):
    try:
        return hydra.utils.instantiate(node)
    except Exception as error:  # hydra wraps the constructor's ValueError
        cause = error.__cause__ or error
        raise ConfigError(f"{what}: {cause}") from None


# Keys of the ``motion`` node that are not arguments of its ``_target_``.
MOTION_OPTIONS = ("source", "laser")


def motion_source(cfg: DictConfig) -> str:
    """``motion.source`` (``wheel`` where absent), checked against
    :data:`jaxloc.motion.MOTION_SOURCES`."""
    source = cfg.motion.get("source", "wheel")
    if source not in MOTION_SOURCES:
        raise ConfigError(
            f"motion.source must be one of {', '.join(MOTION_SOURCES)}, got {source!r}"
        )
    return source


def build_models(cfg: DictConfig):
    """The motion and sensor models of the ``motion`` and ``sensor`` ``_target_`` nodes
    (``motion.source`` and ``motion.laser`` are not the motion model's arguments)."""
    motion_source(cfg)
    keys = [key for key in cfg.motion if key not in MOTION_OPTIONS]
    motion = _instantiate(OmegaConf.masked_copy(cfg.motion, keys), "motion")
    sensor = _instantiate(cfg.sensor, "sensor")
    return motion, sensor


def build_filter(cfg: DictConfig, motion, sensor, global_localization: bool = False):
    """The particle filter of ``cfg.filter`` with ``cfg.recovery`` and ``cfg.kld`` where
    enabled; ``global_localization`` reports the heaviest mode instead of the mean."""
    recovery = None
    if cfg.recovery.enabled:
        with config_errors("recovery"):
            recovery = filters.AugmentedMCL(
                alpha_slow=float(cfg.recovery.alpha_slow),
                alpha_fast=float(cfg.recovery.alpha_fast),
                max_injection=float(cfg.recovery.max_injection),
            )
    kld = None
    if cfg.kld.enabled:
        with config_errors("kld"):
            kld = filters.KLDSampling(
                epsilon=float(cfg.kld.epsilon),
                delta=float(cfg.kld.delta),
                bin_size=tuple(float(b) for b in cfg.kld.bin_size),
                min_particles=int(cfg.kld.min_particles),
            )
    # Multi-modal sets: report the heaviest mode, not the average of the modes.
    estimator = filters.heaviest_cluster_estimator() if global_localization else None
    with config_errors("filter"):
        return filters.particle_filter(
            motion,
            sensor,
            resampler=cfg.filter.resampler,
            ess_threshold=float(cfg.filter.ess_threshold),
            recovery=recovery,
            kld=kld,
            estimator=estimator,
        )


def prepare_sensor(sensor, grid):
    """Cache the likelihood field's per-cell table for this map (see ``precompute``)."""
    if isinstance(sensor, LikelihoodFieldModel) and sensor.interpolation == "nearest":
        return sensor.precompute(grid)
    return sensor


def laser_observations(ranges, beam_angles, cfg: DictConfig, sensor):
    """Stacked :class:`LaserScan` ``[S, max_beams]`` with the invalid-return policy applied."""
    keep_no_return = isinstance(sensor, BeamModel)
    select = jax.jit(
        jax.vmap(
            lambda r: select_beams(
                r,
                beam_angles,
                int(cfg.max_beams),
                sensor.min_range,
                sensor.max_range,
                keep_no_return,
            )
        )
    )
    return select(jnp.asarray(ranges, jnp.float32))


def data_root(cfg: DictConfig) -> str:
    """``cfg.data_root``, or the shared data folder next to the project, if it exists."""
    root = cfg.data_root or io.default_data_root()
    if not os.path.isdir(root):
        raise ConfigError(f"data_root {root!r} is not a folder (expected ../shared/data)")
    return root


def summarise(estimate, reference) -> dict:
    """:func:`jaxloc.metrics.tracking_summary` as plain floats."""
    return {k: float(v) for k, v in metrics.tracking_summary(estimate, reference).items()}


# ------------------------------------------------------------------ output staging


class Outputs:
    """Stage files in a temporary folder; :meth:`commit` moves them into the run folder.

    Files written at :meth:`path` appear in ``run_dir`` only on :meth:`commit` (with
    ``metrics.json`` last), so a failed run leaves none of them; :meth:`discard` drops
    them. :attr:`warnings` holds the messages of the user warnings (``UserWarning`` and
    its subclasses) raised inside :meth:`recording_warnings`, e.g. a TUM file written
    with index timestamps; a staged file is named by its name in the run folder.
    """

    def __init__(self, run_dir: str):
        self.run_dir = run_dir
        self.warnings: list[str] = []
        os.makedirs(run_dir, exist_ok=True)
        self.staging = tempfile.mkdtemp(prefix=".staging-", dir=run_dir)

    def path(self, name: str) -> str:
        return os.path.join(self.staging, name)

    def write_json(self, name: str, payload: dict) -> None:
        with open(self.path(name), "w") as handle:
            json.dump(payload, handle, indent=2, sort_keys=True)

    @contextlib.contextmanager
    def recording_warnings(self):
        """Keep the user warnings shown inside the block in :attr:`warnings` (once each,
        in order). They are still shown as usual, with a staged file's path given as
        its path in the run folder."""
        show = warnings.showwarning
        staging = os.path.join(self.staging, "")

        def record(message, category, filename, lineno, file=None, line=None):
            if issubclass(category, UserWarning):
                text = str(message)
                if text.replace(staging, "") not in self.warnings:
                    self.warnings.append(text.replace(staging, ""))
                if staging in text:
                    message = category(text.replace(staging, os.path.join(self.run_dir, "")))
            show(message, category, filename, lineno, file, line)

        with warnings.catch_warnings():
            warnings.showwarning = record
            yield self.warnings

    def commit(self) -> None:
        names = sorted(os.listdir(self.staging), key=lambda n: n == "metrics.json")
        for name in names:
            os.replace(os.path.join(self.staging, name), os.path.join(self.run_dir, name))
        os.rmdir(self.staging)

    def discard(self) -> None:
        shutil.rmtree(self.staging, ignore_errors=True)


# ------------------------------------------------------------------ runs


def chunk_options(cfg, label: str) -> dict:
    """The :func:`jaxloc.filters.run_chunked` options of the config (chunk size, progress)."""
    return {"chunk_size": int(cfg.chunk_size), "progress": bool(cfg.progress), "description": label}


def run_tracking(cfg, pf, key, start_pose, controls, observations, world, num_particles, label):
    """:func:`jaxloc.filters.run_tracking` from ``start_pose`` (spread
    ``cfg.filter.init_std``), with the config's chunks and snapshots."""
    return filters.run_tracking(
        pf,
        key,
        start_pose,
        num_particles,
        list(cfg.filter.init_std),
        controls,
        observations,
        world,
        **chunk_options(cfg, label),
        snapshot_every=int(cfg.snapshot_every),
    )


def run_global(cfg, pf, key, controls, observations, world, num_seeds, num_particles, label):
    """:func:`jaxloc.filters.run_global_localization` of ``num_seeds`` filters over the
    free space of ``world``, with the config's chunks."""
    return filters.run_global_localization(
        pf,
        key,
        num_seeds,
        num_particles,
        controls,
        observations,
        world,
        **chunk_options(cfg, label),
    )


def global_on_log(cfg, log, grid, num_seeds: int, label: str):
    """Batched global localization over a recorded log (``ranges``, ``beam_angles``,
    ``odometry_increments``); returns the chunked run, the sensor and the scans."""
    if motion_source(cfg) != "wheel":
        raise ConfigError(
            f"motion.source={motion_source(cfg)} is for pose tracking (experiment=carmen, "
            "calibrate_carmen); global localization moves the particles by the wheels: "
            "leave motion.source=wheel"
        )
    motion, sensor = build_models(cfg)
    observations = laser_observations(log.ranges, log.beam_angles, cfg, sensor)
    sensor = prepare_sensor(sensor, grid)
    pf = build_filter(cfg, motion, sensor, global_localization=True)
    found = run_global(
        cfg,
        pf,
        jax.random.key(cfg.seed),
        jnp.asarray(log.odometry_increments),
        observations,
        grid,
        num_seeds,
        int(cfg.num_particles),
        label,
    )
    return found, sensor, observations


def true_models(exp: DictConfig):
    """The "true" models that generate simulated data: the odometry motion model of
    ``exp.true_motion_alphas`` and the beam model of ``exp.true_beam``."""
    with config_errors("experiment.true_motion_alphas"):
        true_motion = OdometryMotionModel.create(alphas=list(exp.true_motion_alphas))
    with config_errors("experiment.true_beam", (TypeError, ValueError)):
        true_beam = BeamModel.create(**OmegaConf.to_container(exp.true_beam))
    return true_motion, true_beam


def simulated_world(exp: DictConfig, key_world):
    """The :func:`jaxloc.sim.indoor_world` of the options ``exp.world``."""
    with config_errors("experiment.world"):
        return sim.build_indoor_world(key_world, **OmegaConf.to_container(exp.world))


def simulate_world(exp: DictConfig, key_world, key_odom, key_scan):
    """The simulated world of ``exp.world`` and one tour of it with the "true" models
    (:func:`jaxloc.sim.simulate_laser_tour`): grid, true poses ``[T, 3]``, noisy
    odometry increments ``[T, 3]``, scans ``[T, B]``, beam angles ``[B]``."""
    true_motion, true_beam = true_models(exp)
    tour = sim.simulate_laser_tour(
        key_odom,
        key_scan,
        simulated_world(exp, key_world),
        true_motion,
        true_beam,
        sim.laser_beam_angles(int(exp.num_beams)),
        exp.speed,
        exp.dt,
    )
    return tour.grid, tour.truth, tour.increments, tour.ranges, tour.beam_angles


def load_carmen(cfg: DictConfig, name: str | None = None):
    """The CARMEN log ``name`` (default ``cfg.dataset``) under :func:`data_root` and its map."""
    try:
        log_path, map_path = io.carmen_paths(name or cfg.dataset, data_root(cfg))
        log = io.load_carmen(log_path)
        grid = maps.OccupancyGrid.from_ros_yaml(map_path)
    except ValueError as error:
        raise ConfigError(str(error)) from None
    return log, grid
