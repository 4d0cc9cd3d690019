"""``motion.source`` in ``experiment=carmen``: the wheel controls as they always were, the
laser and fused motion priors end to end on a short slice of intel, the held-out
conditions (faulty odometry, corridor stretches) and their config errors."""

import dataclasses
import json
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import experiments.carmen as carmen
from experiments.carmen_motion import build_laser_odometry, carmen_controls, carmen_motion
from experiments.common import build_models, load_carmen
from experiments.config import ConfigError, compose_config
from experiments.run import run_experiment
from jaxloc import solvers
from jaxloc.motion import (
    FusedMotionModel,
    MissingOdometryMotionModel,
    MotionPrior,
    OdometryMotionModel,
    drop_increments,
    last_read_increments,
    motion_priors,
)

NUM_SCANS = 40
LASER_KEYS = {
    "motion_source",
    "laser_no_match_steps",
    "laser_steps",
    "laser_agreed_steps",
    "laser_wide_window_steps",
    "laser_odometry_time_s",
    "odometry_fault_steps",
    "corridor_steps",
}


def _carmen(data_dir, *overrides):
    return compose_config(
        ["experiment=carmen", "dataset=intel", f"data_root={data_dir}", "progress=false"]
        + list(overrides)
    )


@pytest.mark.parametrize("walk, constant_velocity", [(False, False), (True, False), (True, True)])
def test_wheel_source_gives_the_plain_odometry_controls(data_dir, walk, constant_velocity):
    cfg = _carmen(
        data_dir,
        "experiment.odometry_dropout=0.3",
        f"missing_odometry.enabled={str(walk).lower()}",
        f"missing_odometry.constant_velocity={str(constant_velocity).lower()}",
    )
    log, _ = load_carmen(cfg)
    motion, _ = build_models(cfg)
    assert isinstance(motion, OdometryMotionModel)
    controls, model, dropped = carmen_controls(cfg, log, motion)

    increments, missing, expected_dropped = drop_increments(
        log.odometry_increments, log.odometry_missing, 0.3, cfg.seed
    )
    assert dropped == int(expected_dropped.sum()) > 0
    if not walk:
        assert model is motion
        np.testing.assert_array_equal(np.asarray(controls), increments)
        return
    if constant_velocity:
        increments = last_read_increments(increments, missing)
    assert isinstance(model, MissingOdometryMotionModel) and model.base is motion
    np.testing.assert_array_equal(np.asarray(controls[0]), increments)
    np.testing.assert_array_equal(np.asarray(controls[1]), missing)


@pytest.fixture
def short_intel(monkeypatch):
    """``experiment=carmen`` on the first scans of intel only."""

    def load(cfg, name=None):
        log, grid = load_carmen(cfg, name)
        sliced = {
            field.name: getattr(log, field.name)[:NUM_SCANS]
            for field in dataclasses.fields(log)
            if isinstance(getattr(log, field.name), np.ndarray) and field.name != "beam_angles"
        }
        return dataclasses.replace(log, **sliced), grid

    monkeypatch.setattr(carmen, "load_carmen", load)


@pytest.mark.slow
@pytest.mark.parametrize("source", ["laser", "fused"])
def test_laser_sources_track_a_slice_with_faults(data_dir, short_intel, tmp_path, source):
    cfg = _carmen(
        data_dir,
        f"motion.source={source}",
        "num_particles=200",
        "experiment.odometry_dropout=0.3",
        "experiment.odometry_faults.count=1",
        "experiment.odometry_faults.length=5",
        "experiment.corridor_stretches.count=1",
        "experiment.corridor_stretches.length=10",
    )
    result = run_experiment(cfg, str(tmp_path))
    metrics = json.load(open(tmp_path / "metrics.json"))
    assert metrics == json.loads(json.dumps(result))
    assert LASER_KEYS <= set(metrics)
    assert metrics["steps"] == NUM_SCANS and metrics["motion_source"] == source
    assert metrics["odometry_fault_steps"] == 5 and metrics["corridor_steps"] == 10
    assert metrics["odometry_dropped_steps"] > 0
    # The corridor scans lose 2/3 of their beams, below motion.laser.min_valid_fraction:
    # no match there; the laser matches (almost) every other scan gap.
    assert 10 <= metrics["laser_no_match_steps"] <= 12
    matched = NUM_SCANS - 1 - metrics["laser_no_match_steps"]
    assert metrics["laser_steps"] + metrics["laser_agreed_steps"] == matched
    assert (metrics["laser_agreed_steps"] > 0) == (source == "fused")
    assert np.isfinite(metrics["position_rmse_m"]) and 0 <= metrics["diverged_fraction"] <= 1


@pytest.mark.slow
@pytest.mark.parametrize("source", ["laser", "fused"])
def test_laser_priors_are_the_library_calls(data_dir, short_intel, source):
    """carmen_motion against the library calls it stands for: dropout, the laser odometry
    of motion.laser around the wheel increments, the wide-window floor, motion_priors."""
    cfg = _carmen(data_dir, f"motion.source={source}", "experiment.odometry_dropout=0.3")
    log, _ = carmen.load_carmen(cfg)
    motion, _ = build_models(cfg)
    moved = carmen_motion(cfg, log, motion)
    increments, missing, dropped = drop_increments(
        log.odometry_increments, log.odometry_missing, 0.3, cfg.seed
    )
    odometry = solvers.LaserOdometry.create(
        (0.5, 0.5, np.radians(30.0)),
        (1.5, 1.5, np.radians(60.0)),
        reach=15.0,
        top_k=16,
        refine_steps=3,
        min_valid_fraction=0.5,
        wide_margin=1.0,
    )
    built = build_laser_odometry(cfg)  # static fields in the tree structure, sigma a leaf
    assert jax.tree_util.tree_structure(built) == jax.tree_util.tree_structure(odometry)
    leaves = zip(jax.tree_util.tree_leaves(built), jax.tree_util.tree_leaves(odometry), strict=True)
    for got, want in leaves:
        np.testing.assert_array_equal(np.asarray(got), np.asarray(want))
    match = jax.jit(odometry.match_log, static_argnames="search")
    found = match(
        jnp.asarray(log.ranges, jnp.float32),
        jnp.asarray(log.beam_angles, jnp.float32),
        jnp.asarray(increments, jnp.float32),
        jnp.asarray(missing),
        search="both",
    ).widened([0.3, 0.3, 0.15])
    expected = motion_priors(
        jnp.asarray(increments, jnp.float32),
        jnp.asarray(missing),
        found.increments,
        found.covariances,
        found.no_match,
        motion,
        source,
        11.345,
        "wheel",
    )
    # Without the missing-odometry walk a step with neither source stands still.
    expected = expected._replace(missing=jnp.zeros_like(expected.missing))
    assert isinstance(moved.controls, MotionPrior) and isinstance(moved.motion, FusedMotionModel)
    assert moved.motion.inflation == 4.0 and moved.motion.floor_std == (0.08, 0.08, 0.04)
    assert moved.motion.base_fraction == 0.0
    for name, value in expected._asdict().items():
        np.testing.assert_allclose(
            np.asarray(getattr(moved.controls, name)), np.asarray(value), atol=1e-6, err_msg=name
        )
    assert moved.num_dropped == int(dropped.sum()) > 0
    assert moved.stats["laser_no_match_steps"] == int(np.asarray(found.no_match)[1:].sum())
    assert moved.stats["laser_wide_window_steps"] == int(np.asarray(found.wide)[1:].sum()) > 0


@pytest.mark.slow
def test_unknown_source_is_one_line_before_any_work(data_dir, monkeypatch, tmp_path):
    def fail(*_):
        raise AssertionError("the log was loaded")

    monkeypatch.setattr(carmen, "load_carmen", fail)
    message = "motion.source must be one of wheel, laser, fused, got 'x'"
    with pytest.raises(ConfigError) as error:
        run_experiment(_carmen(data_dir, "motion.source=x"), str(tmp_path / "run"))
    assert str(error.value) == message
    command = [sys.executable, "-m", "experiments.run", "experiment=carmen", "motion.source=x"]
    command.append(f"hydra.run.dir={tmp_path / 'cli'}")
    done = subprocess.run(command, capture_output=True, text=True)
    assert done.returncode != 0
    assert done.stderr.strip().splitlines() == [f"jaxloc: error: {message}"]


@pytest.mark.parametrize(
    "override, message",
    [
        ("experiment.odometry_faults.mode=sideways", "experiment.odometry_faults.mode must be"),
        ("experiment.odometry_faults.count=-1", "experiment.odometry_faults.count must be"),
        ("experiment.odometry_faults.length=0", "experiment.odometry_faults.length must be"),
        (
            "experiment.corridor_stretches.half_width_deg=95",
            r"corridor_stretches.half_width_deg must be in \[0, 90\]",
        ),
        ("experiment.corridor_stretches.length=0", "experiment.corridor_stretches.length must"),
    ],
)
def test_bad_fault_values_raise_one_line(override, message):
    with pytest.raises(ConfigError, match=message) as error:
        compose_config(["experiment=carmen", override])
    assert "\n" not in str(error.value)


@pytest.mark.parametrize(
    "overrides, message",
    [
        (
            ["experiment.odometry_faults.count=5", "experiment.odometry_faults.length=10"],
            "experiment.odometry_faults: fault_stretches: 5 stretches of 10 steps do not fit",
        ),
        (
            ["experiment.corridor_stretches.count=1", "experiment.corridor_stretches.length=40"],
            "experiment.corridor_stretches: fault_stretches: 1 stretches of 40 steps",
        ),
        (["motion.source=laser", "motion.laser.window=[0.5,0.5]"], "motion.laser.window must"),
        (["motion.source=fused", "motion.laser.inflation=0"], "motion.laser: fused motion"),
        (
            ["motion.source=fused", "motion.laser.base_fraction=1.0"],
            r"motion.laser: fused motion base_fraction must be in \[0, 1\)",
        ),
        (["motion.source=fused", "motion.laser.search=x"], "motion.laser: search must be one of"),
    ],
)
def test_faults_that_do_not_fit_the_log_raise_one_line(
    data_dir, short_intel, tmp_path, overrides, message
):
    with pytest.raises(ConfigError, match=message) as error:
        run_experiment(_carmen(data_dir, *overrides), str(tmp_path))
    assert "\n" not in str(error.value)


def test_global_localization_refuses_the_laser_prior(data_dir, tmp_path):
    cfg = compose_config(
        [
            "experiment=carmen_global",
            "dataset=intel",
            f"data_root={data_dir}",
            "motion.source=fused",
        ]
    )
    with pytest.raises(ConfigError, match="motion.source=fused is for pose tracking") as error:
        run_experiment(cfg, str(tmp_path))
    assert "\n" not in str(error.value)
