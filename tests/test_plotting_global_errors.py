"""jaxloc.plotting.plot_global_errors and plot_odometry_paths (Agg backend): the figures
hold the NumPy errors and the paths they are given, and are written."""

import numpy as np

from jaxloc import plotting, sim


def _saved(monkeypatch):
    """The figures passed to save_figure, which still writes them."""
    figures, save = [], plotting.save_figure
    monkeypatch.setattr(plotting, "save_figure", lambda f, p: (figures.append(f), save(f, p)))
    return figures


def test_plot_global_errors_draws_each_seeds_errors_and_the_tolerances(tmp_path, monkeypatch):
    figures = _saved(monkeypatch)
    reference = np.cumsum(np.full((30, 3), 0.1), axis=0)
    estimates = np.stack([reference + 0.05, reference + np.array([2.0, 0.0, 1.0])])
    path = tmp_path / "errors.png"
    plotting.plot_global_errors(estimates, reference, str(path), "two seeds")
    assert path.stat().st_size > 1000
    position_axis, heading_axis = figures[0].axes
    delta = estimates - reference[None]
    for seed in range(2):  # NumPy: |dx, dy| (drawn at >= 1 mm) and |wrap(dtheta)| in degrees
        position = np.maximum(np.hypot(delta[seed, :, 0], delta[seed, :, 1]), 1e-3)
        heading = np.degrees(np.abs(np.angle(np.exp(1j * delta[seed, :, 2]))))
        np.testing.assert_allclose(position_axis.lines[seed].get_ydata(), position, atol=1e-5)
        np.testing.assert_allclose(heading_axis.lines[seed].get_ydata(), heading, atol=1e-3)
    assert list(position_axis.lines[2].get_ydata()) == [0.5, 0.5]  # the success tolerances
    assert list(heading_axis.lines[2].get_ydata()) == [10.0, 10.0]
    legend = [text.get_text() for text in position_axis.get_legend().get_texts()]
    assert legend == ["seed 0", "seed 1", "success within 0.5 m"]
    assert position_axis.get_title() == "two seeds" and position_axis.get_yscale() == "log"


def test_plot_odometry_paths_draws_the_reference_and_each_path(tmp_path, monkeypatch):
    figures = _saved(monkeypatch)
    truth = np.stack([np.linspace(1.0, 8.0, 20), np.full(20, 2.0), np.zeros(20)], axis=1)
    paths = {"laser": truth + 0.05, "wheel": truth * 1.1}
    grid = sim.corridor_grid(10.0, 4.0, 0.1)
    plotting.plot_odometry_paths(str(tmp_path / "paths.png"), truth, paths, grid, "drive")
    (ax,) = figures[0].axes
    np.testing.assert_array_equal(ax.lines[0].get_xydata(), truth[:, :2])
    np.testing.assert_array_equal(ax.lines[1].get_xydata(), truth[:1, :2])  # the start
    for line, poses in zip(ax.lines[2:], paths.values(), strict=True):
        np.testing.assert_array_equal(line.get_xydata(), poses[:, :2])
    assert [t.get_text() for t in ax.get_legend().get_texts()] == [
        "corrected poses",
        "laser",
        "wheel",
    ]
    np.testing.assert_allclose(ax.images[0].get_extent(), np.asarray(grid.extent))
    assert ax.get_title() == "drive" and (tmp_path / "paths.png").stat().st_size > 1000
