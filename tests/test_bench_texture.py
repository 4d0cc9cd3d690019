"""Smoke test of experiments/bench/texture.py at its quick size: the JAX matcher and the
SciPy / NumPy baseline compute the same energies, and the report's rates and ratios are
those of the times it lists (no assertion on how fast anything is)."""

from __future__ import annotations

import numpy as np
import pytest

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
    assert result["energies_agree"]
    batch = bench_texture.QUICK.batch
    assert result["sizes"]["batch"] == batch
    jax_s, map_s = np.median(result["jax_times_s"]), np.median(result["jax_map_times_s"])
    numpy_s = np.median(result["numpy_times_s"])
    assert result["jax_pairs_per_s"] == pytest.approx(batch / jax_s, rel=1e-12)
    assert result["jax_map_pairs_per_s"] == pytest.approx(batch / map_s, rel=1e-12)
    assert result["numpy_pairs_per_s"] == pytest.approx(batch / numpy_s, rel=1e-12)
    assert result["ratio_numpy_over_jax"] == pytest.approx(numpy_s / jax_s, rel=1e-12)
    assert result["ratio_numpy_over_jax_map"] == pytest.approx(numpy_s / map_s, rel=1e-12)
