"""Benchmark area ``aoa``: the angle-of-arrival spectra of :mod:`jaxloc.features.aoa`
against the NumPy baselines of :mod:`experiments.bench.baselines`.

:func:`run_aoa_benchmarks` returns a JSON-serialisable dict and :func:`format_aoa_table`
its markdown table. Run alone with ``python -m experiments.bench --only aoa [--quick]``.

Inputs (seeded NumPy arrays, float32 / complex64, built before any timing and passed to
JAX as device arrays): ``B`` access points (APs), an evenly spaced full-circle azimuth
grid of ``A`` points (``[-pi, pi)``, no duplicated endpoint) and the 2.4 GHz wavelength
``lambda = 0.125`` m. Channels follow the convention of :mod:`jaxloc.features.aoa`
(``h(p) = exp(+j (2 pi / lambda) <p, u(alpha)>)``).

* SAR: per AP a source at a random azimuth ``alpha_b``, ``N`` snapshots of an antenna
  arm of radius ``r = 0.1`` m turning once (orientations ``phi_i`` evenly spaced over a
  turn plus Gaussian gyroscope jitter, sigma 0.01 rad), relative channels
  ``h_i = exp(+j k r cos(alpha_b - phi_i)) + 0.3 exp(+j k r cos(alpha'_b - phi_i) + j psi_b)``
  (a weaker reflection) plus complex Gaussian noise (sigma 0.1 per component),
  ``k = 2 pi / lambda``.
* Array: an 8-element uniform circular array (``M = 8``, adjacent elements
  ``lambda / 2`` apart), per AP a source at a random azimuth and ``T`` packets
  ``y_t = exp(j theta_t) a(alpha_b) + n_t`` (random per-packet phase, complex Gaussian
  noise with sigma 0.3 per component).

What is measured (times are medians over repetitions after compilation and warm-up,
``time.perf_counter`` around ``jax.block_until_ready``; each JAX variant is timed
alternately with its NumPy baseline by :func:`experiments.bench.harness.paired_times`, so both
see the same background load, and each ratio comes from its own pairing;
``ratio = NumPy time / JAX time``, so ``> 1`` means JAX is faster; no target is set):

1. ``sar``: the normalised 2-D SAR profile
   ``P(alpha) = |(1/N) sum_i h_i exp(-j k r cos(alpha - phi_i))|^2 / max`` of every AP,
   ``[B, A]``. Throughput: snapshot x azimuth evaluations ``B * N * A`` per second.

   * JAX: :func:`~jaxloc.features.aoa.sar_spectrum` (real arithmetic: ``cos`` / ``sin``
     of the ``[A, N]`` phase, two means) under ``jit(vmap(...))`` over the APs
     (``vmap``); the same per AP under ``jit(lax.map(..., batch_size=C))``
     (``map_chunk``: chunks of ``C`` APs vmapped inside a loop) and under a plain
     ``jit(lax.map(...))`` (``loop``: one AP per iteration).
   * NumPy (``numpy``, the baseline): a Python loop over the APs; per AP the float32
     phase matrix ``k r cos(alpha[:, None] - phi[None, :])`` ``[A, N]``, its ``cos`` and
     ``sin`` (into preallocated buffers) and two BLAS products with the ``[N, 2]``
     matrix ``[Re h, Im h]``, which give ``Re = C Re h + S Im h`` and
     ``Im = C Im h - S Re h``; power ``Re^2 + Im^2``, divided by its maximum.
     NumPy's float32 ``cos`` / ``sin`` are SIMD loops, its complex ``exp`` is not, so
     the loop over real ``cos`` / ``sin`` is the fastest formulation found.
   * NumPy with the complex exponential (``numpy_complex_exp``, a second baseline):
     the same loop with ``E = exp(-1j * phase)`` (complex64, ``[A, N]``) and one
     matrix-vector product ``E @ h`` per AP.

   Checked: the largest absolute difference of the normalised spectra between JAX
   (``vmap``) and each NumPy baseline, and between the JAX variants, must be
   ``< 1e-4``; the fraction of APs whose spectrum peaks within 2 degrees of the true
   azimuth is reported (for all three spectra).
2. ``bartlett``: :func:`~jaxloc.features.aoa.array_spectrum`, which for ``T > M``
   snapshots evaluates the covariance form ``P(alpha) = Re(a^H R a)``,
   ``R = Y^T conj(Y) / T`` ``[M, M]`` (``O(T M^2 + A M^2)``), divided by its maximum,
   under ``jit(vmap(...))`` over the APs (``vmap``) and under ``jit(lax.map(...))``, one
   AP per iteration (``loop``), against NumPy doing the same (``numpy``: batched
   covariances, steering vectors from float32 ``cos`` / ``sin``, one broadcast product).
   Throughput: packet x azimuth pairs ``B * T * A`` per second. Second baseline
   (``numpy_beams``, timed against ``vmap``): the beams ``Y @ conj(S).T`` ``[T, A]`` per AP
   and ``sum(Re^2 + Im^2) / T``, the direct ``O(T A M)`` sum.
   Checked to ``< 1e-4`` (both baselines and the ``loop`` variant against ``vmap``).
3. ``music``: :func:`~jaxloc.features.aoa.music_spectrum` with one source (sample
   covariance, ``eigh``, the ``M - 1`` noise eigenvectors, ``1 / max(||E_n^H a||^2 / M,
   1e-20)``, divided by its maximum) under ``jit(vmap(...))`` over the APs, against
   NumPy doing the same on the stacked ``[B, M, M]`` covariances (one
   ``np.linalg.eigh`` call, complex64, ascending eigenvalues) and one broadcast matrix
   product for the projections. Throughput: spectra (APs) per second. Checked to
   ``< 1e-4``.

XLA uses its default CPU thread pool; NumPy's BLAS products use OpenBLAS' default
threads; its element-wise code runs in one thread.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from experiments.bench.baselines import (
    np_bartlett_beams,
    np_bartlett_covariance,
    np_music,
    np_sar,
    np_sar_complex_exp,
)
from experiments.bench.harness import compile_jit, markdown_table, paired_times, register
from experiments.bench.harness import say as stderr_say
from jaxloc.features.aoa import array_spectrum, music_spectrum, sar_spectrum

__all__ = [
    "FULL",
    "QUICK",
    "AoaSizes",
    "format_aoa_table",
    "run_aoa_benchmarks",
]

WAVELENGTH = 0.125  # metres, 2.4 GHz (jaxloc.sim.rf.WAVELENGTH_2_4GHZ)
SAR_RADIUS = 0.1  # metres: the antenna arm / separation of the rotating device
TOLERANCE = 1e-4  # max |difference| of the max-normalised spectra
RECOVERY_DEGREES = 2.0  # a peak within this angle of the true azimuth counts as recovered


@dataclasses.dataclass(frozen=True)
class AoaSizes:
    access_points: int = 16  # B
    snapshots: int = 512  # N, SAR snapshots per AP
    azimuths: int = 720  # A
    antennas: int = 8  # M, uniform circular array
    packets: int = 1000  # T, array snapshots per AP
    music_sources: int = 1
    chunk: int = 4  # C, APs per lax.map step of the chunked SAR variant
    repetitions: int = 7
    warmup: int = 1


FULL = AoaSizes()
QUICK = AoaSizes(access_points=4, snapshots=128, azimuths=180, packets=100, chunk=2, repetitions=3)


# --------------------------------------------------------------------------- inputs


def azimuth_grid(sizes: AoaSizes) -> np.ndarray:
    return np.linspace(-np.pi, np.pi, sizes.azimuths, endpoint=False).astype(np.float32)


def uca_positions(num: int, wavelength: float = WAVELENGTH) -> np.ndarray:
    """``[M, 2]`` positions of a uniform circular array, adjacent elements ``lambda / 2`` apart."""
    radius = wavelength / (4.0 * math.sin(math.pi / num))
    angles = 2.0 * math.pi * np.arange(num) / num
    return (radius * np.stack([np.cos(angles), np.sin(angles)], axis=1)).astype(np.float32)


def _complex_noise(rng, shape, sigma: float) -> np.ndarray:
    return sigma * (rng.standard_normal(shape) + 1j * rng.standard_normal(shape))


def sar_inputs(sizes: AoaSizes, seed: int = 0):
    """``(channels [B, N] complex64, orientations [B, N] float32, true azimuths [B])``."""
    rng = np.random.default_rng(seed)
    b, n = sizes.access_points, sizes.snapshots
    kr = 2.0 * math.pi * SAR_RADIUS / WAVELENGTH
    truth = rng.uniform(-math.pi, math.pi, b)
    reflection = truth + rng.uniform(0.8, math.pi, b) * rng.choice([-1.0, 1.0], b)
    turn = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    orientations = turn[None, :] + 0.01 * rng.standard_normal((b, n))
    direct = np.exp(1j * kr * np.cos(truth[:, None] - orientations))
    offset = rng.uniform(0.0, 2.0 * math.pi, (b, 1))
    echo = 0.3 * np.exp(1j * (kr * np.cos(reflection[:, None] - orientations) + offset))
    channels = direct + echo + _complex_noise(rng, (b, n), 0.1)
    return channels.astype(np.complex64), orientations.astype(np.float32), truth


def array_inputs(sizes: AoaSizes, seed: int = 1):
    """``(snapshots [B, T, M] complex64, positions [M, 2] float32, true azimuths [B])``."""
    rng = np.random.default_rng(seed)
    b, t, m = sizes.access_points, sizes.packets, sizes.antennas
    positions = uca_positions(m)
    truth = rng.uniform(-math.pi, math.pi, b)
    along = (
        np.cos(truth)[:, None] * positions[None, :, 0]
        + np.sin(truth)[:, None] * positions[None, :, 1]
    )
    steering = np.exp(1j * (2.0 * math.pi / WAVELENGTH) * along)  # [B, M]
    packet_phase = np.exp(1j * rng.uniform(0.0, 2.0 * math.pi, (b, t, 1)))
    snapshots = packet_phase * steering[:, None, :] + _complex_noise(rng, (b, t, m), 0.3)
    return snapshots.astype(np.complex64), positions, truth


# --------------------------------------------------------------------------- JAX sides


def jax_sar_fn():
    """``jit(vmap(sar_spectrum))`` over APs: ``(channels [B, N], orientations [B, N],
    azimuths [A]) -> [B, A]``."""

    def one(channels, orientations, azimuths):
        return sar_spectrum(channels, orientations, SAR_RADIUS, WAVELENGTH, azimuths)

    return jax.jit(jax.vmap(one, in_axes=(0, 0, None)))


def jax_sar_map_fn(batch_size: int | None):
    """The same per AP under ``lax.map``: chunks of ``batch_size`` APs (vmapped inside a
    chunk), or one AP per iteration with ``batch_size=None``."""

    def run(channels, orientations, azimuths):
        def one(pair):
            return sar_spectrum(pair[0], pair[1], SAR_RADIUS, WAVELENGTH, azimuths)

        return jax.lax.map(one, (channels, orientations), batch_size=batch_size)

    return jax.jit(run)


def jax_bartlett_fn():
    """``jit(vmap(array_spectrum))``: ``(snapshots [B, T, M], positions [M, 2], azimuths
    [A]) -> [B, A]``."""

    def one(snapshots, positions, azimuths):
        return array_spectrum(snapshots, positions, WAVELENGTH, azimuths)

    return jax.jit(jax.vmap(one, in_axes=(0, None, None)))


def jax_bartlett_loop_fn():
    """The same per AP under ``jit(lax.map(...))``, one AP per iteration."""

    def run(snapshots, positions, azimuths):
        def one(y):
            return array_spectrum(y, positions, WAVELENGTH, azimuths)

        return jax.lax.map(one, snapshots)

    return jax.jit(run)


def jax_music_fn(num_sources: int):
    """``jit(vmap(music_spectrum))`` with ``num_sources`` fixed."""

    def one(snapshots, positions, azimuths):
        return music_spectrum(snapshots, positions, WAVELENGTH, azimuths, num_sources)

    return jax.jit(jax.vmap(one, in_axes=(0, None, None)))


# --------------------------------------------------------------------------- runs


def _max_difference(a, b) -> float:
    return float(np.max(np.abs(np.asarray(a, np.float64) - np.asarray(b, np.float64))))


def _recovered_fraction(spectra: np.ndarray, azimuths: np.ndarray, truth: np.ndarray) -> float:
    peak = azimuths[np.argmax(spectra, axis=1)]
    error = np.abs(np.angle(np.exp(1j * (peak - truth))))
    return float(np.mean(error <= math.radians(RECOVERY_DEGREES)))


def _timed(jax_call, numpy_call, work: float, sizes: AoaSizes, compile_s=None) -> dict:
    jax_s, jax_times, np_s, np_times = paired_times(
        jax_call, numpy_call, sizes.repetitions, sizes.warmup
    )
    entry = {
        "jax_median_s": jax_s,
        "numpy_median_s": np_s,
        "jax_throughput": work / jax_s,
        "numpy_throughput": work / np_s,
        "ratio_numpy_over_jax": np_s / jax_s,
        "jax_times_s": jax_times,
        "numpy_times_s": np_times,
    }
    if compile_s is not None:
        entry["compile_s"] = compile_s
    return entry


def bench_sar(sizes: AoaSizes, say) -> dict:
    channels, orientations, truth = sar_inputs(sizes)
    azimuths = azimuth_grid(sizes)
    args = (jnp.asarray(channels), jnp.asarray(orientations), jnp.asarray(azimuths))
    work = float(sizes.access_points * sizes.snapshots * sizes.azimuths)
    variants = {
        "vmap": jax_sar_fn(),
        f"map_chunk{sizes.chunk}": jax_sar_map_fn(sizes.chunk),
        "loop": jax_sar_map_fn(None),
    }
    baseline = lambda: np_sar(channels, orientations, SAR_RADIUS, WAVELENGTH, azimuths)
    timings, spectra, compiled = {}, {}, {}
    for name, fn in variants.items():
        compiled[name], compile_s = compile_jit(fn, *args)
        call = lambda c=compiled[name]: c(*args)
        timings[name] = _timed(call, baseline, work, sizes, compile_s)
        spectra[name] = np.asarray(call())
    exp_timing = _timed(
        lambda: compiled["vmap"](*args),
        lambda: np_sar_complex_exp(channels, orientations, SAR_RADIUS, WAVELENGTH, azimuths),
        work,
        sizes,
    )
    reference = spectra["vmap"]
    differences = {
        "numpy": _max_difference(reference, baseline()),
        "numpy_complex_exp": _max_difference(
            reference, np_sar_complex_exp(channels, orientations, SAR_RADIUS, WAVELENGTH, azimuths)
        ),
        **{f"jax_{name}": _max_difference(reference, s) for name, s in spectra.items()},
    }
    differences.pop("jax_vmap")
    result = _variants_result(
        timings, {"numpy_complex_exp": exp_timing}, differences, reference, azimuths, truth,
        work, "snapshot x azimuth evaluations / s",
    )  # fmt: skip
    best = result["best_jax_variant"]
    v = timings["vmap"]
    say(
        f"  sar B={sizes.access_points} N={sizes.snapshots} A={sizes.azimuths}: jax vmap "
        f"{v['jax_throughput']:.3g}/s, numpy {v['numpy_throughput']:.3g}/s, ratio "
        f"{v['ratio_numpy_over_jax']:.2f}x; best jax variant {best}; agree {result['agree']} "
        f"(max |diff| {max(differences.values()):.1e})"
    )
    return result


def _variants_result(timings, extra, differences, reference, azimuths, truth, work, unit):
    """The report of a benchmark with several JAX variants (``timings``): the fastest, its
    ratio, the differences against the ``vmap`` variant and whether all agree."""
    best = min(timings, key=lambda name: timings[name]["jax_median_s"])
    return {
        "work_per_call": work,
        "unit": unit,
        "jax": timings,
        **extra,
        "best_jax_variant": best,
        "ratio_numpy_over_best_jax": timings[best]["ratio_numpy_over_jax"],
        "max_abs_difference_vs_jax_vmap": differences,
        "tolerance": TOLERANCE,
        "agree": bool(all(d < TOLERANCE for d in differences.values())),
        "true_azimuth_recovered_fraction": _recovered_fraction(reference, azimuths, truth),
    }


def bench_bartlett(sizes: AoaSizes, say) -> dict:
    snapshots, positions, truth = array_inputs(sizes)
    azimuths = azimuth_grid(sizes)
    args = (jnp.asarray(snapshots), jnp.asarray(positions), jnp.asarray(azimuths))
    work = float(sizes.access_points * sizes.packets * sizes.azimuths)
    baseline = lambda: np_bartlett_covariance(snapshots, positions, WAVELENGTH, azimuths)
    timings, spectra, compiled = {}, {}, {}
    for name, fn in {"vmap": jax_bartlett_fn(), "loop": jax_bartlett_loop_fn()}.items():
        compiled[name], compile_s = compile_jit(fn, *args)
        call = lambda c=compiled[name]: c(*args)
        timings[name] = _timed(call, baseline, work, sizes, compile_s)
        spectra[name] = np.asarray(call())
    beams_timing = _timed(
        lambda: compiled["vmap"](*args),
        lambda: np_bartlett_beams(snapshots, positions, WAVELENGTH, azimuths),
        work,
        sizes,
    )
    reference = spectra["vmap"]
    differences = {
        "numpy": _max_difference(reference, baseline()),
        "numpy_beams": _max_difference(
            reference, np_bartlett_beams(snapshots, positions, WAVELENGTH, azimuths)
        ),
        "jax_loop": _max_difference(reference, spectra["loop"]),
    }
    result = _variants_result(
        timings, {"numpy_beams": beams_timing}, differences, reference, azimuths, truth, work,
        "packet x azimuth / s",
    )  # fmt: skip
    best = result["best_jax_variant"]
    v = timings["vmap"]
    say(
        f"  bartlett B={sizes.access_points} T={sizes.packets} M={sizes.antennas} "
        f"A={sizes.azimuths}: jax vmap {v['jax_throughput']:.3g}/s, numpy "
        f"{v['numpy_throughput']:.3g}/s, ratio {v['ratio_numpy_over_jax']:.2f}x; best jax "
        f"variant {best}; agree {result['agree']} (max |diff| {max(differences.values()):.1e})"
    )
    return result


def bench_music(sizes: AoaSizes, say) -> dict:
    snapshots, positions, truth = array_inputs(sizes)
    azimuths = azimuth_grid(sizes)
    args = (jnp.asarray(snapshots), jnp.asarray(positions), jnp.asarray(azimuths))
    k = sizes.music_sources
    compiled, compile_s = compile_jit(jax_music_fn(k), *args)
    timing = _timed(
        lambda: compiled(*args),
        lambda: np_music(snapshots, positions, WAVELENGTH, azimuths, k),
        float(sizes.access_points),
        sizes,
        compile_s,
    )
    got = np.asarray(compiled(*args))
    difference = _max_difference(got, np_music(snapshots, positions, WAVELENGTH, azimuths, k))
    result = {
        "work_per_call": float(sizes.access_points),
        "unit": "spectra / s",
        **timing,
        "max_abs_difference": {"numpy": difference},
        "tolerance": TOLERANCE,
        "agree": bool(difference < TOLERANCE),
        "true_azimuth_recovered_fraction": _recovered_fraction(got, azimuths, truth),
    }
    say(
        f"  music B={sizes.access_points} T={sizes.packets} M={sizes.antennas} "
        f"A={sizes.azimuths} K={k}: jax {timing['jax_throughput']:.3g} spectra/s, numpy "
        f"{timing['numpy_throughput']:.3g} spectra/s, ratio "
        f"{timing['ratio_numpy_over_jax']:.2f}x; agree {result['agree']} "
        f"(max |diff| {difference:.1e})"
    )
    return result


def run_aoa_benchmarks(quick: bool, say: Callable[[str], None] = stderr_say) -> dict:
    """Run the SAR, Bartlett and MUSIC benchmarks; returns a JSON-serialisable dict.

    ``quick``: small sizes (:data:`QUICK`, a few seconds). Progress goes to ``say``;
    :func:`format_aoa_table` gives the markdown table.
    """
    sizes = QUICK if quick else FULL
    start = time.perf_counter()
    load_before = list(os.getloadavg())
    sar = bench_sar(sizes, say)
    bartlett = bench_bartlett(sizes, say)
    music = bench_music(sizes, say)
    results = {
        "mode": "quick" if quick else "full",
        "sizes": dataclasses.asdict(sizes),
        "constants": {
            "wavelength_m": WAVELENGTH,
            "sar_radius_m": SAR_RADIUS,
            "uca_radius_m": float(np.linalg.norm(uca_positions(sizes.antennas)[0])),
            "tolerance": TOLERANCE,
            "recovery_degrees": RECOVERY_DEGREES,
        },
        "sar": sar,
        "bartlett": bartlett,
        "music": music,
        "agree": {"sar": sar["agree"], "bartlett": bartlett["agree"], "music": music["agree"]},
        "jax": {"version": jax.__version__, "devices": [str(d) for d in jax.devices()]},
        "numpy_version": np.__version__,
        "cpu_count": os.cpu_count(),
        "wall_time_s": time.perf_counter() - start,
        "load_average_1_5_15min_at_start": load_before,
        "load_average_1_5_15min_at_end": list(os.getloadavg()),
        "dtype": "float32 / complex64",
    }
    return results


def format_aoa_table(results: dict) -> str:
    """Markdown table of :func:`run_aoa_benchmarks`' results."""
    s = results["sizes"]
    b, a = s["access_points"], s["azimuths"]
    sar_size = f"B={b}, N={s['snapshots']}, A={a}"
    array_size = f"B={b}, T={s['packets']}, M={s['antennas']}, A={a}"
    rows = []

    def row(name, size, unit, entry):
        rows.append(
            [
                name,
                size,
                unit,
                f"{entry['jax_throughput']:.3g}",
                f"{entry['numpy_throughput']:.3g}",
                f"{entry['ratio_numpy_over_jax']:.2f}x",
            ]
        )

    sar = results["sar"]
    unit = "snapshot x azimuth / s"
    for name, entry in sar["jax"].items():
        row(f"SAR, jax {name} vs numpy cos/sin loop", sar_size, unit, entry)
    row("SAR, jax vmap vs numpy complex64 exp", sar_size, unit, sar["numpy_complex_exp"])
    bartlett = results["bartlett"]
    for name, entry in bartlett["jax"].items():
        row(
            f"Bartlett, jax {name} vs numpy covariance form",
            array_size,
            "packet x azimuth / s",
            entry,
        )
    row(
        "Bartlett, jax vmap vs numpy beams (direct sum)",
        array_size,
        "packet x azimuth / s",
        bartlett["numpy_beams"],
    )
    row("MUSIC (K=1), jax vmap vs numpy eigh", array_size, "spectra / s", results["music"])
    header = ["benchmark", "size", "unit", "JAX", "NumPy", "NumPy time / JAX time"]
    lines = [markdown_table(header, rows, "lllrrr")]

    def worst(entry, key="max_abs_difference"):
        return max(entry[key].values())

    music = results["music"]
    constants = results["constants"]
    lines += [
        "",
        f"Checks (max |difference| of normalised spectra, tolerance {constants['tolerance']:g}): "
        f"SAR {worst(sar, 'max_abs_difference_vs_jax_vmap'):.1e} (agree {sar['agree']}), "
        f"Bartlett {worst(bartlett, 'max_abs_difference_vs_jax_vmap'):.1e} "
        f"(agree {bartlett['agree']}), "
        f"MUSIC {worst(music):.1e} (agree {music['agree']}). "
        f"Best JAX SAR variant: {sar['best_jax_variant']} "
        f"({sar['ratio_numpy_over_best_jax']:.2f}x), Bartlett: {bartlett['best_jax_variant']} "
        f"({bartlett['ratio_numpy_over_best_jax']:.2f}x). Peak within "
        f"{constants['recovery_degrees']:g} degrees of the true azimuth: SAR "
        f"{sar['true_azimuth_recovered_fraction']:.2f}, Bartlett "
        f"{bartlett['true_azimuth_recovered_fraction']:.2f}, MUSIC "
        f"{music['true_azimuth_recovered_fraction']:.2f} of APs. "
        f"{results['cpu_count']} CPUs, 1-min load average "
        f"{results['load_average_1_5_15min_at_start'][0]:.1f} at start.",
    ]
    return "\n".join(lines)


# --------------------------------------------------------------------------- area


def run(quick: bool, options, say) -> dict:
    """The ``aoa`` area: its entry of the JSON report (``aoa``)."""
    del options
    return {"aoa": run_aoa_benchmarks(quick, say=say)}


def tables(entries: dict) -> str:
    """The markdown table of :func:`run`'s entries."""
    return format_aoa_table(entries["aoa"])


register("aoa", "Angle-of-arrival spectra (`aoa`)", run, tables)
