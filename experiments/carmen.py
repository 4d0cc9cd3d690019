"""Monte Carlo localization with a laser on recorded logs, three experiments of
``python -m experiments.run`` (the simulated world is :mod:`experiments.mcl`):

- ``carmen``: pose tracking on a CARMEN log (``dataset=NAME``) against its corrected poses;
- ``carmen_global``: global localization on a CARMEN log, seeds batched with vmap;
- ``wean``: global localization on a Wean Hall log (no ground truth: the seeds'
  agreement and the scans' fit to the map).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import jax
import numpy as np
from omegaconf import MISSING, DictConfig

from experiments.carmen_motion import carmen_motion, corridor_ranges
from experiments.common import (
    Outputs,
    build_filter,
    build_models,
    data_root,
    global_on_log,
    laser_observations,
    load_carmen,
    motion_source,
    prepare_sensor,
    run_tracking,
    summarise,
)
from experiments.config import (
    ConfigError,
    ExperimentConfig,
    register_experiment,
    require,
    rule,
)
from jaxloc import io, maps, metrics
from jaxloc.sensors import mean_endpoint_distances
from jaxloc.sim.log_faults import FAULT_MODES

# ------------------------------------------------------------------ schemas


@dataclass
class OdometryFaultsConfig:
    """``count`` stretches of ``length`` scans whose wheel increments are reversed
    (``mode: reverse``) or multiplied by ``scale`` (``mode: scale``)."""

    count: int = rule(ge=0)
    length: int = rule(ge=1)
    mode: str = MISSING
    scale: float = MISSING

    @staticmethod
    def validate(cfg: DictConfig, path: str) -> None:
        require(cfg.mode in FAULT_MODES, path, "mode", f"one of {', '.join(FAULT_MODES)}", cfg.mode)


@dataclass
class CorridorStretchesConfig:
    """``count`` stretches of ``length`` scans without the beams within
    ``half_width_deg`` of straight ahead and behind."""

    count: int = rule(ge=0)
    length: int = rule(ge=1)
    half_width_deg: float = rule(ge=0, le=90)


@dataclass
class CarmenExperiment(ExperimentConfig):
    """``experiment=carmen``: a seeded fraction of the scan gaps' odometry is removed,
    and optionally seeded stretches of faulty odometry and of corridor-like scans."""

    odometry_dropout: float = rule(ge=0, lt=1)
    odometry_faults: OdometryFaultsConfig = MISSING
    corridor_stretches: CorridorStretchesConfig = MISSING


@dataclass
class CarmenGlobalExperiment(ExperimentConfig):
    num_seeds: int = rule(ge=1)


@dataclass
class WeanExperiment(ExperimentConfig):
    """``experiment=wean``: ``log`` names ``robotdataN.log``; a seed counts as converged
    once its particle spread stays below ``converged_spread_m``."""

    log: str = MISSING
    num_seeds: int = rule(ge=1)
    converged_spread_m: float = rule(gt=0)


# ------------------------------------------------------------------ experiments


def carmen_experiment(cfg: DictConfig, out: Outputs) -> dict:
    from jaxloc import plotting

    source = motion_source(cfg)
    log, grid = load_carmen(cfg)
    motion, sensor = build_models(cfg)
    ranges, corridor_steps = corridor_ranges(cfg, log)
    observations = laser_observations(ranges, log.beam_angles, cfg, sensor)
    sensor = prepare_sensor(sensor, grid)
    moved = carmen_motion(cfg, log, motion, ranges)
    controls, motion, dropped = moved.controls, moved.motion, moved.num_dropped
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
    if source != "wheel":
        result["motion_source"] = source
    if corridor_steps:
        result["corridor_steps"] = corridor_steps
    result.update(moved.stats)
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
    errors, headings = metrics.per_run_errors(estimate[None], log.poses)  # [1, T]
    plotting.plot_errors(errors, headings, out.path("errors.png"), f"{cfg.dataset} tracking errors")
    return result


def carmen_global_experiment(cfg: DictConfig, out: Outputs) -> dict:
    from jaxloc import plotting

    log, grid = load_carmen(cfg)
    num_seeds = int(cfg.experiment.num_seeds)
    found, _, _ = global_on_log(cfg, log, grid, num_seeds, f"global {cfg.dataset}")
    estimates = np.moveaxis(found.infos.mean, 1, 0)
    result = metrics.global_localization_summary(estimates, log.poses)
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
        labels=[f"seed {i}" for i in range(num_seeds)],
    )
    plotting.plot_global_errors(
        estimates, log.poses, out.path("errors.png"), f"{cfg.dataset} global localization"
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
    spreads = metrics.position_spread(np.moveaxis(found.infos.covariance, 1, 0))  # [B, T]
    # Consistency with the map: mean distance from the final scan's end points to the nearest wall.
    last_scan = jax.tree_util.tree_map(lambda x: x[-1], observations)
    fit = mean_endpoint_distances(grid, estimates[:, -1], last_scan, sensor.laser_pose)
    result = {
        "log": exp.log,
        "steps": int(log.ranges.shape[0]),
        "num_particles": int(cfg.num_particles),
        "num_seeds": num_seeds,
        # Seeds agreeing with each other (within 0.5 m, to the end) is the convergence
        # evidence without ground truth; the particle spread is reported as well.
        **metrics.agreement_summary(estimates, spreads, float(exp.converged_spread_m)),
        "final_endpoint_distance_m_per_seed": [float(d) for d in fit],
        "wall_time_s": found.wall_time_s,
        "compile_time_s": found.compile_time_s,
    }
    io.write_tum(out.path("trajectory_estimate.tum"), log.timestamps, estimates[0])
    plotting.plot_trajectories(
        grid,
        out.path("trajectories.png"),
        estimates=estimates,
        title=f"Wean {exp.log}",
        labels=[f"seed {i}" for i in range(num_seeds)],
    )
    return result


register_experiment("carmen", CarmenExperiment, carmen_experiment)
register_experiment("carmen_global", CarmenGlobalExperiment, carmen_global_experiment)
register_experiment("wean", WeanExperiment, wean_experiment)
