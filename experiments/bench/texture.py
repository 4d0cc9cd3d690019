"""Benchmark area ``texture``: the DCT wall-texture matcher against SciPy / NumPy.

Run alone with ``python -m experiments.bench --only texture [--quick]``.

What is measured: a batch of ``B`` pairs of grey wall images ``[N, M]`` (seeded
smooth random textures; the second image is the first shifted by a random number of
columns plus noise). Per pair: the per-column orthonormal DCT-II of both images
keeping ``K = 8`` coefficients (:func:`jaxloc.sensors.dct_features`), then the
overlap-normalised, range-weighted energy ``E(x) = sum a_i ||f1(i) - f2(i + x)||^2 /
sum a_i`` for every shift ``|x| <= S`` and the arg-min
(:func:`jaxloc.sensors.shift_energies`).

* JAX: one ``jit(vmap(...))`` over the ``B`` pairs, and the same per pair under
  ``jit(lax.map(..., batch_size=16))`` (on the CPU a gather with a large batch axis is
  slow; chunks of 16 keep it small).
* Baseline (:func:`~experiments.bench.baselines.np_dct_shift_energies`): the same
  computation with ``scipy.fft.dct(type=2, norm="ortho")`` over the ``N`` rows of every
  column of the whole batch at once (vectorised over pairs and columns) and a NumPy loop
  over the ``2 S + 1`` shifts, each shift vectorised over the batch (the natural NumPy
  formulation: the overlap changes with the shift).

Both return the energies ``[B, 2 S + 1]``; they are checked to agree (relative
tolerance) and to pick the same shift. Reported: pairs per second and the ratio
``baseline time / JAX time`` (``> 1``: JAX faster), medians over repetitions after
compilation and warm-up. No target.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from experiments.bench.baselines import np_dct_shift_energies
from experiments.bench.harness import compile_jit, markdown_table, paired_times, register
from experiments.bench.harness import say as stderr_say
from jaxloc.features import dct_features, shift_energies

__all__ = ["FULL", "QUICK", "TextureSizes", "format_texture_table", "run_texture_benchmarks"]


@dataclasses.dataclass(frozen=True)
class TextureSizes:
    batch: int = 512
    rows: int = 32
    columns: int = 96
    coefficients: int = 8
    max_shift: int = 24
    repetitions: int = 5
    warmup: int = 1


FULL = TextureSizes()
QUICK = TextureSizes(batch=16, repetitions=3)


def wall_pairs(sizes: TextureSizes, seed: int = 0):
    """``(images1 [B, N, M], images2 [B, N, M], ranges [B, M], shifts [B])``, float32."""
    rng = np.random.default_rng(seed)
    b, n, m, s = sizes.batch, sizes.rows, sizes.columns, sizes.max_shift
    wide = rng.random((b, n, m + 2 * s)).astype(np.float32)
    # Smooth along the wall (a 5-column box filter) so textures have structure.
    kernel = np.ones(5, np.float32) / 5.0
    wide = np.apply_along_axis(lambda v: np.convolve(v, kernel, mode="same"), 2, wide)
    shifts = rng.integers(-s // 2, s // 2 + 1, size=b)
    first = wide[:, :, s : s + m]
    second = np.stack([wide[i, :, s + shifts[i] : s + shifts[i] + m] for i in range(b)])
    second = second + 0.02 * rng.standard_normal(second.shape).astype(np.float32)
    ranges = (1.0 + rng.random((b, 1)) + np.linspace(-0.5, 0.5, m)[None, :] ** 2).astype(np.float32)
    return first.astype(np.float32), second.astype(np.float32), ranges, shifts


def jax_match_fn(sizes: TextureSizes):
    k, s = sizes.coefficients, sizes.max_shift

    def one(image1, image2, ranges):
        f1, f2 = dct_features(image1, k), dct_features(image2, k)
        return shift_energies(f1, f2, s, ranges=ranges).energies

    return jax.jit(jax.vmap(one))


def jax_map_fn(sizes: TextureSizes, batch_size: int = 16):
    """The same per pair under ``lax.map`` in chunks of ``batch_size`` (vmapped inside a
    chunk): on the CPU, gathers with a large batch axis are slow, chunks keep it small."""
    k, s = sizes.coefficients, sizes.max_shift

    def one(pair):
        image1, image2, ranges = pair
        f1, f2 = dct_features(image1, k), dct_features(image2, k)
        return shift_energies(f1, f2, s, ranges=ranges).energies

    return jax.jit(lambda *args: jax.lax.map(one, args, batch_size=batch_size))


def run_texture_benchmarks(quick: bool, say: Callable[[str], None] = stderr_say) -> dict:
    """Time the JAX matcher against the SciPy / NumPy one; returns a JSON-ready dict.

    ``quick``: small sizes (:data:`QUICK`). Progress goes to ``say``;
    :func:`format_texture_table` gives the markdown table."""
    sizes = QUICK if quick else FULL
    images1, images2, ranges, shifts = wall_pairs(sizes)
    args = tuple(jnp.asarray(x) for x in (images1, images2, ranges))
    compiled, compile_s = compile_jit(jax_match_fn(sizes), *args)
    out = {}

    def baseline():
        out["numpy"] = np_dct_shift_energies(
            images1, images2, ranges, sizes.coefficients, sizes.max_shift
        )

    jax_s, jax_times, np_s, np_times = paired_times(
        lambda: compiled(*args), baseline, sizes.repetitions, sizes.warmup
    )
    mapped, _ = compile_jit(jax_map_fn(sizes), *args)
    map_s, map_times, _, _ = paired_times(
        lambda: mapped(*args), baseline, sizes.repetitions, sizes.warmup
    )
    np.testing.assert_allclose(
        np.asarray(mapped(*args)), np.asarray(compiled(*args)), rtol=1e-3, atol=1e-6
    )
    jax_energies = np.asarray(compiled(*args))
    np_energies = out["numpy"]
    finite = np.isfinite(np_energies)
    agree = bool(
        np.array_equal(finite, np.isfinite(jax_energies))
        and np.allclose(jax_energies[finite], np_energies[finite], rtol=1e-3, atol=1e-5)
    )
    best_jax = np.argmin(jax_energies, axis=1) - sizes.max_shift
    best_np = np.argmin(np_energies, axis=1) - sizes.max_shift
    result = {
        "sizes": dataclasses.asdict(sizes),
        "jax_pairs_per_s": sizes.batch / jax_s,
        "numpy_pairs_per_s": sizes.batch / np_s,
        "ratio_numpy_over_jax": np_s / jax_s,
        "jax_map_pairs_per_s": sizes.batch / map_s,
        "ratio_numpy_over_jax_map": np_s / map_s,
        "jax_map_times_s": map_times,
        "compile_s": compile_s,
        "jax_times_s": jax_times,
        "numpy_times_s": np_times,
        "energies_agree": agree,
        "same_best_shift_fraction": float(np.mean(best_jax == best_np)),
        "true_shift_recovered_fraction": float(np.mean(-best_jax == shifts)),
    }
    say(
        f"  dct_matching B={sizes.batch} ({sizes.rows}x{sizes.columns}, K={sizes.coefficients}, "
        f"shifts +-{sizes.max_shift}): jax {result['jax_pairs_per_s']:.0f} pairs/s, "
        f"scipy/numpy {result['numpy_pairs_per_s']:.0f} pairs/s, ratio "
        f"{result['ratio_numpy_over_jax']:.2f}x, energies agree: {agree}"
    )
    return result


def format_texture_table(result: dict) -> str:
    """Markdown table of :func:`run_texture_benchmarks`' result."""
    s = result["sizes"]
    rows = [
        [
            "DCT features + shift search",
            f"B={s['batch']}, {s['rows']}x{s['columns']}, K={s['coefficients']}, "
            f"shifts +-{s['max_shift']}",
            f"{result['jax_pairs_per_s']:.0f}",
            f"{result['numpy_pairs_per_s']:.0f}",
            f"{result['ratio_numpy_over_jax']:.2f}x",
        ],
        [
            "same, `lax.map` in chunks of 16 pairs",
            f"B={s['batch']}",
            f"{result['jax_map_pairs_per_s']:.0f}",
            f"{result['numpy_pairs_per_s']:.0f}",
            f"{result['ratio_numpy_over_jax_map']:.2f}x",
        ],
    ]
    header = ["benchmark", "size", "JAX pairs/s", "SciPy/NumPy pairs/s", "NumPy time / JAX time"]
    return "\n".join(
        [
            markdown_table(header, rows, "llrrr"),
            "",
            f"Checks: energies agree {result['energies_agree']}, same best shift "
            f"{result['same_best_shift_fraction']:.3f}, true shift recovered "
            f"{result['true_shift_recovered_fraction']:.3f}.",
        ]
    )


# ============================================================================ area


def run(quick: bool, options, say) -> dict:
    """The ``texture`` area: its entry of the JSON report (``texture``)."""
    del options
    return {"texture": run_texture_benchmarks(quick, say=say)}


def tables(entries: dict) -> str:
    """The markdown table of :func:`run`'s entries."""
    return format_texture_table(entries["texture"])


register("texture", "DCT wall texture (`texture`)", run, tables)
