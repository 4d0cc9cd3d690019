"""jaxloc.plotting helpers of the region-recognition figure: the success groups picked
from a table, the reference / query panels, and the figure written from them (Agg): its
success bars, greyed images, histograms and candidate-set bars are the inputs'."""

import os

import numpy as np
import pytest

from jaxloc import metrics, plotting
from jaxloc.vision import OmniCamera, panorama_to_omni_uint8


def _rows():
    rows = []
    for condition, success in (("full", 0.4), ("no_change", 0.9), ("strength_0.5", 0.6)):
        for feature in ("raw", "normalized"):
            for distance in ("l1", "jeffrey"):
                row = metrics.region_success_summary([0, 1], [[1, 0], [1, 1]], [0, 0], 2)
                row["success"] = success + (distance == "jeffrey") * 0.05
                rows.append(
                    {"condition": condition, "feature": feature, "distance": distance, **row}
                )
    return rows


def test_groups_follow_the_label_order_and_skip_missing_conditions():
    rows = _rows()
    groups = plotting.region_success_groups(rows, plotting.REVISIT_CONDITION_LABELS, ["raw"])
    # Only the conditions the table holds, in the labels' order (no_change before full).
    assert list(groups) == ["no change", "+ people\n(full)"]
    assert groups["no change"]["raw"] is rows[4]  # no_change, raw, l1
    assert groups["+ people\n(full)"]["raw"]["success"] == 0.4
    jeffrey = plotting.region_success_groups(
        rows, {"strength_0.5": "s"}, ["raw", "normalized"], distance="jeffrey"
    )
    assert jeffrey == {"s": {"raw": rows[9], "normalized": rows[11]}}


@pytest.mark.slow
def test_pair_panels_and_the_figure(tmp_path, monkeypatch):
    camera = OmniCamera.create(11.5, 11.5, 2.0, 11.0, 24, 24, 6, 48)
    rng = np.random.default_rng(0)
    views = rng.uniform(size=(2, 6, 48, 3))
    bands = {kind: tuple(rng.dirichlet(np.ones(16), size=(2, 3))) for kind in ("raw", "hue")}
    images, histograms = plotting.region_pair_panels(
        camera, views, bands, ("reference 4", "query 1, 0.5 m away"), 2, {"hue": "hue bin"}
    )
    for (image, caption), view, text in zip(
        images, views, ("reference 4", "query 1, 0.5 m away"), strict=True
    ):
        np.testing.assert_array_equal(image, panorama_to_omni_uint8(view, camera))
        assert caption == f"{text} (region 2; grey = masked)"
    assert histograms["raw"][2] == "bin" and histograms["hue"][2] == "hue bin"
    np.testing.assert_array_equal(histograms["hue"][1], bands["hue"][1])
    rows = _rows()
    groups = plotting.region_success_groups(
        rows, plotting.REVISIT_CONDITION_LABELS, ["raw", "normalized"]
    )
    path = str(tmp_path / "regions.png")
    mask = np.ones((24, 24), bool)
    mask[:4] = False
    figures, save = [], plotting.save_figure
    monkeypatch.setattr(plotting, "save_figure", lambda f, p: (figures.append(f), save(f, p)))
    plotting.plot_region_recognition(path, groups, images, mask, histograms, rows[0], 0.1)
    assert os.path.getsize(path) > 0
    bars, reference, query, raw, hue, candidates = figures[0].axes
    # One bar per group and series, series after series: no change 0.9, full 0.4.
    assert [p.get_height() for p in bars.patches] == pytest.approx([0.9, 0.4, 0.9, 0.4])
    assert [t.get_text() for t in bars.get_xticklabels()] == ["no change", "+ people\n(full)"]
    for ax, (image, caption) in zip((reference, query), images, strict=True):
        shown = np.asarray(image) / 255.0
        shown[~mask] = 0.4 * shown[~mask] + 0.3  # the masked pixels greyed
        np.testing.assert_allclose(ax.images[0].get_array(), shown, rtol=1e-12)
        assert ax.get_title() == caption
    for ax, kind in ((raw, "raw"), (hue, "hue")):  # R, G, B of the reference, then the query
        drawn = np.stack([line.get_ydata() for line in ax.lines])
        np.testing.assert_array_equal(drawn, np.concatenate(bands[kind]))
    assert hue.get_xlabel() == "hue bin"
    counts = np.array(rows[0]["candidate_set_size_counts"], float)
    assert [p.get_height() for p in candidates.patches] == pytest.approx(counts / counts.sum())
