"""experiment=blaer2002 end to end at tiny sizes (metrics keys, value ranges, the plot),
the superstructure bitmap, and one-line errors for bad config values."""

import json
import math
import os

import numpy as np
import pytest

from experiments.blaer2002 import blaer2002_experiment
from experiments.common import Outputs
from experiments.config import EXPERIMENTS, ConfigError, compose_config
from jaxloc.vision import OmniCamera, superstructure_bitmap

# 4 rooms and 2 campus blocks, 4 references and 3 queries per region, 48-pixel omni
# images from 12 x 64 panoramas, chunks of 8 images.
TINY = [
    "experiment=blaer2002",
    "progress=false",
    "experiment.camera.image_size=48",
    "experiment.camera.outer_radius=23.0",
    "experiment.camera.body_radius=3.0",
    "experiment.camera.panorama_height=12",
    "experiment.camera.panorama_width=64",
    "experiment.render_batch_size=8",
    "experiment.feature_batch_size=8",
    "experiment.match_batch_size=4",
    "experiment.indoor.num_regions=4",
    "experiment.indoor.regions_per_row=2",
    "experiment.indoor.references_per_region=4",
    "experiment.indoor.queries_per_region=3",
    "experiment.outdoor.num_regions=2",
    "experiment.outdoor.regions_per_row=2",
    "experiment.outdoor.references_per_region=4",
    "experiment.outdoor.queries_per_region=3",
    "experiment.strength_sweep=[0.5]",
]

HEADLINE = {
    "indoor_raw_success",
    "indoor_normalized_success",
    "outdoor_raw_success",
    "outdoor_normalized_success",
    "candidate_set_hit_rate",
    "candidate_set_mean_size",
}


@pytest.mark.slow
def test_tiny_run_writes_metrics_and_plot(tmp_path):
    cfg = compose_config(TINY)
    out = Outputs(str(tmp_path))
    result = EXPERIMENTS["blaer2002"].runner(cfg, out)
    out.write_json("metrics.json", result)
    out.commit()
    assert {"metrics.json", "blaer2002.png"} <= set(os.listdir(tmp_path))
    metrics = json.load(open(tmp_path / "metrics.json"))
    assert HEADLINE <= set(metrics)
    for key in HEADLINE - {"candidate_set_mean_size"}:
        assert 0.0 <= metrics[key] <= 1.0, key
        low, high = metrics.get(f"{key}_ci95", [0.0, 1.0])
        assert 0.0 <= low <= metrics[key] <= high <= 1.0, key
    # The candidate set always holds the answer: at least 1 region, at most all 2.
    assert 1.0 <= metrics["candidate_set_mean_size"] <= 2.0
    assert metrics["candidate_set_hit_rate"] >= metrics["outdoor_normalized_success"]
    for name, regions, queries in (("indoor", 4, 12), ("outdoor", 2, 6)):
        world = metrics[name]
        assert world["num_regions"] == regions and world["num_queries"] == queries
        assert world["num_references"] == 4 * regions
        assert 0 < world["mask_pixels"] < 48 * 48
        rows = world["table"]
        assert {(r["feature"], r["distance"]) for r in rows} == {
            (f, d) for f in ("raw", "normalized") for d in ("l1", "chi_square", "jeffrey")
        }
        for row in rows:
            assert row["successes"] == round(row["success"] * queries)
            assert sum(row["candidate_set_size_counts"]) == queries
        l1 = [r for r in rows if r["distance"] == "l1"]
        for row in l1:
            confusion = np.asarray(row["confusion"])
            assert confusion.shape == (regions, regions)
            assert confusion.sum() == queries and np.trace(confusion) == row["successes"]
        assert world["table"][0]["success"] == metrics[f"{name}_raw_success"]
    conditions = [r["condition"] for r in metrics["outdoor"]["ablation"]]
    assert set(conditions) == {
        "no_change",
        "sun_moved",
        "sun_gain_shadows",
        "sun_and_lighting",
        "full",
        "strength_0.5",
    }
    assert len(conditions) == 6 * 2  # both features per condition
    assert metrics["outdoor"]["perturbation"]["sun_shift_deg"] == 90.0
    assert math.isfinite(metrics["wall_time_s"])


def test_superstructure_bitmap_blocks_the_wedges():
    camera = OmniCamera.create(
        cx=15.5, cy=15.5, inner_radius=2.0, outer_radius=15.0, image_height=32, image_width=32
    )
    blocked = superstructure_bitmap(camera, [(180.0, 20.0)])
    assert blocked[16, 2] and blocked[15, 5]  # behind: left of the centre (x < cx)
    assert not blocked[16, 29] and not blocked[2, 16] and not blocked[29, 16]
    strut = superstructure_bitmap(camera, [(90.0, 6.0)])
    assert strut[3, 15] and strut[3, 16] and not strut[28, 15]  # 90 deg: up in the image


@pytest.mark.parametrize(
    "override, message",
    [
        (
            "experiment.outdoor.references_per_region=0",
            "experiment.outdoor.references_per_region must be >= 1, got 0",
        ),
        (
            "experiment.indoor.noise_std=-0.1",
            "experiment.indoor.noise_std must be in [0, 0.5], got -0.1",
        ),
        (
            "experiment.outdoor.people_rate=1.5",
            "experiment.outdoor.people_rate must be in [0, 1], got 1.5",
        ),
        (
            "experiment.outdoor.people_fraction=[0.3,0.1]",
            "experiment.outdoor.people_fraction must be [min, max] with min <= max, got [0.3, 0.1]",
        ),
        ("experiment.margin=-0.1", "experiment.margin must be in [0, 10], got -0.1"),
        ("experiment.bins=512", "experiment.bins must be in [1, 256], got 512"),
        (
            "experiment.outdoor.inner_mask_elevation_deg=80.0",
            "experiment.outdoor.inner_mask_elevation_deg must be in [-15, 60], got 80.0",
        ),
        ("experiment.ablation=maybe", "experiment.ablation must be true or false, got 'maybe'"),
        (
            "experiment.strength_sweep=[0.5,-1.0]",
            "experiment.strength_sweep[1] must be in [0, 4], got -1.0",
        ),
        ("experiment.indoor.num_regions=1", "experiment.indoor.num_regions must be >= 2, got 1"),
        (
            "experiment.indoor.uniform_decor=maybe",
            "experiment.indoor.uniform_decor must be true or false, got 'maybe'",
        ),
        ("experiment.indoor.wall_hues=0", "experiment.indoor.wall_hues must be >= 1, got 0"),
        (
            "experiment.camera.image_size=abc",
            "experiment.camera.image_size must be an integer, got 'abc'",
        ),
    ],
)
def test_bad_config_raises_one_line(override, message):
    with pytest.raises(ConfigError) as info:
        compose_config([*TINY, override])
    assert str(info.value) == message


@pytest.mark.parametrize(
    "override, message",
    [
        (
            "experiment.camera.outer_radius=100.0",
            "experiment.camera: outer_radius must be <= image_size / 2 = 24.0 (the mirror fits "
            "in the image), got 100.0",
        ),
        (
            "experiment.camera.body_radius=90.0",
            "experiment.camera: body_radius must be < outer_radius (23.0), got 90.0",
        ),
        (
            "experiment.camera.superstructure_wedges=[[0.0]]",
            "experiment.camera: superstructure_wedges[0] must be [bearing_deg, width_deg], "
            "got [0.0]",
        ),
        (
            "experiment.camera.superstructure_wedges=[[0.0,200.0]]",
            "experiment.camera: superstructure_wedges[0][1] (width_deg) must be a number in "
            "(0, 180], got 200.0",
        ),
        (
            "experiment.camera.superstructure_wedges=[[400.0,10.0]]",
            "experiment.camera: superstructure_wedges[0][0] (bearing_deg) must be a number in "
            "[-360, 360], got 400.0",
        ),
        (
            "experiment.indoor.wall_hues=null",
            "experiment.indoor: uniform_decor=True needs num_hues (the decor is shared per hue)",
        ),
    ],
)
def test_model_checks_become_one_line_config_errors(tmp_path, override, message):
    # The rig's and the world builder's own checks, raised when the run builds them.
    cfg = compose_config([*TINY, override])
    with pytest.raises(ConfigError) as info:
        blaer2002_experiment(cfg, Outputs(str(tmp_path / "out")))
    assert str(info.value) == message


def test_unknown_key_names_the_known_ones():
    with pytest.raises(ConfigError) as info:
        compose_config([*TINY, "experiment.nope=1"])
    assert str(info.value).startswith("unknown config key 'experiment.nope'; known: name, camera")
    assert "\n" not in str(info.value)


@pytest.mark.slow
def test_sampling_errors_become_config_errors(tmp_path):
    # No point of a 5 x 4 m room is 3 m from every wall: the sampler's ValueError, one line.
    cfg = compose_config([*TINY, "experiment.indoor.clearance=3.0"])
    with pytest.raises(ConfigError) as info:
        blaer2002_experiment(cfg, Outputs(str(tmp_path / "out")))
    message = str(info.value)
    assert (
        message.startswith("experiment.indoor.clearance: no free position") and "\n" not in message
    )
