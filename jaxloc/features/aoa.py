"""Angle-of-arrival (AoA) spectra: synthetic-aperture (SAR) profiles of a rotating device,
Bartlett and MUSIC spectra of a physical antenna array, peaks, and gyroscope-drift calibration.

Kumar, Gil, Katabi, Rus, "Accurate indoor localization with zero start-up cost"
("Ubicarse", MobiCom 2014).

**Angle convention.** Every angle is in radians. An azimuth ``alpha`` is measured
counter-clockwise from the +x axis of the frame the orientations (or antenna positions)
are given in, and names the direction *from the device towards the source*:
``u(alpha) = (cos alpha, sin alpha)``. (The BLE UCA data set uses a compass convention,
0 along +y and clockwise; ``experiments/ble_aoa.py`` converts with
``alpha = pi/2 - compass``.) A polar angle ``beta`` is measured from the +z axis, so a
source in the horizontal plane has ``beta = pi/2`` and
``u(alpha, beta) = (sin beta cos alpha, sin beta sin alpha, cos beta)``.

**Channel convention.** A narrowband channel accumulates the phase ``-2 pi d / lambda``
over a propagation distance ``d``. For a far-field source in direction ``u`` an antenna
at position ``p`` is ``<p, u>`` closer to it than the origin, so its channel is
``h(p) = g exp(+j (2 pi / lambda) <p, u>)`` (``g`` a common complex gain).
:mod:`jaxloc.sim.rf` simulates exactly this.

**SAR profile (one antenna).** Snapshot ``i`` has the antenna at
``p_i = c + r (cos phi_i, sin phi_i)`` (``phi_i`` the orientation of the antenna arm,
from the gyroscope) and channel ``h_i``. The power profile

    P(alpha) = | (1/n) sum_i h_i exp(-j (2 pi / lambda) r cos(alpha - phi_i)) |^2

multiplies each snapshot by the conjugate of the channel a source at ``alpha`` would
give, so it peaks at the source's azimuth; with a polar angle the phase has the extra
factor ``sin(beta)``. Profiles are normalised to a maximum of 1.

**Translation-resilient SAR (two antennas).** With two antennas on the device, antenna 2
at ``r (cos phi_i, sin phi_i)`` from antenna 1, the relative channel
``h^_i = h_2i conj(h_1i)`` is ``|g|^2 exp(+j (2 pi / lambda) r cos(alpha - phi_i))``:
the unknown translation of the device and the common phase offset of each snapshot
(CFO, detection delay) cancel, and the same profile applies with ``h^`` and
``radius = separation`` (:func:`relative_channels`).

**Physical arrays.** An ``M``-element array at positions ``x_m`` (metres, ``[M, 2]``) has
steering vectors ``a_m(alpha) = exp(+j (2 pi / lambda) <x_m, u(alpha)>)``. The Bartlett
(delay-and-sum) spectrum is ``P(alpha) = (1/T) sum_t |a(alpha)^H y_t|^2`` over snapshots
``y_t``; MUSIC is ``1 / ||E_n^H a(alpha)||^2`` with ``E_n`` the noise subspace of the
sample covariance. A SAR profile is the Bartlett spectrum of the synthetic array
``x_i = r (cos phi_i, sin phi_i)`` with one snapshot (tested).

**Gyroscope drift.** The compensated orientations are ``phi_i = phi_measured_i - drift t_i``;
the drift that maximises :func:`profile_sharpness` is the estimate
(:func:`estimate_gyro_drift`, grid search or optax gradient ascent).

**Shapes and static arguments.** Channels ``[N]`` (complex), orientations and times
``[N]``, azimuth grid ``[A]``, polar grid ``[E]``, snapshots ``[T, M]``. ``k``,
``num_sources``, ``method``, ``num_drifts`` and ``num_steps`` fix shapes or code paths:
static under ``jit``. Shape checks run at trace time; value checks (non-finite channels,
non-positive radius or wavelength) run only on concrete inputs, never under ``jit``.
Everything except :func:`music_spectrum` (``eigh``), :func:`spectrum_peaks` (an ``argmax``)
and :func:`phase_difference_aoa` (``arcsin`` at ``|x| = 1``) is differentiable.

Example:
    >>> from jaxloc.sim import rf
    >>> times = jnp.linspace(0.0, 4.0, 200)                              # [N] seconds
    >>> orientations = 1.5 * jnp.pi * times / 4.0                        # the arm turns 270 deg
    >>> radius, wavelength = 0.1, rf.WAVELENGTH_2_4GHZ
    >>> u = jnp.array([jnp.cos(0.8), jnp.sin(0.8)])                      # a source at 0.8 rad
    >>> centre = 0.02 * jnp.stack([jnp.sin(3 * times), jnp.cos(2 * times)], axis=1)  # shaking
    >>> arm = radius * jnp.stack([jnp.cos(orientations), jnp.sin(orientations)], axis=1)
    >>> k = 2 * jnp.pi / wavelength                                      # far-field channels
    >>> h1, h2 = jnp.exp(1j * k * (centre @ u)), jnp.exp(1j * k * ((centre + arm) @ u))
    >>> h = relative_channels(h1, h2)                   # [N]: the translation cancels
    >>> azimuths = jnp.linspace(-jnp.pi, jnp.pi, 360, endpoint=False)    # [A]
    >>> profile = sar_spectrum(h, orientations, radius, wavelength, azimuths)
    >>> angles, values, valid = spectrum_peaks(profile, azimuths, k=3, min_separation=0.3)
    >>> round(float(angles[0]), 2), float(values[0])                     # the strongest peak
    (0.8, 1.0)
    >>> measured = orientations + 0.05 * times          # a gyroscope drifting 0.05 rad/s
    >>> round(float(estimate_gyro_drift(h, measured, times, radius, wavelength, azimuths)), 3)
    0.05
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jaxtyping import Array, Bool, Complex, Float

from jaxloc._validation import concrete, scalar, static_int
from jaxloc.geometry import atan2, circular_mean, sincos, wrap_angle

__all__ = [
    "array_spectrum",
    "compensate_gyro_drift",
    "estimate_gyro_drift",
    "music_spectrum",
    "phase_difference_aoa",
    "profile_sharpness",
    "relative_channels",
    "sar_power",
    "sar_spectrum",
    "sar_spectrum_3d",
    "soft_argmax_azimuth",
    "spectrum_peaks",
    "steering_vectors",
]

_DRIFT_METHODS = ("grid", "gradient")


# --------------------------------------------------------------------------- checks


def _complex_dtype(*arrays):
    dtype = jnp.result_type(*arrays, jnp.complex64)
    return dtype if jnp.issubdtype(dtype, jnp.complexfloating) else jnp.complex64


def _real_dtype(*arrays):
    return jnp.finfo(_complex_dtype(*arrays)).dtype


def _check_finite(name: str, values) -> None:
    values = concrete(values)
    if values is not None and not np.all(np.isfinite(values)):
        bad = int(np.size(values) - np.count_nonzero(np.isfinite(values)))
        raise ValueError(f"{name} contains {bad} non-finite value(s) (NaN or inf)")


def _check_vector(name: str, values, complex_values: bool = False) -> Array:
    array = jnp.asarray(values)
    if array.ndim != 1:
        raise ValueError(f"{name} must be a 1-D array, got shape {tuple(array.shape)}")
    if array.shape[0] == 0:
        raise ValueError(f"{name} is empty (size zero)")
    if not complex_values and jnp.issubdtype(array.dtype, jnp.complexfloating):
        raise ValueError(f"{name} must be real, got dtype {array.dtype}")
    _check_finite(name, array)
    return array


def _check_channels(name: str, channels, orientations) -> tuple[Array, Array]:
    channels = _check_vector(f"{name} channels", channels, complex_values=True)
    orientations = _check_vector(f"{name} orientations", orientations)
    if channels.shape[0] != orientations.shape[0]:
        raise ValueError(
            f"{name}: channels and orientations must have the same length, "
            f"got {channels.shape[0]} and {orientations.shape[0]}"
        )
    return channels, orientations


def _check_snapshots(name: str, snapshots, antenna_positions) -> tuple[Array, Array]:
    positions = jnp.asarray(antenna_positions)
    if positions.ndim != 2 or positions.shape[1] != 2 or positions.shape[0] == 0:
        raise ValueError(
            f"{name} antenna_positions must have shape [M, 2] with M >= 1, "
            f"got {tuple(positions.shape)}"
        )
    _check_finite(f"{name} antenna_positions", positions)
    snapshots = jnp.asarray(snapshots)
    if snapshots.ndim == 0 or snapshots.shape[-1] != positions.shape[0]:
        raise ValueError(
            f"{name} snapshots must have shape [..., M] with M = {positions.shape[0]} "
            f"antennas, got {tuple(snapshots.shape)}"
        )
    snapshots = snapshots.reshape(-1, positions.shape[0])
    if snapshots.shape[0] == 0:
        raise ValueError(f"{name} snapshots is empty (no snapshot)")
    _check_finite(f"{name} snapshots", snapshots)
    return snapshots, positions


def _normalise_max(power: Array) -> Array:
    """``power / max(power)``; all zeros (not NaN) for an all-zero power, gradient-safe."""
    peak = jnp.max(power)
    safe = jnp.where(peak > 0, peak, jnp.ones_like(peak))
    return jnp.where(peak > 0, power / safe, jnp.zeros_like(power))


# --------------------------------------------------------------------------- SAR profiles


def _sar_sum(channels, orientations, radius, wavelength, azimuths, sin_polar):
    """Real and imaginary parts ``[A, E]`` of ``(1/n) sum_i h_i exp(-j k r s cos(alpha - phi_i))``.

    ``s = sin(beta)``.

    ``sin_polar`` is ``[1, E, 1]`` (``[1, 1, 1]`` of ones for the 2-D profile).

    Written in real arithmetic (cos / sin of the phase, no complex exponential), which
    is faster on XLA's CPU backend and keeps the gradients real.
    """
    real = _real_dtype(channels)
    channels = channels.astype(_complex_dtype(channels))
    orientations = orientations.astype(real)
    wavenumber_radius = (2.0 * math.pi) * jnp.asarray(radius, real) / jnp.asarray(wavelength, real)
    # cos(alpha - phi) = cos alpha cos phi + sin alpha sin phi: trigonometry on [A] and
    # [N] only; the [A, E, N] phases go through the vectorised geometry.sincos (XLA's CPU
    # sine and cosine are scalar routines, several times slower).
    sin_a, cos_a = sincos(azimuths.astype(real))
    sin_o, cos_o = sincos(orientations)
    cos_arg = cos_a[:, None] * cos_o[None, :] + sin_a[:, None] * sin_o[None, :]  # [A, N]
    phase = wavenumber_radius * sin_polar * cos_arg[:, None, :]  # [A, E, N] (or [A, 1, N])
    sin_phase, cos_phase = sincos(phase)
    h_re, h_im = jnp.real(channels), jnp.imag(channels)
    # (h_re + j h_im)(cos - j sin) = (h_re cos + h_im sin) + j (h_im cos - h_re sin), the
    # sums over snapshots as matrix-vector products (a library call, not a scalar loop).
    scale = 1.0 / channels.shape[0]
    total_re = (cos_phase @ h_re + sin_phase @ h_im) * scale
    total_im = (cos_phase @ h_im - sin_phase @ h_re) * scale
    return total_re, total_im


def sar_power(
    channels: Complex[Array, "N"],
    orientations: Float[Array, "N"],
    radius: float | Float[Array, ""],
    wavelength: float | Float[Array, ""],
    azimuths: Float[Array, "A"],
) -> Float[Array, "A"]:
    """The *unnormalised* SAR power ``|(1/n) sum_i h_i exp(-j k r cos(alpha - phi_i))|^2``.

    :func:`sar_spectrum` is this divided by its maximum; :func:`profile_sharpness` needs
    the raw power. Same arguments and checks as :func:`sar_spectrum`.
    """
    channels, orientations = _check_channels("sar_power", channels, orientations)
    azimuths = _check_vector("sar_power azimuths", azimuths)
    radius = scalar("sar_power radius", radius, low=0.0, low_open=True)
    wavelength = scalar("sar_power wavelength", wavelength, low=0.0, low_open=True)
    one = jnp.ones((1, 1, 1), _real_dtype(channels))
    total_re, total_im = _sar_sum(channels, orientations, radius, wavelength, azimuths, one)
    return (total_re**2 + total_im**2)[:, 0]


def sar_spectrum(
    channels: Complex[Array, "N"],
    orientations: Float[Array, "N"],
    radius: float | Float[Array, ""],
    wavelength: float | Float[Array, ""],
    azimuths: Float[Array, "A"],
) -> Float[Array, "A"]:
    """2-D circular SAR power profile ``P(alpha)``, normalised to a maximum of 1.

    ``P(alpha) = |(1/n) sum_i h_i exp(-j (2 pi / lambda) r cos(alpha - phi_i))|^2`` with
    ``h_i`` the channel of snapshot ``i`` (one antenna, or :func:`relative_channels` of
    two), ``phi_i`` the antenna arm's orientation in radians, ``r`` the arm (or the
    antenna separation) in metres and ``lambda`` the wavelength in metres. A far-field
    source at azimuth ``alpha0`` (channel ``exp(+j 2 pi / lambda <p_i, u(alpha0)>)``, see
    the module docstring) gives the maximum at ``alpha0``.

    Args:
        channels: complex channels ``[N]``.
        orientations: ``phi_i`` ``[N]``, radians, counter-clockwise from +x.
        radius: ``r > 0`` (may be traced, e.g. for ``jax.grad``).
        wavelength: ``lambda > 0``.
        azimuths: the grid ``[A]`` to evaluate on.

    Returns:
        ``[A]`` in ``[0, 1]`` (all zeros if every channel is zero).
    """
    return _normalise_max(sar_power(channels, orientations, radius, wavelength, azimuths))


def sar_spectrum_3d(
    channels: Complex[Array, "N"],
    orientations: Float[Array, "N"],
    radius: float | Float[Array, ""],
    wavelength: float | Float[Array, ""],
    azimuths: Float[Array, "A"],
    polar_angles: Float[Array, "E"],
) -> Float[Array, "A E"]:
    """SAR profile over azimuth and polar angle, ``[A, E]``, normalised to a maximum of 1.

    ``P(alpha, beta) = |(1/n) sum_i h_i exp(-j (2 pi / lambda) r sin(beta) cos(alpha - phi_i))|^2``
    for an antenna circling in the horizontal plane; ``beta`` is measured from +z
    (``pi/2`` = horizontal). The horizontal aperture cannot tell ``beta`` from
    ``pi - beta`` (above / below the plane): pass polar angles in ``[0, pi/2]``.
    """
    name = "sar_spectrum_3d"
    channels, orientations = _check_channels(name, channels, orientations)
    azimuths = _check_vector(f"{name} azimuths", azimuths)
    polar_angles = _check_vector(f"{name} polar_angles", polar_angles)
    radius = scalar(f"{name} radius", radius, low=0.0, low_open=True)
    wavelength = scalar(f"{name} wavelength", wavelength, low=0.0, low_open=True)
    sin_polar = jnp.sin(polar_angles.astype(_real_dtype(channels)))[None, :, None]  # [1, E, 1]
    total_re, total_im = _sar_sum(channels, orientations, radius, wavelength, azimuths, sin_polar)
    return _normalise_max(total_re**2 + total_im**2)


def relative_channels(h1: Complex[Array, "N"], h2: Complex[Array, "N"]) -> Complex[Array, "N"]:
    """Translation-resilient relative channel ``h^ = h2 conj(h1)`` ``[N]``.

    With antenna 2 at ``r (cos phi_i, sin phi_i)`` from antenna 1, ``h^_i`` depends only on
    ``phi_i`` and the source direction: the device's translation and the per-snapshot
    common phase offset cancel. Use it in :func:`sar_spectrum` with ``radius`` = the
    antenna separation and ``phi_i`` = the orientation of the vector antenna 1 -> 2.
    """
    h1 = jnp.asarray(h1)
    h2 = jnp.asarray(h2)
    if h1.shape != h2.shape:
        raise ValueError(
            f"relative_channels: h1 and h2 must have the same shape, "
            f"got {tuple(h1.shape)} and {tuple(h2.shape)}"
        )
    return h2 * jnp.conj(h1)


# --------------------------------------------------------------------------- arrays


def steering_vectors(
    antenna_positions: Float[Array, "M 2"],
    wavelength: float | Float[Array, ""],
    azimuths: Float[Array, "A"],
) -> Complex[Array, "A M"]:
    """``a_m(alpha) = exp(+j (2 pi / lambda) (x_m cos alpha + y_m sin alpha))``, ``[A, M]``.

    The channel a unit far-field source at ``alpha`` gives antenna ``m`` at ``(x_m, y_m)``
    (metres, relative to the array's reference point).
    """
    positions = jnp.asarray(antenna_positions)
    if positions.ndim != 2 or positions.shape[1] != 2 or positions.shape[0] == 0:
        raise ValueError(
            f"steering_vectors antenna_positions must have shape [M, 2] with M >= 1, "
            f"got {tuple(positions.shape)}"
        )
    azimuths = _check_vector("steering_vectors azimuths", azimuths)
    wavelength = scalar("steering_vectors wavelength", wavelength, low=0.0, low_open=True)
    real = jnp.result_type(positions, azimuths, jnp.float32)
    azimuths = azimuths.astype(real)
    positions = positions.astype(real)
    wavenumber = (2.0 * math.pi) / jnp.asarray(wavelength, real)
    along = (
        jnp.cos(azimuths)[:, None] * positions[None, :, 0]
        + jnp.sin(azimuths)[:, None] * positions[None, :, 1]
    )
    phase = wavenumber * along
    return jax.lax.complex(jnp.cos(phase), jnp.sin(phase))


def array_spectrum(
    snapshots: Complex[Array, "... M"],
    antenna_positions: Float[Array, "M 2"],
    wavelength: float | Float[Array, ""],
    azimuths: Float[Array, "A"],
) -> Float[Array, "A"]:
    """Bartlett (delay-and-sum) spectrum ``(1/T) sum_t |a(alpha)^H y_t|^2``, max 1, ``[A]``.

    ``snapshots`` is one snapshot ``[M]`` or several ``[T, M]`` (any leading axes are
    flattened into ``T``). A snapshot's common phase (CFO) does not matter. With the
    SAR positions ``r (cos phi_i, sin phi_i)`` and the channels as one snapshot this is
    :func:`sar_spectrum`.
    """
    snapshots, positions = _check_snapshots("array_spectrum", snapshots, antenna_positions)
    steering = steering_vectors(positions, wavelength, azimuths)  # [A, M]
    dtype = _complex_dtype(snapshots, steering)
    snapshots = snapshots.astype(dtype)
    steering = steering.astype(dtype)
    num_snapshots, num_antennas = snapshots.shape
    if num_snapshots <= num_antennas:
        beams = snapshots @ jnp.conj(steering).T  # [T, A]
        power = jnp.mean(jnp.real(beams) ** 2 + jnp.imag(beams) ** 2, axis=0)
    else:
        # The same sum as a^H R a with R = (1/T) sum_t y_t y_t^H: O(T M^2 + A M^2)
        # instead of O(T A M).
        covariance = (snapshots.T @ jnp.conj(snapshots)) / num_snapshots  # R[m, n] = E[y_m y_n*]
        power = jnp.real(jnp.einsum("am,mn,an->a", jnp.conj(steering), covariance, steering))
    return _normalise_max(power)


def music_spectrum(
    snapshots: Complex[Array, "T M"],
    antenna_positions: Float[Array, "M 2"],
    wavelength: float | Float[Array, ""],
    azimuths: Float[Array, "A"],
    num_sources: int = 1,
) -> Float[Array, "A"]:
    """MUSIC pseudo-spectrum ``1 / ||E_n^H a(alpha)||^2``, normalised to a maximum of 1, ``[A]``.

    ``R = (1/T) sum_t y_t y_t^H`` (``T >= 1`` snapshots ``[T, M]`` or one ``[M]``); its
    ``M - num_sources`` eigenvectors of smallest eigenvalue span the noise subspace
    ``E_n``. With ``T = 1`` (or coherent multipath) ``R`` has rank one: one source is
    still resolved, several coherent sources are not (no spatial smoothing is done).
    ``||E_n^H a||^2 / M`` is floored at ``1e-20`` so the exact source direction gives a
    large finite value, not ``inf``. Not meant for ``jax.grad`` (``eigh`` of a
    near-degenerate noise subspace).
    """
    snapshots, positions = _check_snapshots("music_spectrum", snapshots, antenna_positions)
    num_antennas = positions.shape[0]
    num_sources = static_int("music_spectrum num_sources", num_sources)
    if num_sources >= num_antennas:
        raise ValueError(
            f"music_spectrum num_sources ({num_sources}) must be < the number of antennas "
            f"({num_antennas})"
        )
    steering = steering_vectors(positions, wavelength, azimuths)  # [A, M]
    dtype = _complex_dtype(snapshots, steering)
    snapshots = snapshots.astype(dtype)
    covariance = snapshots.T @ jnp.conj(snapshots) / snapshots.shape[0]  # [M, M]
    _, vectors = jnp.linalg.eigh(covariance)  # ascending eigenvalues
    noise = vectors[:, : num_antennas - num_sources]  # [M, M - K]
    projection = steering.astype(dtype) @ jnp.conj(noise)  # [A, M - K] = (E_n^H a)^T
    residual = jnp.sum(jnp.real(projection) ** 2 + jnp.imag(projection) ** 2, axis=-1)
    residual = jnp.maximum(residual / num_antennas, 1e-20)
    return _normalise_max(1.0 / residual)


def phase_difference_aoa(
    h1: Complex[Array, "N"],
    h2: Complex[Array, "N"],
    separation: float | Float[Array, ""],
    wavelength: float | Float[Array, ""],
) -> Float[Array, ""]:
    """The two-antenna phase-difference AoA baseline, ``theta`` in ``[-pi/2, pi/2]``.

    ``theta = arcsin(lambda dpsi / (2 pi d))`` with ``dpsi = arg(sum_i h2_i conj(h1_i))``
    (the circular mean of the phase differences of ``N`` snapshots of a *static* pair)
    and ``d`` the separation (``arcsin``'s argument is clipped to ``[-1, 1]``). ``theta``
    is measured from the baseline's normal, positive towards antenna 2: the source
    direction ``u`` has ``<b, u> = sin(theta)`` with ``b`` the unit vector antenna 1 -> 2.
    A linear pair cannot tell front from back: with ``b`` at orientation ``phi_b`` both
    azimuths ``phi_b + pi/2 - theta`` and ``phi_b - pi/2 + theta`` fit. With
    ``d > lambda / 2`` the phase also wraps (more ambiguous solutions).
    """
    h1 = _check_vector("phase_difference_aoa h1", h1, complex_values=True)
    h2 = _check_vector("phase_difference_aoa h2", h2, complex_values=True)
    if h1.shape != h2.shape:
        raise ValueError(
            f"phase_difference_aoa: h1 and h2 must have the same length, "
            f"got {h1.shape[0]} and {h2.shape[0]}"
        )
    separation = scalar("phase_difference_aoa separation", separation, low=0.0, low_open=True)
    wavelength = scalar("phase_difference_aoa wavelength", wavelength, low=0.0, low_open=True)
    total = jnp.sum(relative_channels(h1, h2))
    phase = atan2(jnp.imag(total), jnp.real(total))
    ratio = phase * wavelength / (2.0 * math.pi * separation)
    return jnp.arcsin(jnp.clip(ratio, -1.0, 1.0))


# --------------------------------------------------------------------------- peaks


def _check_spectrum(name: str, spectrum, azimuths):
    """A spectrum and its azimuth grid: two non-empty vectors of one length."""
    spectrum = _check_vector(f"{name} spectrum", spectrum)
    azimuths = _check_vector(f"{name} azimuths", azimuths)
    if spectrum.shape != azimuths.shape:
        raise ValueError(
            f"{name}: spectrum and azimuths must have the same length, "
            f"got {spectrum.shape[0]} and {azimuths.shape[0]}"
        )
    return spectrum, azimuths


def spectrum_peaks(
    spectrum: Float[Array, "A"],
    azimuths: Float[Array, "A"],
    k: int = 3,
    min_separation: float = 0.0,
    circular: bool = True,
) -> tuple[Float[Array, "K"], Float[Array, "K"], Bool[Array, "K"]]:
    """The ``k`` highest local maxima of a spectrum, at least ``min_separation`` rad apart.

    A local maximum is a sample ``>=`` its left neighbour and ``>`` its right one (the last
    sample of a plateau; a constant spectrum has none). With ``circular=True`` the grid
    wraps (first and last samples are neighbours: pass a full-circle grid with no
    duplicated endpoint) and separations are circular; otherwise the end samples compare
    with their one neighbour. Peaks are taken greedily in descending value, each
    suppressing the others within ``min_separation`` (non-maximum suppression).

    Returns:
        ``(angles [k], values [k], valid [k])`` sorted by value, descending; where fewer
        than ``k`` peaks exist the rest have ``valid=False``, value 0 and angle 0.
    """
    spectrum, azimuths = _check_spectrum("spectrum_peaks", spectrum, azimuths)
    k = static_int("spectrum_peaks k", k)
    separation = float(min_separation)
    if not math.isfinite(separation) or separation < 0:
        raise ValueError(f"spectrum_peaks min_separation must be >= 0, got {min_separation}")
    size = spectrum.shape[0]
    if circular:
        left, right = jnp.roll(spectrum, 1), jnp.roll(spectrum, -1)
    else:
        low = jnp.asarray(-jnp.inf, spectrum.dtype)
        left = jnp.concatenate([low[None], spectrum[:-1]])
        right = jnp.concatenate([spectrum[1:], low[None]])
    is_peak = (spectrum >= left) & (spectrum > right)
    candidates = jnp.where(is_peak, spectrum, -jnp.inf)
    index = jnp.arange(size)
    angles, values, valid = [], [], []
    for _ in range(k):
        best = jnp.argmax(candidates)
        found = candidates[best] > -jnp.inf
        angle = azimuths[best]
        gap = angle - azimuths
        gap = jnp.abs(wrap_angle(gap) if circular else gap)
        candidates = jnp.where((gap < separation) | (index == best), -jnp.inf, candidates)
        angles.append(jnp.where(found, angle, jnp.zeros_like(angle)))
        values.append(jnp.where(found, spectrum[best], jnp.zeros_like(spectrum[best])))
        valid.append(found)
    return jnp.stack(angles), jnp.stack(values), jnp.stack(valid)


def soft_argmax_azimuth(
    spectrum: Float[Array, "A"],
    azimuths: Float[Array, "A"],
    temperature: float | Float[Array, ""],
) -> Float[Array, ""]:
    """Differentiable circular soft-argmax: ``atan2(sum w sin(alpha), sum w cos(alpha))``.

    ``w = softmax(P / temperature)`` (:func:`jaxloc.geometry.circular_mean`; 0 when the
    resultant vanishes); as ``temperature -> 0`` this tends to the azimuth of
    the maximum (``0.01`` to ``0.05`` suits a max-normalised spectrum on a 1-degree grid).
    """
    spectrum, azimuths = _check_spectrum("soft_argmax_azimuth", spectrum, azimuths)
    temperature = scalar("soft_argmax_azimuth temperature", temperature, low=0.0, low_open=True)
    return circular_mean(azimuths, jax.nn.softmax(spectrum / temperature))


# --------------------------------------------------------------------------- gyro drift


def compensate_gyro_drift(
    orientations: Float[Array, "N"],
    times: Float[Array, "N"],
    drift: float | Float[Array, ""],
) -> Float[Array, "N"]:
    """Drift-compensated orientations ``phi_measured - drift * t`` (drift in rad/s)."""
    orientations = jnp.asarray(orientations)
    return orientations - jnp.asarray(drift, orientations.dtype) * jnp.asarray(times)


def _refined_peak(power: Float[Array, "A"], azimuths: Float[Array, "A"]) -> Float[Array, ""]:
    """Azimuth of the vertex of the parabola through the best grid sample and its two
    (circular) neighbours, clamped between the neighbours; no gradient flows through it."""
    power, azimuths = jax.lax.stop_gradient((power, azimuths))
    best = jnp.argmax(power)
    size = power.shape[0]
    left, right = (best - 1) % size, (best + 1) % size
    x_left = wrap_angle(azimuths[left] - azimuths[best])
    x_right = wrap_angle(azimuths[right] - azimuths[best])
    f_left, f_mid, f_right = power[left], power[best], power[right]
    numerator = x_left**2 * (f_mid - f_right) - x_right**2 * (f_mid - f_left)
    denominator = x_right * (f_mid - f_left) - x_left * (f_mid - f_right)
    ok = denominator > 0
    safe = jnp.where(ok, denominator, jnp.ones_like(denominator))
    offset = jnp.where(ok, -0.5 * numerator / safe, jnp.zeros_like(numerator))
    low, high = jnp.minimum(x_left, x_right), jnp.maximum(x_left, x_right)
    return azimuths[best] + jnp.clip(offset, low, high)


def profile_sharpness(
    channels: Complex[Array, "N"],
    orientations: Float[Array, "N"],
    radius: float | Float[Array, ""],
    wavelength: float | Float[Array, ""],
    azimuths: Float[Array, "A"],
) -> Float[Array, ""]:
    """Focus of the SAR profile: its peak power over the channels' mean energy, in ``[0, 1]``.

    ``S = P(alpha*) / ((1/n) sum_i |h_i|^2)`` with ``P`` the unnormalised :func:`sar_power`
    and ``alpha*`` its peak: the best grid azimuth refined by a parabola through it and
    its two neighbours (the grid is treated as circular: pass an evenly spaced full
    circle), then by two Newton steps on the continuous ``P(alpha)`` (each at most one
    grid step). By Cauchy-Schwarz ``S <= 1``, with equality exactly when the snapshots add
    coherently (one noiseless path, correct orientations); wrong orientations (a
    gyroscope drift) defocus the synthetic aperture and lower ``S``.

    Differentiable: ``alpha*`` is held fixed (``stop_gradient``), which by the envelope
    theorem is the gradient of the continuous peak value ``max_alpha P(alpha)``; at the
    best *grid* azimuth instead, the gradient would also push the peak towards the grid
    point. (The scale-free shape measure ``sum P^2 / (sum P)^2`` was tried and rejected:
    for an aperture ``r`` below about ``lambda`` its maximum is not at the true drift.)
    """
    power = sar_power(channels, orientations, radius, wavelength, azimuths)
    fixed = jax.lax.stop_gradient((channels, orientations, radius, wavelength))

    def power_at(alpha):
        return sar_power(*fixed, alpha[None])[0]

    slope, curvature = jax.grad(power_at), jax.grad(jax.grad(power_at))
    peak = _refined_peak(power, jnp.asarray(azimuths).astype(power.dtype))
    spacing = 2.0 * math.pi / power.shape[0]
    for _ in range(2):  # Newton steps on the continuous profile: the parabola is biased
        second = curvature(peak)
        safe = jnp.where(second < 0, second, -jnp.ones_like(second))
        step = jnp.where(second < 0, -slope(peak) / safe, jnp.zeros_like(second))
        peak = jax.lax.stop_gradient(peak + jnp.clip(step, -spacing, spacing))
    peak_power = sar_power(channels, orientations, radius, wavelength, peak[None])[0]
    channels = jnp.asarray(channels)
    energy = jnp.mean(jnp.real(channels) ** 2 + jnp.imag(channels) ** 2)
    safe = jnp.where(energy > 0, energy, jnp.ones_like(energy))
    return jnp.where(energy > 0, peak_power / safe, jnp.zeros_like(energy))


def estimate_gyro_drift(
    channels: Complex[Array, "N"] | Complex[Array, "K N"],
    orientations: Float[Array, "N"],
    times: Float[Array, "N"],
    radius: float | Float[Array, ""],
    wavelength: float | Float[Array, ""],
    azimuths: Float[Array, "A"],
    method: str = "grid",
    drift_range: tuple[float, float] = (-0.2, 0.2),
    num_drifts: int = 81,
    num_steps: int = 150,
    learning_rate: float = 0.02,
) -> Float[Array, ""]:
    """Gyroscope drift (rad/s) maximising :func:`profile_sharpness` of the compensated profile.

    The compensated orientations are ``phi_i = orientations_i - drift * times_i``.
    ``channels`` is one access point's ``[N]`` or several ``[K, N]`` recorded during the
    same twist: the drift is the device's, so their sharpness is summed (one AP's
    sharpness alone is easily misled by multipath).

    - ``method="grid"``: evaluates ``num_drifts`` drifts evenly spaced over
      ``drift_range`` (inclusive) and refines the best one by the vertex of the parabola
      through it and its two neighbours (clamped to the neighbours).
    - ``method="gradient"``: ``num_steps`` Adam steps of gradient ascent on the sharpness
      from drift 0. The parameter is the drift accumulated over the recording,
      ``drift * (max(t) - min(t))`` (radians), so ``learning_rate`` is in radians per
      step and does not depend on the duration. Local: the sharpness is multimodal far
      from the optimum, so it suits drifts whose accumulated angle is well below the
      profile's beam width (about ``lambda / (2 pi r)`` rad).

    Both are jit-able with ``method``, ``num_drifts`` and ``num_steps`` static.
    """
    name = "estimate_gyro_drift"
    channels = jnp.asarray(channels)
    if channels.ndim == 2:
        for row in range(channels.shape[0]):
            _check_channels(f"{name} channels[{row}]", channels[row], orientations)
        orientations = _check_vector(f"{name} orientations", orientations)
        if channels.shape[0] == 0:
            raise ValueError(f"{name}: channels [K, N] needs at least one access point")
    else:
        channels, orientations = _check_channels(name, channels, orientations)
    times = _check_vector(f"{name} times", times)
    if times.shape != orientations.shape:
        raise ValueError(
            f"{name}: times and orientations must have the same length, "
            f"got {times.shape[0]} and {orientations.shape[0]}"
        )
    azimuths = _check_vector(f"{name} azimuths", azimuths)
    radius = scalar(f"{name} radius", radius, low=0.0, low_open=True)
    wavelength = scalar(f"{name} wavelength", wavelength, low=0.0, low_open=True)
    if method not in _DRIFT_METHODS:
        raise ValueError(f"{name} method must be one of {_DRIFT_METHODS}, got {method!r}")
    real = _real_dtype(channels)
    orientations = orientations.astype(real)
    times = times.astype(real)

    def sharpness(drift):
        compensated = compensate_gyro_drift(orientations, times, drift)

        def one(h):
            return profile_sharpness(h, compensated, radius, wavelength, azimuths)

        return jnp.sum(jax.vmap(one)(channels)) if channels.ndim == 2 else one(channels)

    if method == "grid":
        low, high = (float(v) for v in drift_range)
        if not (math.isfinite(low) and math.isfinite(high) and low < high):
            raise ValueError(
                f"{name} drift_range must be (low, high) with low < high, got {drift_range}"
            )
        num_drifts = static_int(f"{name} num_drifts", num_drifts, minimum=3)
        drifts = jnp.linspace(low, high, num_drifts, dtype=real)
        scores = jax.lax.map(sharpness, drifts)
        best = jnp.clip(jnp.argmax(scores), 1, num_drifts - 2)
        s_left, s_mid, s_right = scores[best - 1], scores[best], scores[best + 1]
        curvature = s_left - 2.0 * s_mid + s_right
        step = drifts[1] - drifts[0]
        safe = jnp.where(curvature < 0, curvature, -jnp.ones_like(curvature))
        offset = jnp.where(curvature < 0, 0.5 * (s_left - s_right) / safe, 0.0)
        return drifts[best] + jnp.clip(offset, -1.0, 1.0) * step

    num_steps = static_int(f"{name} num_steps", num_steps)
    span = jnp.max(times) - jnp.min(times)
    span = jnp.where(span > 0, span, jnp.ones_like(span))
    optimiser = optax.adam(float(learning_rate))

    def loss(accumulated):
        return -sharpness(accumulated / span)

    def step(carry, _):
        accumulated, state = carry
        gradient = jax.grad(loss)(accumulated)
        updates, state = optimiser.update(gradient, state, accumulated)
        return (optax.apply_updates(accumulated, updates), state), None

    start = jnp.zeros((), real)
    (accumulated, _), _ = jax.lax.scan(step, (start, optimiser.init(start)), None, num_steps)
    return accumulated / span
