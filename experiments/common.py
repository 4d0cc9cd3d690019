"""Building blocks shared by the experiments: models and filter from the config, laser
observations, starting particles, the chunked runs, CARMEN logs, the simulated world,
summaries and all-or-nothing output staging (:class:`Outputs`).

Experiment modules import from here and from :mod:`experiments.config`; the entry point
:mod:`experiments.run` imports them.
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
import numpy as np
from omegaconf import DictConfig, OmegaConf

from experiments.config import ConfigError
from jaxloc import filters, io, maps, metrics, sim
from jaxloc.motion import MissingOdometryMotionModel, OdometryMotionModel
from jaxloc.sensors import BeamModel, LikelihoodFieldModel, select_beams


def _instantiate(node: DictConfig, what: str):
    try:
        return hydra.utils.instantiate(node)
    except Exception as error:  # hydra wraps the constructor's ValueError
        cause = error.__cause__ or error
        raise ConfigError(f"{what}: {cause}") from None


def build_models(cfg: DictConfig):
    """The motion and sensor models of the ``motion`` and ``sensor`` ``_target_`` nodes."""
    motion = _instantiate(cfg.motion, "motion")
    sensor = _instantiate(cfg.sensor, "sensor")
    return motion, sensor


def build_filter(cfg: DictConfig, motion, sensor, global_localization: bool = False):
    """The particle filter of ``cfg.filter`` with ``cfg.recovery`` and ``cfg.kld`` where
    enabled; ``global_localization`` reports the heaviest mode instead of the mean."""
    recovery = None
    if cfg.recovery.enabled:
        try:
            recovery = filters.AugmentedMCL(
                alpha_slow=float(cfg.recovery.alpha_slow),
                alpha_fast=float(cfg.recovery.alpha_fast),
                max_injection=float(cfg.recovery.max_injection),
            )
        except ValueError as error:
            raise ConfigError(f"recovery: {error}") from None
    kld = None
    if cfg.kld.enabled:
        try:
            kld = filters.KLDSampling(
                epsilon=float(cfg.kld.epsilon),
                delta=float(cfg.kld.delta),
                bin_size=tuple(float(b) for b in cfg.kld.bin_size),
                min_particles=int(cfg.kld.min_particles),
            )
        except ValueError as error:
            raise ConfigError(f"kld: {error}") from None
    estimator = None
    if global_localization:
        # Multi-modal sets: report the heaviest mode, not the average of the modes.
        def estimator(particles, log_weights):
            return (
                filters.heaviest_cluster_mean(particles, log_weights),
                filters.weighted_covariance(particles, log_weights),
            )

    try:
        return filters.particle_filter(
            motion,
            sensor,
            resampler=cfg.filter.resampler,
            ess_threshold=float(cfg.filter.ess_threshold),
            recovery=recovery,
            kld=kld,
            estimator=estimator,
        )
    except ValueError as error:
        raise ConfigError(f"filter: {error}") from None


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


def tracking_particles(key, start_pose, num: int, std):
    """``num`` particles ``[num, 3]``: ``start_pose`` composed with Gaussian noise of ``std``
    (:func:`jaxloc.filters.gaussian_pose_particles`)."""
    return filters.gaussian_pose_particles(key, start_pose, num, std)


def data_root(cfg: DictConfig) -> str:
    """``cfg.data_root``, or the shared data folder next to the project, if it exists."""
    root = cfg.data_root or io.default_data_root()
    if not os.path.isdir(root):
        raise ConfigError(f"data_root {root!r} is not a folder (expected ../shared/data)")
    return root


def summarise(estimate, reference) -> dict:
    """:func:`jaxloc.metrics.tracking_summary` as plain floats."""
    return {k: float(v) for k, v in metrics.tracking_summary(estimate, reference).items()}


def global_summary(estimates, reference) -> dict:
    """``success_rate`` (converged by the end and staying) and ``median_steps_to_converge``."""
    steps = np.asarray(jax.vmap(metrics.convergence_step, in_axes=(0, None))(estimates, reference))
    success = steps >= 0
    return {
        "success_rate": float(success.mean()),
        "median_steps_to_converge": float(np.median(steps[success])) if success.any() else None,
        "steps_to_converge_per_seed": [int(s) for s in steps],
        "final_position_error_m_per_seed": [
            float(e)
            for e in np.asarray(metrics.position_errors(estimates[:, -1], reference[-1][None]))
        ],
    }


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
    """Pose tracking from ``start_pose`` (spread ``cfg.filter.init_std``), chunked."""
    key_init, key_run = jax.random.split(key)
    particles = tracking_particles(key_init, start_pose, num_particles, list(cfg.filter.init_std))
    state = pf.init(key_init, particles)
    return filters.run_chunked(
        pf,
        key_run,
        state,
        controls,
        observations,
        world,
        **chunk_options(cfg, label),
        snapshot_every=int(cfg.snapshot_every),
    )


def run_global(cfg, pf, key, controls, observations, world, num_seeds, num_particles, label):
    """Global localization of ``num_seeds`` filters batched with vmap, each started
    uniformly over the free space of ``world``, chunked."""
    batched = filters.batch_filter(pf)
    key_init, key_run = jax.random.split(key)
    init_keys = jax.random.split(key_init, num_seeds)
    particles = jax.vmap(lambda k: maps.sample_free_poses(k, world, num_particles))(init_keys)
    state = batched.init(init_keys, particles)
    return filters.run_chunked(
        batched, key_run, state, controls, observations, world, **chunk_options(cfg, label)
    )


def global_on_log(cfg, log, grid, num_seeds: int, label: str):
    """Batched global localization over a recorded log (``ranges``, ``beam_angles``,
    ``odometry_increments``); returns the chunked run, the sensor and the scans."""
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
    arguments.

    Example::

        simulate(keys, Constant((true_motion, true_beam)))   # jitted; receives the tuple
    """

    def __init__(self, tree):
        self.leaves, self.treedef = jax.tree_util.tree_flatten(tree)
        self._key = (
            self.treedef,
            tuple(
                (np.dtype(x.dtype).str, x.shape, np.asarray(x).tobytes())
                if isinstance(x, jax.Array | np.ndarray)
                else x
                for x in self.leaves
            ),
        )

    def __hash__(self):
        return hash(self._key)

    def __eq__(self, other):
        return isinstance(other, Constant) and self._key == other._key

    @property
    def value(self):
        return jax.tree_util.tree_unflatten(self.treedef, self.leaves)


jax.tree_util.register_pytree_node(Constant, lambda c: ((), c), lambda c, _: c.value)


def true_models(exp: DictConfig):
    """The "true" models that generate simulated data: the odometry motion model of
    ``exp.true_motion_alphas`` and the beam model of ``exp.true_beam``."""
    try:
        true_motion = OdometryMotionModel.create(alphas=list(exp.true_motion_alphas))
    except ValueError as error:
        raise ConfigError(f"experiment.true_motion_alphas: {error}") from None
    try:
        true_beam = BeamModel.create(**OmegaConf.to_container(exp.true_beam))
    except (TypeError, ValueError) as error:
        raise ConfigError(f"experiment.true_beam: {error}") from None
    return true_motion, true_beam


def simulated_world(exp: DictConfig, key_world):
    """The :func:`jaxloc.sim.indoor_world` of the options ``exp.world``."""
    try:
        return sim.build_indoor_world(key_world, **OmegaConf.to_container(exp.world))
    except ValueError as error:
        raise ConfigError(f"experiment.world: {error}") from None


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


def carmen_controls(cfg: DictConfig, log, motion):
    """Odometry controls for a log: increments, optionally with a seeded fraction of the
    scan gaps' odometry removed (``experiment.odometry_dropout``, a robustness study on
    development logs), and with the missing-odometry random walk when
    ``missing_odometry.enabled``. Returns ``(controls, motion_model, num_dropped)``."""
    dropout = float(cfg.experiment.get("odometry_dropout", 0.0))
    increments = np.array(log.odometry_increments)
    missing = np.array(log.odometry_missing, dtype=bool)
    dropped = np.random.default_rng(cfg.seed).random(len(increments)) < dropout
    dropped[0] = False
    increments[dropped] = 0.0
    missing |= dropped
    if not cfg.missing_odometry.enabled:
        return jnp.asarray(increments), motion, int(dropped.sum())
    if cfg.missing_odometry.constant_velocity:
        # Guess a missing increment as the last one that was read (constant velocity).
        last_read = np.maximum.accumulate(np.where(missing, 0, np.arange(len(missing))))
        increments = increments[last_read]
    try:
        wrapped = MissingOdometryMotionModel.create(motion, list(cfg.missing_odometry.walk_std))
    except ValueError as error:
        raise ConfigError(f"missing_odometry: {error}") from None
    return (jnp.asarray(increments), jnp.asarray(missing)), wrapped, int(dropped.sum())
