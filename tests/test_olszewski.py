"""experiment=olszewski end to end at tiny sizes (metric keys, value ranges, the plot) and
one-line errors for bad config values."""

import json
import math
import os

import pytest
from hydra import compose, initialize_config_dir

from experiments import olszewski
from experiments import run as runner

CONFIGS = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "configs"))

# An 8 m corridor, 24 x 256 panoramas, 1.6 m wall windows, 8 pairs per condition, one
# 2.9 m drive with 64 particles, 3 calibration steps. Every batch of poses has 16 of them
# (8 pairs, the mapping run every 0.5 m of 8 m, the 16-step drive), so the renderer, the
# ray caster and the line fit compile once per corridor instead of once per batch size.
TINY = [
    "experiment=olszewski",
    "progress=false",
    "experiment.corridor.length=8.0",
    "experiment.camera.height=24",
    "experiment.camera.width=256",
    "experiment.window.width_m=1.6",
    "experiment.window.num_columns=32",
    "experiment.laser.num_beams=121",
    "experiment.displacement.contrasts=[0.0,1.0]",
    "experiment.displacement.num_pairs=8",
    "experiment.displacement.max_shift=8",
    "experiment.displacement.max_displacement=0.3",
    "experiment.run.end_x=4.3",
    "experiment.run.num_weaves=1",
    "experiment.run.num_particles=64",
    "experiment.run.num_runs=1",
    "experiment.run.mapping_step=0.5",
    "experiment.calibration.num_runs=1",
    "experiment.calibration.steps=3",
    "experiment.calibration.num_candidates=5",
]


def config(*overrides):
    with initialize_config_dir(config_dir=CONFIGS, version_base=None):
        return compose(config_name="config", overrides=list(overrides))


def test_tiny_run_writes_metrics_and_plot(tmp_path):
    cfg = config(*TINY)
    runner.check_top_level(cfg)  # the experiment is registered
    out = runner.Outputs(str(tmp_path))
    result = runner.RUNNERS["olszewski"](cfg, out)
    out.write_json("metrics.json", result)
    out.commit()
    assert {"metrics.json", "olszewski.png"} <= set(os.listdir(tmp_path))
    metrics = json.load(open(tmp_path / "metrics.json"))
    assert set(metrics["along_wall_error_m"]) == {"0.5", "1.0", "1.5"}
    for value in metrics["along_wall_error_m"].values():
        assert value is None or 0.0 <= value < 1.0
    assert set(metrics["corridor_rmse_m"]) == {"odometry", "laser", "laser_texture"}
    for value in metrics["corridor_rmse_m"].values():
        assert math.isfinite(value) and value >= 0.0
    plain = metrics["displacement"]["by_contrast"]["0"]
    assert plain["accepted_fraction"] < 0.5  # textureless walls: the matcher refuses
    for row in metrics["displacement"]["by_distance"].values():
        assert 0.0 <= row["accepted_fraction"] <= 1.0 and row["num_pairs"] == 8
    calibration = metrics["calibration"]
    assert calibration["steps"] == 3
    assert math.isfinite(calibration["train_loss_final"])
    assert calibration["after"]["temperature"] > 0
    assert 0.0 <= metrics["texture_measured_fraction"] <= 1.0
    assert metrics["sizes"]["num_particles"] == 64
    assert metrics["sizes"]["num_steps"] == 16  # the shared batch size (see TINY)


@pytest.mark.parametrize(
    "override, match",
    [
        ("experiment.corridor.contrast=1.5", "corridor.contrast"),
        ("experiment.run.num_particles=0", "run.num_particles"),
        ("experiment.displacement.max_shift=40", "max_shift must be below"),
        ("experiment.calibration.num_candidates=4", "num_candidates must be odd"),
        ("experiment.window.height_range_m=[0.4,-0.4]", "height_range_m"),
        ("experiment.run.end_x=1.0", "end_x"),
    ],
)
def test_bad_config_raises_one_line(tmp_path, override, match):
    cfg = config(*TINY, override)
    with pytest.raises(runner.ConfigError, match=match) as info:
        olszewski.olszewski_experiment(cfg, runner.Outputs(str(tmp_path / "out")))
    assert "\n" not in str(info.value)
