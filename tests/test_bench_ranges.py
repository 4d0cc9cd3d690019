"""experiments/bench/ranges.py: the NumPy baselines compute jaxloc's linear and Huber
range fixes, and the area's run at tiny sizes reports its keys (no assertion on how fast
anything is)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments.bench import baselines
from experiments.bench import ranges as bench_ranges
from jaxloc import solvers


@pytest.fixture(scope="module")
def data():
    return bench_ranges.simulated_ranges(64, seed=3)


def test_numpy_linear_multilateration_is_jaxlocs(data):
    _, ranges = data
    want = jax.vmap(lambda d: solvers.linear_multilateration(bench_ranges.ANCHORS, d).position)(
        jnp.asarray(ranges)
    )
    got = baselines.np_linear_multilateration(bench_ranges.ANCHORS, ranges)
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-4)


def test_numpy_huber_fixes_are_jaxlocs_steps(data):
    truth, ranges = data
    for iterations in (1, 10):
        want = jax.vmap(
            lambda d, n=iterations: (
                solvers.range_fix(
                    bench_ranges.ANCHORS, d, loss="huber", loss_scale=0.1, iterations=n
                ).position
            )
        )(jnp.asarray(ranges))
        got = baselines.np_huber_range_fixes(bench_ranges.ANCHORS, ranges, 0.1, iterations)
        np.testing.assert_allclose(got, want, atol=2e-4)
    # Ten steps reach the truth up to the noise despite the outliers.
    assert np.median(np.linalg.norm(got - truth, axis=-1)) < 0.1


@pytest.mark.slow
def test_quick_run_reports_its_keys():
    sizes = bench_ranges.RangeSizes(
        fixes=40, scipy_fixes=5, iterations=5, repetitions=1, network_nodes=20
    )
    entries = bench_ranges.run_range_benchmarks(True, say=lambda _: None, sizes=sizes)
    result = entries["ranges"]
    per_fix = result["per_fix_s"]
    assert result["fixes"] == 40 and result["scipy_fixes"] == 5
    assert per_fix["jax"] == pytest.approx(result["jax_batch_s"] / 40, rel=1e-12)
    assert result["ratio_scipy_over_jax"] == pytest.approx(
        per_fix["scipy"] / per_fix["jax"], rel=1e-12
    )
    assert result["jax_numpy_max_difference_m"] < 1e-3
    quad = entries["quad_network"]
    assert quad["nodes"] == 20 and 0.0 <= quad["localized_fraction"] <= 1.0
    table = bench_ranges.format_ranges_tables(entries)
    assert "SciPy `least_squares` loop (5 fixes)" in table
    assert "One robust-quad network of 20 nodes" in table
