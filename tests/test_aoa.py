"""AoA spectra (SAR, Bartlett, MUSIC), peaks, drift calibration and the RF simulator.

Checked against simulated sources at known azimuths, NumPy brute-force references,
the SAR == Bartlett special case, and finite differences (float64).
"""

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import optimize

from jaxloc.features import aoa
from jaxloc.geometry import wrap_angle
from jaxloc.sim import rf

LAMBDA = rf.WAVELENGTH_2_4GHZ
NUM_AZIMUTHS = 360
N = 120  # snapshots: one size for most tests, so each function compiles once
STEP = 2 * math.pi / NUM_AZIMUTHS
UCA_RADIUS, UCA_LAMBDA = 0.06, 0.123


# Compile once per module: eager dispatch of the many small ops costs more than the maths.
channels_fn = jax.jit(
    rf.rotation_channels,
    static_argnames=(
        "num_paths",
        "random_phase",
        "reflection_gain",
        "extra_path_range",
        "blocked_gain",
        "device_height",
    ),
)
twist_fn = jax.jit(rf.twist_path, static_argnums=1)
sar_fn = jax.jit(aoa.sar_spectrum)
sharpness_fn = jax.jit(aoa.profile_sharpness)
sar3d_fn = jax.jit(aoa.sar_spectrum_3d)
power_fn = jax.jit(aoa.sar_power)
array_fn = jax.jit(aoa.array_spectrum)
music_fn = jax.jit(aoa.music_spectrum, static_argnames="num_sources")
peaks_fn = jax.jit(aoa.spectrum_peaks, static_argnames=("k", "min_separation", "circular"))
phase_difference_fn = jax.jit(aoa.phase_difference_aoa)


@pytest.fixture(scope="module")
def azimuths():
    return jnp.linspace(-jnp.pi, jnp.pi, NUM_AZIMUTHS, endpoint=False)


def angle_error(a, b):
    return np.abs(np.asarray(wrap_angle(jnp.asarray(a) - jnp.asarray(b))))


def full_turn(n):
    return jnp.linspace(0.0, 2 * jnp.pi, n, endpoint=False)


def uca_positions(num=8, radius=UCA_RADIUS):
    angles = 2 * np.pi * np.arange(num) / num
    return jnp.asarray(np.stack([np.cos(angles), np.sin(angles)], -1) * radius, jnp.float32)


def numpy_sar(h, phi, radius, wavelength, azimuths, polar=None):
    """Brute-force loops in float64."""
    h, phi, azimuths = (
        np.asarray(x, np.complex128 if x is h else np.float64) for x in (h, phi, azimuths)
    )
    polars = [np.pi / 2] if polar is None else np.asarray(polar, np.float64)
    out = np.zeros((len(azimuths), len(polars)))
    for a, alpha in enumerate(azimuths):
        for e, beta in enumerate(polars):
            total = 0j
            for i in range(len(h)):
                total += h[i] * np.exp(
                    -1j * 2 * np.pi / wavelength * radius * np.sin(beta) * np.cos(alpha - phi[i])
                )
            out[a, e] = abs(total / len(h)) ** 2
    out /= out.max()
    return out[:, 0] if polar is None else out


# --------------------------------------------------------------------------- peaks at sources


@pytest.mark.parametrize("ap", [(8.0, 5.0), (-3.0, 7.0), (-6.0, -6.5), (4.0, -9.0)])
def test_sar_spectrum_peaks_at_source(azimuths, ap):
    ap = jnp.asarray(ap)
    n = N
    orientations = full_turn(n)
    h = channels_fn(
        jax.random.PRNGKey(0),
        ap,
        jnp.zeros((n, 2)),
        orientations,
        0.1,
        LAMBDA,
        random_phase=False,
        noise_std=0.05,
    )
    profile = sar_fn(h, orientations, 0.1, LAMBDA, azimuths)
    assert profile.shape == (NUM_AZIMUTHS,)
    assert float(profile.max()) == pytest.approx(1.0)
    truth = rf.azimuth_to(ap, jnp.zeros(2))
    assert angle_error(azimuths[jnp.argmax(profile)], truth) <= STEP


def test_sar_spectrum_3d_peaks_at_source():
    ap = jnp.asarray([6.0, -4.0, 5.0])
    n, radius = N, 0.25
    orientations = full_turn(n)
    h = channels_fn(
        jax.random.PRNGKey(1),
        ap,
        jnp.zeros((n, 2)),
        orientations,
        radius,
        LAMBDA,
        random_phase=False,
    )
    azimuths = jnp.linspace(-jnp.pi, jnp.pi, 180, endpoint=False)
    polars = jnp.linspace(0.0, jnp.pi / 2, 46)
    profile = sar3d_fn(h, orientations, radius, LAMBDA, azimuths, polars)
    assert profile.shape == (180, 46)
    a, e = np.unravel_index(int(jnp.argmax(profile)), profile.shape)
    truth_azimuth = rf.azimuth_to(ap, jnp.zeros(2))
    truth_polar = rf.polar_angle_to(ap, jnp.zeros(2))
    assert angle_error(azimuths[a], truth_azimuth) <= 2 * math.pi / 180
    assert abs(float(polars[e] - truth_polar)) <= float(polars[1] - polars[0])


@pytest.mark.parametrize("ap", [(8.0, 5.0), (-5.0, -2.0)])
def test_array_and_music_peak_at_source_uca(azimuths, ap):
    ap = jnp.asarray(ap)
    positions = uca_positions()
    snapshots = 16
    h = channels_fn(
        jax.random.PRNGKey(2),
        ap,
        jnp.zeros((snapshots, 2)),
        jnp.zeros(snapshots),
        positions,
        UCA_LAMBDA,
        noise_std=0.2,
    )  # [T, 8], random common phase per snapshot
    truth = rf.azimuth_to(ap, jnp.zeros(2))
    bartlett = array_fn(h, positions, UCA_LAMBDA, azimuths)
    music = music_fn(h, positions, UCA_LAMBDA, azimuths, num_sources=1)
    music_one = music_fn(h[0], positions, UCA_LAMBDA, azimuths)  # T = 1, rank one
    for spectrum in (bartlett, music, music_one):
        assert float(spectrum.max()) == pytest.approx(1.0)
        assert angle_error(azimuths[jnp.argmax(spectrum)], truth) <= STEP
    # MUSIC is sharper than delay-and-sum
    assert float(jnp.mean(music)) < float(jnp.mean(bartlett))


# --------------------------------------------------------------------------- references


def test_sar_equals_array_spectrum_at_sar_positions(azimuths):
    rng = np.random.default_rng(3)
    n, radius = 40, 0.09
    orientations = jnp.asarray(np.sort(rng.uniform(-np.pi, np.pi, n)), jnp.float32)
    h = jnp.asarray(rng.normal(size=n) + 1j * rng.normal(size=n), jnp.complex64)
    positions = radius * jnp.stack([jnp.cos(orientations), jnp.sin(orientations)], -1)
    sar = sar_fn(h, orientations, radius, LAMBDA, azimuths)
    bartlett = array_fn(h[None, :], positions, LAMBDA, azimuths)
    np.testing.assert_allclose(sar, bartlett, atol=2e-5)


def test_sar_matches_numpy_brute_force():
    rng = np.random.default_rng(4)
    n, radius = 25, 0.12
    orientations = rng.uniform(-np.pi, np.pi, n)
    h = rng.normal(size=n) + 1j * rng.normal(size=n)
    azimuths = np.linspace(-np.pi, np.pi, 48, endpoint=False)
    polars = np.linspace(0.1, np.pi / 2, 7)
    expected = numpy_sar(h, orientations, radius, LAMBDA, azimuths)
    got = sar_fn(jnp.asarray(h, jnp.complex64), orientations, radius, LAMBDA, azimuths)
    np.testing.assert_allclose(got, expected, atol=2e-5)
    expected_3d = numpy_sar(h, orientations, radius, LAMBDA, azimuths, polars)
    got_3d = sar3d_fn(jnp.asarray(h, jnp.complex64), orientations, radius, LAMBDA, azimuths, polars)
    np.testing.assert_allclose(got_3d, expected_3d, atol=2e-5)
    # raw power: |mean|^2, the scale the sharpness uses
    raw = power_fn(jnp.asarray(h, jnp.complex64), orientations, radius, LAMBDA, azimuths)
    total = np.mean(
        h[None, :]
        * np.exp(-2j * np.pi / LAMBDA * radius * np.cos(azimuths[:, None] - orientations[None, :])),
        1,
    )
    np.testing.assert_allclose(raw, np.abs(total) ** 2, rtol=1e-4, atol=1e-6)


def test_simulated_relative_channel_matches_far_field_model():
    """The simulator and the spectrum share one sign convention: h^ = exp(+j k r cos(a - phi))."""
    ap = jnp.asarray([300.0, -200.0])  # far field
    n, separation = N, 0.1
    orientations = full_turn(n)
    offsets = jnp.asarray([[0.0, 0.0], [separation, 0.0]])
    h = channels_fn(jax.random.PRNGKey(5), ap, jnp.zeros((n, 2)), orientations, offsets, LAMBDA)
    relative = aoa.relative_channels(h[:, 0], h[:, 1])
    alpha = rf.azimuth_to(ap, jnp.zeros(2))
    model = jnp.exp(1j * 2 * jnp.pi / LAMBDA * separation * jnp.cos(alpha - orientations))
    np.testing.assert_allclose(relative, model, atol=2e-3)


# --------------------------------------------------------------------------- Ubicarse claims


@pytest.mark.slow
def test_relative_channels_resist_translation(azimuths):
    ap = jnp.asarray([8.0, 5.0])
    offsets = jnp.asarray([[0.0, 0.0], [0.1, 0.0]])
    single_errors, relative_errors = [], []
    for seed in range(3):
        path = twist_fn(jax.random.PRNGKey(seed), N, 2 * math.pi, 0.03, 0.0, 0.0, 3.0)
        h = channels_fn(
            jax.random.PRNGKey(10 + seed),
            ap,
            path.centres,
            path.true_orientations,
            offsets,
            LAMBDA,
            random_phase=False,
            noise_std=0.05,
        )
        truth = rf.azimuth_to(ap, jnp.mean(path.centres, 0))
        single = sar_fn(h[:, 1], path.true_orientations, 0.1, LAMBDA, azimuths)
        relative = sar_fn(
            aoa.relative_channels(h[:, 0], h[:, 1]), path.true_orientations, 0.1, LAMBDA, azimuths
        )
        single_errors.append(angle_error(azimuths[jnp.argmax(single)], truth))
        relative_errors.append(angle_error(azimuths[jnp.argmax(relative)], truth))
        # the translated single antenna is defocused: a lower, smeared profile
        sharp_single = sharpness_fn(h[:, 1], path.true_orientations, 0.1, LAMBDA, azimuths)
        sharp_relative = sharpness_fn(
            aoa.relative_channels(h[:, 0], h[:, 1]), path.true_orientations, 0.1, LAMBDA, azimuths
        )
        assert float(sharp_single) < float(sharp_relative)
    print(
        "translation errors (deg): single",
        np.degrees(single_errors),
        "relative",
        np.degrees(relative_errors),
    )
    assert max(relative_errors) <= 2 * STEP
    assert min(single_errors) > 5 * STEP


@functools.partial(jax.jit, static_argnames="num_paths")
def _multipath_errors(key, azimuths, num_paths):
    """SAR (relative channels over a hand-held twist) vs a static 2-antenna pair, same room."""
    separation, n = 0.06, N
    key_path, key_channel, key_ap, key_baseline = jax.random.split(key, 4)
    ap = jax.random.uniform(key_ap, (2,), minval=-10.0, maxval=10.0)
    offsets = jnp.asarray([[0.0, 0.0], [separation, 0.0]])
    path = twist_fn(key_path, n, 2 * math.pi, 0.01, 0.0, 0.0, 3.0)
    h = channels_fn(
        key_channel,
        ap,
        path.centres,
        path.true_orientations,
        offsets,
        LAMBDA,
        num_paths=num_paths,
        noise_std=0.1,
    )
    profile = sar_fn(
        aoa.relative_channels(h[:, 0], h[:, 1]),
        path.true_orientations,
        separation,
        LAMBDA,
        azimuths,
    )
    sar_error = jnp.abs(
        wrap_angle(azimuths[jnp.argmax(profile)] - rf.azimuth_to(ap, jnp.mean(path.centres, 0)))
    )
    baseline_orientation = jax.random.uniform(key_baseline, (), minval=-jnp.pi, maxval=jnp.pi)
    static = channels_fn(  # same key: the same reflections
        key_channel,
        ap,
        jnp.zeros((n, 2)),
        jnp.full((n,), baseline_orientation),
        offsets,
        LAMBDA,
        num_paths=num_paths,
        noise_std=0.1,
    )
    theta = phase_difference_fn(static[:, 0], static[:, 1], separation, LAMBDA)
    truth = rf.azimuth_to(ap, jnp.zeros(2))
    front = baseline_orientation + jnp.pi / 2 - theta
    back = baseline_orientation - jnp.pi / 2 + theta
    # generous to the baseline: the better of its two mirror solutions
    baseline_error = jnp.minimum(
        jnp.abs(wrap_angle(front - truth)), jnp.abs(wrap_angle(back - truth))
    )
    return sar_error, baseline_error


def test_phase_difference_baseline_single_path():
    ap = jnp.asarray([300.0, 120.0])
    offsets = jnp.asarray([[0.0, 0.0], [0.06, 0.0]])
    for orientation in (0.0, 1.0, -2.5):
        h = channels_fn(
            jax.random.PRNGKey(6),
            ap,
            jnp.zeros((N, 2)),
            jnp.full((N,), orientation),
            offsets,
            LAMBDA,
        )
        theta = phase_difference_fn(h[:, 0], h[:, 1], 0.06, LAMBDA)
        alpha = rf.azimuth_to(ap, jnp.zeros(2))
        expected = math.asin(math.cos(float(alpha) - orientation))  # <b, u> = sin(theta)
        assert float(theta) == pytest.approx(expected, abs=5e-3)


@pytest.mark.slow
def test_sar_beats_two_antenna_baseline_under_multipath(azimuths):
    errors = np.degrees(
        np.array(
            [
                _multipath_errors(jax.random.PRNGKey(seed), azimuths, num_paths=5)
                for seed in range(12)
            ]
        )
    )
    print(
        f"multipath AoA error (deg): SAR mean {errors[:, 0].mean():.1f} median "
        f"{np.median(errors[:, 0]):.1f}; 2-antenna baseline mean {errors[:, 1].mean():.1f} "
        f"median {np.median(errors[:, 1]):.1f}"
    )
    assert np.median(errors[:, 0]) < np.median(errors[:, 1])


# --------------------------------------------------------------------------- peaks


def numpy_peaks(spectrum, azimuths, k, min_separation):
    size = len(spectrum)
    peaks = [
        i
        for i in range(size)
        if spectrum[i] >= spectrum[i - 1] and spectrum[i] > spectrum[(i + 1) % size]
    ]
    peaks.sort(key=lambda i: -spectrum[i])
    chosen = []
    for i in peaks:
        if all(
            abs(math.remainder(azimuths[i] - azimuths[j], 2 * math.pi)) >= min_separation
            for j in chosen
        ):
            chosen.append(i)
    chosen = chosen[:k]
    angles = [azimuths[i] for i in chosen] + [0.0] * (k - len(chosen))
    values = [spectrum[i] for i in chosen] + [0.0] * (k - len(chosen))
    return (
        np.array(angles),
        np.array(values),
        np.array([True] * len(chosen) + [False] * (k - len(chosen))),
    )


def test_spectrum_peaks_against_numpy(azimuths):
    grid = np.asarray(azimuths, np.float64)
    rng = np.random.default_rng(7)
    for _ in range(5):
        centres = rng.uniform(-np.pi, np.pi, 4)
        heights = rng.uniform(0.2, 1.0, 4)
        widths = rng.uniform(0.05, 0.3, 4)
        gaps = np.remainder(grid[:, None] - centres[None, :] + np.pi, 2 * np.pi) - np.pi
        spectrum = (heights * np.exp(-0.5 * (gaps / widths) ** 2)).sum(1)
        spectrum = spectrum + 0.01 * rng.random(len(grid))  # many small local maxima too
        spectrum = spectrum.astype(np.float32)
        for k, separation in ((3, 0.3), (6, 0.0), (2, 1.0)):
            angles, values, valid = peaks_fn(
                jnp.asarray(spectrum), azimuths, k=k, min_separation=separation
            )
            ref_angles, ref_values, ref_valid = numpy_peaks(spectrum, grid, k, separation)
            np.testing.assert_array_equal(valid, ref_valid)
            np.testing.assert_allclose(values, ref_values, atol=1e-6)
            np.testing.assert_allclose(angles, ref_angles, atol=1e-6)


def test_spectrum_peaks_fewer_than_k(azimuths):
    spectrum = jnp.cos(azimuths - 1.0) + 1.0  # one peak, at 1.0
    angles, values, valid = peaks_fn(spectrum, azimuths, k=3, min_separation=0.5)
    np.testing.assert_array_equal(valid, [True, False, False])
    np.testing.assert_allclose(values[1:], 0.0)
    assert angle_error(angles[0], 1.0) <= STEP
    _, values, valid = peaks_fn(jnp.ones(NUM_AZIMUTHS), azimuths, k=2)
    np.testing.assert_array_equal(valid, [False, False])
    # wrap-around: the maximum at the grid's first sample is a peak only on the circle
    # the first sample (0.5) falls to the right but has the last (0.9) on its left
    ramp = jnp.linspace(0.5, 0.0, NUM_AZIMUTHS).at[-1].set(0.9)
    _, values, valid = peaks_fn(ramp, azimuths, k=2)
    np.testing.assert_array_equal(valid, [True, False])
    assert float(values[0]) == pytest.approx(0.9)
    _, values, valid = peaks_fn(ramp, azimuths, k=2, circular=False)
    np.testing.assert_array_equal(valid, [True, True])
    np.testing.assert_allclose(values, [0.9, 0.5])


# --------------------------------------------------------------------------- drift


@functools.partial(jax.jit, static_argnames="method")
def _drift_estimate(measured, times, channels, azimuths, method):
    return aoa.estimate_gyro_drift(
        channels,
        measured,
        times,
        0.1,
        LAMBDA,
        azimuths,
        method=method,
        drift_range=(-0.2, 0.2),
        num_drifts=41,
        num_steps=120,
        learning_rate=0.02,
    )


@pytest.mark.slow
@pytest.mark.parametrize("seed,drift", [(0, 0.05), (1, -0.08)])
def test_gyro_drift_recovered_by_grid_and_gradient(seed, drift):
    azimuths = jnp.linspace(-jnp.pi, jnp.pi, 180, endpoint=False)
    ap = jnp.asarray([6.0, -4.0])
    path = twist_fn(jax.random.PRNGKey(seed), N, 1.5 * math.pi, 0.01, 5e-4, drift, 4.0)
    h = channels_fn(
        jax.random.PRNGKey(50 + seed),
        ap,
        path.centres,
        path.true_orientations,
        jnp.asarray([[0.0, 0.0], [0.1, 0.0]]),
        LAMBDA,
        noise_std=0.05,
    )
    relative = aoa.relative_channels(h[:, 0], h[:, 1])
    grid = _drift_estimate(path.measured_orientations, path.times, relative, azimuths, "grid")
    gradient = _drift_estimate(
        path.measured_orientations, path.times, relative, azimuths, "gradient"
    )
    print(f"drift {drift}: grid {float(grid):.4f}, gradient {float(gradient):.4f}")
    assert abs(float(grid) - drift) < 0.012
    assert abs(float(gradient) - drift) < 0.012
    # compensating improves the focus and the azimuth
    compensated = aoa.compensate_gyro_drift(path.measured_orientations, path.times, grid)
    before = sharpness_fn(relative, path.measured_orientations, 0.1, LAMBDA, azimuths)
    after = sharpness_fn(relative, compensated, 0.1, LAMBDA, azimuths)
    assert float(after) > float(before)


@pytest.mark.slow
def test_gyro_drift_from_several_access_points_sums_their_sharpness():
    azimuths = jnp.linspace(-jnp.pi, jnp.pi, 180, endpoint=False)
    drift = 0.06
    path = twist_fn(jax.random.PRNGKey(3), N, 1.5 * math.pi, 0.01, 5e-4, drift, 4.0)
    offsets = jnp.asarray([[0.0, 0.0], [0.1, 0.0]])
    relative = []
    for index, ap in enumerate(([6.0, -4.0], [-5.0, 3.0], [2.0, 7.0])):
        h = channels_fn(
            jax.random.PRNGKey(60 + index), jnp.asarray(ap), path.centres,
            path.true_orientations, offsets, LAMBDA, noise_std=0.05,
        )  # fmt: skip
        relative.append(aoa.relative_channels(h[:, 0], h[:, 1]))
    relative = jnp.stack(relative)  # [K, N]
    joint = _drift_estimate(path.measured_orientations, path.times, relative, azimuths, "grid")
    assert abs(float(joint) - drift) < 0.012

    # The joint criterion is the sum of the single-AP ones: it scores its own estimate
    # at least as high as each AP's own estimate.
    def summed(d):
        compensated = aoa.compensate_gyro_drift(path.measured_orientations, path.times, d)
        return sum(float(sharpness_fn(h, compensated, 0.1, LAMBDA, azimuths)) for h in relative)

    for h in relative:
        single = _drift_estimate(path.measured_orientations, path.times, h, azimuths, "grid")
        assert summed(joint) >= summed(single) - 1e-4
    with pytest.raises(ValueError, match=r"channels\[0\]: channels and orientations"):
        aoa.estimate_gyro_drift(
            jnp.ones((2, N), jnp.complex64), path.measured_orientations[:-1],
            path.times[:-1], 0.1, LAMBDA, azimuths,
        )  # fmt: skip


# --------------------------------------------------------------------------- jit, vmap, grad


def test_jit_matches_eager(azimuths):
    rng = np.random.default_rng(8)
    h = jnp.asarray(rng.normal(size=(10, 8)) + 1j * rng.normal(size=(10, 8)), jnp.complex64)
    positions = uca_positions()
    orientations = full_turn(8)
    np.testing.assert_allclose(
        jax.jit(aoa.sar_spectrum)(h[0], orientations, 0.1, LAMBDA, azimuths),
        sar_fn(h[0], orientations, 0.1, LAMBDA, azimuths),
        atol=1e-6,
    )
    np.testing.assert_allclose(
        jax.jit(aoa.array_spectrum)(h, positions, UCA_LAMBDA, azimuths),
        aoa.array_spectrum(h, positions, UCA_LAMBDA, azimuths),
        atol=1e-6,
    )
    music = jax.jit(aoa.music_spectrum, static_argnames="num_sources")
    np.testing.assert_allclose(
        music(h, positions, UCA_LAMBDA, azimuths, num_sources=2),
        aoa.music_spectrum(h, positions, UCA_LAMBDA, azimuths, num_sources=2),
        atol=1e-4,
    )


@pytest.mark.slow
def test_vmap_over_access_points(azimuths):
    aps = jnp.asarray([[8.0, 5.0], [-6.0, 3.0], [1.0, -9.0]])
    blocked = jnp.asarray([False, False, True])
    keys = jax.random.split(jax.random.PRNGKey(9), 3)
    path = twist_fn(jax.random.PRNGKey(10), N, 2 * math.pi, 0.02, 0.0, 0.0, 3.0)
    offsets = jnp.asarray([[0.0, 0.0], [0.1, 0.0]])

    @jax.jit
    def azimuth_estimates(keys, aps, blocked):
        def one(key, ap, blocked):
            h = channels_fn(
                key,
                ap,
                path.centres,
                path.true_orientations,
                offsets,
                LAMBDA,
                num_paths=2,
                noise_std=0.02,
                blocked_direct=blocked,
                reflection_gain=(0.05, 0.05),
            )
            profile = sar_fn(
                aoa.relative_channels(h[:, 0], h[:, 1]),
                path.true_orientations,
                0.1,
                LAMBDA,
                azimuths,
            )
            return azimuths[jnp.argmax(profile)], profile

        return jax.vmap(one)(keys, aps, blocked)

    estimates, profiles = azimuth_estimates(keys, aps, blocked)
    assert profiles.shape == (3, NUM_AZIMUTHS)
    truth = jax.vmap(rf.azimuth_to, (0, None))(aps, jnp.mean(path.centres, 0))
    errors = angle_error(estimates, truth)
    assert np.all(errors[:2] <= 2 * STEP), errors  # the blocked AP has a weak direct path
    for i in range(3):  # vmap == a loop
        h = channels_fn(
            keys[i],
            aps[i],
            path.centres,
            path.true_orientations,
            offsets,
            LAMBDA,
            num_paths=2,
            noise_std=0.02,
            blocked_direct=blocked[i],
            reflection_gain=(0.05, 0.05),
        )
        single = sar_fn(
            aoa.relative_channels(h[:, 0], h[:, 1]), path.true_orientations, 0.1, LAMBDA, azimuths
        )
        np.testing.assert_allclose(profiles[i], single, atol=1e-4)


@pytest.mark.slow
def test_soft_argmax_gradients_match_finite_differences():
    with jax.enable_x64(True):
        azimuths = jnp.linspace(-jnp.pi, jnp.pi, 90, endpoint=False, dtype=jnp.float64)
        ap = jnp.asarray([7.0, 3.0], jnp.float64)
        orientations = jnp.linspace(0.0, 1.5 * jnp.pi, 40, dtype=jnp.float64)
        h = channels_fn(
            jax.random.PRNGKey(11),
            ap,
            jnp.zeros((40, 2), jnp.float64),
            orientations,
            jnp.float64(0.1),
            LAMBDA,
            num_paths=3,
            random_phase=False,
            noise_std=0.1,
        )
        assert h.dtype == jnp.complex128
        direction = jnp.asarray(np.random.default_rng(12).normal(size=40))

        def estimate(radius, t):  # channels rotated by t * direction
            rotated = h * jnp.exp(1j * t * direction)
            profile = aoa.sar_spectrum(rotated, orientations, radius, LAMBDA, azimuths)
            return aoa.soft_argmax_azimuth(profile, azimuths, 0.05)

        estimate_fn = jax.jit(estimate)
        gradients = jax.jit(jax.grad(estimate, argnums=(0, 1)))(jnp.float64(0.1), jnp.float64(0.0))
        eps = 1e-6
        for i, gradient in enumerate(gradients):
            shift = np.eye(2)[i] * eps
            numeric = (
                estimate_fn(0.1 + shift[0], shift[1]) - estimate_fn(0.1 - shift[0], -shift[1])
            ) / (2 * eps)
            assert abs(float(gradient)) > 1e-3
            assert float(gradient) == pytest.approx(float(numeric), rel=1e-5, abs=1e-8)
        # the soft-argmax sits near the hard argmax on a clean profile
        clean = jnp.exp(1j * 2 * jnp.pi / LAMBDA * 0.3 * jnp.cos(1.2 - orientations))
        profile = sar_fn(clean, orientations, 0.3, LAMBDA, azimuths)
        assert abs(float(aoa.soft_argmax_azimuth(profile, azimuths, 0.01)) - 1.2) < 0.02


def numpy_peak_power(h, orientations, radius, wavelength):
    """``max_alpha |(1/n) sum_i h_i exp(-j k r cos(alpha - phi_i))|^2`` by SciPy, float64."""

    def negative_power(alpha):
        phase = 2 * np.pi / wavelength * radius * np.cos(alpha - orientations)
        return -(abs(np.mean(h * np.exp(-1j * phase))) ** 2)

    grid = np.linspace(-np.pi, np.pi, 360, endpoint=False)
    start = grid[np.argmin([negative_power(a) for a in grid])]
    result = optimize.minimize_scalar(
        negative_power,
        bounds=(start - 0.02, start + 0.02),
        method="bounded",
        options={"xatol": 1e-10},
    )
    return -result.fun


@pytest.mark.slow
def test_sharpness_gradient_is_the_peak_value_gradient():
    """d S / d drift on a coarse grid (peak refined, then held fixed) against finite
    differences of the continuous peak value, maximised by SciPy in NumPy."""
    path = twist_fn(jax.random.PRNGKey(13), 60, 1.5 * math.pi, 0.0, 0.0, 0.05, 3.0)
    measured = np.asarray(path.measured_orientations, np.float64)
    times = np.asarray(path.times, np.float64)
    h = np.exp(
        1j * 2 * np.pi / LAMBDA * 0.1 * np.cos(0.7 - np.asarray(path.true_orientations, np.float64))
    )
    with jax.enable_x64(True):
        grid = jnp.linspace(-jnp.pi, jnp.pi, 90, endpoint=False, dtype=jnp.float64)

        def sharpness(drift):
            compensated = aoa.compensate_gyro_drift(
                jnp.asarray(measured), jnp.asarray(times), drift
            )
            return aoa.profile_sharpness(jnp.asarray(h), compensated, 0.1, LAMBDA, grid)

        value_and_grad = jax.jit(jax.value_and_grad(sharpness))
        for x in (0.01, 0.08):
            eps = 1e-5
            numeric = (
                numpy_peak_power(h, measured - (x + eps) * times, 0.1, LAMBDA)
                - numpy_peak_power(h, measured - (x - eps) * times, 0.1, LAMBDA)
            ) / (2 * eps)
            value, gradient = value_and_grad(jnp.float64(x))
            assert float(value) == pytest.approx(
                numpy_peak_power(h, measured - x * times, 0.1, LAMBDA), rel=1e-8
            )
            assert abs(numeric) > 1e-2
            assert float(gradient) == pytest.approx(numeric, rel=1e-4)
        drifts = jnp.linspace(0.0, 0.1, 11)
        values = jax.vmap(value_and_grad)(drifts)[0]
        assert int(jnp.argmax(values)) == 5  # the true drift, 0.05
        assert float(values[5]) == pytest.approx(1.0, abs=1e-6)


# --------------------------------------------------------------------------- simulator


def test_twist_path():
    path = twist_fn(jax.random.PRNGKey(14), N, 1.5 * math.pi, 0.02, 1e-3, 0.04, 5.0, 0.3)
    assert path.centres.shape == (N, 2) and path.times.shape == (N,)
    np.testing.assert_allclose(path.times[jnp.asarray([0, -1])], [0.0, 5.0], atol=1e-6)
    np.testing.assert_allclose(
        path.true_orientations[jnp.asarray([0, -1])],
        [0.3 - 0.75 * math.pi, 0.3 + 0.75 * math.pi],
        atol=1e-5,
    )
    walk = np.asarray(path.measured_orientations - path.true_orientations - 0.04 * path.times)
    assert walk[0] == 0.0
    assert 0.3e-3 < np.std(np.diff(walk)) < 2e-3
    assert 0.002 < float(jnp.std(path.centres)) < 0.06


def test_rotation_channels_shapes_and_noise():
    centres, orientations = jnp.zeros((N, 2)), full_turn(N)
    ap = jnp.asarray([5.0, 1.0])
    one = channels_fn(
        jax.random.PRNGKey(15), ap, centres, orientations, 0.1, LAMBDA, random_phase=False
    )
    two = channels_fn(
        jax.random.PRNGKey(15),
        ap,
        centres,
        orientations,
        jnp.zeros((2, 2)),
        LAMBDA,
        num_paths=2,
        noise_std=0.3,
        reflection_gain=(0.05, 0.05),
    )
    assert one.shape == (N,) and two.shape == (N, 2)
    np.testing.assert_allclose(jnp.abs(one), 1.0, atol=1e-5)  # one path, unit amplitude
    # antennas at the same place: their difference is pure noise, E|n1 - n2|^2 = 2 sigma^2
    assert float(jnp.mean(jnp.abs(two[:, 0] - two[:, 1]) ** 2)) == pytest.approx(0.18, rel=0.35)


# --------------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    "call,match",
    [
        (
            lambda az: aoa.sar_spectrum(jnp.ones(5, jnp.complex64), jnp.zeros(6), 0.1, 0.125, az),
            "same length",
        ),
        (
            lambda az: aoa.sar_spectrum(
                jnp.asarray([1.0, jnp.nan, 1.0]) + 0j, jnp.zeros(3), 0.1, 0.125, az
            ),
            "non-finite",
        ),
        (
            lambda az: aoa.sar_spectrum(jnp.ones(3) + 0j, jnp.zeros(3), 0.1, 0.125, jnp.zeros(0)),
            "azimuths is empty",
        ),
        (lambda az: aoa.sar_spectrum(jnp.ones((3, 2)) + 0j, jnp.zeros(3), 0.1, 0.125, az), "1-D"),
        (lambda az: aoa.sar_spectrum(jnp.ones(3) + 0j, jnp.zeros(3), -0.1, 0.125, az), "radius"),
        (lambda az: aoa.sar_spectrum(jnp.ones(3) + 0j, jnp.zeros(3), 0.1, 0.0, az), "wavelength"),
        (
            lambda az: aoa.sar_spectrum_3d(
                jnp.ones(3) + 0j, jnp.zeros(3), 0.1, 0.125, az, jnp.zeros(0)
            ),
            "polar_angles is empty",
        ),
        (lambda az: aoa.array_spectrum(jnp.ones((4, 7)) + 0j, uca_positions(), 0.123, az), "M = 8"),
        (
            lambda az: aoa.array_spectrum(jnp.ones((4, 8)) + 0j, jnp.zeros((8, 3)), 0.123, az),
            "antenna_positions",
        ),
        (
            lambda az: aoa.music_spectrum(
                jnp.ones((4, 8)) + 0j, uca_positions(), 0.123, az, num_sources=8
            ),
            "num_sources",
        ),
        (
            lambda az: aoa.phase_difference_aoa(jnp.ones(4) + 0j, jnp.ones(5) + 0j, 0.06, 0.125),
            "same length",
        ),
        (lambda az: aoa.spectrum_peaks(jnp.ones(10), az, k=2), "same length"),
        (lambda az: aoa.spectrum_peaks(jnp.ones(NUM_AZIMUTHS), az, k=0), "k must be"),
        (lambda az: aoa.soft_argmax_azimuth(jnp.ones(NUM_AZIMUTHS), az, 0.0), "temperature"),
        (
            lambda az: aoa.estimate_gyro_drift(
                jnp.ones(3) + 0j, jnp.zeros(3), jnp.zeros(4), 0.1, 0.125, az
            ),
            "times and orientations",
        ),
        (
            lambda az: aoa.estimate_gyro_drift(
                jnp.ones(3) + 0j, jnp.zeros(3), jnp.zeros(3), 0.1, 0.125, az, method="newton"
            ),
            "method",
        ),
        (
            lambda az: rf.rotation_channels(
                jax.random.PRNGKey(0), jnp.zeros(4), jnp.zeros((3, 2)), jnp.zeros(3), 0.1
            ),
            "ap_position",
        ),
        (
            lambda az: rf.rotation_channels(
                jax.random.PRNGKey(0), jnp.ones(2), jnp.zeros((3, 2)), jnp.zeros(4), 0.1
            ),
            "orientations",
        ),
        (
            lambda az: rf.rotation_channels(
                jax.random.PRNGKey(0),
                jnp.ones(2),
                jnp.zeros((3, 2)),
                jnp.zeros(3),
                jnp.zeros((2, 3)),
            ),
            "antenna_offsets",
        ),
    ],
)
def test_bad_input_raises_value_error(azimuths, call, match):
    with pytest.raises(ValueError, match=match):
        call(azimuths)


def test_non_finite_check_skipped_under_jit(azimuths):
    """Under jit the values are traced: no check, and NaN channels give NaN (not an error)."""
    bad = jnp.asarray([1.0, jnp.nan, 1.0]) + 0j
    out = jax.jit(aoa.sar_spectrum)(bad, jnp.zeros(3), 0.1, 0.125, azimuths)
    assert out.shape == (NUM_AZIMUTHS,)
    with pytest.raises(ValueError, match="same length"):  # shapes are still checked
        jax.jit(aoa.sar_spectrum)(jnp.ones(5) + 0j, jnp.zeros(6), 0.1, 0.125, azimuths)
