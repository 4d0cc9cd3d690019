"""``experiment=calibrate_carmen``: config errors and one tiny end-to-end run on real logs."""

import json
import os

import numpy as np
import pytest
from omegaconf import OmegaConf

from experiments import calibrate_carmen
from experiments.bench import baselines
from experiments.common import Outputs, build_models, load_carmen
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


@pytest.mark.slow
def test_a_window_longer_than_a_training_log_stops_before_any_fit(tmp_path, data_dir):
    cfg = compose_config([*TINY, "experiment.filter_fit.window=5000", f"data_root={data_dir}"])
    out = Outputs(str(tmp_path))
    with pytest.raises(ConfigError) as info:
        calibrate_carmen.calibrate_carmen_experiment(cfg, out)
    out.discard()
    assert str(info.value) == (
        "experiment.filter_fit.window must be <= 908 (intel has 910 scans), got 5000"
    )


@pytest.mark.slow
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
    threshold = metrics["summary"]["tracked_threshold_diverged_fraction"]
    for name, values in per_set.items():
        # Per set, the seeds combined: the median RMSE, the mean diverged fraction.
        seeds = 1 if name in ("em_beam", "gd_beam") else 2
        assert values["steps"] == 20 and values["seeds"] == seeds
        assert len(values["position_rmse_m_per_seed"]) == seeds
        assert values["position_rmse_m"] == pytest.approx(
            np.median(values["position_rmse_m_per_seed"]), rel=1e-12
        )
        per_seed = values["diverged_fraction_per_seed"]
        assert values["diverged_fraction"] == pytest.approx(np.mean(per_seed), rel=1e-12)
        assert values["tracked_seeds"] == sum(d < threshold for d in per_seed)
        # The one held-out log's summary is that log's numbers.
        summary = metrics["summary"][name]
        assert summary["heldout_logs"] == 1 and summary["heldout_runs"] == seeds
        assert summary["heldout_tracked_runs"] == values["tracked_seeds"]
        assert summary["heldout_tracked_logs"] == int(values["diverged_fraction"] < threshold)
        assert summary["heldout_median_rmse_m"] == values["position_rmse_m"]
        assert summary["heldout_mean_diverged_fraction"] == values["diverged_fraction"]
    assert set(metrics["summary"]) - {
        "tracked_by_all_sets",
        "tracked_threshold_diverged_fraction",
    } == set(TINY_SETS)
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
    assert metrics["gd_iterations"] == 10
    # EM never increases the likelihood's NLL; it reports its last value.
    history = metrics["em_nll_history"]
    assert len(history) == metrics["em_iterations"] and 1 <= len(history) <= 5
    assert np.all(np.diff(history) <= 1e-6) and metrics["em_final_nll"] == history[-1]
    assert metrics["gd_beats_em"] == (metrics["gd_final_nll"] <= metrics["em_final_nll"])
    # The beam NLLs (nats per beam, untempered) recomputed in NumPy from the parameters
    # the run reports, on the same training beams: the start model and EM's fit.
    logs = {name: load_carmen(cfg, name) for name in ("intel", "csail")}
    start = OmegaConf.to_container(cfg.experiment.start_beam, resolve=True)
    start_beam = calibrate_carmen.BeamModel.create(**start, max_range=cfg.experiment.beam_max_range)
    data = calibrate_carmen.training_data(cfg, logs, start_beam, build_models(cfg)[1])
    ranges, expected, mask = (np.asarray(x) for x in data["beam"])
    assert data["scans_per_log"] == metrics["train_scans_per_log"] == {"intel": 30, "csail": 30}
    assert int(mask.sum()) == metrics["train_beams"]
    for name, key in (("start_beam", "start_nll"), ("em_beam", "em_final_nll")):
        nll = numpy_beam_nll(metrics["fitted"][name], start["max_width"], ranges, expected, mask)
        assert nll == pytest.approx(metrics[key], rel=1e-4, abs=1e-5), name
    assert metrics["em_final_nll"] < metrics["start_nll"] - 0.1  # EM did fit the beams


def numpy_beam_nll(params: dict, max_width: float, ranges, expected, mask) -> float:
    """The mean negative log density of the masked beams under the beam mixture with the
    readable ``params`` (the benchmarks' NumPy beam density)."""
    weights = [params[k] for k in ("z_hit", "z_short", "z_max", "z_rand")]
    beam = baselines.BeamParams(
        log_w=np.log(np.asarray(weights, np.float32)),
        sigma=np.float32(params["sigma_hit"]),
        lam=np.float32(params["lambda_short"]),
        max_range=params["max_range"],
        max_width=max_width,
        temperature=np.float32(1.0),
    )
    log_density = baselines.np_beam_log_density(beam, ranges, expected)
    return -float(np.mean(log_density[mask], dtype=np.float64))
