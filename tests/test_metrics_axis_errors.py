"""jaxloc.metrics axis errors and accepted-error summaries against plain Python loops, and
the plotting helpers that draw them."""

import math

import numpy as np
import pytest

from jaxloc import metrics


def _wrapped(angle: float) -> float:
    return math.atan2(math.sin(angle), math.cos(angle))


def test_axis_errors_are_signed_and_the_heading_wrapped():
    estimate = np.array([[1.0, 2.0, 3.0], [0.5, -1.0, -0.1]])
    reference = np.array([[0.5, 2.5, -3.0], [1.0, -1.0, 0.2]])
    along, lateral, heading = metrics.axis_errors(estimate, reference)
    np.testing.assert_allclose(along, [0.5, -0.5])
    np.testing.assert_allclose(lateral, [-0.5, 0.0])
    np.testing.assert_allclose(heading, [6.0 - 2 * math.pi, -0.3], atol=1e-12)
    assert along.dtype == np.float64
    along32, _, _ = metrics.axis_errors(estimate.astype(np.float32), reference.astype(np.float32))
    assert along32.dtype == np.float32


def test_axis_error_summary_matches_loops():
    rng = np.random.default_rng(0)
    reference = rng.normal(size=(7, 3))
    estimates = reference[None] + rng.normal(scale=[0.3, 0.1, 0.5], size=(3, 7, 3))
    summary = metrics.axis_error_summary(estimates, reference)
    along = [[e[t, 0] - reference[t, 0] for t in range(7)] for e in estimates]
    lateral = [e[t, 1] - reference[t, 1] for e in estimates for t in range(7)]
    heading = [_wrapped(e[t, 2] - reference[t, 2]) for e in estimates for t in range(7)]
    flat = [value for run in along for value in run]
    assert summary["along_rmse_m"] == pytest.approx(math.sqrt(np.mean(np.square(flat))))
    assert summary["final_along_error_m"] == pytest.approx(
        math.sqrt(np.mean([run[-1] ** 2 for run in along]))
    )
    assert summary["max_along_error_m"] == pytest.approx(max(abs(v) for v in flat))
    assert summary["lateral_rmse_m"] == pytest.approx(math.sqrt(np.mean(np.square(lateral))))
    assert summary["heading_rmse_deg"] == pytest.approx(
        math.degrees(math.sqrt(np.mean(np.square(heading))))
    )
    assert summary["along_rmse_m_per_run"] == pytest.approx(
        [math.sqrt(np.mean(np.square(run))) for run in along]
    )
    assert metrics.axis_error_summary(list(estimates), reference) == summary


def test_accepted_error_summary():
    summary = metrics.accepted_error_summary([0.1, -0.3, 2.0, 0.0], [True, True, False, False])
    assert summary["rms_accepted"] == pytest.approx(math.sqrt((0.01 + 0.09) / 2))
    assert summary["accepted_fraction"] == 0.5
    assert summary["rms_raw"] == pytest.approx(math.sqrt((0.01 + 0.09 + 4.0) / 4))
    assert summary["median_abs_raw"] == pytest.approx(0.2)
    none = metrics.accepted_error_summary([0.1, 0.2], [False, False], unit="_m")
    assert none["rms_accepted_m"] is None and none["accepted_fraction"] == 0.0
    assert set(none) == {"rms_accepted_m", "accepted_fraction", "rms_raw_m", "median_abs_raw_m"}


def test_plotting_helpers_draw_the_summaries(tmp_path):
    from jaxloc import plotting

    figure, axes = plotting.plt.subplots(1, 2)
    x = np.linspace(0, 1, 5)
    plotting.error_traces(axes[0], x, {"a": [x, -x], "b": [2 * x]}, "x", "error")
    assert len(axes[0].lines) == 4  # three runs and the zero line
    assert [t.get_text() for t in axes[0].get_legend().get_texts()] == ["a", "b"]
    rows = [
        metrics.accepted_error_summary([0.1, 0.2], [True, False], unit="_m"),
        metrics.accepted_error_summary([0.5, 0.2], [False, False], unit="_m"),
    ]
    plotting.accepted_error_sweep(axes[1], [0.0, 1.0], rows, "contrast", fraction=True)
    accepted = axes[1].lines[0].get_ydata()
    assert accepted[0] == pytest.approx(0.1) and math.isnan(accepted[1])
    plotting.save_figure(figure, str(tmp_path / "figure.png"))
    assert (tmp_path / "figure.png").stat().st_size > 0
