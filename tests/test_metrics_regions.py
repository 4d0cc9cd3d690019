"""Region-level (topological) success statistics and host-side pose error statistics of
jaxloc.metrics, against hand-computed values and brute-force loops."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

from jaxloc import metrics


def test_region_success_summary_by_hand():
    predicted = [0, 1, 1, 2]
    candidates = [[1, 0, 0], [0, 1, 0], [1, 1, 0], [0, 1, 1]]
    truth = [0, 1, 0, 1]
    summary = metrics.region_success_summary(predicted, candidates, truth, 3)
    assert summary["success"] == 0.5 and summary["successes"] == 2 and summary["queries"] == 4
    assert summary["success_ci95"] == list(metrics.wilson_interval(2, 4))
    # The true region is in every candidate set; sizes 1, 1, 2, 2.
    assert summary["candidate_set_hit_rate"] == 1.0
    assert summary["candidate_set_hit_rate_ci95"] == [metrics.wilson_interval(4, 4)[0], 1.0]
    assert summary["candidate_set_mean_size"] == 1.5
    assert summary["candidate_set_size_counts"] == [0, 2, 2, 0]


def test_confusion_matrix_and_per_class_success_match_a_loop():
    rng = np.random.default_rng(0)
    truth, predicted = rng.integers(0, 4, 50), rng.integers(0, 4, 50)
    expected = np.zeros((4, 4), int)
    for t, p in zip(truth, predicted, strict=True):
        expected[t, p] += 1
    confusion = metrics.confusion_matrix(truth, predicted, 4)
    np.testing.assert_array_equal(confusion, expected)
    per_class = metrics.per_class_success(truth, predicted, 4)
    np.testing.assert_allclose(per_class, np.diag(expected) / expected.sum(axis=1))
    assert math.isnan(metrics.per_class_success([0, 0], [0, 1], 2)[1])  # no queries of class 1


def test_host_pose_errors_by_hand_and_against_the_traceable_ones():
    estimate = np.array([[3.0, 4.0, math.radians(350.0)], [1.0, 1.0, math.radians(-170.0)]])
    reference = np.array([[0.0, 0.0, math.radians(10.0)], [1.0, 1.0, math.radians(170.0)]])
    position, heading = metrics.host_pose_errors(estimate, reference)
    assert position.dtype == np.float64
    np.testing.assert_allclose(position, [5.0, 0.0])
    np.testing.assert_allclose(heading, [20.0, 20.0], atol=1e-9)
    rng = np.random.default_rng(1)
    a = rng.normal(size=(4, 20, 3)).astype(np.float32)
    b = rng.normal(size=(4, 20, 3)).astype(np.float32)
    position, heading = metrics.host_pose_errors(a, b)
    np.testing.assert_allclose(position, metrics.position_errors(jnp.asarray(a), b), rtol=1e-5)
    traced = np.degrees(np.asarray(metrics.heading_errors(jnp.asarray(a), b)))
    np.testing.assert_allclose(heading, traced, atol=1e-3)


def test_run_error_statistics_by_hand():
    errors = [[1.0, 2.0, 3.0], [3.0, 4.0, 5.0]]  # run means 2 and 4
    stats = metrics.run_error_statistics(errors)
    assert stats["mean"] == 3.0 and stats["final_mean"] == 4.0
    assert stats["per_run"] == [2.0, 4.0]
    assert stats["sem"] == pytest.approx(math.sqrt(2.0) / math.sqrt(2.0))  # std 1.414 / sqrt 2
    assert stats["p95"] == pytest.approx(np.percentile([1, 2, 3, 3, 4, 5], 95))
    assert metrics.run_error_statistics([[1.0, 2.0]])["sem"] == 0.0


def test_find_row_and_rows_by_key_by_hand():
    rows = [
        {"condition": "full", "feature": "raw", "distance": "l1", "success": 0.3, "confusion": [1]},
        {"condition": "full", "feature": "raw", "distance": "jeffrey", "success": 0.4},
        {"condition": "sun", "feature": "raw", "distance": "l1", "success": 0.7},
    ]
    assert metrics.find_row(rows, feature="raw", distance="l1") is rows[0]
    assert metrics.find_row(rows, distance="l1", condition="sun") is rows[2]
    with pytest.raises(KeyError, match="no row with"):
        metrics.find_row(rows, feature="hue")
    keyed = metrics.rows_by_key(rows, ["condition", "feature", "distance"], drop=["confusion"])
    assert keyed == {
        "full": {"raw": {"l1": {"success": 0.3}, "jeffrey": {"success": 0.4}}},
        "sun": {"raw": {"l1": {"success": 0.7}}},
    }
