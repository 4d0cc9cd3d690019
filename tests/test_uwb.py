"""UWB runs (jaxloc.io.librsf_epochs, jaxloc.io.load_uwb_runs), the range-model fit
(jaxloc.calibration.fit_range_model) and ``experiment=uwb`` (config and a small run)."""

import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from experiments.config import ConfigError, compose_config
from experiments.run import run_experiment
from jaxloc import calibration, io
from jaxloc.sensors import UwbRangeModel

ROOT = io.default_data_root()
HAS_DATA = os.path.isdir(os.path.join(ROOT, "uwb_librsf")) and os.path.isdir(
    os.path.join(ROOT, "uwb_lias")
)
needs_data = pytest.mark.skipif(not HAS_DATA, reason="the shared UWB data is not here")

TEXT = """\
odom2diff 0.0 0.1 0.1 0 0.0785 0 0 0
range2 0.0 2.0 0.01 0.0 0.0 105 0
odom2diff 0.128 0.2 0.3 0 0.0785 0 0 0
range2 0.1285 3.0 0.01 4.0 0.0 107 0
pseudorange2 5.0 1000002.5 0.04 0.0 0.0 A
pseudorange2 5.0 1000001.0 0.04 4.0 0.0 B
pseudorange2 5.0 2000003.0 0.04 0.0 0.0 A
pseudorange2 10.0 7.0 0.04 4.0 0.0 B
"""


def test_epochs_put_each_range_on_its_epoch_and_split_repeated_pseudoranges(tmp_path):
    path = tmp_path / "input.txt"
    path.write_text(TEXT)
    log = io.load_librsf(path)
    ranges = io.librsf_epochs(log)
    np.testing.assert_array_equal(ranges.times, [0.0, 0.128])
    assert list(ranges.anchor_ids) == ["105", "107"]
    np.testing.assert_array_equal(ranges.ranges[..., 0], [[2.0, np.nan], [np.nan, 3.0]])
    np.testing.assert_allclose(ranges.twists[1], [0.25, 0.1 / (2 * 0.0785)], rtol=1e-6)
    pseudo = io.librsf_epochs(log, "pseudorange")
    np.testing.assert_array_equal(pseudo.times, [5.0, 5.0, 10.0])  # A again at 5 s: a new epoch
    np.testing.assert_array_equal(pseudo.common, [1000001.0, 2000003.0, 7.0])
    np.testing.assert_array_equal(pseudo.ranges[..., 0],
                                  [[1.5, 0.0], [0.0, np.nan], [np.nan, 0.0]])  # fmt: skip
    with pytest.raises(ValueError, match="kind must be one of"):
        io.librsf_epochs(log, "tdoa")
    path.write_text(TEXT.replace("range2 0.1285", "range2 0.5"))
    with pytest.raises(ValueError, match="more than 0.001 s from every epoch"):
        io.librsf_epochs(io.load_librsf(path))


@needs_data
def test_the_development_runs_line_up_with_their_truth():
    (indoor,) = io.load_uwb_runs("librsf", "dev", ROOT).values()
    times, truth = io.load_librsf_truth(
        os.path.join(ROOT, "uwb_librsf", "Indoor_UWB", "Indoor_UWB_GT.txt")
    )
    assert indoor.ranges.shape == (233, 4, 1) and indoor.twists.shape == (233, 2)
    np.testing.assert_array_equal(indoor.times, times)
    np.testing.assert_array_equal(indoor.truth, truth)
    assert np.isfinite(indoor.ranges).sum() == 233  # one range per epoch
    static = io.load_uwb_runs("lias", "dev", ROOT, stride=50)
    assert list(static) == ["pos1", "pos2", "pos3", "pos4", "pos5"]
    pos3 = static["pos3"]
    assert pos3.ranges.shape[1:] == (8, 3) and pos3.twists is None
    np.testing.assert_allclose(pos3.truth[0], io.LIAS_STATIC_POSES["pos3"][:2], rtol=1e-6)
    # The tags sit at the rigid body's height: true distances within ~0.5 m of the ranges.
    pose = np.asarray(io.lias_static_poses(["pos3"]))
    expected = io.lias_link_distances(pose)[0]
    offsets = np.median(pos3.ranges, axis=0) - expected
    assert -0.05 < offsets.min() and offsets.max() < 0.45
    bad_arguments = [({"dataset": "gps"}, "unknown UWB dataset"),
                     ({"split": "test"}, "unknown split"), ({"stride": 0}, "stride")]  # fmt: skip
    for bad, message in bad_arguments:
        with pytest.raises(ValueError, match=message):
            io.load_uwb_runs(**{"dataset": "lias", "split": "dev", "root": ROOT, **bad})


def test_the_range_fit_recovers_per_link_offsets_through_outliers():
    rng = np.random.default_rng(0)
    anchors = jnp.array([[0.0, 0.0], [5.0, 0.0], [5.0, 5.0], [0.0, 5.0]])
    positions = rng.uniform(0.5, 4.5, (400, 2))
    d = np.linalg.norm(positions[:, None] - np.asarray(anchors)[None], axis=-1)[..., None]
    offsets = np.array([0.05, 0.2, 0.1, 0.3])[:, None]
    z = d + offsets + rng.normal(0, 0.03, d.shape)
    blocked = rng.random(z.shape) < 0.05
    z[blocked] += rng.uniform(0.5, 3.0, blocked.sum())
    start = UwbRangeModel.create(range_std=0.1, offset=np.zeros(4), outlier_weight=0.1)
    fit = calibration.fit_range_model(start, z, positions, anchors, optax.adam(0.02), 600)
    np.testing.assert_allclose(np.asarray(fit.params.offset), offsets[:, 0], atol=0.01)
    assert abs(float(fit.params.range_std) - 0.03) < 0.005
    assert abs(float(fit.params.outlier_weight) - 0.05) < 0.02
    assert fit.final_loss < fit.losses[0]
    with pytest.raises(ValueError, match="one epoch per pose"):
        calibration.fit_range_model(start, z[:10], positions, anchors, optax.adam(0.02), 2)
    with pytest.raises(ValueError, match="no finite range"):
        calibration.fit_range_model(start, np.full_like(z, np.nan), positions, anchors,
                                    optax.adam(0.02), 2)  # fmt: skip


def test_corrected_ranges_invert_the_models_scale_and_offset():
    model = UwbRangeModel.create(offset=np.array([[0.1, 0.2], [0.3, 0.4]]), scale=[1.1, 0.9])
    z = jnp.array([[[1.0, 2.0], [3.0, 4.0]]])
    expected = (np.asarray(z) - [[0.1, 0.2], [0.3, 0.4]]) / np.array([[1.1], [0.9]])
    np.testing.assert_allclose(model.correct(z), expected, rtol=1e-6)
    model = model.replace(log_scale=jnp.asarray(0.0))
    np.testing.assert_allclose(jax.jit(model.correct)(z[0]), expected[0] * [[1.1], [0.9]],
                               rtol=1e-6)  # fmt: skip


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["dataset=gps"], "dataset"),
        (["split=test"], "split"),
        (["experiment.lias.model.outlier_weight=1.0"], "outlier_weight"),
        (["experiment.librsf.smoother.bias=drift"], "bias"),
        (["experiment.librsf.pf.velocity_alphas=[0.1]"], "velocity_alphas"),
    ],
)
def test_config_errors_name_the_key(overrides, message):
    with pytest.raises(ConfigError, match=message):
        compose_config(["experiment=uwb", *overrides])


@needs_data
@pytest.mark.slow
def test_a_small_librsf_run_writes_every_methods_metrics(tmp_path):
    cfg = compose_config(["experiment=uwb", "num_particles=500", "progress=false",
                          "experiment.librsf.model.steps=50",
                          "experiment.librsf.smoother.iterations=5"])  # fmt: skip
    result = run_experiment(cfg, str(tmp_path))
    assert {"metrics.json", "uwb.png"} <= set(os.listdir(tmp_path))
    metrics = json.load(open(tmp_path / "metrics.json"))
    assert metrics == json.loads(json.dumps(result))
    assert set(metrics["methods"]) == {"snapshot", "pf", "smoother"}
    default = metrics["methods"][metrics["default_method"]]
    for key in ("position_rmse_m", "position_median_m", "position_p90_m"):
        assert metrics[key] == default[key]
    assert metrics["methods"]["pf"]["num_epochs"] == 233
    assert len(metrics["calibration"]) == 2  # one model per half of the run
    assert all(m["position_rmse_m"] < 1.0 for m in metrics["methods"].values())


def test_a_fit_with_several_tags_needs_the_headings():
    tags = [[-0.07, -0.14, 0.0], [0.2, 0.15, 0.0]]
    model = UwbRangeModel.create(tags=tags)
    anchors = jnp.array([[0.0, 0.0], [5.0, 0.0], [5.0, 5.0]])
    with pytest.raises(ValueError, match="heading"):  # tags are geometry: checked under jit too
        calibration.fit_range_model(model, np.ones((4, 3, 2)), np.ones((4, 2)), anchors,
                                    optax.adam(0.01), 2)  # fmt: skip
