"""Smoke test of experiments/bench/histograms.py: the quick run's result structure (each
rate and ratio recomputed from the times it reports, the table showing them), and its
OpenCV / NumPy baselines computing the same features and matches as the JAX functions it
times (no assertion on how fast anything is)."""

from __future__ import annotations

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments.bench import baselines
from experiments.bench import histograms as bench
from jaxloc.features.histograms import chromaticity
from jaxloc.vision.camera import OmniCamera


@pytest.fixture(scope="module")
def quick_results():
    return bench.run_histogram_benchmarks(quick=True, say=lambda text: None)


def _rate(cell, unit):
    """The number of a table cell such as ``"123.4 img/s"``."""
    number, cell_unit = cell.split(" ", 1)
    assert cell_unit == unit, cell
    return float(number)


@pytest.mark.slow
def test_quick_run_structure(quick_results, markdown_rows):
    r = quick_results
    q = bench.QUICK
    assert r["mode"] == "quick"
    assert r["sizes"] == dataclasses.asdict(q)
    json.dumps(r)  # serialisable as bench.json
    assert r["opencv"]["threads"] >= 1
    extraction = [*r["color_extraction"].values(), r["gradient_extraction"]]
    assert set(r["color_extraction"]) == {"raw", "chromaticity"}
    for e in extraction:
        assert e["batch"] == q.batch
        assert len(e["jax_times_s"]) == len(e["opencv_times_s"]) == q.repetitions
        jax_s, cv_s = np.median(e["jax_times_s"]), np.median(e["opencv_times_s"])
        assert e["jax_median_s"] == jax_s and e["opencv_median_s"] == cv_s
        assert e["jax_images_per_s"] == pytest.approx(q.batch / jax_s, rel=1e-12)
        assert e["opencv_images_per_s"] == pytest.approx(q.batch / cv_s, rel=1e-12)
        assert e["ratio_opencv_time_over_jax_time"] == pytest.approx(cv_s / jax_s, rel=1e-12)
        assert e["met"] is None  # the target is stated at batch 64 only
    for m in r["matching"].values():
        assert m["queries"] == q.queries and m["loop_queries"] == min(q.loop_queries, q.queries)
        pairs, loop_pairs = q.queries * m["references"], m["loop_queries"] * m["references"]
        jax_s = np.median(m["jax_times_s"])
        loop_s, numpy_s = np.median(m["opencv_loop_times_s"]), np.median(m["numpy_times_s"])
        assert m["jax_pairs_per_s"] == pytest.approx(pairs / jax_s, rel=1e-12)
        assert m["opencv_loop_pairs_per_s"] == pytest.approx(loop_pairs / loop_s, rel=1e-12)
        assert m["numpy_pairs_per_s"] == pytest.approx(pairs / numpy_s, rel=1e-12)
        loop_ratio = m["ratio_opencv_loop_time_over_jax_time"]
        assert loop_ratio == pytest.approx((loop_s / loop_pairs) / (jax_s / pairs), rel=1e-12)
        assert m["ratio_numpy_time_over_jax_time"] == pytest.approx(numpy_s / jax_s, rel=1e-12)
        assert m["met"] is None
    # The table shows those numbers: extraction rows, then two rows per matcher.
    rows = markdown_rows(bench.format_histogram_table(r))
    assert len(rows) == len(extraction) + 2 * len(r["matching"])
    for row, e in zip(rows, extraction, strict=False):
        assert _rate(row["JAX"], "img/s") == pytest.approx(e["jax_images_per_s"], abs=0.05)
        assert _rate(row["OpenCV"], "img/s") == pytest.approx(e["opencv_images_per_s"], abs=0.05)
        assert float(row["OpenCV time / JAX time"].rstrip("x")) == pytest.approx(
            e["ratio_opencv_time_over_jax_time"], abs=0.005
        )
    matching = rows[len(extraction) :]
    for pair, m in zip(zip(matching[::2], matching[1::2], strict=True), r["matching"].values(),
                       strict=True):  # fmt: skip
        for row, baseline, ratio in zip(
            pair,
            ("opencv_loop_pairs_per_s", "numpy_pairs_per_s"),
            ("ratio_opencv_loop_time_over_jax_time", "ratio_numpy_time_over_jax_time"),
            strict=True,
        ):
            assert _rate(row["JAX"], "pairs/s") == pytest.approx(m["jax_pairs_per_s"], rel=5e-3)
            assert _rate(row["OpenCV"], "pairs/s") == pytest.approx(m[baseline], rel=5e-3)
            assert float(row["OpenCV time / JAX time"].rstrip("x")) == pytest.approx(
                m[ratio], abs=0.005
            )
    assert [row["met"] for row in rows] == ["n/a"] * len(rows)  # no target at quick sizes


@pytest.mark.slow
def test_quick_run_features_agree(quick_results):
    color = quick_results["color_extraction"]
    assert color["raw"]["exactly_equal"]
    chroma = color["chromaticity"]
    # Either exactly the documented rule, or XLA's reciprocal form of the division.
    assert chroma["exactly_equal"] or chroma["exactly_equal_with_reciprocal_rule"]
    assert chroma["moved_vote_fraction"] < 1e-3
    gradient = quick_results["gradient_extraction"]
    assert gradient["within_tolerance"]
    assert gradient["max_abs_difference_over_feature_total"] <= bench.GRADIENT_TOLERANCE
    assert gradient["max_strip_total_difference_over_feature_total"] <= bench.STRIP_TOTAL_TOLERANCE
    for m in quick_results["matching"].values():
        assert m["best_equal_jax_opencv"] and m["best_equal_jax_numpy"]
        assert m["best_is_true_reference"] == 1.0
        assert m["max_relative_distance_difference_jax_opencv"] < 1e-4


def test_chromaticity_levels_follow_the_documented_rule():
    image = np.array([[[142, 94, 140], [0, 0, 0], [255, 0, 0], [10, 20, 30]]], np.uint8)
    levels = baselines.chromaticity_levels(image, 256)
    # 94 / 376 = 1/4 exactly: bin 64 by the rule; black pixels: bin of 1/3 (85).
    assert levels[0, 0, 1] == 64
    np.testing.assert_array_equal(levels[0, 1], [85, 85, 85])
    np.testing.assert_array_equal(levels[0, 2], [255, 0, 0])  # 1.0 clipped to the last bin
    rgb = image[0, 3].astype(np.float64)
    np.testing.assert_array_equal(levels[0, 3], np.floor(rgb / rgb.sum() * 256))
    # The JAX chromaticity agrees with one of the two division forms, pixel by pixel.
    jax_levels = np.minimum(np.floor(np.asarray(chromaticity(image)) * 256), 255)
    reciprocal = baselines.chromaticity_levels(image, 256, reciprocal=True)
    assert np.all((jax_levels == levels) | (jax_levels == reciprocal))


def test_gradient_baseline_matches_jax_on_a_small_camera():
    camera = OmniCamera.create(
        cx=40.0,
        cy=31.5,
        inner_radius=8.0,
        outer_radius=30.0,
        image_height=64,
        image_width=80,
        panorama_height=12,
        panorama_width=48,
    )
    images = bench.synthetic_omni_images(camera, 3, seed=5)
    np.testing.assert_array_equal(images, bench.synthetic_omni_images(camera, 3, seed=5))
    assert images.dtype == np.uint8 and images.shape == (3, 64, 80, 3)
    got = np.asarray(jax.jit(bench.jax_gradient_fn(16, 6))(jnp.asarray(images), camera))
    expected = baselines.CvGradientHistograms(camera, 16, 6)(images)
    assert got.shape == expected.shape == (3, 6, 16)
    totals = expected.sum(axis=(1, 2), keepdims=True)
    assert np.all(totals > 0)
    # No orientation falls near a bin edge in these few pixels: far inside the tolerance.
    assert np.max(np.abs(got - expected) / totals) <= 1e-5
    strips = np.abs(got.sum(-1) - expected.sum(-1)) / totals[..., 0]
    assert np.max(strips) <= bench.STRIP_TOTAL_TOLERANCE


@pytest.mark.parametrize("k", [3, None])
def test_matching_baselines_agree_with_brute_force(k):
    segments = 6 if k else 3
    refs, queries, true_index = bench.synthetic_features(20, 5, segments, 8, bool(k), seed=3)
    assert np.any(refs == 0)  # empty bins exercise 0 / 0 = 0
    brute = np.empty((5, 20))
    for i, q in enumerate(queries.astype(np.float64)):
        for j, r in enumerate(refs.astype(np.float64)):
            total = q + r
            terms = np.where(total > 0, (q - r) ** 2 / np.where(total > 0, total, 1.0), 0.0)
            per_segment = np.sort(terms.sum(-1))
            brute[i, j] = per_segment[: k or segments].sum()
    jax_best, jax_distances = jax.jit(bench.jax_match_fn(k))(
        jnp.asarray(queries), jnp.asarray(refs)
    )
    loop_best, loop_distances = baselines.cv_match_loop(
        baselines.split_segments(queries), baselines.split_segments(refs), k
    )
    numpy_best, numpy_distances = baselines.np_chi_square_match(queries, refs, k, max_elements=500)
    for distances in (jax_distances, loop_distances, numpy_distances):
        np.testing.assert_allclose(np.asarray(distances), brute, rtol=1e-5)
    for best in (jax_best, loop_best, numpy_best):
        np.testing.assert_array_equal(np.asarray(best), np.argmin(brute, axis=1))
    np.testing.assert_array_equal(np.argmin(brute, axis=1), true_index)
