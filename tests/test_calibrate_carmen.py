"""``experiment=calibrate_carmen``: config errors and one tiny end-to-end run on real logs."""

import json
import os

import numpy as np
import pytest

from experiments import calibrate_carmen
from experiments.common import Outputs
from experiments.config import ConfigError, compose_config

# Small enough for a few tens of seconds: few particles and beams (fewer than 1,024 rays
# per step keeps the ray caster's simple path), few scans and optimiser steps.
TINY = [
    "experiment=calibrate_carmen",
    "progress=false",
    # Two training logs, so that the worst-log loss differs from the mean.
    "experiment.train_datasets=[intel,csail]",
    "experiment.eval_datasets=[freiburg-101]",
    "experiment.dev_eval_datasets=[]",
    "experiment.max_train_scans=30",
    "experiment.max_eval_scans=20",
    "experiment.gd_steps=10",
    "experiment.em_iterations=5",
    "experiment.beam_num_particles=16",
    "experiment.filter_fit.steps=2",
    "experiment.eval_seeds=2",
    "experiment.filter_fit.window=10",
    "experiment.filter_fit.num_particles=16",
    "num_particles=64",
    "max_beams=20",
    "chunk_size=20",
    # Every code path of the sets left out runs in these: the tracking loss, learned
    # temperature and corrupted windows in mixed_e2e_likelihood_field, the evidence loss
    # in evidence_motion and its worst-log variant (fewer compiles).
    "experiment.sets=[default,em_beam,gd_beam,gd_likelihood_field,"
    "mixed_e2e_likelihood_field,evidence_motion,dro_evidence_motion]",
]
TINY_SETS = (
    "default",
    "em_beam",
    "gd_beam",
    "gd_likelihood_field",
    "mixed_e2e_likelihood_field",
    "evidence_motion",
    "dro_evidence_motion",
)


DEVELOPMENT = "intel, aces, csail"
HELD_OUT = (
    "freiburg-079, freiburg-101, orebro, fhw, edmonton, belgioioso, acapulco, "
    "infinite-corridor, freiburg-campus"
)
ALL_SETS = ", ".join(calibrate_carmen.SETS)


@pytest.mark.parametrize(
    "overrides, message",
    [
        (
            ["experiment.train_datasets=[intel,fhw]"],
            f"experiment.train_datasets[1] must be one of {DEVELOPMENT}, got 'fhw'",
        ),
        (
            ["experiment.train_datasets=[freiburg-079]"],
            f"experiment.train_datasets[0] must be one of {DEVELOPMENT}, got 'freiburg-079'",
        ),
        (
            ["experiment.eval_datasets=[atlantis]"],
            f"experiment.eval_datasets[0] must be one of {HELD_OUT}, got 'atlantis'",
        ),
        (
            ["experiment.eval_datasets=[intel]"],
            f"experiment.eval_datasets[0] must be one of {HELD_OUT}, got 'intel'",
        ),
        (
            ["experiment.eval_datasets=[]"],
            "experiment.eval_datasets must name at least one log, got []",
        ),
        (
            ["experiment.dev_eval_datasets=[orebro]"],
            f"experiment.dev_eval_datasets[0] must be one of {DEVELOPMENT}, got 'orebro'",
        ),
        (
            ["experiment.train_datasets=[intel,intel]"],
            "experiment.train_datasets must not repeat a log, got ['intel', 'intel']",
        ),
        (["experiment.gd_steps=0"], "experiment.gd_steps must be >= 1, got 0"),
        (
            ["experiment.filter_fit.soft_alpha=2.0"],
            "experiment.filter_fit.soft_alpha must be in (0, 1], got 2.0",
        ),
        (
            ["experiment.filter_fit.robust_odometry_noise=0"],
            "experiment.filter_fit.robust_odometry_noise must be > 0, got 0.0",
        ),
        (
            ["experiment.filter_fit.mixed_odometry_noise=[]"],
            "experiment.filter_fit.mixed_odometry_noise must have at least 1 entries, got []",
        ),
        (
            ["experiment.filter_fit.mixed_odometry_noise=[0.0,-1.0]"],
            "experiment.filter_fit.mixed_odometry_noise[1] must be >= 0, got -1.0",
        ),
        (
            ["experiment.sets=[gd_beam]"],
            "experiment.sets must be null or include default, got ['gd_beam']",
        ),
        (["experiment.sets=[]"], "experiment.sets must be null or include default, got []"),
        (
            ["experiment.sets=[default,magic]"],
            f"experiment.sets[1] must be one of {ALL_SETS}, got 'magic'",
        ),
        (["experiment.max_train_scans=-5"], "experiment.max_train_scans must be >= 1, got -5"),
        (["experiment.beam_max_range=-1"], "experiment.beam_max_range must be > 0, got -1.0"),
        (["experiment.max_eval_scans=1"], "experiment.max_eval_scans must be >= 2, got 1"),
        (["experiment.em_tol=-1"], "experiment.em_tol must be >= 0, got -1.0"),
        (["experiment.temperature=abc"], "experiment.temperature must be a number, got 'abc'"),
        (["experiment.train_datasets=null"], "experiment.train_datasets must not be null"),
    ],
)
def test_bad_config_raises_one_line(overrides, message):
    with pytest.raises(ConfigError) as info:
        compose_config(["experiment=calibrate_carmen", *overrides])
    assert str(info.value) == message


def test_bad_start_beam_stops_the_runner_before_any_data(tmp_path):
    cfg = compose_config(
        ["experiment=calibrate_carmen", "experiment.start_beam.z_hit=0.5", "data_root=/nowhere"]
    )
    out = Outputs(str(tmp_path))
    with pytest.raises(ConfigError) as info:
        calibrate_carmen.calibrate_carmen_experiment(cfg, out)
    out.discard()
    assert str(info.value) == (
        "experiment.start_beam: beam model: mixture weights (hit, short, max, rand) must sum "
        "to 1, got [0.5, 0.1, 0.05, 0.05] (sum 0.7000)"
    )


def test_default_config_is_valid_and_keeps_the_roles_apart():
    assert set(calibrate_carmen.DEVELOPMENT_LOGS).isdisjoint(calibrate_carmen.HELD_OUT_LOGS)
    exp = compose_config(["experiment=calibrate_carmen"]).experiment
    assert calibrate_carmen._names(exp.train_datasets) == ["intel", "aces", "csail"]
    assert calibrate_carmen._names(exp.eval_datasets) == list(calibrate_carmen.HELD_OUT_LOGS)
    assert calibrate_carmen._names(exp.dev_eval_datasets) == ["intel", "aces", "csail"]
    assert exp.temperature == pytest.approx(0.3) and exp.sets is None
    # Overrides that worked before the typed config still do.
    exp = compose_config(
        [
            "experiment=calibrate_carmen",
            "experiment.sets=[mixed_e2e_likelihood_field,default]",
            "experiment.dev_eval_datasets=[]",
            "experiment.max_eval_scans=null",
            "experiment.gd_learning_rate=1",
        ]
    ).experiment
    assert calibrate_carmen._names(exp.sets) == ["mixed_e2e_likelihood_field", "default"]
    assert list(exp.dev_eval_datasets) == [] and exp.max_eval_scans is None
    assert exp.gd_learning_rate == 1.0 and isinstance(exp.gd_learning_rate, float)
    assert set(calibrate_carmen.SETS) == {
        "default",
        "em_beam",
        "gd_beam",
        "gd_likelihood_field",
    } | set(calibrate_carmen.THROUGH_FILTER)


def test_a_window_longer_than_a_training_log_stops_before_any_fit(tmp_path, data_dir):
    cfg = compose_config([*TINY, "experiment.filter_fit.window=5000", f"data_root={data_dir}"])
    out = Outputs(str(tmp_path))
    with pytest.raises(ConfigError) as info:
        calibrate_carmen.calibrate_carmen_experiment(cfg, out)
    out.discard()
    assert str(info.value) == (
        "experiment.filter_fit.window must be <= 908 (intel has 910 scans), got 5000"
    )


def test_tiny_end_to_end_run(tmp_path, data_dir):
    cfg = compose_config([*TINY, f"data_root={data_dir}"])
    out = Outputs(str(tmp_path))
    result = calibrate_carmen.calibrate_carmen_experiment(cfg, out)
    out.write_json("metrics.json", result)
    out.commit()
    assert {"metrics.json", "heldout_rmse.png"} <= set(os.listdir(tmp_path))
    # Strict JSON: no NaN / Infinity literals.
    metrics = json.loads(
        open(tmp_path / "metrics.json").read(),
        parse_constant=lambda c: pytest.fail(f"non-finite {c} in metrics.json"),
    )
    for key in (
        "heldout",
        "dev",
        "fitted",
        "summary",
        "gd_final_nll",
        "em_final_nll",
        "gd_wall_time_s",
        "em_wall_time_s",
        "em_iterations",
        "gd_iterations",
        "tracking_settings",
    ):
        assert key in metrics, key
    assert list(metrics["heldout"]) == ["freiburg-101"] and metrics["dev"] == {}
    per_set = metrics["heldout"]["freiburg-101"]
    assert set(per_set) == set(TINY_SETS) and metrics["sets"] == list(TINY_SETS)
    for values in per_set.values():
        assert values["steps"] == 20
        assert values["position_rmse_m"] >= 0.0 and 0.0 <= values["diverged_fraction"] <= 1.0
        assert values["wall_time_s"] >= 0.0
    assert set(metrics["summary"]) - {
        "tracked_by_all_sets",
        "tracked_threshold_diverged_fraction",
    } == set(TINY_SETS)
    for name in TINY_SETS:
        assert 0 <= metrics["summary"][name]["heldout_tracked_logs"] <= 1
        assert 0.0 <= metrics["summary"][name]["heldout_mean_diverged_fraction"] <= 1.0
    assert metrics["tracking_settings"]["em_beam"]["num_particles"] == 16
    assert metrics["tracking_settings"]["default"]["num_particles"] == 64
    for name, params in metrics["fitted"].items():
        keys = (
            ("z_hit", "z_short", "z_max", "z_rand") if "z_short" in params else ("z_hit", "z_rand")
        )
        weights = np.array([params[k] for k in keys])
        assert np.all(weights >= 0.0) and abs(weights.sum() - 1.0) < 1e-5, name
        if name in calibrate_carmen.LEARNED_TEMPERATURE_SETS:
            # Learned (Tempered) from the hand-tuned start, a few Adam steps away.
            assert 0.1 < params["temperature"] < 1.0, name
            assert metrics[name]["learn_temperature"] is True, name
        else:
            assert params["temperature"] == pytest.approx(0.3), name
    assert metrics["mixed_e2e_likelihood_field"]["odometry_noise"] == [0.0, 1.0]
    assert "robust_e2e_likelihood_field" not in metrics["fitted"]
    # evidence_motion: the default field with learned alphas (a few steps from 0.05).
    learned = metrics["fitted"]["evidence_motion"]
    assert learned["sigma"] == pytest.approx(metrics["fitted"]["default"]["sigma"])
    assert len(learned["alphas"]) == 4 and all(0.0 < a < 0.2 for a in learned["alphas"])
    # ...and they did move: with the field read at the nearest cell the evidence had no
    # gradient in the particle poses and the alphas stayed at their start exactly.
    assert max(abs(a - 0.05) for a in learned["alphas"]) > 1e-4
    assert metrics["tracking_settings"]["evidence_motion"]["alphas"] == learned["alphas"]
    assert metrics["evidence_motion"]["learn_motion"] is True
    # The worst-log loss at the start (same parameters, windows and key as
    # evidence_motion) is the larger of two per-log values, so above their mean.
    dro = metrics["dro_evidence_motion"]
    assert dro["worst_log"] is True
    assert dro["start_loss"] > metrics["evidence_motion"]["start_loss"] + 1e-3
    assert metrics["fitted"]["dro_evidence_motion"]["alphas"] != learned["alphas"]
    assert metrics["evidence_motion"]["worst_log"] is False
    assert 1 <= metrics["em_iterations"] <= 5 and metrics["gd_iterations"] == 10
    assert np.isfinite(metrics["gd_final_nll"]) and np.isfinite(metrics["em_final_nll"])
