"""AoA features of a twisted two-antenna device: drift, SAR peaks per access point, mirrors.

The front end of Kumar, Gil, Katabi, Rus, "Ubicarse" (MobiCom 2014), built on
:mod:`jaxloc.features.aoa`. A device with two antennas ``radius`` apart is twisted while
it records the channels of ``K`` access points (APs); the translation-resilient relative
channels ``h^ = h2 conj(h1)`` are ``[K, N]``
(:func:`~jaxloc.features.aoa.relative_channels`), the gyroscope orientations and times
``[N]``.

- :func:`twist_drift`: the gyroscope drift (rad/s) that sharpens the SAR profiles of all
  APs at once (the drift is the device's: their sharpness is summed), and each AP's own
  estimate (:func:`~jaxloc.features.aoa.estimate_gyro_drift`, grid search + parabola).
- :func:`sar_peaks`: the ``num_peaks`` highest peaks of each AP's SAR spectrum for given
  (e.g. drift-compensated, ``gyro - drift * times``) orientations: the candidate
  azimuths of a multipath-aware pose fix
  (:func:`jaxloc.solvers.bearing_pose_fix_candidates`).
- :func:`mirror_azimuths`: the two azimuths a *static* linear pair cannot tell apart
  (front and back) from its phase-difference angle
  (:func:`~jaxloc.features.aoa.phase_difference_aoa`).
- :func:`azimuth_grid`: an evenly spaced full-circle grid for these.

Every function works on one device (``vmap`` over devices) and is jit-able with the
counts (``num_peaks``, ``num_drifts``) and ranges static.

Example:
    >>> from jaxloc.solvers import bearings_from_pose
    >>> anchors = jnp.array([[2.0, 2.0], [20.0, 0.5], [38.0, 3.0], [20.0, 24.0]])   # [K, 2]
    >>> aoa = bearings_from_pose(jnp.array([15.0, 10.0, 0.3]), anchors)  # [K], device frame
    >>> times = jnp.linspace(0.0, 4.0, 200)                             # [N] seconds
    >>> turned = 1.5 * jnp.pi * times / 4.0                  # the pair's true orientations
    >>> # Noise-free relative channels of a pair 0.06 m apart at 5 GHz (0.06 m): [K, N].
    >>> relative = jnp.exp(2j * jnp.pi * jnp.cos(aoa[:, None] - turned[None, :]))
    >>> gyro = turned + 0.05 * times                         # a gyroscope drifting 0.05 rad/s
    >>> azimuths, coarse = azimuth_grid(1.0), azimuth_grid(4.0)
    >>> drift, _ = jax.jit(lambda h, g: twist_drift(h, g, times, 0.06, 0.06, coarse,
    ...                                             (-0.2, 0.2), 41))(relative, gyro)
    >>> round(float(drift), 3)
    0.05
    >>> peaks = jax.jit(lambda h, o: sar_peaks(h, o, 0.06, 0.06, azimuths, num_peaks=3,
    ...                                        min_separation=0.26))
    >>> angles, values, valid = peaks(relative, gyro - drift * times)    # [K, P] each
    >>> [round(float(a), 2) for a in angles[:, 0]]           # the strongest: the true AoAs
    [-2.9, -1.38, -0.59, 0.93]
    >>> [round(float(a), 2) for a in aoa]
    [-2.89, -1.39, -0.6, 0.93]
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Complex, Float

from jaxloc._validation import static_number
from jaxloc.features.aoa import estimate_gyro_drift, sar_spectrum, spectrum_peaks
from jaxloc.geometry import wrap_angle

__all__ = ["azimuth_grid", "mirror_azimuths", "sar_peaks", "twist_drift"]


def azimuth_grid(step_deg: float, minimum: int = 8) -> Float[Array, "A"]:
    """``A = max(round(360 / step_deg), minimum)`` azimuths evenly spaced over
    ``[-pi, pi)`` (float32, no duplicated endpoint: a circular grid).

    Raises:
        ValueError: ``step_deg`` not a positive number.
    """
    step = static_number("azimuth_grid step_deg", step_deg, low=0.0, low_open=True)
    count = max(int(round(360.0 / step)), int(minimum))
    return jnp.linspace(-math.pi, math.pi, count, endpoint=False, dtype=jnp.float32)


def twist_drift(
    relative: Complex[Array, "K N"],
    gyro: Float[Array, "N"],
    times: Float[Array, "N"],
    radius: float,
    wavelength: float,
    azimuths: Float[Array, "A"],
    drift_range: tuple[float, float],
    num_drifts: int,
) -> tuple[Float[Array, ""], Float[Array, "K"]]:
    """``(drift, per_ap)``: the device's gyroscope drift (rad/s) from every AP's channels
    (summed profile sharpness), and each AP's estimate alone, for reference."""

    def estimate(channels):
        return estimate_gyro_drift(
            channels, gyro, times, radius, wavelength, azimuths, "grid", drift_range, num_drifts
        )

    return estimate(relative), jax.vmap(estimate)(relative)


def sar_peaks(
    relative: Complex[Array, "K N"],
    orientations: Float[Array, "N"],
    radius: float,
    wavelength: float,
    azimuths: Float[Array, "A"],
    num_peaks: int,
    min_separation: float,
) -> tuple[Float[Array, "K P"], Float[Array, "K P"], Bool[Array, "K P"]]:
    """``(angles, values, valid)``, each ``[K, P]`` (``P = num_peaks``): per AP the
    highest peaks of :func:`~jaxloc.features.aoa.sar_spectrum` (max-normalised), at least
    ``min_separation`` radians apart (:func:`~jaxloc.features.aoa.spectrum_peaks`)."""
    spectra = jax.vmap(lambda h: sar_spectrum(h, orientations, radius, wavelength, azimuths))(
        relative
    )  # [K, A]
    return jax.vmap(lambda s: spectrum_peaks(s, azimuths, num_peaks, min_separation))(spectra)


def mirror_azimuths(theta: Float[Array, "..."]) -> Float[Array, "... 2"]:
    """Both azimuths ``(pi/2 - theta, theta - pi/2)``, wrapped to ``[-pi, pi]``, of a
    linear pair along the device's +x axis whose phase-difference angle is ``theta``
    (measured from the pair's normal): a static pair cannot tell front from back."""
    theta = jnp.asarray(theta)
    return wrap_angle(jnp.stack([0.5 * math.pi - theta, theta - 0.5 * math.pi], axis=-1))
