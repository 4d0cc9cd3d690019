"""jaxloc.metrics.run_pose_statistics against statistics written out by hand."""

import math

import numpy as np
import pytest

from jaxloc import metrics


def test_statistics_of_two_runs_by_hand():
    reference = np.zeros((2, 3, 3))
    estimate = np.zeros((2, 3, 3))
    estimate[0, :, 0] = [3.0, 0.0, 1.0]  # run 0: errors 3, 0, 1 m
    estimate[1, :, 1] = [2.0, 2.0, 5.0]  # run 1: errors 2, 2, 5 m
    estimate[0, :, 2] = [0.1, -0.2, 3.0 * math.pi / 2]  # wraps to -pi/2
    stats = metrics.run_pose_statistics(estimate, reference)
    errors = np.array([3.0, 0.0, 1.0, 2.0, 2.0, 5.0])
    assert stats["position_error_m"] == pytest.approx(errors.mean())
    assert stats["position_error_m_per_run"] == pytest.approx([4 / 3, 3.0])
    assert stats["final_position_error_m"] == pytest.approx(3.0)
    assert stats["position_error_p95_m"] == pytest.approx(np.percentile(errors, 95))
    assert stats["position_error_m_sem"] == pytest.approx(abs(3.0 - 4 / 3) / 2.0)  # sd / sqrt(2)
    headings = np.degrees([0.1, 0.2, math.pi / 2, 0.0, 0.0, 0.0])
    assert stats["heading_error_deg"] == pytest.approx(headings.mean())
    assert all(isinstance(v, float) for k, v in stats.items() if not k.endswith("per_run"))


def test_median_and_lost_runs_by_hand():
    estimate = np.zeros((3, 2, 3))
    estimate[:, :, 0] = [[1.0, 3.0], [6.0, 8.0], [0.0, 1.0]]  # run means 2, 7, 0.5 m
    stats = metrics.run_pose_statistics(estimate, np.zeros_like(estimate), lost_above=5.0)
    assert stats["median_run_position_error_m"] == pytest.approx(2.0)
    assert stats["lost_runs"] == 1
    assert "lost_runs" not in metrics.run_pose_statistics(estimate, np.zeros_like(estimate))


def test_statistics_by_level_and_paired_runs_by_hand():
    reference = np.zeros((2, 2, 3))
    baseline = np.zeros((2, 2, 3))
    baseline[..., 1] = 4.0  # dead reckoning 4 m off everywhere
    baseline[..., 2] = 0.5  # and 0.5 rad
    estimates = np.zeros((2, 2, 2, 3))
    estimates[0, :, :, 0] = [[1.0, 1.0], [3.0, 3.0]]  # level 0: run means 1, 3
    estimates[1, :, :, 0] = [[2.0, 2.0], [9.0, 9.0]]  # level 0.5: run means 2, 9
    table = metrics.pose_statistics_by_level([0.0, 0.5], estimates, reference, baseline, 5.0)
    assert list(table) == ["0.0", "0.5"]
    for row in table.values():
        assert row["odometry_position_error_m"] == pytest.approx(4.0)
        assert row["odometry_heading_error_deg"] == pytest.approx(math.degrees(0.5))
    assert table["0.0"]["mcl_position_error_m"] == pytest.approx(2.0)
    assert table["0.5"]["mcl_position_error_m_per_run"] == pytest.approx([2.0, 9.0])
    assert table["0.5"]["mcl_lost_runs"] == 1 and table["0.0"]["mcl_lost_runs"] == 0
    # Paired with level 0.5, both runs are better at level 0 (1 < 2, 3 < 9).
    level_0 = {"0.0": table["0.0"]}
    level_half = {"0.0": table["0.5"]}
    assert metrics.paired_runs_below(level_0, level_half) == {"0.0": 2}
    assert metrics.paired_runs_below(level_half, level_0) == {"0.0": 0}
    with pytest.raises(ValueError, match="one entry per level"):
        metrics.pose_statistics_by_level([0.0], estimates, reference, baseline)
