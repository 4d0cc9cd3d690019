"""Experiment runner: config validation errors and a small end-to-end run of each experiment."""

import json
import os

import jax.numpy as jnp
import numpy as np
import pytest
from hydra import compose, initialize_config_dir

import experiments.run  # noqa: F401  (registers every experiment)
from experiments import carmen_motion, common, mcl
from experiments.config import ConfigError, check_config, compose_config
from jaxloc import filters

CONFIGS = os.path.join(os.path.dirname(__file__), "..", "configs")

TRACKING_KEYS = {
    "position_rmse_m",
    "heading_rmse_deg",
    "position_p95_m",
    "diverged_fraction",
    "steps",
    "num_particles",
    "wall_time_s",
    "compile_time_s",
}


def config(*overrides):
    with initialize_config_dir(config_dir=os.path.abspath(CONFIGS), version_base=None):
        return compose(config_name="config", overrides=list(overrides))


@pytest.mark.parametrize(
    "overrides, match",
    [
        (["num_particles=0"], "num_particles"),
        (["max_beams=-3"], "max_beams"),
        (["filter.ess_threshold=1.5"], "ess_threshold"),
        (["experiment.name=nonsense"], "unknown experiment"),
        (["chunk_size=0"], "chunk_size"),
        (["snapshot_every=-1"], "snapshot_every"),
    ],
)
def test_bad_top_level_values_raise(overrides, match):
    with pytest.raises(ValueError, match=match):
        check_config(config(*overrides))


@pytest.mark.parametrize(
    "overrides, match",
    [
        (["sensor.sigma=-0.2"], "sigma"),
        (["sensor.z_hit=0.5"], "sum to 1"),
        (["motion.alphas=[0.1,0.1,-0.1,0.1]"], "alpha3"),
    ],
)
def test_bad_model_values_raise_one_line(overrides, match):
    with pytest.raises(ValueError, match=match) as info:
        common.build_models(config(*overrides))
    assert "\n" not in str(info.value)


def test_bad_recovery_and_kld_values_raise():
    with pytest.raises(ValueError, match="alpha_slow"):
        cfg = config("recovery.enabled=true", "recovery.alpha_slow=0.5")
        common.build_filter(cfg, *common.build_models(cfg))
    with pytest.raises(ValueError, match="epsilon"):
        cfg = config("kld.enabled=true", "kld.epsilon=2.0")
        common.build_filter(cfg, *common.build_models(cfg))


@pytest.mark.slow
def test_global_filters_report_the_heaviest_mode_and_share_one_program():
    """The global-localization filter's estimate is the library's heaviest-cluster
    estimator (mean of the heaviest mode, covariance about it); two filters built from
    one config have equal estimators, so a jitted step compiled for one serves the other."""
    cfg = config()
    first, second = (
        common.build_filter(cfg, *common.build_models(cfg), global_localization=True)
        for _ in range(2)
    )
    assert first.estimator == second.estimator == filters.heaviest_cluster_estimator()
    assert hash(first.estimator) == hash(second.estimator)  # jit's static-field cache key
    # Two modes: 3 particles at x = 0 (weight 0.2 each), 2 at x = 10 (weight 0.2 each).
    particles = jnp.array([[0.0, 0, 0], [0.2, 0, 0], [0.1, 0, 0], [10.0, 0, 0], [10.2, 0, 0]])
    mean, covariance = first.estimator(particles, jnp.zeros(5))
    np.testing.assert_allclose(mean, [0.1, 0.0, 0.0], atol=1e-6)
    residuals = np.asarray(particles[:, 0]) - 0.1
    np.testing.assert_allclose(covariance[0, 0], np.mean(residuals**2), rtol=1e-5)


def test_unknown_dataset_lists_known_ones(data_dir):
    with pytest.raises(ValueError, match="intel"):
        common.load_carmen(config("experiment=carmen", "dataset=atlantis", f"data_root={data_dir}"))


def test_missing_data_root_raises(tmp_path):
    with pytest.raises(ValueError, match="data_root"):
        common.data_root(config(f"data_root={tmp_path / 'nowhere'}"))


@pytest.mark.slow
def test_default_experiment_writes_all_outputs(tmp_path):
    cfg = config(
        "num_particles=300",
        "max_beams=30",
        "progress=false",
        "chunk_size=200",
        "experiment.world.rooms_per_side=2",
        "experiment.world.resolution=0.1",
        "experiment.speed=1.0",  # with dt 0.3: a third of the default tour's steps
        "experiment.dt=0.3",
        "experiment.num_beams=61",
        "experiment.global_seeds=2",
        "experiment.global_num_particles=500",
    )
    out = common.Outputs(str(tmp_path))
    result = mcl.default_experiment(cfg, out)
    out.write_json("metrics.json", result)
    out.commit()
    files = set(os.listdir(tmp_path))
    assert {
        "metrics.json",
        "trajectory_estimate.tum",
        "trajectory_truth.tum",
        "tracking.png",
        "global.png",
        "global_errors.png",
        "kidnapping.png",
    } <= files
    assert not [f for f in files if f.startswith(".staging")]
    metrics = json.load(open(tmp_path / "metrics.json"))
    assert TRACKING_KEYS | {"success_rate", "median_steps_to_converge", "kidnap"} <= set(metrics)
    assert set(metrics["kidnap"]) == {"with_recovery", "without_recovery", "start_error_m"}
    # Tracking from the known start in a simulated world stays well localized.
    assert metrics["position_rmse_m"] < 0.3
    assert metrics["position_rmse_m"] < metrics["odometry_position_rmse_m"]


def test_outputs_are_all_or_nothing(tmp_path):
    out = common.Outputs(str(tmp_path))
    with open(out.path("partial.png"), "w") as handle:
        handle.write("x")
    out.discard()
    assert os.listdir(tmp_path) == []


def test_carmen_controls_dropout_and_missing_odometry():
    from types import SimpleNamespace

    import numpy as np

    log = SimpleNamespace(
        odometry_increments=np.ones((200, 3), np.float32),
        odometry_missing=np.zeros(200, bool),
    )
    cfg = config(
        "experiment=carmen", "experiment.odometry_dropout=0.5", "missing_odometry.enabled=true"
    )
    motion, _ = common.build_models(cfg)
    (increments, missing), wrapped, dropped = carmen_motion.carmen_controls(cfg, log, motion)
    assert 60 < dropped < 140 and int(missing.sum()) == dropped
    assert float(increments[np.asarray(missing)].sum()) == 0.0
    assert wrapped.base is motion
    plain, same, _ = carmen_motion.carmen_controls(config("experiment=carmen"), log, motion)
    assert same is motion and plain.shape == (200, 3)
    with pytest.raises(ConfigError, match=r"experiment.odometry_dropout must be in \[0, 1\)"):
        check_config(config("experiment=carmen", "experiment.odometry_dropout=1.5"))


CALIBRATE_BEAM_KEYS = {
    "param_recovery_max_rel_error",
    "rmse_before_m",
    "rmse_after_m",
    "gd_final_nll",
    "em_final_nll",
    "gd_wall_time_s",
    "em_wall_time_s",
}


@pytest.mark.slow
def test_calibrate_beam_experiment_small(tmp_path):
    from experiments import calibration

    cfg = compose_config(
        [
            "experiment=calibrate_beam",
            "progress=false",
            "experiment.world.rooms_per_side=2",
            "experiment.world.resolution=0.1",
            "experiment.speed=1.0",  # with dt 0.3: a third of the default tour's steps
            "experiment.dt=0.3",
            "experiment.num_beams=30",
            "experiment.gd.steps=150",
            "experiment.em.iterations=50",
            "experiment.tracking_particles=100",
            "experiment.tracking_seeds=1",  # the tracking is only checked for its keys
            "experiment.motion_fit.steps=2",
            "experiment.motion_fit.num_steps=10",
            "experiment.motion_fit.num_particles=16",
            "experiment.motion_fit.batch=1",
            "experiment.end_to_end.enabled=false",
        ]
    )
    out = common.Outputs(str(tmp_path))
    result = calibration.calibrate_beam_experiment(cfg, out)
    out.write_json("metrics.json", result)
    out.commit()
    assert {"calibration.png", "tracking.png", "metrics.json"} <= set(os.listdir(tmp_path))
    metrics = json.load(open(tmp_path / "metrics.json"))
    assert CALIBRATE_BEAM_KEYS <= set(metrics)
    # Both estimators improve on the start; gradient descent optimises the exact
    # likelihood, so it ends at or below EM's fixed point (a small tolerance for Adam).
    assert metrics["gd_final_nll"] < metrics["start_nll"]
    assert metrics["em_final_nll"] < metrics["start_nll"]
    assert metrics["gd_final_nll"] <= metrics["em_final_nll"] + 1e-3
    weights = [
        metrics["fitted"]["gradient_descent"][k] for k in ("z_hit", "z_short", "z_max", "z_rand")
    ]
    assert abs(sum(weights) - 1.0) < 1e-5
    assert len(metrics["motion"]["learned_alphas"]) == 4
    assert "end_to_end" not in metrics


@pytest.mark.parametrize(
    "override, message",
    [
        ("experiment.gd.steps=0", "experiment.gd.steps must be >= 1, got 0"),
        ("experiment.em.tol=-1", "experiment.em.tol must be >= 0, got -1.0"),
        ("experiment.tracking_seeds=0", "experiment.tracking_seeds must be >= 1, got 0"),
        ("experiment.motion_fit.batch=0", "experiment.motion_fit.batch must be >= 1, got 0"),
        (
            "experiment.end_to_end.beam_stride=0",
            "experiment.end_to_end.beam_stride must be >= 1, got 0",
        ),
        (
            "experiment.start_beam.max_range=3.0",
            "experiment.start_beam.max_range must equal experiment.true_beam.max_range (15.0), "
            "got 3.0",
        ),
        ("experiment.gd.nope=1", "unknown config key 'experiment.gd.nope'; known: steps, "),
    ],
)
def test_calibrate_beam_bad_values_raise_one_line(override, message):
    with pytest.raises(ConfigError) as info:
        compose_config(["experiment=calibrate_beam", override])
    assert str(info.value).startswith(message) and "\n" not in str(info.value)


def test_calibrate_beam_bad_models_raise_one_line(tmp_path):
    from experiments import calibration

    cfg = compose_config(["experiment=calibrate_beam", "experiment.start_beam.sigma_hit=-1"])
    with pytest.raises(ConfigError) as info:
        calibration.calibrate_beam_experiment(cfg, common.Outputs(str(tmp_path / "x")))
    assert str(info.value).startswith("experiment.start_beam: beam model sigma_hit must be")
    assert "\n" not in str(info.value)
