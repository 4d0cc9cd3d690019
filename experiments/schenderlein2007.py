"""``experiment=schenderlein2007``: visual MCL on gradient-orientation histograms vs odometry.

A simulated reproduction of Schenderlein, Debes, Koenig & Gross, "Appearance-based
visual localisation in outdoor environments with an omnidirectional camera" (2007;
ALGORITHMS.md section 3). An outdoor campus (:func:`jaxloc.sim.building_world`) is
mapped by a reference panorama at every free point of a ``map.spacing`` lattice, at
random headings under the world's own light (:class:`jaxloc.sensors.VisualMap`). Seeded
drives on lanes between the reference rows (:func:`jaxloc.sim.lane_drive`) give the true
poses and drifting odometry; their panoramas are seen with or without a lighting change
(the sun turned, a per-run :func:`jaxloc.sim.sample_lighting` condition, fresh shadows
each frame), people hiding a fraction of the bearings, and camera noise
(:func:`jaxloc.sim.revisit_view`). Visual MCL (odometry motion model, systematic
resampling, the :class:`jaxloc.sensors.AppearanceModel`: the ``k`` smallest segment
distances, all segments with ``tau`` scaled by ``segments / k``, or kernel-interpolated)
tracks from the known start with the particle mean as estimate, against odometry alone;
every condition uses the same filter randomness. ``tau`` and the rank weights are then
learned (:func:`jaxloc.calibration.fit`, Adam) on separate training drives by
:func:`jaxloc.calibration.candidate_nll` (``likelihood``) or
:func:`jaxloc.calibration.tracking_loss` (``tracking``), and the heading is read off each
query with :func:`jaxloc.sensors.estimate_rotation` at the nearest reference.

``metrics.json``: ``by_occlusion`` (lighting change on, ``k`` of ``segments``; per level
``mcl_position_error_m``, ``mcl_heading_error_deg``, ``odometry_position_error_m``, ...,
means over time and runs), ``by_occlusion_all_segments``, ``by_occlusion_interpolated``,
``lighting_change`` (``on`` / ``off``), ``calibration`` (``hand_set`` / ``learned``,
``learned_temperature``, ``learned_segment_weights``, ``training_losses``),
``rotation_heading_error_deg``, sizes and timings. Plots ``errors_over_time.png`` and
``trajectories.png`` (run 0), and TUM trajectories of run 0.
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

from experiments.common import Outputs, tracking_particles
from experiments.config import ConfigError, ExperimentConfig, key_path, register_experiment, rule
from jaxloc import calibration, filters, geometry, io, metrics, sim
from jaxloc.batching import map_batched, merge_static, progress_bar, split_static
from jaxloc.filters import Soft
from jaxloc.motion import OdometryMotionModel
from jaxloc.sensors import AppearanceModel, VisualMap, column_histograms, estimate_rotation

__all__ = ["Schenderlein2007Experiment", "schenderlein2007_experiment"]

PAPER_GPS_ODOMETRY_ERROR_M = 2.54
_CHUNK = 100  # frames per call: one compiled shape for every batch size
_LOSS_DESCRIPTIONS = {
    "likelihood": "measurement likelihood at the known poses of the training drives, "
    "normalised over candidate poses around them",
    "tracking": "tracking loss through the filter (soft resampling) on the training drives",
}


# ------------------------------------------------------------------ schema


class CalibrationLoss(enum.Enum):
    likelihood = "likelihood"
    tracking = "tracking"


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


# ------------------------------------------------------------------ jitted pieces


@functools.partial(jax.jit, static_argnames=("alphas", "num_particles", "init_std", "ess"))
def _track(model, keys, starts, increments, observations, world, *, alphas, **options):
    """Particle means ``[B, T, 3]`` of visual MCL from the known starts ``[B, 3]``; the
    motion model's ``alphas`` are static (four numbers of the compiled filter)."""
    motion = OdometryMotionModel.create(alphas=alphas)
    pf = filters.particle_filter(motion, model, "systematic", ess_threshold=options["ess"])

    def one(key, start, run_increments, run_observations):
        key_init, key_run = jax.random.split(key)
        particles = tracking_particles(
            key_init, start, options["num_particles"], options["init_std"]
        )
        state = pf.init(key_init, particles)
        _, infos, _ = filters.run(pf, key_run, state, run_increments, run_observations, world)
        return infos.mean

    return jax.vmap(one)(keys, starts, increments, observations)


def _likelihood_loss(model, data):
    world, observations, poses, candidates = data
    return calibration.candidate_nll(model, observations, poses, candidates, world)


def _tracking_loss(model, data, key):
    world, motion, resampler, num_particles, init_std, starts, increments, observed, truth = data

    def one(run_key, start, run_increments, run_observations, reference):
        particles = tracking_particles(run_key, start, num_particles, init_std)
        return calibration.tracking_loss(
            motion,
            model,
            run_key,
            particles,
            run_increments,
            run_observations,
            reference,
            world,
            resampler,
        )

    keys = jax.random.split(key, starts.shape[0])
    return jnp.mean(jax.vmap(one)(keys, starts, increments, observed, truth))


@functools.partial(jax.jit, static_argnums=(0, 1))
def _evaluate(loss_fn, static, model, arrays, *key):
    """``loss_fn(model, data, *key)`` with ``data`` split by :func:`split_static`."""
    return loss_fn(model, merge_static(arrays, static), *key)


@jax.jit
def _rotation_errors(observations, truth, world):
    """Heading error (deg) of reference heading + :func:`estimate_rotation` at the
    reference nearest to the true position; ``[F]`` from ``[F, W, bins]``, ``[F, 3]``."""
    nearest = world.nearest(truth[:, :2])
    turns = jax.vmap(lambda q, r: estimate_rotation(q, r, window=3))(
        observations, world.column_histograms[nearest]
    )
    estimate = world.poses[nearest, 2] + turns
    return jnp.degrees(jnp.abs(geometry.angle_difference(estimate, truth[:, 2])))


# ------------------------------------------------------------------ steps


def _render(world, poses, exp):
    """Panoramas ``[*P, H, W, 3]`` at poses ``[*P, 3]``."""
    size = (exp.camera.height, exp.camera.width)
    panoramas = map_batched(
        sim.render_panoramas,
        world,
        poses.reshape(-1, 3),
        *size,
        in_axes=(None, 0, None, None),
        batch_size=_CHUNK,
        method="loop",
        vectorized=True,
        jit=False,
    )
    return panoramas.reshape(poses.shape[:-1] + panoramas.shape[1:])


def _drives(cfg, key, lanes, num_runs: int, num_steps: int, stream: int):
    """True poses and drifting odometry increments ``[B, T, 3]`` of seeded lane drives."""
    exp = cfg.experiment
    motion = _motion(exp.odometry.alphas, "odometry")
    try:
        return sim.lane_drives(
            key,
            (cfg.seed, stream),
            lanes,
            num_runs,
            num_steps,
            exp.speed,
            exp.dt,
            exp.tour.straight_probability,
            motion,
            exp.odometry.scale_error,
            math.radians(exp.odometry.heading_drift_deg_per_m),
        )
    except ValueError as error:
        raise ConfigError(f"experiment.tour: {error}") from None


def _motion(alphas, section: str) -> OdometryMotionModel:
    try:
        return OdometryMotionModel.create(alphas=list(alphas))
    except ValueError as error:
        raise ConfigError(f"experiment.{section}.alphas: {error}") from None


def _sensors(exp) -> dict:
    """The hand-set model (``k`` of ``segments``), all segments, and the interpolated one."""
    sensor, segments = exp.sensor, exp.features.segments
    every = sensor.temperature * segments / sensor.k
    try:
        return {
            "paper": AppearanceModel.create(sensor.temperature, sensor.k, segments),
            "all": AppearanceModel.create(every, segments, segments),
            "interpolated": AppearanceModel.create(
                sensor.temperature,
                sensor.k,
                segments,
                interpolate=True,
                bandwidth=sensor.bandwidth,
                num_neighbours=sensor.num_neighbours,
            ),
        }
    except ValueError as error:
        raise ConfigError(f"experiment.sensor: {error}") from None


def _by_occlusion(occlusions, estimates, truth, odometry) -> dict:
    """``{str(level): {...}}`` from estimates ``[L, B, T, 3]`` (means over runs and time)."""
    odometry_position, odometry_heading = metrics.host_pose_errors(odometry, truth)
    table = {}
    for level, estimate in zip(occlusions, estimates, strict=True):
        position, heading = metrics.host_pose_errors(estimate, truth)
        stats = metrics.run_error_statistics(position)
        table[str(float(level))] = {
            "mcl_position_error_m": stats["mean"],
            "mcl_heading_error_deg": float(heading.mean()),
            "odometry_position_error_m": float(odometry_position.mean()),
            "odometry_heading_error_deg": float(odometry_heading.mean()),
            "mcl_final_position_error_m": stats["final_mean"],
            "mcl_position_error_p95_m": stats["p95"],
            "mcl_position_error_m_sem": stats["sem"],
            "mcl_position_error_m_per_run": stats["per_run"],
        }
    return table


def _averaged(table: dict) -> dict:
    names = ("mcl_position_error_m", "mcl_heading_error_deg")
    return {name: float(np.mean([row[name] for row in table.values()])) for name in names}


def _calibrate(cfg, start_model, world, train, key):
    """Learn ``tau`` and the rank weights on the training drives ``train`` = (starts,
    increments, observations, truth) by ``calibration.loss``; report both losses of the
    hand-set and the learned model (the tracking loss averaged over 16 filter keys not
    used in training, with its standard error)."""
    settings, exp = cfg.experiment.calibration, cfg.experiment
    starts, increments, observations, truth = train
    key_candidates, key_fit, key_evaluate = jax.random.split(key, 3)
    frames = truth.reshape(-1, 3)
    noise = jax.random.normal(key_candidates, (frames.shape[0], settings.candidates, 3))
    std = jnp.asarray(list(settings.candidate_std), noise.dtype).reshape(1, 1, 3)
    candidates = geometry.compose(frames[:, None, :], noise * std)
    flat = observations.reshape((-1,) + observations.shape[2:])
    motion = _motion(exp.filter.alphas, "filter")
    losses = {
        "likelihood": (_likelihood_loss, (world, flat, frames, candidates)),
        "tracking": (
            _tracking_loss,
            (
                world,
                motion,
                Soft(settings.soft_alpha),
                settings.num_particles,
                tuple(exp.filter.init_std),
                starts,
                increments,
                observations,
                truth,
            ),
        ),
    }
    loss = settings.loss.value
    fitted = calibration.fit(
        start_model,
        *losses[loss],
        optax.adam(settings.learning_rate),
        settings.iterations,
        key=key_fit if loss == "tracking" else None,
        trainable=("log_temperature", "segment_logits"),
        progress=bool(cfg.progress),
        description=f"schenderlein2007 calibration ({loss})",
    )
    likelihood, tracking = (split_static(losses[name][1]) for name in ("likelihood", "tracking"))
    keys = [jax.random.fold_in(key_evaluate, i) for i in range(16)]
    evaluated = {}
    for name, model in (("hand_set", start_model), ("learned", fitted.params)):
        tracked = [
            float(_evaluate(_tracking_loss, tracking[1], model, tracking[0], k)) for k in keys
        ]
        evaluated[name] = {
            "likelihood_nll": float(
                _evaluate(_likelihood_loss, likelihood[1], model, likelihood[0])
            ),
            "tracking_loss_m2": float(np.mean(tracked)),
            "tracking_loss_m2_sem": float(np.std(tracked, ddof=1) / 4.0),
        }
    return fitted, evaluated


# ------------------------------------------------------------------ the experiment


def schenderlein2007_experiment(cfg: DictConfig, out: Outputs) -> dict:
    exp, began = cfg.experiment, time.perf_counter()
    models, occlusions, runs, steps = _sensors(exp), list(exp.occlusions), exp.runs, exp.steps
    _motion(exp.filter.alphas, "filter")
    optional = (exp.interpolated, exp.calibration.enabled, exp.rotation_estimate)
    bar = progress_bar(6 + sum(optional), "schenderlein2007", bool(cfg.progress))
    stage_times, current = {}, {}

    def stage(text):
        bar.set_postfix(stage=text)
        current.update(name=text, start=time.perf_counter())

    def done():
        stage_times[current["name"]] = time.perf_counter() - current["start"]
        bar.update(1)

    key = jax.random.key(cfg.seed)
    key_world, key_map, key_test, key_train, key_light, key_observe, key_filter, key_fit = (
        jax.random.fold_in(key, i) for i in range(8)
    )

    stage("world and map")  # the campus and its visual map (the map day)
    try:
        scene = sim.building_world(key_world, **OmegaConf.to_container(exp.world))
        positions = sim.free_grid_positions(scene, exp.map.spacing, exp.map.clearance)
    except (TypeError, ValueError) as error:
        raise ConfigError(f"experiment.world / map: {error}") from None
    if positions.shape[0] < 2:
        raise ConfigError("experiment.map: fewer than 2 free reference places; lower map.spacing")
    headings = jax.random.uniform(key_map, (positions.shape[0], 1), minval=-math.pi, maxval=math.pi)
    poses = jnp.concatenate([positions, headings], axis=1)
    visual_map = VisualMap.create(
        poses, _render(scene.world, poses, exp), exp.features.bins, exp.features.segments
    )
    done()

    stage("drives and panoramas")
    lanes = sim.lane_lattice(scene, exp.tour.spacing, exp.tour.clearance)
    truth, increments = _drives(cfg, key_test, lanes, runs, steps, stream=0)
    run_world = sim.turn_sun(scene.world, exp.lighting_change.sun_rotation_deg)
    sample = jax.vmap(functools.partial(sim.sample_lighting, strength=exp.lighting_change.strength))
    changed = sample(jax.random.split(key_light, runs))
    conditions = {
        "on": changed,
        "off": sim.LightingCondition(
            jnp.ones_like(changed.gain), jnp.ones_like(changed.cast), jnp.zeros_like(changed.gain)
        ),
    }
    panoramas = {"on": _render(run_world, truth, exp), "off": _render(scene.world, truth, exp)}
    done()
    stage("query features")
    histograms = functools.partial(column_histograms, bins=exp.features.bins)

    def observe(keys, views, occlusion, condition):  # -> [B, T, W, bins]
        return sim.revisit_features(
            keys,
            views,
            condition,
            occlusion,
            exp.noise_std,
            histograms,
            exp.lighting_change.num_shadows,
            _CHUNK,
        )

    frame_keys = jax.random.split(key_observe, (runs, steps))
    observations = {  # [L, B, T, W, bins] each: the same people and noise, light on and off
        light: jnp.stack(
            [observe(frame_keys, panoramas[light], o, conditions[light]) for o in occlusions]
        )
        for light in ("on", "off")
    }
    del panoramas
    odometry = np.stack(
        [
            io.chain_increments(np.asarray(t[0]), np.asarray(u))
            for t, u in zip(truth, increments, strict=True)
        ]
    )
    done()

    filter_keys = jax.random.split(key_filter, runs)
    options = dict(
        alphas=tuple(exp.filter.alphas),
        num_particles=cfg.num_particles,
        init_std=tuple(exp.filter.init_std),
        ess=exp.filter.ess_threshold,
    )

    def run_filter(model, observed):  # observed [C, B, T, W, bins] -> estimates [C, B, T, 3]
        count = observed.shape[0]
        estimates = _track(
            model,
            filter_keys[jnp.tile(jnp.arange(runs), count)],
            jnp.tile(truth[:, 0], (count, 1)),
            jnp.tile(increments, (count, 1, 1)),
            observed.reshape((count * runs,) + observed.shape[2:]),
            visual_map,
            **options,
        )
        return np.asarray(estimates).reshape((count, runs) + estimates.shape[1:])

    def table(estimates):
        return _by_occlusion(occlusions, estimates, truth, odometry)

    k_of = f"{exp.sensor.k} of {exp.features.segments}"
    stage(f"visual MCL, {k_of}")
    # Separate calls of one shape: the learned model below reuses the compiled filter.
    estimates = {"on": run_filter(models["paper"], observations["on"])}
    estimates["off"] = run_filter(models["paper"], observations["off"])
    done()
    stage("visual MCL, all segments")
    estimates["all"] = run_filter(models["all"], observations["on"])
    done()
    by_occlusion = table(estimates["on"])
    result = {
        "by_occlusion": by_occlusion,
        "by_occlusion_all_segments": table(estimates["all"]),
        "lighting_change": {"on": by_occlusion, "off": table(estimates["off"])},
    }
    labels = {
        "on": f"visual MCL, {k_of} segments",
        "all": f"visual MCL, all {exp.features.segments}",
        "learned": "visual MCL, learned tau and weights",
    }
    if exp.interpolated:
        stage("visual MCL, interpolated")
        interpolated = run_filter(models["interpolated"], observations["on"])
        result["by_occlusion_interpolated"] = table(interpolated)
        done()

    if exp.calibration.enabled:
        stage("calibration")
        start, settings = time.perf_counter(), exp.calibration
        drives = _drives(cfg, key_train, lanes, settings.runs, settings.steps, stream=1)
        shape = (settings.runs, settings.steps)
        train_observations = observe(  # the occlusion levels cycled over the drives
            jax.random.split(jax.random.fold_in(key_observe, 1), shape),
            _render(run_world, drives[0], exp),
            jnp.asarray([occlusions[run % len(occlusions)] for run in range(settings.runs)]),
            sample(jax.random.split(jax.random.fold_in(key_light, 1), settings.runs)),
        )
        train = (drives[0][:, 0], drives[1], train_observations, drives[0])
        fitted, evaluated = _calibrate(cfg, models["paper"], visual_map, train, key_fit)
        learned_model = fitted.params
        estimates["learned"] = run_filter(learned_model, observations["on"])
        learned = table(estimates["learned"])
        result["calibration"] = {
            "loss": settings.loss.value,
            "loss_description": _LOSS_DESCRIPTIONS[settings.loss.value],
            "hand_set": {"by_occlusion": by_occlusion, **_averaged(by_occlusion)},
            "learned": {"by_occlusion": learned, **_averaged(learned)},
            "hand_set_temperature": float(models["paper"].temperature),
            "learned_temperature": float(learned_model.temperature),
            "hand_set_segment_weights": np.asarray(models["paper"].segment_weights).tolist(),
            "learned_segment_weights": np.asarray(learned_model.segment_weights).tolist(),
            "training_losses": evaluated,
            "loss_history": {
                "first_5_iterations_mean": float(np.mean(fitted.losses[:5])),
                "last_5_iterations_mean": float(np.mean(fitted.losses[-5:])),
            },
            "iterations": settings.iterations,
            "training_runs": settings.runs,
            "training_steps": settings.steps,
            "skipped_steps": int(fitted.skipped),
            "wall_time_s": time.perf_counter() - start,
        }
        done()

    if exp.rotation_estimate:
        stage("heading from rotation")
        flat_truth, shape = truth.reshape(-1, 3), (-1, exp.camera.width, exp.features.bins)
        errors = [
            _rotation_errors(o.reshape(shape), flat_truth, visual_map) for o in observations["on"]
        ]
        result["rotation_heading_error_deg"] = {
            str(float(level)): float(jnp.mean(e))
            for level, e in zip(occlusions, errors, strict=True)
        }
        done()

    stage("plots")
    curves = {
        labels[name]: estimates[name] for name in ("on", "all", "learned") if name in estimates
    }
    _plots(out, exp, scene, visual_map, truth, odometry, curves)
    done()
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
        stage_wall_time_s=stage_times,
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
    panels = [
        {
            "x": times,
            "series": {
                name: (curve[min(index, len(curve) - 1)], style)
                for (name, curve), style in zip(
                    errors.items(), ("C1-", "C0-", "C2-", "C3-"), strict=False
                )
            },
            "xlabel": f"time [s] ({100 * level:.0f} % occluded, lighting changed)",
            "ylabel": "mean position error over runs [m]",
            "log_y": True,
            "hline": (PAPER_GPS_ODOMETRY_ERROR_M, "paper GPS/odometry mean"),
        }
        for index, level in enumerate(occlusions)
    ]
    plotting.plot_line_panels(out.path("errors_over_time.png"), panels)
    main = next(iter(estimates.values()))
    tracks = {f"visual MCL, {100 * occlusions[i]:.0f} % occluded": main[i, 0] for i in (0, -1)}
    title = "run 0: visual MCL (particle mean) vs odometry, lighting changed"
    plotting.plot_scene_trajectories(
        out.path("trajectories.png"),
        scene,
        np.asarray(truth[0]),
        odometry[0],
        tracks,
        np.asarray(visual_map.poses),
        title,
    )
    for name, poses in (("truth", truth[0]), ("estimate", main[0, 0]), ("odometry", odometry[0])):
        io.write_tum(out.path(f"trajectory_{name}.tum"), times, np.asarray(poses))


register_experiment("schenderlein2007", Schenderlein2007Experiment, schenderlein2007_experiment)
