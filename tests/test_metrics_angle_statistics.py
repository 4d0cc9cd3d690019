"""The error statistics added for the AoA experiments (jaxloc.metrics: angle and fix
errors, percentiles and CDF points, circular median and mean difference) against NumPy
references, and the figures that plot them (jaxloc.plotting)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxloc import metrics, plotting


def test_angle_errors_against_numpy():
    rng = np.random.default_rng(0)
    a, b = rng.uniform(-10, 10, 50), rng.uniform(-10, 10, 50)
    want = np.abs((a - b + np.pi) % (2 * np.pi) - np.pi)
    np.testing.assert_allclose(
        metrics.angle_errors(jnp.asarray(a), jnp.asarray(b)), want, atol=1e-5
    )
    # Broadcasts: [K, P] candidates against [K, 1] truths.
    got = metrics.angle_errors(jnp.zeros((3, 2)), jnp.asarray([[0.1], [3.1], [-3.1]]))
    np.testing.assert_allclose(got[:, 0], [0.1, 3.1, 3.1], atol=1e-6)


def test_fix_errors_are_infinite_for_an_invalid_fix():
    pose = jnp.asarray([3.0, 4.0, 3.0])
    position, heading = metrics.fix_errors(pose, jnp.asarray(True), jnp.zeros(2), jnp.asarray(-3.0))
    assert float(position) == pytest.approx(5.0)
    assert float(heading) == pytest.approx(2 * math.pi - 6.0, abs=1e-5)
    position, heading = jax.jit(metrics.fix_errors)(pose, False, jnp.zeros(2), 0.0)
    assert math.isinf(float(position)) and math.isinf(float(heading))


def test_percentiles_and_cdf_points():
    values = np.asarray([[0.3, 0.1], [0.2, np.inf]], np.float32)
    assert metrics.error_percentile(values, 50) == float(
        np.percentile(values.astype(np.float64), 50)
    )
    assert metrics.error_percentile(values[:, 0], 90) == pytest.approx(0.29, abs=1e-7)
    assert math.isnan(metrics.error_percentile([], 50))
    with np.errstate(invalid="ignore"):  # NumPy interpolates towards inf
        assert metrics.error_percentile(values[:, 1], 40) == math.inf
        assert not math.isfinite(metrics.error_percentile(values, 100))
        points = metrics.error_quantiles(values, (10, 50, 99))
    assert metrics.finite_or_none(math.inf) is None and metrics.finite_or_none(math.nan) is None
    assert metrics.finite_or_none(1.5) == 1.5
    assert set(points) == {"10", "50", "99"}
    assert points["10"] == pytest.approx(float(np.percentile(values.astype(np.float64), 10)))
    assert points["99"] is None  # interpolates towards the infinite error


def test_circular_median_and_mean_difference():
    # Across the +-pi seam the circular median is the middle sample, not the linear one.
    assert metrics.circular_median([3.1, -3.1, 3.0]) == 3.1
    rng = np.random.default_rng(1)
    angles = rng.uniform(-0.5, 0.5, 31)
    assert metrics.circular_median(angles) == float(np.median(angles))  # no wrapping involved
    assert metrics.circular_median(angles + 2 * np.pi) == pytest.approx(
        np.median(angles) + 2 * np.pi
    )
    truth, measured = rng.uniform(-np.pi, np.pi, 40), None
    measured = truth - 0.3 + 2 * np.pi * rng.integers(-2, 3, 40)
    assert metrics.circular_mean_difference(truth, measured) == pytest.approx(0.3, abs=1e-12)
    assert metrics.circular_mean_difference([math.pi - 0.1], [-math.pi + 0.1]) == pytest.approx(
        -0.2
    )


def test_error_cdf_and_line_panel_figures(tmp_path):
    path = str(tmp_path / "cdf.png")
    plotting.plot_error_cdfs(
        path, [("AoA (deg)", {"a": [1.0, 2.0, np.inf], "b": [0.5]}), ("m", {"c": [0.1, 0.2]})],
        title="errors",
    )  # fmt: skip
    sweeps = {"1": {"sar": {"median": 3.0}}, "2": {"sar": {"median": None}}}
    panel = plotting.sweep_panel(sweeps, {"SAR median": (("sar", "median"), "o-")}, "paths")
    assert panel["x"] == [1.0, 2.0] and panel["series"] == {"SAR median": ([3.0, None], "o-")}
    lines = str(tmp_path / "lines.png")
    plotting.plot_line_panels(
        lines, [panel, {"x": None, "series": {"loss": [3.0, 2.0, 1.5]}, "hline": (1.0, "true")}]
    )
    for name in (path, lines):
        with open(name, "rb") as handle:
            assert handle.read(8) == b"\x89PNG\r\n\x1a\n"
