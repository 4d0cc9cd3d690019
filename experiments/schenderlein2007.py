"""``experiment=schenderlein2007``: visual MCL on gradient-orientation histograms vs odometry.

A simulated reproduction of Schenderlein, Debes, Koenig & Gross, "Appearance-based
visual localisation in outdoor environments with an omnidirectional camera" (2007;
ALGORITHMS.md section 3).

**World and map.** An outdoor campus (:func:`jaxloc.sim.building_world`, the paper's
setting: two blocks of 30 m x 30 m with coloured buildings; the paper's places were
60 m x 18 m and 90 m x 35 m). The topological visual map is a reference panorama at
every free point of a ``map.spacing`` (2 m) lattice, each taken at a random heading
under the world's own light ("the map day"), stored as column gradient-orientation
histograms (:class:`jaxloc.sensors.VisualMap`).

**Runs.** ``runs`` seeded test drives (and ``calibration.runs`` separate training
drives): random walks on lanes half-way between the reference rows (the paper did not
stick to the mapping paths), ``steps`` panoramas ``dt`` apart at ``speed``. Odometry is
the true motion with the odometry model's noise (``odometry.alphas``) plus a systematic
drift: a wheel-scale error (``scale_error``) and a heading bias per metre
(``heading_drift_deg_per_m``). Query panoramas are rendered at the true poses under a
**lighting change** (``lighting_change``: the sun turned by ``sun_rotation_deg``, so
other facades are lit; a per-run exposure gain and colour cast from
:func:`jaxloc.sim.sample_lighting` with ``strength``; ``num_shadows`` shadows drawn
anew in every frame) or without one (the map's light), then **people** hide a fraction
of the bearings (:func:`jaxloc.sim.occlude`; for one frame the people of a lower
fraction are a subset of those of a higher one), then camera noise (``noise_std``).

**Filters.** Visual MCL is the core particle filter (odometry motion model with
``filter.alphas``, systematic resampling at ESS < ``ess_threshold`` N) with the
:class:`jaxloc.sensors.AppearanceModel` (16 bins, 6 world segments, chi-square,
``log p = -d / tau``), started around the known start (``filter.init_std``); the pose
estimate is the particle mean, as in the paper. Rules compared: the paper's ``k = 3``
smallest of 6 segment distances (``sensor.temperature``) and all 6 (with ``tau`` scaled
by ``6 / k``: the same ``tau`` per summed segment); the kernel-interpolated variant
(``interpolated``). The baseline is odometry alone, dead-reckoned from the known start.
Every filter condition of a run uses the same filter randomness (paired comparison).

**Calibration.** ``tau`` and the rank weights of the kept segments are learned with
:func:`jaxloc.calibration.fit` (Adam) on separate training drives (lighting change on,
occlusion levels cycled over the drives), then the test runs are tracked with the
hand-set and the learned values. ``calibration.loss``: ``likelihood`` (default) is the
**measurement likelihood at the known poses**, normalised over candidate poses drawn
around each true pose (the likelihood of picking the true pose among them; see
``_calibrate``); ``tracking`` is the tracking loss through the filter with soft
resampling (:func:`jaxloc.calibration.tracking_loss`). Both losses are reported for
the hand-set and the learned values.

**Rotation.** With ``rotation_estimate`` the heading is also read off each query
directly: :func:`jaxloc.sensors.estimate_rotation` against the reference nearest to the
true position (3-column windows), plus that reference's heading.

``metrics.json``: ``by_occlusion`` (lighting change on, the paper's 3-of-6 rule):
``{"0.0": {mcl_position_error_m, mcl_heading_error_deg, odometry_position_error_m,
...}, ...}`` (means over time and runs); ``by_occlusion_all_segments`` (all 6),
``by_occlusion_interpolated``, ``lighting_change`` (``on`` / ``off``, each by occlusion),
``calibration`` (``hand_set`` and ``learned``, each by occlusion and averaged,
``learned_temperature``, ``learned_segment_weights``), ``rotation_heading_error_deg``
(by occlusion), sizes and timings. Plots: ``errors_over_time.png`` (mean position error
against time per occlusion level, MCL vs odometry) and ``trajectories.png`` (run 0).
"""

from __future__ import annotations

import math
import time
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import optax
from omegaconf import DictConfig, OmegaConf

from experiments.run import ConfigError, Outputs, bounded_number, tracking_particles
from jaxloc import calibration, filters, geometry, io, sim
from jaxloc.filters import Soft
from jaxloc.motion import OdometryMotionModel
from jaxloc.sensors import AppearanceModel, VisualMap, column_histograms, estimate_rotation

__all__ = ["schenderlein2007_experiment"]

PAPER_GPS_ODOMETRY_ERROR_M = 2.54
_MOVES = ((1, 0), (0, 1), (-1, 0), (0, -1))
_COLOURS = ("tab:blue", "tab:green", "tab:red", "tab:purple")
_CALIBRATION_LOSSES = ("likelihood", "tracking")
_LOSS_DESCRIPTIONS = {
    "likelihood": "measurement likelihood at the known poses of the training drives, "
    "normalised over candidate poses around them",
    "tracking": "tracking loss through the filter (soft resampling) on the training drives",
}


# ------------------------------------------------------------------ config


def _integer(value, name: str, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ConfigError(f"experiment.{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _number(value, name: str, low=None, high=None, low_open=False) -> float:
    return bounded_number(value, f"experiment.{name}", low, high, low_open)


def _numbers(value, name: str, length: int | None = None, **bounds) -> list[float]:
    if not (OmegaConf.is_list(value) or isinstance(value, list | tuple)):
        raise ConfigError(f"experiment.{name} must be a list of numbers, got {value!r}")
    values = list(value)
    if length is not None and len(values) != length:
        raise ConfigError(f"experiment.{name} must have {length} values, got {len(values)}")
    if not values:
        raise ConfigError(f"experiment.{name} must not be empty")
    return [_number(v, f"{name}[{i}]", **bounds) for i, v in enumerate(values)]


def _flag(value, name: str) -> bool:
    if not isinstance(value, bool):
        raise ConfigError(f"experiment.{name} must be true or false, got {value!r}")
    return value


def _settings(cfg: DictConfig) -> SimpleNamespace:
    """Every field the experiment reads, validated up front (one-line ConfigErrors)."""
    exp = cfg.experiment

    def get(path):
        value = OmegaConf.select(exp, path, default="__missing__")
        if isinstance(value, str) and value == "__missing__":
            raise ConfigError(f"experiment.{path} is missing")
        return value

    num_particles = cfg.num_particles
    if isinstance(num_particles, bool) or not isinstance(num_particles, int) or num_particles < 1:
        raise ConfigError(f"num_particles must be a positive integer, got {num_particles!r}")
    if not isinstance(cfg.seed, int) or isinstance(cfg.seed, bool):
        raise ConfigError(f"seed must be an integer, got {cfg.seed!r}")
    world = get("world")
    if not OmegaConf.is_dict(world):
        raise ConfigError("experiment.world must be a mapping of building_world arguments")
    segments = _integer(get("features.segments"), "features.segments")
    width = _integer(get("camera.width"), "camera.width")
    if width < segments:
        raise ConfigError(f"experiment.camera.width ({width}) must be >= features.segments")
    k = _integer(get("sensor.k"), "sensor.k")
    if k > segments:
        raise ConfigError(f"experiment.sensor.k ({k}) must be <= features.segments ({segments})")
    occlusions = _numbers(get("occlusions"), "occlusions", low=0.0, high=1.0)
    if len(set(occlusions)) != len(occlusions):
        raise ConfigError(f"experiment.occlusions must be distinct, got {occlusions}")
    calibration_enabled = _flag(get("calibration.enabled"), "calibration.enabled")
    s = SimpleNamespace(
        seed=int(cfg.seed),
        progress=bool(cfg.progress),
        num_particles=int(num_particles),
        world=OmegaConf.to_container(world),
        height=_integer(get("camera.height"), "camera.height", 3),
        width=width,
        bins=_integer(get("features.bins"), "features.bins"),
        segments=segments,
        map_spacing=_number(get("map.spacing"), "map.spacing", low=0.0, low_open=True),
        map_clearance=_number(get("map.clearance"), "map.clearance", low=0.0),
        runs=_integer(get("runs"), "runs"),
        steps=_integer(get("steps"), "steps", 2),
        speed=_number(get("speed"), "speed", low=0.0, low_open=True),
        dt=_number(get("dt"), "dt", low=0.0, low_open=True),
        tour_spacing=_number(get("tour.spacing"), "tour.spacing", low=0.0, low_open=True),
        tour_clearance=_number(get("tour.clearance"), "tour.clearance", low=0.0),
        straight=_number(get("tour.straight_probability"), "tour.straight_probability", 0, 1),
        odometry_alphas=_numbers(
            get("odometry.alphas"), "odometry.alphas", 4, low=0.0, low_open=True
        ),
        scale_error=_number(get("odometry.scale_error"), "odometry.scale_error", -0.5, 0.5),
        drift_deg_per_m=_number(
            get("odometry.heading_drift_deg_per_m"), "odometry.heading_drift_deg_per_m"
        ),
        sun_rotation_deg=_number(
            get("lighting_change.sun_rotation_deg"), "lighting_change.sun_rotation_deg"
        ),
        strength=_number(get("lighting_change.strength"), "lighting_change.strength", 0.0),
        num_shadows=_integer(get("lighting_change.num_shadows"), "lighting_change.num_shadows", 0),
        occlusions=occlusions,
        noise_std=_number(get("noise_std"), "noise_std", 0.0),
        temperature=_number(
            get("sensor.temperature"), "sensor.temperature", low=0.0, low_open=True
        ),
        k=k,
        bandwidth=_number(get("sensor.bandwidth"), "sensor.bandwidth", low=0.0, low_open=True),
        num_neighbours=_integer(get("sensor.num_neighbours"), "sensor.num_neighbours"),
        filter_alphas=_numbers(get("filter.alphas"), "filter.alphas", 4, low=0.0, low_open=True),
        init_std=_numbers(get("filter.init_std"), "filter.init_std", 3, low=0.0),
        ess_threshold=_number(
            get("filter.ess_threshold"), "filter.ess_threshold", low=0.0, high=1.0, low_open=True
        ),
        interpolated=_flag(get("interpolated"), "interpolated"),
        rotation_estimate=_flag(get("rotation_estimate"), "rotation_estimate"),
        calibration=calibration_enabled,
    )
    if calibration_enabled:
        s.train_runs = _integer(get("calibration.runs"), "calibration.runs")
        s.train_steps = _integer(get("calibration.steps"), "calibration.steps", 2)
        s.train_particles = _integer(get("calibration.num_particles"), "calibration.num_particles")
        s.iterations = _integer(get("calibration.iterations"), "calibration.iterations")
        s.learning_rate = _number(
            get("calibration.learning_rate"), "calibration.learning_rate", low=0.0, low_open=True
        )
        s.soft_alpha = _number(
            get("calibration.soft_alpha"), "calibration.soft_alpha", 0.0, 1.0, low_open=True
        )
        s.calibration_loss = get("calibration.loss")
        if s.calibration_loss not in _CALIBRATION_LOSSES:
            raise ConfigError(
                f"experiment.calibration.loss must be one of {_CALIBRATION_LOSSES}, got "
                f"{s.calibration_loss!r}"
            )
        s.candidates = _integer(get("calibration.candidates"), "calibration.candidates")
        s.candidate_std = _numbers(
            get("calibration.candidate_std"), "calibration.candidate_std", 3, low=0.0
        )
    return s


# ------------------------------------------------------------------ simulation


def _lanes(scene, spacing: float, clearance: float):
    """The lane lattice (half a spacing off the reference lattice) and its usable edges:
    nodes ``[nx, ny, 2]``, free nodes, edges to the right ``[nx - 1, ny]`` and up
    ``[nx, ny - 1]`` whose points at 1/4, 1/2 and 3/4 are free too."""
    boxes = np.asarray(scene.region_boxes, np.float64)
    low, high = boxes[:, :2].min(axis=0), boxes[:, 2:].max(axis=0)
    xs = np.arange(low[0] + spacing, high[0] - 1e-6, spacing)
    ys = np.arange(low[1] + spacing, high[1] - 1e-6, spacing)
    nodes = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1)

    def free(points):
        flat = np.asarray(sim.free_space_mask(scene, points.reshape(-1, 2), clearance))
        return flat.reshape(points.shape[:-1])

    node_free = free(nodes)
    fractions = np.array([0.25, 0.5, 0.75])[:, None]

    def edge_free(a, b):
        inner = a[..., None, :] + fractions * (b - a)[..., None, :]
        return free(inner).all(axis=-1)

    right = node_free[:-1] & node_free[1:] & edge_free(nodes[:-1], nodes[1:])
    up = node_free[:, :-1] & node_free[:, 1:] & edge_free(nodes[:, :-1], nodes[:, 1:])
    return nodes, node_free, right, up


def _usable_moves(lanes, i: int, j: int) -> list[tuple[int, int]]:
    nodes, _, right, up = lanes
    nx, ny = nodes.shape[:2]
    usable = []
    for dx, dy in _MOVES:
        if dx == 1 and i < nx - 1 and right[i, j]:
            usable.append((dx, dy))
        elif dx == -1 and i > 0 and right[i - 1, j]:
            usable.append((dx, dy))
        elif dy == 1 and j < ny - 1 and up[i, j]:
            usable.append((dx, dy))
        elif dy == -1 and j > 0 and up[i, j - 1]:
            usable.append((dx, dy))
    return usable


def _tour(rng: np.random.Generator, lanes, length_m: float, spacing: float, straight: float):
    """Waypoints ``[K, 2]`` of a random drive on the lanes: straight on at a crossing with
    probability ``straight``, else a random other turn; back only at a dead end."""
    nodes, node_free = lanes[0], lanes[1]
    starts = [
        (int(i), int(j)) for i, j in np.argwhere(node_free) if len(_usable_moves(lanes, i, j)) >= 2
    ]
    if not starts:
        raise ConfigError(
            "experiment.tour: the lane lattice has no crossing (lower tour.spacing or "
            "tour.clearance)"
        )
    i, j = starts[rng.integers(len(starts))]
    options = _usable_moves(lanes, i, j)
    direction = options[rng.integers(len(options))]
    path = [(i, j)]
    while (len(path) - 1) * spacing < length_m + spacing:
        back = (-direction[0], -direction[1])
        forward = [m for m in _usable_moves(lanes, i, j) if m != back]
        if not forward:
            direction = back
        elif not (direction in forward and rng.uniform() < straight):
            turns = [m for m in forward if m != direction] or forward
            direction = turns[rng.integers(len(turns))]
        i, j = i + direction[0], j + direction[1]
        path.append((i, j))
    return np.array([nodes[a, b] for a, b in path])


def _drifting_odometry(key, truth, motion, scale_error: float, drift_rad_per_m: float):
    """Odometry increments: the model's noise, then a scale error and a heading bias."""
    noisy = sim.noisy_odometry(key, truth, motion)
    travelled = jnp.hypot(noisy[:, 0], noisy[:, 1])
    noisy = noisy.at[:, :2].multiply(1.0 + scale_error)
    return noisy.at[:, 2].add(drift_rad_per_m * travelled)


def _simulate_runs(s, key, lanes, num_runs: int, num_steps: int, stream: int):
    """True poses ``[B, T, 3]`` and odometry increments ``[B, T, 3]`` of seeded drives."""
    motion = OdometryMotionModel.create(alphas=s.odometry_alphas)
    drift = math.radians(s.drift_deg_per_m)
    truths, increments = [], []
    for run in range(num_runs):
        rng = np.random.default_rng((s.seed, stream, run))
        waypoints = _tour(rng, lanes, num_steps * s.speed * s.dt, s.tour_spacing, s.straight)
        truth = sim.waypoint_trajectory(
            jnp.asarray(waypoints, jnp.float32), num_steps, s.speed, s.dt
        )
        truths.append(truth)
        increments.append(
            _drifting_odometry(jax.random.fold_in(key, run), truth, motion, s.scale_error, drift)
        )
    return jnp.stack(truths), jnp.stack(increments)


_CHUNK = 100  # frames per jitted call: one compiled shape for every batch size


def _chunked(function, inputs, chunk: int = _CHUNK):
    """``function(*inputs)`` (jitted, on ``chunk`` frames) over a tuple of arrays with a
    leading frame axis: the last chunk is padded with copies of the last frame and the
    result trimmed."""
    count = jax.tree_util.tree_leaves(inputs)[0].shape[0]
    padded = -(-count // chunk) * chunk
    inputs = jax.tree_util.tree_map(
        lambda x: jnp.concatenate([x, jnp.repeat(x[-1:], padded - count, axis=0)]), inputs
    )
    outputs = [
        function(*(x[start : start + chunk] for x in inputs)) for start in range(0, padded, chunk)
    ]
    return jnp.concatenate(outputs)[:count]


def _render(world, poses, s):
    """Panoramas ``[*P, H, W, 3]`` at poses ``[*P, 3]``."""
    flat = poses.reshape(-1, 3)
    panoramas = _chunked(lambda p: sim.render_panoramas(world, p, s.height, s.width), (flat,))
    return panoramas.reshape(poses.shape[:-1] + panoramas.shape[1:])


def _observer(s):
    """``(keys [B, T], panoramas [B, T, H, W, 3], occlusion, condition [B])`` -> column
    histograms ``[B, T, W, bins]``: the run's lighting condition (gain 1, no cast and no
    shadow leave a panorama unchanged), people, camera noise; jitted over fixed chunks of
    frames (bounded memory, one compilation)."""

    def one(key, panorama, gain, cast, shadow, occlusion):
        key_light, key_people, key_noise = jax.random.split(key, 3)
        panorama = sim.apply_lighting(
            key_light, panorama, gain, cast, shadow, num_shadows=s.num_shadows
        )
        panorama, _ = sim.occlude(key_people, panorama, occlusion)
        panorama = sim.add_noise(key_noise, panorama, s.noise_std)
        return column_histograms(panorama, s.bins)

    frames = jax.jit(jax.vmap(one))

    def observe(keys, panoramas, occlusion, condition):
        runs, steps = panoramas.shape[:2]
        count = runs * steps
        inputs = (
            keys.reshape(count),
            panoramas.reshape((count,) + panoramas.shape[2:]),
            jnp.repeat(condition.gain, steps),
            jnp.repeat(condition.cast, steps, axis=0),
            jnp.repeat(condition.shadow_strength, steps),
            jnp.full((count,), occlusion, jnp.float32),
        )
        return _chunked(frames, inputs).reshape(runs, steps, s.width, s.bins)

    return observe


# ------------------------------------------------------------------ filtering


def _tracker(s, motion, num_particles: int):
    """Jitted ``(model, keys [B], starts [B, 3], increments [B, T, 3], observations
    [B, T, W, bins], world) -> particle means [B, T, 3]``."""

    def track(model, key, start, increments, observations, world):
        pf = filters.particle_filter(motion, model, "systematic", ess_threshold=s.ess_threshold)
        key_init, key_run = jax.random.split(key)
        particles = tracking_particles(key_init, start, num_particles, s.init_std)
        state = pf.init(key_init, particles)
        _, infos, _ = filters.run(pf, key_run, state, increments, observations, world)
        return infos.mean

    return jax.jit(jax.vmap(track, in_axes=(None, 0, 0, 0, 0, None)))


def _errors(estimates, truth):
    """Position (m) and absolute heading (deg) errors, NumPy, shapes of ``[..., T]``."""
    estimates, truth = np.asarray(estimates, np.float64), np.asarray(truth, np.float64)
    position = np.linalg.norm(estimates[..., :2] - truth[..., :2], axis=-1)
    difference = estimates[..., 2] - truth[..., 2]
    heading = np.degrees(np.abs(np.remainder(difference + np.pi, 2 * np.pi) - np.pi))
    return position, heading


def _by_occlusion(s, estimates, truth, odometry) -> dict:
    """``{str(level): {...}}`` from estimates ``[L, B, T, 3]`` (means over runs and time)."""
    odometry_position, odometry_heading = _errors(odometry, truth)
    table = {}
    for level, estimate in zip(s.occlusions, estimates, strict=True):
        position, heading = _errors(estimate, truth)
        table[str(float(level))] = {
            "mcl_position_error_m": float(position.mean()),
            "mcl_heading_error_deg": float(heading.mean()),
            "odometry_position_error_m": float(odometry_position.mean()),
            "odometry_heading_error_deg": float(odometry_heading.mean()),
            "mcl_final_position_error_m": float(position[:, -1].mean()),
            "mcl_position_error_p95_m": float(np.percentile(position, 95)),
            "mcl_position_error_m_sem": float(
                position.mean(axis=1).std(ddof=1) / math.sqrt(position.shape[0])
                if position.shape[0] > 1
                else 0.0
            ),
            "mcl_position_error_m_per_run": [float(v) for v in position.mean(axis=1)],
        }
    return table


def _averaged(table: dict) -> dict:
    rows = list(table.values())
    return {
        "mcl_position_error_m": float(np.mean([r["mcl_position_error_m"] for r in rows])),
        "mcl_heading_error_deg": float(np.mean([r["mcl_heading_error_deg"] for r in rows])),
    }


def _calibrate(s, motion, start_model, world, train, key):
    """Learn ``tau`` and the rank weights with ``calibration.loss``.

    ``"likelihood"``: the measurement likelihood at the known poses, normalised over a
    set of candidate poses, ``-(1/F) sum_f log [p(z_f | x*_f) / sum_c p(z_f | x_c)]``
    with ``x_c`` the true pose and ``calibration.candidates`` poses drawn around it
    (``candidate_std``), deterministic and full-batch. (The unnormalised
    ``log p = -d / tau`` alone has no optimum: it grows with ``tau``.)
    ``"tracking"``: :func:`jaxloc.calibration.tracking_loss` through the filter with
    soft resampling, a fresh filter key per step. Both losses are reported for the
    start and the learned values (the tracking loss averaged over 16 fixed filter keys
    not used in training, with its standard error).
    """
    starts, increments, observations, truth = train
    resampler = Soft(s.soft_alpha)
    key_candidates, key_fit, key_evaluate = jax.random.split(key, 3)
    frames = truth.reshape(-1, 3)
    noise = jax.random.normal(key_candidates, (frames.shape[0], s.candidates, 3))
    candidates = geometry.compose(
        frames[:, None, :], noise * jnp.asarray(s.candidate_std, noise.dtype).reshape(1, 1, 3)
    )
    flat_observations = observations.reshape((-1,) + observations.shape[2:])

    def likelihood_loss(model, data):
        world, observed, poses, others = data

        def one(observation, pose, alternatives):
            scored = jnp.concatenate([pose[None], alternatives], axis=0)
            log_likelihood = model.log_likelihood(observation, scored, world)
            return jax.nn.logsumexp(log_likelihood) - log_likelihood[0]

        return jnp.mean(jax.vmap(one)(observed, poses, others))

    def tracking(model, data, step_key):
        world, starts, increments, observations, truth = data
        keys = jax.random.split(step_key, starts.shape[0])

        def one(run_key, start, run_increments, run_observations, reference):
            particles = tracking_particles(run_key, start, s.train_particles, s.init_std)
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

        return jnp.mean(jax.vmap(one)(keys, starts, increments, observations, truth))

    likelihood_data = (world, flat_observations, frames, candidates)
    tracking_data = (world, starts, increments, observations, truth)
    # fit closes over its `data` argument, which XLA then constant-folds (a minute of
    # compilation for the per-frame arrays); so those ride along as frozen parameters
    # (float arrays only: the map, with its integer look-up table, stays `data`).
    learned_names = ("log_temperature", "segment_logits")
    options = dict(
        trainable=lambda names, leaf: names[0] == "0" and names[-1] in learned_names,
        progress=s.progress,
        description=f"schenderlein2007 calibration ({s.calibration_loss})",
    )
    optimizer = optax.adam(s.learning_rate)
    frozen = jax.lax.stop_gradient
    if s.calibration_loss == "likelihood":
        fitted = calibration.fit(
            (start_model, likelihood_data[1:]),
            lambda params, world: likelihood_loss(params[0], (world, *frozen(params[1]))),
            world,
            optimizer,
            s.iterations,
            **options,
        )
    else:
        fitted = calibration.fit(
            (start_model, tracking_data[1:]),
            lambda params, world, k: tracking(params[0], (world, *frozen(params[1])), k),
            world,
            optimizer,
            s.iterations,
            key=key_fit,
            **options,
        )
    fitted = fitted._replace(params=fitted.params[0])
    # The data are arguments, not closed-over constants (XLA would constant-fold them).
    evaluate_likelihood = jax.jit(likelihood_loss)
    evaluate_tracking = jax.jit(tracking)
    keys = [jax.random.fold_in(key_evaluate, i) for i in range(16)]
    losses = {}
    for name, model in (("hand_set", start_model), ("learned", fitted.params)):
        tracking_losses = [float(evaluate_tracking(model, tracking_data, k)) for k in keys]
        losses[name] = {
            "likelihood_nll": float(evaluate_likelihood(model, likelihood_data)),
            "tracking_loss_m2": float(np.mean(tracking_losses)),
            "tracking_loss_m2_sem": float(np.std(tracking_losses, ddof=1) / 4.0),
        }
    return fitted, losses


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


# ------------------------------------------------------------------ plots


def _plot_errors_over_time(path, s, times, curves: dict, odometry_error):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    levels = len(s.occlusions)
    fig, axes = plt.subplots(1, levels, figsize=(4.2 * levels, 3.6), sharey=True, squeeze=False)
    for index, (axis, level) in enumerate(zip(axes[0], s.occlusions, strict=True)):
        axis.plot(times, odometry_error, color="tab:orange", lw=1.2, label="odometry only")
        for (label, errors), colour in zip(curves.items(), _COLOURS, strict=False):
            axis.plot(times, errors[index], color=colour, lw=1.0, label=label)
        axis.axhline(
            PAPER_GPS_ODOMETRY_ERROR_M, color="k", ls=":", lw=0.8, label="paper GPS/odometry mean"
        )
        axis.set_title(f"{100 * level:.0f} % occluded, lighting changed")
        axis.set_xlabel("time [s]")
        axis.set_yscale("log")
        axis.grid(alpha=0.3)
    axes[0, 0].set_ylabel("mean position error over runs [m]")
    axes[0, 0].legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_trajectories(path, scene, references, truth, odometry, estimates: dict):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    fig, axis = plt.subplots(figsize=(10, 5.5))
    for x0, y0, x1, y1 in np.asarray(scene.obstacles):
        axis.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, color="0.6"))
    for x0, y0, x1, y1 in np.asarray(scene.region_boxes):
        axis.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ec="0.3", lw=0.6))
    axis.scatter(references[:, 0], references[:, 1], s=3, color="0.35", label="references")
    axis.plot(truth[:, 0], truth[:, 1], color="tab:green", lw=1.5, label="truth")
    axis.plot(odometry[:, 0], odometry[:, 1], color="tab:orange", lw=1.0, label="odometry")
    for (label, estimate), colour in zip(estimates.items(), _COLOURS[::2], strict=False):
        axis.plot(estimate[:, 0], estimate[:, 1], color=colour, lw=0.9, ls="--", label=label)
    axis.set_aspect("equal")
    axis.set_xlabel("x [m]")
    axis.set_ylabel("y [m]")
    axis.set_title("run 0: visual MCL (particle mean) vs odometry, lighting changed")
    axis.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ------------------------------------------------------------------ the experiment


def schenderlein2007_experiment(cfg: DictConfig, out: Outputs) -> dict:
    from tqdm.auto import tqdm

    s = _settings(cfg)
    began = time.perf_counter()
    stages = 6 + int(s.interpolated) + int(s.calibration) + int(s.rotation_estimate)
    bar = tqdm(total=stages, desc="schenderlein2007", disable=not s.progress, leave=False)

    stage_times = {}
    current = {}

    def stage(text):
        bar.set_postfix_str(text)
        current.update(name=text, start=time.perf_counter())

    def done():
        stage_times[current["name"]] = time.perf_counter() - current["start"]
        bar.update(1)

    key = jax.random.key(s.seed)
    key_world, key_map, key_test, key_train, key_light, key_observe, key_filter, key_fit = (
        jax.random.fold_in(key, i) for i in range(8)
    )

    # The campus and its visual map (map day).
    stage("world and map")
    try:
        scene = sim.building_world(key_world, **s.world)
        positions = sim.free_grid_positions(scene, s.map_spacing, s.map_clearance)
    except (TypeError, ValueError) as error:
        raise ConfigError(f"experiment.world / map: {error}") from None
    if positions.shape[0] < 2:
        raise ConfigError("experiment.map: fewer than 2 free reference places; lower map.spacing")
    headings = jax.random.uniform(key_map, (positions.shape[0], 1), minval=-math.pi, maxval=math.pi)
    reference_poses = jnp.concatenate([positions, headings], axis=1)
    visual_map = VisualMap.create(
        reference_poses,
        _render(scene.world, reference_poses, s),
        bins=s.bins,
        segments=s.segments,
    )
    done()

    # Drives, odometry and query panoramas.
    stage("drives and panoramas")
    lanes = _lanes(scene, s.tour_spacing, s.tour_clearance)
    truth, increments = _simulate_runs(s, key_test, lanes, s.runs, s.steps, stream=0)
    angle = math.radians(s.sun_rotation_deg)
    sun = np.asarray(scene.world.sun_direction, np.float64)
    turned_sun = np.array(
        [math.cos(angle) * sun[0] - math.sin(angle) * sun[1],
         math.sin(angle) * sun[0] + math.cos(angle) * sun[1]]
    )  # fmt: skip
    run_world = scene.world.replace(sun_direction=jnp.asarray(turned_sun, jnp.float32))
    conditions = jax.vmap(lambda k: sim.sample_lighting(k, s.strength))(
        jax.random.split(key_light, s.runs)
    )
    unchanged = conditions._replace(
        gain=jnp.ones_like(conditions.gain),
        cast=jnp.ones_like(conditions.cast),
        shadow_strength=jnp.zeros_like(conditions.shadow_strength),
    )
    panoramas = {"on": _render(run_world, truth, s), "off": _render(scene.world, truth, s)}
    done()
    stage("query features")
    observe = _observer(s)
    frame_keys = jax.random.split(key_observe, (s.runs, s.steps))
    observations = {
        light: jnp.stack(
            [
                observe(
                    frame_keys, panoramas[light], level, conditions if light == "on" else unchanged
                )
                for level in s.occlusions
            ]
        )
        for light in ("on", "off")
    }  # each [L, B, T, W, bins]: the same people and noise with and without the change
    del panoramas
    odometry = np.stack(
        [
            io.chain_increments(np.asarray(t[0]), np.asarray(u))
            for t, u in zip(truth, increments, strict=True)
        ]
    )
    done()

    # Visual MCL.
    motion = OdometryMotionModel.create(alphas=s.filter_alphas)
    track = _tracker(s, motion, s.num_particles)
    levels = len(s.occlusions)
    filter_keys = jax.random.split(key_filter, s.runs)

    def run_filter(model, observed):  # observed [C, B, T, W, bins] -> estimates [C, B, T, 3]
        conditions_count = observed.shape[0]
        flat = observed.reshape((conditions_count * s.runs,) + observed.shape[2:])
        estimates = track(
            model,
            filter_keys[jnp.tile(jnp.arange(s.runs), conditions_count)],
            jnp.tile(truth[:, 0], (conditions_count, 1)),
            jnp.tile(increments, (conditions_count, 1, 1)),
            flat,
            visual_map,
        )
        return np.asarray(estimates).reshape((conditions_count, s.runs) + estimates.shape[1:])

    stage("visual MCL, 3 of 6")
    paper_rule = AppearanceModel.create(temperature=s.temperature, k=s.k, segments=s.segments)
    # Separate calls of one shape: the learned model below reuses the compiled filter.
    estimates_on = run_filter(paper_rule, observations["on"])
    estimates_off = run_filter(paper_rule, observations["off"])
    done()
    stage("visual MCL, all segments")
    all_segments = AppearanceModel.create(
        temperature=s.temperature * s.segments / s.k, k=s.segments, segments=s.segments
    )
    estimates_all = run_filter(all_segments, observations["on"])
    done()

    by_occlusion = _by_occlusion(s, estimates_on, truth, odometry)
    result = {
        "by_occlusion": by_occlusion,
        "by_occlusion_all_segments": _by_occlusion(s, estimates_all, truth, odometry),
        "lighting_change": {
            "on": by_occlusion,
            "off": _by_occlusion(s, estimates_off, truth, odometry),
        },
    }
    curves = {
        f"visual MCL, {s.k} of {s.segments} segments": _errors(estimates_on, truth)[0].mean(1),
        f"visual MCL, all {s.segments}": _errors(estimates_all, truth)[0].mean(1),
    }
    trajectories = {"visual MCL, 0 % occluded": estimates_on[0, 0]}
    trajectories[f"visual MCL, {100 * s.occlusions[-1]:.0f} % occluded"] = estimates_on[-1, 0]

    if s.interpolated:
        stage("visual MCL, interpolated")
        interpolated = AppearanceModel.create(
            temperature=s.temperature,
            k=s.k,
            segments=s.segments,
            interpolate=True,
            bandwidth=s.bandwidth,
            num_neighbours=s.num_neighbours,
        )
        estimates_interpolated = run_filter(interpolated, observations["on"])
        result["by_occlusion_interpolated"] = _by_occlusion(
            s, estimates_interpolated, truth, odometry
        )
        done()

    if s.calibration:
        stage("calibration")
        start = time.perf_counter()
        train_truth, train_increments = _simulate_runs(
            s, key_train, lanes, s.train_runs, s.train_steps, stream=1
        )
        train_conditions = jax.vmap(lambda k: sim.sample_lighting(k, s.strength))(
            jax.random.split(jax.random.fold_in(key_light, 1), s.train_runs)
        )
        train_panoramas = _render(run_world, train_truth, s)
        train_keys = jax.random.split(
            jax.random.fold_in(key_observe, 1), (s.train_runs, s.train_steps)
        )
        train_observations = []
        for run in range(s.train_runs):  # occlusion levels cycled over the drives
            part = slice(run, run + 1)
            observed = observe(
                train_keys[part],
                train_panoramas[part],
                s.occlusions[run % levels],
                type(train_conditions)(*(field[part] for field in train_conditions)),
            )
            train_observations.append(observed[0])
        del train_panoramas
        fitted, evaluated = _calibrate(
            s,
            motion,
            paper_rule,
            visual_map,
            (train_truth[:, 0], train_increments, jnp.stack(train_observations), train_truth),
            key_fit,
        )
        learned_model = fitted.params
        estimates_learned = run_filter(learned_model, observations["on"])
        learned = _by_occlusion(s, estimates_learned, truth, odometry)
        result["calibration"] = {
            "loss": s.calibration_loss,
            "loss_description": _LOSS_DESCRIPTIONS[s.calibration_loss],
            "hand_set": {"by_occlusion": by_occlusion, **_averaged(by_occlusion)},
            "learned": {"by_occlusion": learned, **_averaged(learned)},
            "hand_set_temperature": float(paper_rule.temperature),
            "learned_temperature": float(learned_model.temperature),
            "hand_set_segment_weights": [float(w) for w in np.asarray(paper_rule.segment_weights)],
            "learned_segment_weights": [
                float(w) for w in np.asarray(learned_model.segment_weights)
            ],
            "training_losses": evaluated,
            "loss_history": {
                "first_5_iterations_mean": float(np.mean(fitted.losses[:5])),
                "last_5_iterations_mean": float(np.mean(fitted.losses[-5:])),
            },
            "iterations": s.iterations,
            "training_runs": s.train_runs,
            "training_steps": s.train_steps,
            "skipped_steps": int(fitted.skipped),
            "wall_time_s": time.perf_counter() - start,
        }
        curves["visual MCL, learned tau and weights"] = _errors(estimates_learned, truth)[0].mean(1)
        done()

    if s.rotation_estimate:
        stage("heading from rotation")
        flat_truth = truth.reshape(-1, 3)
        result["rotation_heading_error_deg"] = {
            str(float(level)): float(
                jnp.mean(
                    _rotation_errors(
                        observations["on"][index].reshape((-1, s.width, s.bins)),
                        flat_truth,
                        visual_map,
                    )
                )
            )
            for index, level in enumerate(s.occlusions)
        }
        done()

    stage("plots")
    times = np.arange(s.steps) * s.dt
    _plot_errors_over_time(
        out.path("errors_over_time.png"), s, times, curves, _errors(odometry, truth)[0].mean(0)
    )
    _plot_trajectories(
        out.path("trajectories.png"),
        scene,
        np.asarray(visual_map.poses),
        np.asarray(truth[0]),
        odometry[0],
        trajectories,
    )
    io.write_tum(out.path("trajectory_truth.tum"), times, np.asarray(truth[0]))
    io.write_tum(out.path("trajectory_estimate.tum"), times, estimates_on[0, 0])
    io.write_tum(out.path("trajectory_odometry.tum"), times, odometry[0])
    done()
    bar.close()

    path_lengths = np.sum(np.linalg.norm(np.diff(np.asarray(truth)[..., :2], axis=1), axis=-1), 1)
    result.update(
        world="building_world (outdoor campus)",
        area_m=[float(v) for v in np.ptp(np.asarray(scene.region_boxes).reshape(-1, 2), axis=0)],
        num_references=int(visual_map.num_references),
        reference_spacing_m=s.map_spacing,
        runs=s.runs,
        steps=s.steps,
        run_length_m=float(path_lengths.mean()),
        num_particles=s.num_particles,
        occlusions=s.occlusions,
        paper_gps_odometry_position_error_m=PAPER_GPS_ODOMETRY_ERROR_M,
        stage_wall_time_s=stage_times,
        wall_time_s=time.perf_counter() - began,
    )
    return result
