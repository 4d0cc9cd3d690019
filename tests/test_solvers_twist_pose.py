"""jaxloc.solvers.twist_pose: the SAR pose fix on noiseless single-path twists against the
known device pose, its parts against the features and solvers it is made of, and the
static-pair baseline fix from exact phase-difference angles (analytic mirrors)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxloc.features import aoa, azimuth_grid, sar_peaks
from jaxloc.geometry import bearings_from_pose
from jaxloc.sim import TwistScene, simulate_twist
from jaxloc.solvers import bearing_pose_fix, sar_pose_fix, static_pair_pose_fix

APS = [[2.0, 2.0], [20.0, 0.5], [38.0, 3.0], [36.0, 23.0], [6.0, 24.0]]
SCENE = TwistScene.create(
    APS, num_snapshots=96, noise_std=0.0, blocked_probability=0.0, translation_std=0.0,
    gyro_noise_std=0.0, phase_offset=0.0,
)  # fmt: skip
GRID = azimuth_grid(1.0)


@jax.jit
def _fix(key):
    draw = simulate_twist(key, SCENE, math.radians(300.0), 0.0, 1)
    relative = aoa.relative_channels(draw.twisting[..., 0], draw.twisting[..., 1])
    sar = sar_pose_fix(
        relative, draw.gyro, SCENE.anchors, SCENE.separation, SCENE.wavelength, GRID, 2,
        math.radians(15.0), math.radians(5.0), 4.5,
    )  # fmt: skip
    return draw, relative, sar


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_sar_fix_recovers_the_device_pose(seed):
    draw, relative, sar = _fix(jax.random.key(seed))
    assert sar.angles.shape == sar.values.shape == sar.valid.shape == (5, 2)
    for fix in (sar.fix, sar.top_fix):
        assert bool(fix.valid)
        position = np.asarray(fix.pose[:2]) - np.asarray(draw.centre)
        assert np.hypot(*position) < 0.3  # metres, from 1-degree grid azimuths
        heading = np.angle(np.exp(1j * (float(fix.pose[2]) - float(draw.heading))))
        assert abs(heading) < math.radians(1.5)
    # The parts: the peaks are sar_peaks', the top fix is bearing_pose_fix of the top peaks.
    angles, values, valid = sar_peaks(
        relative, draw.gyro, SCENE.separation, SCENE.wavelength, GRID, 2, math.radians(15.0)
    )
    np.testing.assert_allclose(sar.angles, angles, atol=1e-6)
    np.testing.assert_array_equal(sar.valid, valid)
    top = bearing_pose_fix(sar.angles[:, 0], SCENE.anchors)
    np.testing.assert_allclose(sar.top_fix.pose, top.pose, atol=1e-4)


@pytest.mark.slow
@pytest.mark.parametrize("pose", [(12.0, 9.0, 0.4), (30.0, 15.0, -2.5)])
def test_static_pair_fix_from_exact_angles(pose):
    """A pair along +x measures ``theta = pi/2 - alpha`` (from its normal); the mirrors are
    ``alpha`` and its reflection ``-alpha`` across the axis, and the fix over both is the pose."""
    truth = jnp.asarray(pose, jnp.float32)
    anchors = jnp.asarray(APS, jnp.float32)
    alpha = bearings_from_pose(truth, anchors)
    theta = 0.5 * math.pi - alpha
    mirrors, fix = static_pair_pose_fix(theta, anchors)
    assert mirrors.shape == (5, 2)
    np.testing.assert_allclose(np.cos(mirrors), np.cos(alpha)[:, None] * np.ones(2), atol=1e-5)
    np.testing.assert_allclose(
        np.angle(np.exp(1j * (np.asarray(mirrors[:, 0]) - np.asarray(alpha)))), 0.0, atol=1e-5
    )
    assert bool(fix.valid) and float(fix.rms_residual) < 1e-4
    np.testing.assert_allclose(fix.pose[:2], truth[:2], atol=1e-3)
    assert abs(np.angle(np.exp(1j * (float(fix.pose[2]) - pose[2])))) < 1e-4
