"""``experiment=calibrate_beam``: learn sensor and motion parameters on simulated runs.

The simulated world of the default experiment generates scans from a "true" beam
model and odometry from "true" alphas. Starting from deliberately wrong values:

1. beam-model intrinsics at the known poses, by gradient descent on the exact
   negative log-likelihood (:func:`jaxloc.calibration.beam_nll`, Adam) and by the
   classical EM of Prob. Rob. table 6.2 (:func:`jaxloc.calibration.em_beam_intrinsics`),
   on the same beams; recovery error per parameter, final NLL, iterations and time;
2. pose tracking with the start and the learned beam model (RMSE before / after);
3. odometry alphas by maximising the particle filter's log-evidence (no ground
   truth; stop-gradient resampling);
4. likelihood-field parameters end to end, by the tracking error through the
   filter with soft resampling.
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np
import optax
from omegaconf import DictConfig, OmegaConf

from experiments.run import (
    ConfigError,
    Outputs,
    laser_observations,
    positive_int,
    simulate_world,
    summarise,
    tracking_particles,
)
from jaxloc import calibration, filters, maps
from jaxloc.filters.differentiable import Soft, StopGradient
from jaxloc.motion import OdometryMotionModel
from jaxloc.sensors import BeamModel, LikelihoodFieldModel

_WEIGHT_NAMES = ("z_hit", "z_short", "z_max", "z_rand")


def _beam(node, what: str) -> BeamModel:
    try:
        return BeamModel.create(**OmegaConf.to_container(node))
    except (ValueError, TypeError) as error:
        raise ConfigError(f"experiment.{what}: {error}") from None


def _positive_int(value, what: str) -> int:
    return positive_int(value, f"experiment.{what}")


def _readable(model: BeamModel) -> dict:
    weights = np.asarray(model.weights, np.float64)
    values = {name: float(w) for name, w in zip(_WEIGHT_NAMES, weights, strict=True)}
    values.update(sigma_hit=float(model.sigma_hit), lambda_short=float(model.lambda_short))
    return values


def _recovery(learned: dict, true: dict) -> dict:
    """Absolute errors of the weights, relative errors of the scales."""
    errors = {name: abs(learned[name] - true[name]) for name in _WEIGHT_NAMES}
    for name in ("sigma_hit", "lambda_short"):
        errors[name] = abs(learned[name] - true[name]) / true[name]
    return errors


def simulate(cfg: DictConfig, key):
    """The default experiment's world and tour (:func:`experiments.run.simulate_world`)."""
    return simulate_world(cfg.experiment, *jax.random.split(key, 3))


def track_models(
    cfg, sensors, key, truth, increments, ranges, beam_angles, grid, num_particles, num_seeds=1
):
    """Pose tracking with several parameter sets of one sensor model in one compile.

    The models are stacked into a batched pytree and the whole filter is vmapped over
    them and over ``num_seeds`` seeds (every model sees the same seeds: a paired
    comparison). Returns, per model, the position summary averaged over seeds (with
    the per-seed RMSEs) and the first seed's estimates ``[M, T, 3]``.
    """
    observations = laser_observations(ranges, beam_angles, cfg, sensors[0])
    motion = OdometryMotionModel.create(alphas=list(cfg.experiment.true_motion_alphas))
    stacked = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *sensors)
    resampler, ess = cfg.filter.resampler, float(cfg.filter.ess_threshold)
    std = list(cfg.filter.init_std)

    def one(sensor, seed_key):
        pf = filters.particle_filter(motion, sensor, resampler, ess)
        particles = tracking_particles(seed_key, truth[0], num_particles, std)
        state = pf.init(seed_key, particles)
        _, infos, _ = filters.run(pf, seed_key, state, increments, observations, grid)
        return infos.mean

    keys = jax.random.split(key, num_seeds)
    batched = jax.vmap(jax.vmap(one, in_axes=(None, 0)), in_axes=(0, None))
    estimates = np.asarray(jax.jit(batched)(stacked, keys))  # [M, S, T, 3]
    summaries = []
    for per_model in estimates:
        runs = [summarise(e, truth) for e in per_model]
        summary = {k: float(np.mean([r[k] for r in runs])) for k in runs[0]}
        summary["position_rmse_m_per_seed"] = [r["position_rmse_m"] for r in runs]
        summaries.append(summary)
    return summaries, estimates[:, 0]


def _fit_beam(cfg, start, ranges, expected):
    exp = cfg.experiment
    steps = _positive_int(exp.gd.steps, "gd.steps")
    iterations = _positive_int(exp.em.iterations, "em.iterations")
    data = (ranges, expected)
    gd = calibration.fit(
        start,
        lambda model, d: calibration.beam_nll(model, *d),
        data,
        optax.adam(float(exp.gd.learning_rate)),
        steps,
        progress=bool(cfg.progress),
        description="gradient descent",
    )
    em_fn = jax.jit(
        lambda model, r, e: calibration.em_beam_intrinsics(
            model, r, e, num_iterations=iterations, tol=float(exp.em.tol)
        )
    )
    start_time = time.perf_counter()
    compiled = em_fn.lower(start, ranges, expected).compile()
    em_compile = time.perf_counter() - start_time
    start_time = time.perf_counter()
    em = jax.block_until_ready(compiled(start, ranges, expected))
    em_time = time.perf_counter() - start_time
    nll = jax.jit(calibration.beam_nll)
    return gd, em, em_time, em_compile, nll


def _fit_motion(cfg, grid, truth, increments, ranges, beam_angles, key) -> dict:
    """Odometry alphas by maximising the filter log-evidence (stop-gradient resampling)."""
    exp, fit_cfg = cfg.experiment, cfg.experiment.motion_fit
    steps = _positive_int(fit_cfg.steps, "motion_fit.steps")
    num_particles = _positive_int(fit_cfg.num_particles, "motion_fit.num_particles")
    batch = _positive_int(fit_cfg.batch, "motion_fit.batch")
    horizon = min(_positive_int(fit_cfg.num_steps, "motion_fit.num_steps"), truth.shape[0])
    sensor = LikelihoodFieldModel.create(
        z_hit=0.9,
        z_rand=0.1,
        sigma=0.1,
        max_range=float(cfg.sensor.max_range),
        interpolation="bilinear",
    )
    stride = _positive_int(fit_cfg.beam_stride, "motion_fit.beam_stride")
    observations = laser_observations(
        ranges[:horizon, ::stride], beam_angles[::stride], cfg, sensor
    )
    controls = increments[:horizon]
    try:
        start = OdometryMotionModel.create(alphas=list(fit_cfg.start_alphas))
    except ValueError as error:
        raise ConfigError(f"experiment.motion_fit.start_alphas: {error}") from None
    std = list(cfg.filter.init_std)

    def loss(motion, data, step_key):
        keys = jax.random.split(step_key, batch)

        def one(k):
            particles = tracking_particles(k, truth[0], num_particles, std)
            return calibration.negative_log_evidence(
                motion, sensor, k, particles, data[0], data[1], grid, StopGradient()
            )

        return jnp.mean(jax.vmap(one)(keys))

    result = calibration.fit(
        start,
        loss,
        (controls, observations),
        optax.adam(float(fit_cfg.learning_rate)),
        steps,
        key=key,
        progress=bool(cfg.progress),
        description="alphas (log-evidence)",
    )
    evaluate = jax.jit(lambda m, k: loss(m, (controls, observations), k))
    eval_key = jax.random.key(int(cfg.seed) + 1000)
    true_motion = OdometryMotionModel.create(alphas=list(exp.true_motion_alphas))
    return {
        "true_alphas": [float(a) for a in exp.true_motion_alphas],
        "start_alphas": [float(a) for a in fit_cfg.start_alphas],
        "learned_alphas": [float(a) for a in np.asarray(result.params.alphas)],
        "neg_log_evidence_per_step": {
            "start": float(evaluate(start, eval_key)),
            "learned": float(evaluate(result.params, eval_key)),
            "true": float(evaluate(true_motion, eval_key)),
        },
        "steps": steps,
        "wall_time_s": result.wall_time_s,
        "loss_history": [float(v) for v in result.losses],
    }


def _fit_end_to_end(cfg, grid, truth, increments, ranges, beam_angles, key) -> dict:
    """Likelihood-field weights and sigma by the tracking error through the filter."""
    e2e = cfg.experiment.end_to_end
    steps = _positive_int(e2e.steps, "end_to_end.steps")
    num_particles = _positive_int(e2e.num_particles, "end_to_end.num_particles")
    horizon = min(_positive_int(e2e.num_steps, "end_to_end.num_steps"), truth.shape[0])
    try:
        start = LikelihoodFieldModel.create(
            z_hit=0.9,
            z_rand=0.1,
            sigma=float(e2e.start_sigma),
            max_range=float(cfg.sensor.max_range),
            interpolation="bilinear",
        )
        resampler = Soft(float(e2e.alpha))
    except ValueError as error:
        raise ConfigError(f"experiment.end_to_end: {error}") from None
    motion = OdometryMotionModel.create(alphas=list(cfg.experiment.true_motion_alphas))
    stride = _positive_int(e2e.beam_stride, "end_to_end.beam_stride")
    observations = laser_observations(ranges[:horizon, ::stride], beam_angles[::stride], cfg, start)
    reference = truth[:horizon]
    std = list(cfg.filter.init_std)

    def loss(sensor, data, step_key):
        particles = tracking_particles(step_key, reference[0], num_particles, std)
        return calibration.tracking_loss(
            motion, sensor, step_key, particles, data[0], data[1], reference, grid, resampler
        )

    result = calibration.fit(
        start,
        loss,
        (increments[:horizon], observations),
        optax.adam(float(e2e.learning_rate)),
        steps,
        key=key,
        trainable=("log_sigma", "mixture_logits"),
        progress=bool(cfg.progress),
        description="likelihood field (tracking loss)",
    )
    # Tracking RMSE on the whole run with plain resampling, before and after.
    (before, after), _ = track_models(
        cfg,
        [start, result.params],
        jax.random.key(int(cfg.seed) + 7),
        truth,
        increments,
        ranges,
        beam_angles,
        grid,
        num_particles,
        _positive_int(cfg.experiment.tracking_seeds, "tracking_seeds"),
    )
    rmse = {"before": before["position_rmse_m"], "after": after["position_rmse_m"]}
    return {
        "start_sigma": float(start.sigma),
        "learned_sigma": float(result.params.sigma),
        "learned_z_hit": float(jax.nn.softmax(result.params.mixture_logits)[0]),
        "tracking_loss": {"start": float(result.losses[0]), "learned": result.final_loss},
        "rmse_before_m": rmse["before"],
        "rmse_after_m": rmse["after"],
        "steps": steps,
        "wall_time_s": result.wall_time_s,
    }


def calibrate_beam_experiment(cfg: DictConfig, out: Outputs) -> dict:
    from jaxloc import plotting

    exp = cfg.experiment
    true_beam, start = _beam(exp.true_beam, "true_beam"), _beam(exp.start_beam, "start_beam")
    if true_beam.max_range != start.max_range:
        raise ConfigError("experiment.start_beam.max_range must equal true_beam.max_range")
    for name in ("gd.steps", "em.iterations", "tracking_particles", "tracking_seeds", "num_beams"):
        _positive_int(OmegaConf.select(exp, name), name)
    for part in ("motion_fit", "end_to_end"):
        if exp[part].enabled:
            for name in ("steps", "num_particles", "num_steps", "beam_stride"):
                _positive_int(exp[part][name], f"{part}.{name}")
    key = jax.random.key(cfg.seed)
    key_sim, key_track, key_motion, key_e2e = jax.random.split(key, 4)
    grid, truth, increments, ranges, beam_angles = simulate(cfg, key_sim)

    # 1. Beam intrinsics at the known poses: every beam of every scan.
    expected = maps.raycast(grid, truth, beam_angles, true_beam.max_range)
    flat_ranges, flat_expected = ranges.reshape(-1), expected.reshape(-1)
    gd, em, em_time, em_compile, nll = _fit_beam(cfg, start, flat_ranges, flat_expected)
    truth_values = _readable(true_beam)
    fitted = {"true": truth_values, "start": _readable(start)}
    fitted["gradient_descent"], fitted["em"] = _readable(gd.params), _readable(em.model)
    gd_errors = _recovery(fitted["gradient_descent"], truth_values)
    em_errors = _recovery(fitted["em"], truth_values)
    tol = exp.tolerance
    scales = ("sigma_hit", "lambda_short")

    def recovered(errors):
        return bool(
            all(errors[n] <= float(tol.relative) for n in scales)
            and all(errors[n] <= float(tol.weight_absolute) for n in _WEIGHT_NAMES)
        )

    gd_nll = float(nll(gd.params, flat_ranges, flat_expected))
    em_nll = float(nll(em.model, flat_ranges, flat_expected))
    reached = np.nonzero(gd.losses <= em_nll)[0]

    # 2. Tracking with the start and the learned beam models.
    num_particles = _positive_int(exp.tracking_particles, "tracking_particles")
    labels = ("start", "gradient_descent", "em", "true")
    summaries, estimates = track_models(
        cfg,
        [start, gd.params, em.model, true_beam],
        key_track,
        truth,
        increments,
        ranges,
        beam_angles,
        grid,
        num_particles,
        _positive_int(exp.tracking_seeds, "tracking_seeds"),
    )
    tracking = dict(zip(labels, summaries, strict=True))

    result = {
        "param_recovery_max_rel_error": max(gd_errors[n] for n in scales),
        "weight_recovery_max_abs_error": max(gd_errors[n] for n in _WEIGHT_NAMES),
        "recovered": recovered(gd_errors),
        "em_param_recovery_max_rel_error": max(em_errors[n] for n in scales),
        "em_weight_recovery_max_abs_error": max(em_errors[n] for n in _WEIGHT_NAMES),
        "em_recovered": recovered(em_errors),
        "recovery_errors": {"gradient_descent": gd_errors, "em": em_errors},
        "fitted": fitted,
        "rmse_before_m": tracking["start"]["position_rmse_m"],
        "rmse_after_m": tracking["gradient_descent"]["position_rmse_m"],
        "rmse_em_m": tracking["em"]["position_rmse_m"],
        "rmse_true_params_m": tracking["true"]["position_rmse_m"],
        "tracking": tracking,
        "tracking_seeds": int(exp.tracking_seeds),
        "gd_final_nll": gd_nll,
        "em_final_nll": em_nll,
        "true_params_nll": float(nll(true_beam, flat_ranges, flat_expected)),
        "start_nll": float(nll(start, flat_ranges, flat_expected)),
        "gd_iterations": int(gd.losses.shape[0]),
        "gd_iterations_to_em_nll": int(reached[0]) if reached.size else None,
        "em_iterations": int(em.iterations),
        "gd_wall_time_s": gd.wall_time_s,
        "em_wall_time_s": em_time,
        "gd_compile_time_s": gd.compile_time_s,
        "em_compile_time_s": em_compile,
        "num_beams_fitted": int(flat_ranges.shape[0]),
        "steps": int(truth.shape[0]),
        "tracking_particles": num_particles,
    }
    if exp.motion_fit.enabled:
        result["motion"] = _fit_motion(
            cfg, grid, truth, increments, ranges, beam_angles, key_motion
        )
    if exp.end_to_end.enabled:
        result["end_to_end"] = _fit_end_to_end(
            cfg, grid, truth, increments, ranges, beam_angles, key_e2e
        )

    plotting.plot_calibration_curves(
        out.path("calibration.png"),
        gd.losses,
        np.asarray(em.nll_history),
        result["true_params_nll"],
    )
    plotting.plot_trajectories(
        grid,
        out.path("tracking.png"),
        truth=np.asarray(truth),
        estimates=estimates[:2],
        title=(
            f"beam model: start RMSE {result['rmse_before_m']:.3f} m, "
            f"learned {result['rmse_after_m']:.3f} m"
        ),
    )
    return result
