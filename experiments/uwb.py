"""``experiment=uwb dataset=librsf|lias split=dev|eval``: UWB localization on real data.

Three estimators per run (:func:`jaxloc.io.load_uwb_runs`), each scored against the
ground truth:

* ``snapshot``: a fix per epoch from that epoch's ranges alone
  (:func:`jaxloc.solvers.snapshot_fixes`: one tag by robust multilateration on each
  anchor's latest range, several tags by :func:`jaxloc.solvers.tag_pose_fix`);
* ``pf``: a particle filter with :class:`jaxloc.sensors.UwbRangeModel` (pseudoranges:
  :class:`jaxloc.sensors.PseudorangeModel`), moved by the wheel odometry through
  :class:`jaxloc.motion.VelocityMotionModel` where there is odometry, else by a random
  walk; started uniformly over the anchors' box, heading unknown;
* ``smoother``: batch least squares over the run (:func:`jaxloc.solvers.range_trajectory`,
  or windows of it), ranges and odometry together, started from the filter's estimates.

The range model's offset, scale, noise and outlier weight are learned by gradient
descent at true poses (:func:`jaxloc.calibration.fit_range_model`), never on the epochs
they are scored on: on libRSF's Indoor_UWB on one half of the run for the other half;
on LIAS on the static poses other than the scored one (``split=dev``) or on all of them
for the dynamic run (``split=eval``). The smoother of libRSF estimates its own offset and
scale (no truth). Setup, numbers and discussion: ``papers/uwb/README.md``.

``metrics.json``: ``position_rmse_m``, ``position_median_m``, ``position_p90_m`` of
``default_method`` (chosen on the development split); ``methods``, the same keys per
method; ``reference`` (an independent NumPy estimator's RMSE on the same data, where
there is one); per run the same under ``runs``; ``calibration`` (the fitted values);
``residual_at_truth_m`` (median and 90th percentile of the corrected ranges' distance
from the geometry at the true poses: the noise the models face);
sizes and wall times. Plot ``uwb.png``.
"""

from __future__ import annotations

import enum
import functools
import time
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
import optax
from omegaconf import MISSING, DictConfig

from experiments.common import Outputs, data_root
from experiments.config import (
    Config,
    ConfigError,
    ExperimentConfig,
    register_experiment,
    require,
    rule,
)
from jaxloc import calibration, filters, io, metrics, plotting, solvers
from jaxloc.batching import Stages, progress_bar
from jaxloc.motion import VelocityMotionModel
from jaxloc.sensors import PseudorangeModel, UwbRangeModel, range_residuals

__all__ = ["METHODS", "REFERENCE", "UwbConfig", "UwbExperiment", "uwb_experiment"]

METHODS = ("snapshot", "pf", "smoother")
REFERENCE = {  # an independent NumPy estimator on the same data, RMSE in metres
    ("librsf", "dev"): {"ekf_online_bias": 0.082, "batch_smoother": 0.051, "snapshot": 0.116},
    ("lias", "dev"): {"snapshot_static": 0.046},
    ("lias", "eval"): {"snapshot": 0.045},
}

Dataset = enum.Enum("Dataset", {name: name for name in io.UWB_DATASETS})
Split = enum.Enum("Split", {name: name for name in io.UWB_SPLITS})
Method = enum.Enum("Method", {name: name for name in METHODS})
Loss = enum.Enum("Loss", {name: name for name in solvers.LOSSES})
Bias = enum.Enum("Bias", {name: name for name in solvers.RANGE_BIASES})


@dataclass
class RangeModelConfig:
    range_std: float = rule(gt=0)
    outlier_weight: float = rule(gt=0, lt=1)
    max_range: float = rule(gt=0)
    per_link: bool = MISSING  # one offset per anchor-tag link (else one for all); one scale
    steps: int = rule(ge=1)
    learning_rate: float = rule(gt=0)
    train_stride: int = rule(ge=1)  # every n-th training epoch


@dataclass
class SnapshotConfig:
    max_age: int = rule(ge=0)  # epochs a range stays usable (one range per epoch: L - 1)
    loss: Loss = MISSING
    loss_scale: float = rule(gt=0)


@dataclass
class PfConfig:
    velocity_alphas: list[float] = rule(gt=0, length=6)  # with odometry
    ess_threshold: float = rule(gt=0, le=1)


@dataclass
class SmootherConfig:
    window: int | None = rule(ge=2)  # epochs per window; null: the whole run at once
    bias: Bias = MISSING
    loss: Loss = MISSING
    loss_scale: float = rule(gt=0)
    range_std: float = rule(gt=0)
    odometry_std: list[float] = rule(gt=0, length=3)  # with odometry, per step
    iterations: int = rule(ge=1)


@dataclass
class DatasetConfig:
    default_method: Method = MISSING
    # Without odometry the filter and the smoother take a random walk: speed and turn
    # rate noise of this std (m/s, rad/s), so a step of dt moves about speed_std * dt.
    speed_std: float = rule(gt=0)
    dev_stride: int = rule(ge=1)  # keep every n-th epoch of split=dev (LIAS: 100 Hz)
    eval_stride: int = rule(ge=1)  # ... of split=eval
    model: RangeModelConfig = MISSING
    snapshot: SnapshotConfig = MISSING
    pf: PfConfig = MISSING
    smoother: SmootherConfig = MISSING


@dataclass
class UwbExperiment(ExperimentConfig):
    """``experiment=uwb``: one :class:`DatasetConfig` per source of data: ``librsf``
    (Indoor_UWB), ``ranging`` (libRSF's Ranging_UWB pseudoranges, ``dataset=librsf
    split=eval``; ``model.range_std`` is their noise) and ``lias``."""

    librsf: DatasetConfig = MISSING
    ranging: DatasetConfig = MISSING
    lias: DatasetConfig = MISSING


@dataclass
class UwbConfig(Config):
    """The top level of ``experiment=uwb``: ``split``, and ``dataset`` one of
    :data:`jaxloc.io.UWB_DATASETS`."""

    split: Split = MISSING
    experiment: UwbExperiment = MISSING

    @staticmethod
    def validate(cfg: DictConfig, path: str) -> None:
        # ``dataset`` keeps the shared schema's str type when the configs are merged.
        names = [dataset.value for dataset in Dataset]
        require(cfg.dataset in names, path, "dataset", f"one of {', '.join(names)}", cfg.dataset)


# ------------------------------------------------------------------ building blocks


def _folds(dataset: str, split: str, runs: dict, root: str, dev_stride: int) -> list[tuple]:
    """``(run name, scored epochs [T] bool, training [(UwbRun, epochs)])``: a range model
    is never trained on an epoch it is scored on (LIAS's dynamic run: trained on the
    static runs, at the development split's stride)."""
    every = {name: np.ones(len(r.times), bool) for name, r in runs.items()}
    if dataset == "librsf":
        if split == "eval":  # pseudoranges: nothing to train
            return [(name, every[name], []) for name in runs]
        ((name, run),) = runs.items()
        half = np.arange(len(run.times)) < len(run.times) // 2
        return [(name, half, [(run, ~half)]), (name, ~half, [(run, half)])]
    if split == "dev":  # leave one static pose out
        return [(n, every[n], [(r, every[o]) for o, r in runs.items() if o != n]) for n in runs]
    static = io.load_uwb_runs("lias", "dev", root, dev_stride).values()
    return [
        (name, every[name], [(r, np.ones(len(r.times), bool)) for r in static]) for name in runs
    ]


def _fit(settings, training: list, run) -> tuple:
    """The range model fitted on ``training`` (``(model, FitResult)``); the start model
    and ``None`` without training data."""
    shape = run.ranges.shape[1:] if settings.per_link else ()
    start = UwbRangeModel.create(
        range_std=settings.range_std, offset=np.zeros(shape), scale=1.0,
        outlier_weight=settings.outlier_weight, max_range=settings.max_range, tags=run.tags,
    )  # fmt: skip
    if not training:
        return start, None
    picks = [(r, np.flatnonzero(epochs)[:: settings.train_stride]) for r, epochs in training]
    z = np.concatenate([r.ranges[i] for r, i in picks])
    truth = np.concatenate([r.truth_poses[i] for r, i in picks])  # poses: several tags
    optimizer = optax.adam(settings.learning_rate)
    fitted = calibration.fit_range_model(start, z, truth, run.anchors, optimizer, settings.steps)
    return fitted.params, fitted


def _pf_estimates(cfg, settings, model, run, key) -> np.ndarray:
    """The particle filter's mean pose at every epoch ``[T, 3]``."""
    n, dtype = int(cfg.num_particles), jnp.float32
    if run.twists is not None:
        motion = VelocityMotionModel.create(alphas=list(settings.pf.velocity_alphas))
        dt = np.diff(run.times, prepend=run.times[0]).astype(np.float32)
        controls = np.concatenate([run.twists, dt[:, None]], axis=1)
    else:  # a random walk: zero velocity, noise speed_std (m/s, rad/s)
        alphas = (1e-9,) * 6
        motion = VelocityMotionModel.create(alphas=alphas, min_std=float(settings.speed_std))
        controls = np.zeros((len(run.times), 3), np.float32)
        controls[:, 2] = np.diff(run.times, prepend=run.times[0])
    pf = filters.particle_filter(motion, model, "systematic", float(settings.pf.ess_threshold))
    low, high = run.anchors[:, :2].min(0), run.anchors[:, :2].max(0)
    k_xy, k_theta = jax.random.split(key)
    particles = jnp.concatenate([
        jax.random.uniform(k_xy, (n, 2), dtype, jnp.asarray(low), jnp.asarray(high)),
        jax.random.uniform(k_theta, (n, 1), dtype, -jnp.pi, jnp.pi),
    ], axis=1)  # fmt: skip
    _, infos, _ = filters.run(pf, key, pf.init(key, particles), jnp.asarray(controls),
                              jnp.asarray(run.ranges), jnp.asarray(run.anchors))  # fmt: skip
    return np.asarray(infos.mean)


def _smooth(settings, run, start, ranges) -> np.ndarray:
    """The smoother's poses ``[T, 3]`` from ``start`` over ``ranges`` ``[T, L, K]``."""
    s, dt = settings.smoother, np.diff(run.times).astype(np.float32)
    increments, steps = None, tuple(s.odometry_std)
    if run.twists is not None:
        increments = solvers.arc_increments(run.twists[1:], dt)
    else:  # the random walk: speed_std * dt per step (1 mm at least)
        steps = np.maximum(float(settings.speed_std) * dt, 1e-3)[:, None].repeat(3, axis=1)
    options = dict(range_std=s.range_std, odometry_std=steps,
                   loss=Loss(s.loss).value, loss_scale=s.loss_scale, bias=Bias(s.bias).value,
                   tags=jnp.asarray(run.tags), clock=run.kind == "pseudorange",
                   iterations=s.iterations)  # fmt: skip
    arrays = (jnp.asarray(start), jnp.asarray(ranges), jnp.asarray(run.anchors), increments)
    if s.window is None:
        solve = jax.jit(functools.partial(solvers.range_trajectory, **options))
        return np.asarray(solve(*arrays).poses)
    return np.asarray(solvers.windowed_range_trajectory(*arrays, window=int(s.window), **options))


# ------------------------------------------------------------------ the experiment


def uwb_experiment(cfg: DictConfig, out: Outputs) -> dict:
    dataset, split = Dataset(cfg.dataset).value, Split(cfg.split).value
    section = "ranging" if (dataset, split) == ("librsf", "eval") else dataset
    settings, pseudo = cfg.experiment[section], None
    began, times = time.perf_counter(), {}
    try:
        stride = int(settings.dev_stride if split == "dev" else settings.eval_stride)
        runs = io.load_uwb_runs(dataset, split, data_root(cfg), stride)
        folds = _folds(dataset, split, runs, data_root(cfg), int(settings.dev_stride))
    except ValueError as error:
        raise ConfigError(str(error)) from None
    times["load_s"] = time.perf_counter() - began
    estimates = {n: {m: np.zeros((len(r.times), 3)) for m in METHODS} for n, r in runs.items()}
    corrected = {name: np.array(run.ranges) for name, run in runs.items()}
    fitted_values, key, snap = [], jax.random.key(int(cfg.seed)), settings.snapshot
    bar = progress_bar(2 * len(folds) + len(runs), f"uwb {dataset} {split}", bool(cfg.progress))
    stage = Stages(bar)
    for index, (name, scored, training) in enumerate(folds):
        run = runs[name]
        with stage("calibration_s"):
            if run.kind == "pseudorange":
                pseudo = pseudo or PseudorangeModel.create(range_std=settings.model.range_std)
                model = pseudo
            else:
                model, fit = _fit(settings.model, training, run)
                corrected[name][scored] = np.asarray(model.correct(run.ranges))[scored]
                if fit is not None:
                    nll = {"start_nll": float(fit.losses[0]), "final_nll": float(fit.final_loss)}
                    fitted_values.append({"run": name, **nll, **_values(model)})
        with stage("fixes_and_pf_s"):
            fixes, _ = solvers.snapshot_fixes(
                jnp.asarray(corrected[name]), jnp.asarray(run.anchors), jnp.asarray(run.tags),
                pseudoranges=run.kind == "pseudorange", max_age=snap.max_age,
                loss=Loss(snap.loss).value, loss_scale=snap.loss_scale,
            )  # fmt: skip
            estimates[name]["snapshot"][scored] = np.asarray(fixes)[scored]
            pf = _pf_estimates(cfg, settings, model, run, jax.random.fold_in(key, index))
            estimates[name]["pf"][scored] = pf[scored]
    for name, run in runs.items():  # raw ranges where the smoother solves for the bias
        with stage("smoother_s"):
            ranges = run.ranges if Bias(settings.smoother.bias).value != "none" else corrected[name]
            estimates[name]["smoother"] = _smooth(settings, run, estimates[name]["pf"], ranges)
    bar.close()
    times.update(stage.times)

    residuals = np.concatenate([_residuals(run, corrected[name]) for name, run in runs.items()])
    truth = np.concatenate([r.truth for r in runs.values()])
    methods = {m: metrics.position_error_summary(
        np.concatenate([estimates[n][m] for n in runs]), truth) for m in METHODS}  # fmt: skip
    per_run = {n: {m: metrics.position_error_summary(estimates[n][m], r.truth) for m in METHODS}
               for n, r in runs.items()}  # fmt: skip
    first = next(iter(runs))
    plotting.plot_range_run(out.path("uwb.png"), runs[first].truth,
                            {m: estimates[first][m] for m in METHODS}, runs[first].anchors,
                            f"{dataset} {split}: {first}")  # fmt: skip
    default = Method(settings.default_method).value
    times["total_s"] = time.perf_counter() - began
    return {
        **{k: v for k, v in methods[default].items() if k.startswith("position_")},
        "default_method": default,
        "methods": methods,
        "runs": per_run,
        "reference": REFERENCE.get((dataset, split), {}),
        "calibration": fitted_values,
        "residual_at_truth_m": {  # corrected ranges (pseudoranges: less the epoch's mean)
            "median_abs": float(np.median(np.abs(residuals))),
            "p90_abs": float(np.percentile(np.abs(residuals), 90)),
        },
        "dataset": dataset,
        "split": split,
        "num_runs": len(runs),
        "num_epochs": int(sum(len(r.times) for r in runs.values())),
        "num_particles": int(cfg.num_particles),
        "wall_time_s": times,
    }


def _residuals(run, ranges) -> np.ndarray:
    """The finite :func:`jaxloc.sensors.range_residuals` at the run's true poses."""
    poses = run.truth_poses
    known = np.all(np.isfinite(poses), axis=1)
    residuals = range_residuals(ranges[known], poses[known], run.anchors, run.tags,
                                clock=run.kind == "pseudorange")  # fmt: skip
    residuals = np.asarray(residuals).ravel()
    return residuals[np.isfinite(residuals)]


def _values(model) -> dict:
    return {
        "offset_m": np.asarray(model.offset).round(4).tolist(),
        "scale": np.asarray(model.scale).round(4).tolist(),
        "range_std_m": float(model.range_std),
        "outlier_weight": float(model.outlier_weight),
    }


register_experiment("uwb", UwbExperiment, uwb_experiment, root=UwbConfig)
