"""``experiment=scan_matching``: a small slice of the development log intel end to end, and
its config errors."""

import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments.carmen_motion import build_laser_odometry
from experiments.common import load_carmen
from experiments.config import ConfigError, compose_config
from experiments.run import run_experiment
from jaxloc import solvers
from jaxloc.motion import drop_increments

KEYS = {
    "rpe_translation_median_m",
    "rpe_rotation_median_deg",
    "wheel_rpe_translation_median_m",
    "wheel_rpe_rotation_median_deg",
    "no_match_fraction",
    "match_time_ms",
    "compile_time_s",
    "steps",
}


@pytest.mark.slow
def test_intel_slice_writes_metrics_and_the_figure(data_dir, tmp_path):
    cfg = compose_config(
        [
            "experiment=scan_matching",
            "dataset=intel",
            f"data_root={data_dir}",
            "experiment.max_scans=40",
            "experiment.odometry_dropout=0.2",
        ]
    )
    result = run_experiment(cfg, str(tmp_path))
    files = set(os.listdir(tmp_path))
    assert {"metrics.json", "laser_odometry.png", "trajectory_laser.tum"} <= files
    metrics = json.load(open(tmp_path / "metrics.json"))
    assert KEYS <= set(metrics) and metrics["steps"] == 40
    assert metrics == json.loads(json.dumps(result))
    # Dropped wheel increments count as no motion: the wheel's errors grow there, while
    # the laser searches the wide window and keeps its accuracy.
    assert metrics["odometry_dropped_steps"] == metrics["wide_window_steps"] > 0
    assert metrics["no_match_fraction"] == 0.0
    assert metrics["rpe_translation_median_m"] < 0.04
    assert metrics["rpe_rotation_median_deg"] < 1.0
    assert metrics["rpe_rotation_median_deg"] < 0.5 * metrics["wheel_rpe_rotation_median_deg"]
    assert metrics["rpe_translation_p95_m"] < metrics["wheel_rpe_translation_p95_m"]
    # The metrics are the library's: match_log of motion.laser, relative_pose_errors.
    log, _ = load_carmen(cfg)
    wheel, missing, _ = drop_increments(
        log.odometry_increments[:40], log.odometry_missing[:40], 0.2, cfg.seed
    )
    found = jax.jit(build_laser_odometry(cfg).match_log)(
        jnp.asarray(log.ranges[:40]), jnp.asarray(log.beam_angles), wheel, missing
    )
    errors = np.asarray(
        solvers.relative_pose_errors(np.asarray(found.increments, np.float64), log.poses[:40])
    )
    np.testing.assert_allclose(
        metrics["rpe_translation_median_m"], np.median(errors[:, 0]), rtol=1e-6
    )
    np.testing.assert_allclose(
        metrics["rpe_rotation_median_deg"], np.degrees(np.median(errors[:, 1])), rtol=1e-6
    )


@pytest.mark.parametrize(
    "override, message",
    [
        ("experiment.odometry_dropout=1.0", "experiment.odometry_dropout must be"),
        ("experiment.max_scans=-1", "experiment.max_scans must be"),
    ],
)
def test_bad_values_raise_one_line(override, message):
    with pytest.raises(ConfigError, match=message) as error:
        compose_config(["experiment=scan_matching", override])
    assert "\n" not in str(error.value)


@pytest.mark.parametrize(
    "override, message",
    [
        ("motion.laser.window=[0.5,0.5]", "motion.laser.window must be"),
        ("motion.laser.wide_window=[1.5,1.5]", "motion.laser.wide_window must be"),
        ("motion.laser.reach=0", "motion.laser.reach must be"),
        ("motion.laser.num_previous=0", "motion.laser.num_previous must be"),
    ],
)
def test_bad_laser_values_raise_one_line_before_loading(override, message, tmp_path):
    cfg = compose_config(["experiment=scan_matching", "data_root=/nonexistent", override])
    with pytest.raises(ConfigError, match=message) as error:
        run_experiment(cfg, str(tmp_path))
    assert "\n" not in str(error.value)
