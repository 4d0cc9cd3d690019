"""jaxloc.sim.twisted_device: the scene's checks, shapes and seeding, the truth against a
NumPy recomputation, and the channels against the far-field two-antenna model."""

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxloc.sim import TwistScene, simulate_twist

APS = [[2.0, 2.0], [20.0, 0.5], [38.0, 3.0], [36.0, 23.0]]
N = 64

simulate = jax.jit(simulate_twist, static_argnums=(1, 4))


def _scene(**changes):
    values = dict(num_snapshots=N, noise_std=0.0, blocked_probability=0.0, translation_std=0.0,
                  gyro_noise_std=0.0, phase_offset=0.5)  # fmt: skip
    values.update(changes)
    return TwistScene.create(APS, **values)


@pytest.mark.parametrize(
    "changes, message",
    [
        (
            {"access_points": APS[:2]},
            "TwistScene access_points must be [K, 2] positions with K >= 3, got shape (2, 2)",
        ),
        (
            {"margin": 13.0},
            "TwistScene margin must be below half the floor's width and height, got 13.0",
        ),
        (
            {"reflection_gain": (0.6, 0.2)},
            "TwistScene reflection_gain must be (low, high) with low <= high, got (0.6, 0.2)",
        ),
        ({"num_snapshots": 4}, "TwistScene num_snapshots must be an int >= 8"),
        ({"separation": 0.0}, "TwistScene separation must be a positive number, got 0.0"),
        (
            {"blocked_probability": 1.5},
            "TwistScene blocked_probability must be a number in [0, 1], got 1.5",
        ),
    ],
)
def test_create_refuses_bad_values_with_one_line(changes, message):
    arguments = {"access_points": APS, **changes}
    with pytest.raises(ValueError) as info:
        TwistScene.create(**arguments)
    assert str(info.value).startswith(message) and "\n" not in str(info.value)


@pytest.mark.slow
def test_shapes_seeding_and_static_hashing():
    scene = _scene()
    assert hash(scene) == hash(_scene())  # a static jit argument
    draw = simulate(jax.random.key(0), scene, math.radians(270.0), 0.05, 3)
    assert draw.twisting.shape == draw.still.shape == (4, N, 3)
    assert draw.twisting.dtype == jnp.complex64
    assert draw.gyro.shape == draw.times.shape == (N,)
    assert draw.centre.shape == (2,) and draw.true_aoa.shape == draw.blocked.shape == (4,)
    again = simulate(jax.random.key(0), scene, math.radians(270.0), 0.05, 3)
    np.testing.assert_array_equal(draw.twisting, again.twisting)
    other = simulate(jax.random.key(1), scene, math.radians(270.0), 0.05, 3)
    assert not np.allclose(draw.centre, other.centre)
    # vmap over devices.
    batch = jax.jit(jax.vmap(lambda k: simulate_twist(k, scene, 1.0, 0.0, 1)))(
        jax.random.split(jax.random.key(2), 5)
    )
    assert batch.twisting.shape == (5, 4, N, 3)


@pytest.mark.slow
def test_truth_and_position_against_numpy():
    scene = _scene(margin=2.0)
    for seed in range(4):
        draw = simulate(jax.random.key(seed), scene, math.radians(180.0), 0.0, 1)
        centre, heading = np.asarray(draw.centre, np.float64), float(draw.heading)
        assert 2.0 <= centre[0] <= 38.0 and 2.0 <= centre[1] <= 23.0  # no hand wobble
        aps = np.asarray(APS)
        azimuth = np.arctan2(aps[:, 1] - centre[1], aps[:, 0] - centre[0]) - heading
        expected = np.angle(np.exp(1j * azimuth))
        np.testing.assert_allclose(
            np.angle(np.exp(1j * (draw.true_aoa - expected))), 0.0, atol=1e-5
        )
        assert float(draw.gyro[0]) == 0.0  # the device frame is the orientation at t = 0


def test_channels_follow_the_far_field_pair_model():
    """One path, no noise: ``h2 conj(h1) = exp(j (delta + k r cos(alpha - phi_i)))`` with
    ``phi_i`` the gyroscope orientation (no drift) and ``alpha`` the true device-frame AoA;
    held still, ``phi_i = 0``. The APs are metres away: the near-field phase error
    ``k r^2 / 2D`` stays below 0.05 rad."""
    scene = _scene()
    k = 2 * math.pi / scene.wavelength
    for seed in range(3):
        draw = simulate(jax.random.key(10 + seed), scene, math.radians(300.0), 0.0, 1)
        alpha = np.asarray(draw.true_aoa, np.float64)[:, None]
        phi = np.asarray(draw.gyro, np.float64)[None, :]
        for channels, orientation in ((draw.twisting, phi), (draw.still, 0.0 * phi)):
            h = np.asarray(channels, np.complex128)
            relative = h[..., 1] * np.conj(h[..., 0])
            model = np.exp(1j * (0.5 + k * scene.separation * np.cos(alpha - orientation)))
            np.testing.assert_allclose(np.abs(relative), 1.0, atol=1e-4)
            assert np.max(np.abs(np.angle(relative * np.conj(model)))) < 0.05
            baseline = h[..., 2] * np.conj(h[..., 0])  # antenna 3: no phase offset
            model = np.exp(1j * k * scene.baseline_separation * np.cos(alpha - orientation))
            assert np.max(np.abs(np.angle(baseline * np.conj(model)))) < 0.05


@pytest.mark.slow
def test_gyroscope_drift_and_blocked_paths():
    drift = 0.1
    draw = simulate(jax.random.key(3), _scene(), 2.0, drift, 1)
    still = simulate(jax.random.key(3), _scene(), 2.0, 0.0, 1)
    np.testing.assert_allclose(draw.gyro - still.gyro, drift * draw.times, atol=1e-5)
    assert not np.any(draw.blocked)
    blocked = simulate(
        jax.random.key(3), _scene(blocked_probability=1.0, blocked_gain=0.2), 2.0, 0.0, 1
    )
    assert np.all(blocked.blocked)
    np.testing.assert_allclose(np.abs(blocked.twisting), 0.2, atol=1e-5)  # the direct path alone


@pytest.mark.slow
def test_a_changed_scene_is_a_new_static_configuration():
    import dataclasses

    scene = _scene()
    wider = dataclasses.replace(scene, separation=0.09)
    assert wider != scene and wider.separation == 0.09
    fn = functools.partial(simulate, jax.random.key(0))
    assert not np.allclose(fn(scene, 1.0, 0.0, 1).twisting, fn(wider, 1.0, 0.0, 1).twisting)
