"""The figures added for the panorama-scene experiments write a PNG and draw what they
are given (bars per series and group, one line per track)."""

import jax
import numpy as np

from jaxloc import plotting, sim


def _is_png(path) -> bool:
    with open(path, "rb") as handle:
        return handle.read(8) == b"\x89PNG\r\n\x1a\n"


def test_success_bars_masked_image_and_histograms(tmp_path):
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3)
    series = {
        "raw": ([0.8, 0.4], [[0.7, 0.9], [0.3, 0.5]], "tab:gray"),
        "normalized": ([0.9, 0.6], [[0.8, 0.95], [0.5, 0.7]], "tab:blue"),
    }
    plotting.success_bars(axes[0], ["indoor", "outdoor"], series, reference={0: [0.78, 0.8]})
    assert len(axes[0].patches) == 4 and len(axes[0].lines) >= 2
    image = np.full((8, 8, 3), 200, np.uint8)
    mask = np.zeros((8, 8), bool)
    mask[2:6, 2:6] = True
    plotting.show_masked_image(axes[1], image, mask, "pair")
    shown = axes[1].images[0].get_array()
    assert np.isclose(shown[0, 0, 0], 0.4 * 200 / 255 + 0.3) and np.isclose(
        shown[3, 3, 0], 200 / 255
    )
    bands = np.zeros((3, 16))
    bands[:, 4:8] = 0.25
    plotting.band_histograms(axes[2], {"reference": (bands, 0.35), "query": (bands, 1.0)})
    assert len(axes[2].lines) == 6 and axes[2].get_xlim() == (0.0, 12.0)
    plotting.save_figure(fig, str(tmp_path / "panels.png"))
    assert _is_png(tmp_path / "panels.png")


def test_scene_trajectories(tmp_path):
    scene = sim.building_world(jax.random.key(0), num_regions=2, regions_per_row=2)
    truth = np.stack([np.linspace(5, 20, 10), np.full(10, 5.0), np.zeros(10)], axis=1)
    path = str(tmp_path / "tracks.png")
    plotting.plot_scene_trajectories(path, scene, truth, truth + 0.5, {"MCL": truth - 0.5}, truth)
    assert _is_png(path)
