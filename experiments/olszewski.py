"""``experiment=olszewski``: laser wall lines + omnicamera wall texture in a corridor.

A simulated reproduction of Olszewski, Siemiatkowska et al., "Mobile robot localization
using laser range scanner and omnicamera" (ALGORITHMS.md section 4). The world is
:func:`jaxloc.sim.corridor_world`: a 30 x 2 m corridor whose walls carry doors, posters
and plain stretches, seen by a rendered omnidirectional panorama (grey, camera noise)
and by a 2D laser (ray cast in an occupancy grid of the corridor, with the beam
model's noise). Laser lines come from :func:`jaxloc.geometric.fit_wall_lines` (Hough +
least squares), wall images from :func:`jaxloc.sensors.wall_image` (inverse
perspective), features from :func:`jaxloc.sensors.dct_features` (8 DCT coefficients per
column), as in the paper.

(a) **Displacement accuracy**: pairs of poses a random ``U(-d_max, d_max)`` apart along
    the corridor at a fixed distance from the right wall (0.5, 1.0, 1.5 m), headings
    ``N(0, 3 deg)``; each pose's wall line is fitted from its own laser scan, both wall
    images are matched with :func:`jaxloc.sensors.match_displacement` (hard arg-min,
    parabola, distinctness check), and the estimate is compared with the true
    displacement. Repeated at distance 1 m for several texture contrasts, including 0
    (textureless walls): the RMS error of the matches the matcher accepts, the fraction
    it accepts, and the RMS error of every raw estimate (validity ignored), which shows
    the failure instead of hiding it.
(b) **Corridor run**: a weaving drive along the corridor (wall distances 0.6-1.4 m),
    odometry with the motion model's noise and a wheel-scale error, and three particle
    filters: odometry only (no measurement), laser only
    (:class:`jaxloc.sensors.WallTextureModel` with ``use_texture=False``: wall lines fix
    heading and distance, not the position along the corridor) and laser + texture
    (texture strips recorded in a mapping run along the centre line). The run stops
    more than the laser's range before the far end wall, so the laser never sees it.
(c) **Calibration**: the texture likelihood's temperature ``T``, the reliability
    weighting ``beta`` (``a_m = 1 + beta R_m^2``) and the texture outlier rate are fitted
    with optax (:func:`jaxloc.calibration.fit`) on separate simulated corridors (other
    layouts, other drives): the loss is the negative log-probability of the true
    along-wall position among candidate positions (``-R .. R`` around it) under the
    texture likelihood. Before and after, on the test corridor of (b): that loss, the
    RMS of the soft-argmin along-wall estimate over the candidates, and the laser +
    texture filter's errors.

``metrics.json``: ``along_wall_error_m`` (``{"0.5", "1.0", "1.5"}``: RMS displacement
error of the accepted matches, metres), ``corridor_rmse_m`` (``{odometry, laser,
laser_texture}``: RMS along-corridor error of the filter estimate over the run, over all
runs), and extras: ``displacement`` (per distance and contrast: RMS accepted, accepted
fraction, RMS raw, median absolute error), ``corridor`` (final errors, lateral and
heading RMS, per run), ``calibration`` (parameters and errors before/after), sizes and
wall times. Plot ``olszewski.png``: along-corridor error over the run for the three
filters, the displacement error vs distance and vs contrast.
"""

from __future__ import annotations

import functools
import math
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax
from omegaconf import DictConfig

from experiments.run import (
    ConfigError,
    Outputs,
    config_int,
    config_list,
    config_node,
    config_number,
)
from jaxloc import filters, geometric, sim
from jaxloc.calibration import fit
from jaxloc.motion import OdometryMotionModel
from jaxloc.sensors import (
    BeamModel,
    WallTextureModel,
    WallWindow,
    dct_features,
    match_displacement,
    observe_wall_texture,
    texture_strips,
    to_gray,
    wall_image,
)

__all__ = ["check_config", "olszewski_experiment"]

METHODS = ("odometry", "laser", "laser_texture")

# ------------------------------------------------------------------ config checks


def check_config(exp: DictConfig) -> dict:
    """Every field of ``experiment``, checked up front (one-line ConfigError messages)."""
    c = config_node(exp, "corridor")
    corridor = {
        "length": config_number(c, "length", "experiment.corridor", 5.0),
        "width": config_number(c, "width", "experiment.corridor", 1.0, 10.0),
        "contrast": config_number(c, "contrast", "experiment.corridor", 0.0, 1.0),
        "door_probability": config_number(c, "door_probability", "experiment.corridor", 0.0, 1.0),
        "poster_probability": config_number(
            c, "poster_probability", "experiment.corridor", 0.0, 1.0
        ),
        "plain_length": config_list(
            c, "plain_length", "experiment.corridor", 0.0, low_open=True, length=2
        ),
    }
    if corridor["door_probability"] + corridor["poster_probability"] > 1.0:
        raise ConfigError("experiment.corridor door_probability + poster_probability must be <= 1")
    if corridor["plain_length"][1] < corridor["plain_length"][0]:
        raise ConfigError("experiment.corridor.plain_length must be [min, max] with min <= max")
    cam = config_node(exp, "camera")
    camera = {
        "height": config_int(cam, "height", "experiment.camera"),
        "width": config_int(cam, "width", "experiment.camera"),
        "elevation_max_deg": config_number(
            cam, "elevation_max_deg", "experiment.camera", 0.0, 89.0, True
        ),
        "elevation_min_deg": config_number(
            cam, "elevation_min_deg", "experiment.camera", 0.0, 89.0, True
        ),
        "noise_std": config_number(cam, "noise_std", "experiment.camera", 0.0, 0.5),
    }
    w = config_node(exp, "window")
    heights = config_list(w, "height_range_m", "experiment.window", -5.0, 5.0, length=2)
    if heights[1] <= heights[0]:
        raise ConfigError("experiment.window.height_range_m must be [low, high] with low < high")
    window = WallWindow(
        width_m=config_number(w, "width_m", "experiment.window", 0.0, 20.0, True),
        num_columns=config_int(w, "num_columns", "experiment.window"),
        num_rows=config_int(w, "num_rows", "experiment.window"),
        height_range_m=(heights[0], heights[1]),
        elevation_max_deg=camera["elevation_max_deg"],
        elevation_min_deg=camera["elevation_min_deg"],
        num_coefficients=config_int(w, "num_coefficients", "experiment.window"),
    )
    if window.num_coefficients > window.num_rows:
        raise ConfigError("experiment.window.num_coefficients must be <= num_rows")
    la = config_node(exp, "laser")
    laser = {
        "num_beams": config_int(la, "num_beams", "experiment.laser"),
        "field_of_view_deg": config_number(
            la, "field_of_view_deg", "experiment.laser", 0.0, 360.0, True
        ),
        "max_range": config_number(la, "max_range", "experiment.laser", 0.0, 100.0, True),
        "sigma": config_number(la, "sigma", "experiment.laser", 0.0, 1.0, True),
        "resolution": config_number(la, "resolution", "experiment.laser", 0.0, 0.5, True),
        "max_lines": config_int(la, "max_lines", "experiment.laser"),
        "min_points": config_int(la, "min_points", "experiment.laser"),
        "inlier_threshold": config_number(
            la, "inlier_threshold", "experiment.laser", 0.0, 1.0, True
        ),
    }
    if laser["min_points"] < 2:
        raise ConfigError("experiment.laser.min_points must be at least 2")
    d = config_node(exp, "displacement")
    displacement = {
        "distances": config_list(
            d, "distances", "experiment.displacement", 0.0, 0.9 * corridor["width"], True
        ),
        "contrasts": config_list(d, "contrasts", "experiment.displacement", 0.0, 1.0),
        "contrast_distance": config_number(
            d, "contrast_distance", "experiment.displacement", 0.0, corridor["width"], True
        ),
        "num_pairs": config_int(d, "num_pairs", "experiment.displacement"),
        "max_displacement": config_number(
            d, "max_displacement", "experiment.displacement", 0.0, 5.0, True
        ),
        "heading_std_deg": config_number(
            d, "heading_std_deg", "experiment.displacement", 0.0, 30.0
        ),
        "max_shift": config_int(d, "max_shift", "experiment.displacement"),
        "min_distinctness": config_number(
            d, "min_distinctness", "experiment.displacement", 0.0, 1.0
        ),
    }
    if 2 * displacement["max_shift"] >= window.num_columns:
        raise ConfigError(
            "experiment.displacement.max_shift must be below window.num_columns / 2, got "
            f"{displacement['max_shift']}"
        )
    if displacement["max_displacement"] > displacement["max_shift"] * window.spacing:
        raise ConfigError(
            "experiment.displacement.max_displacement must be within max_shift columns "
            f"({displacement['max_shift'] * window.spacing:g} m)"
        )
    r = config_node(exp, "run")
    run = {
        "start_x": config_number(r, "start_x", "experiment.run", 0.5, corridor["length"]),
        "end_x": config_number(r, "end_x", "experiment.run", 0.5, corridor["length"]),
        "weave": config_list(r, "weave", "experiment.run", 0.2, corridor["width"] - 0.2, length=2),
        "num_weaves": config_int(r, "num_weaves", "experiment.run"),
        "speed": config_number(r, "speed", "experiment.run", 0.0, 5.0, True),
        "dt": config_number(r, "dt", "experiment.run", 0.0, 5.0, True),
        "odometry_alphas": config_list(
            r, "odometry_alphas", "experiment.run", 0.0, 1.0, True, length=4
        ),
        "odometry_scale_error": config_number(
            r, "odometry_scale_error", "experiment.run", -0.5, 0.5
        ),
        "filter_alphas": config_list(
            r, "filter_alphas", "experiment.run", 0.0, 1.0, True, length=4
        ),
        "init_std": config_list(r, "init_std", "experiment.run", 0.0, 5.0, length=3),
        "num_particles": config_int(r, "num_particles", "experiment.run"),
        "num_runs": config_int(r, "num_runs", "experiment.run"),
        "mapping_step": config_number(r, "mapping_step", "experiment.run", 0.0, 5.0, True),
    }
    if run["end_x"] <= run["start_x"] + 1.0:
        raise ConfigError("experiment.run.end_x must be at least 1 m beyond start_x")
    m = config_node(exp, "model")
    model = {
        "angle_std_deg": config_number(m, "angle_std_deg", "experiment.model", 0.0, 90.0, True),
        "offset_std": config_number(m, "offset_std", "experiment.model", 0.0, 5.0, True),
        "line_outlier": config_number(m, "line_outlier", "experiment.model", 0.0, 1.0, True),
        "temperature": config_number(m, "temperature", "experiment.model", 0.0, 1e3, True),
        "range_weight": config_number(m, "range_weight", "experiment.model", 0.0, 1e3, True),
        "texture_outlier": config_number(m, "texture_outlier", "experiment.model", 0.0, 1.0, True),
        "min_texture_strength": config_number(m, "min_texture_strength", "experiment.model", 0.0),
        "num_texture_walls": config_int(m, "num_texture_walls", "experiment.model"),
        "max_texture_distance": config_number(
            m, "max_texture_distance", "experiment.model", 0.0, 20.0, True
        ),
    }
    if model["line_outlier"] >= 1.0 or model["texture_outlier"] >= 1.0:
        raise ConfigError("experiment.model line_outlier and texture_outlier must be below 1")
    if model["num_texture_walls"] > laser["max_lines"]:
        raise ConfigError("experiment.model.num_texture_walls must be <= laser.max_lines")
    k = config_node(exp, "calibration")
    calibration = {
        "num_runs": config_int(k, "num_runs", "experiment.calibration"),
        "steps": config_int(k, "steps", "experiment.calibration"),
        "learning_rate": config_number(
            k, "learning_rate", "experiment.calibration", 0.0, 10.0, True
        ),
        "num_candidates": config_int(k, "num_candidates", "experiment.calibration"),
        "candidate_range_m": config_number(
            k, "candidate_range_m", "experiment.calibration", 0.0, 10.0, True
        ),
    }
    if calibration["num_candidates"] % 2 == 0:
        raise ConfigError("experiment.calibration.num_candidates must be odd (0 is a candidate)")
    return {
        "corridor": corridor,
        "camera": camera,
        "window": window,
        "laser": laser,
        "displacement": displacement,
        "run": run,
        "model": model,
        "calibration": calibration,
    }


# ------------------------------------------------------------------ simulation


class _Sensors:
    """The simulated laser and camera of one corridor (grid, beam model, renderer)."""

    def __init__(self, scene, settings: dict):
        self.scene = scene
        self.settings = settings
        corridor, laser, camera = settings["corridor"], settings["laser"], settings["camera"]
        self.grid = sim.corridor_grid(
            corridor["length"], corridor["width"], laser["resolution"], margin=0.2
        )
        self.beam = BeamModel.create(
            z_hit=0.97, z_short=0.01, z_max=0.01, z_rand=0.01,
            sigma_hit=laser["sigma"], max_range=laser["max_range"],
        )  # fmt: skip
        self.beam_angles = sim.laser_beam_angles(laser["num_beams"], laser["field_of_view_deg"])
        self.laser = laser
        self.camera = camera

    def panoramas(self, key, poses):
        cam = self.camera
        images = sim.render_panoramas(
            self.scene.world, poses, height=cam["height"], width=cam["width"],
            elevation_max_deg=cam["elevation_max_deg"],
            elevation_min_deg=cam["elevation_min_deg"], batch_size=64,
        )  # fmt: skip
        keys = jax.random.split(key, poses.shape[0])
        noisy = jax.vmap(lambda k, p: sim.add_noise(k, p, cam["noise_std"]))(keys, images)
        return jax.vmap(to_gray)(noisy)

    def lines(self, key, poses):
        ranges = sim.simulate_scans(key, poses, self.grid, self.beam_angles, self.beam)
        la = self.laser
        return _fit_lines(
            ranges, self.beam_angles, la["max_lines"], la["min_points"],
            la["inlier_threshold"], la["max_range"],
        )  # fmt: skip


@functools.partial(jax.jit, static_argnums=(2, 3, 4, 5))
def _fit_lines(ranges, beam_angles, max_lines, min_points, threshold, max_offset):
    return jax.vmap(
        lambda r: geometric.fit_wall_lines(
            r,
            beam_angles,
            max_lines=max_lines,
            min_points=min_points,
            inlier_threshold=threshold,
            max_offset=max_offset,
        )  # fmt: skip
    )(ranges)


@functools.partial(jax.jit, static_argnums=(4, 5, 6))
def _observe_all(images, angle, offset, valid, window, num_walls, max_distance):
    return jax.vmap(
        lambda p, a, c, v: observe_wall_texture(p, a, c, v, window, num_walls, max_distance)
    )(images, angle, offset, valid)


def _walls(scene) -> np.ndarray:
    """The corridor's four walls (the first four segments of corridor_world)."""
    return np.asarray(scene.world.segments[:4])


def _corridor(key, settings: dict, contrast: float | None = None):
    c = settings["corridor"]
    try:
        return sim.corridor_world(
            key, length=c["length"], width=c["width"],
            contrast=c["contrast"] if contrast is None else contrast,
            door_probability=c["door_probability"], poster_probability=c["poster_probability"],
            plain_length=tuple(c["plain_length"]),
        )  # fmt: skip
    except ValueError as error:
        raise ConfigError(f"experiment.corridor: {error}") from None


def _observe(sensors: _Sensors, key, poses, settings: dict):
    """Stacked observations ``[T]`` at the true poses."""
    key_pan, key_scan = jax.random.split(key)
    images = sensors.panoramas(key_pan, poses)
    lines = sensors.lines(key_scan, poses)
    model = settings["model"]
    return _observe_all(
        images, lines.angle, lines.offset, lines.valid, settings["window"],
        model["num_texture_walls"], model["max_texture_distance"],
    )  # fmt: skip


def _map(sensors: _Sensors, key, settings: dict):
    """Texture strips from a mapping run along the centre line, true poses known."""
    c, step = settings["corridor"], settings["run"]["mapping_step"]
    xs = np.arange(0.5 * step, c["length"], step)
    poses = jnp.asarray(np.stack([xs, np.full_like(xs, 0.5 * c["width"]), 0 * xs], 1), jnp.float32)
    images = sensors.panoramas(key, poses)
    return texture_strips(images, poses, _walls(sensors.scene), settings["window"])


# ------------------------------------------------------------------ (a) displacement


@functools.partial(jax.jit, static_argnums=3)
def _wall_features(images, angle, offset, window):
    def one(image, a, c):
        wall = wall_image(
            image, a, c, width_m=window.width_m, height_range_m=window.height_range_m,
            num_columns=window.num_columns, num_rows=window.num_rows,
            elevation_max_deg=window.elevation_max_deg,
            elevation_min_deg=window.elevation_min_deg,
        )  # fmt: skip
        return dct_features(wall.image, window.num_coefficients), wall.column_valid, wall.ranges

    return jax.vmap(one)(images, angle, offset)


@functools.partial(jax.jit, static_argnums=(5, 6, 7))
def _match_pairs(f1, f2, v1, v2, r1, spacing, min_distinctness, max_shift):
    def one(a, b, va, vb, ra):
        return match_displacement(
            a, b, max_shift, column_spacing=spacing, ranges=ra, valid1=va, valid2=vb,
            min_distinctness=min_distinctness,
        )  # fmt: skip

    return jax.vmap(one)(f1, f2, v1, v2, r1)


def _displacement_errors(sensors: _Sensors, key, distance: float, settings: dict) -> dict:
    d, window = settings["displacement"], settings["window"]
    length = settings["corridor"]["length"]
    n = d["num_pairs"]
    keys = jax.random.split(key, 6)
    margin = window.width_m
    x1 = jax.random.uniform(keys[0], (n,), minval=margin, maxval=length - margin)
    delta = jax.random.uniform(
        keys[1], (n,), minval=-d["max_displacement"], maxval=d["max_displacement"]
    )
    headings = jax.random.normal(keys[2], (2, n)) * math.radians(d["heading_std_deg"])
    poses1 = jnp.stack([x1, jnp.full((n,), distance), headings[0]], 1)
    poses2 = jnp.stack([x1 + delta, jnp.full((n,), distance), headings[1]], 1)
    poses = jnp.concatenate([poses1, poses2])
    images = sensors.panoramas(keys[3], poses)
    lines = sensors.lines(keys[4], poses)
    # The right wall (y = 0): the valid fitted line nearest to its true normal bearing.
    expected = -0.5 * math.pi - poses[:, 2]
    gap = jnp.abs(
        jnp.arctan2(
            jnp.sin(lines.angle - expected[:, None]), jnp.cos(lines.angle - expected[:, None])
        )
    )
    gap = jnp.where(lines.valid & (jnp.abs(lines.offset - distance) < 0.3), gap, jnp.inf)
    pick = jnp.argmin(gap, axis=1)
    found = jnp.isfinite(jnp.min(gap, axis=1))
    angle = jnp.take_along_axis(lines.angle, pick[:, None], 1)[:, 0]
    offset = jnp.where(found, jnp.take_along_axis(lines.offset, pick[:, None], 1)[:, 0], distance)

    feats, valid, ranges = _wall_features(images, angle, offset, window)
    result = _match_pairs(
        feats[:n], feats[n:], valid[:n], valid[n:], ranges[:n], window.spacing,
        d["min_distinctness"], d["max_shift"],
    )  # fmt: skip
    error = np.asarray(result.displacement_m - delta)
    accepted = np.asarray(result.valid & found[:n] & found[n:])
    raw = np.sqrt(np.mean(error**2))
    return {
        "rms_accepted_m": float(np.sqrt(np.mean(error[accepted] ** 2))) if accepted.any() else None,
        "accepted_fraction": float(accepted.mean()),
        "rms_raw_m": float(raw),
        "median_abs_raw_m": float(np.median(np.abs(error))),
        "lines_found_fraction": float(np.asarray(found).mean()),
        "num_pairs": int(n),
    }


# ------------------------------------------------------------------ (b) corridor runs


def _trajectory(settings: dict):
    r = settings["run"]
    xs = np.linspace(r["start_x"], r["end_x"], 2 * r["num_weaves"] + 1)
    ys = np.where(np.arange(xs.size) % 2 == 0, r["weave"][0], r["weave"][1])
    ys[0] = ys[-1] = 0.5 * (r["weave"][0] + r["weave"][1])
    waypoints = jnp.asarray(np.stack([xs, ys], 1), jnp.float32)
    path = float(np.sum(np.hypot(np.diff(xs), np.diff(ys))))
    num_steps = int(math.ceil(path / (r["speed"] * r["dt"]))) + 1
    return sim.waypoint_trajectory(waypoints, num_steps, speed=r["speed"], dt=r["dt"])


def _odometry(key, poses, settings: dict):
    r = settings["run"]
    truth = OdometryMotionModel.create(alphas=tuple(r["odometry_alphas"]))
    increments = sim.noisy_odometry(key, poses, truth)
    scale = 1.0 + r["odometry_scale_error"]
    return increments.at[:, :2].multiply(scale)


def _models(settings: dict, calibrated: WallTextureModel | None = None) -> dict:
    m = settings["model"]
    common = dict(
        angle_std_deg=m["angle_std_deg"], offset_std=m["offset_std"],
        line_outlier=m["line_outlier"], temperature=m["temperature"],
        range_weight=m["range_weight"], texture_outlier=m["texture_outlier"],
        min_texture_strength=m["min_texture_strength"],
        max_range=settings["laser"]["max_range"],
    )  # fmt: skip
    try:
        models = {
            "odometry": WallTextureModel.create(use_lines=False, use_texture=False, **common),
            "laser": WallTextureModel.create(use_texture=False, **common),
            "laser_texture": WallTextureModel.create(**common),
        }
    except ValueError as error:
        raise ConfigError(f"experiment.model: {error}") from None
    if calibrated is not None:
        models = {"laser_texture": calibrated}
    return models


@jax.jit
def _filter_means(key, particles, controls, observations, world, motion, model):
    pf = filters.particle_filter(motion, model, resampler="systematic", ess_threshold=0.5)
    return filters.run(pf, key, pf.init(key, particles), controls, observations, world)[1].mean


def _run_filters(key, models: dict, poses, controls, observations, world, settings: dict) -> dict:
    r = settings["run"]
    motion = OdometryMotionModel.create(alphas=tuple(r["filter_alphas"]))
    out = {}
    for name, model in models.items():
        key_init, key_run = jax.random.split(jax.random.fold_in(key, METHODS.index(name)))
        noise = (
            jax.random.normal(key_init, (r["num_particles"], 3))
            * jnp.asarray(r["init_std"])[None, :]
        )
        particles = poses[0][None, :] + noise
        mean = _filter_means(key_run, particles, controls, observations, world, motion, model)
        out[name] = np.asarray(mean)
    return out


# ------------------------------------------------------------------ (c) calibration


def _candidates(poses, settings: dict):
    k = settings["calibration"]
    offsets = jnp.linspace(-k["candidate_range_m"], k["candidate_range_m"], k["num_candidates"])
    shifted = poses[:, None, :] + offsets[None, :, None] * jnp.array([1.0, 0.0, 0.0])[None, None, :]
    return shifted, offsets


def _calibration_terms(model: WallTextureModel, observations, candidates, offsets, world):
    """Per frame: NLL of the true candidate and the soft-argmin along-wall estimate."""

    def frame(z, poses):
        log_p = model.texture_log_likelihood(z, poses, world)
        log_p = log_p - jax.scipy.special.logsumexp(log_p)
        centre = offsets.shape[0] // 2
        return -log_p[centre], jnp.sum(jnp.exp(log_p) * offsets)

    nll, estimate = jax.vmap(frame)(observations, candidates)
    measured = jnp.any(model.texture_valid(observations), axis=1)
    return nll, estimate, measured


def _calibration_loss(model, data):
    nll = []
    for observations, candidates, offsets, world in data:
        value, _, measured = _calibration_terms(model, observations, candidates, offsets, world)
        nll.append(jnp.sum(jnp.where(measured, value, 0.0)) / jnp.maximum(jnp.sum(measured), 1))
    return jnp.mean(jnp.stack(nll))


def _calibration_summary(model, observations, candidates, offsets, world) -> dict:
    nll, estimate, measured = _calibration_terms(model, observations, candidates, offsets, world)
    measured = np.asarray(measured)
    nll, estimate = np.asarray(nll)[measured], np.asarray(estimate)[measured]
    return {
        "nll": float(nll.mean()) if measured.any() else None,
        "soft_argmin_rms_m": float(np.sqrt(np.mean(estimate**2))) if measured.any() else None,
        "measured_fraction": float(measured.mean()),
    }


def _model_parameters(model: WallTextureModel) -> dict:
    return {
        "temperature": float(model.temperature),
        "range_weight": float(model.range_weight),
        "texture_outlier": float(jax.nn.sigmoid(model.texture_outlier_logit)),
    }


# ------------------------------------------------------------------ the experiment


def _errors(mean, poses) -> dict:
    along = mean[:, 0] - poses[:, 0]
    lateral = mean[:, 1] - poses[:, 1]
    heading = np.arctan2(np.sin(mean[:, 2] - poses[:, 2]), np.cos(mean[:, 2] - poses[:, 2]))
    return {"along": along, "lateral": lateral, "heading": heading}


def _plot(path, times, along_errors: dict, displacement: dict, settings: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(1, 3, figsize=(15, 4))
    for name, errors in along_errors.items():
        for index, error in enumerate(errors):
            axes[0].plot(times, error, color=f"C{METHODS.index(name)}", alpha=0.8,
                         label=name if index == 0 else None)  # fmt: skip
    axes[0].axhline(0.0, color="k", lw=0.5)
    axes[0].set(xlabel="distance travelled (m)", ylabel="along-corridor error (m)",
                title="Corridor run: estimate - truth")  # fmt: skip
    axes[0].legend()
    distances = settings["displacement"]["distances"]
    by_distance = [displacement["by_distance"][f"{v:.1f}"] for v in distances]
    axes[1].plot(distances, [r["rms_accepted_m"] or np.nan for r in by_distance], "o-",
                 label="accepted matches")  # fmt: skip
    axes[1].plot(distances, [r["rms_raw_m"] for r in by_distance], "s--", label="all (raw)")
    axes[1].set(xlabel="distance to the wall (m)", ylabel="RMS displacement error (m)",
                title="Texture matcher vs distance")  # fmt: skip
    axes[1].legend()
    contrasts = settings["displacement"]["contrasts"]
    by_contrast = [displacement["by_contrast"][f"{v:g}"] for v in contrasts]
    axes[2].plot(contrasts, [r["rms_accepted_m"] or np.nan for r in by_contrast], "o-",
                 label="accepted matches")  # fmt: skip
    axes[2].plot(contrasts, [r["rms_raw_m"] for r in by_contrast], "s--", label="all (raw)")
    twin = axes[2].twinx()
    twin.plot(contrasts, [r["accepted_fraction"] for r in by_contrast], "^:", color="C3")
    twin.set_ylabel("accepted fraction", color="C3")
    twin.set_ylim(0, 1.05)
    axes[2].set(xlabel="texture contrast", ylabel="RMS displacement error (m)",
                title="Texture matcher vs contrast (0 = plain walls)")  # fmt: skip
    axes[2].legend(loc="center right")
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def olszewski_experiment(cfg: DictConfig, out: Outputs) -> dict:
    """Run (a), (b), (c) of the module docstring; return the metrics dict."""
    settings = check_config(cfg.experiment)
    started = time.perf_counter()
    times = {}
    key = jax.random.key(int(cfg.seed))
    key_world, key_a, key_map, key_run, key_cal = jax.random.split(key, 5)

    # (a) displacement accuracy vs distance and contrast (same layout for every contrast).
    tick = time.perf_counter()
    d = settings["displacement"]
    scene = _corridor(key_world, settings)
    sensors = _Sensors(scene, settings)
    by_distance = {
        f"{v:.1f}": _displacement_errors(sensors, jax.random.fold_in(key_a, i), v, settings)
        for i, v in enumerate(d["distances"])
    }
    by_contrast = {}
    for i, contrast in enumerate(d["contrasts"]):
        other = _Sensors(_corridor(key_world, settings, contrast), settings)
        by_contrast[f"{contrast:g}"] = _displacement_errors(
            other, jax.random.fold_in(key_a, 100 + i), d["contrast_distance"], settings
        )
    displacement = {"by_distance": by_distance, "by_contrast": by_contrast}
    times["displacement_s"] = time.perf_counter() - tick

    # (b) corridor runs: one map, num_runs drives (odometry noise, sensor noise, filter).
    tick = time.perf_counter()
    world = _map(sensors, key_map, settings)
    poses = _trajectory(settings)
    models = _models(settings)
    along = {name: [] for name in METHODS}
    results = {name: [] for name in METHODS}
    test_data = []
    for run_index in range(settings["run"]["num_runs"]):
        k_odo, k_obs, k_pf = jax.random.split(jax.random.fold_in(key_run, run_index), 3)
        controls = _odometry(k_odo, poses, settings)
        observations = _observe(sensors, k_obs, poses, settings)
        test_data.append((observations, controls, k_pf))
        means = _run_filters(k_pf, models, poses, controls, observations, world, settings)
        for name in METHODS:
            errors = _errors(means[name], np.asarray(poses))
            along[name].append(errors["along"])
            results[name].append(errors)
    times["corridor_s"] = time.perf_counter() - tick

    def summary(error_list):
        a = np.stack([e["along"] for e in error_list])
        return {
            "along_rmse_m": float(np.sqrt(np.mean(a**2))),
            "final_along_error_m": float(np.sqrt(np.mean(a[:, -1] ** 2))),
            "max_along_error_m": float(np.max(np.abs(a))),
            "lateral_rmse_m": float(
                np.sqrt(np.mean(np.stack([e["lateral"] for e in error_list]) ** 2))
            ),
            "heading_rmse_deg": float(
                np.degrees(np.sqrt(np.mean(np.stack([e["heading"] for e in error_list]) ** 2)))
            ),
            "along_rmse_m_per_run": [float(np.sqrt(np.mean(x**2))) for x in a],
        }

    corridor = {name: summary(results[name]) for name in METHODS}
    texture_steps = np.mean(
        [
            np.asarray(jnp.any(models["laser_texture"].texture_valid(z), axis=1)).mean()
            for z, _, _ in test_data
        ]
    )

    # (c) calibration on other corridors, evaluated on the test corridor of (b).
    tick = time.perf_counter()
    k = settings["calibration"]
    train = []
    for index in range(k["num_runs"]):
        k_world, k_map, k_obs = jax.random.split(jax.random.fold_in(key_cal, index), 3)
        other = _Sensors(_corridor(k_world, settings), settings)
        other_world = _map(other, k_map, settings)
        observations = _observe(other, k_obs, poses, settings)
        candidates, offsets = _candidates(poses, settings)
        train.append((observations, candidates, offsets, other_world))
    before = models["laser_texture"]
    fitted = fit(
        before,
        _calibration_loss,
        train,
        optax.adam(k["learning_rate"]),
        k["steps"],
        trainable=("log_temperature", "log_range_weight", "texture_outlier_logit"),
    )
    after = fitted.params
    candidates, offsets = _candidates(poses, settings)
    test_observations = test_data[0][0]
    calibration = {
        "before": {
            **_model_parameters(before),
            **_calibration_summary(before, test_observations, candidates, offsets, world),
        },
        "after": {
            **_model_parameters(after),
            **_calibration_summary(after, test_observations, candidates, offsets, world),
        },
        "train_loss_first": float(fitted.losses[0]),
        "train_loss_final": float(fitted.final_loss),
        "steps": k["steps"],
        "num_train_runs": k["num_runs"],
    }
    calibrated_results = []
    for observations, controls, k_pf in test_data:
        means = _run_filters(
            k_pf, _models(settings, after), poses, controls, observations, world, settings
        )
        calibrated_results.append(_errors(means["laser_texture"], np.asarray(poses)))
    calibration["after"]["corridor"] = summary(calibrated_results)
    calibration["before"]["corridor"] = corridor["laser_texture"]
    times["calibration_s"] = time.perf_counter() - tick

    travelled = np.concatenate(
        [[0.0], np.cumsum(np.linalg.norm(np.diff(np.asarray(poses)[:, :2], axis=0), axis=1))]
    )
    _plot(out.path("olszewski.png"), travelled, along, displacement, settings)
    times["total_s"] = time.perf_counter() - started
    return {
        "along_wall_error_m": {key: value["rms_accepted_m"] for key, value in by_distance.items()},
        "corridor_rmse_m": {name: corridor[name]["along_rmse_m"] for name in METHODS},
        "corridor_final_error_m": {name: corridor[name]["final_along_error_m"] for name in METHODS},
        "corridor_rmse_m_calibrated": calibration["after"]["corridor"]["along_rmse_m"],
        "displacement": displacement,
        "corridor": corridor,
        "texture_measured_fraction": float(texture_steps),
        "calibration": calibration,
        "sizes": {
            "num_steps": int(poses.shape[0]),
            "path_length_m": float(travelled[-1]),
            "num_particles": settings["run"]["num_particles"],
            "num_runs": settings["run"]["num_runs"],
            "strip_columns": int(world.strip.shape[2]),
            "wall_image": [settings["window"].num_rows, settings["window"].num_columns],
        },
        "wall_time_s": times,
    }
