"""experiments/bench/scan_matching.py: the NumPy brute force scores the candidate volume of
jaxloc's correlative scan matcher, and the area's run at tiny sizes reports its keys (no
assertion on how fast anything is)."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments.bench import baselines
from experiments.bench import scan_matching as bench_scan_matching
from jaxloc.solvers import CorrelativeScanMatcher, ScoreGrid


@pytest.mark.parametrize("gather", ["patches", "cells"])
@pytest.mark.parametrize("yaw", [0.0, 0.4])
def test_numpy_score_volume_matches_jaxloc(yaw, gather):
    rng = np.random.default_rng(7)
    cells = rng.normal(-3.0, 1.0, (48, 56)).astype(np.float32)
    cells[20:24, 30:33] += 6.0  # one clear peak for the argmax
    origin = np.array([-1.2, -0.9, yaw], np.float32)
    score_grid = ScoreGrid(jnp.asarray(cells), jnp.asarray(origin), jnp.float32(-6.5), 0.05)
    beam_angles = np.linspace(-math.pi / 2, math.pi / 2, 61).astype(np.float32)
    ranges = rng.uniform(0.2, 2.5, 61).astype(np.float32)
    ranges[[3, 17]] = np.inf  # no return
    ranges[29] = np.nan
    ranges[40] = 4.0  # at max_range: not scored
    prior = np.array([0.3, 0.2, 0.25], np.float32)
    matcher = CorrelativeScanMatcher.create(window=(0.3, 0.25, 0.1), max_range=4.0)
    headings, shift_x, shift_y = (
        np.asarray(axis) for axis in matcher.candidate_offsets(score_grid)
    )
    expected = np.asarray(jax.jit(matcher.score_volume)(score_grid, ranges, beam_angles, prior))
    args = (cells, origin, -6.5, 0.05, ranges, beam_angles, prior, headings, shift_x, shift_y)
    actual = baselines.np_scan_score_volume(*args, 4.0, gather=gather)
    assert actual.shape == expected.shape == (len(headings), 13, 11)
    # End points leave the grid at some candidates: the outside score is exercised.
    assert np.ptp(expected) > 1.0
    np.testing.assert_allclose(actual, expected, rtol=1e-5, atol=1e-5)
    assert np.argmax(actual) == np.argmax(expected)
    with pytest.raises(ValueError, match="gather must be 'patches' or 'cells', got 'rows'"):
        baselines.np_scan_score_volume(*args, gather="rows")


@pytest.mark.slow
def test_quick_run_reports_its_keys():
    sizes = bench_scan_matching.ScanMatchingSizes(
        pairs=3,
        repetitions=1,
        warmup=0,
        peer_repetitions=1,
        global_repetitions=1,
        global_window=(0.3, 0.3, 0.1),
    )
    entries = bench_scan_matching.run_scan_matching_benchmarks(
        quick=True, say=lambda _: None, sizes=sizes
    )
    result = entries["scan_matching"]
    candidates, peer = result["candidates"], result["peer"]
    assert candidates["candidates"] == [21, 21, 21]
    assert candidates["same_argmax"] and candidates["volumes_max_abs_difference"] < 1e-4
    np_s, jax_s = (
        np.median(candidates["numpy_volume_times_s"]),
        np.median(candidates["jax_volume_times_s"]),
    )
    assert candidates["ratio_numpy_over_jax"] == pytest.approx(np_s / jax_s, rel=1e-12)
    assert result["global_window"]["candidates"] == [13, 13, 13]
    assert peer["pairs"] == 3
    for entry in (peer["jaxloc"], peer["wheel"]):
        assert np.isfinite(entry["rpe_translation_median_cm"])
    gicp = peer["small_gicp"]
    assert gicp["available"] == (bench_scan_matching.small_gicp is not None)
    tables = bench_scan_matching.format_scan_matching_tables(entries)
    assert "small_gicp" in tables and "global window +-0.3 x 0.3 m" in tables
