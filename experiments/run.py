"""jaxloc experiments (hydra): ``python -m experiments.run [experiment=NAME] [key=value ...]``.

Experiments: ``default`` (simulated world: tracking + global localization),
``carmen`` (tracking on a CARMEN log, ``dataset=NAME``), ``carmen_global``
(global localization on a CARMEN log, seeds batched with vmap), ``wean``
(global localization on a Wean Hall log). Each writes ``config.yaml``,
``metrics.json``, TUM trajectories and PNG plots into hydra's run folder, all or
nothing: files are staged and moved into place at the end, ``metrics.json`` last.
This module is thin: it builds objects from the config and calls ``jaxloc``.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import sys
import tempfile
import time

import hydra
import jax
import jax.numpy as jnp
import numpy as np
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, ListConfig, OmegaConf

from jaxloc import filters, geometry, io, maps, metrics, sim
from jaxloc.motion import MissingOdometryMotionModel, OdometryMotionModel
from jaxloc.sensors import BeamModel, LikelihoodFieldModel, beam_endpoints, select_beams

EXPERIMENTS = (
    "default",
    "carmen",
    "carmen_global",
    "wean",
    "calibrate_beam",
    "calibrate_carmen",
    "montecarlo",
    "blaer2002",
    "schenderlein2007",
    "olszewski",
    "ble_aoa",
    "kumar2014",
)


class ConfigError(ValueError):
    """A bad configuration value or input file, reported as one line."""


# ------------------------------------------------------------------ building blocks


def _instantiate(node: DictConfig, what: str):
    try:
        return hydra.utils.instantiate(node)
    except Exception as error:  # hydra wraps the constructor's ValueError
        cause = error.__cause__ or error
        raise ConfigError(f"{what}: {cause}") from None


def positive_int(value, name: str) -> int:
    """``value`` if it is an integer >= 1 (not a bool), else a one-line ConfigError."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ConfigError(f"{name} must be a positive integer, got {value!r}")
    return value


def bounded_number(value, where: str, low=None, high=None, low_open=False) -> float:
    """``value`` as a finite float in ``[low, high]`` (``(low, high]`` with ``low_open``;
    ``None`` leaves a side open), else a one-line ConfigError naming ``where``."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{where} must be a number, got {value!r}")
    value = float(value)
    bad_low = low is not None and (value <= low if low_open else value < low)
    bad_high = high is not None and value > high
    if not math.isfinite(value) or bad_low or bad_high:
        left = "(" if low_open else "["
        low_text = "-inf" if low is None else f"{low:g}"
        high_text = "inf" if high is None else f"{high:g}"
        raise ConfigError(f"{where} must be in {left}{low_text}, {high_text}], got {value}")
    return value


def config_node(exp: DictConfig, name: str, path: str = "experiment") -> DictConfig:
    """``exp[name]`` if it is a mapping, else a one-line ConfigError naming ``path.name``."""
    node = exp.get(name)
    if not isinstance(node, DictConfig):
        raise ConfigError(f"{path}.{name} is missing or not a mapping")
    return node


def config_number(node, name: str, path: str, low=None, high=None, low_open=False) -> float:
    """:func:`bounded_number` of ``node[name]``, named ``path.name`` in the error."""
    return bounded_number(node.get(name), f"{path}.{name}", low, high, low_open)


def config_int(node, name: str, path: str) -> int:
    """:func:`positive_int` of ``node[name]``, named ``path.name`` in the error."""
    return positive_int(node.get(name), f"{path}.{name}")


def config_list(
    node, name: str, path: str, low=None, high=None, low_open=False, length=None
) -> list[float]:
    """``node[name]`` as a non-empty list of bounded numbers (``length`` of them if given)."""
    value = node.get(name)
    if not isinstance(value, list | tuple | ListConfig) or len(value) == 0:
        raise ConfigError(f"{path}.{name} must be a non-empty list of numbers, got {value!r}")
    if length is not None and len(value) != length:
        raise ConfigError(f"{path}.{name} must have {length} numbers, got {list(value)}")
    return [
        bounded_number(v, f"{path}.{name}[{i}]", low, high, low_open) for i, v in enumerate(value)
    ]


def check_top_level(cfg: DictConfig) -> None:
    """Validate the top-level overrides (the contract): seed, num_particles, max_beams."""
    for key in ("num_particles", "max_beams", "chunk_size"):
        positive_int(cfg[key], key)
    if not isinstance(cfg.snapshot_every, int) or cfg.snapshot_every < 0:
        raise ConfigError(f"snapshot_every must be an integer >= 0, got {cfg.snapshot_every!r}")
    if not isinstance(cfg.seed, int):
        raise ConfigError(f"seed must be an integer, got {cfg.seed!r}")
    if cfg.experiment.name not in EXPERIMENTS:
        raise ConfigError(
            f"unknown experiment {cfg.experiment.name!r}; known: {', '.join(EXPERIMENTS)}"
        )
    if not 0.0 < float(cfg.filter.ess_threshold) <= 1.0:
        raise ConfigError(f"filter.ess_threshold must be in (0, 1], got {cfg.filter.ess_threshold}")
    if len(cfg.filter.init_std) != 3 or any(float(s) < 0 for s in cfg.filter.init_std):
        raise ConfigError(
            f"filter.init_std must be 3 non-negative numbers, got {cfg.filter.init_std}"
        )


def build_models(cfg: DictConfig):
    motion = _instantiate(cfg.motion, "motion")
    sensor = _instantiate(cfg.sensor, "sensor")
    return motion, sensor


def build_filter(cfg: DictConfig, motion, sensor, global_localization: bool = False):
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
    noise = jax.random.normal(key, (num, 3)) * jnp.asarray(std, jnp.float32)[None, :]
    return geometry.compose(jnp.asarray(start_pose, jnp.float32)[None, :], noise)


def data_root(cfg: DictConfig) -> str:
    root = cfg.data_root or io.default_data_root()
    if not os.path.isdir(root):
        raise ConfigError(f"data_root {root!r} is not a folder (expected ../shared/data)")
    return root


def summarise(estimate, reference) -> dict:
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
    """Stage files in a temporary folder; :meth:`commit` moves them into the run folder."""

    def __init__(self, run_dir: str):
        self.run_dir = run_dir
        os.makedirs(run_dir, exist_ok=True)
        self.staging = tempfile.mkdtemp(prefix=".staging-", dir=run_dir)

    def path(self, name: str) -> str:
        return os.path.join(self.staging, name)

    def write_json(self, name: str, payload: dict) -> None:
        with open(self.path(name), "w") as handle:
            json.dump(payload, handle, indent=2, sort_keys=True)

    def commit(self) -> None:
        names = sorted(os.listdir(self.staging), key=lambda n: n == "metrics.json")
        for name in names:
            os.replace(os.path.join(self.staging, name), os.path.join(self.run_dir, name))
        os.rmdir(self.staging)

    def discard(self) -> None:
        shutil.rmtree(self.staging, ignore_errors=True)


# ------------------------------------------------------------------ experiments


def _chunk_options(cfg, label: str) -> dict:
    return {"chunk_size": int(cfg.chunk_size), "progress": bool(cfg.progress), "description": label}


def run_tracking(cfg, pf, key, start_pose, controls, observations, world, num_particles, label):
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
        **_chunk_options(cfg, label),
        snapshot_every=int(cfg.snapshot_every),
    )


def run_global(cfg, pf, key, controls, observations, world, num_seeds, num_particles, label):
    batched = filters.batch_filter(pf)
    key_init, key_run = jax.random.split(key)
    init_keys = jax.random.split(key_init, num_seeds)
    particles = jax.vmap(lambda k: maps.sample_free_poses(k, world, num_particles))(init_keys)
    state = batched.init(init_keys, particles)
    return filters.run_chunked(
        batched, key_run, state, controls, observations, world, **_chunk_options(cfg, label)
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


def simulate_world(exp: DictConfig, key_world, key_odom, key_scan):
    """The simulated world of ``exp.world`` and one tour of it with the "true" models
    ``exp.true_motion_alphas`` and ``exp.true_beam``: grid, true poses ``[T, 3]``,
    noisy odometry increments ``[T, 3]``, scans ``[T, B]``, beam angles ``[B]``."""
    world = jax.jit(lambda k: sim.indoor_world(k, **OmegaConf.to_container(exp.world)))(key_world)
    path_length = float(jnp.sum(jnp.linalg.norm(jnp.diff(world.waypoints, axis=0), axis=1)))
    num_steps = int(path_length / (exp.speed * exp.dt)) + 1
    truth = sim.waypoint_trajectory(world.waypoints, num_steps, exp.speed, exp.dt)
    try:
        true_motion = OdometryMotionModel.create(alphas=list(exp.true_motion_alphas))
    except ValueError as error:
        raise ConfigError(f"experiment.true_motion_alphas: {error}") from None
    increments = sim.noisy_odometry(key_odom, truth, true_motion)
    beam_angles = sim.laser_beam_angles(positive_int(exp.num_beams, "experiment.num_beams"))
    try:
        true_beam = BeamModel.create(**OmegaConf.to_container(exp.true_beam))
    except (TypeError, ValueError) as error:
        raise ConfigError(f"experiment.true_beam: {error}") from None
    ranges = sim.simulate_scans(key_scan, truth, world.grid, beam_angles, true_beam)
    return world.grid, truth, increments, ranges, beam_angles


def default_experiment(cfg: DictConfig, out: Outputs) -> dict:
    from jaxloc import plotting

    exp = cfg.experiment
    key = jax.random.key(cfg.seed)
    key_world, key_odom, key_scan, key_track, key_global = jax.random.split(key, 5)
    grid, truth, increments, ranges, beam_angles = simulate_world(
        exp, key_world, key_odom, key_scan
    )
    num_steps = int(truth.shape[0])

    motion, sensor = build_models(cfg)
    observations = laser_observations(ranges, beam_angles, cfg, sensor)
    sensor = prepare_sensor(sensor, grid)
    pf = build_filter(cfg, motion, sensor)
    tracked = run_tracking(
        cfg, pf, key_track, truth[0], increments, observations, grid, cfg.num_particles, "tracking"
    )
    estimate = tracked.infos.mean
    result = summarise(estimate, truth)
    odometry = np.asarray(io.chain_increments(np.asarray(truth[0]), np.asarray(increments)))
    result.update(
        steps=num_steps,
        num_particles=int(cfg.num_particles),
        wall_time_s=tracked.wall_time_s,
        compile_time_s=tracked.compile_time_s,
        odometry_position_rmse_m=summarise(odometry, truth)["position_rmse_m"],
        log_evidence=float(tracked.state.log_evidence),
    )

    global_cfg = OmegaConf.merge(cfg, {"recovery": {"enabled": True}})
    pf_global = build_filter(global_cfg, motion, sensor, global_localization=True)
    found = run_global(
        cfg,
        pf_global,
        key_global,
        increments,
        observations,
        grid,
        int(exp.global_seeds),
        int(exp.global_num_particles),
        "global",
    )
    global_estimates = np.moveaxis(found.infos.mean, 1, 0)  # [B, T, 3]
    result["global"] = global_summary(global_estimates, np.asarray(truth))
    result["global"].update(
        num_particles=int(exp.global_num_particles),
        num_seeds=int(exp.global_seeds),
        wall_time_s=found.wall_time_s,
        compile_time_s=found.compile_time_s,
    )
    result["success_rate"] = result["global"]["success_rate"]
    result["median_steps_to_converge"] = result["global"]["median_steps_to_converge"]

    # Kidnapping: the filter believes the robot starts where it really is half-way
    # through the tour; augmented MCL must notice and re-localize it.
    kidnap = {}
    wrong_start = truth[num_steps // 2]
    for label, use_recovery in (("with_recovery", True), ("without_recovery", False)):
        kidnap_cfg = OmegaConf.merge(cfg, {"recovery": {"enabled": use_recovery}})
        pf_kidnap = build_filter(kidnap_cfg, motion, sensor)
        kidnapped = run_tracking(
            cfg,
            pf_kidnap,
            key_track,
            wrong_start,
            increments,
            observations,
            grid,
            cfg.num_particles,
            f"kidnapped ({label.replace('_', ' ')})",
        )
        step = int(metrics.convergence_step(kidnapped.infos.mean, truth))
        kidnap[label] = {"recovered": step >= 0, "steps_to_recover": step if step >= 0 else None}
    kidnap["start_error_m"] = float(jnp.linalg.norm(wrong_start[:2] - truth[0, :2]))
    result["kidnap"] = kidnap

    times = np.arange(num_steps) * float(exp.dt)
    io.write_tum(out.path("trajectory_estimate.tum"), times, np.asarray(estimate))
    io.write_tum(out.path("trajectory_truth.tum"), times, np.asarray(truth))
    plotting.plot_trajectories(
        grid,
        out.path("tracking.png"),
        truth=np.asarray(truth),
        estimates=np.asarray(estimate),
        odometry=odometry,
        snapshots=tracked.snapshots,
        title=f"simulated world, tracking: RMSE {result['position_rmse_m']:.3f} m",
    )
    plotting.plot_trajectories(
        grid,
        out.path("global.png"),
        truth=np.asarray(truth),
        estimates=global_estimates,
        title=f"global localization: success {result['success_rate']:.2f}",
    )
    errors = np.asarray(
        jax.vmap(metrics.position_errors, in_axes=(0, None))(global_estimates, truth)
    )
    headings = np.degrees(
        np.asarray(jax.vmap(metrics.heading_errors, in_axes=(0, None))(global_estimates, truth))
    )
    plotting.plot_errors(
        errors, headings, out.path("global_errors.png"), "global localization errors"
    )
    return result


def _load_carmen(cfg: DictConfig):
    try:
        log_path, map_path = io.carmen_paths(cfg.dataset, data_root(cfg))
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
    if not 0.0 <= dropout < 1.0:
        raise ConfigError(f"experiment.odometry_dropout must be in [0, 1), got {dropout}")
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


def carmen_experiment(cfg: DictConfig, out: Outputs) -> dict:
    from jaxloc import plotting

    log, grid = _load_carmen(cfg)
    motion, sensor = build_models(cfg)
    observations = laser_observations(log.ranges, log.beam_angles, cfg, sensor)
    sensor = prepare_sensor(sensor, grid)
    controls, motion, dropped = carmen_controls(cfg, log, motion)
    pf = build_filter(cfg, motion, sensor)
    tracked = run_tracking(
        cfg,
        pf,
        jax.random.key(cfg.seed),
        log.poses[0],
        controls,
        observations,
        grid,
        cfg.num_particles,
        f"carmen {cfg.dataset}",
    )
    estimate = tracked.infos.mean
    result = summarise(estimate, log.poses)
    result.update(
        dataset=cfg.dataset,
        steps=int(log.num_scans),
        num_particles=int(cfg.num_particles),
        wall_time_s=tracked.wall_time_s,
        compile_time_s=tracked.compile_time_s,
        odometry_position_rmse_m=summarise(log.odometry, log.poses)["position_rmse_m"],
        degenerate_steps=int(np.sum(tracked.infos.degenerate)),
        odometry_missing_steps=int(np.sum(log.odometry_missing)),
        odometry_dropped_steps=dropped,
        log_evidence=float(tracked.state.log_evidence),
    )
    io.write_tum(out.path("trajectory_estimate.tum"), log.timestamps, np.asarray(estimate))
    io.write_tum(out.path("trajectory_truth.tum"), log.timestamps, log.poses)
    io.write_tum(out.path("trajectory_odometry.tum"), log.timestamps, log.odometry)
    plotting.plot_trajectories(
        grid,
        out.path("trajectories.png"),
        truth=log.poses,
        estimates=np.asarray(estimate),
        odometry=log.odometry,
        snapshots=tracked.snapshots,
        title=f"{cfg.dataset}: position RMSE {result['position_rmse_m']:.3f} m",
    )
    plotting.plot_errors(
        np.asarray(metrics.position_errors(estimate, log.poses)),
        np.degrees(np.asarray(metrics.heading_errors(estimate, log.poses))),
        out.path("errors.png"),
        f"{cfg.dataset} tracking errors",
    )
    return result


def carmen_global_experiment(cfg: DictConfig, out: Outputs) -> dict:
    from jaxloc import plotting

    log, grid = _load_carmen(cfg)
    num_seeds = int(cfg.experiment.num_seeds)
    found, _, _ = global_on_log(cfg, log, grid, num_seeds, f"global {cfg.dataset}")
    estimates = np.moveaxis(found.infos.mean, 1, 0)
    result = global_summary(estimates, log.poses)
    per_seed = [summarise(e, log.poses) for e in estimates]
    result.update(
        dataset=cfg.dataset,
        steps=int(log.num_scans),
        num_particles=int(cfg.num_particles),
        num_seeds=num_seeds,
        wall_time_s=found.wall_time_s,
        compile_time_s=found.compile_time_s,
        # Tracking-style metrics of the first seed, for the same keys as `carmen`.
        **per_seed[0],
        position_rmse_m_per_seed=[s["position_rmse_m"] for s in per_seed],
    )
    io.write_tum(out.path("trajectory_estimate.tum"), log.timestamps, estimates[0])
    io.write_tum(out.path("trajectory_truth.tum"), log.timestamps, log.poses)
    plotting.plot_trajectories(
        grid,
        out.path("trajectories.png"),
        truth=log.poses,
        estimates=estimates,
        title=f"{cfg.dataset} global: success {result['success_rate']:.2f}",
    )
    errors = np.asarray(jax.vmap(metrics.position_errors, in_axes=(0, None))(estimates, log.poses))
    headings = np.degrees(
        np.asarray(jax.vmap(metrics.heading_errors, in_axes=(0, None))(estimates, log.poses))
    )
    plotting.plot_errors(
        errors, headings, out.path("errors.png"), f"{cfg.dataset} global localization"
    )
    return result


def wean_experiment(cfg: DictConfig, out: Outputs) -> dict:
    from jaxloc import plotting

    exp = cfg.experiment
    root = os.path.join(data_root(cfg), "wean")
    try:
        wean_map = io.load_wean_map(os.path.join(root, "wean.dat.gz"))
        log = io.load_wean_log(os.path.join(root, f"{exp.log}.log"))
    except ValueError as error:
        raise ConfigError(str(error)) from None
    grid = maps.OccupancyGrid.create(io.wean_to_ros_data(wean_map), wean_map.resolution)
    num_seeds = int(exp.num_seeds)
    found, sensor, observations = global_on_log(cfg, log, grid, num_seeds, f"wean {exp.log}")
    estimates = np.moveaxis(found.infos.mean, 1, 0)  # [B, T, 3]
    spread = np.sqrt(
        np.trace(np.moveaxis(found.infos.covariance, 1, 0)[..., :2, :2], axis1=-2, axis2=-1)
    )
    converged = spread <= float(exp.converged_spread_m)
    steps = np.asarray(jax.vmap(metrics.first_step_staying)(jnp.asarray(converged)))
    final = estimates[:, -1]
    agree = np.linalg.norm(final[:, None, :2] - final[None, :, :2], axis=-1)
    # Consistency with the map: mean distance from the final scan's end points to the nearest wall.
    last_scan = jax.tree_util.tree_map(lambda x: x[-1], observations)
    sensor_poses = geometry.compose(jnp.asarray(final), jnp.asarray(sensor.laser_pose)[None, :])
    ends = beam_endpoints(
        sensor_poses, jnp.where(last_scan.mask, last_scan.ranges, 0.0), last_scan.beam_angles
    )
    distance = np.asarray(maps.lookup_distance(grid, ends))
    mask = np.asarray(last_scan.mask)
    result = {
        "log": exp.log,
        "steps": int(log.ranges.shape[0]),
        "num_particles": int(cfg.num_particles),
        "num_seeds": num_seeds,
        # Seeds agreeing with each other (within 0.5 m, to the end) is the convergence
        # evidence without ground truth; the particle spread is reported as well.
        "steps_to_agreement": int(metrics.agreement_step(jnp.asarray(estimates))),
        "steps_to_agreement_1m": int(metrics.agreement_step(jnp.asarray(estimates), 1.0)),
        "converged_fraction": float((steps >= 0).mean()),
        "median_steps_to_converge": float(np.median(steps[steps >= 0]))
        if (steps >= 0).any()
        else None,
        "steps_to_converge_per_seed": [int(s) for s in steps],
        "final_spread_m_per_seed": [float(s) for s in spread[:, -1]],
        "final_seed_disagreement_m": float(agree.max()),
        "final_endpoint_distance_m_per_seed": [float(d[mask].mean()) for d in distance],
        "wall_time_s": found.wall_time_s,
        "compile_time_s": found.compile_time_s,
    }
    io.write_tum(out.path("trajectory_estimate.tum"), log.timestamps, estimates[0])
    plotting.plot_trajectories(
        grid, out.path("trajectories.png"), estimates=estimates, title=f"Wean {exp.log}"
    )
    return result


RUNNERS = {
    "default": default_experiment,
    "carmen": carmen_experiment,
    "carmen_global": carmen_global_experiment,
    "wean": wean_experiment,
}


def _lazy(module: str, function: str):
    """A runner imported on first use (those modules import this one)."""

    def runner(cfg, out):
        import importlib

        return getattr(importlib.import_module(module), function)(cfg, out)

    return runner


RUNNERS.update(
    calibrate_beam=_lazy("experiments.calibration", "calibrate_beam_experiment"),
    calibrate_carmen=_lazy("experiments.calibrate_carmen", "calibrate_carmen_experiment"),
    montecarlo=_lazy("experiments.montecarlo", "montecarlo_experiment"),
    blaer2002=_lazy("experiments.blaer2002", "blaer2002_experiment"),
    schenderlein2007=_lazy("experiments.schenderlein2007", "schenderlein2007_experiment"),
    olszewski=_lazy("experiments.olszewski", "olszewski_experiment"),
    ble_aoa=_lazy("experiments.ble_aoa", "ble_aoa_experiment"),
    kumar2014=_lazy("experiments.kumar2014", "kumar2014_experiment"),
)


def print_summary(name: str, result: dict, run_dir: str) -> None:
    print(f"\njaxloc experiment {name!r} -> {run_dir}")
    for key in sorted(result):
        value = result[key]
        if isinstance(value, dict):
            for sub in sorted(value):
                if not isinstance(value[sub], list):
                    print(f"  {key}.{sub:<32} {value[sub]}")
        elif not isinstance(value, list):
            shown = f"{value:.4f}" if isinstance(value, float) else value
            print(f"  {key:<36} {shown}")


@hydra.main(version_base=None, config_path="../configs", config_name="config")
def main(cfg: DictConfig) -> None:
    run_dir = HydraConfig.get().runtime.output_dir
    out = None
    try:
        check_top_level(cfg)
        out = Outputs(run_dir)
        start = time.perf_counter()
        result = RUNNERS[cfg.experiment.name](cfg, out)
        result["total_time_s"] = time.perf_counter() - start
        result["experiment"] = cfg.experiment.name
        result["seed"] = int(cfg.seed)
        for key, value in list(result.items()):
            if isinstance(value, float) and not math.isfinite(value):
                result[key] = None
        with open(out.path("config.yaml"), "w") as handle:
            handle.write(OmegaConf.to_yaml(cfg, resolve=True))
        out.write_json("metrics.json", result)
        out.commit()
        print_summary(cfg.experiment.name, result, run_dir)
    except ConfigError as error:
        if out is not None:
            out.discard()
        sys.exit(f"jaxloc: error: {error}")
    except BaseException:
        if out is not None:
            out.discard()
        raise


if __name__ == "__main__":
    # ``python -m experiments.run`` runs this file as ``__main__``; the experiment
    # modules import ``experiments.run``, which must be this module (one ConfigError).
    sys.modules.setdefault("experiments.run", sys.modules[__name__])
    main()
