"""jaxloc.metrics.wilson_interval against scipy's Wilson score interval."""

import math

import numpy as np
import pytest
from scipy import stats

from jaxloc import metrics


@pytest.mark.parametrize(
    "successes, trials", [(0, 10), (1, 10), (5, 10), (10, 10), (1, 1), (37, 1024), (1000, 1024)]
)
@pytest.mark.parametrize("confidence", [0.95, 0.9])
def test_wilson_interval_matches_scipy(successes, trials, confidence):
    low, high = metrics.wilson_interval(successes, trials, confidence)
    ref = stats.binomtest(successes, trials).proportion_ci(
        confidence_level=confidence, method="wilson"
    )
    assert low == pytest.approx(ref.low, abs=1e-12)
    assert high == pytest.approx(ref.high, abs=1e-12)
    assert 0.0 <= low <= successes / trials <= high <= 1.0


def test_wilson_interval_is_the_closed_form_and_narrows_with_trials():
    # p = 0.3 at n = 100, z = 1.959963984540054 (the 97.5 % normal quantile).
    z, n, p = 1.959963984540054, 100, 0.3
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    np.testing.assert_allclose(metrics.wilson_interval(30, 100), (centre - half, centre + half))
    widths = [np.diff(metrics.wilson_interval(3 * k, 10 * k))[0] for k in (1, 10, 100)]
    assert widths[0] > widths[1] > widths[2]
    assert metrics.wilson_interval(np.int64(3), np.int64(10)) == metrics.wilson_interval(3, 10)


@pytest.mark.parametrize(
    "args, message",
    [
        ((3, 0), "trials must be a positive integer, got 0"),
        ((1, 2.0), "trials must be a positive integer, got 2.0"),
        ((1, True), "trials must be a positive integer, got True"),
        ((1.0, 2), "successes must be an integer, got 1.0"),
        ((11, 10), "successes must be in [0, trials=10], got 11"),
        ((-1, 10), "successes must be in [0, trials=10], got -1"),
        ((1, 10, 1.0), "confidence must be in (0, 1), got 1.0"),
    ],
)
def test_wilson_interval_rejects_bad_arguments(args, message):
    with pytest.raises(ValueError) as info:
        metrics.wilson_interval(*args)
    assert str(info.value) == message
