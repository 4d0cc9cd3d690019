"""``experiment=kumar2014``: Ubicarse, SAR angle spectra of a twisted 2-antenna device.

A simulated reproduction of Kumar, Gil, Katabi, Rus, "Accurate indoor localization with
zero start-up cost" (MobiCom 2014; ALGORITHMS.md section 5, seed slides ``000_*``). A
user twists a hand-held device with two antennas; the rotation emulates a circular
antenna array (synthetic aperture, SAR), and the angle of arrival (AoA) of every Wi-Fi
access point (AP) is read off its SAR angle spectrum. Position and heading follow from
the AoAs to several APs at known positions.

World: a library-like floor (``floor.width`` x ``floor.height`` metres, 2-D), the APs of
``access_points`` at known positions. Each **trial** is one device at a uniform random
position (``floor.margin`` from the walls) and a uniform random heading ``h0``:

- :func:`jaxloc.sim.rf.twist_path`: one smooth sweep of ``rotation_extent_deg`` starting
  at ``h0``, a hand wobble of ``translation_std_m``, a gyroscope with random-walk noise
  and a constant drift (rad/s). The device frame is its orientation at ``t = 0``; the
  gyroscope gives orientations relative to it (``phi_i = measured_i - measured_0``), so
  the heading ``h0`` is unknown to the estimator.
- :func:`jaxloc.sim.rf.rotation_channels` per AP: the two antennas ``separation_m``
  apart along the device's +x axis, ``num_paths`` paths (direct + reflections from
  random azimuths), a random common phase per snapshot, complex noise, the direct path
  blocked (gain ``blocked_gain``) with probability ``blocked_probability`` per AP, and a
  hardware phase offset ``phase_offset_rad`` on antenna 2 (known to the estimators in the
  main run; learned in the calibration part).
- **SAR** per AP: the translation-resilient relative channel ``h2 conj(h1)``
  (:func:`jaxloc.sensors.aoa.relative_channels`), the gyroscope drift estimated per AP by
  profile sharpness (:func:`~jaxloc.sensors.aoa.estimate_gyro_drift`, grid search) and
  combined over the APs by the median (the drift is the device's), the compensated
  orientations, :func:`~jaxloc.sensors.aoa.sar_spectrum` with ``radius = separation``,
  the ``num_peaks`` highest peaks (:func:`~jaxloc.sensors.aoa.spectrum_peaks`). The AoA
  error is the top peak's. Also computed without drift compensation.
- **Baseline** per AP: the 2-antenna phase-difference AoA
  (:func:`~jaxloc.sensors.aoa.phase_difference_aoa`) of the same device held still at
  its rest orientation ``h0`` (same multipath, noise, hand wobble), the phase offset
  removed. A linear pair cannot tell front from back: its AoA error is that of the
  *closer* of the two mirror azimuths (a generous score).
- **Pose**: SAR: :func:`jaxloc.geometric.bearing_pose_fix_candidates` over the top peaks
  of every AP with their peak values (multipath: the MAP combination of peaks); also the
  top peaks alone (:func:`~jaxloc.geometric.bearing_pose_fix`). Baseline: the candidates
  form with both mirror azimuths as 2 candidates per AP (no peak values). Position error
  against the mean device centre, heading error against ``h0``; an invalid fix counts as
  an infinite error.

Sweeps (``sweeps.num_trials`` trials each, all else as the main run): rotation extent,
number of paths, gyroscope drift (with and without compensation), the SAR pair's antenna
separation (the baseline pair unchanged).

Drift methods (``drift_methods``): grid search vs gradient ascent (optax Adam) of
:func:`~jaxloc.sensors.aoa.estimate_gyro_drift` on the same new twists per true drift,
absolute errors and the time per twist of each.

Calibration: the antenna separation and antenna 2's phase offset learned by Adam
(optax) from simulated twists with known AoA (``calibration.num_trials`` devices),
starting from wrong values. The loss is one minus the *coherent* matched-filter
response at the known azimuth, ``Re[e^{-j delta} (1/n) sum_i h^_i
exp(-j k r cos(alpha_0 - phi_i))] / ((1/n) sum_i |h^_i|)``, averaged over devices and
APs: its modulus is the (unnormalised) SAR spectrum value at the true azimuth, which
fixes ``r``; its phase fixes ``delta`` (the SAR spectrum itself is blind to ``delta``; the
baseline is not). Evaluated on other devices: AoA errors with the start, learned and
true values.

``metrics.json`` (a contract): ``sar_median_aoa_error_deg``,
``baseline_median_aoa_error_deg``, ``median_position_error_m``,
``p90_position_error_m``, ``median_heading_error_deg`` (SAR, drift-compensated,
candidates fix); extras: ``main`` (per method: AoA and pose error statistics, valid
fractions, drift estimates, CDF points), ``sweeps``, ``drift_methods``, ``calibration``,
sizes and wall times. Plots: ``kumar2014_cdf.png`` (AoA and position error CDFs, SAR vs
baseline) and ``kumar2014_sweeps.png`` (the three sweeps and the calibration loss).
"""

from __future__ import annotations

import functools
import math
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax
from omegaconf import DictConfig, ListConfig

from experiments.run import (
    ConfigError,
    Outputs,
    bounded_number,
    config_int,
    config_list,
    config_node,
    config_number,
    positive_int,
)
from jaxloc.geometric import bearing_pose_fix, bearing_pose_fix_candidates
from jaxloc.geometry import wrap_angle
from jaxloc.sensors.aoa import (
    estimate_gyro_drift,
    phase_difference_aoa,
    relative_channels,
    sar_spectrum,
    spectrum_peaks,
)
from jaxloc.sim import rf

__all__ = ["check_config", "kumar2014_experiment", "run_trials"]

# ------------------------------------------------------------------ config checks


def _int_list(node, name, path) -> list[int]:
    value = node.get(name)
    if not isinstance(value, list | tuple | ListConfig) or len(value) == 0:
        raise ConfigError(f"{path}.{name} must be a non-empty list of integers, got {value!r}")
    return [positive_int(v, f"{path}.{name}[{i}]") for i, v in enumerate(value)]


def _range(node, name, path, low=None, high=None) -> tuple[float, float]:
    pair = config_list(node, name, path, low, high, length=2)
    if pair[1] < pair[0]:
        raise ConfigError(f"{path}.{name} must be [low, high] with low <= high, got {pair}")
    return pair[0], pair[1]


def check_config(exp: DictConfig) -> dict:
    """Every field of ``experiment``, checked up front (one-line ConfigError messages)."""
    f = config_node(exp, "floor")
    floor = {
        "width": config_number(f, "width", "experiment.floor", 1.0, 1000.0),
        "height": config_number(f, "height", "experiment.floor", 1.0, 1000.0),
        "margin": config_number(f, "margin", "experiment.floor", 0.0, 100.0),
    }
    if 2 * floor["margin"] >= min(floor["width"], floor["height"]):
        raise ConfigError("experiment.floor.margin must be below half the floor's width and height")
    aps = exp.get("access_points")
    if not isinstance(aps, list | tuple | ListConfig) or not 3 <= len(aps) <= 8:
        raise ConfigError(
            f"experiment.access_points must be a list of 3 to 8 [x, y] positions, got {aps!r}"
        )
    ap_list = []
    for i, ap in enumerate(aps):
        if not isinstance(ap, list | tuple | ListConfig) or len(ap) != 2:
            raise ConfigError(f"experiment.access_points[{i}] must be [x, y], got {ap!r}")
        ap_list.append(
            [bounded_number(v, f"experiment.access_points[{i}][{j}]") for j, v in enumerate(ap)]
        )
    r = config_node(exp, "radio")
    p = "experiment.radio"
    radio = {
        "wavelength_m": config_number(r, "wavelength_m", p, 0.0, 10.0, True),
        "separation_m": config_number(r, "separation_m", p, 0.0, 1.0, True),
        "baseline_separation_m": config_number(r, "baseline_separation_m", p, 0.0, 1.0, True),
        "phase_offset_rad": config_number(r, "phase_offset_rad", p, -math.pi, math.pi),
        "noise_std": config_number(r, "noise_std", p, 0.0, 10.0),
        "num_paths": config_int(r, "num_paths", p),
        "reflection_gain": _range(r, "reflection_gain", p, 0.0, 10.0),
        "extra_path_m": _range(r, "extra_path_m", p, 0.0, 1000.0),
        "blocked_probability": config_number(r, "blocked_probability", p, 0.0, 1.0),
        "blocked_gain": config_number(r, "blocked_gain", p, 0.0, 1.0),
    }
    t = config_node(exp, "twist")
    p = "experiment.twist"
    twist = {
        "num_snapshots": config_int(t, "num_snapshots", p),
        "duration_s": config_number(t, "duration_s", p, 0.0, 600.0, True),
        "rotation_extent_deg": config_number(t, "rotation_extent_deg", p, 0.0, 720.0, True),
        "translation_std_m": config_number(t, "translation_std_m", p, 0.0, 1.0),
        "gyro_noise_std_rad": config_number(t, "gyro_noise_std_rad", p, 0.0, 1.0),
        "gyro_drift_rad_per_s": config_number(t, "gyro_drift_rad_per_s", p, -1.0, 1.0),
    }
    if twist["num_snapshots"] < 8:
        raise ConfigError("experiment.twist.num_snapshots must be at least 8")
    s = config_node(exp, "spectrum")
    p = "experiment.spectrum"
    spectrum = {
        "azimuth_step_deg": config_number(s, "azimuth_step_deg", p, 0.0, 30.0, True),
        "num_peaks": config_int(s, "num_peaks", p),
        "min_peak_separation_deg": config_number(s, "min_peak_separation_deg", p, 0.0, 180.0),
        "drift_azimuth_step_deg": config_number(s, "drift_azimuth_step_deg", p, 0.0, 30.0, True),
        "drift_range": config_list(s, "drift_range", p, -1.0, 1.0, length=2),
        "num_drifts": config_int(s, "num_drifts", p),
    }
    if spectrum["drift_range"][1] <= spectrum["drift_range"][0]:
        raise ConfigError("experiment.spectrum.drift_range must be [low, high] with low < high")
    if spectrum["num_drifts"] < 3:
        raise ConfigError("experiment.spectrum.num_drifts must be at least 3")
    if spectrum["num_peaks"] ** len(ap_list) > 20_000:
        raise ConfigError(
            "experiment.spectrum.num_peaks: num_peaks ** (number of access points) must be "
            "<= 20000 (the candidate fix solves every combination)"
        )
    po = config_node(exp, "pose")
    pose = {
        "residual_std_deg": config_number(
            po, "residual_std_deg", "experiment.pose", 0.0, 90.0, True
        )
    }
    outlier = po.get("outlier_cost")
    if outlier is not None:
        outlier = config_number(po, "outlier_cost", "experiment.pose", 0.0, None, True)
    pose["outlier_cost"] = outlier
    sw = config_node(exp, "sweeps")
    p = "experiment.sweeps"
    sweeps = {
        "num_trials": config_int(sw, "num_trials", p),
        "rotation_extent_deg": config_list(sw, "rotation_extent_deg", p, 0.0, 720.0, True),
        "num_paths": _int_list(sw, "num_paths", p),
        "gyro_drift_rad_per_s": config_list(sw, "gyro_drift_rad_per_s", p, -1.0, 1.0),
        "separation_m": config_list(sw, "separation_m", p, 0.0, 1.0, True),
    }
    dm = config_node(exp, "drift_methods")
    p = "experiment.drift_methods"
    drift_methods = {
        "num_trials": config_int(dm, "num_trials", p),
        "gyro_drift_rad_per_s": config_list(dm, "gyro_drift_rad_per_s", p, -1.0, 1.0),
        "gradient_steps": config_int(dm, "gradient_steps", p),
        "learning_rate": config_number(dm, "learning_rate", p, 0.0, 10.0, True),
    }
    c = config_node(exp, "calibration")
    p = "experiment.calibration"
    calibration = {
        "num_trials": config_int(c, "num_trials", p),
        "num_eval_trials": config_int(c, "num_eval_trials", p),
        "steps": config_int(c, "steps", p),
        "learning_rate": config_number(c, "learning_rate", p, 0.0, 10.0, True),
        "separation_start_m": config_number(c, "separation_start_m", p, 0.0, 1.0, True),
        "phase_offset_start_rad": config_number(c, "phase_offset_start_rad", p, -math.pi, math.pi),
    }
    return {
        "floor": floor,
        "access_points": ap_list,
        "radio": radio,
        "twist": twist,
        "spectrum": spectrum,
        "pose": pose,
        "num_trials": config_int(exp, "num_trials", "experiment"),
        "batch_size": config_int(exp, "batch_size", "experiment"),
        "sweeps": sweeps,
        "drift_methods": drift_methods,
        "calibration": calibration,
    }


# ------------------------------------------------------------------ simulation


def _grid(step_deg: float) -> jnp.ndarray:
    count = max(int(round(360.0 / step_deg)), 8)
    return jnp.linspace(-math.pi, math.pi, count, endpoint=False, dtype=jnp.float32)


def _simulate(key, settings, extent, drift, num_paths):
    """One device: its twist and the channels ``[K, N, 2]`` (twisting) and ``[K, N, 2]``
    (held still at the rest orientation) from every AP, plus the truth."""
    floor, radio, twist = settings["floor"], settings["radio"], settings["twist"]
    aps = jnp.asarray(settings["access_points"], jnp.float32)
    num_aps = aps.shape[0]
    k_pos, k_head, k_path, k_block, k_chan = jax.random.split(key, 5)
    low = jnp.asarray([floor["margin"], floor["margin"]], jnp.float32)
    high = jnp.asarray(
        [floor["width"] - floor["margin"], floor["height"] - floor["margin"]], jnp.float32
    )
    position = jax.random.uniform(k_pos, (2,), jnp.float32, low, high)
    h0 = jax.random.uniform(k_head, (), jnp.float32, -math.pi, math.pi)
    path = rf.twist_path(
        k_path, twist["num_snapshots"], extent, twist["translation_std_m"],
        twist["gyro_noise_std_rad"], drift, twist["duration_s"], heading=h0 + 0.5 * extent,
    )  # fmt: skip
    centres = position[None, :] + path.centres
    blocked = jax.random.bernoulli(k_block, radio["blocked_probability"], (num_aps,))
    offsets = jnp.asarray(
        [[0.0, 0.0], [radio["separation_m"], 0.0], [radio["baseline_separation_m"], 0.0]],
        jnp.float32,
    )  # antennas 1 and 2: the SAR pair; antennas 1 and 3: the baseline pair
    rest = jnp.full_like(path.true_orientations, h0)
    offset = jnp.exp(1j * jnp.float32(radio["phase_offset_rad"])).astype(jnp.complex64)

    def channels(k, ap, block, orientations):
        h = rf.rotation_channels(
            k, ap, centres, orientations, offsets, radio["wavelength_m"], num_paths,
            radio["noise_std"], True, block, radio["blocked_gain"],
            tuple(radio["reflection_gain"]), tuple(radio["extra_path_m"]),
        )  # fmt: skip
        return h.at[:, 1].multiply(offset)  # antenna 2's hardware phase offset

    keys = jax.random.split(k_chan, num_aps)
    # The same key per AP: the same reflections (and noise draw) twisting and at rest.
    per_ap = jax.vmap(channels, in_axes=(0, 0, 0, None))
    twisting = per_ap(keys, aps, blocked, path.true_orientations)
    still = per_ap(keys, aps, blocked, rest)
    centre = jnp.mean(centres, axis=0)
    true_aoa = wrap_angle(jax.vmap(lambda ap: rf.azimuth_to(ap, centre))(aps) - h0)  # [K]
    gyro = path.measured_orientations - path.measured_orientations[0]  # device frame
    return {
        "twisting": twisting,
        "still": still,
        "gyro": gyro,
        "times": path.times,
        "centre": centre,
        "heading": h0,
        "true_aoa": true_aoa,
        "blocked": blocked,
    }


def _aoa_error(estimate, truth):
    return jnp.abs(wrap_angle(estimate - truth))


def _pose_errors(fix, centre, heading):
    position = jnp.where(fix.valid, jnp.linalg.norm(fix.pose[:2] - centre), jnp.inf)
    angle = jnp.where(fix.valid, _aoa_error(fix.pose[2], heading), jnp.inf)
    return position, angle


def _sar_estimates(relative, orientations, settings, azimuths, aps, sim):
    """Spectra, peaks, AoA errors and the pose fixes of one device for given orientations."""
    radio, spectrum = settings["radio"], settings["spectrum"]
    r, wl = radio["separation_m"], radio["wavelength_m"]
    spectra = jax.vmap(lambda h: sar_spectrum(h, orientations, r, wl, azimuths))(relative)
    angles, values, valid = jax.vmap(
        lambda s: spectrum_peaks(
            s, azimuths, spectrum["num_peaks"], math.radians(spectrum["min_peak_separation_deg"])
        )
    )(spectra)  # [K, P]
    top_error = _aoa_error(angles[:, 0], sim["true_aoa"])
    any_error = jnp.min(
        jnp.where(valid, _aoa_error(angles, sim["true_aoa"][:, None]), jnp.inf), axis=1
    )
    fix, choice = bearing_pose_fix_candidates(
        angles,
        aps,
        valid,
        values,
        math.radians(settings["pose"]["residual_std_deg"]),
        outlier_cost=settings["pose"]["outlier_cost"],
    )
    top_fix = bearing_pose_fix(angles[:, 0], aps)
    pos, head = _pose_errors(fix, sim["centre"], sim["heading"])
    top_pos, top_head = _pose_errors(top_fix, sim["centre"], sim["heading"])
    chosen = jnp.take_along_axis(angles, jnp.maximum(choice, 0)[:, None], axis=1)[:, 0]
    return {
        "aoa_error": top_error,
        "best_peak_error": any_error,
        "chosen_error": jnp.where(choice >= 0, _aoa_error(chosen, sim["true_aoa"]), jnp.inf),
        "position_error": pos,
        "heading_error": head,
        "valid": fix.valid,
        "top_position_error": top_pos,
        "top_heading_error": top_head,
    }


def _estimate_drift(relative, gyro, times, radius, wavelength, azimuths, spectrum):
    """The device's gyroscope drift (rad/s) from every AP's channels at once
    (:func:`~jaxloc.sensors.aoa.estimate_gyro_drift` with ``[K, N]`` channels: summed
    sharpness, grid + parabola), and each AP's own estimate, for reference."""
    low, high = spectrum["drift_range"]
    count = spectrum["num_drifts"]

    def estimate(channels):
        return estimate_gyro_drift(
            channels, gyro, times, radius, wavelength, azimuths, "grid", (low, high), count
        )

    return estimate(relative), jax.vmap(estimate)(relative)


def _device(key, extent, drift, settings, num_paths):
    """Every estimate for one device (a dict of arrays)."""
    radio, spectrum = settings["radio"], settings["spectrum"]
    aps = jnp.asarray(settings["access_points"], jnp.float32)
    r, wl = radio["separation_m"], radio["wavelength_m"]
    sim = _simulate(key, settings, extent, drift, num_paths)
    relative = relative_channels(sim["twisting"][..., 0], sim["twisting"][..., 1])  # [K, N]
    # The calibrated phase offset (a constant factor: the SAR spectrum does not see it).
    relative = relative * jnp.exp(-1j * jnp.float32(radio["phase_offset_rad"]))
    coarse = _grid(spectrum["drift_azimuth_step_deg"])
    drift_hat, drifts = _estimate_drift(
        relative, sim["gyro"], sim["times"], r, wl, coarse, spectrum
    )
    azimuths = _grid(spectrum["azimuth_step_deg"])
    compensated = sim["gyro"] - drift_hat * sim["times"]
    sar = _sar_estimates(relative, compensated, settings, azimuths, aps, sim)
    raw = _sar_estimates(relative, sim["gyro"], settings, azimuths, aps, sim)

    # Baseline: the static pair at rest, phase offset removed, both mirror azimuths.
    h1, h3 = sim["still"][..., 0], sim["still"][..., 2]
    d = radio["baseline_separation_m"]
    theta = jax.vmap(lambda a, b: phase_difference_aoa(a, b, d, wl))(h1, h3)  # [K]
    mirrors = jnp.stack([0.5 * math.pi - theta, theta - 0.5 * math.pi], axis=1)  # [K, 2]
    mirrors = wrap_angle(mirrors)
    base_error = jnp.min(_aoa_error(mirrors, sim["true_aoa"][:, None]), axis=1)
    base_fix, _ = bearing_pose_fix_candidates(mirrors, aps)
    base_pos, base_head = _pose_errors(base_fix, sim["centre"], sim["heading"])
    return {
        "sar": sar,
        "sar_uncompensated": raw,
        "baseline": {
            "aoa_error": base_error,
            "position_error": base_pos,
            "heading_error": base_head,
            "valid": base_fix.valid,
        },
        "drift_estimate": drift_hat,
        "drift_estimates_per_ap": drifts,
        "blocked": sim["blocked"],
    }


@functools.partial(jax.jit, static_argnames=("settings_key", "num_paths"))
def _batch(keys, extent, drift, settings_key, num_paths):
    settings = _SETTINGS[settings_key]
    return jax.vmap(lambda k: _device(k, extent, drift, settings, num_paths))(keys)


_SETTINGS: dict = {}


def _settings_key(settings: dict) -> str:
    key = repr(settings)
    _SETTINGS[key] = settings
    return key


def run_trials(key, settings, num_trials, extent_rad, drift, num_paths, bar=None) -> dict:
    """``num_trials`` devices in batches of ``settings["batch_size"]`` (one compile per
    ``num_paths``): NumPy arrays with a leading trial axis."""
    batch = min(settings["batch_size"], num_trials)
    num_batches = -(-num_trials // batch)
    keys = jax.random.split(key, num_batches * batch).reshape(num_batches, batch)
    skey = _settings_key(settings)
    parts = []
    for index in range(num_batches):
        result = _batch(
            keys[index], jnp.float32(extent_rad), jnp.float32(drift), skey, int(num_paths)
        )
        parts.append(jax.tree_util.tree_map(np.asarray, result))
        if bar is not None:
            bar.update(1)
    merged = jax.tree_util.tree_map(lambda *xs: np.concatenate(xs, axis=0), *parts)
    return jax.tree_util.tree_map(lambda x: x[:num_trials], merged)


# ------------------------------------------------------------------ drift: grid vs gradient


@functools.partial(jax.jit, static_argnames=("settings_key",))
def _drift_inputs(keys, drift, settings_key):
    """Simulated twists for the drift comparison: relative channels ``[B, K, N]`` (phase
    offset removed), gyroscope orientations and times ``[B, N]``."""
    settings = _SETTINGS[settings_key]
    radio = settings["radio"]
    extent = math.radians(settings["twist"]["rotation_extent_deg"])

    def one(key):
        sim = _simulate(key, settings, extent, drift, radio["num_paths"])
        relative = relative_channels(sim["twisting"][..., 0], sim["twisting"][..., 1])
        relative = relative * jnp.exp(-1j * jnp.float32(radio["phase_offset_rad"]))
        return relative, sim["gyro"], sim["times"]

    return jax.vmap(one)(keys)


@functools.partial(jax.jit, static_argnames=("settings_key", "method"))
def _drift_batch(relative, gyro, times, settings_key, method):
    """``estimate_gyro_drift`` (summed sharpness over the APs) per twist of a batch."""
    settings = _SETTINGS[settings_key]
    radio, spectrum, dm = settings["radio"], settings["spectrum"], settings["drift_methods"]
    azimuths = _grid(spectrum["drift_azimuth_step_deg"])

    def one(channels, orientations, t):
        return estimate_gyro_drift(
            channels, orientations, t, radio["separation_m"], radio["wavelength_m"], azimuths,
            method, tuple(spectrum["drift_range"]), spectrum["num_drifts"],
            dm["gradient_steps"], dm["learning_rate"],
        )  # fmt: skip

    return jax.vmap(one)(relative, gyro, times)


def compare_drift_methods(key, settings, bar=None) -> dict:
    """Grid search vs gradient ascent (optax Adam from 0) on the same simulated twists, per
    true drift of ``settings["drift_methods"]``: absolute error statistics (rad/s) and the
    time per twist of each (compiled, after one warm-up batch; simulation not included)."""
    dm = settings["drift_methods"]
    skey = _settings_key(settings)
    batch = min(settings["batch_size"], dm["num_trials"])
    num_batches = -(-dm["num_trials"] // batch)
    rows, seconds = {}, {m: 0.0 for m in _DRIFT_METHODS}
    for i, drift in enumerate(dm["gyro_drift_rad_per_s"]):
        keys = jax.random.split(jax.random.fold_in(key, i), num_batches * batch)
        estimates = {m: [] for m in _DRIFT_METHODS}
        for index in range(num_batches):
            inputs = _drift_inputs(keys[index * batch : (index + 1) * batch], drift, skey)
            jax.block_until_ready(inputs)
            for method in _DRIFT_METHODS:
                if i == 0 and index == 0:  # compile outside the timing
                    jax.block_until_ready(_drift_batch(*inputs, skey, method))
                start = time.perf_counter()
                value = jax.block_until_ready(_drift_batch(*inputs, skey, method))
                seconds[method] += time.perf_counter() - start
                estimates[method].append(np.asarray(value))
            if bar is not None:
                bar.update(1)
        row = {}
        for method in _DRIFT_METHODS:
            error = np.abs(np.concatenate(estimates[method])[: dm["num_trials"]] - drift)
            row[method] = {
                "median_abs_error_rad_per_s": float(np.median(error)),
                "p90_abs_error_rad_per_s": float(np.percentile(error, 90)),
                "within_0_02_fraction": float(np.mean(error <= 0.02)),
            }
        rows[f"{drift:g}"] = row
    total = len(dm["gyro_drift_rad_per_s"]) * num_batches * batch
    return {
        "by_drift": rows,
        "ms_per_twist": {m: 1e3 * seconds[m] / total for m in _DRIFT_METHODS},
        "num_trials": dm["num_trials"],
        "gradient_steps": dm["gradient_steps"],
        "learning_rate": dm["learning_rate"],
        "num_drifts": settings["spectrum"]["num_drifts"],
    }


_DRIFT_METHODS = ("grid", "gradient")


# ------------------------------------------------------------------ summaries


def _stat(values, q) -> float:
    values = np.asarray(values, np.float64).ravel()
    return float(np.percentile(values, q)) if values.size else float("nan")


def _finite_or_none(value: float):
    return value if math.isfinite(value) else None


def _summary(result: dict) -> dict:
    """Error statistics of one batch of trials (degrees, metres)."""
    out = {}
    for name in ("sar", "sar_uncompensated", "baseline"):
        block = result[name]
        aoa = np.degrees(block["aoa_error"])
        pos, head = block["position_error"], np.degrees(block["heading_error"])
        row = {
            "median_aoa_error_deg": _stat(aoa, 50),
            "p90_aoa_error_deg": _stat(aoa, 90),
            "median_position_error_m": _finite_or_none(_stat(pos, 50)),
            "p90_position_error_m": _finite_or_none(_stat(pos, 90)),
            "median_heading_error_deg": _finite_or_none(_stat(head, 50)),
            "valid_fraction": float(np.mean(block["valid"])),
        }
        if name != "baseline":
            row["median_best_peak_aoa_error_deg"] = _stat(np.degrees(block["best_peak_error"]), 50)
            row["top_peak_median_position_error_m"] = _finite_or_none(
                _stat(block["top_position_error"], 50)
            )
            row["top_peak_p90_position_error_m"] = _finite_or_none(
                _stat(block["top_position_error"], 90)
            )
        out[name] = row
    blocked = result["blocked"].astype(bool)
    sar_aoa = np.degrees(result["sar"]["aoa_error"])
    out["sar"]["median_aoa_error_deg_direct_path"] = _stat(sar_aoa[~blocked], 50)
    out["sar"]["median_aoa_error_deg_blocked_direct_path"] = (
        _stat(sar_aoa[blocked], 50) if blocked.any() else None
    )
    out["blocked_fraction"] = float(np.mean(blocked))
    out["drift_estimate_median_rad_per_s"] = _stat(result["drift_estimate"], 50)
    out["drift_estimate_p10_p90_rad_per_s"] = [
        _stat(result["drift_estimate"], 10),
        _stat(result["drift_estimate"], 90),
    ]
    out["per_ap_drift_estimate_p10_p90_rad_per_s"] = [
        _stat(result["drift_estimates_per_ap"], 10),
        _stat(result["drift_estimates_per_ap"], 90),
    ]
    return out


def _cdf_points(values, quantiles=(10, 25, 50, 75, 90, 95, 99)) -> dict:
    values = np.asarray(values, np.float64).ravel()
    return {str(q): _finite_or_none(float(np.percentile(values, q))) for q in quantiles}


# ------------------------------------------------------------------ calibration


def _calibration_data(key, settings, num_trials):
    """Twists with known AoA: relative channels ``[T, K, N]``, orientations ``[T, N]``,
    true AoAs ``[T, K]`` and the still pair's relative channel sums ``[T, K]``."""
    twist, radio = settings["twist"], settings["radio"]
    extent = math.radians(twist["rotation_extent_deg"])

    def one(k):
        sim = _simulate(k, settings, extent, 0.0, radio["num_paths"])  # gyro drift calibrated
        relative = relative_channels(sim["twisting"][..., 0], sim["twisting"][..., 1])
        still = jnp.sum(relative_channels(sim["still"][..., 0], sim["still"][..., 1]), axis=1)
        return relative, sim["gyro"], sim["true_aoa"], still

    keys = jax.random.split(key, num_trials)
    return jax.jit(jax.vmap(one))(keys)


def _coherent_loss(params, relative, orientations, true_aoa, wavelength):
    """1 - mean Re[e^{-j delta} (1/n) sum_i h^_i exp(-j k r cos(alpha_0 - phi_i))] / mean|h^|."""
    separation = jnp.exp(params["log_separation"])
    delta = params["phase_offset"]
    phase = (2.0 * math.pi / wavelength) * separation * jnp.cos(
        true_aoa[..., None] - orientations[:, None, :]
    ) + delta  # [T, K, N]
    h_re, h_im = jnp.real(relative), jnp.imag(relative)
    response = jnp.mean(h_re * jnp.cos(phase) + h_im * jnp.sin(phase), axis=-1)
    energy = jnp.mean(jnp.abs(relative), axis=-1)
    return 1.0 - jnp.mean(response / jnp.maximum(energy, 1e-12))


def _calibration_errors(data, separation, phase_offset, settings) -> dict:
    """Held-out errors with given (separation, phase offset): the median AoA error (deg)
    of the SAR top peak, and the median phase-model residual (deg) of the *static* pair
    1-2, ``|wrap(arg(sum h2 conj h1) - delta - k r cos(alpha_0))|`` (what a phase-difference
    AoA of that pair relies on; the SAR spectrum does not see ``delta``)."""
    relative, gyro, true_aoa, still = data
    wl = settings["radio"]["wavelength_m"]
    azimuths = _grid(settings["spectrum"]["azimuth_step_deg"])

    @jax.jit
    def errors(separation, phase_offset):
        def sar_one(h, orient, truth):
            s = sar_spectrum(h, orient, separation, wl, azimuths)
            return _aoa_error(azimuths[jnp.argmax(s)], truth)

        sar = jax.vmap(jax.vmap(sar_one, in_axes=(0, None, 0)))(relative, gyro, true_aoa)
        dpsi = jnp.arctan2(jnp.imag(still), jnp.real(still))
        model = phase_offset + (2.0 * math.pi / wl) * separation * jnp.cos(true_aoa)
        return sar, jnp.abs(wrap_angle(dpsi - model))

    sar, phase = errors(jnp.float32(separation), jnp.float32(phase_offset))
    return {
        "sar_median_aoa_error_deg": float(np.degrees(np.median(np.asarray(sar)))),
        "static_pair_median_phase_residual_deg": float(np.degrees(np.median(np.asarray(phase)))),
    }


def calibrate(key, settings) -> dict:
    """Learn the separation and antenna 2's phase offset (module docstring)."""
    c, radio = settings["calibration"], settings["radio"]
    k_train, k_eval = jax.random.split(key)
    train = _calibration_data(k_train, settings, c["num_trials"])
    held_out = _calibration_data(k_eval, settings, c["num_eval_trials"])
    wl = radio["wavelength_m"]
    relative, gyro, true_aoa, _ = train
    optimiser = optax.adam(c["learning_rate"])
    params = {
        "log_separation": jnp.log(jnp.float32(c["separation_start_m"])),
        "phase_offset": jnp.float32(c["phase_offset_start_rad"]),
    }
    loss = functools.partial(
        _coherent_loss, relative=relative, orientations=gyro, true_aoa=true_aoa, wavelength=wl
    )

    @jax.jit
    def step(carry, _):
        params, state = carry
        value, grads = jax.value_and_grad(loss)(params)
        updates, state = optimiser.update(grads, state, params)
        return (optax.apply_updates(params, updates), state), value

    (params, _), history = jax.lax.scan(step, (params, optimiser.init(params)), None, c["steps"])
    history = np.asarray(history)
    learned = {
        "separation_m": float(np.exp(params["log_separation"])),
        "phase_offset_rad": float(wrap_angle(params["phase_offset"])),
    }
    start = {
        "separation_m": c["separation_start_m"],
        "phase_offset_rad": c["phase_offset_start_rad"],
    }
    true = {"separation_m": radio["separation_m"], "phase_offset_rad": radio["phase_offset_rad"]}
    final_loss = float(loss(params))
    true_params = {
        "log_separation": jnp.log(jnp.float32(true["separation_m"])),
        "phase_offset": jnp.float32(true["phase_offset_rad"]),
    }
    evaluation = {
        name: _calibration_errors(held_out, p["separation_m"], p["phase_offset_rad"], settings)
        for name, p in (("start", start), ("learned", learned), ("true", true))
    }
    return {
        "start": start,
        "learned": learned,
        "true": true,
        "loss_start": float(history[0]),
        "loss_final": final_loss,
        "loss_at_true": float(loss(true_params)),
        "loss_history": [float(v) for v in history[:: max(1, len(history) // 50)]],
        "held_out": evaluation,
        "steps": c["steps"],
        "num_trials": c["num_trials"],
        "num_eval_trials": c["num_eval_trials"],
    }


# ------------------------------------------------------------------ plots


def _plot(out: Outputs, main: dict, sweeps: dict, calibration: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def cdf(ax, values, label):
        values = np.sort(np.asarray(values, np.float64).ravel())
        finite = values[np.isfinite(values)]
        ax.plot(finite, np.arange(1, finite.size + 1) / values.size, label=label)

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    cdf(axes[0], np.degrees(main["sar"]["aoa_error"]), "SAR (twist), top peak")
    cdf(axes[0], np.degrees(main["sar_uncompensated"]["aoa_error"]), "SAR, no drift compensation")
    cdf(axes[0], np.degrees(main["baseline"]["aoa_error"]), "2-antenna phase difference")
    axes[0].set_xlabel("AoA error (deg)")
    axes[0].set_ylabel("CDF")
    axes[0].set_xscale("log")
    axes[0].legend()
    cdf(axes[1], main["sar"]["position_error"], "SAR, peak candidates")
    cdf(axes[1], main["sar"]["top_position_error"], "SAR, top peaks only")
    cdf(axes[1], main["baseline"]["position_error"], "2-antenna baseline (mirror candidates)")
    axes[1].set_xlabel("position error (m)")
    axes[1].set_xscale("log")
    axes[1].legend()
    for ax in axes:
        ax.grid(True, which="both", alpha=0.3)
    fig.suptitle("kumar2014: Ubicarse SAR vs 2-antenna AoA (simulated library)")
    fig.tight_layout()
    fig.savefig(out.path("kumar2014_cdf.png"), dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(1, 4, figsize=(18, 4))
    for ax, name, xlabel in (
        (axes[0], "rotation_extent_deg", "rotation extent (deg)"),
        (axes[1], "num_paths", "paths (direct + reflections)"),
    ):
        rows = sweeps[name]
        x = [float(k) for k in rows]
        ax.plot(x, [rows[k]["sar"]["median_position_error_m"] or np.nan for k in rows], "o-",
                label="SAR median position (m)")  # fmt: skip
        ax.plot(x, [rows[k]["sar"]["p90_position_error_m"] or np.nan for k in rows], "s--",
                label="SAR p90 position (m)")  # fmt: skip
        ax.plot(x, [rows[k]["sar"]["median_aoa_error_deg"] for k in rows], "^-",
                label="SAR median AoA (deg)")  # fmt: skip
        ax.plot(x, [rows[k]["baseline"]["median_aoa_error_deg"] for k in rows], "v:",
                label="baseline median AoA (deg)")  # fmt: skip
        ax.set_xlabel(xlabel)
        ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    rows = sweeps["gyro_drift_rad_per_s"]
    x = [float(k) for k in rows]
    ax = axes[2]
    for method, style, label in (("sar", "o-", "compensated"), ("sar_uncompensated", "s--", "raw")):
        ax.plot(x, [rows[k][method]["median_heading_error_deg"] or np.nan for k in rows], style,
                label=f"{label}: median heading (deg)")  # fmt: skip
        ax.plot(x, [rows[k][method]["median_aoa_error_deg"] for k in rows], style, alpha=0.5,
                label=f"{label}: median AoA (deg)")  # fmt: skip
    ax.set_xlabel("gyro drift (rad/s)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    ax = axes[3]
    ax.plot(calibration["loss_history"])
    ax.axhline(calibration["loss_at_true"], color="k", ls=":", label="loss at true values")
    ax.set_xlabel("Adam step (subsampled)")
    ax.set_ylabel("calibration loss")
    ax.legend(fontsize=7)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(out.path("kumar2014_sweeps.png"), dpi=110)
    plt.close(fig)


# ------------------------------------------------------------------ experiment


def kumar2014_experiment(cfg: DictConfig, out: Outputs) -> dict:
    from tqdm.auto import tqdm

    settings = check_config(cfg.experiment)
    key = jax.random.key(int(cfg.seed))
    k_main, k_sweep, k_cal = jax.random.split(key, 3)
    twist, radio, sw = settings["twist"], settings["radio"], settings["sweeps"]
    extent = math.radians(twist["rotation_extent_deg"])
    drift = twist["gyro_drift_rad_per_s"]
    batch = settings["batch_size"]
    batches = lambda n: -(-n // min(batch, n))  # noqa: E731
    num_sweep_runs = len(sw["rotation_extent_deg"]) + len(sw["num_paths"])
    num_sweep_runs += len(sw["gyro_drift_rad_per_s"]) + len(sw["separation_m"])
    dm = settings["drift_methods"]
    num_drift_batches = len(dm["gyro_drift_rad_per_s"]) * batches(dm["num_trials"])
    bar = tqdm(
        total=batches(settings["num_trials"])
        + num_sweep_runs * batches(sw["num_trials"])
        + num_drift_batches,
        desc="kumar2014", unit="batch", disable=not bool(cfg.progress), leave=False,
    )  # fmt: skip
    times = {}
    start = time.perf_counter()
    main = run_trials(
        k_main, settings, settings["num_trials"], extent, drift, radio["num_paths"], bar
    )
    times["main_s"] = time.perf_counter() - start
    summary = _summary(main)

    start = time.perf_counter()
    sweeps = {
        "rotation_extent_deg": {}, "num_paths": {}, "gyro_drift_rad_per_s": {}, "separation_m": {}
    }  # fmt: skip
    for i, value in enumerate(sw["rotation_extent_deg"]):
        result = run_trials(
            jax.random.fold_in(k_sweep, i), settings, sw["num_trials"], math.radians(value),
            drift, radio["num_paths"], bar,
        )  # fmt: skip
        sweeps["rotation_extent_deg"][f"{value:g}"] = _summary(result)
    for i, value in enumerate(sw["num_paths"]):
        result = run_trials(
            jax.random.fold_in(k_sweep, 100 + i), settings, sw["num_trials"], extent, drift,
            value, bar,
        )  # fmt: skip
        sweeps["num_paths"][str(value)] = _summary(result)
    for i, value in enumerate(sw["gyro_drift_rad_per_s"]):
        result = run_trials(
            jax.random.fold_in(k_sweep, 200 + i), settings, sw["num_trials"], extent, value,
            radio["num_paths"], bar,
        )  # fmt: skip
        sweeps["gyro_drift_rad_per_s"][f"{value:g}"] = _summary(result)
    for i, value in enumerate(sw["separation_m"]):
        changed = {**settings, "radio": {**radio, "separation_m": value}}
        result = run_trials(
            jax.random.fold_in(k_sweep, 300 + i), changed, sw["num_trials"], extent, drift,
            radio["num_paths"], bar,
        )  # fmt: skip
        sweeps["separation_m"][f"{value:g}"] = _summary(result)
    times["sweeps_s"] = time.perf_counter() - start

    start = time.perf_counter()
    drift_methods = compare_drift_methods(jax.random.fold_in(k_sweep, 400), settings, bar)
    bar.close()
    times["drift_methods_s"] = time.perf_counter() - start

    start = time.perf_counter()
    calibration = calibrate(k_cal, settings)
    times["calibration_s"] = time.perf_counter() - start

    start = time.perf_counter()
    _plot(out, main, sweeps, calibration)
    times["plots_s"] = time.perf_counter() - start

    sar = summary["sar"]
    return {
        "sar_median_aoa_error_deg": sar["median_aoa_error_deg"],
        "baseline_median_aoa_error_deg": summary["baseline"]["median_aoa_error_deg"],
        "median_position_error_m": sar["median_position_error_m"],
        "p90_position_error_m": sar["p90_position_error_m"],
        "median_heading_error_deg": sar["median_heading_error_deg"],
        "main": {
            **summary,
            "cdf": {
                "sar_aoa_error_deg": _cdf_points(np.degrees(main["sar"]["aoa_error"])),
                "baseline_aoa_error_deg": _cdf_points(np.degrees(main["baseline"]["aoa_error"])),
                "sar_position_error_m": _cdf_points(main["sar"]["position_error"]),
                "baseline_position_error_m": _cdf_points(main["baseline"]["position_error"]),
            },
        },
        "sweeps": sweeps,
        "drift_methods": drift_methods,
        "calibration": calibration,
        "sizes": {
            "num_trials": settings["num_trials"],
            "num_access_points": len(settings["access_points"]),
            "num_snapshots": twist["num_snapshots"],
            "sweep_trials": sw["num_trials"],
        },
        "wall_time_s": times,
    }
