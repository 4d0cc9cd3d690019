"""jaxloc.calibration.antenna_pair: the coherent loss against a NumPy reference, its zero
at the true values of noiseless data, its gradient against finite differences, the fit
recovering the separation and phase offset, and the held-out errors."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxloc.calibration import antenna_pair
from jaxloc.features import azimuth_grid

WAVELENGTH, SEPARATION, OFFSET = 0.06, 0.06, 0.7
T, K, N = 6, 4, 80


def _noiseless(seed=0, separation=SEPARATION, offset=OFFSET):
    """Relative channels ``|g|^2 exp(j (delta + k r cos(alpha - phi_i)))`` of twists with
    random gains, true azimuths and orientations sweeping 270 degrees."""
    rng = np.random.default_rng(seed)
    true_aoa = rng.uniform(-np.pi, np.pi, (T, K))
    start = rng.uniform(-np.pi, np.pi, (T, 1))
    orientations = start + np.linspace(0.0, 1.5 * np.pi, N)[None, :]
    gain = rng.uniform(0.5, 2.0, (T, K, 1))
    k = 2 * np.pi / WAVELENGTH
    phase = offset + k * separation * np.cos(true_aoa[..., None] - orientations[:, None, :])
    relative = gain * np.exp(1j * phase)
    still = np.sum(gain * np.exp(1j * (offset + k * separation * np.cos(true_aoa[..., None]))), -1)
    return (
        jnp.asarray(relative, jnp.complex64),
        jnp.asarray(orientations, jnp.float32),
        jnp.asarray(true_aoa, jnp.float32),
        jnp.asarray(still, jnp.complex64),
    )


def _reference_loss(separation, offset, relative, orientations, true_aoa):
    relative = np.asarray(relative, np.complex128)
    k = 2 * np.pi / WAVELENGTH
    phase = (
        k
        * separation
        * np.cos(
            np.asarray(true_aoa, np.float64)[..., None]
            - np.asarray(orientations, np.float64)[:, None, :]
        )
    )
    response = np.real(np.exp(-1j * offset) * np.mean(relative * np.exp(-1j * phase), axis=-1))
    return 1.0 - np.mean(response / np.mean(np.abs(relative), axis=-1))


def test_loss_matches_numpy_and_vanishes_at_the_truth():
    relative, orientations, true_aoa, _ = _noiseless()
    data = antenna_pair.PairData(relative, orientations, true_aoa, WAVELENGTH)
    loss = jax.jit(antenna_pair.coherent_pair_loss)
    for separation, offset in ((SEPARATION, OFFSET), (0.08, 0.0), (0.04, -2.0)):
        got = float(
            antenna_pair.coherent_pair_loss(antenna_pair.pair_params(separation, offset), data)
        )
        want = _reference_loss(separation, offset, relative, orientations, true_aoa)
        assert got == pytest.approx(want, abs=2e-5)
    at_truth = antenna_pair.pair_params(SEPARATION, OFFSET)
    assert float(loss(at_truth, data)) == pytest.approx(0.0, abs=1e-5)
    assert float(loss(antenna_pair.pair_params(SEPARATION, OFFSET + 0.3), data)) > 0.04


@pytest.mark.slow
def test_gradient_matches_finite_differences():
    with jax.enable_x64(True):
        relative, orientations, true_aoa, _ = _noiseless(1)
        data = antenna_pair.PairData(
            relative.astype(jnp.complex128), orientations.astype(jnp.float64),
            true_aoa.astype(jnp.float64), WAVELENGTH,
        )  # fmt: skip
        params = {"log_separation": jnp.log(0.07), "phase_offset": jnp.asarray(0.3)}
        grad = jax.grad(antenna_pair.coherent_pair_loss)(params, data)
        for name in params:
            step = 1e-6
            up = dict(params, **{name: params[name] + step})
            down = dict(params, **{name: params[name] - step})
            numeric = (
                antenna_pair.coherent_pair_loss(up, data)
                - antenna_pair.coherent_pair_loss(down, data)
            ) / (2 * step)
            assert float(grad[name]) == pytest.approx(float(numeric), rel=1e-6, abs=1e-9)


def test_fit_recovers_the_separation_and_phase_offset():
    relative, orientations, true_aoa, _ = _noiseless(2)
    data = antenna_pair.PairData(relative, orientations, true_aoa, WAVELENGTH)
    result = antenna_pair.fit_antenna_pair(data, 0.075, 0.0, steps=300, learning_rate=0.02)
    assert result.losses.shape == (300,)
    assert result.losses[0] > 0.1 and result.final_loss < 1e-4
    learned = antenna_pair.pair_parameters(result.params)
    assert learned["separation_m"] == pytest.approx(SEPARATION, abs=5e-4)
    assert learned["phase_offset_rad"] == pytest.approx(OFFSET, abs=0.01)
    # Reproducible, and the compiled scan is reused for the same configuration.
    again = antenna_pair.fit_antenna_pair(data, 0.075, 0.0, steps=300, learning_rate=0.02)
    np.testing.assert_array_equal(result.losses, again.losses)


def test_held_out_errors_at_the_true_and_wrong_values():
    relative, orientations, true_aoa, still = _noiseless(3)
    azimuths = azimuth_grid(1.0)
    sar, phase = antenna_pair.pair_errors(
        relative, orientations, true_aoa, still, jnp.float32(SEPARATION), jnp.float32(OFFSET),
        azimuths, wavelength=WAVELENGTH,
    )  # fmt: skip
    assert sar.shape == phase.shape == (T, K)
    assert float(jnp.max(sar)) <= math.radians(0.5) + 1e-6  # the grid's half step
    assert float(jnp.max(phase)) < 1e-4
    medians = antenna_pair.pair_error_medians(
        relative, orientations, true_aoa, still, SEPARATION, OFFSET - 0.5, azimuths, WAVELENGTH
    )
    assert medians["static_pair_median_phase_residual_deg"] == pytest.approx(
        math.degrees(0.5), abs=0.01
    )  # a wrong offset shows in the static pair only ...
    assert medians["sar_median_aoa_error_deg"] <= 0.5  # ... the SAR spectrum is blind to it


def test_parameters_round_trip_and_bad_settings():
    params = antenna_pair.pair_params(0.05, 3.0 + 2 * math.pi)
    values = antenna_pair.pair_parameters(params)
    assert values["separation_m"] == pytest.approx(0.05, rel=1e-6)
    assert values["phase_offset_rad"] == pytest.approx(3.0, abs=1e-5)
    relative, orientations, true_aoa, _ = _noiseless()
    data = antenna_pair.PairData(relative, orientations, true_aoa, WAVELENGTH)
    with pytest.raises(ValueError, match="fit_antenna_pair steps must be an int >= 1"):
        antenna_pair.fit_antenna_pair(data, 0.05, 0.0, steps=0, learning_rate=0.02)
    with pytest.raises(ValueError, match="fit_antenna_pair learning_rate must be a positive"):
        antenna_pair.fit_antenna_pair(data, 0.05, 0.0, steps=5, learning_rate=0.0)
