"""``experiment=schenderlein2007`` end to end at tiny sizes, and its config errors."""

import json
import math
import os

import numpy as np
import pytest

from experiments.common import Outputs
from experiments.config import ConfigError, compose_config
from experiments.schenderlein2007 import schenderlein2007_experiment

ROW_KEYS = {"mcl_position_error_m", "mcl_heading_error_deg", "odometry_position_error_m"}
LEVELS = {"0.0", "0.25", "0.5"}
TINY = [
    "progress=false",
    "num_particles=64",
    "experiment.world.region_size=20.0",
    "experiment.world.buildings_per_region=2",
    "experiment.camera.height=12",
    "experiment.camera.width=48",
    "experiment.map.spacing=4.0",
    "experiment.runs=1",
    "experiment.steps=16",
    "experiment.calibration.runs=1",
    "experiment.calibration.steps=8",
    "experiment.calibration.num_particles=16",
    "experiment.calibration.iterations=2",
]


def config(*overrides):
    return compose_config(["experiment=schenderlein2007", *overrides])


def check_table(table):
    assert set(table) == LEVELS
    for row in table.values():
        assert ROW_KEYS <= set(row)
        values = [v for value in row.values() for v in np.atleast_1d(value)]
        assert all(math.isfinite(v) and v >= 0 for v in values)


def read_tum_poses(path):
    """``[T, 3]`` (x, y, heading) from a TUM file, read with NumPy alone: heading from the
    quaternion about z, ``2 atan2(qz, qw)``."""
    rows = np.loadtxt(path, comments="#")
    return np.stack([rows[:, 1], rows[:, 2], 2 * np.arctan2(rows[:, 6], rows[:, 7])], axis=1)


def errors_against(truth, poses):
    """Position error (m) and absolute wrapped heading error (degrees) per step."""
    position = np.hypot(*(poses[:, :2] - truth[:, :2]).T)
    heading = np.degrees(np.abs(np.angle(np.exp(1j * (poses[:, 2] - truth[:, 2])))))
    return position, heading


@pytest.mark.slow
def test_tiny_run_writes_metrics_and_plots(tmp_path):
    out = Outputs(str(tmp_path))
    result = schenderlein2007_experiment(config(*TINY), out)
    out.write_json("metrics.json", result)
    out.commit()
    assert {"metrics.json", "errors_over_time.png", "trajectories.png"} <= set(os.listdir(tmp_path))
    metrics = json.load(open(tmp_path / "metrics.json"))
    for name in ("by_occlusion", "by_occlusion_all_segments", "by_occlusion_interpolated"):
        check_table(metrics[name])
    # The one run's metrics, recomputed from the trajectories it wrote (truth, the visual
    # MCL estimate at the first occlusion level, dead reckoning).
    truth, estimate, odometry = (
        read_tum_poses(tmp_path / f"trajectory_{name}.tum")
        for name in ("truth", "estimate", "odometry")
    )
    assert truth.shape == estimate.shape == odometry.shape == (16, 3)
    row = metrics["by_occlusion"]["0.0"]
    position, heading = errors_against(truth, estimate)
    assert row["mcl_position_error_m"] == pytest.approx(position.mean(), rel=1e-9)
    assert row["mcl_final_position_error_m"] == pytest.approx(position[-1], rel=1e-9)
    assert row["mcl_position_error_p95_m"] == pytest.approx(np.percentile(position, 95), rel=1e-9)
    assert row["mcl_heading_error_deg"] == pytest.approx(heading.mean(), rel=1e-9)
    position, heading = errors_against(truth, odometry)
    assert row["odometry_position_error_m"] == pytest.approx(position.mean(), rel=1e-9)
    assert row["odometry_heading_error_deg"] == pytest.approx(heading.mean(), rel=1e-9)
    # The paper's trend: hiding half of every panorama makes the tracking worse (by a
    # factor of 4 in this run, and of 1.5 or more with seeds 1 to 3).
    by_level = metrics["by_occlusion"]
    assert by_level["0.5"]["mcl_position_error_m"] > by_level["0.0"]["mcl_position_error_m"]
    assert set(metrics["lighting_change"]) == {"on", "off"}
    check_table(metrics["lighting_change"]["off"])
    assert metrics["lighting_change"]["on"] == metrics["by_occlusion"]
    # The odometry baseline does not depend on the occlusion.
    odometry = {row["odometry_position_error_m"] for row in metrics["by_occlusion"].values()}
    assert len(odometry) == 1
    calibration = metrics["calibration"]
    check_table(calibration["hand_set"]["by_occlusion"])
    check_table(calibration["learned"]["by_occlusion"])
    assert calibration["hand_set"]["by_occlusion"] == metrics["by_occlusion"]
    assert calibration["learned_temperature"] > 0
    weights = calibration["learned_segment_weights"]
    assert len(weights) == 3 and abs(sum(weights) - 3.0) < 1e-4
    assert set(metrics["rotation_heading_error_deg"]) == LEVELS
    assert metrics["num_references"] > 10 and metrics["steps"] == 16


@pytest.mark.parametrize(
    "override, message",
    [
        ("experiment.occlusions=[]", "experiment.occlusions must have at least 1 entries, got []"),
        ("experiment.occlusions=[0.0,1.5]", "experiment.occlusions[1] must be in [0, 1], got 1.5"),
        (
            "experiment.occlusions=[0.5,0.5]",
            "experiment.occlusions must be distinct, got [0.5, 0.5]",
        ),
        ("experiment.runs=0", "experiment.runs must be >= 1, got 0"),
        ("num_particles=0", "num_particles must be >= 1, got 0"),
        (
            "experiment.calibration.learning_rate=-1.0",
            "experiment.calibration.learning_rate must be > 0, got -1.0",
        ),
        (
            "experiment.filter.init_std=[0.1,0.1]",
            "experiment.filter.init_std must have 3 entries, got [0.1, 0.1]",
        ),
        (
            "experiment.camera.width=4",
            "experiment.camera.width must be >= experiment.features.segments (6), got 4",
        ),
        (
            "experiment.calibration.loss=mean",
            "experiment.calibration.loss must be one of likelihood, tracking, got 'mean'",
        ),
        (
            "experiment.odometry.scale_error=0.7",
            "experiment.odometry.scale_error must be in [-0.5, 0.5], got 0.7",
        ),
    ],
)
def test_bad_config_raises_one_line(override, message):
    with pytest.raises(ConfigError) as info:
        config(*TINY, override)
    assert str(info.value) == message


@pytest.mark.parametrize(
    "override, message",
    [
        ("experiment.world.region_size=-5.0", "experiment.world / map: "),
        (
            "experiment.filter.alphas=[0.0,0.01,0.02,0.01]",
            "experiment.filter.alphas: odometry alpha1",
        ),
        ("experiment.sensor.temperature=-1.0", "experiment.sensor: AppearanceModel temperature"),
        ("experiment.sensor.k=7", "experiment.sensor: AppearanceModel k=7 exceeds segments=6"),
    ],
)
def test_model_and_world_errors_become_one_line(tmp_path, override, message):
    # Checked by the library (create(), the world builder) when the runner builds them.
    with pytest.raises(ConfigError) as info:
        schenderlein2007_experiment(config(*TINY, override), Outputs(str(tmp_path)))
    assert str(info.value).startswith(message) and "\n" not in str(info.value)
