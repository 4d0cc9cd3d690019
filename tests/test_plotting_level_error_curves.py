"""jaxloc.plotting.plot_level_error_curves (Agg backend): one panel per level, each curve
the mean over runs of the NumPy position errors (an estimator without a level axis the
same in every panel); a short styles list, missing levels or no panel raise."""

import numpy as np
import pytest
from matplotlib.colors import to_hex

from jaxloc import plotting


def test_each_panel_holds_the_mean_errors_of_its_level(tmp_path, monkeypatch):
    figures = []
    monkeypatch.setattr(plotting, "save_figure", lambda fig, path: figures.append(fig))
    rng = np.random.default_rng(0)
    truth = rng.normal(size=(3, 6, 3))
    per_level = truth + rng.normal(scale=0.1, size=(2, 3, 6, 3))  # [L, B, T, 3]
    estimates = {"filter": per_level, "odometry only": truth + 0.5}  # [B, T, 3]
    times = np.arange(6) * 0.5
    plotting.plot_level_error_curves(
        str(tmp_path / "errors.png"), times, truth, estimates, ["0 %", "50 %"], ("C0-", "C1--"),
        hline=(0.3, "paper"),
    )  # fmt: skip
    panels = figures[0].axes
    assert [ax.get_xlabel() for ax in panels] == ["0 %", "50 %"]
    odometry = np.full(6, np.hypot(0.5, 0.5))
    for level, ax in enumerate(panels):
        delta = per_level[level] - truth
        mean_error = np.hypot(delta[..., 0], delta[..., 1]).mean(axis=0)  # over the runs
        np.testing.assert_array_equal(ax.lines[0].get_xdata(), times)
        np.testing.assert_allclose(ax.lines[0].get_ydata(), mean_error, rtol=1e-12)
        np.testing.assert_allclose(ax.lines[1].get_ydata(), odometry, rtol=1e-12)
        assert to_hex(ax.lines[0].get_color()) == to_hex("C0")  # the styles, in order
        assert ax.lines[1].get_linestyle() == "--"
        assert list(ax.lines[2].get_ydata()) == [0.3, 0.3] and ax.get_yscale() == "log"
        labels = [text.get_text() for text in ax.get_legend().get_texts()]
        assert labels == ["filter", "odometry only", "paper"]


def test_short_styles_missing_levels_and_no_panel_raise(tmp_path):
    truth = np.zeros((3, 6, 3))
    estimates = {"filter": np.ones((2, 3, 6, 3)), "odometry only": truth + 0.5}
    path, times = str(tmp_path / "errors.png"), np.arange(6)
    with pytest.raises(ValueError, match="styles must give a format per estimator"):
        plotting.plot_level_error_curves(path, times, truth, estimates, ["0 %", "50 %"], ["C0-"])
    with pytest.raises(
        ValueError, match=r"estimates\['filter'\] must be \[L, B, T, 3\] with L = 3"
    ):
        plotting.plot_level_error_curves(path, times, truth, estimates, ["0", "1", "2"])
    with pytest.raises(ValueError, match="xlabels must name at least one level"):
        plotting.plot_level_error_curves(path, times, truth, estimates, [])
