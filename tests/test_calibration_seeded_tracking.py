"""jaxloc.calibration.track_seeds and metrics.mean_seed_summary against NumPy:

- ``track_seeds``: each seed is :func:`jaxloc.filters.run_tracking` with that key (same
  estimates), its position RMSE and diverged fraction recomputed in NumPy, combined as
  documented (median RMSE, mean diverged fraction, tracked seeds, summed times);
- ``mean_seed_summary``: the per-seed RMSE and the mean over seeds in NumPy.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxloc import calibration, maps, metrics, sim
from jaxloc.filters import particle_filter, run_tracking
from jaxloc.motion import OdometryMotionModel
from jaxloc.sensors import LaserScan, LikelihoodFieldModel


def _numpy_rmse(estimate, reference):
    error = np.linalg.norm(np.asarray(estimate)[:, :2] - np.asarray(reference)[:, :2], axis=-1)
    return float(np.sqrt(np.mean(error**2))), error


@pytest.fixture(scope="module")
def corridor():
    grid = sim.corridor_grid(10.0, 4.0, 0.1)
    start, step = jnp.array([2.0, 2.0, 0.0]), jnp.array([0.2, 0.0, 0.0])
    truth = start[None] + step[None] * jnp.arange(1.0, 9.0)[:, None]  # [8, 3]
    angles = jnp.linspace(-jnp.pi / 2, jnp.pi / 2, 19)
    ranges = maps.raycast(grid, truth, angles, 8.0)
    scans = LaserScan(ranges, jnp.broadcast_to(angles, ranges.shape), ranges < 8.0)
    pf = particle_filter(OdometryMotionModel.create(), LikelihoodFieldModel.create(max_range=8.0))
    return pf, grid, start, jnp.tile(step, (8, 1)), scans, truth


@pytest.mark.slow
def test_track_seeds_is_run_tracking_per_key_combined(corridor):
    pf, grid, start, controls, scans, truth = corridor
    keys = [jax.random.key(s) for s in (3, 4, 5)]
    std = (0.1, 0.1, 0.05)
    # A reference shifted by 0.6 m on the last three steps: those steps count as diverged.
    reference = np.asarray(truth).copy()
    reference[5:, 0] += 0.6
    result = calibration.track_seeds(
        pf, keys, start, 100, std, controls, scans, grid, reference, chunk_size=3, progress=False
    )
    rmses, diverged = [], []
    for key in keys:
        tracked = run_tracking(pf, key, start, 100, std, controls, scans, grid, progress=False)
        rmse, error = _numpy_rmse(tracked.infos.mean, reference)
        rmses.append(rmse)
        diverged.append(float(np.mean(error > metrics.DIVERGED_THRESHOLD_M)))
    np.testing.assert_allclose(result["position_rmse_m_per_seed"], rmses, rtol=1e-5)
    assert result["position_rmse_m"] == pytest.approx(np.median(rmses), rel=1e-5)
    assert result["diverged_fraction"] == pytest.approx(np.mean(diverged))
    assert result["diverged_fraction_per_seed"] == pytest.approx(diverged)
    assert result["tracked_seeds"] == sum(d < 0.05 for d in diverged) == 0
    assert result["degenerate_steps"] == 0.0
    assert (result["seeds"], result["steps"], result["num_particles"]) == (3, 8, 100)
    assert result["ms_per_step"] == pytest.approx(1e3 * result["wall_time_s"] / 3 / 8)
    loose = calibration.track_seeds(
        pf,
        keys[:1],
        start,
        100,
        std,
        controls,
        scans,
        grid,
        reference,
        tracked_below=0.5,
        progress=False,
    )
    assert loose["tracked_seeds"] == int(diverged[0] < 0.5)


def test_track_seeds_bad_keys_and_reference_raise_one_line(corridor):
    pf, grid, start, controls, scans, truth = corridor
    args = (start, 16, (0.1, 0.1, 0.05), controls, scans, grid)
    key = [jax.random.key(0)]
    with pytest.raises(ValueError, match="keys must hold one key per seed, got none"):
        calibration.track_seeds(pf, [], *args, truth, progress=False)
    with pytest.raises(ValueError, match=r"reference must have shape \[T, 3\] with T = 8 "):
        calibration.track_seeds(pf, key, *args, truth[:5], progress=False)
    with pytest.raises(ValueError, match=r"reference must have shape \[T, 3\].*got \(8, 2\)"):
        calibration.track_seeds(pf, key, *args, truth[:, :2], progress=False)


def test_mean_seed_summary_matches_numpy():
    rng = np.random.default_rng(0)
    reference = rng.normal(size=(20, 3))
    estimates = reference[None] + rng.normal(scale=[[[0.1, 0.1, 0.05]]], size=(3, 20, 3))
    summary = metrics.mean_seed_summary(estimates, reference)
    rmses = [_numpy_rmse(e, reference)[0] for e in estimates]
    np.testing.assert_allclose(summary["position_rmse_m_per_seed"], rmses, rtol=1e-5)
    assert summary["position_rmse_m"] == pytest.approx(np.mean(rmses), rel=1e-5)
    heading = np.angle(np.exp(1j * (estimates[..., 2] - reference[None, :, 2])))
    expected = np.mean(np.degrees(np.sqrt(np.mean(heading**2, axis=1))))
    assert summary["heading_rmse_deg"] == pytest.approx(expected, rel=1e-4)
    assert set(summary) == {
        "position_rmse_m",
        "heading_rmse_deg",
        "position_p95_m",
        "diverged_fraction",
        "position_rmse_m_per_seed",
    }


def test_mean_seed_summary_bad_shapes_raise_one_line():
    reference = np.zeros((4, 3))
    with pytest.raises(ValueError, match=r"estimates must hold at least one run"):
        metrics.mean_seed_summary(np.zeros((0, 4, 3)), reference)
    with pytest.raises(ValueError, match=r"reference must have shape \[T, 3\] with T = 5"):
        metrics.mean_seed_summary(np.zeros((2, 5, 3)), reference)
