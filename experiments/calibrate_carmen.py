"""``experiment=calibrate_carmen``: learn laser-model parameters on the development logs,
track the held-out logs with them.

Training data: the development CARMEN logs (``experiment.train_datasets``, a subset of
intel, aces, csail) at their SLAM-corrected poses, at most ``experiment.max_train_scans``
evenly spaced scans per log, beams selected as the runner does
(:func:`experiments.run.laser_observations`). For the beam model the expected ranges
``z*`` are ray-cast at the corrected laser poses with the model's own
:meth:`~jaxloc.sensors.BeamModel.expected_ranges` (mounting ``laser_pose`` honoured).

The parameter sets (``SETS``), besides the hand-tuned one:

* ``em_beam``: :func:`jaxloc.calibration.em_beam_intrinsics` (Prob. Rob. table 6.2)
  from ``experiment.start_beam``;
* ``gd_beam``: :func:`jaxloc.calibration.fit` (optax Adam) on
  :func:`jaxloc.calibration.beam_nll` from the same start and on the same beams;
* ``gd_likelihood_field``: ``fit`` on :func:`jaxloc.calibration.measurement_nll` of the
  config's :class:`~jaxloc.sensors.LikelihoodFieldModel` (hit / rand logits and sigma),
  the scan-weighted mean over the training logs (the cached table is never used in the
  loss; tracking uses :func:`experiments.run.prepare_sensor` per map);
* ``evidence_likelihood_field``: the likelihood field learned *through the particle
  filter* from odometry and scans alone: Adam on the negative log-evidence
  :func:`jaxloc.calibration.negative_log_evidence` (stop-gradient resampling) of
  random windows of ``experiment.filter_fit.window`` consecutive scans of every
  training log, the filter started around the corrected pose at the window's start;
* ``e2e_likelihood_field``: the same windows, Adam on the end-to-end tracking error
  :func:`jaxloc.calibration.tracking_loss` against the corrected poses (soft
  resampling, ``experiment.filter_fit.soft_alpha``);
* ``tempered_e2e_likelihood_field``: as ``e2e_likelihood_field`` with the tempering
  factor learned too (:class:`~jaxloc.sensors.Tempered`);
* ``robust_e2e_likelihood_field``: as ``tempered_e2e_likelihood_field`` on windows
  whose odometry is further corrupted, per step and per Adam step, by a draw from the
  filter's own odometry model (alphas x ``experiment.filter_fit.robust_odometry_noise``);
* ``mixed_e2e_likelihood_field``: as ``tempered_e2e_likelihood_field``, every window
  scored at each corruption level of ``experiment.filter_fit.mixed_odometry_noise``
  (``0``: as recorded) and the losses averaged;
* ``evidence_motion``: the odometry alphas learned on the same windows by the filter's
  negative log-evidence (stop-gradient resampling), the ``default`` field frozen (read
  bilinearly during the fit, so that the evidence is differentiable in the particle
  poses); it tracks with the default field and the learned alphas;
* ``dro_evidence_motion``: as ``evidence_motion``, with the worst training log's
  negative log-evidence per step as the loss (the maximum over the logs, a worst-group
  objective as in group distributionally robust optimisation) instead of their mean;
* ``default``: the config sensor as it is.

The tempering factor ``experiment.temperature`` is static and the same for every set
but the two that learn it (a per-beam NLL assumes independent beams and cannot choose
it; the filter's tracking error can). Every set then
tracks every log of ``experiment.eval_datasets`` (held out) and
``experiment.dev_eval_datasets`` (reference) with the filter of ``experiment=carmen``.
``experiment.sets`` (null: all) restricts the fitted and tracked sets to a list that
includes ``default``.
"""

from __future__ import annotations

import math
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax
from omegaconf import DictConfig, OmegaConf

from experiments.run import (
    ConfigError,
    Outputs,
    _load_carmen,
    build_filter,
    build_models,
    carmen_controls,
    laser_observations,
    positive_int,
    prepare_sensor,
    run_tracking,
    summarise,
)
from jaxloc import calibration, io
from jaxloc.sensors import BeamModel, LikelihoodFieldModel

__all__ = ["calibrate_carmen_experiment", "DEVELOPMENT_LOGS", "HELD_OUT_LOGS", "SETS"]

DEVELOPMENT_LOGS = ("intel", "aces", "csail")
"""CARMEN logs that may be used for training and tuning (../shared/data/README.md)."""

HELD_OUT_LOGS = (
    "freiburg-079",
    "freiburg-101",
    "orebro",
    "fhw",
    "edmonton",
    "belgioioso",
    "acapulco",
    "infinite-corridor",
    "freiburg-campus",
)
"""Evaluation logs: reported on, never trained or tuned on."""

SETS = (
    "default",
    "em_beam",
    "gd_beam",
    "gd_likelihood_field",
    "evidence_likelihood_field",
    "e2e_likelihood_field",
    "tempered_e2e_likelihood_field",
    "robust_e2e_likelihood_field",
    "mixed_e2e_likelihood_field",
    "evidence_motion",
    "dro_evidence_motion",
)
"""The parameter sets, in report order."""

LEARNED_MOTION_SETS = ("evidence_motion", "dro_evidence_motion")
"""Sets that track with learned odometry alphas (the others use ``motion.alphas``)."""

LEARNED_TEMPERATURE_SETS = (
    "tempered_e2e_likelihood_field",
    "robust_e2e_likelihood_field",
    "mixed_e2e_likelihood_field",
)
"""Sets whose tempering factor is learned (the others share ``experiment.temperature``)."""

TRACKED_DIVERGED_FRACTION = 0.05
"""A log counts as tracked when fewer than this fraction of its steps are > 0.5 m off."""


# ------------------------------------------------------------------ configuration


def _positive_int(exp: DictConfig, key: str) -> int:
    return positive_int(exp[key], f"experiment.{key}")


def _positive_float(exp: DictConfig, key: str) -> float:
    value = exp[key]
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"experiment.{key} must be a positive number, got {value!r}")
    if not math.isfinite(float(value)) or float(value) <= 0.0:
        raise ConfigError(f"experiment.{key} must be a positive number, got {value!r}")
    return float(value)


def _dataset_list(exp: DictConfig, key: str, allowed: tuple[str, ...], role: str, empty_ok: bool):
    value = exp[key]
    names = list(value) if OmegaConf.is_list(value) else None
    if names is None or not all(isinstance(n, str) for n in names):
        raise ConfigError(f"experiment.{key} must be a list of CARMEN dataset names, got {value!r}")
    if not names and not empty_ok:
        raise ConfigError(f"experiment.{key} must name at least one dataset")
    if len(set(names)) != len(names):
        raise ConfigError(f"experiment.{key} lists a dataset twice: {names}")
    for name in names:
        if name not in io.CARMEN_DATASETS:
            raise ConfigError(
                f"experiment.{key}: unknown CARMEN dataset {name!r}; known: "
                f"{', '.join(io.CARMEN_DATASETS)}"
            )
        if name not in allowed:
            raise ConfigError(
                f"experiment.{key}: {name!r} is not a {role} log; allowed: {', '.join(allowed)}"
            )
    return names


def check_config(cfg: DictConfig) -> dict:
    """Validate ``experiment.*`` of this experiment; returns the parsed settings.

    Training may only use development logs and evaluation only held-out logs, so a
    held-out log can never reach the fit.

    Raises:
        ConfigError: one line naming the bad field.
    """
    exp = cfg.experiment
    settings = {
        "train": _dataset_list(exp, "train_datasets", DEVELOPMENT_LOGS, "development", False),
        "eval": _dataset_list(exp, "eval_datasets", HELD_OUT_LOGS, "held-out", False),
        "dev_eval": _dataset_list(exp, "dev_eval_datasets", DEVELOPMENT_LOGS, "development", True),
        "max_train_scans": _positive_int(exp, "max_train_scans"),
        "temperature": _positive_float(exp, "temperature"),
        "beam_max_range": _positive_float(exp, "beam_max_range"),
        "beam_num_particles": _positive_int(exp, "beam_num_particles"),
        "em_iterations": _positive_int(exp, "em_iterations"),
        "gd_steps": _positive_int(exp, "gd_steps"),
        "gd_learning_rate": _positive_float(exp, "gd_learning_rate"),
        "eval_seeds": _positive_int(exp, "eval_seeds"),
        "beam_eval_seeds": _positive_int(exp, "beam_eval_seeds"),
    }
    if not OmegaConf.is_dict(exp.get("filter_fit")):
        raise ConfigError("experiment.filter_fit must be a mapping")
    ff = exp.filter_fit
    settings["filter_fit"] = {
        "steps": _positive_int(ff, "steps"),
        "learning_rate": _positive_float(ff, "learning_rate"),
        "window": _positive_int(ff, "window"),
        "num_particles": _positive_int(ff, "num_particles"),
        "soft_alpha": _positive_float(ff, "soft_alpha"),
    }
    noise = ff.get("robust_odometry_noise")
    if isinstance(noise, bool) or not isinstance(noise, int | float) or not float(noise) > 0.0:
        raise ConfigError(
            f"experiment.filter_fit.robust_odometry_noise must be a number > 0, got {noise!r}"
        )
    settings["filter_fit"]["robust_odometry_noise"] = float(noise)
    mixed = ff.get("mixed_odometry_noise")
    levels = list(mixed) if OmegaConf.is_list(mixed) else None
    if (
        not levels
        or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in levels)
        or not all(math.isfinite(float(v)) and float(v) >= 0.0 for v in levels)
    ):
        raise ConfigError(
            "experiment.filter_fit.mixed_odometry_noise must be a non-empty list of numbers "
            f">= 0, got {mixed!r}"
        )
    settings["filter_fit"]["mixed_odometry_noise"] = [float(v) for v in levels]
    chosen = exp.get("sets")
    if chosen is None:
        settings["sets"] = list(SETS)
    else:
        names = list(chosen) if OmegaConf.is_list(chosen) else None
        unknown = [n for n in names or [] if n not in SETS]
        if not names or unknown or "default" not in names:
            raise ConfigError(
                f"experiment.sets must be null or a list of sets including 'default' "
                f"(known: {', '.join(SETS)}), got {chosen!r}"
            )
        settings["sets"] = [n for n in SETS if n in names]
    if settings["filter_fit"]["soft_alpha"] > 1.0:
        raise ConfigError(
            f"experiment.filter_fit.soft_alpha must be in (0, 1], got {ff.soft_alpha}"
        )
    tol = exp.em_tol
    if isinstance(tol, bool) or not isinstance(tol, int | float) or not float(tol) >= 0.0:
        raise ConfigError(f"experiment.em_tol must be a number >= 0, got {tol!r}")
    settings["em_tol"] = float(tol)
    max_eval = exp.max_eval_scans
    if max_eval is not None and (
        isinstance(max_eval, bool) or not isinstance(max_eval, int) or max_eval < 2
    ):
        raise ConfigError(
            f"experiment.max_eval_scans must be null or an integer >= 2, got {max_eval!r}"
        )
    settings["max_eval_scans"] = max_eval
    if not OmegaConf.is_dict(exp.start_beam):
        raise ConfigError(f"experiment.start_beam must be a mapping, got {exp.start_beam!r}")
    try:
        settings["start_beam"] = BeamModel.create(
            **OmegaConf.to_container(exp.start_beam, resolve=True),
            max_range=settings["beam_max_range"],
            temperature=settings["temperature"],
        )
    except (TypeError, ValueError) as error:
        raise ConfigError(f"experiment.start_beam: {error}") from None
    return settings


def _config_for(cfg: DictConfig, dataset: str) -> DictConfig:
    return OmegaConf.merge(cfg, {"dataset": dataset})


# ------------------------------------------------------------------ training data


def _subsample(num_scans: int, max_scans: int) -> np.ndarray:
    """At most ``max_scans`` evenly spaced scan indices of ``range(num_scans)``."""
    if num_scans <= max_scans:
        return np.arange(num_scans)
    return np.unique(np.round(np.linspace(0, num_scans - 1, max_scans)).astype(np.int64))


def _expected_ranges(model: BeamModel, poses, scans, grid):
    """``z* [S, M]`` ray-cast from each corrected pose along its scan's selected beams."""

    @jax.jit
    def cast(pose_chunk, angle_chunk):
        return jax.vmap(lambda p, a: model.expected_ranges(p[None, :], a, grid)[0])(
            pose_chunk, angle_chunk
        )

    chunk = 256
    parts = []
    for start in range(0, poses.shape[0], chunk):
        stop = min(start + chunk, poses.shape[0])
        pose_chunk = jnp.asarray(poses[start:stop])
        angle_chunk = scans.beam_angles[start:stop]
        pad = chunk - (stop - start)
        if pad:  # one compiled shape: pad the last chunk with its last scan
            pose_chunk = jnp.concatenate([pose_chunk, jnp.repeat(pose_chunk[-1:], pad, 0)])
            angle_chunk = jnp.concatenate([angle_chunk, jnp.repeat(angle_chunk[-1:], pad, 0)])
        parts.append(np.asarray(cast(pose_chunk, angle_chunk))[: stop - start])
    return np.concatenate(parts)


def training_data(cfg: DictConfig, settings: dict, lf_sensor: LikelihoodFieldModel) -> dict:
    """Beam-model arrays (flattened over scans and beams) and per-log likelihood-field data."""
    beam = settings["start_beam"]
    ranges, expected, masks, lf_logs, counts = [], [], [], [], {}
    for name in settings["train"]:
        log, grid = _load_carmen(_config_for(cfg, name))
        pick = _subsample(log.num_scans, settings["max_train_scans"])
        poses = np.asarray(log.poses[pick], np.float32)
        beam_scans = laser_observations(log.ranges[pick], log.beam_angles, cfg, beam)
        z_star = _expected_ranges(beam, poses, beam_scans, grid)
        ranges.append(np.asarray(beam_scans.ranges).reshape(-1))
        expected.append(z_star.reshape(-1))
        masks.append(np.asarray(beam_scans.mask).reshape(-1))
        lf_scans = laser_observations(log.ranges[pick], log.beam_angles, cfg, lf_sensor)
        lf_logs.append((lf_scans, jnp.asarray(poses), grid))
        counts[name] = int(pick.size)
    mask = np.concatenate(masks)
    expected_all = np.concatenate(expected)
    mask &= np.isfinite(expected_all)
    return {
        "beam": (
            jnp.asarray(np.concatenate(ranges), jnp.float32),
            jnp.asarray(expected_all, jnp.float32),
            jnp.asarray(mask),
        ),
        "lf": tuple(lf_logs),
        "scans_per_log": counts,
        "beams": int(mask.sum()),
    }


# ------------------------------------------------------------------ fitting


def _beam_params(model: BeamModel) -> dict:
    weights = np.asarray(model.weights, np.float64)
    return {
        "z_hit": float(weights[0]),
        "z_short": float(weights[1]),
        "z_max": float(weights[2]),
        "z_rand": float(weights[3]),
        "sigma_hit": float(model.sigma_hit),
        "lambda_short": float(model.lambda_short),
        "max_range": float(model.max_range),
        "temperature": float(model.temperature),
    }


def _lf_params(model: LikelihoodFieldModel) -> dict:
    weights = np.asarray(model.weights, np.float64)
    return {
        "z_hit": float(weights[0]),
        "z_rand": float(weights[1]),
        "sigma": float(model.sigma),
        "max_range": float(model.max_range),
        "temperature": float(model.temperature),
    }


def lf_loss(sensor: LikelihoodFieldModel, logs) -> jax.Array:
    """Scan-weighted mean of :func:`measurement_nll` over the training logs (no table)."""
    total = sum(int(poses.shape[0]) for _, poses, _ in logs)
    loss = jnp.float32(0.0)
    for scans, poses, grid in logs:
        weight = jnp.float32(poses.shape[0] / total)
        loss = loss + weight * calibration.measurement_nll(sensor, scans, poses, grid)
    return loss


def fit_models(cfg: DictConfig, settings: dict, data: dict, lf_start: LikelihoodFieldModel):
    """EM and Adam on the beam model, Adam on the likelihood field; returns models and record."""
    start = settings["start_beam"]
    ranges, expected, mask = data["beam"]
    num_iterations, tol = settings["em_iterations"], settings["em_tol"]
    em = jax.jit(
        lambda m, r, e, k: calibration.em_beam_intrinsics(
            m, r, e, k, num_iterations=num_iterations, tol=tol
        )
    )
    begin = time.perf_counter()
    compiled = em.lower(start, ranges, expected, mask).compile()
    em_compile = time.perf_counter() - begin
    begin = time.perf_counter()
    em_result = jax.block_until_ready(compiled(start, ranges, expected, mask))
    em_wall = time.perf_counter() - begin

    nll = jax.jit(calibration.beam_nll)
    start_nll = float(nll(start, ranges, expected, mask))
    em_nll = float(nll(em_result.model, ranges, expected, mask))

    optimizer = optax.adam(settings["gd_learning_rate"])
    gd = calibration.fit(
        start,
        lambda model, d: calibration.beam_nll(model, *d),
        data["beam"],
        optimizer,
        settings["gd_steps"],
        progress=bool(cfg.progress),
        description="fit beam model (Adam)",
    )
    # The likelihood field is fitted untempered (a constant factor on the loss does not
    # move its minimiser); the tracking temperature is put back afterwards.
    lf_fit = calibration.fit(
        calibration.uncached(lf_start).replace(temperature=1.0),
        lf_loss,
        data["lf"],
        optax.adam(settings["gd_learning_rate"]),
        settings["gd_steps"],
        progress=bool(cfg.progress),
        description="fit likelihood field (Adam)",
    )
    lf_beams = np.mean(
        [float(np.sum(scans.mask)) / scans.mask.shape[0] for scans, _, _ in data["lf"]]
    )
    lf_start_nll = float(
        jax.jit(lf_loss)(calibration.uncached(lf_start).replace(temperature=1.0), data["lf"])
    )

    temperature = settings["temperature"]
    models = {
        "default": lf_start,
        "em_beam": em_result.model.replace(temperature=temperature),
        "gd_beam": gd.params.replace(temperature=temperature),
        "gd_likelihood_field": lf_fit.params.replace(temperature=temperature),
    }
    history = np.asarray(em_result.nll_history)
    record = {
        "start_nll": start_nll,
        "em_final_nll": em_nll,
        "gd_final_nll": float(gd.final_loss),
        "gd_beats_em": bool(gd.final_loss <= em_nll),
        "em_wall_time_s": em_wall,
        "em_compile_time_s": em_compile,
        "em_iterations": int(em_result.iterations),
        "em_nll_history": [float(v) for v in history[np.isfinite(history)]],
        "gd_wall_time_s": float(gd.wall_time_s),
        "gd_compile_time_s": float(gd.compile_time_s),
        "gd_iterations": int(settings["gd_steps"]),
        "gd_skipped_steps": int(gd.skipped),
        "gd_learning_rate": settings["gd_learning_rate"],
        "gd_likelihood_field": {
            "start_nll_per_scan": lf_start_nll,
            "final_nll_per_scan": float(lf_fit.final_loss),
            "final_nll_per_beam": float(lf_fit.final_loss) / float(lf_beams),
            "wall_time_s": float(lf_fit.wall_time_s),
            "compile_time_s": float(lf_fit.compile_time_s),
            "iterations": int(settings["gd_steps"]),
            "skipped_steps": int(lf_fit.skipped),
        },
        "nll_units": "nats, untempered: beam model per beam; likelihood field per scan and beam",
    }
    return models, record


def filter_fit(
    cfg: DictConfig,
    settings: dict,
    lf_start: LikelihoodFieldModel,
    loss_kind: str,
    *,
    window: int | None = None,
    learn_temperature: bool = False,
    odometry_noise: float | tuple[float, ...] = 0.0,
    learn_motion: bool = False,
    worst_log: bool = False,
):
    """The likelihood field learned through the particle filter on the training logs.

    Each Adam step draws, per training log, a window of ``window`` consecutive scans
    at a random offset (``fold_in(key, step)``), starts ``num_particles`` particles
    around the corrected pose before the window (``filter.init_std``) and scores the
    filter run: ``loss_kind="evidence"`` is ``-(1/W) log Z_hat`` (stop-gradient
    resampling; no ground truth beyond the start), ``"tracking"`` the mean squared
    pose error against the corrected poses (soft resampling). The loss is the mean
    over logs. The mixture logits and ``log_sigma`` train; with ``learn_temperature``
    the model is wrapped in :class:`~jaxloc.sensors.Tempered` and the tempering factor
    trains too (returned as a plain model with the learned static temperature).

    ``odometry_noise = k > 0`` corrupts each window's odometry further, every step,
    with a draw from the filter's own odometry motion model with alphas scaled by
    ``k``: ``u' ~ p(u' | 0, u)``, a fresh draw per Adam step. The training windows
    then carry (at least) the odometry error the filter claims to tolerate, so the
    loss rewards a likelihood that keeps track under it, not only one that is sharp
    on the development logs' good odometry. A tuple of levels scores every window once
    per level (``0``: the window as recorded) and averages: the loss then asks for a
    likelihood that tracks under each. ``window`` overrides ``filter_fit.window``.

    ``learn_motion=True`` trains the odometry alphas instead (``raw_alphas``, from
    ``motion.alphas``), the likelihood field ``lf_start`` frozen; returns the motion model.
    ``worst_log=True`` takes the maximum of the per-log losses instead of their mean
    (a worst-group objective: the parameters must suit the hardest training log).
    """
    from jaxloc.filters.differentiable import Soft, StopGradient
    from jaxloc.motion import OdometryMotionModel
    from jaxloc.sensors import Tempered

    ff = settings["filter_fit"]
    window = ff["window"] if window is None else int(window)
    num_particles = ff["num_particles"]
    motion, _ = build_models(cfg)
    levels = (
        tuple(odometry_noise) if isinstance(odometry_noise, tuple | list) else (odometry_noise,)
    )
    corruptions = []
    for level in levels:
        if level <= 0.0:
            corruptions.append(None)
            continue
        if not isinstance(motion, OdometryMotionModel):
            raise ConfigError("calibrate_carmen: odometry_noise needs the odometry motion model")
        corruptions.append(
            OdometryMotionModel.create(alphas=[level * float(a) for a in np.asarray(motion.alphas)])
        )
    std = jnp.asarray(list(cfg.filter.init_std), jnp.float32)
    logs, lengths = [], []
    for name in settings["train"]:
        run_cfg = _config_for(cfg, name)
        log, grid = _load_carmen(run_cfg)
        if log.num_scans < window + 2:
            raise ConfigError(
                f"experiment.filter_fit.window={window} is longer than {name} "
                f"({log.num_scans} scans)"
            )
        controls, _, _ = carmen_controls(run_cfg, log, motion)
        if isinstance(controls, tuple):
            raise ConfigError("calibrate_carmen: filter_fit needs missing_odometry.enabled=false")
        scans = laser_observations(log.ranges, log.beam_angles, run_cfg, lf_start)
        logs.append((controls, scans, jnp.asarray(log.poses, jnp.float32), grid))
        lengths.append(int(log.num_scans))
    resampler = StopGradient() if loss_kind == "evidence" else Soft(ff["soft_alpha"])

    # Learning the alphas, the frozen field is read bilinearly: with the nearest cell the
    # evidence is piecewise constant in the particle poses, so the reparameterised motion
    # draws get no gradient (tried: the alphas did not move from their start).
    frozen_sensor = (
        calibration.uncached(lf_start).replace(interpolation="bilinear") if learn_motion else None
    )

    def loss(params, data, key):
        motion_now, sensor = (params, frozen_sensor) if learn_motion else (motion, params)
        # The mean keeps its running sum over every (log, level) in order: summing the
        # per-log values instead would round differently and change the recorded
        # trainings of the mean sets (mixed_ has two levels per log).
        total, per_log = jnp.float32(0.0), []
        for index, ((controls, scans, poses, grid), length) in enumerate(
            zip(data, lengths, strict=True)
        ):
            log_key = jax.random.fold_in(key, index)
            start = jax.random.randint(log_key, (), 0, length - window - 1)

            def window_of(x, start=start):
                return jax.lax.dynamic_slice_in_dim(x[1:], start, window)

            pose0 = jax.lax.dynamic_index_in_dim(poses, start, keepdims=False)
            noise = jax.random.normal(log_key, (num_particles, 3)) * std[None, :]
            particles = pose0[None, :] + noise
            window_scans = jax.tree_util.tree_map(window_of, scans)
            log_total = jnp.float32(0.0)
            for level_index, corruption in enumerate(corruptions):
                window_controls = window_of(controls)
                if corruption is not None:
                    noise_key = jax.random.fold_in(log_key, 1 + 100 * level_index)
                    noise_keys = jax.random.split(noise_key, window)
                    window_controls = jax.vmap(
                        lambda k, u, c=corruption: c.sample(k, jnp.zeros((1, 3), u.dtype), u)[0]
                    )(noise_keys, window_controls)
                run = (motion_now, sensor, log_key, particles, window_controls, window_scans)
                if loss_kind == "evidence":
                    value = calibration.negative_log_evidence(*run, grid, resampler)
                else:
                    value = calibration.tracking_loss(*run, window_of(poses), grid, resampler)
                total, log_total = total + value, log_total + value
            per_log.append(log_total / len(corruptions))
        if worst_log:
            return jnp.max(jnp.stack(per_log))
        return total / (len(lengths) * len(corruptions))

    start = calibration.uncached(lf_start)
    trainable = ("mixture_logits", "log_sigma")
    if learn_motion:
        if not isinstance(motion, OdometryMotionModel):
            raise ConfigError("calibrate_carmen: evidence_motion needs the odometry motion model")
        start, trainable = motion, ("raw_alphas",)
    elif learn_temperature:
        start = Tempered.create(start)
        trainable = (*trainable, "log_temperature")
    result = calibration.fit(
        start,
        loss,
        tuple(logs),
        optax.adam(ff["learning_rate"]),
        ff["steps"],
        key=jax.random.key(int(cfg.seed) + 17),
        trainable=trainable,
        progress=bool(cfg.progress),
        description=(
            f"odometry alphas through the filter ({loss_kind})"
            if learn_motion
            else f"likelihood field through the filter ({loss_kind})"
        ),
    )
    params = result.params.to_sensor() if learn_temperature and not learn_motion else result.params
    record = {
        "loss": loss_kind,
        "start_loss": float(result.losses[0]),
        "final_loss": float(result.final_loss),
        "loss_history": [float(v) for v in result.losses],
        "wall_time_s": float(result.wall_time_s),
        "compile_time_s": float(result.compile_time_s),
        "skipped_steps": int(result.skipped),
        **ff,
        "window": window,
        "learn_temperature": bool(learn_temperature),
        "learn_motion": bool(learn_motion),
        "worst_log": bool(worst_log),
        "odometry_noise": [float(v) for v in levels] if len(levels) > 1 else float(levels[0]),
    }
    return params, record


# ------------------------------------------------------------------ evaluation


def track_log(
    cfg: DictConfig, name: str, models: dict, settings: dict, motions: dict | None = None
) -> dict:
    """Track one log with every parameter set; per set the ``summarise`` metrics and timing.
    ``motions`` maps a set to its learned motion model (else the config's)."""
    run_cfg = _config_for(cfg, name)
    log, grid = _load_carmen(run_cfg)
    limit = settings["max_eval_scans"] or log.num_scans
    steps = min(limit, log.num_scans)
    config_motion, _ = build_models(run_cfg)
    reference = log.poses[:steps]
    results = {}
    for set_name, model in models.items():
        learned_motion = (motions or {}).get(set_name)
        motion = config_motion if learned_motion is None else learned_motion
        controls, motion, _ = carmen_controls(run_cfg, log, motion)
        controls = jax.tree_util.tree_map(lambda x: x[:steps], controls)
        is_beam = isinstance(model, BeamModel)
        scans = laser_observations(log.ranges[:steps], log.beam_angles, run_cfg, model)
        sensor = prepare_sensor(model, grid)
        pf = build_filter(run_cfg, motion, sensor)
        num_particles = settings["beam_num_particles"] if is_beam else int(cfg.num_particles)
        num_seeds = settings["beam_eval_seeds"] if is_beam else settings["eval_seeds"]
        runs = []
        for seed in range(num_seeds):
            tracked = run_tracking(
                OmegaConf.merge(run_cfg, {"snapshot_every": 0}),
                pf,
                jax.random.key(int(cfg.seed) + seed),
                reference[0],
                controls,
                scans,
                grid,
                num_particles,
                f"{name} {set_name} seed {seed}",
            )
            summary = summarise(tracked.infos.mean, reference)
            summary.update(
                wall_time_s=float(tracked.wall_time_s),
                compile_time_s=float(tracked.compile_time_s),
                degenerate_steps=int(np.sum(tracked.infos.degenerate)),
            )
            runs.append(summary)
        # Over seeds: the median RMSE (one lost seed does not swamp it), the mean
        # diverged fraction (it does count), and every seed's values.
        result = {
            key: float(np.mean([r[key] for r in runs]))
            for key in runs[0]
            if key not in ("position_rmse_m", "wall_time_s", "compile_time_s")
        }
        result.update(
            position_rmse_m=float(np.median([r["position_rmse_m"] for r in runs])),
            position_rmse_m_per_seed=[r["position_rmse_m"] for r in runs],
            diverged_fraction_per_seed=[r["diverged_fraction"] for r in runs],
            tracked_seeds=int(
                sum(r["diverged_fraction"] < TRACKED_DIVERGED_FRACTION for r in runs)
            ),
            seeds=num_seeds,
            steps=int(steps),
            num_particles=int(num_particles),
            wall_time_s=float(sum(r["wall_time_s"] for r in runs)),
            compile_time_s=float(sum(r["compile_time_s"] for r in runs)),
            ms_per_step=1e3 * float(np.mean([r["wall_time_s"] for r in runs])) / steps,
        )
        results[set_name] = result
    return results


def summary_counts(heldout: dict, sets=SETS) -> dict:
    """Per set: mean RMSE over the tracked held-out logs, their number, the median RMSE,
    the number of tracked runs and the mean diverged fraction (all logs, all seeds)."""
    counts = {}
    logs = list(heldout)
    tracked_by_all = [
        n
        for n in logs
        if all(heldout[n][s]["diverged_fraction"] < TRACKED_DIVERGED_FRACTION for s in sets)
    ]
    for set_name in sets:
        rmse = np.array([heldout[n][set_name]["position_rmse_m"] for n in logs])
        tracked = np.array(
            [heldout[n][set_name]["diverged_fraction"] < TRACKED_DIVERGED_FRACTION for n in logs]
        )
        common = np.array([heldout[n][set_name]["position_rmse_m"] for n in tracked_by_all])
        runs_tracked = sum(heldout[n][set_name]["tracked_seeds"] for n in logs)
        runs_total = sum(heldout[n][set_name]["seeds"] for n in logs)
        counts[set_name] = {
            "heldout_logs": len(logs),
            "heldout_tracked_runs": int(runs_tracked),
            "heldout_runs": int(runs_total),
            "heldout_tracked_logs": int(tracked.sum()),
            "heldout_mean_rmse_tracked_m": float(rmse[tracked].mean()) if tracked.any() else None,
            "heldout_median_rmse_m": float(np.median(rmse)),
            "heldout_mean_rmse_tracked_by_all_m": float(common.mean()) if common.size else None,
            "heldout_mean_diverged_fraction": float(
                np.mean([heldout[n][set_name]["diverged_fraction"] for n in logs])
            ),
        }
    counts["tracked_by_all_sets"] = tracked_by_all
    counts["tracked_threshold_diverged_fraction"] = TRACKED_DIVERGED_FRACTION
    return counts


def _finite(value):
    """NaN / inf floats become ``None`` (strict JSON), recursively."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def calibrate_carmen_experiment(cfg: DictConfig, out: Outputs) -> dict:
    """Fit EM / Adam beam models and an Adam likelihood field on the development logs,
    then track every held-out (and development) log with them and the defaults."""
    settings = check_config(cfg)
    _, lf_start = build_models(cfg)
    if not isinstance(lf_start, LikelihoodFieldModel):
        raise ConfigError(
            "sensor: calibrate_carmen needs the likelihood field as the default sensor "
            "(sensor._target_=jaxloc.sensors.LikelihoodFieldModel.create), "
            f"got {type(lf_start).__name__}"
        )
    lf_start = lf_start.replace(temperature=settings["temperature"])

    begin = time.perf_counter()
    data = training_data(cfg, settings, lf_start)
    data_time = time.perf_counter() - begin
    models, record = fit_models(cfg, settings, data, lf_start)
    # The likelihood field learned through the filter: the evidence, the tracking error,
    # the tempering factor learned with sigma and the weights (the tracking error, unlike
    # a per-beam NLL, depends on it) on the clean windows, on windows whose odometry is
    # further corrupted by the filter's own motion noise, and on both at once.
    ff = settings["filter_fit"]
    through_filter = {
        "evidence_likelihood_field": ("evidence", {}),
        "e2e_likelihood_field": ("tracking", {}),
        "tempered_e2e_likelihood_field": ("tracking", {"learn_temperature": True}),
        "robust_e2e_likelihood_field": (
            "tracking",
            {"learn_temperature": True, "odometry_noise": ff["robust_odometry_noise"]},
        ),
        "mixed_e2e_likelihood_field": (
            "tracking",
            {"learn_temperature": True, "odometry_noise": tuple(ff["mixed_odometry_noise"])},
        ),
        # The odometry alphas learned by the filter's evidence, the default field frozen.
        "evidence_motion": ("evidence", {"learn_motion": True}),
        # Sixth attempt: the same, for the worst development log instead of the mean.
        "dro_evidence_motion": ("evidence", {"learn_motion": True, "worst_log": True}),
    }
    motions = {}
    for name, (loss_kind, options) in through_filter.items():
        if name not in settings["sets"]:
            continue
        fitted_model, record[name] = filter_fit(cfg, settings, lf_start, loss_kind, **options)
        if name in LEARNED_MOTION_SETS:
            models[name], motions[name] = lf_start, fitted_model
        else:
            models[name] = fitted_model
    models = {name: models[name] for name in settings["sets"]}

    heldout = {name: track_log(cfg, name, models, settings, motions) for name in settings["eval"]}
    dev = {name: track_log(cfg, name, models, settings, motions) for name in settings["dev_eval"]}

    fitted = {
        name: (_beam_params(m) if isinstance(m, BeamModel) else _lf_params(m))
        for name, m in models.items()
    }
    for name, learned in motions.items():
        fitted[name]["alphas"] = [float(a) for a in np.asarray(learned.alphas)]
    fitted["start_beam"] = _beam_params(settings["start_beam"])
    tracking_settings = {
        name: {
            "sensor": type(m).__name__,
            "num_particles": settings["beam_num_particles"]
            if isinstance(m, BeamModel)
            else int(cfg.num_particles),
            "max_range": float(m.max_range),
            "max_beams": int(cfg.max_beams),
            "temperature": float(m.temperature),
            "alphas": [float(a) for a in np.asarray(motions[name].alphas)]
            if name in motions
            else [float(a) for a in cfg.motion.alphas],
            "resampler": str(cfg.filter.resampler),
            "ess_threshold": float(cfg.filter.ess_threshold),
            "recovery": bool(cfg.recovery.enabled),
        }
        for name, m in models.items()
    }
    result = {
        "heldout": heldout,
        "dev": dev,
        "fitted": fitted,
        "summary": summary_counts(heldout, settings["sets"]) if heldout else {},
        "sets": settings["sets"],
        "tracking_settings": tracking_settings,
        "temperature": settings["temperature"],
        "temperature_note": (
            "hand-tuned 1/k on the development logs for every set except "
            + ", ".join(LEARNED_TEMPERATURE_SETS)
            + ", which learn it"
        ),
        "train_datasets": settings["train"],
        "train_scans_per_log": data["scans_per_log"],
        "train_beams": data["beams"],
        "train_data_time_s": data_time,
        "eval_datasets": settings["eval"],
        "dev_eval_datasets": settings["dev_eval"],
        "max_eval_scans": settings["max_eval_scans"],
        "num_particles": int(cfg.num_particles),
        **record,
    }
    result = _finite(result)
    from jaxloc import plotting

    plotting.plot_heldout_rmse(heldout, settings["sets"], out.path("heldout_rmse.png"))
    return result
