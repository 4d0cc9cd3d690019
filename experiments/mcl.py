"""``experiment=default`` of ``python -m experiments.run``: Monte Carlo localization with
a laser in a simulated indoor world; pose tracking, global localization over several
seeds, and a kidnapping with and without augmented MCL. The experiments on recorded laser
logs are in :mod:`experiments.carmen`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from omegaconf import MISSING, DictConfig, OmegaConf

from experiments.common import (
    Outputs,
    build_filter,
    build_models,
    laser_observations,
    prepare_sensor,
    run_global,
    run_tracking,
    simulate_world,
    summarise,
)
from experiments.config import ExperimentConfig, register_experiment, rule
from jaxloc import io, metrics

# ------------------------------------------------------------------ schema


@dataclass
class DefaultExperiment(ExperimentConfig):
    """``experiment=default``: the simulated world (``jaxloc.sim.indoor_world`` checks
    ``world``), one tour of it, and the "true" models that generate the data."""

    world: dict[str, Any] = MISSING
    speed: float = rule(gt=0)
    dt: float = rule(gt=0)
    num_beams: int = rule(ge=1)
    true_motion_alphas: list[float] = MISSING  # OdometryMotionModel.create checks them
    true_beam: dict[str, Any] = MISSING  # BeamModel.create checks it
    global_seeds: int = rule(ge=1)
    global_num_particles: int = rule(ge=1)


# ------------------------------------------------------------------ experiments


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
    result["global"] = metrics.global_localization_summary(global_estimates, np.asarray(truth))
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
    kidnap, kidnap_runs = {}, {}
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
        kidnap_runs[label.replace("_", " ")] = (
            np.asarray(kidnapped.infos.mean),
            np.asarray(kidnapped.infos.num_injected) if use_recovery else None,
            step,
        )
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
        labels=[f"seed {i}" for i in range(len(global_estimates))],
    )
    plotting.plot_global_errors(
        global_estimates, truth, out.path("global_errors.png"), "global localization errors"
    )
    plotting.plot_kidnapping(
        grid,
        out.path("kidnapping.png"),
        np.asarray(truth),
        kidnap_runs,
        np.asarray(wrong_start),
        threshold=metrics.DIVERGED_THRESHOLD_M,
        title=(
            f"kidnapped robot: the filters start {kidnap['start_error_m']:.1f} m from the "
            "true start (with and without augmented MCL)"
        ),
    )
    return result


register_experiment("default", DefaultExperiment, default_experiment)
