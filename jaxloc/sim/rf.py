"""Narrowband radio channels of a rotating (twisted) device, for the AoA spectra of
:mod:`jaxloc.features.aoa` (Kumar et al., "Ubicarse", MobiCom 2014).

**Channel model.** Antenna ``m`` of the device at snapshot ``i`` sits at
``p_im = c_i + R(theta_i) o_m`` (centre ``c_i`` ``[N, 2]``, orientation ``theta_i``,
offset ``o_m`` in the device frame, metres). The access point (AP) transmits from
``q`` (``[2]``, or ``[3]`` with the device's antennas at height ``device_height``).
With wavenumber ``k = 2 pi / lambda``,

    h_im = e^{j nu_i} ( g_0 exp(-j k |p_im - q|)
                        + sum_{l=1}^{K-1} g_l exp(-j k (D + L_l - <p_im - c_ref, u_l>)) ) + n_im

- the direct path (``l = 0``) is an exact spherical wave with unit amplitude
  (``g_0 = blocked_gain`` when ``blocked_direct``); over a twist of a few centimetres
  the free-space amplitude change is negligible and is ignored;
- each of the ``K - 1`` reflections is a plane wave arriving from a random azimuth
  ``u_l = (cos psi_l, sin psi_l)`` (horizontal), with amplitude
  ``g_l ~ U(reflection_gain)`` and extra path length ``L_l ~ U(extra_path_range)``
  metres beyond the direct distance ``D = |c_ref - q|`` (``c_ref`` the mean centre),
  which sets its (narrowband) phase;
- ``nu_i ~ U(0, 2 pi)`` is a common phase offset per snapshot (carrier frequency
  offset, packet detection delay), shared by the device's antennas, if ``random_phase``;
- ``n_im`` is circular complex Gaussian noise, ``E|n|^2 = noise_std^2``.

The direct path's phase matches the convention of :mod:`jaxloc.features.aoa`
(``exp(+j k <p, u>)`` for a source in direction ``u``), so a spectrum of these channels
peaks at :func:`azimuth_to` of the AP.

Every function takes its key first, has static sizes only (``num_paths``, ``n``), and
is ``vmap``-able over keys, AP positions and device paths.

Example:
    >>> key, key2 = jax.random.split(jax.random.key(0))
    >>> path = twist_path(key, 200, 1.5 * jnp.pi, 0.01, 1e-3, 0.02, 4.0)   # 270 deg in 4 s
    >>> path.centres.shape, path.measured_orientations.shape
    ((200, 2), (200,))
    >>> ap = jnp.array([10.0, 5.0])                               # the access point
    >>> offsets = jnp.asarray([[0.0, 0.0], [0.1, 0.0]])           # two antennas, 10 cm
    >>> h = rotation_channels(key2, ap, path.centres, path.true_orientations, offsets,
    ...                       WAVELENGTH_2_4GHZ, num_paths=4, noise_std=0.05)
    >>> h.shape, h.dtype                                          # [N, M]
    ((200, 2), dtype('complex64'))
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Complex, Float, PRNGKeyArray

from jaxloc._validation import concrete, static_int
from jaxloc.geometry import atan2

__all__ = [
    "WAVELENGTH_2_4GHZ",
    "WAVELENGTH_5GHZ",
    "TwistPath",
    "azimuth_to",
    "polar_angle_to",
    "rotation_channels",
    "twist_path",
]

WAVELENGTH_2_4GHZ = 0.125
"""Wavelength (m) of the 2.4 GHz band (Wi-Fi, BLE): ``c / 2.4 GHz``, rounded."""

WAVELENGTH_5GHZ = 0.06
"""Wavelength (m) of the 5 GHz Wi-Fi band: ``c / 5 GHz``, rounded."""


class TwistPath(NamedTuple):
    """A hand-held twist: true and gyroscope orientations, times and device centres."""

    true_orientations: Float[Array, "N"]
    measured_orientations: Float[Array, "N"]
    times: Float[Array, "N"]
    centres: Float[Array, "N 2"]


def _check_range(name: str, bounds) -> tuple[float, float]:
    low, high = (float(v) for v in bounds)
    if not (math.isfinite(low) and math.isfinite(high) and 0 <= low <= high):
        raise ValueError(f"{name} must be (low, high) with 0 <= low <= high, got {bounds}")
    return low, high


def _antenna_offsets(antenna_offsets) -> tuple[Array, bool]:
    """Offsets ``[M, 2]`` and whether the caller gave one antenna (a radius or ``[2]``)."""
    offsets = jnp.asarray(antenna_offsets)
    if offsets.ndim == 0:
        return jnp.stack([offsets, jnp.zeros_like(offsets)])[None, :], True
    if offsets.shape == (2,):
        return offsets[None, :], True
    if offsets.ndim == 2 and offsets.shape[1] == 2 and offsets.shape[0] >= 1:
        return offsets, False
    raise ValueError(
        "rotation_channels antenna_offsets must be a radius (scalar), one offset [2] or "
        f"offsets [M, 2] in metres, got shape {tuple(offsets.shape)}"
    )


def azimuth_to(
    ap_position: Float[Array, "D"], positions: Float[Array, "... 2"]
) -> Float[Array, "..."]:
    """Azimuth (rad, counter-clockwise from +x) of the direction from ``positions`` to the AP."""
    ap_position = jnp.asarray(ap_position)
    positions = jnp.asarray(positions)
    return atan2(ap_position[1] - positions[..., 1], ap_position[0] - positions[..., 0])


def polar_angle_to(
    ap_position: Float[Array, "3"], positions: Float[Array, "... 2"], device_height: float = 0.0
) -> Float[Array, "..."]:
    """Polar angle (rad from +z) of the direction from ``positions`` at ``device_height``
    to a 3-D AP position."""
    ap_position = jnp.asarray(ap_position)
    positions = jnp.asarray(positions)
    horizontal = jnp.hypot(ap_position[0] - positions[..., 0], ap_position[1] - positions[..., 1])
    return atan2(horizontal, ap_position[2] - device_height)


def rotation_channels(
    key: PRNGKeyArray,
    ap_position: Float[Array, "D"],
    centres: Float[Array, "N 2"],
    orientations: Float[Array, "N"],
    antenna_offsets: float | Float[Array, "2"] | Float[Array, "M 2"],
    wavelength: float = WAVELENGTH_2_4GHZ,
    num_paths: int = 1,
    noise_std: float | Float[Array, ""] = 0.0,
    random_phase: bool = True,
    blocked_direct: bool | Bool[Array, ""] = False,
    blocked_gain: float = 0.1,
    reflection_gain: tuple[float, float] = (0.2, 0.6),
    extra_path_range: tuple[float, float] = (0.5, 5.0),
    device_height: float = 0.0,
) -> Complex[Array, "N"] | Complex[Array, "N M"]:
    """Simulated complex channels from one AP to the device's antennas (module docstring).

    Args:
        key: PRNG key (reflections, phase offsets, noise).
        ap_position: AP position ``[2]`` or ``[3]`` (metres).
        centres: device centre per snapshot ``[N, 2]`` (the rotation axis, or a
            translating hand).
        orientations: device orientation per snapshot ``[N]`` (true, not gyroscope).
        antenna_offsets: a radius ``r`` (one antenna at ``(r, 0)`` in the device frame),
            one offset ``[2]``, or ``M`` offsets ``[M, 2]``.
        wavelength: metres (:data:`WAVELENGTH_2_4GHZ`, :data:`WAVELENGTH_5GHZ`).
        num_paths: ``K >= 1``, the direct path plus ``K - 1`` reflections (static).
        noise_std: RMS of the complex noise per sample.
        random_phase: draw a common phase offset per snapshot.
        blocked_direct: attenuate the direct path to ``blocked_gain`` (may be a traced
            bool, e.g. one per AP under ``vmap``).

    Returns:
        ``[N]`` for one antenna, ``[N, M]`` for ``M`` offsets (complex64, or complex128
        under x64 with float64 inputs).
    """
    ap_position = jnp.asarray(ap_position)
    if ap_position.shape not in ((2,), (3,)):
        raise ValueError(
            f"rotation_channels ap_position must have shape [2] or [3], "
            f"got {tuple(ap_position.shape)}"
        )
    centres = jnp.asarray(centres)
    orientations = jnp.asarray(orientations)
    if centres.ndim != 2 or centres.shape[1] != 2 or centres.shape[0] == 0:
        raise ValueError(
            f"rotation_channels centres must have shape [N, 2] with N >= 1, "
            f"got {tuple(centres.shape)}"
        )
    if orientations.shape != centres.shape[:1]:
        raise ValueError(
            f"rotation_channels orientations must have shape [N] = [{centres.shape[0]}] "
            f"like centres, got {tuple(orientations.shape)}"
        )
    offsets, single = _antenna_offsets(antenna_offsets)
    num_paths = static_int("rotation_channels num_paths", num_paths)
    gain_low, gain_high = _check_range("rotation_channels reflection_gain", reflection_gain)
    extra_low, extra_high = _check_range("rotation_channels extra_path_range", extra_path_range)
    real = jnp.result_type(ap_position, centres, orientations, offsets, jnp.float32)
    ap_position, centres, orientations, offsets = (
        x.astype(real) for x in (ap_position, centres, orientations, offsets)
    )
    wavenumber = (2.0 * math.pi) / jnp.asarray(wavelength, real)
    key_angle, key_gain, key_extra, key_phase, key_noise = jax.random.split(key, 5)

    cos_t, sin_t = jnp.cos(orientations)[:, None], jnp.sin(orientations)[:, None]  # [N, 1]
    positions = jnp.stack(
        [
            centres[:, 0:1] + cos_t * offsets[None, :, 0] - sin_t * offsets[None, :, 1],
            centres[:, 1:2] + sin_t * offsets[None, :, 0] + cos_t * offsets[None, :, 1],
        ],
        axis=-1,
    )  # [N, M, 2]

    reference = jnp.mean(centres, axis=0)
    to_reference = reference - ap_position[:2]
    height = ap_position[2] - device_height if ap_position.shape[0] == 3 else 0.0
    distance = jnp.sqrt(jnp.sum(to_reference**2) + height**2)  # D = |c_ref - q|
    relative = positions - reference[None, None, :]  # [N, M, 2]
    # d - D = (d^2 - D^2) / (d + D) with d^2 - D^2 = |p - c_ref|^2 + 2 <p - c_ref, c_ref - q>:
    # the phase of a distant AP (k d ~ 1e4 rad) then keeps its float32 precision, and the
    # large common part k D becomes one constant phase.
    squared_gap = jnp.sum(relative**2, axis=-1) + 2.0 * (
        relative[..., 0] * to_reference[0] + relative[..., 1] * to_reference[1]
    )
    direct = jnp.sqrt(jnp.maximum(distance**2 + squared_gap, 0.0))
    excess = squared_gap / (direct + distance)  # [N, M]
    common_phase = jnp.remainder(wavenumber * distance, 2.0 * math.pi)

    direct_gain = jnp.where(jnp.asarray(blocked_direct), blocked_gain, 1.0).astype(real)
    phase = -(wavenumber * excess + common_phase)  # -k d, [N, M]
    real_part = direct_gain * jnp.cos(phase)
    imag_part = direct_gain * jnp.sin(phase)

    num_reflections = num_paths - 1
    if num_reflections > 0:
        shape = (num_reflections,)
        arrival = jax.random.uniform(key_angle, shape, real, -math.pi, math.pi)
        gains = jax.random.uniform(key_gain, shape, real, gain_low, gain_high)
        extra = jax.random.uniform(key_extra, shape, real, extra_low, extra_high)
        along = (
            relative[..., 0:1] * jnp.cos(arrival)[None, None, :]
            + relative[..., 1:2] * jnp.sin(arrival)[None, None, :]
        )  # [N, M, L]
        reflected = -(common_phase + wavenumber * (extra[None, None, :] - along))
        real_part = real_part + jnp.sum(gains[None, None, :] * jnp.cos(reflected), axis=-1)
        imag_part = imag_part + jnp.sum(gains[None, None, :] * jnp.sin(reflected), axis=-1)

    channels = jax.lax.complex(real_part, imag_part)  # [N, M]
    if random_phase:
        common = jax.random.uniform(key_phase, centres.shape[:1], real, 0.0, 2.0 * math.pi)
        channels = channels * jax.lax.complex(jnp.cos(common), jnp.sin(common))[:, None]
    noise = jax.random.normal(key_noise, channels.shape + (2,), real)
    scale = jnp.asarray(noise_std, real) / math.sqrt(2.0)
    channels = channels + scale * jax.lax.complex(noise[..., 0], noise[..., 1])
    return channels[:, 0] if single else channels


def twist_path(
    key: PRNGKeyArray,
    n: int,
    rotation_extent_rad: float,
    translation_std_m: float,
    gyro_noise_std: float,
    gyro_drift_rad_per_s: float,
    duration_s: float,
    heading: float = 0.0,
) -> TwistPath:
    """A hand-held twist of ``n`` snapshots evenly spaced over ``[0, duration_s]``.

    - True orientation: one smooth sweep
      ``theta(t) = heading - (E / 2) cos(pi t / duration)``, from ``heading - E/2`` to
      ``heading + E/2`` (``E = rotation_extent_rad``; ``2 pi`` is a full turn).
    - Centres: each axis is ``sum_{m=1}^{3} b_m sin(pi m t / duration + psi_m)`` with
      ``b_m ~ N(0, 2/3 translation_std_m^2)`` and ``psi_m ~ U(0, 2 pi)``: a smooth hand
      wobble about the origin with RMS about ``translation_std_m`` per axis.
    - Gyroscope: ``theta_measured = theta + drift t + w``, ``w`` a random walk with
      ``N(0, gyro_noise_std^2)`` increments per snapshot and ``w(0) = 0`` (integrated rate
      noise). :func:`jaxloc.features.aoa.compensate_gyro_drift` with the true drift leaves
      only ``w``.
    """
    n = static_int("twist_path n", n, minimum=2)
    for name, value, strict in (
        ("translation_std_m", translation_std_m, False),
        ("gyro_noise_std", gyro_noise_std, False),
        ("duration_s", duration_s, True),
    ):
        number = concrete(value)  # the floats may be traced (vmap over paths); checked if not
        if number is not None and not (number > 0 if strict else number >= 0):
            raise ValueError(f"twist_path {name} must be {'>' if strict else '>='} 0, got {value}")
    key_amplitude, key_phase, key_gyro = jax.random.split(key, 3)
    fraction = jnp.linspace(0.0, 1.0, n, dtype=jnp.float32)
    times = fraction * duration_s
    true = heading - 0.5 * rotation_extent_rad * jnp.cos(math.pi * fraction)

    harmonics = jnp.arange(1, 4, dtype=jnp.float32)
    amplitudes = jax.random.normal(key_amplitude, (2, 3)) * (translation_std_m * math.sqrt(2 / 3))
    phases = jax.random.uniform(key_phase, (2, 3), jnp.float32, 0.0, 2.0 * math.pi)
    waves = jnp.sin(
        math.pi * fraction[:, None, None] * harmonics[None, None, :] + phases[None, :, :]
    )  # [N, 2, 3]
    centres = jnp.sum(amplitudes[None, :, :] * waves, axis=-1)  # [N, 2]

    increments = jax.random.normal(key_gyro, (n - 1,)) * gyro_noise_std
    walk = jnp.concatenate([jnp.zeros((1,)), jnp.cumsum(increments)])
    measured = true + gyro_drift_rad_per_s * times + walk
    return TwistPath(true, measured, times, centres)
