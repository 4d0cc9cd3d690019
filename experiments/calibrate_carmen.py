"""``experiment=calibrate_carmen``: laser-model (and odometry) parameters learned on the
development CARMEN logs at their SLAM-corrected poses, then pose tracking on the held-out
logs with each of them (papers/calibration/README.md, section 3, describes every set).

``SETS``: ``default`` (the config's likelihood field); ``em_beam``, ``gd_beam`` and
``gd_likelihood_field`` at the corrected poses (:func:`jaxloc.calibration.fit_laser_at_poses`);
``THROUGH_FILTER``, learned through the filter on random windows of the training logs
(:func:`jaxloc.calibration.fit_through_filter`). Each tracks the logs of
``experiment.eval_datasets`` and ``experiment.dev_eval_datasets``
(:func:`jaxloc.calibration.track_seeds`, the filter of ``experiment=carmen``).

Run ``python -m experiments.run experiment=calibrate_carmen`` (``experiment.sets=[...]``:
a subset that includes ``default``). ``metrics.json``: per log and set the
:func:`jaxloc.metrics.seed_summary` (``heldout``, ``dev``), the held-out ``summary``, each
set's ``fitted`` values, ``tracking_settings`` and fit record; plot ``heldout_rmse.png``.
"""

from __future__ import annotations

import enum
import functools
import time
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax
from omegaconf import MISSING, DictConfig, OmegaConf

from experiments.carmen_motion import carmen_controls
from experiments.common import (
    Outputs,
    build_filter,
    build_models,
    chunk_options,
    laser_observations,
    load_carmen,
    prepare_sensor,
)
from experiments.config import (
    ConfigError,
    ExperimentConfig,
    config_errors,
    key_path,
    register_experiment,
    rule,
)
from jaxloc import calibration, metrics
from jaxloc.motion import OdometryMotionModel
from jaxloc.sensors import BeamModel, LikelihoodFieldModel

__all__ = ["calibrate_carmen_experiment", "DEVELOPMENT_LOGS", "HELD_OUT_LOGS", "SETS"]

DEVELOPMENT_LOGS = ("intel", "aces", "csail")
"""CARMEN logs that may be used for training and tuning (../shared/data/README.md)."""
HELD_OUT_LOGS = ("freiburg-079", "freiburg-101", "orebro", "fhw", "edmonton", "belgioioso")
HELD_OUT_LOGS += ("acapulco", "infinite-corridor", "freiburg-campus")
"""Evaluation logs: reported on, never trained or tuned on."""
THROUGH_FILTER = {  # set: (objective, what learns, odometry corruption, worst log)
    "evidence_likelihood_field": ("evidence", "sensor", None, False),
    "e2e_likelihood_field": ("tracking", "sensor", None, False),
    "tempered_e2e_likelihood_field": ("tracking", "tempered", None, False),
    "robust_e2e_likelihood_field": ("tracking", "tempered", "robust_odometry_noise", False),
    "mixed_e2e_likelihood_field": ("tracking", "tempered", "mixed_odometry_noise", False),
    "evidence_motion": ("evidence", "motion", None, False),
    "dro_evidence_motion": ("evidence", "motion", None, True),
}
SETS = ("default", "em_beam", "gd_beam", "gd_likelihood_field", *THROUGH_FILTER)
"""The parameter sets, in report order."""
LEARNED_MOTION_SETS = tuple(n for n, spec in THROUGH_FILTER.items() if spec[1] == "motion")
LEARNED_TEMPERATURE_SETS = tuple(n for n, s in THROUGH_FILTER.items() if s[1] == "tempered")
TRACKED_DIVERGED_FRACTION = 0.05
"""A log counts as tracked when fewer than this fraction of its steps are > 0.5 m off
(the default of ``experiment.tracked_below``)."""

DevelopmentLog = enum.Enum("DevelopmentLog", [(n, n) for n in DEVELOPMENT_LOGS], module=__name__)
HeldOutLog = enum.Enum("HeldOutLog", [(n, n) for n in HELD_OUT_LOGS], module=__name__)
ParameterSet = enum.Enum("ParameterSet", [(n, n) for n in SETS], module=__name__)


@dataclass
class FilterFitConfig:
    steps: int = rule(ge=1)
    learning_rate: float = rule(gt=0)
    window: int = rule(ge=1)
    num_particles: int = rule(ge=1)
    soft_alpha: float = rule(gt=0, le=1)
    robust_odometry_noise: float = rule(gt=0)
    mixed_odometry_noise: list[float] = rule(ge=0, min_length=1)


@dataclass
class CalibrateCarmenExperiment(ExperimentConfig):
    """Training on development logs only, evaluation on held-out logs only (the types
    say so, so a held-out log never reaches a fit)."""

    train_datasets: list[DevelopmentLog] = MISSING
    eval_datasets: list[HeldOutLog] = MISSING
    dev_eval_datasets: list[DevelopmentLog] = MISSING
    max_train_scans: int = rule(ge=1)
    eval_seeds: int = rule(ge=1)
    beam_eval_seeds: int = rule(ge=1)
    max_eval_scans: int | None = rule(ge=2)
    temperature: float = rule(gt=0)
    start_beam: dict[str, Any] = MISSING  # BeamModel.create checks it
    beam_max_range: float = rule(gt=0)
    beam_num_particles: int = rule(ge=1)
    em_iterations: int = rule(ge=1)
    em_tol: float = rule(ge=0)
    gd_steps: int = rule(ge=1)
    gd_learning_rate: float = rule(gt=0)
    filter_fit: FilterFitConfig = MISSING
    sets: list[ParameterSet] | None = MISSING
    tracked_below: float = rule(gt=0, le=1)

    @staticmethod
    def validate(cfg: DictConfig, path: str) -> None:
        for name in ("train_datasets", "eval_datasets", "dev_eval_datasets"):
            names = _names(cfg[name])
            if not names and name != "dev_eval_datasets":
                raise ConfigError(f"{key_path(path, name)} must name at least one log, got []")
            if len(set(names)) != len(names):
                raise ConfigError(f"{key_path(path, name)} must not repeat a log, got {names}")
        if cfg.sets is not None and "default" not in _names(cfg.sets):
            raise ConfigError(
                f"{key_path(path, 'sets')} must be null or include default, got {_names(cfg.sets)}"
            )


def _names(members) -> list[str]:
    return [member.value for member in members]


def _num_particles(cfg: DictConfig, model) -> int:
    """The tracking filter's particles: fewer for the (costlier) beam model."""
    beam = isinstance(model, BeamModel)
    return int(cfg.experiment.beam_num_particles if beam else cfg.num_particles)


_adam = functools.cache(optax.adam)


def training_data(cfg: DictConfig, logs: dict, beam: BeamModel, lf_sensor) -> dict:
    """Beam-model arrays and per-log likelihood-field data of the evenly spaced scans."""
    beam_logs, lf_logs = [], []
    for log, grid in logs.values():
        pick = calibration.evenly_spaced(log.num_scans, cfg.experiment.max_train_scans)
        poses = np.asarray(log.poses[pick], np.float32)
        beam_scans = laser_observations(log.ranges[pick], log.beam_angles, cfg, beam)
        lf_scans = laser_observations(log.ranges[pick], log.beam_angles, cfg, lf_sensor)
        beam_logs.append((beam_scans, poses, grid))
        lf_logs.append((lf_scans, jnp.asarray(poses), grid))
    beam_data = calibration.beam_training_data(beam, beam_logs)
    counts = {name: int(p.shape[0]) for name, (_, p, _) in zip(logs, beam_logs, strict=True)}
    return {"beam": beam_data, "lf": tuple(lf_logs), "scans_per_log": counts}


def window_logs(cfg: DictConfig, logs: dict, motion, lf_sensor) -> tuple:
    """The whole training logs as :class:`jaxloc.calibration.TrainingLog` s."""
    window, out = cfg.experiment.filter_fit.window, []
    for name, (log, grid) in logs.items():
        if log.num_scans < window + 2:
            raise ConfigError(
                f"experiment.filter_fit.window must be <= {log.num_scans - 2} "
                f"({name} has {log.num_scans} scans), got {window}"
            )
        controls, _, _ = carmen_controls(cfg, log, motion)
        if isinstance(controls, tuple):
            raise ConfigError("missing_odometry.enabled must be false to learn through the filter")
        scans = laser_observations(log.ranges, log.beam_angles, cfg, lf_sensor)
        poses = jnp.asarray(log.poses, jnp.float32)
        out.append(calibration.TrainingLog(controls, scans, poses, grid))
    return tuple(out)


def filter_fit(cfg: DictConfig, set_name: str, logs: tuple, motion, lf_start):
    """One set of ``THROUGH_FILTER`` by Adam on the windowed filter loss
    (:func:`jaxloc.calibration.fit_through_filter`); model and record."""
    ff = cfg.experiment.filter_fit
    objective, learn, noise_key, worst_log = THROUGH_FILTER[set_name]
    levels = ff[noise_key] if noise_key else 0.0
    levels = tuple(levels) if OmegaConf.is_list(levels) else (float(levels),)
    if learn == "motion" and not isinstance(motion, OdometryMotionModel):
        raise ConfigError(f"motion must be the odometry model to learn {set_name}")
    with config_errors(f"experiment.filter_fit ({set_name})"):
        learned, result = calibration.fit_through_filter(
            logs, motion, lf_start, cfg.filter.init_std, ff.window, ff.num_particles,
            _adam(ff.learning_rate), ff.steps, key=jax.random.key(int(cfg.seed) + 17),
            objective=objective, learn=learn, soft_alpha=ff.soft_alpha, odometry_noise=levels,
            worst_log=worst_log, progress=bool(cfg.progress),
            description=f"{set_name} through the filter",
        )  # fmt: skip
    return learned, {
        "loss": objective,
        **result.record(),
        **OmegaConf.to_container(ff),
        "learn_temperature": learn == "tempered",
        "learn_motion": learn == "motion",
        "worst_log": worst_log,
        "odometry_noise": list(levels) if len(levels) > 1 else levels[0],
    }


def track_log(cfg: DictConfig, name: str, models: dict, motions: dict) -> dict:
    """Track one log with every set; per set :func:`jaxloc.metrics.seed_summary` over the
    seeds ``seed, seed + 1, ...`` and timing."""
    exp, (log, grid) = cfg.experiment, load_carmen(cfg, name)
    steps = min(exp.max_eval_scans or log.num_scans, log.num_scans)
    config_motion, _ = build_models(cfg)
    results = {}
    for set_name, model in models.items():
        controls, motion, _ = carmen_controls(cfg, log, motions.get(set_name, config_motion))
        controls = jax.tree_util.tree_map(lambda x: x[:steps], controls)
        scans = laser_observations(log.ranges[:steps], log.beam_angles, cfg, model)
        pf = build_filter(cfg, motion, prepare_sensor(model, grid))
        seeds = exp.beam_eval_seeds if isinstance(model, BeamModel) else exp.eval_seeds
        results[set_name] = calibration.track_seeds(
            pf, [jax.random.key(int(cfg.seed) + seed) for seed in range(seeds)], log.poses[0],
            _num_particles(cfg, model), list(cfg.filter.init_std), controls, scans, grid,
            log.poses[:steps], tracked_below=float(exp.tracked_below),
            **chunk_options(cfg, f"{name} {set_name}"),
        )  # fmt: skip
    return results


def summary_counts(heldout: dict, sets=SETS, tracked_below=TRACKED_DIVERGED_FRACTION) -> dict:
    """:func:`jaxloc.metrics.logs_summary` of the held-out logs, keys ``heldout_*``."""
    table = metrics.logs_summary(heldout, sets, tracked_below)
    counts = {s: {f"heldout_{k}": v for k, v in table["methods"][s].items()} for s in sets}
    counts["tracked_by_all_sets"] = table["tracked_by_all"]
    return {**counts, "tracked_threshold_diverged_fraction": tracked_below}


def calibrate_carmen_experiment(cfg: DictConfig, out: Outputs) -> dict:
    """Fit every set of ``experiment.sets`` on the development logs, then track every
    held-out (and development) log with each of them."""
    from jaxloc import plotting

    exp = cfg.experiment
    sets = [s for s in SETS if exp.sets is None or s in _names(exp.sets)]
    with config_errors("experiment.start_beam", (TypeError, ValueError)):
        beam = OmegaConf.to_container(exp.start_beam, resolve=True)
        start_beam = BeamModel.create(
            **beam, max_range=exp.beam_max_range, temperature=exp.temperature
        )
    motion, lf_start = build_models(cfg)
    if not isinstance(lf_start, LikelihoodFieldModel):
        raise ConfigError(
            "sensor._target_ must be jaxloc.sensors.LikelihoodFieldModel.create for "
            f"calibrate_carmen, got {type(lf_start).__name__}"
        )
    lf_start = lf_start.replace(temperature=exp.temperature)
    begin = time.perf_counter()
    logs = {name: load_carmen(cfg, name) for name in _names(exp.train_datasets)}
    through_filter = [s for s in THROUGH_FILTER if s in sets]
    windows = window_logs(cfg, logs, motion, lf_start) if through_filter else ()
    data = training_data(cfg, logs, start_beam, lf_start)
    data_time = time.perf_counter() - begin
    fits = calibration.fit_laser_at_poses(
        start_beam, data["beam"], lf_start, data["lf"], _adam(exp.gd_learning_rate),
        exp.gd_steps, em_iterations=exp.em_iterations, em_tol=exp.em_tol,
        progress=bool(cfg.progress),
    )  # fmt: skip
    models = {  # the tracking temperature put back on every fit
        "default": lf_start,
        "em_beam": fits.beam.em.model.replace(temperature=exp.temperature),
        "gd_beam": fits.beam.gd.params.replace(temperature=exp.temperature),
        "gd_likelihood_field": fits.field.params.replace(temperature=exp.temperature),
    }
    record = {**fits.record, "gd_learning_rate": exp.gd_learning_rate}
    motions = {}
    for name in through_filter:
        fitted, record[name] = filter_fit(cfg, name, windows, motion, lf_start)
        if name in LEARNED_MOTION_SETS:
            models[name], motions[name] = lf_start, fitted
        else:
            models[name] = fitted
    models = {name: models[name] for name in sets}
    heldout = {n: track_log(cfg, n, models, motions) for n in _names(exp.eval_datasets)}
    dev = {n: track_log(cfg, n, models, motions) for n in _names(exp.dev_eval_datasets)}

    fitted = {name: calibration.laser_parameters(model) for name, model in models.items()}
    for name, learned in motions.items():
        fitted[name]["alphas"] = [float(a) for a in np.asarray(learned.alphas)]
    config_alphas = [float(a) for a in cfg.motion.alphas]
    settings = {
        name: {
            "sensor": type(m).__name__,
            "num_particles": _num_particles(cfg, m),
            "max_range": float(m.max_range),
            "max_beams": int(cfg.max_beams),
            "temperature": float(m.temperature),
            "alphas": fitted[name].get("alphas", config_alphas),
            "resampler": str(cfg.filter.resampler),
            "ess_threshold": float(cfg.filter.ess_threshold),
            "recovery": bool(cfg.recovery.enabled),
        }
        for name, m in models.items()
    }
    plotting.plot_heldout_rmse(heldout, sets, out.path("heldout_rmse.png"))
    learned = ", ".join(LEARNED_TEMPERATURE_SETS)
    result = {
        "heldout": heldout,
        "dev": dev,
        "fitted": {**fitted, "start_beam": calibration.laser_parameters(start_beam)},
        "summary": summary_counts(heldout, sets, float(exp.tracked_below)) if heldout else {},
        "sets": sets,
        "tracking_settings": settings,
        "temperature": exp.temperature,
        "temperature_note": "hand-tuned 1/k on the development logs for every set except "
        f"{learned}, which learn it",
        "train_datasets": _names(exp.train_datasets),
        "train_scans_per_log": data["scans_per_log"],
        "train_beams": int(data["beam"][2].sum()),
        "train_data_time_s": data_time,
        "eval_datasets": _names(exp.eval_datasets),
        "dev_eval_datasets": _names(exp.dev_eval_datasets),
        "max_eval_scans": exp.max_eval_scans,
        "num_particles": int(cfg.num_particles),
        "nll_units": "nats, untempered: beam model per beam; likelihood field per scan and beam",
        **record,
    }
    return metrics.finite_or_none_tree(result)


register_experiment("calibrate_carmen", CalibrateCarmenExperiment, calibrate_carmen_experiment)
