"""Smoke test of experiments/bench/texture.py at its quick size: the JAX matcher and the
SciPy / NumPy baseline compute the same energies (no timing assertions)."""

from __future__ import annotations

import numpy as np

from experiments.bench import baselines
from experiments.bench import texture as bench_texture


def test_quick_benchmark_agrees_with_scipy():
    sizes = bench_texture.TextureSizes(batch=4, rows=16, columns=40, max_shift=8, repetitions=1)
    images1, images2, ranges, shifts = bench_texture.wall_pairs(sizes, seed=3)
    expected = baselines.np_dct_shift_energies(
        images1, images2, ranges, sizes.coefficients, sizes.max_shift
    )
    actual = np.asarray(bench_texture.jax_match_fn(sizes)(images1, images2, ranges))
    mapped = np.asarray(bench_texture.jax_map_fn(sizes, batch_size=2)(images1, images2, ranges))
    finite = np.isfinite(expected)
    assert np.array_equal(finite, np.isfinite(actual)) and finite.any()
    np.testing.assert_allclose(actual[finite], expected[finite], rtol=1e-3, atol=1e-6)
    np.testing.assert_allclose(mapped, actual, rtol=1e-3, atol=1e-6)
    assert np.array_equal(np.argmin(actual, axis=1) - sizes.max_shift, -shifts)
    result = bench_texture.run_texture_benchmarks(quick=True, say=lambda _: None)
    assert result["energies_agree"] and result["jax_pairs_per_s"] > 0
