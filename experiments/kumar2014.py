"""``experiment=kumar2014``: Ubicarse, SAR angle spectra of a twisted 2-antenna device.

A simulated reproduction of Kumar, Gil, Katabi, Rus, "Accurate indoor localization with
zero start-up cost" (MobiCom 2014; ALGORITHMS.md section 5). A user twists a hand-held
device with two antennas; the rotation emulates a circular array (synthetic aperture,
SAR), the angle of arrival (AoA) of every Wi-Fi access point (AP) is read off its SAR
spectrum, and position and heading follow from the AoAs to APs at known positions.

Each trial is one device of :func:`jaxloc.sim.simulate_twist`. SAR: the gyroscope drift
(:func:`jaxloc.features.twist_drift`), the top peaks per AP
(:func:`jaxloc.features.sar_peaks`) with the drift compensated and without, the MAP fix
over the peaks (:func:`jaxloc.solvers.bearing_pose_fix_candidates`) and the fix of
the top peaks alone. Baseline: the phase-difference AoA of the static pair 1-3, scored
by the closer of its two mirror azimuths (:func:`jaxloc.features.mirror_azimuths`),
fixed over both. Errors: :func:`jaxloc.metrics.fix_errors` (an invalid fix is an
infinite error). Then sweeps (rotation extent, paths, gyroscope drift, SAR separation),
grid vs gradient drift estimation on the same twists, and the calibration of the
separation and phase offset (:mod:`jaxloc.calibration.antenna_pair`).

``metrics.json`` (a contract): ``sar_median_aoa_error_deg``,
``baseline_median_aoa_error_deg``, ``median_position_error_m``,
``p90_position_error_m``, ``median_heading_error_deg`` (SAR, drift-compensated,
candidates fix); extras: ``main`` (per method: AoA and pose error statistics, valid
fractions, drift estimates, CDF points), ``sweeps``, ``drift_methods``, ``calibration``,
sizes and wall times. Plots: ``kumar2014_cdf.png`` (error CDFs), ``kumar2014_sweeps.png``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
from omegaconf import MISSING, DictConfig

from experiments.common import Outputs
from experiments.config import ConfigError, ExperimentConfig, key_path, register_experiment, rule
from jaxloc import plotting
from jaxloc.batching import map_batched, progress_bar, round_up, unpad
from jaxloc.calibration import antenna_pair
from jaxloc.features import azimuth_grid, mirror_azimuths, sar_peaks, twist_drift
from jaxloc.features.aoa import estimate_gyro_drift, phase_difference_aoa, relative_channels
from jaxloc.metrics import angle_errors, error_percentile, error_quantiles, fix_errors
from jaxloc.metrics import finite_or_none as finite
from jaxloc.sim import TwistScene, simulate_twist
from jaxloc.solvers import bearing_pose_fix, bearing_pose_fix_candidates

__all__ = ["Kumar2014Experiment", "kumar2014_experiment", "run_trials"]

# ------------------------------------------------------------------ schema


def _ordered(cfg, path: str, name: str, strict: bool = False) -> None:
    low, high = cfg[name]
    if high < low or (strict and high == low):
        relation = "<" if strict else "<="
        key = key_path(path, name)
        raise ConfigError(f"{key} must be [low, high] with low {relation} high, got {[low, high]}")


@dataclass
class FloorConfig:
    width: float = rule(ge=1, le=1000)
    height: float = rule(ge=1, le=1000)
    margin: float = rule(ge=0, le=100)

    @staticmethod
    def validate(cfg: DictConfig, path: str) -> None:
        if 2 * cfg.margin >= min(cfg.width, cfg.height):
            key = key_path(path, "margin")
            raise ConfigError(
                f"{key} must be below half the floor's width and height, got {cfg.margin}"
            )


@dataclass
class RadioConfig:
    wavelength_m: float = rule(gt=0, le=10)
    separation_m: float = rule(gt=0, le=1)
    baseline_separation_m: float = rule(gt=0, le=1)
    phase_offset_rad: float = rule(ge=-math.pi, le=math.pi)
    noise_std: float = rule(ge=0, le=10)
    num_paths: int = rule(ge=1)
    reflection_gain: list[float] = rule(ge=0, le=10, length=2)
    extra_path_m: list[float] = rule(ge=0, le=1000, length=2)
    blocked_probability: float = rule(ge=0, le=1)
    blocked_gain: float = rule(ge=0, le=1)

    @staticmethod
    def validate(cfg: DictConfig, path: str) -> None:
        _ordered(cfg, path, "reflection_gain")
        _ordered(cfg, path, "extra_path_m")


@dataclass
class TwistConfig:
    num_snapshots: int = rule(ge=8)
    duration_s: float = rule(gt=0, le=600)
    rotation_extent_deg: float = rule(gt=0, le=720)
    translation_std_m: float = rule(ge=0, le=1)
    gyro_noise_std_rad: float = rule(ge=0, le=1)
    gyro_drift_rad_per_s: float = rule(ge=-1, le=1)


@dataclass
class SpectrumConfig:
    azimuth_step_deg: float = rule(gt=0, le=30)
    num_peaks: int = rule(ge=1)
    min_peak_separation_deg: float = rule(ge=0, le=180)
    drift_azimuth_step_deg: float = rule(gt=0, le=30)
    drift_range: list[float] = rule(ge=-1, le=1, length=2)
    num_drifts: int = rule(ge=3)

    @staticmethod
    def validate(cfg: DictConfig, path: str) -> None:
        _ordered(cfg, path, "drift_range", strict=True)


@dataclass
class PoseConfig:
    residual_std_deg: float = rule(gt=0, le=90)
    outlier_cost: float | None = rule(gt=0)  # null: every AP is used


@dataclass
class SweepsConfig:
    num_trials: int = rule(ge=1)
    rotation_extent_deg: list[float] = rule(gt=0, le=720, min_length=1)
    num_paths: list[int] = rule(ge=1, min_length=1)
    gyro_drift_rad_per_s: list[float] = rule(ge=-1, le=1, min_length=1)
    separation_m: list[float] = rule(gt=0, le=1, min_length=1)


@dataclass
class DriftMethodsConfig:
    num_trials: int = rule(ge=1)
    gyro_drift_rad_per_s: list[float] = rule(ge=-1, le=1, min_length=1)
    gradient_steps: int = rule(ge=1)
    learning_rate: float = rule(gt=0, le=10)


@dataclass
class CalibrationConfig:
    num_trials: int = rule(ge=1)
    num_eval_trials: int = rule(ge=1)
    steps: int = rule(ge=1)
    learning_rate: float = rule(gt=0, le=10)
    separation_start_m: float = rule(gt=0, le=1)
    phase_offset_start_rad: float = rule(ge=-math.pi, le=math.pi)


@dataclass
class Kumar2014Experiment(ExperimentConfig):
    """``experiment=kumar2014`` (``configs/experiment/kumar2014.yaml`` explains each key);
    ``access_points``: 3 to 8 ``[x, y]`` positions."""

    floor: FloorConfig = MISSING
    access_points: list[list[float]] = rule(min_length=3, max_length=8)
    radio: RadioConfig = MISSING
    twist: TwistConfig = MISSING
    spectrum: SpectrumConfig = MISSING
    pose: PoseConfig = MISSING
    num_trials: int = rule(ge=1)
    batch_size: int = rule(ge=1)
    sweeps: SweepsConfig = MISSING
    drift_methods: DriftMethodsConfig = MISSING
    calibration: CalibrationConfig = MISSING

    @staticmethod
    def validate(cfg: DictConfig, path: str) -> None:
        for index, point in enumerate(cfg.access_points):
            if len(point) != 2:
                key = key_path(path, "access_points")
                raise ConfigError(f"{key}[{index}] must be [x, y], got {list(point)}")
        if (combinations := cfg.spectrum.num_peaks ** len(cfg.access_points)) > 20_000:
            raise ConfigError(
                f"{key_path(path, 'spectrum.num_peaks')} ** (number of access points) must be "
                f"<= 20000 (the candidate fix solves every combination), got {combinations}"
            )


# ------------------------------------------------------------------ one device


@dataclass(frozen=True)
class Estimator:
    """The estimators' settings (static: part of the compiled programs' key)."""

    azimuth_step_deg: float
    drift_azimuth_step_deg: float
    num_peaks: int
    min_peak_separation_deg: float
    drift_range: tuple[float, float]
    num_drifts: int
    residual_std_deg: float
    outlier_cost: float | None


def _relative(draw, scene: TwistScene):
    """The SAR pair's relative channels ``[K, N]``, the calibrated phase offset removed."""
    relative = relative_channels(draw.twisting[..., 0], draw.twisting[..., 1])
    return relative * jnp.exp(-1j * jnp.float32(scene.phase_offset))


def _sar(relative, orientations, scene: TwistScene, est: Estimator, draw) -> dict:
    """Peaks, AoA errors and pose fixes of one device for given orientations."""
    angles, values, valid = sar_peaks(
        relative, orientations, scene.separation, scene.wavelength,
        azimuth_grid(est.azimuth_step_deg), est.num_peaks,
        math.radians(est.min_peak_separation_deg),
    )  # fmt: skip
    errors = angle_errors(angles, draw.true_aoa[:, None])  # [K, P]
    fix, _ = bearing_pose_fix_candidates(
        angles, scene.anchors, valid, values, math.radians(est.residual_std_deg),
        outlier_cost=est.outlier_cost,
    )  # fmt: skip
    top_fix = bearing_pose_fix(angles[:, 0], scene.anchors)
    pos, head = fix_errors(fix.pose, fix.valid, draw.centre, draw.heading)
    top_position, _ = fix_errors(top_fix.pose, top_fix.valid, draw.centre, draw.heading)
    return {
        "aoa_error": errors[:, 0],
        "best_peak_error": jnp.min(jnp.where(valid, errors, jnp.inf), axis=1),
        "position_error": pos,
        "heading_error": head,
        "valid": fix.valid,
        "top_position_error": top_position,
    }


def _device(key, extent, drift, scene: TwistScene, est: Estimator, num_paths: int) -> dict:
    """Every estimate for one simulated device (a dict of arrays)."""
    draw = simulate_twist(key, scene, extent, drift, num_paths)
    relative, wl = _relative(draw, scene), scene.wavelength
    drift_hat, per_ap = twist_drift(
        relative, draw.gyro, draw.times, scene.separation, wl,
        azimuth_grid(est.drift_azimuth_step_deg), est.drift_range, est.num_drifts,
    )  # fmt: skip
    theta = jax.vmap(lambda a, b: phase_difference_aoa(a, b, scene.baseline_separation, wl))(
        draw.still[..., 0], draw.still[..., 2]
    )  # the static pair 1-3 at rest: its phase offset is 0
    mirrors = mirror_azimuths(theta)  # [K, 2]
    base_fix, _ = bearing_pose_fix_candidates(mirrors, scene.anchors)
    base_pos, base_head = fix_errors(base_fix.pose, base_fix.valid, draw.centre, draw.heading)
    return {
        "sar": _sar(relative, draw.gyro - drift_hat * draw.times, scene, est, draw),
        "sar_uncompensated": _sar(relative, draw.gyro, scene, est, draw),
        "baseline": {
            "aoa_error": jnp.min(angle_errors(mirrors, draw.true_aoa[:, None]), axis=1),
            "position_error": base_pos,
            "heading_error": base_head,
            "valid": base_fix.valid,
        },
        "drift_estimate": drift_hat,
        "drift_estimates_per_ap": per_ap,
        "blocked": draw.blocked,
    }


def run_trials(key, scene, est, num_trials, extent_rad, drift, num_paths, batch_size, bar=None):
    """``num_trials`` devices in jitted batches of ``batch_size`` (one compile per scene,
    estimator and ``num_paths``): NumPy arrays with a leading trial axis."""
    batch = min(batch_size, num_trials)
    keys = jax.random.split(key, round_up(num_trials, batch))
    result = map_batched(
        _device, keys, jnp.float32(extent_rad), jnp.float32(drift), scene, est, int(num_paths),
        batch_size=batch, method="loop", in_axes=(0, None, None, None, None, None),
        to_host=True, progress=bar if bar is not None else False,
    )  # fmt: skip
    return unpad(result, num_trials)


# ------------------------------------------------------------------ drift: grid vs gradient


def _drift_inputs(key, drift, scene, extent, num_paths):
    draw = simulate_twist(key, scene, extent, drift, num_paths)
    return _relative(draw, scene), draw.gyro, draw.times


def _drift(relative, gyro, times, scene, est, method, steps, learning_rate):
    return estimate_gyro_drift(
        relative, gyro, times, scene.separation, scene.wavelength,
        azimuth_grid(est.drift_azimuth_step_deg), method, est.drift_range, est.num_drifts,
        steps, learning_rate,
    )  # fmt: skip


def compare_drift_methods(key, scene, est, exp: DictConfig, bar=None) -> dict:
    """Grid search vs gradient ascent (Adam from 0) on the same simulated twists per true
    drift: absolute errors (rad/s), time per twist (compiled, simulation excluded)."""
    dm, methods, rows = exp.drift_methods, ("grid", "gradient"), {}
    batch, seconds = min(exp.batch_size, dm.num_trials), dict.fromkeys(("grid", "gradient"), 0.0)
    extent = math.radians(exp.twist.rotation_extent_deg)
    for i, drift in enumerate(dm.gyro_drift_rad_per_s):
        keys = jax.random.split(jax.random.fold_in(key, i), round_up(dm.num_trials, batch))
        inputs = jax.block_until_ready(map_batched(
            _drift_inputs, keys, jnp.asarray(drift), scene, extent, exp.radio.num_paths,
            batch_size=batch, method="loop", in_axes=(0, None, None, None, None), progress=bar,
        ))  # fmt: skip
        rows[f"{drift:g}"] = {}
        for method in methods:
            estimate = lambda arrays, m=method: map_batched(  # noqa: E731
                _drift, *arrays, scene, est, m, dm.gradient_steps, dm.learning_rate,
                batch_size=batch, method="loop", in_axes=(0, 0, 0) + (None,) * 5,
            )  # fmt: skip
            if i == 0:  # compile outside the timing
                jax.block_until_ready(estimate([x[:batch] for x in inputs]))
            start = time.perf_counter()
            error = np.abs(np.asarray(estimate(inputs))[: dm.num_trials] - drift)
            seconds[method] += time.perf_counter() - start
            rows[f"{drift:g}"][method] = {
                "median_abs_error_rad_per_s": float(np.median(error)),
                "p90_abs_error_rad_per_s": float(np.percentile(error, 90)),
                "within_0_02_fraction": float(np.mean(error <= 0.02)),
            }
    total = len(dm.gyro_drift_rad_per_s) * round_up(dm.num_trials, batch)
    return {
        "by_drift": rows,
        "ms_per_twist": {m: 1e3 * seconds[m] / total for m in methods},
        "num_trials": dm.num_trials,
        "gradient_steps": dm.gradient_steps,
        "learning_rate": dm.learning_rate,
        "num_drifts": exp.spectrum.num_drifts,
    }


# ------------------------------------------------------------------ calibration


def _calibration_twist(key, scene, extent, num_paths):
    """One twist with known AoA, no gyroscope drift: relative channels ``[K, N]`` (phase
    offset kept), orientations, true AoAs and the still pair's channel sums ``[K]``."""
    draw = simulate_twist(key, scene, extent, 0.0, num_paths)
    relative = relative_channels(draw.twisting[..., 0], draw.twisting[..., 1])
    still = jnp.sum(relative_channels(draw.still[..., 0], draw.still[..., 1]), axis=1)
    return relative, draw.gyro, draw.true_aoa, still


def calibrate(key, scene, est, exp: DictConfig) -> dict:
    """Learn the separation and antenna 2's phase offset; held-out errors with the start,
    learned and true values (:mod:`jaxloc.calibration.antenna_pair`)."""
    c, extent = exp.calibration, math.radians(exp.twist.rotation_extent_deg)

    def twists(k, count):
        return map_batched(
            _calibration_twist, jax.random.split(k, count), scene, extent, exp.radio.num_paths,
            batch_size=count, method="vmap", in_axes=(0, None, None, None),
        )  # fmt: skip

    k_train, k_eval = jax.random.split(key)
    relative, gyro, true_aoa, _ = twists(k_train, c.num_trials)
    held_out = twists(k_eval, c.num_eval_trials)
    data = antenna_pair.PairData(relative, gyro, true_aoa, scene.wavelength)
    fitted = antenna_pair.fit_antenna_pair(
        data, c.separation_start_m, c.phase_offset_start_rad, c.steps, c.learning_rate
    )
    start = {"separation_m": c.separation_start_m, "phase_offset_rad": c.phase_offset_start_rad}
    values = {
        "start": start,
        "learned": antenna_pair.pair_parameters(fitted.params),
        "true": {"separation_m": scene.separation, "phase_offset_rad": scene.phase_offset},
    }
    azimuths = azimuth_grid(est.azimuth_step_deg)
    true_params = antenna_pair.pair_params(scene.separation, scene.phase_offset)
    return {
        **values,
        "loss_start": float(fitted.losses[0]),
        "loss_final": fitted.final_loss,
        "loss_at_true": float(antenna_pair.coherent_pair_loss(true_params, data)),
        "loss_history": [float(v) for v in fitted.losses[:: max(1, c.steps // 50)]],
        "held_out": {
            name: antenna_pair.pair_error_medians(
                *held_out, v["separation_m"], v["phase_offset_rad"], azimuths, scene.wavelength
            )
            for name, v in values.items()
        },
        "steps": c.steps,
        "num_trials": c.num_trials,
        "num_eval_trials": c.num_eval_trials,
    }


# ------------------------------------------------------------------ summaries and plots


def _summary(result: dict) -> dict:
    """Error statistics of one batch of trials (degrees, metres)."""
    out, q = {}, error_percentile
    for name in ("sar", "sar_uncompensated", "baseline"):
        block = result[name]
        aoa, head = np.degrees(block["aoa_error"]), np.degrees(block["heading_error"])
        out[name] = {
            "median_aoa_error_deg": q(aoa, 50),
            "p90_aoa_error_deg": q(aoa, 90),
            "median_position_error_m": finite(q(block["position_error"], 50)),
            "p90_position_error_m": finite(q(block["position_error"], 90)),
            "median_heading_error_deg": finite(q(head, 50)),
            "valid_fraction": float(np.mean(block["valid"])),
        }
        if name != "baseline":
            top = block["top_position_error"]
            out[name]["median_best_peak_aoa_error_deg"] = q(
                np.degrees(block["best_peak_error"]), 50
            )
            out[name]["top_peak_median_position_error_m"] = finite(q(top, 50))
            out[name]["top_peak_p90_position_error_m"] = finite(q(top, 90))
    blocked, sar_aoa = result["blocked"].astype(bool), np.degrees(result["sar"]["aoa_error"])
    out["sar"]["median_aoa_error_deg_direct_path"] = q(sar_aoa[~blocked], 50)
    out["sar"]["median_aoa_error_deg_blocked_direct_path"] = (
        q(sar_aoa[blocked], 50) if blocked.any() else None
    )
    out["blocked_fraction"] = float(np.mean(blocked))
    drift, per_ap = result["drift_estimate"], result["drift_estimates_per_ap"]
    out["drift_estimate_median_rad_per_s"] = q(drift, 50)
    out["drift_estimate_p10_p90_rad_per_s"] = [q(drift, 10), q(drift, 90)]
    out["per_ap_drift_estimate_p10_p90_rad_per_s"] = [q(per_ap, 10), q(per_ap, 90)]
    return out


_SWEEP_LINES = {
    "SAR median position (m)": (("sar", "median_position_error_m"), "o-"),
    "SAR p90 position (m)": (("sar", "p90_position_error_m"), "s--"),
    "SAR median AoA (deg)": (("sar", "median_aoa_error_deg"), "^-"),
    "baseline median AoA (deg)": (("baseline", "median_aoa_error_deg"), "v:"),
}
_DRIFT_LINES = {
    f"{label}: median {what} (deg)": ((method, f"median_{what}_error_deg"), style)
    for method, style, label in (("sar", "o-", "compensated"), ("sar_uncompensated", "s--", "raw"))
    for what in ("heading", "aoa")
}


def _plot(out: Outputs, main: dict, sweeps: dict, calibration: dict) -> None:
    sar, raw, base = main["sar"], main["sar_uncompensated"], main["baseline"]
    aoa = {
        "SAR (twist), top peak": np.degrees(sar["aoa_error"]),
        "SAR, no drift compensation": np.degrees(raw["aoa_error"]),
        "2-antenna phase difference": np.degrees(base["aoa_error"]),
    }
    position = {
        "SAR, peak candidates": sar["position_error"],
        "SAR, top peaks only": sar["top_position_error"],
        "2-antenna baseline (mirror candidates)": base["position_error"],
    }
    plotting.plot_error_cdfs(
        out.path("kumar2014_cdf.png"),
        [("AoA error (deg)", aoa), ("position error (m)", position)],
        title="kumar2014: Ubicarse SAR vs 2-antenna AoA (simulated library)",
    )
    loss = {
        "x": None,
        "series": {"loss": calibration["loss_history"]},
        "hline": (calibration["loss_at_true"], "loss at true values"),
        "xlabel": "Adam step (subsampled)",
        "ylabel": "calibration loss",
    }
    panels = [
        plotting.sweep_panel(sweeps[name], _SWEEP_LINES, label, log_y=True)
        for name, label in (
            ("rotation_extent_deg", "rotation extent (deg)"),
            ("num_paths", "paths (direct + reflections)"),
        )
    ]
    panels.append(
        plotting.sweep_panel(sweeps["gyro_drift_rad_per_s"], _DRIFT_LINES, "gyro drift (rad/s)")
    )
    panels.append(loss)
    plotting.plot_line_panels(out.path("kumar2014_sweeps.png"), panels)


# ------------------------------------------------------------------ experiment


def kumar2014_experiment(cfg: DictConfig, out: Outputs) -> dict:
    exp = cfg.experiment
    floor, radio, twist, spectrum, sw = exp.floor, exp.radio, exp.twist, exp.spectrum, exp.sweeps
    scene = TwistScene.create(
        [list(p) for p in exp.access_points], (floor.width, floor.height), floor.margin,
        radio.wavelength_m, radio.separation_m, radio.baseline_separation_m,
        radio.phase_offset_rad, radio.noise_std, tuple(radio.reflection_gain),
        tuple(radio.extra_path_m), radio.blocked_probability, radio.blocked_gain,
        twist.num_snapshots, twist.duration_s, twist.translation_std_m, twist.gyro_noise_std_rad,
    )  # fmt: skip
    est = Estimator(
        spectrum.azimuth_step_deg, spectrum.drift_azimuth_step_deg, spectrum.num_peaks,
        spectrum.min_peak_separation_deg, tuple(spectrum.drift_range), spectrum.num_drifts,
        exp.pose.residual_std_deg, exp.pose.outlier_cost,
    )  # fmt: skip
    k_main, k_sweep, k_cal = jax.random.split(jax.random.key(int(cfg.seed)), 3)
    extent, drift = math.radians(twist.rotation_extent_deg), twist.gyro_drift_rad_per_s
    batches = lambda n: -(-n // min(exp.batch_size, n))  # noqa: E731
    sweep_values = (sw.rotation_extent_deg, sw.num_paths, sw.gyro_drift_rad_per_s, sw.separation_m)
    bar = progress_bar(
        batches(exp.num_trials) + sum(map(len, sweep_values)) * batches(sw.num_trials)
        + len(exp.drift_methods.gyro_drift_rad_per_s) * batches(exp.drift_methods.num_trials),
        "kumar2014", bool(cfg.progress), unit="batch",
    )  # fmt: skip

    def trials(key, num, scene=scene, extent=extent, drift=drift, num_paths=radio.num_paths):
        return run_trials(key, scene, est, num, extent, drift, num_paths, exp.batch_size, bar)

    times, start = {}, time.perf_counter()
    main = trials(k_main, exp.num_trials)
    summary = _summary(main)
    times["main_s"], start = time.perf_counter() - start, time.perf_counter()
    changes = {  # sweep -> (key stream, the change to the main run)
        "rotation_extent_deg": (0, lambda v: {"extent": math.radians(v)}),
        "num_paths": (100, lambda v: {"num_paths": v}),
        "gyro_drift_rad_per_s": (200, lambda v: {"drift": v}),
        "separation_m": (300, lambda v: {"scene": dataclasses.replace(scene, separation=v)}),
    }
    sweeps = {name: {} for name in changes}
    for (name, (stream, change)), values in zip(changes.items(), sweep_values, strict=True):
        for i, value in enumerate(values):
            result = trials(jax.random.fold_in(k_sweep, stream + i), sw.num_trials, **change(value))
            sweeps[name][f"{value:g}"] = _summary(result)
    times["sweeps_s"], start = time.perf_counter() - start, time.perf_counter()
    drift_methods = compare_drift_methods(jax.random.fold_in(k_sweep, 400), scene, est, exp, bar)
    bar.close()
    times["drift_methods_s"], start = time.perf_counter() - start, time.perf_counter()
    calibration = calibrate(k_cal, scene, est, exp)
    times["calibration_s"], start = time.perf_counter() - start, time.perf_counter()
    _plot(out, main, sweeps, calibration)
    times["plots_s"] = time.perf_counter() - start

    sar, base = main["sar"], main["baseline"]
    cdf = {
        "sar_aoa_error_deg": error_quantiles(np.degrees(sar["aoa_error"])),
        "baseline_aoa_error_deg": error_quantiles(np.degrees(base["aoa_error"])),
        "sar_position_error_m": error_quantiles(sar["position_error"]),
        "baseline_position_error_m": error_quantiles(base["position_error"]),
    }
    sizes = {
        "num_trials": exp.num_trials,
        "num_access_points": len(exp.access_points),
        "num_snapshots": twist.num_snapshots,
        "sweep_trials": sw.num_trials,
    }
    return {
        "sar_median_aoa_error_deg": summary["sar"]["median_aoa_error_deg"],
        "baseline_median_aoa_error_deg": summary["baseline"]["median_aoa_error_deg"],
        "median_position_error_m": summary["sar"]["median_position_error_m"],
        "p90_position_error_m": summary["sar"]["p90_position_error_m"],
        "median_heading_error_deg": summary["sar"]["median_heading_error_deg"],
        "main": {**summary, "cdf": cdf},
        "sweeps": sweeps,
        "drift_methods": drift_methods,
        "calibration": calibration,
        "sizes": sizes,
        "wall_time_s": times,
    }


register_experiment("kumar2014", Kumar2014Experiment, kumar2014_experiment)
