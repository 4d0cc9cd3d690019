"""Monte Carlo trials of the Ubicarse estimators on simulated twisted devices.

Kumar, Gil, Katabi, Rus, "Ubicarse" (MobiCom 2014). Each trial
is one device of :func:`jaxloc.sim.simulate_twist` on a :class:`~jaxloc.sim.TwistScene`,
estimated with the settings of a :class:`TwistEstimator`:

- SAR (antennas 1-2 twisted): the relative channels with the calibrated phase offset
  removed (:func:`pair_channels`), the gyroscope drift from the summed sharpness of all
  APs' profiles (:func:`jaxloc.features.twist_drift`), then the SAR peaks and pose fixes
  (:func:`jaxloc.solvers.sar_pose_fix`) with the drift compensated (``"sar"``) and without
  (``"sar_uncompensated"``);
- baseline (antennas 1-3 held still): the phase-difference AoA
  (:func:`jaxloc.features.aoa.phase_difference_aoa`), scored by the closer of its two
  mirror azimuths, and the fix over both (:func:`jaxloc.solvers.static_pair_pose_fix`).

Errors: AoA errors of the top peak (and of the best of the peaks) against the true
device-frame azimuths, position and heading errors of the fixes
(:func:`jaxloc.metrics.fix_errors`: an invalid fix is an infinite error).
:func:`run_twist_trials` runs many devices in jitted batches, :func:`summarise_twist_trials`
reduces them to error statistics. :func:`compare_drift_estimators` compares the grid and
gradient drift estimators on the same twists (:func:`drift_twist`,
:func:`twist_drift_estimate`); :func:`calibration_twists` serve the calibration of the
pair (:mod:`jaxloc.calibration.antenna_pair`).

Example:
    >>> access_points = [[2.0, 2.0], [20.0, 0.5], [38.0, 3.0], [20.0, 24.0]]
    >>> scene = TwistScene.create(access_points, floor=(40.0, 25.0), phase_offset=0.7)
    >>> est = TwistEstimator(1.0, 4.0, 3, 15.0, (-0.2, 0.2), 41, 5.0, 4.5)
    >>> result = run_twist_trials(jax.random.key(0), scene, est, 2, math.radians(270.0), 0.05,
    ...                           4, 2)                        # 2 devices, 4 paths per AP
    >>> sorted(result)
    ['baseline', 'blocked', 'drift_estimate', 'drift_estimates_per_ap', 'sar', 'sar_uncompensated']
    >>> round(summarise_twist_trials(result)["sar"]["median_position_error_m"], 1)
    0.8
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Complex, Float, PRNGKeyArray

from jaxloc.batching import map_batched, round_up, unpad
from jaxloc.features.aoa import estimate_gyro_drift, phase_difference_aoa, relative_channels
from jaxloc.features.twist_aoa import azimuth_grid, twist_drift
from jaxloc.metrics import angle_errors, error_percentile, finite_or_none, fix_errors
from jaxloc.sim.twisted_device import TwistDraw, TwistScene, simulate_twist
from jaxloc.solvers.twist_pose import sar_pose_fix, static_pair_pose_fix

DRIFT_METHODS = ("grid", "gradient")
"""The ``method`` values of :func:`jaxloc.features.aoa.estimate_gyro_drift`."""

__all__ = [
    "DRIFT_METHODS",
    "TwistEstimator",
    "calibration_twist",
    "calibration_twists",
    "compare_drift_estimators",
    "drift_twist",
    "pair_channels",
    "run_twist_trials",
    "summarise_twist_trials",
    "twist_drift_estimate",
    "twist_trial",
]


@dataclass(frozen=True)
class TwistEstimator:
    """The estimators' settings (hashable: part of the compiled programs' key).

    Fields:
        azimuth_step_deg: the SAR spectrum grid step.
        drift_azimuth_step_deg: the (coarser) grid of the drift's profile sharpness.
        num_peaks: SAR peaks per AP, the candidates of the pose fix.
        min_peak_separation_deg: the least separation between two peaks.
        drift_range, num_drifts: the drift grid (rad/s, inclusive) and its size.
        residual_std_deg: bearing residual std of the MAP fix.
        outlier_cost: MAP cost of leaving an AP out of the fix; ``None``: every AP used.
    """

    azimuth_step_deg: float
    drift_azimuth_step_deg: float
    num_peaks: int
    min_peak_separation_deg: float
    drift_range: tuple[float, float]
    num_drifts: int
    residual_std_deg: float
    outlier_cost: float | None


def pair_channels(draw: TwistDraw, scene: TwistScene) -> Complex[Array, "K N"]:
    """The SAR pair's (antennas 1-2) relative channels ``[K, N]`` during the twist, with
    the scene's (calibrated) phase offset of antenna 2 removed."""
    relative = relative_channels(draw.twisting[..., 0], draw.twisting[..., 1])
    return relative * jnp.exp(-1j * jnp.float32(scene.phase_offset))


def _sar(relative, orientations, scene: TwistScene, est: TwistEstimator, draw) -> dict:
    """Peaks, AoA errors and pose errors of one device for given orientations."""
    sar = sar_pose_fix(
        relative, orientations, scene.anchors, scene.separation, scene.wavelength,
        azimuth_grid(est.azimuth_step_deg), est.num_peaks,
        math.radians(est.min_peak_separation_deg), math.radians(est.residual_std_deg),
        est.outlier_cost,
    )  # fmt: skip
    errors = angle_errors(sar.angles, draw.true_aoa[:, None])  # [K, P]
    position, heading = fix_errors(sar.fix.pose, sar.fix.valid, draw.centre, draw.heading)
    top_position, _ = fix_errors(sar.top_fix.pose, sar.top_fix.valid, draw.centre, draw.heading)
    return {
        "aoa_error": errors[:, 0],
        "best_peak_error": jnp.min(jnp.where(sar.valid, errors, jnp.inf), axis=1),
        "position_error": position,
        "heading_error": heading,
        "valid": sar.fix.valid,
        "top_position_error": top_position,
    }


def twist_trial(
    key: PRNGKeyArray,
    rotation_extent: float | Float[Array, ""],
    gyro_drift: float | Float[Array, ""],
    scene: TwistScene,
    estimator: TwistEstimator,
    num_paths: int,
) -> dict:
    """Every estimate of one simulated device (module docstring), a dict of arrays:
    ``"sar"``, ``"sar_uncompensated"`` (each ``aoa_error [K]``, ``best_peak_error [K]``,
    ``position_error``, ``heading_error``, ``valid``, ``top_position_error``),
    ``"baseline"`` (``aoa_error [K]``, ``position_error``, ``heading_error``, ``valid``),
    ``drift_estimate``, ``drift_estimates_per_ap [K]``, ``blocked [K]``. Errors in
    radians and metres."""
    draw = simulate_twist(key, scene, rotation_extent, gyro_drift, num_paths)
    relative, wavelength = pair_channels(draw, scene), scene.wavelength
    drift, per_ap = twist_drift(
        relative, draw.gyro, draw.times, scene.separation, wavelength,
        azimuth_grid(estimator.drift_azimuth_step_deg), estimator.drift_range,
        estimator.num_drifts,
    )  # fmt: skip
    theta = jax.vmap(
        lambda a, b: phase_difference_aoa(a, b, scene.baseline_separation, wavelength)
    )(draw.still[..., 0], draw.still[..., 2])  # the static pair 1-3 at rest: its phase offset is 0
    mirrors, base_fix = static_pair_pose_fix(theta, scene.anchors)
    base_pos, base_head = fix_errors(base_fix.pose, base_fix.valid, draw.centre, draw.heading)
    compensated = draw.gyro - drift * draw.times
    return {
        "sar": _sar(relative, compensated, scene, estimator, draw),
        "sar_uncompensated": _sar(relative, draw.gyro, scene, estimator, draw),
        "baseline": {
            "aoa_error": jnp.min(angle_errors(mirrors, draw.true_aoa[:, None]), axis=1),
            "position_error": base_pos,
            "heading_error": base_head,
            "valid": base_fix.valid,
        },
        "drift_estimate": drift,
        "drift_estimates_per_ap": per_ap,
        "blocked": draw.blocked,
    }


def run_twist_trials(
    key: PRNGKeyArray,
    scene: TwistScene,
    estimator: TwistEstimator,
    num_trials: int,
    rotation_extent: float,
    gyro_drift: float,
    num_paths: int,
    batch_size: int,
    progress=False,
) -> dict:
    """:func:`twist_trial` of ``num_trials`` devices (keys ``split(key)``, padded to whole
    batches) in jitted batches of ``batch_size`` (one compile per scene, estimator,
    ``num_paths`` and batch size; the extent and drift are traced): NumPy arrays with a
    leading trial axis. ``progress``: a bar of :func:`jaxloc.batching.progress_bar`
    (updated once per batch) or a bool."""
    batch = min(batch_size, num_trials)
    keys = jax.random.split(key, round_up(num_trials, batch))
    result = map_batched(
        twist_trial, keys, jnp.float32(rotation_extent), jnp.float32(gyro_drift), scene,
        estimator, int(num_paths), batch_size=batch, method="loop",
        in_axes=(0, None, None, None, None, None), to_host=True, progress=progress,
    )  # fmt: skip
    return unpad(result, num_trials)


def summarise_twist_trials(result: dict) -> dict:
    """Error statistics of :func:`run_twist_trials` (degrees, metres; ``None`` where a
    percentile reaches a failed fix): per method median / p90 AoA, position and heading
    errors and the valid fraction (SAR methods: the best peak's AoA, the top-peak fix);
    the SAR's median AoA error with the direct path clear and blocked; the blocked
    fraction; the drift estimates' median and p10 / p90 (joint and per AP)."""
    out, q, finite = {}, error_percentile, finite_or_none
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


def drift_twist(
    key: PRNGKeyArray,
    gyro_drift: float | Float[Array, ""],
    scene: TwistScene,
    rotation_extent: float,
    num_paths: int,
) -> tuple[Complex[Array, "K N"], Float[Array, "N"], Float[Array, "N"]]:
    """One simulated twist's inputs of a drift estimator: ``(relative [K, N], gyro [N],
    times [N])`` (:func:`pair_channels`, the gyroscope orientations and times)."""
    draw = simulate_twist(key, scene, rotation_extent, gyro_drift, num_paths)
    return pair_channels(draw, scene), draw.gyro, draw.times


def twist_drift_estimate(
    relative: Complex[Array, "K N"],
    gyro: Float[Array, "N"],
    times: Float[Array, "N"],
    scene: TwistScene,
    estimator: TwistEstimator,
    method: str,
    steps: int,
    learning_rate: float,
) -> Float[Array, ""]:
    """The device's gyroscope drift (rad/s) from all APs of one twist by
    :func:`jaxloc.features.aoa.estimate_gyro_drift` with ``method`` ``"grid"`` (the
    estimator's drift grid) or ``"gradient"`` (``steps`` Adam steps at ``learning_rate``)."""
    return estimate_gyro_drift(
        relative, gyro, times, scene.separation, scene.wavelength,
        azimuth_grid(estimator.drift_azimuth_step_deg), method, estimator.drift_range,
        estimator.num_drifts, steps, learning_rate,
    )  # fmt: skip


def compare_drift_estimators(
    key: PRNGKeyArray,
    scene: TwistScene,
    estimator: TwistEstimator,
    gyro_drifts: Sequence[float],
    num_trials: int,
    batch_size: int,
    rotation_extent: float,
    num_paths: int,
    gradient_steps: int,
    learning_rate: float,
    progress=False,
) -> dict:
    """Grid search vs gradient ascent (Adam from 0) for the gyroscope drift, on the same
    ``num_trials`` simulated twists per true drift (keys ``split(fold_in(key, i))`` for
    the ``i``-th drift; :func:`twist_drift_estimate`).

    Returns ``{"by_drift": {f"{drift:g}": {method: {"median_abs_error_rad_per_s",
    "p90_abs_error_rad_per_s", "within_0_02_fraction"}}}, "ms_per_twist": {method: ms}}``:
    absolute errors in rad/s, and the time per twist of the compiled estimator (the
    simulation and the compilation excluded; padded twists counted)."""
    batch = min(batch_size, num_trials)
    rows, seconds = {}, dict.fromkeys(DRIFT_METHODS, 0.0)
    for i, drift in enumerate(gyro_drifts):
        keys = jax.random.split(jax.random.fold_in(key, i), round_up(num_trials, batch))
        inputs = jax.block_until_ready(map_batched(
            drift_twist, keys, jnp.asarray(drift), scene, rotation_extent, num_paths,
            batch_size=batch, method="loop", in_axes=(0, None, None, None, None),
            progress=progress,
        ))  # fmt: skip
        rows[f"{drift:g}"] = {}
        for method in DRIFT_METHODS:
            estimate = lambda arrays, m=method: map_batched(  # noqa: E731
                twist_drift_estimate, *arrays, scene, estimator, m, gradient_steps,
                learning_rate, batch_size=batch, method="loop", in_axes=(0, 0, 0) + (None,) * 5,
            )  # fmt: skip
            if i == 0:  # compile outside the timing
                jax.block_until_ready(estimate([x[:batch] for x in inputs]))
            start = time.perf_counter()
            error = np.abs(np.asarray(estimate(inputs))[:num_trials] - drift)
            seconds[method] += time.perf_counter() - start
            rows[f"{drift:g}"][method] = {
                "median_abs_error_rad_per_s": float(np.median(error)),
                "p90_abs_error_rad_per_s": float(np.percentile(error, 90)),
                "within_0_02_fraction": float(np.mean(error <= 0.02)),
            }
    total = len(gyro_drifts) * round_up(num_trials, batch)
    return {"by_drift": rows, "ms_per_twist": {m: 1e3 * seconds[m] / total for m in DRIFT_METHODS}}


def calibration_twist(
    key: PRNGKeyArray, scene: TwistScene, rotation_extent: float, num_paths: int
) -> tuple[Complex[Array, "K N"], Float[Array, "N"], Float[Array, "K"], Complex[Array, "K"]]:
    """One twist with known AoA and no gyroscope drift, for calibrating the pair:
    ``(relative [K, N]`` (phase offset kept), ``gyro [N]``, ``true_aoa [K]``, ``still [K]``
    the sums of the pair's relative channels held still), the arguments of
    :class:`jaxloc.calibration.antenna_pair.PairData` and
    :func:`~jaxloc.calibration.antenna_pair.pair_errors`."""
    draw = simulate_twist(key, scene, rotation_extent, 0.0, num_paths)
    relative = relative_channels(draw.twisting[..., 0], draw.twisting[..., 1])
    still = jnp.sum(relative_channels(draw.still[..., 0], draw.still[..., 1]), axis=1)
    return relative, draw.gyro, draw.true_aoa, still


def calibration_twists(
    key: PRNGKeyArray, scene: TwistScene, count: int, rotation_extent: float, num_paths: int
) -> tuple[
    Complex[Array, "T K N"], Float[Array, "T N"], Float[Array, "T K"], Complex[Array, "T K"]
]:
    """:func:`calibration_twist` of ``count`` devices (keys ``split(key, count)``), in one
    ``vmap``: the arrays with a leading twist axis ``T = count``."""
    return map_batched(
        calibration_twist, jax.random.split(key, count), scene, rotation_extent, num_paths,
        batch_size=count, method="vmap", in_axes=(0, None, None, None),
    )  # fmt: skip
