"""experiment=olszewski end to end at tiny sizes (metric keys, the matcher's accepted
errors, the paper's claim that wall texture beats laser lines along a corridor, the plot)
and one-line errors for bad config values."""

import json
import math
import os

import pytest

from experiments import olszewski
from experiments.common import Outputs
from experiments.config import EXPERIMENTS, ConfigError, compose_config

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


# The drive of the end-to-end run: 4.6 m or more from both end walls of a 12 m corridor
# (the laser reaches 4 m), so nothing but the wall texture observes the position along
# it, with 5 % wheel-scale error to drift from. Still 16 poses per batch (the mapping run
# every 0.75 m of 12 m).
AWAY_FROM_THE_END_WALLS = [
    "experiment.corridor.length=12.0",
    "experiment.run.start_x=4.6",
    "experiment.run.end_x=7.4",
    "experiment.run.mapping_step=0.75",
    "experiment.run.odometry_scale_error=0.05",
]


@pytest.mark.slow
def test_tiny_run_writes_metrics_and_plot(tmp_path):
    cfg = compose_config([*TINY, *AWAY_FROM_THE_END_WALLS])
    assert EXPERIMENTS["olszewski"].runner is olszewski.olszewski_experiment
    out = Outputs(str(tmp_path))
    result = olszewski.olszewski_experiment(cfg, out)
    out.write_json("metrics.json", result)
    out.commit()
    assert {"metrics.json", "olszewski.png"} <= set(os.listdir(tmp_path))
    metrics = json.load(open(tmp_path / "metrics.json"))
    # The matcher at each wall distance: the RMS of its accepted matches, which the
    # distinctness test keeps well below the RMS of all of them.
    by_distance = metrics["displacement"]["by_distance"]
    assert set(by_distance) == {"0.5", "1.0", "1.5"}
    assert metrics["along_wall_error_m"] == {
        distance: row["rms_accepted_m"] for distance, row in by_distance.items()
    }
    for row in by_distance.values():
        assert row["accepted_fraction"] > 0 and row["rms_accepted_m"] < 0.5 * row["rms_raw_m"]
    # The paper's claim: wall texture observes what the laser lines cannot, the position
    # along the corridor (by a factor of 2.5 or more here, over seeds 0 to 3).
    rmse = metrics["corridor_rmse_m"]
    assert set(rmse) == {"odometry", "laser", "laser_texture"}
    assert all(math.isfinite(value) for value in rmse.values())
    assert rmse["laser_texture"] < rmse["laser"] / 2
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
    "override, message",
    [
        (
            "experiment.corridor.contrast=1.5",
            "experiment.corridor.contrast must be in [0, 1], got 1.5",
        ),
        ("experiment.run.num_particles=0", "experiment.run.num_particles must be >= 1, got 0"),
        ("experiment.run.speed=fast", "experiment.run.speed must be a number, got 'fast'"),
        (
            "experiment.run.init_std=[1,2]",
            "experiment.run.init_std must have 3 entries, got [1.0, 2.0]",
        ),
        (
            "experiment.displacement.max_shift=40",
            "experiment.displacement.max_shift must be < window.num_columns / 2 = 16, got 40",
        ),
        (
            "experiment.displacement.max_displacement=0.5",
            "experiment.displacement.max_displacement must be <= max_shift columns in metres"
            " = 0.4, got 0.5",
        ),
        (
            "experiment.displacement.distances=[0.5,2.0]",
            "experiment.displacement.distances[1] must be <= 0.9 corridor.width = 1.8, got 2.0",
        ),
        (
            "experiment.calibration.num_candidates=4",
            "experiment.calibration.num_candidates must be odd (0 is the middle candidate), got 4",
        ),
        (
            "experiment.window.height_range_m=[0.4,-0.4]",
            "experiment.window.height_range_m must be [low, high] with low < high, got [0.4, -0.4]",
        ),
        (
            "experiment.window.num_coefficients=20",
            "experiment.window.num_coefficients must be <= window.num_rows = 16, got 20",
        ),
        (
            "experiment.run.end_x=1.0",
            "experiment.run.end_x must be > run.start_x + 1 = 2.5, got 1.0",
        ),
        (
            "experiment.run.start_x=30",
            "experiment.run.start_x must be <= corridor.length = 8, got 30.0",
        ),
        (
            "experiment.run.weave=[0.6,1.9]",
            "experiment.run.weave[1] must be <= corridor.width - 0.2 = 1.8, got 1.9",
        ),
        (
            "experiment.model.num_texture_walls=5",
            "experiment.model.num_texture_walls must be <= laser.max_lines = 4, got 5",
        ),
        ("experiment.nope=1", "unknown config key 'experiment.nope'; known: name, corridor,"),
    ],
)
def test_bad_config_raises_one_line(override, message):
    with pytest.raises(ConfigError) as info:
        compose_config([*TINY, override])
    assert str(info.value).startswith(message) and "\n" not in str(info.value)


@pytest.mark.parametrize(
    "overrides, message",
    [
        (
            [
                "experiment.corridor.door_probability=0.6",
                "experiment.corridor.poster_probability=0.6",
            ],
            "experiment.corridor: door_probability + poster_probability must be at most 1, got "
            "0.6 + 0.6",
        ),
        (
            ["experiment.model.temperature=-1"],
            "experiment.model: wall texture model temperature must be > 0, got -1.0",
        ),
        (
            ["experiment.run.filter_alphas=[0.1,0.1,0.1]"],
            "experiment.run.filter_alphas: odometry alphas: expected 4 values (a1..a4), got 3",
        ),
    ],
)
def test_values_that_the_library_checks_fail_before_any_simulation(tmp_path, overrides, message):
    cfg = compose_config([*TINY, *overrides])
    with pytest.raises(ConfigError) as info:
        olszewski.olszewski_experiment(cfg, Outputs(str(tmp_path / "out")))
    assert str(info.value) == message
