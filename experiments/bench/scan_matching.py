"""Benchmark area ``scan_matching``: correlative scan matching on the intel map and log,
against a NumPy brute force and against small_gicp.

Run alone with ``python -m experiments.bench --only scan_matching [--quick]``.

What is measured:

* **Candidates.** One intel scan (its 180 beams) against the map's score grid
  (:func:`jaxloc.solvers.map_score_grid` of the default likelihood field), from a prior
  12 cm, 8 cm and 2.9 deg off the corrected pose, over a +-0.5 m, +-10 deg window at the
  grid's 5 cm and 1 deg: ``21 x 21 x 21`` candidates. JAX:
  :meth:`~jaxloc.solvers.CorrelativeScanMatcher.score_volume` under ``jit`` (the score grid
  is an argument: a closed-over grid is constant-folded, slowly); baseline
  (:func:`~experiments.bench.baselines.np_scan_score_volume`): the end points rotated per
  heading and floored to cells, then every translation at once, one ``[21, 21]`` patch
  per end point and heading gathered from a ``sliding_window_view`` of the padded grid
  and summed over the beams (the same formulation as jaxloc's); and a second baseline
  that gathers the ``[21, 180, 21, 21]`` cells one by one (``gather="cells"``). All give
  the ``[21, 21, 21]`` volume; they are checked to agree and to share the argmax. Also
  timed: the whole exhaustive match (:meth:`~jaxloc.solvers.CorrelativeScanMatcher.match`,
  covariance included; alternately with the baseline again) and the multi-resolution
  match (:meth:`~jaxloc.solvers.CorrelativeScanMatcher.match_multi_resolution`, pyramid
  factor 4, 16 coarse candidates refined) per scan.
* **A peer on the same pairs.** The first ``P`` consecutive scan pairs of the log.
  jaxloc: :meth:`jaxloc.solvers.LaserOdometry.match_log` (scan-to-scan, one jitted
  ``lax.scan`` over the log, the search around the wheel increment of ``motion.laser`` in
  ``configs/config.yaml``, beams up to its ``reach``). small_gicp:
  ``small_gicp.align(..., registration_type="GICP")`` of each pair, the two scans' end
  points (the same beams) as ``z = 0`` point clouds, the wheel increment as the initial
  guess, one thread, 5 cm downsampling and a 0.3 m correspondence distance (``GICP``;
  tighter than small_gicp's default of 1 m); its
  preprocessing (downsampling, covariances, k-d tree) is timed with it, as
  jaxloc's local grid is. Reported: the relative pose error of both (and of the wheel
  odometry) against the corrected poses, :func:`jaxloc.solvers.relative_pose_errors`,
  and the time per pair, the two timed alternately. Without small_gicp installed its row
  says so.
* **A global window.** The same scan from a prior 2.43 m, 1.68 m and 55.3 deg off, over
  +-3.5 m, +-80 deg (the jumps of a log without odometry): ``161 x 141 x 141`` candidates,
  exhaustive against multi-resolution (pyramid factor 8): times, whether they find the
  same pose, and both poses' distance from the corrected pose.

Times are medians over repetitions after compilation and warm-up. Targets: exhaustive
at least 20x the NumPy brute force, multi-resolution under 5 ms per scan.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable

import jax.numpy as jnp
import numpy as np

from experiments.bench.baselines import np_scan_score_volume
from experiments.bench.harness import (
    compile_jit,
    format_seconds,
    markdown_table,
    median_time,
    paired_times,
    register,
)
from experiments.bench.harness import say as stderr_say
from experiments.bench.intel import cached_inputs
from jaxloc import solvers
from jaxloc.sensors import LikelihoodFieldModel

try:
    import small_gicp
except ImportError:  # the peer row reports it missing
    small_gicp = None

__all__ = [
    "FULL",
    "QUICK",
    "ScanMatchingSizes",
    "format_scan_matching_tables",
    "gicp_increments",
    "run_scan_matching_benchmarks",
]

_DEG = math.pi / 180.0


@dataclasses.dataclass(frozen=True)
class ScanMatchingSizes:
    """Sizes: the scan of the candidate benchmarks, the scan pairs of the peer benchmark
    (at most the log's), repetitions and warm-up runs (``peer_repetitions`` and
    ``global_repetitions`` for the slow rows), and the global window's half-widths
    ``(x, y, theta)`` (metres, metres, radians)."""

    scan_index: int = 300
    pairs: int = 1000
    repetitions: int = 7
    warmup: int = 1
    peer_repetitions: int = 3
    global_repetitions: int = 3
    global_window: tuple = (3.5, 3.5, 80.0 * _DEG)


FULL = ScanMatchingSizes()
QUICK = ScanMatchingSizes(pairs=50, repetitions=5, peer_repetitions=2, global_repetitions=1)

LOCAL_WINDOW = (0.5, 0.5, 10.0 * _DEG)
LOCAL_OFFSET = (0.12, -0.08, 0.05)
GLOBAL_OFFSET = (2.43, -1.68, 55.3 * _DEG)  # off the candidate lattice, as a real jump
MAX_RANGE = 30.0


def laser_odometry() -> solvers.LaserOdometry:
    """The :class:`~jaxloc.solvers.LaserOdometry` of ``motion.laser`` in ``configs/``."""
    import experiments.scan_matching  # noqa: F401  (registers the experiment's schema)
    from experiments.carmen_motion import build_laser_odometry
    from experiments.config import compose_config

    return build_laser_odometry(compose_config(["experiment=scan_matching"]))


GICP = dict(downsampling_resolution=0.05, max_correspondence_distance=0.3, max_iterations=30)


def _pose_error(pose, truth) -> tuple[float, float]:
    """Translation (m) and absolute rotation (deg) of ``pose`` from ``truth``."""
    error = np.asarray(pose, np.float64) - np.asarray(truth, np.float64)
    rotation = abs(math.remainder(float(error[2]), 2.0 * math.pi))
    return float(math.hypot(error[0], error[1])), math.degrees(rotation)


def _end_points(ranges: np.ndarray, beam_angles: np.ndarray, reach: float) -> np.ndarray:
    """``[V, 3]`` float64 end points ``(x, y, 0)`` of the beams with ``0 < r < reach``."""
    valid = np.isfinite(ranges) & (ranges > 0.0) & (ranges < reach)
    r, a = ranges[valid].astype(np.float64), beam_angles[valid].astype(np.float64)
    return np.stack([r * np.cos(a), r * np.sin(a), np.zeros_like(r)], -1)


def gicp_increments(ranges, beam_angles, wheel, reach: float = 15.0) -> np.ndarray:
    """``[S, 3]`` increments of scan ``k`` in the frame of scan ``k - 1`` by small_gicp's
    GICP of each consecutive pair (``z = 0`` clouds; the wheel increment ``wheel[k]`` as
    the initial guess; row 0 zero), as :attr:`jaxloc.solvers.LaserIncrements.increments`."""
    ranges, beam_angles = np.asarray(ranges), np.asarray(beam_angles)
    wheel = np.asarray(wheel, np.float64)
    clouds = [_end_points(scan, beam_angles, reach) for scan in ranges]
    increments = np.zeros((len(clouds), 3))
    for k in range(1, len(clouds)):
        x, y, theta = wheel[k]
        guess = np.eye(4)
        guess[:2, :2] = [[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]]
        guess[:2, 3] = (x, y)
        result = small_gicp.align(
            clouds[k - 1], clouds[k], guess, registration_type="GICP", num_threads=1, **GICP
        )
        found = result.T_target_source
        increments[k] = (found[0, 3], found[1, 3], math.atan2(found[1, 0], found[0, 0]))
    return increments


def _rpe(increments, poses) -> dict:
    errors = np.asarray(solvers.relative_pose_errors(jnp.asarray(increments), jnp.asarray(poses)))
    return {
        "rpe_translation_median_cm": 100.0 * float(np.median(errors[:, 0])),
        "rpe_rotation_median_deg": math.degrees(float(np.median(errors[:, 1]))),
        "rpe_translation_p95_cm": 100.0 * float(np.percentile(errors[:, 0], 95)),
        "rpe_rotation_p95_deg": math.degrees(float(np.percentile(errors[:, 1], 95))),
    }


def candidate_benchmarks(grid, log, sizes: ScanMatchingSizes, say) -> tuple[dict, dict]:
    """``(candidates, global_window)`` entries: the local window against NumPy, and the
    global window exhaustive against multi-resolution."""
    score_grid = solvers.map_score_grid(grid, LikelihoodFieldModel.create(max_range=MAX_RANGE))
    k = sizes.scan_index
    ranges = jnp.asarray(log.ranges[k], jnp.float32)
    beam_angles = jnp.asarray(log.beam_angles, jnp.float32)
    truth = np.asarray(log.poses[k], np.float64)
    num_beams = int(np.sum(np.isfinite(log.ranges[k]) & (log.ranges[k] > 0.0)))

    matcher = solvers.CorrelativeScanMatcher.create(window=LOCAL_WINDOW, max_range=MAX_RANGE)
    prior = jnp.asarray(truth + np.asarray(LOCAL_OFFSET), jnp.float32)
    args = (score_grid, ranges, beam_angles, prior)
    volume, volume_compile_s = compile_jit(lambda *a: matcher.score_volume(*a), *args)
    headings, shift_x, shift_y = (
        np.asarray(axis) for axis in matcher.candidate_offsets(score_grid)
    )
    np_args = (
        np.asarray(score_grid.cells),
        np.asarray(score_grid.origin),
        float(score_grid.outside),
        score_grid.resolution,
        np.asarray(ranges),
        np.asarray(beam_angles),
        np.asarray(prior),
        headings,
        shift_x,
        shift_y,
        MAX_RANGE,
    )
    jax_s, jax_times, np_s, np_times = paired_times(
        lambda: volume(*args),
        lambda: np_scan_score_volume(*np_args),
        sizes.repetitions,
        sizes.warmup,
    )
    cells_s, _, np_cells_s, np_cells_times = paired_times(
        lambda: volume(*args),
        lambda: np_scan_score_volume(*np_args, gather="cells"),
        sizes.repetitions,
        sizes.warmup,
    )
    jax_volume, np_volume = np.asarray(volume(*args)), np_scan_score_volume(*np_args)
    np_cells_volume = np_scan_score_volume(*np_args, gather="cells")
    exhaustive, match_compile_s = compile_jit(lambda *a: matcher.match(*a), *args)
    match_s, match_times, np_match_s, _ = paired_times(
        lambda: exhaustive(*args),
        lambda: np_scan_score_volume(*np_args),
        sizes.repetitions,
        sizes.warmup,
    )
    pyramid = solvers.score_pyramid(score_grid, 4)
    fast_args = (pyramid,) + args[1:]
    fast, fast_compile_s = compile_jit(lambda *a: matcher.match_multi_resolution(*a), *fast_args)
    fast_s, fast_times = median_time(lambda: fast(*fast_args), sizes.repetitions, sizes.warmup)
    best, best_fast = exhaustive(*args), fast(*fast_args)
    candidates = {
        "scan_index": k,
        "beams": num_beams,
        "candidates": list(jax_volume.shape),
        "jax_volume_ms": 1e3 * jax_s,
        "numpy_volume_ms": 1e3 * np_s,
        "ratio_numpy_over_jax": np_s / jax_s,
        "jax_volume_ms_beside_cells": 1e3 * cells_s,
        "numpy_cells_volume_ms": 1e3 * np_cells_s,
        "ratio_numpy_cells_over_jax": np_cells_s / cells_s,
        "jax_match_ms": 1e3 * match_s,
        "numpy_volume_ms_beside_match": 1e3 * np_match_s,
        "ratio_numpy_over_jax_match": np_match_s / match_s,
        "multi_resolution_ms": 1e3 * fast_s,
        "volumes_max_abs_difference": float(
            max(
                np.max(np.abs(jax_volume - np_volume)), np.max(np.abs(jax_volume - np_cells_volume))
            )
        ),
        "same_argmax": bool(
            np.argmax(jax_volume) == np.argmax(np_volume) == np.argmax(np_cells_volume)
        ),
        "multi_resolution_same_pose": bool(np.array_equal(best.pose, best_fast.pose)),
        "multi_resolution_optimal": bool(best_fast.optimal),
        "match_error_m_deg": list(_pose_error(best.pose, truth)),
        "compile_s": {
            "volume": volume_compile_s,
            "match": match_compile_s,
            "multi_resolution": fast_compile_s,
        },
        "jax_volume_times_s": jax_times,
        "numpy_volume_times_s": np_times,
        "numpy_cells_volume_times_s": np_cells_times,
        "jax_match_times_s": match_times,
        "multi_resolution_times_s": fast_times,
    }
    say(
        f"  candidates {'x'.join(map(str, jax_volume.shape))}, {num_beams} beams: jax volume "
        f"{1e3 * jax_s:.2f} ms, numpy patches {1e3 * np_s:.2f} ms ({np_s / jax_s:.1f}x), "
        f"numpy cells {1e3 * np_cells_s:.2f} ms ({np_cells_s / cells_s:.1f}x), match "
        f"{1e3 * match_s:.2f} ms, multi-resolution {1e3 * fast_s:.2f} ms, same argmax "
        f"{candidates['same_argmax']}"
    )

    wide = solvers.CorrelativeScanMatcher.create(window=sizes.global_window, max_range=MAX_RANGE)
    prior = jnp.asarray(truth + np.asarray(GLOBAL_OFFSET), jnp.float32)
    args = (score_grid, ranges, beam_angles, prior)
    wide_pyramid = solvers.score_pyramid(score_grid, 8)
    fast_args = (wide_pyramid,) + args[1:]
    exhaustive, match_compile_s = compile_jit(lambda *a: wide.match(*a), *args)
    fast, fast_compile_s = compile_jit(lambda *a: wide.match_multi_resolution(*a), *fast_args)
    repetitions = sizes.global_repetitions
    match_s, match_times, fast_s, fast_times = paired_times(
        lambda: exhaustive(*args), lambda: fast(*fast_args), repetitions, 1
    )
    best, best_fast = exhaustive(*args), fast(*fast_args)
    shape = [len(axis) for axis in wide.candidate_offsets(score_grid)]
    global_window = {
        "candidates": shape,
        "exhaustive_ms": 1e3 * match_s,
        "multi_resolution_ms": 1e3 * fast_s,
        "ratio_exhaustive_over_multi_resolution": match_s / fast_s,
        "same_pose": bool(np.array_equal(best.pose, best_fast.pose)),
        "multi_resolution_optimal": bool(best_fast.optimal),
        "exhaustive_error_m_deg": list(_pose_error(best.pose, truth)),
        "multi_resolution_error_m_deg": list(_pose_error(best_fast.pose, truth)),
        "compile_s": {"match": match_compile_s, "multi_resolution": fast_compile_s},
        "exhaustive_times_s": match_times,
        "multi_resolution_times_s": fast_times,
    }
    say(
        f"  global window {'x'.join(map(str, shape))}: exhaustive {1e3 * match_s:.1f} ms, "
        f"multi-resolution {1e3 * fast_s:.1f} ms, same pose {global_window['same_pose']}, "
        f"errors {global_window['exhaustive_error_m_deg']}"
    )
    return candidates, global_window


def peer_benchmark(log, sizes: ScanMatchingSizes, say) -> dict:
    """The ``peer`` entry: laser odometry and small_gicp on the first scan pairs."""
    pairs = min(sizes.pairs, log.num_scans - 1)
    ranges = np.asarray(log.ranges[: pairs + 1], np.float32)
    beam_angles = np.asarray(log.beam_angles, np.float32)
    wheel = np.asarray(log.odometry_increments[: pairs + 1], np.float32)
    missing = np.asarray(log.odometry_missing[: pairs + 1], bool)
    poses = np.asarray(log.poses[: pairs + 1])
    odometry = laser_odometry()
    args = (odometry, jnp.asarray(ranges), jnp.asarray(beam_angles), wheel, missing)
    compiled, compile_s = compile_jit(lambda o, r, a, w, m: o.match_log(r, a, w, m), *args)
    out = {}

    def gicp():
        out["gicp"] = gicp_increments(ranges, beam_angles, wheel, odometry.matcher.max_range)

    if small_gicp is None:
        jax_s, jax_times = median_time(lambda: compiled(*args), sizes.peer_repetitions, 1)
        gicp_s = gicp_times = None
    else:
        jax_s, jax_times, gicp_s, gicp_times = paired_times(
            lambda: compiled(*args), gicp, sizes.peer_repetitions, 1
        )
    found = compiled(*args)
    result = {
        "pairs": pairs,
        "log_scans": int(log.num_scans),
        "jaxloc": {
            **_rpe(np.asarray(found.increments, np.float64), poses),
            "ms_per_pair": 1e3 * jax_s / pairs,
            "no_match_fraction": float(np.mean(np.asarray(found.no_match[1:]))),
            "compile_s": compile_s,
            "times_s": jax_times,
        },
        "wheel": _rpe(wheel.astype(np.float64), poses),
        "small_gicp": (
            {"available": False}
            if small_gicp is None
            else {
                "available": True,
                **_rpe(out["gicp"], poses),
                "ms_per_pair": 1e3 * gicp_s / pairs,
                "options": GICP,
                "times_s": gicp_times,
            }
        ),
    }
    line = f"  peer, {pairs} pairs: jaxloc {result['jaxloc']['rpe_translation_median_cm']:.2f} cm"
    line += f" {result['jaxloc']['ms_per_pair']:.2f} ms/pair"
    if small_gicp is None:
        line += ", small_gicp not installed"
    else:
        line += f"; small_gicp {result['small_gicp']['rpe_translation_median_cm']:.2f} cm"
        line += f" {result['small_gicp']['ms_per_pair']:.2f} ms/pair"
    say(line)
    return result


def run_scan_matching_benchmarks(
    quick: bool, say: Callable[[str], None] = stderr_say, sizes: ScanMatchingSizes | None = None
) -> dict:
    """All three benchmarks; returns the JSON-ready entries ``{"scan_matching": {...}}``
    (``candidates``, ``peer``, ``global_window``, ``sizes``). ``sizes`` overrides
    :data:`QUICK` / :data:`FULL`."""
    sizes = sizes or (QUICK if quick else FULL)
    grid, log = cached_inputs(say)
    start = time.perf_counter()
    candidates, global_window = candidate_benchmarks(grid, log, sizes, say)
    peer = peer_benchmark(log, sizes, say)
    say(f"  scan_matching done in {time.perf_counter() - start:.1f} s")
    return {
        "scan_matching": {
            "sizes": dataclasses.asdict(sizes),
            "candidates": candidates,
            "peer": peer,
            "global_window": global_window,
        }
    }


def _ms(value: float) -> str:
    return format_seconds(value / 1e3)


def format_scan_matching_tables(entries: dict) -> str:
    """Markdown tables of :func:`run_scan_matching_benchmarks`' entries."""
    result = entries["scan_matching"]
    c, g, p = result["candidates"], result["global_window"], result["peer"]
    half_x, half_y, half_theta = result["sizes"]["global_window"]
    global_title = f"global window +-{half_x:g} x {half_y:g} m, +-{math.degrees(half_theta):g} deg"
    size = "x".join(map(str, c["candidates"]))
    rows = [
        [
            "score volume, +-0.5 m, +-10 deg; NumPy: patch gather",
            f"{size}, {c['beams']} beams",
            _ms(c["jax_volume_ms"]),
            _ms(c["numpy_volume_ms"]),
            f"{c['ratio_numpy_over_jax']:.2f}x",
        ],
        [
            "score volume; NumPy: cell-by-cell gather",
            size,
            _ms(c["jax_volume_ms_beside_cells"]),
            _ms(c["numpy_cells_volume_ms"]),
            f"{c['ratio_numpy_cells_over_jax']:.2f}x",
        ],
        [
            "exhaustive match (with covariance); NumPy: patch gather",
            size,
            _ms(c["jax_match_ms"]),
            _ms(c["numpy_volume_ms_beside_match"]),
            f"{c['ratio_numpy_over_jax_match']:.2f}x",
        ],
        ["multi-resolution match (factor 4, top 16)", size, _ms(c["multi_resolution_ms"]), "", ""],
    ]
    header = ["benchmark", "candidates", "JAX per scan", "NumPy per scan", "NumPy / JAX"]
    tables = [
        markdown_table(header, rows, "llrrr"),
        "",
        f"Checks: volumes agree to {c['volumes_max_abs_difference']:.1e}, same argmax "
        f"{c['same_argmax']}; multi-resolution finds the exhaustive pose "
        f"{c['multi_resolution_same_pose']} (optimal {c['multi_resolution_optimal']}). "
        "Targets: exhaustive >= 20x NumPy, multi-resolution < 5 ms per scan.",
        "",
    ]
    rows = [
        [
            "exhaustive",
            "x".join(map(str, g["candidates"])),
            _ms(g["exhaustive_ms"]),
            "{:.2f} m, {:.1f} deg".format(*g["exhaustive_error_m_deg"]),
        ],
        [
            "multi-resolution (factor 8, top 16)",
            "",
            _ms(g["multi_resolution_ms"]),
            "{:.2f} m, {:.1f} deg".format(*g["multi_resolution_error_m_deg"]),
        ],
    ]
    tables += [
        markdown_table(
            [global_title, "candidates", "time per scan", "error from the corrected pose"],
            rows,
            "llrr",
        ),
        "",
        f"Same pose: {g['same_pose']} (multi-resolution optimal {g['multi_resolution_optimal']}); "
        f"exhaustive / multi-resolution {g['ratio_exhaustive_over_multi_resolution']:.1f}x.",
        "",
    ]

    def peer_row(name, entry):
        if entry.get("available") is False:
            return [name, "not installed", "", "", "", ""]
        return [
            name,
            f"{entry['rpe_translation_median_cm']:.2f}",
            f"{entry['rpe_rotation_median_deg']:.2f}",
            f"{entry['rpe_translation_p95_cm']:.2f}",
            f"{entry['rpe_rotation_p95_deg']:.2f}",
            _ms(entry["ms_per_pair"]) if "ms_per_pair" in entry else "",
        ]

    header = [
        f"{p['pairs']} intel scan pairs",
        "RPE median cm",
        "median deg",
        "p95 cm",
        "p95 deg",
        "time per pair",
    ]
    rows = [
        peer_row("jaxloc laser odometry (scan-to-scan)", p["jaxloc"]),
        peer_row("small_gicp GICP (z = 0 clouds)", p["small_gicp"]),
        peer_row("wheel odometry", p["wheel"]),
    ]
    tables.append(markdown_table(header, rows, "lrrrrr"))
    return "\n".join(tables)


# ============================================================================ area


def run(quick: bool, options, say) -> dict:
    """The ``scan_matching`` area: its entry of the JSON report (``scan_matching``)."""
    del options
    return run_scan_matching_benchmarks(quick, say=say)


register(
    "scan_matching",
    "Correlative scan matching on the intel map and log (`scan_matching`)",
    run,
    format_scan_matching_tables,
)
