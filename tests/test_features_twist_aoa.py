"""jaxloc.features.twist_aoa: the grid, the SAR peaks against a per-AP loop of the aoa
functions, the drift and peaks on simulated twists with known truth, and the mirrors."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxloc.features import aoa, azimuth_grid, mirror_azimuths, sar_peaks, twist_drift
from jaxloc.sim import TwistScene, simulate_twist

APS = [[2.0, 2.0], [20.0, 0.5], [38.0, 3.0], [36.0, 23.0], [6.0, 24.0]]
N = 96
SCENE = TwistScene.create(
    APS, num_snapshots=N, noise_std=0.0, blocked_probability=0.0, translation_std=0.0,
    gyro_noise_std=0.0, phase_offset=0.0,
)  # fmt: skip
GRID, COARSE = azimuth_grid(2.0), azimuth_grid(8.0)


@jax.jit
def _twist(key, drift):
    draw = simulate_twist(key, SCENE, math.radians(300.0), drift, 1)
    relative = aoa.relative_channels(draw.twisting[..., 0], draw.twisting[..., 1])
    return draw, relative


def test_azimuth_grid():
    grid = azimuth_grid(1.0)
    assert grid.dtype == jnp.float32
    np.testing.assert_allclose(grid, np.linspace(-np.pi, np.pi, 360, endpoint=False), atol=1e-6)
    assert azimuth_grid(90.0).shape == (8,)  # at least `minimum` azimuths
    assert azimuth_grid(0.7).shape == (514,)
    with pytest.raises(ValueError, match="azimuth_grid step_deg must be a positive number"):
        azimuth_grid(0.0)


@pytest.mark.slow
def test_sar_peaks_equal_a_loop_over_access_points():
    draw, relative = _twist(jax.random.key(0), 0.0)
    angles, values, valid = jax.jit(sar_peaks, static_argnums=(2, 3, 5, 6))(
        relative, draw.gyro, SCENE.separation, SCENE.wavelength, GRID, 3, 0.3
    )
    assert angles.shape == values.shape == valid.shape == (5, 3)

    @jax.jit
    def one_ap(h, orientations):
        spectrum = aoa.sar_spectrum(h, orientations, SCENE.separation, SCENE.wavelength, GRID)
        return aoa.spectrum_peaks(spectrum, GRID, 3, 0.3)

    for k in range(5):
        expected = one_ap(relative[k], draw.gyro)
        for got, want in zip((angles[k], values[k], valid[k]), expected, strict=True):
            np.testing.assert_allclose(got, want, atol=1e-6)


@pytest.mark.slow
@pytest.mark.parametrize("drift", [0.0, 0.08])
def test_drift_and_top_peaks_on_noiseless_twists(drift):
    """One path, no noise: the drift estimate is the true drift, and the top peak of the
    compensated spectrum is the true device-frame AoA, to the grid."""
    draw, relative = _twist(jax.random.key(1), drift)
    estimate, per_ap = jax.jit(twist_drift, static_argnums=(3, 4, 6, 7))(
        relative, draw.gyro, draw.times, SCENE.separation, SCENE.wavelength, COARSE,
        (-0.2, 0.2), 21,
    )  # fmt: skip
    assert per_ap.shape == (5,)
    assert abs(float(estimate) - drift) < 0.01
    np.testing.assert_allclose(per_ap, drift, atol=0.02)
    angles, _, valid = sar_peaks(
        relative, draw.gyro - estimate * draw.times, SCENE.separation, SCENE.wavelength, GRID,
        2, 0.3,
    )  # fmt: skip
    assert np.all(valid[:, 0])
    error = np.abs(np.angle(np.exp(1j * (np.asarray(angles[:, 0]) - np.asarray(draw.true_aoa)))))
    assert np.max(error) <= math.radians(2.0)


@pytest.mark.slow
def test_mirror_azimuths_are_the_front_back_pair_of_a_linear_pair():
    theta = jnp.linspace(-1.5, 1.5, 13)
    mirrors = mirror_azimuths(theta)
    assert mirrors.shape == (13, 2)
    # Both see the same projection on the pair's axis (+x): cos(alpha) = sin(theta) ...
    np.testing.assert_allclose(np.cos(mirrors), np.sin(theta)[:, None] * np.ones(2), atol=1e-6)
    # ... and are reflections of each other across it.
    np.testing.assert_allclose(mirrors[:, 0], -mirrors[:, 1], atol=1e-6)
    # The phase-difference AoA of a simulated static pair has the true azimuth among them.
    draw, _ = _twist(jax.random.key(2), 0.0)
    h1, h3 = draw.still[..., 0], draw.still[..., 2]
    theta = jax.vmap(
        lambda a, b: aoa.phase_difference_aoa(a, b, SCENE.baseline_separation, SCENE.wavelength)
    )(h1, h3)
    error = np.abs(np.angle(np.exp(1j * (mirror_azimuths(theta) - draw.true_aoa[:, None]))))
    assert np.max(np.min(error, axis=1)) < 0.1
