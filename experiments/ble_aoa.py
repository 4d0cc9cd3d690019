"""``experiment=ble_aoa``: AoA and self-localization from real Bluetooth 5.1 UCA phases.

The ``ble_uca_aoa`` dataset (:mod:`jaxloc.io.ble_uca`): an 8-antenna circular array at
21 known grid positions, four beacons at the corners of a 12 x 12 m area, 600 packets
per position (ALGORITHMS.md section 5: the angle-spectrum estimator of a circular
aperture, and position + heading by least squares over the wrapped AoA residuals).

Per file and beacon: the sign-extension bug is resolved and the tone rotation removed
(:func:`jaxloc.io.ble_uca.beacon_snapshots`; the tone's 31.25 kHz alias is chosen per
beacon over all files of the split by the manifold fit, unsupervised), one 8-antenna
snapshot per packet (the samples of one antenna averaged over its revisits) and one per
switch rotation (for MUSIC). Spectra: :func:`jaxloc.features.aoa.array_spectrum`
(Bartlett) and :func:`jaxloc.features.aoa.music_spectrum`, math convention in the device
frame (``uca_positions``), converted to the dataset's compass convention.

Split (top-level ``split=dev|eval``): dev files ``mapSmall_x0*, x2*, x4*`` (all settings
here were chosen on them), eval files ``x1*, x3*`` (held out, reported once).

``metrics.json`` (a contract): ``median_aoa_error_deg`` / ``p90_aoa_error_deg`` (per
packet Bartlett peak vs the documented truth, receiver 0-deg axis along map +y),
``music_median_aoa_error_deg`` (per packet MUSIC on the rotation snapshots),
``heading_free_median_aoa_error_deg`` (per packet Bartlett after removing the position's
heading offset estimated, at the true position, from the OTHER three beacons: the
circular mean of their per packet errors), ``median_position_error_m`` (x, y and
heading solved jointly from the four pooled AoAs); extras: ``mean_position_error_m``,
``median_heading_offset_deg``, the tone per beacon, and ``files`` (per file: pooled AoA
errors, heading, pose estimate, error).
"""

from __future__ import annotations

import enum
import math
import os
import time
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
from omegaconf import MISSING, DictConfig

from experiments.common import Outputs, data_root
from experiments.config import Config, ConfigError, ExperimentConfig, register_experiment, rule
from jaxloc.features.aoa import array_spectrum, music_spectrum
from jaxloc.io import ble_uca
from jaxloc.metrics import circular_mean_difference, circular_median
from jaxloc.plotting import plot_bearing_fixes

__all__ = [
    "BleAoaConfig",
    "BleAoaExperiment",
    "analyse_file",
    "ble_aoa_experiment",
    "choose_aliases",
    "settings_from_config",
]

BEACONS = (1, 2, 4, 5)


# ------------------------------------------------------------------ config


class Split(enum.Enum):
    dev = "dev"
    eval = "eval"


class Pooling(enum.Enum):
    spectrum = "spectrum"
    median = "median"


@dataclass
class BleAoaExperiment(ExperimentConfig):
    """``experiment=ble_aoa``: ``dataset`` is the folder under ``data_root``; ``files``
    (``null``: all) names cells of the split (``[x0y1, x2y2]``)."""

    dataset: str = MISSING
    files: list[str] | None = MISSING
    wavelength_m: float = rule(gt=0)
    radius_m: float = rule(gt=0)
    phi0_deg: float = rule(ge=-180, le=180)
    clockwise: bool = MISSING
    drop_edge_slots: int = rule(ge=0, le=8)
    samples: list[int] = rule(ge=0, le=2, min_length=1)
    aliases: list[int] = rule(min_length=1)
    per_packet_frequency: bool = MISSING
    azimuth_step_deg: float = rule(gt=0, le=10)
    pooling: Pooling = MISSING


@dataclass
class BleAoaConfig(Config):
    """The top level of ``experiment=ble_aoa``: ``split`` (``dev`` or ``eval``) as well."""

    split: Split = MISSING
    experiment: BleAoaExperiment = MISSING


def settings_from_config(exp) -> dict:
    """The processing settings of ``experiment.*`` as plain Python values (the schema
    checked them when the config was composed)."""
    samples = tuple(int(s) for s in exp.samples)
    return {
        "wavelength": float(exp.wavelength_m),
        "radius": float(exp.radius_m),
        "phi0": math.radians(exp.phi0_deg),
        "clockwise": bool(exp.clockwise),
        "mask": ble_uca.sample_mask(int(exp.drop_edge_slots), samples),
        "aliases": tuple(int(k) for k in exp.aliases),
        "per_packet_frequency": bool(exp.per_packet_frequency),
        "azimuth_step": math.radians(exp.azimuth_step_deg),
        "pooling": Pooling(exp.pooling).value,
    }


# ------------------------------------------------------------------ spectra

_bartlett_batch = jax.jit(jax.vmap(array_spectrum, in_axes=(0, None, None, None)))
_music_batch = jax.jit(jax.vmap(music_spectrum, in_axes=(0, None, None, None)))
_bartlett_pooled = jax.jit(array_spectrum)
_music_pooled = jax.jit(music_spectrum)


def _grid(step: float) -> np.ndarray:
    count = int(round(2.0 * math.pi / step))
    return np.linspace(-math.pi, math.pi, count, endpoint=False)


def _peak_compass(spectra, azimuths) -> np.ndarray:
    """Compass azimuth (radians) of the maximum of each spectrum ``[..., A]``."""
    return ble_uca.math_to_compass(azimuths[np.argmax(np.asarray(spectra), axis=-1)])


def _snapshot_options(settings: dict, azimuths) -> dict:
    """The keyword arguments of :func:`jaxloc.io.ble_uca.beacon_snapshots` in ``settings``."""
    return {
        "wavelength": settings["wavelength"],
        "mask": settings["mask"],
        "aliases": settings["aliases"],
        "per_packet_frequency": settings["per_packet_frequency"],
        "azimuths": azimuths,
    }


def analyse_file(packets, settings: dict, aliases: dict | None = None) -> dict:
    """Per beacon of one file: per packet Bartlett/MUSIC compass azimuths (device frame),
    the pooled azimuth, the documented truth, the tone. ``aliases`` (``{beacon: k}``)
    fixes the tone alias per beacon; ``None`` chooses it within this file.

    The spectra run once per file on all its packets (and the pooled ones on zero-padded
    ``[N, 8]`` snapshots: a zero snapshot adds nothing to a Bartlett mean or a
    covariance), so ``jit`` compiles once per file size, not once per beacon count."""
    positions = ble_uca.uca_positions(settings["phi0"], settings["radius"], settings["clockwise"])
    positions32 = jnp.asarray(positions, jnp.float32)
    azimuths = _grid(settings["azimuth_step"])
    grid32 = jnp.asarray(azimuths, jnp.float32)
    wavelength = jnp.float32(settings["wavelength"])
    num = packets.codes.shape[0]
    snapshots = np.zeros((num, ble_uca.NUM_ANTENNAS), np.complex64)
    rotations = np.zeros((num, ble_uca.NUM_SLOTS // 8, ble_uca.NUM_ANTENNAS), np.complex64)
    shots = {}
    for beacon in BEACONS:
        select = packets.beacon_ids == beacon
        if not np.any(select):
            continue
        alias = None if aliases is None else aliases[beacon]
        shots[beacon] = ble_uca.beacon_snapshots(
            packets, beacon, positions, alias=alias, **_snapshot_options(settings, azimuths)
        )
        snapshots[select] = shots[beacon]["snapshots"]
        rotations[select] = shots[beacon]["rotation_snapshots"]

    def peaks(spectrum, shots):  # compass azimuths of the spectra's maxima
        return _peak_compass(
            spectrum(jnp.asarray(shots), positions32, wavelength, grid32), azimuths
        )

    bartlett = peaks(_bartlett_batch, snapshots[:, None, :])
    music = peaks(_music_batch, rotations)
    result = {}
    for beacon, shot in shots.items():
        select = packets.beacon_ids == beacon
        if settings["pooling"] == "spectrum":
            pooled = float(peaks(_bartlett_pooled, np.where(select[:, None], snapshots, 0.0)))
            padded = np.where(select[:, None, None], rotations, 0.0).reshape(-1, 8)
            pooled_music = float(peaks(_music_pooled, padded))
        else:
            pooled = circular_median(bartlett[select])
            pooled_music = circular_median(music[select])
        result[beacon] = {
            "bartlett": bartlett[select],
            "music": music[select],
            "pooled": pooled,
            "pooled_music": pooled_music,
            "truth": float(ble_uca.true_azimuths(packets.position, [beacon])[0]),
            "frequency_hz": float(np.median(shot["frequency"])),
            "alias": int(shot["alias"]),
            "scores": shot["scores"],
            "fit": float(np.mean(shot["fit"])),
            "flipped_fraction": shot["flipped_fraction"],
        }
    return result


def choose_aliases(all_packets, settings: dict) -> dict:
    """The tone alias per beacon maximising the manifold fit summed over the files."""
    positions = ble_uca.uca_positions(settings["phi0"], settings["radius"], settings["clockwise"])
    azimuths = _grid(settings["azimuth_step"])
    totals = {b: dict.fromkeys(settings["aliases"], 0.0) for b in BEACONS}
    for packets in all_packets:
        for beacon in BEACONS:
            if not np.any(packets.beacon_ids == beacon):
                continue
            options = _snapshot_options(settings, azimuths)
            shots = ble_uca.beacon_snapshots(packets, beacon, positions, **options)
            for k, score in shots["scores"].items():
                totals[beacon][k] += score
    return {b: max(scores, key=scores.get) for b, scores in totals.items()}


def _heading_from(pooled: dict, truth: dict, beacons) -> float:
    """Heading offset (compass, radians): circular mean of ``truth - pooled`` over ``beacons``."""
    return circular_mean_difference([truth[b] for b in beacons], [pooled[b] for b in beacons])


def _heading_from_packets(found: dict, beacons) -> float:
    """Heading offset (compass, radians): circular mean of ``truth - AoA`` over every
    packet of ``beacons`` (each packet weighs the same; on the dev files this gave
    5.5 deg heading-free median against 6.1 for the mean of the pooled offsets)."""
    offsets = np.concatenate([found[b]["truth"] - found[b]["bartlett"] for b in beacons])
    return circular_mean_difference(offsets, 0.0)


# ------------------------------------------------------------------ experiment


def ble_aoa_experiment(cfg: DictConfig, out: Outputs) -> dict:
    split = Split(cfg.split).value
    settings = settings_from_config(cfg.experiment)
    root = os.path.join(data_root(cfg), str(cfg.experiment.dataset))
    try:
        paths = ble_uca.dev_files(root) if split == "dev" else ble_uca.eval_files(root)
        if not paths:
            raise ValueError(f"no {split} files in {root}")
        chosen = cfg.experiment.get("files")
        if chosen is not None:
            by_cell = {os.path.basename(p).split("_")[-1].split(".")[0]: p for p in paths}
            unknown = [str(c) for c in chosen if str(c) not in by_cell]
            if unknown or not chosen:
                raise ValueError(
                    f"experiment.files must list cells of the {split} split "
                    f"({', '.join(sorted(by_cell))}), got {list(chosen)}"
                )
            paths = [by_cell[str(c)] for c in chosen]
        start = time.perf_counter()
        all_packets = [ble_uca.load_ble_uca(p) for p in paths]
    except ValueError as error:
        raise ConfigError(str(error)) from None
    load_time = time.perf_counter() - start

    start = time.perf_counter()
    aliases = choose_aliases(all_packets, settings)
    errors = {"bartlett": [], "music": [], "heading_free": []}
    files, position_errors, heading_offsets = [], [], []
    tone = {b: [] for b in BEACONS}
    for packets in all_packets:
        found = analyse_file(packets, settings, aliases)
        beacons = sorted(found)
        truth = {b: found[b]["truth"] for b in beacons}
        pooled = {b: found[b]["pooled"] for b in beacons}
        detail = {"file": packets.name, "beacons": {}}
        for b in beacons:
            item = found[b]
            error = lambda angle, item=item: ble_uca.wrap(angle - item["truth"])  # noqa: E731
            others = [o for o in beacons if o != b]
            heading = _heading_from_packets(found, others) if others else 0.0
            errors["bartlett"].append(np.abs(error(item["bartlett"])))
            errors["music"].append(np.abs(error(item["music"])))
            errors["heading_free"].append(np.abs(error(item["bartlett"] + heading)))
            tone[b].append(item["frequency_hz"])
            detail["beacons"][str(b)] = {
                "pooled_error_deg": math.degrees(error(item["pooled"])),
                "pooled_music_error_deg": math.degrees(error(item["pooled_music"])),
                "heading_free_pooled_error_deg": math.degrees(error(item["pooled"] + heading)),
                "median_packet_error_deg": math.degrees(
                    float(np.median(np.abs(error(item["bartlett"]))))
                ),
                "tone_khz": item["frequency_hz"] / 1e3,
                "manifold_fit": item["fit"],
                "flipped_fraction": item["flipped_fraction"],
                "num_packets": int(item["bartlett"].shape[0]),
            }
        heading_all = _heading_from(pooled, truth, beacons)
        heading_offsets.append(heading_all)
        detail["heading_offset_deg"] = math.degrees(heading_all)
        try:
            pose = ble_uca.solve_pose(
                [pooled[b] for b in beacons], ble_uca.beacon_positions(beacons)
            )
        except ValueError:
            detail["pose"] = None  # fewer than 3 beacons: no fix
            position_errors.append(float("nan"))
        else:
            error = math.hypot(pose["x"] - packets.position[0], pose["y"] - packets.position[1])
            position_errors.append(error)
            detail["pose"] = {
                "x": pose["x"],
                "y": pose["y"],
                "heading_deg": math.degrees(pose["heading"]),
                "rms_residual_deg": math.degrees(pose["rms_residual"]),
                "position_error_m": error,
            }
        detail["true_position"] = list(packets.position)
        files.append(detail)
    process_time = time.perf_counter() - start

    deg = {k: np.degrees(np.concatenate(v)) for k, v in errors.items()}
    position_errors = np.asarray(position_errors)
    fixed = np.isfinite(position_errors)
    estimates = [
        (f["pose"]["x"], f["pose"]["y"], math.radians(f["pose"]["heading_deg"]))
        if f["pose"] is not None
        else (math.nan,) * 3
        for f in files
    ]
    plot_bearing_fixes(
        out.path("ble_aoa.png"),
        ble_uca.beacon_positions(list(BEACONS)),
        [f["true_position"] for f in files],
        estimates,
        {
            "Bartlett vs documented truth": deg["bartlett"],
            "MUSIC vs documented truth": deg["music"],
            "Bartlett, heading removed": deg["heading_free"],
        },
        title=f"ble_uca_aoa {split}: position and heading from 4 beacons",
    )

    def statistic(function):
        return float(function(position_errors[fixed])) if fixed.any() else None

    return {
        "split": split,
        "num_files": len(all_packets),
        "num_packets": int(sum(p.codes.shape[0] for p in all_packets)),
        "median_aoa_error_deg": float(np.median(deg["bartlett"])),
        "p90_aoa_error_deg": float(np.percentile(deg["bartlett"], 90)),
        "music_median_aoa_error_deg": float(np.median(deg["music"])),
        "heading_free_median_aoa_error_deg": float(np.median(deg["heading_free"])),
        "heading_free_p90_aoa_error_deg": float(np.percentile(deg["heading_free"], 90)),
        "median_position_error_m": statistic(np.median),
        "mean_position_error_m": statistic(np.mean),
        "max_position_error_m": statistic(np.max),
        "fix_fraction": float(fixed.mean()),
        "median_abs_heading_offset_deg": float(np.median(np.abs(np.degrees(heading_offsets)))),
        "tone_khz": {str(b): float(np.median(v)) / 1e3 for b, v in tone.items() if v},
        "tone_alias": {str(b): int(k) for b, k in aliases.items()},
        "files": files,
        "load_time_s": load_time,
        "process_time_s": process_time,
    }


register_experiment("ble_aoa", BleAoaExperiment, ble_aoa_experiment, root=BleAoaConfig)
