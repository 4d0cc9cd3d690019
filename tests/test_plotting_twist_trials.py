"""jaxloc.plotting.plot_twist_trial_cdfs and plot_twist_sweeps (Agg backend), from
twist-trial results and sweep summaries of the shapes the library returns: the CDF
panels hold the empirical CDFs (a failed fix, inf, keeps a curve below 1), the sweep
panels each summary number against its setting and the calibration loss."""

import numpy as np

from jaxloc import plotting


def _summary(scale):
    errors = {"median_position_error_m": scale, "p90_position_error_m": 2 * scale}
    angles = {"median_aoa_error_deg": 3 * scale, "median_heading_error_deg": 4 * scale}
    return {
        "sar": {**errors, **angles},
        "sar_uncompensated": dict(angles),
        "baseline": {"median_aoa_error_deg": 5 * scale},
    }


def _lines(ax):
    """``{legend label: (x, y)}`` of the lines of ``ax``."""
    return {line.get_label(): (line.get_xdata(), line.get_ydata()) for line in ax.lines}


def test_the_cdf_panels_hold_the_empirical_cdfs(tmp_path, monkeypatch):
    figures = []
    monkeypatch.setattr(plotting, "save_figure", lambda fig, path: figures.append(fig))
    rng = np.random.default_rng(0)
    trials = {
        "sar": {
            "aoa_error": rng.uniform(0, 0.1, 8),
            "position_error": rng.uniform(0, 1, 8),
            "top_position_error": np.append(rng.uniform(0, 2, 7), np.inf),
        },
        "sar_uncompensated": {"aoa_error": rng.uniform(0, 0.3, 8)},
        "baseline": {"aoa_error": rng.uniform(0, 0.5, 8), "position_error": rng.uniform(0, 3, 8)},
    }
    plotting.plot_twist_trial_cdfs(str(tmp_path / "cdf.png"), trials, "twists")
    aoa, position = (_lines(ax) for ax in figures[0].axes)
    expected_aoa = {
        "SAR (twist), top peak": trials["sar"]["aoa_error"],
        "SAR, no drift compensation": trials["sar_uncompensated"]["aoa_error"],
        "2-antenna phase difference": trials["baseline"]["aoa_error"],
    }
    assert list(aoa) == list(expected_aoa)
    steps = np.arange(1, 9) / 8  # F(e) = #{errors <= e} / 8
    for label, radians in expected_aoa.items():
        np.testing.assert_allclose(aoa[label][0], np.sort(np.degrees(radians)), rtol=1e-12)
        np.testing.assert_array_equal(aoa[label][1], steps)
    top = position["SAR, top peaks only"]
    np.testing.assert_array_equal(top[0], np.sort(trials["sar"]["top_position_error"][:7]))
    np.testing.assert_array_equal(top[1], steps[:7])  # ends at 7/8: the failed fix
    baseline = position["2-antenna baseline (mirror candidates)"][0]
    np.testing.assert_array_equal(baseline, np.sort(trials["baseline"]["position_error"]))
    assert figures[0].axes[0].get_xlabel() == "AoA error (deg)"
    assert figures[0].get_suptitle() == "twists"


def test_the_sweep_panels_hold_each_number_against_its_setting(tmp_path, monkeypatch):
    figures = []
    monkeypatch.setattr(plotting, "save_figure", lambda fig, path: figures.append(fig))
    sweeps = {
        "rotation_extent_deg": {"90": _summary(2.0), "360": _summary(1.0)},
        "num_paths": {"1": _summary(0.5), "4": _summary(1.5)},
        "gyro_drift_rad_per_s": {"0": _summary(1.0), "0.1": _summary(1.2)},
    }
    calibration = {"loss_history": [3.0, 2.0, 1.5], "loss_at_true": 1.2}
    plotting.plot_twist_sweeps(str(tmp_path / "sweeps.png"), sweeps, calibration)
    extent, paths, drift, loss = figures[0].axes
    for ax, x, scales in ((extent, [90, 360], [2.0, 1.0]), (paths, [1, 4], [0.5, 1.5])):
        lines, scales = _lines(ax), np.array(scales)
        assert ax.get_yscale() == "log"
        np.testing.assert_array_equal(lines["SAR median position (m)"][0], x)
        np.testing.assert_array_equal(lines["SAR median position (m)"][1], scales)
        np.testing.assert_array_equal(lines["SAR p90 position (m)"][1], 2 * scales)
        np.testing.assert_array_equal(lines["SAR median AoA (deg)"][1], 3 * scales)
        np.testing.assert_array_equal(lines["baseline median AoA (deg)"][1], 5 * scales)
    lines, scales = _lines(drift), np.array([1.0, 1.2])
    np.testing.assert_array_equal(lines["compensated: median heading (deg)"][0], [0.0, 0.1])
    np.testing.assert_array_equal(lines["compensated: median heading (deg)"][1], 4 * scales)
    np.testing.assert_array_equal(lines["raw: median aoa (deg)"][1], 3 * scales)
    assert len(lines) == 4 and drift.get_xlabel() == "gyro drift (rad/s)"
    lines = _lines(loss)
    np.testing.assert_array_equal(lines["loss"][0], [0, 1, 2])
    np.testing.assert_array_equal(lines["loss"][1], [3.0, 2.0, 1.5])
    np.testing.assert_array_equal(lines["loss at true values"][1], [1.2, 1.2])
