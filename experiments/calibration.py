"""``experiment=calibrate_beam``: sensor and motion parameters learned on a simulated tour
whose "true" parameters are known (papers/calibration/README.md, "Beam-model intrinsics
on simulated data").

The default experiment's world and tour (:func:`jaxloc.sim.simulate_laser_tour`), scans
drawn from ``true_beam``, odometry from ``true_motion_alphas``. From deliberately wrong
starts it learns

1. the beam-model intrinsics at the true poses, by Adam on the exact NLL and by the EM of
   Prob. Rob. table 6.2 on the same beams (:func:`jaxloc.calibration.fit_beam_intrinsics`),
   and tracks with each (paired seeds, :func:`jaxloc.calibration.track_parameter_sets`);
2. the odometry alphas by the filter's log-evidence (``motion_fit``, stop-gradient
   resampling, :func:`jaxloc.calibration.run_evidence_loss`);
3. a likelihood field end to end by the tracking error through the filter
   (``end_to_end``, soft resampling, :func:`jaxloc.calibration.run_tracking_loss`).

Run ``python -m experiments.run experiment=calibrate_beam``. ``metrics.json``: recovery
errors, fitted values, NLLs, iterations and times of both estimators, the tracking RMSE
of every set (``tracking``), the ``motion`` and ``end_to_end`` records; plots
``calibration.png`` (NLL per iteration) and ``tracking.png``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import jax
import numpy as np
import optax
from omegaconf import MISSING, DictConfig, OmegaConf

from experiments.common import Constant, Outputs, laser_observations, simulate_world
from experiments.config import (
    ConfigError,
    ExperimentConfig,
    config_errors,
    key_path,
    register_experiment,
    rule,
)
from jaxloc import calibration, maps, metrics, sim
from jaxloc.calibration import beam_parameters, run_evidence_loss, run_tracking_loss
from jaxloc.filters.differentiable import Soft
from jaxloc.motion import OdometryMotionModel
from jaxloc.sensors import BeamModel, LikelihoodFieldModel

# ------------------------------------------------------------------ schema


@dataclass
class GradientDescentConfig:
    steps: int = rule(ge=1)
    learning_rate: float = rule(gt=0)


@dataclass
class EMConfig:
    iterations: int = rule(ge=1)
    tol: float = rule(ge=0)  # stop once the NLL per beam changes by less (0: all iterations)


@dataclass
class RecoveryTolerance:  # recovered: every scale within relative, every weight within absolute
    relative: float = rule(gt=0)
    weight_absolute: float = rule(gt=0)


@dataclass
class FilterFitConfig:  # a fit on the first num_steps scans, every beam_stride-th beam
    enabled: bool = MISSING
    steps: int = rule(ge=1)
    learning_rate: float = rule(gt=0)
    num_particles: int = rule(ge=1)
    num_steps: int = rule(ge=1)
    beam_stride: int = rule(ge=1)


@dataclass
class MotionFitConfig(FilterFitConfig):
    start_alphas: list[float] = MISSING  # OdometryMotionModel.create checks them
    batch: int = rule(ge=1)  # filter runs averaged per gradient step


@dataclass
class EndToEndConfig(FilterFitConfig):
    start_sigma: float = MISSING  # LikelihoodFieldModel.create checks it
    alpha: float = MISSING  # soft resampling; Soft checks it


@dataclass
class CalibrateBeamExperiment(ExperimentConfig):
    """The default experiment's world and tour; ``true_beam`` draws the scans, both
    estimators start at ``start_beam`` (``BeamModel.create`` checks both)."""

    world: dict[str, Any] = MISSING
    speed: float = rule(gt=0)
    dt: float = rule(gt=0)
    num_beams: int = rule(ge=1)
    true_motion_alphas: list[float] = MISSING
    true_beam: dict[str, Any] = MISSING
    start_beam: dict[str, Any] = MISSING
    gd: GradientDescentConfig = MISSING
    em: EMConfig = MISSING
    tolerance: RecoveryTolerance = MISSING
    tracking_particles: int = rule(ge=1)
    tracking_seeds: int = rule(ge=1)
    motion_fit: MotionFitConfig = MISSING
    end_to_end: EndToEndConfig = MISSING

    @staticmethod
    def validate(cfg: DictConfig, path: str) -> None:
        start, true = cfg.start_beam.get("max_range"), cfg.true_beam.get("max_range")
        if start != true:
            raise ConfigError(
                f"{key_path(path, 'start_beam.max_range')} must equal "
                f"{key_path(path, 'true_beam.max_range')} ({true}), got {start}"
            )


# ------------------------------------------------------------------ the fits


def _beam(node, what: str) -> BeamModel:
    with config_errors(f"experiment.{what}", (ValueError, TypeError)):
        return BeamModel.create(**OmegaConf.to_container(node))


# A loss at several parameter sets on one fixed data set (a Constant): one program.
_loss_value = jax.jit(lambda loss, data, params, key: loss(params, data, key), static_argnums=0)


def _likelihood_field(cfg, sigma: float) -> LikelihoodFieldModel:
    return LikelihoodFieldModel.create(
        z_hit=0.9,
        z_rand=0.1,
        sigma=sigma,
        max_range=float(cfg.sensor.max_range),
        interpolation="bilinear",
    )


def _window(cfg, run: sim.LaserTour, part, sensor):
    """The first ``part.num_steps`` controls and scans, every ``part.beam_stride``-th beam."""
    horizon, stride = min(int(part.num_steps), run.truth.shape[0]), int(part.beam_stride)
    scans = laser_observations(
        run.ranges[:horizon, ::stride], run.beam_angles[::stride], cfg, sensor
    )
    return horizon, run.increments[:horizon], scans


def track_models(cfg, sensors, key, run: sim.LaserTour, num_particles, num_seeds=1):
    """Pose tracking with several parameter sets of one sensor model, paired seeds
    (:func:`jaxloc.calibration.track_parameter_sets`; the run and the motion model are
    fixed, :class:`~experiments.common.Constant`, the sensors and seeds arguments).
    Returns, per model, the position summary averaged over seeds (with the per-seed
    RMSEs) and the first seed's estimates ``[M, T, 3]``."""
    motion = OdometryMotionModel.create(alphas=list(cfg.experiment.true_motion_alphas))
    scans = laser_observations(run.ranges, run.beam_angles, cfg, sensors[0])
    estimates = calibration.track_parameter_sets(
        jax.random.split(key, num_seeds),
        Constant(motion),
        sensors,
        Constant(run.truth[0]),
        list(cfg.filter.init_std),
        num_particles,
        Constant(run.increments),
        Constant(scans),
        Constant(run.grid),
        cfg.filter.resampler,
        float(cfg.filter.ess_threshold),
    )
    estimates = np.asarray(estimates)  # [M, S, T, 3]
    return [metrics.mean_seed_summary(e, run.truth) for e in estimates], estimates[:, 0]


def _fit(cfg, part, start, loss, data, key, description, trainable=None):
    """:func:`jaxloc.calibration.fit` with Adam at ``part.learning_rate`` for ``part.steps``."""
    optimizer = optax.adam(float(part.learning_rate))
    return calibration.fit(
        start,
        loss,
        data,
        optimizer,
        int(part.steps),
        key=key,
        trainable=trainable,
        progress=bool(cfg.progress),
        description=description,
    )


def _fit_motion(cfg, run: sim.LaserTour, key) -> dict:
    """Odometry alphas by maximising the filter log-evidence (stop-gradient resampling)."""
    exp, part = cfg.experiment, cfg.experiment.motion_fit
    sensor = _likelihood_field(cfg, 0.1)
    _, controls, scans = _window(cfg, run, part, sensor)
    with config_errors("experiment.motion_fit.start_alphas"):
        start = OdometryMotionModel.create(alphas=list(part.start_alphas))
    std = tuple(float(s) for s in cfg.filter.init_std)
    # The fixed sensor, map and true poses are compile-time constants (Constant).
    fixed = Constant((sensor, run.grid, run.truth))
    data = (controls, scans, fixed, std, int(part.num_particles), int(part.batch))
    result = _fit(cfg, part, start, run_evidence_loss, data, key, "alphas (log-evidence)")
    eval_key = jax.random.key(int(cfg.seed) + 1000)
    true_motion = OdometryMotionModel.create(alphas=list(exp.true_motion_alphas))
    models = {"start": start, "learned": result.params, "true": true_motion}
    return {
        "true_alphas": [float(a) for a in exp.true_motion_alphas],
        "start_alphas": [float(a) for a in part.start_alphas],
        "learned_alphas": [float(a) for a in np.asarray(result.params.alphas)],
        "neg_log_evidence_per_step": {
            name: float(_loss_value(run_evidence_loss, Constant(data), model, eval_key))
            for name, model in models.items()
        },
        "steps": int(part.steps),
        "wall_time_s": result.wall_time_s,
        "loss_history": [float(v) for v in result.losses],
    }


def _fit_end_to_end(cfg, run: sim.LaserTour, key) -> dict:
    """Likelihood-field weights and sigma by the tracking error through the filter."""
    part = cfg.experiment.end_to_end
    with config_errors("experiment.end_to_end"):
        start = _likelihood_field(cfg, float(part.start_sigma))
        Soft(float(part.alpha))
    motion = OdometryMotionModel.create(alphas=list(cfg.experiment.true_motion_alphas))
    horizon, controls, scans = _window(cfg, run, part, start)
    std = tuple(float(s) for s in cfg.filter.init_std)
    fixed = Constant((motion, run.grid, run.truth[:horizon]))
    data = (controls, scans, fixed, std, int(part.num_particles), float(part.alpha))
    trainable = ("log_sigma", "mixture_logits")
    label = "likelihood field (tracking loss)"
    result = _fit(cfg, part, start, run_tracking_loss, data, key, label, trainable=trainable)
    # Tracking RMSE on the whole run with plain resampling, before and after.
    (before, after), _ = track_models(
        cfg,
        [start, result.params],
        jax.random.key(int(cfg.seed) + 7),
        run,
        int(part.num_particles),
        int(cfg.experiment.tracking_seeds),
    )
    return {
        "start_sigma": float(start.sigma),
        "learned_sigma": float(result.params.sigma),
        "learned_z_hit": float(jax.nn.softmax(result.params.mixture_logits)[0]),
        "tracking_loss": {"start": float(result.losses[0]), "learned": result.final_loss},
        "rmse_before_m": before["position_rmse_m"],
        "rmse_after_m": after["position_rmse_m"],
        "steps": int(part.steps),
        "wall_time_s": result.wall_time_s,
    }


def calibrate_beam_experiment(cfg: DictConfig, out: Outputs) -> dict:
    from jaxloc import plotting

    exp = cfg.experiment
    true_beam, start = _beam(exp.true_beam, "true_beam"), _beam(exp.start_beam, "start_beam")
    key_sim, key_track, key_motion, key_e2e = jax.random.split(jax.random.key(cfg.seed), 4)
    run = sim.LaserTour(*simulate_world(exp, *jax.random.split(key_sim, 3)))

    # 1. Beam intrinsics at the known poses: every beam of every scan.
    expected = maps.raycast(run.grid, run.truth, run.beam_angles, true_beam.max_range)
    flat_ranges, flat_expected = run.ranges.reshape(-1), expected.reshape(-1)
    fits = calibration.fit_beam_intrinsics(
        start,
        (flat_ranges, flat_expected),
        optax.adam(float(exp.gd.learning_rate)),
        int(exp.gd.steps),
        em_iterations=int(exp.em.iterations),
        em_tol=float(exp.em.tol),
        progress=bool(cfg.progress),
    )
    gd, em = fits.gd, fits.em
    models = {"start": start, "gradient_descent": gd.params, "em": em.model, "true": true_beam}
    nll = calibration.beam_nlls(models, (flat_ranges, flat_expected))
    tol = exp.tolerance
    gd_recovery, em_recovery = (
        calibration.beam_recovery(model, true_beam, float(tol.relative), float(tol.weight_absolute))
        for model in (gd.params, em.model)
    )
    reached = np.nonzero(gd.losses <= nll["em"])[0]

    # 2. Tracking with the start and the learned beam models.
    num_particles = int(exp.tracking_particles)
    summaries, estimates = track_models(
        cfg, list(models.values()), key_track, run, num_particles, int(exp.tracking_seeds)
    )
    tracking = dict(zip(models, summaries, strict=True))
    rmse = {name: summary["position_rmse_m"] for name, summary in tracking.items()}

    result = {
        "param_recovery_max_rel_error": gd_recovery.max_scale_error,
        "weight_recovery_max_abs_error": gd_recovery.max_weight_error,
        "recovered": gd_recovery.recovered,
        "em_param_recovery_max_rel_error": em_recovery.max_scale_error,
        "em_weight_recovery_max_abs_error": em_recovery.max_weight_error,
        "em_recovered": em_recovery.recovered,
        "recovery_errors": {"gradient_descent": gd_recovery.errors, "em": em_recovery.errors},
        "fitted": {name: beam_parameters(model) for name, model in models.items()},
        "rmse_before_m": rmse["start"],
        "rmse_after_m": rmse["gradient_descent"],
        "rmse_em_m": rmse["em"],
        "rmse_true_params_m": rmse["true"],
        "tracking": tracking,
        "tracking_seeds": int(exp.tracking_seeds),
        "gd_final_nll": nll["gradient_descent"],
        "em_final_nll": nll["em"],
        "true_params_nll": nll["true"],
        "start_nll": nll["start"],
        "gd_iterations_to_em_nll": int(reached[0]) if reached.size else None,
        **fits.timings(),
        "num_beams_fitted": int(flat_ranges.shape[0]),
        "steps": int(run.truth.shape[0]),
        "tracking_particles": num_particles,
    }
    if exp.motion_fit.enabled:
        result["motion"] = _fit_motion(cfg, run, key_motion)
    if exp.end_to_end.enabled:
        result["end_to_end"] = _fit_end_to_end(cfg, run, key_e2e)

    plotting.plot_calibration_curves(
        out.path("calibration.png"), gd.losses, np.asarray(em.nll_history), nll["true"]
    )
    plotting.plot_trajectories(
        run.grid,
        out.path("tracking.png"),
        truth=np.asarray(run.truth),
        estimates=estimates[:2],
        title=(
            f"beam model: start RMSE {rmse['start']:.3f} m, "
            f"learned {rmse['gradient_descent']:.3f} m"
        ),
    )
    return result


register_experiment("calibrate_beam", CalibrateBeamExperiment, calibrate_beam_experiment)
