"""experiment=kumar2014 end to end at tiny sizes (metric keys, finite values, SAR beats the
2-antenna baseline, the plots) and its typed config: one-line errors naming the key."""

import json
import math
import os

import pytest
from omegaconf import OmegaConf

from experiments import kumar2014
from experiments.common import Outputs
from experiments.config import ConfigError, compose_config

# 8 devices in batches of 4, 64 snapshots, one value per sweep (no extra compiles),
# 2 peaks per AP, a coarse drift grid, 8 calibration steps.
TINY = [
    "experiment=kumar2014",
    "progress=false",
    "experiment.num_trials=8",
    "experiment.batch_size=4",
    "experiment.twist.num_snapshots=64",
    "experiment.spectrum.azimuth_step_deg=2.0",
    "experiment.spectrum.num_peaks=2",
    "experiment.spectrum.drift_azimuth_step_deg=8.0",
    "experiment.spectrum.num_drifts=11",
    "experiment.sweeps.num_trials=4",
    "experiment.sweeps.rotation_extent_deg=[360.0]",
    "experiment.sweeps.num_paths=[4]",
    "experiment.sweeps.gyro_drift_rad_per_s=[0.1]",
    "experiment.sweeps.separation_m=[0.06]",
    "experiment.drift_methods.num_trials=4",
    "experiment.drift_methods.gyro_drift_rad_per_s=[0.1]",
    "experiment.drift_methods.gradient_steps=5",
    "experiment.calibration.num_trials=4",
    "experiment.calibration.num_eval_trials=4",
    "experiment.calibration.steps=8",
]

KEYS = (
    "sar_median_aoa_error_deg",
    "baseline_median_aoa_error_deg",
    "median_position_error_m",
    "p90_position_error_m",
    "median_heading_error_deg",
)


@pytest.mark.slow
def test_tiny_run_writes_metrics_and_plots(tmp_path):
    cfg = compose_config(TINY)
    out = Outputs(str(tmp_path))
    result = kumar2014.kumar2014_experiment(cfg, out)
    out.write_json("metrics.json", result)
    out.commit()
    assert {"metrics.json", "kumar2014_cdf.png", "kumar2014_sweeps.png"} <= set(
        os.listdir(tmp_path)
    )
    metrics = json.load(open(tmp_path / "metrics.json"))
    for key in KEYS:
        assert metrics[key] is not None and math.isfinite(metrics[key]), key
        assert metrics[key] >= 0.0
    assert metrics["sar_median_aoa_error_deg"] < metrics["baseline_median_aoa_error_deg"]
    assert set(metrics["sweeps"]) == {
        "rotation_extent_deg", "num_paths", "gyro_drift_rad_per_s", "separation_m"
    }  # fmt: skip
    assert set(metrics["sweeps"]["rotation_extent_deg"]) == {"360"}
    assert set(metrics["sweeps"]["num_paths"]) == {"4"}
    drift = metrics["drift_methods"]
    assert set(drift["by_drift"]) == {"0.1"}
    for method in ("grid", "gradient"):
        assert math.isfinite(drift["by_drift"]["0.1"][method]["median_abs_error_rad_per_s"])
        assert drift["ms_per_twist"][method] > 0
    calibration = metrics["calibration"]
    assert calibration["steps"] == 8 and len(calibration["loss_history"]) == 8
    assert math.isfinite(calibration["loss_final"])
    assert calibration["loss_final"] <= calibration["loss_start"]
    assert calibration["learned"]["separation_m"] > 0
    assert set(calibration["held_out"]) == {"start", "learned", "true"}
    assert metrics["sizes"] == {
        "num_trials": 8, "num_access_points": 5, "num_snapshots": 64, "sweep_trials": 4
    }  # fmt: skip
    assert set(metrics["main"]["cdf"]) == {
        "sar_aoa_error_deg", "baseline_aoa_error_deg", "sar_position_error_m",
        "baseline_position_error_m",
    }  # fmt: skip


def test_the_default_config_composes_typed():
    cfg = compose_config(["experiment=kumar2014"])
    assert OmegaConf.get_type(cfg.experiment) is kumar2014.Kumar2014Experiment
    assert cfg.experiment.radio.num_paths == 4 and cfg.experiment.pose.outlier_cost == 4.5
    # Integers where numbers are expected are accepted (and become floats).
    cfg = compose_config(["experiment=kumar2014", "experiment.floor.width=40"])
    assert cfg.experiment.floor.width == 40.0 and isinstance(cfg.experiment.floor.width, float)
    assert compose_config(["experiment=kumar2014", "experiment.pose.outlier_cost=null"])


@pytest.mark.parametrize(
    "override, message",
    [
        ("experiment.radio.separation_m=0.0",
         "experiment.radio.separation_m must be in (0, 1], got 0.0"),
        ("experiment.num_trials=0", "experiment.num_trials must be >= 1, got 0"),
        ("experiment.radio.extra_path_m=[1.0]",
         "experiment.radio.extra_path_m must have 2 entries, got [1.0]"),
        ("experiment.spectrum.drift_range=[0.2,-0.2]",
         "experiment.spectrum.drift_range must be [low, high] with low < high, got [0.2, -0.2]"),
        ("experiment.access_points=[[0.0,0.0],[1.0,1.0]]",
         "experiment.access_points must have at least 3 entries, got [[0.0, 0.0], [1.0, 1.0]]"),
        ("experiment.access_points=[[0.0,0.0],[1.0,1.0],[2.0]]",
         "experiment.access_points[2] must be [x, y], got [2.0]"),
        ("experiment.sweeps.num_paths=[0]", "experiment.sweeps.num_paths[0] must be >= 1, got 0"),
        ("experiment.sweeps.separation_m=[]",
         "experiment.sweeps.separation_m must have at least 1 entries, got []"),
        ("experiment.twist.rotation_extent_deg=abc",
         "experiment.twist.rotation_extent_deg must be a number, got 'abc'"),
        ("experiment.twist.num_snapshots=4", "experiment.twist.num_snapshots must be >= 8, got 4"),
        ("experiment.drift_methods.gradient_steps=0",
         "experiment.drift_methods.gradient_steps must be >= 1, got 0"),
        ("experiment.spectrum.num_peaks=8",
         "experiment.spectrum.num_peaks ** (number of access points) must be <= 20000 (the "
         "candidate fix solves every combination), got 32768"),
        ("experiment.pose.outlier_cost=0", "experiment.pose.outlier_cost must be > 0, got 0.0"),
        ("experiment.nope=1", "unknown config key 'experiment.nope'"),
    ],
)  # fmt: skip
def test_bad_config_raises_one_line(override, message):
    with pytest.raises(ConfigError) as info:
        compose_config([*TINY, override])
    assert str(info.value).startswith(message), str(info.value)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(
    "override, message",
    [
        ("experiment.floor.margin=30.0",
         "experiment: TwistScene margin must be below half the floor's width and height, got "
         "30.0"),
        ("experiment.radio.reflection_gain=[0.6,0.2]",
         "experiment: TwistScene reflection_gain must be (low, high) with low <= high, got "
         "(0.6, 0.2)"),
        ("experiment.radio.extra_path_m=[5.0,1.0]",
         "experiment: TwistScene extra_path must be (low, high) with low <= high, got (5.0, 1.0)"),
    ],
)  # fmt: skip
def test_values_that_the_scene_checks_fail_before_any_trial(tmp_path, override, message):
    cfg = compose_config([*TINY, override])  # TwistScene.create checks these, not the schema
    with pytest.raises(ConfigError) as info:
        kumar2014.kumar2014_experiment(cfg, Outputs(str(tmp_path / "out")))
    assert str(info.value) == message
