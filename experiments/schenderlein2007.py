"""``experiment=schenderlein2007``: visual MCL on gradient-orientation histograms vs odometry.

A simulated reproduction of Schenderlein, Debes, Koenig & Gross, "Appearance-based
visual localisation in outdoor environments with an omnidirectional camera" (2007): a
campus mapped by reference panoramas on a lattice, seeded drives seen under a lighting
change and with people hiding part of the view, tracked by visual MCL
(:class:`jaxloc.sensors.AppearanceModel`) against odometry alone; then ``tau`` and the
rank weights learned on separate training drives. Setup, library calls, numbers and
discussion: ``papers/schenderlein2007/README.md``.

Run: ``python -m experiments.run experiment=schenderlein2007``. ``metrics.json``:
``by_occlusion`` (per occlusion level: visual MCL and odometry errors), its variants
``by_occlusion_all_segments`` / ``_interpolated``, ``lighting_change`` (``on`` / ``off``),
``calibration``, ``rotation_heading_error_deg``, ``runs_below_paper_rule`` (paired per-run
comparisons with the 3-of-6 rule), sizes and timings. Plots ``errors_over_time.png``,
``trajectories.png``; TUM trajectories of run 0.
"""

from __future__ import annotations

import enum
import functools
import math
import time
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax
from omegaconf import MISSING, DictConfig, OmegaConf

from experiments.common import Constant, Outputs
from experiments.config import (
    ConfigError,
    ExperimentConfig,
    config_errors,
    key_path,
    register_experiment,
    require,
    rule,
)
from jaxloc import calibration, filters, io, metrics, plotting, sensors, sim
from jaxloc.batching import Stages, progress_bar
from jaxloc.filters import Soft
from jaxloc.motion import OdometryMotionModel
from jaxloc.sensors import AppearanceModel, VisualMap

__all__ = ["Schenderlein2007Experiment", "schenderlein2007_experiment"]

PAPER_GPS_ODOMETRY_ERROR_M = 2.54
LOST_RUN_M = 5.0  # a run whose mean position error is above this has lost track
_CHUNK = 100  # frames per call: one compiled shape for every batch size


# ------------------------------------------------------------------ schema


CalibrationLoss = enum.Enum("CalibrationLoss", {name: name for name in calibration.DRIVE_LOSSES})


@dataclass
class CameraConfig:
    height: int = rule(ge=3)
    width: int = rule(ge=1)


@dataclass
class FeaturesConfig:
    bins: int = rule(ge=1)
    segments: int = rule(ge=1)


@dataclass
class Lattice:
    spacing: float = rule(gt=0)
    clearance: float = rule(ge=0)


@dataclass
class TourConfig(Lattice):
    straight_probability: float = rule(ge=0, le=1)


@dataclass
class OdometryConfig:
    alphas: list[float] = MISSING  # OdometryMotionModel.create checks them
    scale_error: float = rule(ge=-0.5, le=0.5)
    heading_drift_deg_per_m: float = rule()


@dataclass
class LightingChangeConfig:
    sun_rotation_deg: float = rule()
    strength: float = rule(ge=0)
    num_shadows: int = rule(ge=0)


@dataclass
class SensorConfig:  # AppearanceModel.create checks the values
    temperature: float = MISSING
    k: int = rule(ge=1)
    bandwidth: float = MISSING
    num_neighbours: int = MISSING


@dataclass
class TrackingFilterConfig:
    alphas: list[float] = MISSING  # OdometryMotionModel.create checks them
    init_std: list[float] = rule(ge=0, length=3)
    ess_threshold: float = rule(gt=0, le=1)


@dataclass
class CalibrationConfig:
    enabled: bool = MISSING
    loss: CalibrationLoss = MISSING
    runs: int = rule(ge=1)
    steps: int = rule(ge=2)
    iterations: int = rule(ge=1)
    learning_rate: float = rule(gt=0)
    candidates: int = rule(ge=1)
    candidate_std: list[float] = rule(ge=0, length=3)
    num_particles: int = rule(ge=1)
    soft_alpha: float = rule(gt=0, le=1)


@dataclass
class Schenderlein2007Experiment(ExperimentConfig):
    """``experiment=schenderlein2007`` (``world``: :func:`jaxloc.sim.building_world`'s
    arguments, checked there)."""

    world: dict[str, Any] = MISSING
    camera: CameraConfig = MISSING
    features: FeaturesConfig = MISSING
    map: Lattice = MISSING
    runs: int = rule(ge=1)
    steps: int = rule(ge=2)
    speed: float = rule(gt=0)
    dt: float = rule(gt=0)
    tour: TourConfig = MISSING
    odometry: OdometryConfig = MISSING
    lighting_change: LightingChangeConfig = MISSING
    occlusions: list[float] = rule(ge=0, le=1, min_length=1)
    noise_std: float = rule(ge=0)
    sensor: SensorConfig = MISSING
    filter: TrackingFilterConfig = MISSING
    interpolated: bool = MISSING
    rotation_estimate: bool = MISSING
    calibration: CalibrationConfig = MISSING

    @staticmethod
    def validate(cfg: DictConfig, path: str) -> None:
        width, segments = cfg.camera.width, cfg.features.segments
        where = f"{key_path(path, 'features.segments')} ({segments})"
        require(width >= segments, path, "camera.width", f">= {where}", width)
        distinct = len(set(cfg.occlusions)) == len(cfg.occlusions)
        require(distinct, path, "occlusions", "distinct", cfg.occlusions)


def _motion(alphas, section: str) -> OdometryMotionModel:
    with config_errors(f"experiment.{section}.alphas"):
        return OdometryMotionModel.create(alphas=list(alphas))


def _sensors(exp) -> dict:
    """The hand-set model (``k`` of ``segments``), all segments, and the interpolated one."""
    sensor, segments = exp.sensor, exp.features.segments
    every = sensor.temperature * segments / sensor.k
    with config_errors("experiment.sensor"):
        return {
            "paper": AppearanceModel.create(sensor.temperature, sensor.k, segments),
            "all": AppearanceModel.create(every, segments, segments),
            "interpolated": AppearanceModel.create(
                sensor.temperature, sensor.k, segments, interpolate=True,
                bandwidth=sensor.bandwidth, num_neighbours=sensor.num_neighbours,
            ),
        }  # fmt: skip


def _drives(cfg, key, lanes, num_runs: int, num_steps: int, stream: int):
    """True poses and drifting odometry increments ``[B, T, 3]`` of seeded lane drives."""
    exp = cfg.experiment
    motion, drift = _motion(exp.odometry.alphas, "odometry"), exp.odometry.heading_drift_deg_per_m
    with config_errors("experiment.tour"):
        return sim.lane_drives(
            key, (cfg.seed, stream), lanes, num_runs, num_steps, exp.speed, exp.dt,
            exp.tour.straight_probability, motion, exp.odometry.scale_error, math.radians(drift),
        )  # fmt: skip


def schenderlein2007_experiment(cfg: DictConfig, out: Outputs) -> dict:
    exp, began = cfg.experiment, time.perf_counter()
    models, occlusions, runs, steps = _sensors(exp), list(exp.occlusions), exp.runs, exp.steps
    # The motion model is fixed: compile-time constants of the filter every sensor model shares.
    motion = Constant(_motion(exp.filter.alphas, "filter"))
    pf = filters.particle_filter(motion, models["paper"], "systematic", exp.filter.ess_threshold)
    optional = (exp.interpolated, exp.calibration.enabled, exp.rotation_estimate)
    stage = Stages(progress_bar(6 + sum(optional), "schenderlein2007", bool(cfg.progress)))
    keys = (jax.random.fold_in(jax.random.key(cfg.seed), i) for i in range(8))
    key_world, key_map, key_test, key_train, key_light, key_observe, key_filter, key_fit = keys

    with stage("world and map"):  # the campus and its visual map (the map day)
        with config_errors("experiment.world / map", (TypeError, ValueError)):
            scene = sim.building_world(key_world, **OmegaConf.to_container(exp.world))
            poses = sim.lattice_reference_poses(key_map, scene, exp.map.spacing, exp.map.clearance)
        if poses.shape[0] < 2:
            raise ConfigError("experiment.map: fewer than 2 free reference places; lower spacing")
        render = functools.partial(  # (world, poses [*P, 3]) -> panoramas [*P, H, W, 3]
            sim.render_drive_views, height=exp.camera.height, width=exp.camera.width,
            batch_size=_CHUNK,
        )  # fmt: skip
        panoramas = render(scene.world, poses)
        visual_map = VisualMap.create(poses, panoramas, exp.features.bins, exp.features.segments)

    with stage("drives and panoramas"):
        lanes = sim.lane_lattice(scene, exp.tour.spacing, exp.tour.clearance)
        truth, increments = _drives(cfg, key_test, lanes, runs, steps, stream=0)
        run_world = sim.turn_sun(scene.world, exp.lighting_change.sun_rotation_deg)
        panoramas = {"on": render(run_world, truth), "off": render(scene.world, truth)}
    with stage("query features"):
        lighting = functools.partial(sim.drive_lighting, strength=exp.lighting_change.strength)
        observe = functools.partial(  # (key, panoramas, conditions, levels) -> [L, B, T, W, bins]
            sim.paired_revisit_features, noise_std=exp.noise_std,
            feature=functools.partial(sensors.column_histograms, bins=exp.features.bins),
            num_shadows=exp.lighting_change.num_shadows, batch_size=_CHUNK,
        )  # fmt: skip
        observations = {  # the same people and noise, light on and off
            "on": observe(key_observe, panoramas["on"], lighting(key_light, runs), occlusions),
            "off": observe(key_observe, panoramas["off"], sim.unchanged_lighting(runs), occlusions),
        }
        del panoramas
        pairs = zip(np.asarray(truth), np.asarray(increments), strict=True)
        odometry = np.stack([io.chain_increments(t[0], u) for t, u in pairs])

    def run_filter(model, observed):  # observed [C, B, T, W, bins] -> estimates [C, B, T, 3]
        return np.asarray(filters.track_conditions(
            pf.replace(sensor_model=model), jax.random.split(key_filter, runs), truth[:, 0],
            increments, observed, visual_map, cfg.num_particles, exp.filter.init_std,
        ))  # fmt: skip

    def table(estimates):
        return metrics.pose_statistics_by_level(occlusions, estimates, truth, odometry, LOST_RUN_M)

    with stage(f"visual MCL, {exp.sensor.k} of {exp.features.segments}"):
        # Separate calls of one shape: the other models below reuse the compiled filter.
        estimates = {"on": run_filter(models["paper"], observations["on"])}
        estimates["same_light"] = run_filter(models["paper"], observations["off"])
    with stage("visual MCL, all segments"):
        estimates["all_segments"] = run_filter(models["all"], observations["on"])
    tables = {name: table(poses) for name, poses in estimates.items()}
    result = {
        "by_occlusion": tables["on"],
        "by_occlusion_all_segments": tables["all_segments"],
        "lighting_change": {"on": tables["on"], "off": tables["same_light"]},
    }
    if exp.interpolated:
        with stage("visual MCL, interpolated"):
            tables["interpolated"] = table(run_filter(models["interpolated"], observations["on"]))
            result["by_occlusion_interpolated"] = tables["interpolated"]

    if exp.calibration.enabled:
        with stage("calibration"):
            start, settings = time.perf_counter(), exp.calibration
            drives = _drives(cfg, key_train, lanes, settings.runs, settings.steps, stream=1)
            cycled = [occlusions[run % len(occlusions)] for run in range(settings.runs)]
            train_observations = observe(  # the occlusion levels cycled over the drives
                jax.random.fold_in(key_observe, 1), render(run_world, drives[0]),
                lighting(jax.random.fold_in(key_light, 1), settings.runs), [jnp.asarray(cycled)],
            )[0]  # fmt: skip
            train = calibration.TrackingDrives(
                visual_map, _motion(exp.filter.alphas, "filter"), Soft(settings.soft_alpha),
                settings.num_particles, tuple(exp.filter.init_std), drives[0][:, 0], drives[1],
                train_observations, drives[0],
            )  # fmt: skip
            calibrated = calibration.fit_on_drives(
                models["paper"], train, settings.loss.value, optax.adam(settings.learning_rate),
                settings.iterations, key_fit, num_candidates=settings.candidates,
                candidate_std=settings.candidate_std, progress=bool(cfg.progress),
                trainable=("log_temperature", "segment_logits"),
                description=f"schenderlein2007 calibration ({settings.loss.value})",
            )  # fmt: skip
            compared = {"hand_set": models["paper"], "learned": calibrated.fit.params}
            estimates["learned"] = run_filter(compared["learned"], observations["on"])
            tables["learned"] = table(estimates["learned"])
            result["calibration"] = {
                "loss": settings.loss.value,
                "loss_description": calibration.DRIVE_LOSSES[settings.loss.value],
                **{
                    name: {"by_occlusion": tables[key], **metrics.mean_over_levels(tables[key])}
                    for name, key in (("hand_set", "on"), ("learned", "learned"))
                },
                **calibration.parameter_values(compared, ("temperature", "segment_weights")),
                **calibrated.summary("hand_set"),
                "training_runs": settings.runs,
                "training_steps": settings.steps,
                "wall_time_s": time.perf_counter() - start,
            }

    result["runs_below_paper_rule"] = {  # paired runs: the same drives, noise and filter keys
        name: metrics.paired_runs_below(tables[name], tables["on"])
        for name in ("all_segments", "same_light", "interpolated", "learned")
        if name in tables
    }
    if exp.rotation_estimate:
        with stage("heading from rotation"):
            errors = functools.partial(sensors.nearest_reference_heading_errors, visual_map)
            result["rotation_heading_error_deg"] = {
                str(float(level)): float(jnp.mean(errors(columns, truth).ravel()))
                for level, columns in zip(occlusions, observations["on"], strict=True)
            }

    with stage("plots"):  # errors against time per level; run 0 over the campus, as TUM too
        labels = {
            "on": f"visual MCL, {exp.sensor.k} of {exp.features.segments} segments",
            "all_segments": f"visual MCL, all {exp.features.segments}",
            "learned": "visual MCL, learned tau and weights",
        }
        curves = {labels[name]: estimates[name] for name in labels if name in estimates}
        times, main = np.arange(steps) * exp.dt, estimates["on"]
        plotting.plot_level_error_curves(
            out.path("errors_over_time.png"), times, truth, {"odometry only": odometry, **curves},
            [f"time [s] ({100 * level:.0f} % occluded, lighting changed)" for level in occlusions],
            ("C1-", "C0-", "C2-", "C3-"), (PAPER_GPS_ODOMETRY_ERROR_M, "paper GPS/odometry mean"),
        )  # fmt: skip
        plotting.plot_scene_trajectories(
            out.path("trajectories.png"), scene, np.asarray(truth[0]), odometry[0],
            {f"visual MCL, {100 * occlusions[i]:.0f} % occluded": main[i, 0] for i in (0, -1)},
            np.asarray(visual_map.poses),
            "run 0: visual MCL (particle mean) vs odometry, lighting changed",
        )  # fmt: skip
        run_0 = {"truth": truth[0], "estimate": main[0, 0], "odometry": odometry[0]}
        for name, poses in run_0.items():
            io.write_tum(out.path(f"trajectory_{name}.tum"), times, np.asarray(poses))
    stage.bar.close()
    path_lengths = np.sum(np.linalg.norm(np.diff(np.asarray(truth)[..., :2], axis=1), axis=-1), 1)
    result.update(
        world="building_world (outdoor campus)", num_references=int(visual_map.num_references),
        area_m=[float(v) for v in np.ptp(np.asarray(scene.region_boxes).reshape(-1, 2), axis=0)],
        reference_spacing_m=exp.map.spacing, runs=runs, steps=steps, occlusions=occlusions,
        run_length_m=float(path_lengths.mean()), num_particles=cfg.num_particles,
        paper_gps_odometry_position_error_m=PAPER_GPS_ODOMETRY_ERROR_M,
        lost_run_threshold_m=LOST_RUN_M, stage_wall_time_s=stage.times,
        wall_time_s=time.perf_counter() - began,
    )  # fmt: skip
    return result


register_experiment("schenderlein2007", Schenderlein2007Experiment, schenderlein2007_experiment)
