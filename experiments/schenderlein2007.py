"""``experiment=schenderlein2007``: visual MCL on gradient-orientation histograms vs odometry.

A simulated reproduction of Schenderlein, Debes, Koenig & Gross, "Appearance-based
visual localisation in outdoor environments with an omnidirectional camera" (2007): a
campus mapped by reference panoramas on a lattice, seeded drives seen under a lighting
change and with people hiding part of the view, tracked by visual MCL
(:class:`jaxloc.sensors.AppearanceModel`) against odometry alone; then ``tau`` and the
rank weights learned on separate training drives. The setup, the library calls, the
numbers and their discussion are in ``papers/schenderlein2007/README.md``.

Run: ``python -m experiments.run experiment=schenderlein2007``. ``metrics.json``:
``by_occlusion`` (per occlusion level: visual MCL and odometry errors, means over time
and runs), ``by_occlusion_all_segments``, ``by_occlusion_interpolated``,
``lighting_change`` (``on`` / ``off``), ``calibration``, ``rotation_heading_error_deg``,
``runs_below_paper_rule`` (paired per-run comparisons with the hand-set 3-of-6 rule),
sizes and timings. Plots ``errors_over_time.png``, ``trajectories.png`` and TUM
trajectories of run 0.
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
    rule,
)
from jaxloc import calibration, filters, geometry, io, metrics, sim
from jaxloc.batching import Stages, progress_bar
from jaxloc.filters import Soft
from jaxloc.motion import OdometryMotionModel
from jaxloc.sensors import AppearanceModel, VisualMap, column_histograms, nearest_reference_headings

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
        segments, where = cfg.features.segments, key_path(path, "features.segments")
        for name, value, bad, sign in (
            ("camera.width", cfg.camera.width, cfg.camera.width < segments, ">="),
            ("sensor.k", cfg.sensor.k, cfg.sensor.k > segments, "<="),
        ):
            if bad:
                raise ConfigError(
                    f"{key_path(path, name)} must be {sign} {where} ({segments}), got {value}"
                )
        if len(set(cfg.occlusions)) != len(cfg.occlusions):
            occlusions = list(cfg.occlusions)
            raise ConfigError(f"{key_path(path, 'occlusions')} must be distinct, got {occlusions}")


# ------------------------------------------------------------------ steps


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


def _render(world, poses, exp):
    """Panoramas ``[*P, H, W, 3]`` at poses ``[*P, 3]``."""
    size = (exp.camera.height, exp.camera.width)
    panoramas = sim.render_views(world, poses.reshape(-1, 3), *size, batch_size=_CHUNK)
    return panoramas.reshape(poses.shape[:-1] + panoramas.shape[1:])


def _averaged(table: dict) -> dict:
    names = ("mcl_position_error_m", "mcl_heading_error_deg")
    return {name: float(np.mean([row[name] for row in table.values()])) for name in names}


@jax.jit
def _rotation_errors(observations, truth, world):
    """Heading error (deg) of :func:`nearest_reference_headings` at the true positions;
    ``[F]`` from ``[F, W, bins]``, ``[F, 3]``."""
    estimate = nearest_reference_headings(world, observations, truth[:, :2], window=3)
    return jnp.degrees(jnp.abs(geometry.angle_difference(estimate, truth[:, 2])))


# ------------------------------------------------------------------ the experiment


def schenderlein2007_experiment(cfg: DictConfig, out: Outputs) -> dict:
    exp, began = cfg.experiment, time.perf_counter()
    models, occlusions, runs, steps = _sensors(exp), list(exp.occlusions), exp.runs, exp.steps
    # The filter's motion model is fixed for the study: compile-time constants of the
    # tracking program (Constant), which every sensor model below shares.
    motion = Constant(_motion(exp.filter.alphas, "filter"))
    pf = filters.particle_filter(motion, models["paper"], "systematic", exp.filter.ess_threshold)
    optional = (exp.interpolated, exp.calibration.enabled, exp.rotation_estimate)
    bar = progress_bar(6 + sum(optional), "schenderlein2007", bool(cfg.progress))
    stage = Stages(bar)
    key = jax.random.key(cfg.seed)
    key_world, key_map, key_test, key_train, key_light, key_observe, key_filter, key_fit = (
        jax.random.fold_in(key, i) for i in range(8)
    )

    with stage("world and map"):  # the campus and its visual map (the map day)
        with config_errors("experiment.world / map", (TypeError, ValueError)):
            scene = sim.building_world(key_world, **OmegaConf.to_container(exp.world))
            poses = sim.lattice_reference_poses(key_map, scene, exp.map.spacing, exp.map.clearance)
        if poses.shape[0] < 2:
            raise ConfigError("experiment.map: fewer than 2 free reference places; lower spacing")
        panoramas = _render(scene.world, poses, exp)
        visual_map = VisualMap.create(poses, panoramas, exp.features.bins, exp.features.segments)

    with stage("drives and panoramas"):
        lanes = sim.lane_lattice(scene, exp.tour.spacing, exp.tour.clearance)
        truth, increments = _drives(cfg, key_test, lanes, runs, steps, stream=0)
        run_world = sim.turn_sun(scene.world, exp.lighting_change.sun_rotation_deg)
        sample = jax.vmap(
            functools.partial(sim.sample_lighting, strength=exp.lighting_change.strength)
        )
        conditions = {"on": sample(jax.random.split(key_light, runs))}
        conditions["off"] = sim.unchanged_lighting(runs)
        panoramas = {"on": _render(run_world, truth, exp), "off": _render(scene.world, truth, exp)}
    with stage("query features"):
        histograms = functools.partial(column_histograms, bins=exp.features.bins)

        def observe(key, views, condition, levels):  # -> [L, B, T, W, bins]
            return sim.paired_revisit_features(
                key, views, condition, levels, exp.noise_std, histograms,
                exp.lighting_change.num_shadows, _CHUNK,
            )  # fmt: skip

        observations = {  # the same people and noise, light on and off
            light: observe(key_observe, panoramas[light], conditions[light], occlusions)
            for light in ("on", "off")
        }
        del panoramas
        pairs = zip(np.asarray(truth), np.asarray(increments), strict=True)
        odometry = np.stack([io.chain_increments(t[0], u) for t, u in pairs])

    filter_keys = jax.random.split(key_filter, runs)

    def run_filter(model, observed):  # observed [C, B, T, W, bins] -> estimates [C, B, T, 3]
        tracked = filters.track_conditions(
            pf.replace(sensor_model=model), filter_keys, truth[:, 0], increments, observed,
            visual_map, cfg.num_particles, exp.filter.init_std,
        )  # fmt: skip
        return np.asarray(tracked)

    def table(estimates):
        return metrics.pose_statistics_by_level(occlusions, estimates, truth, odometry, LOST_RUN_M)

    k_of = f"{exp.sensor.k} of {exp.features.segments}"
    with stage(f"visual MCL, {k_of}"):
        # Separate calls of one shape: the other models below reuse the compiled filter.
        estimates = {"on": run_filter(models["paper"], observations["on"])}
        estimates["off"] = run_filter(models["paper"], observations["off"])
    with stage("visual MCL, all segments"):
        estimates["all"] = run_filter(models["all"], observations["on"])
    by_occlusion = table(estimates["on"])
    result = {
        "by_occlusion": by_occlusion,
        "by_occlusion_all_segments": table(estimates["all"]),
        "lighting_change": {"on": by_occlusion, "off": table(estimates["off"])},
    }
    below_rule = functools.partial(metrics.paired_runs_below, reference=by_occlusion)
    below = result["runs_below_paper_rule"] = {
        "all_segments": below_rule(result["by_occlusion_all_segments"]),
        "same_light": below_rule(result["lighting_change"]["off"]),
    }
    if exp.interpolated:
        with stage("visual MCL, interpolated"):
            interpolated = run_filter(models["interpolated"], observations["on"])
            result["by_occlusion_interpolated"] = table(interpolated)
            below["interpolated"] = below_rule(result["by_occlusion_interpolated"])

    if exp.calibration.enabled:
        with stage("calibration"):
            start, settings = time.perf_counter(), exp.calibration
            drives = _drives(cfg, key_train, lanes, settings.runs, settings.steps, stream=1)
            cycled = [occlusions[run % len(occlusions)] for run in range(settings.runs)]
            train_observations = observe(  # the occlusion levels cycled over the drives
                jax.random.fold_in(key_observe, 1),
                _render(run_world, drives[0], exp),
                sample(jax.random.split(jax.random.fold_in(key_light, 1), settings.runs)),
                [jnp.asarray(cycled)],
            )[0]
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
            learned_model = calibrated.fit.params
            estimates["learned"] = run_filter(learned_model, observations["on"])
            learned = table(estimates["learned"])
            below["learned"] = below_rule(learned)
            result["calibration"] = {
                "loss": settings.loss.value,
                "loss_description": calibration.DRIVE_LOSSES[settings.loss.value],
                "hand_set": {"by_occlusion": by_occlusion, **_averaged(by_occlusion)},
                "learned": {"by_occlusion": learned, **_averaged(learned)},
                "hand_set_temperature": float(models["paper"].temperature),
                "learned_temperature": float(learned_model.temperature),
                "hand_set_segment_weights": np.asarray(models["paper"].segment_weights).tolist(),
                "learned_segment_weights": np.asarray(learned_model.segment_weights).tolist(),
                **calibrated.summary("hand_set"),
                "training_runs": settings.runs,
                "training_steps": settings.steps,
                "wall_time_s": time.perf_counter() - start,
            }

    if exp.rotation_estimate:
        with stage("heading from rotation"):
            flat_truth, shape = truth.reshape(-1, 3), (-1, exp.camera.width, exp.features.bins)
            result["rotation_heading_error_deg"] = {
                str(float(level)): float(
                    jnp.mean(_rotation_errors(o.reshape(shape), flat_truth, visual_map))
                )
                for level, o in zip(occlusions, observations["on"], strict=True)
            }

    with stage("plots"):
        labels = {
            "on": f"visual MCL, {k_of} segments",
            "all": f"visual MCL, all {exp.features.segments}",
            "learned": "visual MCL, learned tau and weights",
        }
        curves = {labels[name]: estimates[name] for name in labels if name in estimates}
        _plots(out, exp, scene, visual_map, truth, odometry, curves)
    bar.close()
    path_lengths = np.sum(np.linalg.norm(np.diff(np.asarray(truth)[..., :2], axis=1), axis=-1), 1)
    result.update(
        world="building_world (outdoor campus)",
        area_m=[float(v) for v in np.ptp(np.asarray(scene.region_boxes).reshape(-1, 2), axis=0)],
        num_references=int(visual_map.num_references),
        reference_spacing_m=exp.map.spacing,
        runs=runs,
        steps=steps,
        run_length_m=float(path_lengths.mean()),
        num_particles=cfg.num_particles,
        occlusions=occlusions,
        paper_gps_odometry_position_error_m=PAPER_GPS_ODOMETRY_ERROR_M,
        lost_run_threshold_m=LOST_RUN_M,
        stage_wall_time_s=stage.times,
        wall_time_s=time.perf_counter() - began,
    )
    return result


def _plots(out, exp, scene, visual_map, truth, odometry, estimates: dict) -> None:
    """Mean position error against time per occlusion level and filter (``estimates``:
    ``{label: [L, B, T, 3]}``), run 0 over the campus, and run 0's TUM trajectories."""
    from jaxloc import plotting

    times, occlusions = np.arange(exp.steps) * exp.dt, list(exp.occlusions)
    errors = {"odometry only": metrics.host_pose_errors(odometry, truth)[0].mean(0)[None]}
    errors |= {name: metrics.host_pose_errors(e, truth)[0].mean(1) for name, e in estimates.items()}
    styles = dict(zip(errors, ("C1-", "C0-", "C2-", "C3-"), strict=False))
    panels = [
        {"x": times, "series": {n: (e[min(i, len(e) - 1)], styles[n]) for n, e in errors.items()},
         "xlabel": f"time [s] ({100 * level:.0f} % occluded, lighting changed)",
         "ylabel": "mean position error over runs [m]", "log_y": True,
         "hline": (PAPER_GPS_ODOMETRY_ERROR_M, "paper GPS/odometry mean")}
        for i, level in enumerate(occlusions)
    ]  # fmt: skip
    plotting.plot_line_panels(out.path("errors_over_time.png"), panels)
    main = next(iter(estimates.values()))
    tracks = {f"visual MCL, {100 * occlusions[i]:.0f} % occluded": main[i, 0] for i in (0, -1)}
    title = "run 0: visual MCL (particle mean) vs odometry, lighting changed"
    references, path = np.asarray(visual_map.poses), out.path("trajectories.png")
    plotting.plot_scene_trajectories(
        path, scene, np.asarray(truth[0]), odometry[0], tracks, references, title
    )
    for name, poses in (("truth", truth[0]), ("estimate", main[0, 0]), ("odometry", odometry[0])):
        io.write_tum(out.path(f"trajectory_{name}.tum"), times, np.asarray(poses))


register_experiment("schenderlein2007", Schenderlein2007Experiment, schenderlein2007_experiment)
