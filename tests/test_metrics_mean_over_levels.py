"""jaxloc.metrics.mean_over_levels: the mean over the levels of a pose_statistics_by_level
table, against the mean of NumPy position and heading errors level by level."""

import numpy as np
import pytest

from jaxloc import metrics


def test_mean_over_levels_of_a_pose_table():
    rng = np.random.default_rng(0)
    truth = rng.normal(size=(3, 5, 3))
    estimates = truth + rng.normal(scale=[[[[0.1]]], [[[0.4]]]], size=(2, 3, 5, 3))
    table = metrics.pose_statistics_by_level([0.0, 0.5], estimates, truth, truth + 1.0)
    position = np.hypot(*np.moveaxis(estimates[..., :2] - truth[..., :2], -1, 0))
    heading = np.abs(np.angle(np.exp(1j * (estimates[..., 2] - truth[..., 2]))))
    means = metrics.mean_over_levels(table)
    assert set(means) == {"mcl_position_error_m", "mcl_heading_error_deg"}
    assert means["mcl_position_error_m"] == pytest.approx(position.mean(), rel=1e-12)
    assert means["mcl_heading_error_deg"] == pytest.approx(np.degrees(heading).mean(), rel=1e-12)
    odometry = metrics.mean_over_levels(table, ["odometry_position_error_m"])
    assert odometry == {"odometry_position_error_m": pytest.approx(np.sqrt(2.0))}


def test_an_empty_table_or_a_missing_key_raises_one_line():
    with pytest.raises(ValueError, match="table must hold at least one level, got none"):
        metrics.mean_over_levels({})
    with pytest.raises(ValueError, match=r"keys \['f'\] are not in the row of level '0.5'"):
        metrics.mean_over_levels({"0.0": {"e": 1.0, "f": 2.0}, "0.5": {"e": 2.0}}, ["e", "f"])
