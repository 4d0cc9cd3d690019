"""jaxloc.calibration.twisted_pair: on clean single-path twists the learned separation and
phase offset are the true ones, the held-out errors fall, and the reported loss at the
true values equals a NumPy evaluation of the coherent matched-filter loss."""

import math

import jax
import numpy as np
import pytest

from jaxloc.calibration.twisted_pair import calibrate_twisted_pair
from jaxloc.features import azimuth_grid
from jaxloc.sim import TwistScene
from jaxloc.sim.twist_trials import calibration_twists

APS = [[2.0, 2.0], [20.0, 0.5], [38.0, 3.0], [36.0, 23.0], [6.0, 24.0]]
SCENE = TwistScene.create(
    APS, num_snapshots=64, noise_std=0.0, blocked_probability=0.0, translation_std=0.0,
    gyro_noise_std=0.0, phase_offset=0.7,
)  # fmt: skip
EXTENT = math.radians(300.0)


@pytest.fixture(scope="module")
def report():
    return calibrate_twisted_pair(
        jax.random.key(0), SCENE, EXTENT, 1, 4, 4, 120, 0.02, 0.075, 0.3, azimuth_grid(2.0),
        history_points=40,
    )  # fmt: skip


@pytest.mark.slow
def test_the_true_pair_is_learned(report):
    assert report["start"] == {"separation_m": 0.075, "phase_offset_rad": 0.3}
    assert report["true"] == {"separation_m": SCENE.separation, "phase_offset_rad": 0.7}
    learned = report["learned"]
    assert learned["separation_m"] == pytest.approx(SCENE.separation, rel=0.02)
    assert learned["phase_offset_rad"] == pytest.approx(0.7, abs=0.05)
    assert report["loss_final"] < report["loss_start"]
    assert report["loss_final"] == pytest.approx(report["loss_at_true"], abs=0.01)
    assert len(report["loss_history"]) == 40  # every 3rd of 120 steps
    assert report["loss_history"][0] == report["loss_start"]
    held_out = report["held_out"]
    for name in ("sar_median_aoa_error_deg", "static_pair_median_phase_residual_deg"):
        assert held_out["learned"][name] < held_out["start"][name]
    assert held_out["true"]["static_pair_median_phase_residual_deg"] < 3.0
    assert (report["steps"], report["num_trials"], report["num_eval_trials"]) == (120, 4, 4)


@pytest.mark.slow
def test_loss_at_true_values_equals_numpy(report):
    """``L = 1 - mean_{t,a} Re[e^{-j delta} mean_i h^_i e^{-j k r cos(alpha_0 - phi_i)}]
    / mean_i |h^_i|`` on the same training twists (the first half of ``split(key)``)."""
    k_train, _ = jax.random.split(jax.random.key(0))
    relative, gyro, true_aoa, _ = calibration_twists(k_train, SCENE, 4, EXTENT, 1)
    relative = np.asarray(relative, np.complex128)
    gyro, true_aoa = np.asarray(gyro, np.float64), np.asarray(true_aoa, np.float64)
    k = 2 * math.pi / SCENE.wavelength
    phase = k * SCENE.separation * np.cos(true_aoa[..., None] - gyro[:, None, :]) + 0.7
    response = np.mean(np.real(relative * np.exp(-1j * phase)), axis=-1)
    loss = 1.0 - np.mean(response / np.mean(np.abs(relative), axis=-1))
    assert report["loss_at_true"] == pytest.approx(loss, abs=1e-5)
