"""experiment=kumar2014 end to end at tiny sizes (metric keys, finite values, SAR beats the
2-antenna baseline, the plots) and one-line errors for bad config values."""

import json
import math
import os

import pytest
from hydra import compose, initialize_config_dir

from experiments import kumar2014
from experiments import run as runner

CONFIGS = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "configs"))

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


def config(*overrides):
    with initialize_config_dir(config_dir=CONFIGS, version_base=None):
        return compose(config_name="config", overrides=list(overrides))


def test_tiny_run_writes_metrics_and_plots(tmp_path):
    cfg = config(*TINY)
    runner.check_top_level(cfg)  # the experiment is registered
    out = runner.Outputs(str(tmp_path))
    result = runner.RUNNERS["kumar2014"](cfg, out)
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
    drift = metrics["drift_methods"]
    assert set(drift["by_drift"]) == {"0.1"}
    for method in ("grid", "gradient"):
        assert math.isfinite(drift["by_drift"]["0.1"][method]["median_abs_error_rad_per_s"])
        assert drift["ms_per_twist"][method] > 0
    calibration = metrics["calibration"]
    assert calibration["steps"] == 8
    assert math.isfinite(calibration["loss_final"])
    assert calibration["loss_final"] <= calibration["loss_start"]
    assert calibration["learned"]["separation_m"] > 0
    assert metrics["sizes"]["num_trials"] == 8


@pytest.mark.parametrize(
    "override, match",
    [
        ("experiment.radio.separation_m=0.0", "radio.separation_m"),
        ("experiment.num_trials=0", "experiment.num_trials"),
        ("experiment.radio.reflection_gain=[0.6,0.2]", "reflection_gain"),
        ("experiment.spectrum.drift_range=[0.2,-0.2]", "drift_range"),
        ("experiment.access_points=[[0.0,0.0],[1.0,1.0]]", "access_points"),
        ("experiment.sweeps.num_paths=[0]", "sweeps.num_paths"),
        ("experiment.twist.rotation_extent_deg=abc", "rotation_extent_deg"),
        ("experiment.floor.margin=30.0", "floor.margin"),
        ("experiment.drift_methods.gradient_steps=0", "drift_methods.gradient_steps"),
    ],
)
def test_bad_config_raises_one_line(tmp_path, override, match):
    cfg = config(*TINY, override)
    with pytest.raises(runner.ConfigError, match=match) as info:
        kumar2014.kumar2014_experiment(cfg, runner.Outputs(str(tmp_path / "out")))
    assert "\n" not in str(info.value)
