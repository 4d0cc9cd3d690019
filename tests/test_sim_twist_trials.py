"""jaxloc.sim.twist_trials: the pair's channels against the analytic phase model, trials on
noiseless single-path twists against the truth, batched trials against a per-device loop,
the summary against NumPy percentiles, the drift comparison and the calibration twists."""

import math

import jax
import numpy as np
import pytest

from jaxloc.features import aoa
from jaxloc.sim import TwistScene, simulate_twist
from jaxloc.sim.twist_trials import (
    DRIFT_METHODS,
    TwistEstimator,
    calibration_twists,
    compare_drift_estimators,
    pair_channels,
    run_twist_trials,
    summarise_twist_trials,
    twist_trial,
)

APS = [[2.0, 2.0], [20.0, 0.5], [38.0, 3.0], [36.0, 23.0], [6.0, 24.0]]
CLEAN = TwistScene.create(
    APS, num_snapshots=64, noise_std=0.0, blocked_probability=0.0, translation_std=0.0,
    gyro_noise_std=0.0, phase_offset=0.7,
)  # fmt: skip
EST = TwistEstimator(2.0, 8.0, 2, 15.0, (-0.2, 0.2), 11, 5.0, 4.5)
EXTENT = math.radians(300.0)


def _wrapped(x):
    return np.angle(np.exp(1j * np.asarray(x)))


@pytest.mark.slow
def test_pair_channels_follow_the_phase_model():
    """One path, no noise or wobble: ``h^_i = |g|^2 exp(j k r cos(alpha_0 - phi_i))`` once
    the phase offset (0.7 rad) is removed (up to the APs' near-field curvature, about
    ``k r^2 / (2 d)``: 0.02 rad at 10 m)."""
    draw = jax.jit(simulate_twist, static_argnums=(1, 4))(jax.random.key(0), CLEAN, EXTENT, 0.0, 1)
    relative = np.asarray(pair_channels(draw, CLEAN))
    k_r = 2 * math.pi / CLEAN.wavelength * CLEAN.separation
    model = k_r * np.cos(np.asarray(draw.true_aoa)[:, None] - np.asarray(draw.gyro)[None, :])
    np.testing.assert_allclose(_wrapped(np.angle(relative) - model), 0.0, atol=0.05)
    raw = aoa.relative_channels(draw.twisting[..., 0], draw.twisting[..., 1])
    np.testing.assert_allclose(_wrapped(np.angle(raw) - model), 0.7, atol=0.05)


@pytest.fixture(scope="module")
def clean_trials():
    return run_twist_trials(jax.random.key(1), CLEAN, EST, 3, EXTENT, 0.08, 1, batch_size=2)


@pytest.mark.slow
def test_trials_on_clean_twists_find_the_truth(clean_trials):
    result = clean_trials
    assert result["sar"]["aoa_error"].shape == (3, 5)
    assert result["baseline"]["aoa_error"].shape == (3, 5)
    assert isinstance(result["drift_estimate"], np.ndarray)
    np.testing.assert_allclose(result["drift_estimate"], 0.08, atol=0.01)
    assert np.all(result["sar"]["valid"]) and np.all(result["baseline"]["valid"])
    assert np.max(result["sar"]["aoa_error"]) <= math.radians(2.5)  # a 2-degree grid
    assert np.max(result["sar"]["position_error"]) < 0.5
    assert np.max(result["sar"]["heading_error"]) < math.radians(2.0)
    assert np.max(result["baseline"]["aoa_error"]) < 0.05  # the closer mirror, exact
    assert np.max(result["baseline"]["position_error"]) < 0.1
    # Without compensation the 0.08 rad/s drift rotates every AoA by up to 0.08 * 4 s.
    assert np.median(result["sar_uncompensated"]["aoa_error"]) > math.radians(3.0)
    assert not np.any(result["blocked"])


@pytest.mark.slow
def test_batched_trials_equal_a_loop_over_devices(clean_trials):
    keys = jax.random.split(jax.random.key(1), 4)[:3]  # padded to 2 batches of 2
    one = jax.jit(twist_trial, static_argnums=(3, 4, 5))
    for i, key in enumerate(keys):
        expected = one(key, np.float32(EXTENT), np.float32(0.08), CLEAN, EST, 1)
        flat = jax.tree_util.tree_leaves_with_path(expected)
        for path, leaf in flat:
            got = clean_trials
            for entry in path:
                got = got[entry.key]
            np.testing.assert_allclose(got[i], leaf, rtol=1e-5, atol=1e-5, err_msg=str(path))


@pytest.mark.filterwarnings("ignore:invalid value encountered")  # percentiles next to inf
def test_summary_matches_numpy_percentiles():
    rng = np.random.default_rng(0)
    method = {
        "aoa_error": rng.uniform(0, 0.5, (6, 5)),
        "best_peak_error": rng.uniform(0, 0.2, (6, 5)),
        "position_error": np.array([0.1, 0.4, 0.2, np.inf, 0.3, 0.5]),
        "heading_error": rng.uniform(0, 0.1, 6),
        "valid": np.array([1, 1, 1, 0, 1, 1], bool),
        "top_position_error": np.full(6, np.inf),
    }
    result = {
        "sar": method,
        "sar_uncompensated": method,
        "baseline": {
            k: method[k] for k in ("aoa_error", "position_error", "heading_error", "valid")
        },
        "blocked": np.zeros((6, 5), bool),
        "drift_estimate": rng.normal(0.05, 0.01, 6),
        "drift_estimates_per_ap": rng.normal(0.05, 0.02, (6, 5)),
    }
    result["blocked"][0, :2] = True
    summary = summarise_twist_trials(result)
    sar = summary["sar"]
    assert sar["median_aoa_error_deg"] == pytest.approx(np.median(np.degrees(method["aoa_error"])))
    assert sar["p90_aoa_error_deg"] == pytest.approx(
        np.percentile(np.degrees(method["aoa_error"]), 90)
    )
    assert sar["median_position_error_m"] == pytest.approx(0.35)  # inf counts as the largest
    assert sar["p90_position_error_m"] is None  # reaches the failed fix
    assert sar["top_peak_median_position_error_m"] is None
    assert sar["valid_fraction"] == pytest.approx(5 / 6)
    blocked = result["blocked"]
    direct = np.degrees(method["aoa_error"][~blocked])
    assert sar["median_aoa_error_deg_direct_path"] == pytest.approx(np.median(direct))
    assert sar["median_aoa_error_deg_blocked_direct_path"] == pytest.approx(
        np.median(np.degrees(method["aoa_error"][blocked]))
    )
    assert summary["blocked_fraction"] == pytest.approx(2 / 30)
    assert "median_best_peak_aoa_error_deg" not in summary["baseline"]
    assert summary["drift_estimate_p10_p90_rad_per_s"] == pytest.approx(
        list(np.percentile(result["drift_estimate"], [10, 90]))
    )


@pytest.mark.slow
def test_drift_comparison_on_clean_twists():
    result = compare_drift_estimators(
        jax.random.key(2), CLEAN, EST, [0.0, 0.08], num_trials=3, batch_size=2,
        rotation_extent=EXTENT, num_paths=1, gradient_steps=60, learning_rate=0.02,
    )  # fmt: skip
    assert set(result["by_drift"]) == {"0", "0.08"}
    for rows in result["by_drift"].values():
        assert set(rows) == set(DRIFT_METHODS)
        assert rows["grid"]["median_abs_error_rad_per_s"] < 0.01
        assert rows["grid"]["within_0_02_fraction"] == 1.0
    assert all(result["ms_per_twist"][m] > 0 for m in DRIFT_METHODS)


@pytest.mark.slow
def test_calibration_twists_hold_the_phase_model():
    relative, gyro, true_aoa, still = calibration_twists(jax.random.key(3), CLEAN, 2, EXTENT, 1)
    assert relative.shape == (2, 5, 64) and gyro.shape == (2, 64)
    assert true_aoa.shape == still.shape == (2, 5)
    # Held still at rest: arg(sum h^) = delta + k r cos(alpha_0) (up to near-field curvature).
    model = 0.7 + 2 * math.pi / CLEAN.wavelength * CLEAN.separation * np.cos(true_aoa)
    np.testing.assert_allclose(_wrapped(np.angle(still) - model), 0.0, atol=0.05)
