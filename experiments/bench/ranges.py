"""Benchmark area ``ranges``: batched multilateration fixes against a loop of
``scipy.optimize.least_squares`` and a vectorised NumPy Levenberg-Marquardt.

Run alone with ``python -m experiments.bench --only ranges [--quick]``.

What is measured: ``F`` devices at uniform random positions in a 20 x 15 m room, each
with ranges to the same 8 anchors (on the walls, at two heights of a 2-D layout), noise
5 cm, and one range in ten a multipath outlier (+0.5 to +3 m). Every fix is a Huber-loss
fit (``c`` = 0.1 m) of the position, started from the linear multilateration.

* JAX: ``jax.vmap`` of :func:`jaxloc.solvers.range_fix` (``loss="huber"``,
  ``iterations`` steps) under ``jit``, all ``F`` fixes in one call.
* NumPy: :func:`~experiments.bench.baselines.np_huber_range_fixes`, the same steps on
  ``[F, ...]`` arrays; timed alternately with JAX.
* SciPy: ``scipy.optimize.least_squares(loss="huber", f_scale=0.1)`` per fix in a Python
  loop, from the same starts, on the first ``scipy_fixes`` of them (a loop over all
  ``F`` would take minutes); its time per fix is compared with JAX's.

Checked in the same run: the JAX and NumPy positions agree, and the median distance
between the JAX and SciPy fixes. Targets: at least 100x the SciPy loop and at least 5x
the NumPy version, per fix.

Also timed: one robust-quad network localization (:mod:`jaxloc.solvers.network`) of 100
nodes, 350 cm range, mean degree about 17, 5 cm noise, ``d_min = 15`` cm: the host-side
search (``plan_network``) and the JAX numbers (``localize_network`` under ``jit``, after
compilation), the median over ``repetitions``.
"""

from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np
from scipy.optimize import least_squares

from experiments.bench.baselines import np_huber_range_fixes, np_linear_multilateration
from experiments.bench.harness import (
    compile_jit,
    format_seconds,
    markdown_table,
    paired_times,
    register,
)
from experiments.bench.harness import say as stderr_say
from jaxloc import sim, solvers
from jaxloc.solvers import network

__all__ = ["FULL", "QUICK", "RangeSizes", "format_ranges_tables", "run_range_benchmarks"]

ANCHORS = np.array(
    [[0, 0], [10, 0], [20, 0], [20, 7.5], [20, 15], [10, 15], [0, 15], [0, 7.5]], np.float32
)
LOSS_SCALE = 0.1


@dataclasses.dataclass(frozen=True)
class RangeSizes:
    """Fixes timed in one batch, fixes of the SciPy loop, Levenberg-Marquardt steps,
    repetitions and warm-up runs."""

    fixes: int = 100_000
    scipy_fixes: int = 1_000
    iterations: int = 10
    repetitions: int = 7
    warmup: int = 1
    network_nodes: int = 100


FULL = RangeSizes()
QUICK = RangeSizes(fixes=2_000, scipy_fixes=50, repetitions=3, network_nodes=40)


def simulated_ranges(fixes: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Device positions ``[F, 2]`` and their ranges ``[F, 8]`` to :data:`ANCHORS`
    (module doc: 5 cm noise, one range in ten +0.5 to +3 m)."""
    rng = np.random.default_rng(seed)
    truth = rng.uniform([1.0, 1.0], [19.0, 14.0], (fixes, 2)).astype(np.float32)
    ranges = np.linalg.norm(truth[:, None] - ANCHORS[None], axis=-1)
    ranges = ranges + rng.normal(0.0, 0.05, ranges.shape)
    outlier = rng.random(ranges.shape) < 0.1
    ranges = ranges + outlier * rng.uniform(0.5, 3.0, ranges.shape)
    return truth, ranges.astype(np.float32)


def _scipy_loop(ranges: np.ndarray, starts: np.ndarray) -> np.ndarray:
    anchors = ANCHORS.astype(np.float64)
    fixes = []
    for measured, start in zip(ranges.astype(np.float64), starts, strict=True):
        result = least_squares(
            lambda x, d=measured: np.linalg.norm(x[None] - anchors, axis=-1) - d,
            start.astype(np.float64),
            loss="huber",
            f_scale=LOSS_SCALE,
        )
        fixes.append(result.x)
    return np.asarray(fixes)


def time_network(sizes: RangeSizes, seed: int = 0) -> dict:
    """The robust-quad network timing of the module doc: ``plan_s`` and ``localize_s``
    (medians), ``compile_s``, ``localized_fraction`` and ``sigma_p_cm``."""
    nodes = sizes.network_nodes
    side = 1330.0 * np.sqrt(nodes / 100.0)  # the density of a mean degree of about 17
    net = sim.random_network(jax.random.key(seed), nodes, side, 350.0, 5.0)
    distances, measured = np.asarray(net.distances, np.float64), np.asarray(net.measured)
    plan_times = []
    for _ in range(sizes.repetitions):
        start = time.perf_counter()
        plan = network.plan_network(distances, measured, d_min=15.0)
        plan_times.append(time.perf_counter() - start)
    localize, compile_s = compile_jit(network.localize_network, plan)
    localize_times = []
    for _ in range(sizes.repetitions):
        start = time.perf_counter()
        fix = jax.block_until_ready(localize(plan))
        localize_times.append(time.perf_counter() - start)
    errors = np.asarray(network.aligned_errors(fix.positions, net.positions, fix.localized))
    done = np.asarray(fix.localized)
    return {
        "nodes": nodes,
        "mean_degree": float(measured.sum(1).mean()),
        "plan_s": float(np.median(plan_times)),
        "localize_s": float(np.median(localize_times)),
        "compile_s": compile_s,
        "localized_fraction": float(done.mean()),
        "sigma_p_cm": float(np.sqrt(np.mean(errors[done] ** 2))) if done.any() else None,
    }


def run_range_benchmarks(quick: bool, say=stderr_say, sizes: RangeSizes | None = None) -> dict:
    """The area's entries of the JSON report (``ranges``)."""
    sizes = sizes or (QUICK if quick else FULL)
    truth, ranges = simulated_ranges(sizes.fixes)
    anchors = jnp.asarray(ANCHORS)

    def batch(anchors, ranges):
        return jax.vmap(
            lambda d: (
                solvers.range_fix(
                    anchors, d, loss="huber", loss_scale=LOSS_SCALE, iterations=sizes.iterations
                ).position
            )
        )(ranges)

    compiled, compile_s = compile_jit(batch, anchors, jnp.asarray(ranges))
    device_ranges = jnp.asarray(ranges)
    jax_s, jax_times, np_s, np_times = paired_times(
        lambda: compiled(anchors, device_ranges),
        lambda: np_huber_range_fixes(ANCHORS, ranges, LOSS_SCALE, sizes.iterations),
        sizes.repetitions,
        sizes.warmup,
    )
    jax_fixes = np.asarray(compiled(anchors, device_ranges))
    np_fixes = np_huber_range_fixes(ANCHORS, ranges, LOSS_SCALE, sizes.iterations)

    subset = ranges[: sizes.scipy_fixes]
    starts = np_linear_multilateration(ANCHORS, subset)
    start = time.perf_counter()
    scipy_fixes = _scipy_loop(subset, starts)
    scipy_s = time.perf_counter() - start
    say(
        f"  ranges: {sizes.fixes} Huber fixes: jax {format_seconds(jax_s)}, "
        f"numpy {format_seconds(np_s)}; scipy {format_seconds(scipy_s)} for {len(subset)}"
    )
    per_fix = {
        "jax": jax_s / sizes.fixes,
        "numpy": np_s / sizes.fixes,
        "scipy": scipy_s / len(subset),
    }
    errors = np.linalg.norm(jax_fixes - truth, axis=-1)
    return {
        "ranges": {
            "fixes": sizes.fixes,
            "anchors": len(ANCHORS),
            "iterations": sizes.iterations,
            "scipy_fixes": len(subset),
            "compile_s": compile_s,
            "jax_batch_s": jax_s,
            "jax_batch_times_s": jax_times,
            "numpy_batch_s": np_s,
            "numpy_batch_times_s": np_times,
            "scipy_loop_s": scipy_s,
            "per_fix_s": per_fix,
            "ratio_scipy_over_jax": per_fix["scipy"] / per_fix["jax"],
            "ratio_numpy_over_jax": per_fix["numpy"] / per_fix["jax"],
            "jax_numpy_max_difference_m": float(np.max(np.abs(jax_fixes - np_fixes))),
            "jax_scipy_median_difference_m": float(
                np.median(np.linalg.norm(jax_fixes[: len(subset)] - scipy_fixes, axis=-1))
            ),
            "position_error_median_m": float(np.median(errors)),
            "position_error_p90_m": float(np.quantile(errors, 0.9)),
        },
        "quad_network": time_network(sizes),
    }


def format_ranges_tables(entries: dict) -> str:
    """The area's markdown table."""
    r = entries["ranges"]
    per_fix = r["per_fix_s"]
    rows = [
        [
            "jaxloc `range_fix` (vmap, jit)",
            format_seconds(per_fix["jax"]),
            "1.00x",
            ">= 100x SciPy",
        ],
        [
            "NumPy, the same steps vectorised",
            format_seconds(per_fix["numpy"]),
            f"{r['ratio_numpy_over_jax']:.2f}x",
            ">= 5x NumPy",
        ],
        [
            f"SciPy `least_squares` loop ({r['scipy_fixes']} fixes)",
            format_seconds(per_fix["scipy"]),
            f"{r['ratio_scipy_over_jax']:.1f}x",
            "",
        ],
    ]
    table = markdown_table(["method", "time per fix", "its time / JAX's", "target"], rows, "lrrl")
    checks = (
        f"{r['fixes']:,} Huber fixes, {r['anchors']} anchors, {r['iterations']} steps; "
        f"JAX compile {r['compile_s']:.2f} s. JAX and NumPy agree to "
        f"{r['jax_numpy_max_difference_m']:.1e} m; median JAX-SciPy distance "
        f"{r['jax_scipy_median_difference_m']:.1e} m; position error median "
        f"{r['position_error_median_m']:.3f} m, p90 {r['position_error_p90_m']:.3f} m."
    )
    q = entries["quad_network"]
    network_line = (
        f"One robust-quad network of {q['nodes']} nodes (mean degree {q['mean_degree']:.1f}, "
        f"5 cm noise): search {format_seconds(q['plan_s'])} on the host, localization "
        f"{format_seconds(q['localize_s'])} in JAX (compile {q['compile_s']:.1f} s); "
        f"{q['localized_fraction']:.0%} localized."
    )
    return f"{table}\n\n{checks}\n\n{network_line}"


def run(quick: bool, options, say) -> dict:
    """The ``ranges`` area: its entry of the JSON report (``ranges``)."""
    del options
    return run_range_benchmarks(quick, say=say)


register("ranges", "Multilateration fixes (`ranges`)", run, format_ranges_tables)
