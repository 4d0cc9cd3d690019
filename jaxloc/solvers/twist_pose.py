"""Position and heading of a twisted two-antenna device from the AoAs of known access points.

The pose step of Kumar, Gil, Katabi, Rus, "Ubicarse" (MobiCom 2014). The device's
relative channels ``h^ = h2 conj(h1)`` of ``K`` access points (APs) at known positions
``anchors [K, 2]`` are ``[K, N]``, recorded at the gyroscope orientations ``[N]`` of one
twist (:mod:`jaxloc.features.twist_aoa`):

- :func:`sar_pose_fix`: the ``P`` highest peaks of every AP's SAR spectrum
  (:func:`jaxloc.features.sar_peaks`) are the candidate azimuths of a MAP fix over every
  combination of one peak per AP (:func:`jaxloc.solvers.bearing_pose_fix_candidates`,
  scored by the wrapped residuals with ``residual_std`` and the peak values; with
  ``outlier_cost`` an AP may be left out), and the fix of the top peaks alone
  (:func:`jaxloc.solvers.bearing_pose_fix`) is returned beside it;
- :func:`static_pair_pose_fix`: the baseline of a *static* linear pair, whose
  phase-difference angle gives two mirror azimuths per AP
  (:func:`jaxloc.features.mirror_azimuths`), both kept as candidates of the fix.

The pose ``(x, y, theta)`` is that of the device frame (its orientation when the
gyroscope readings start) in the anchors' frame. One device per call (``vmap`` over
devices); jit-able with the counts and the scalar settings static.

Example:
    >>> from jaxloc.features import azimuth_grid
    >>> from jaxloc.solvers import bearings_from_pose
    >>> anchors = jnp.array([[2.0, 2.0], [20.0, 0.5], [38.0, 3.0], [20.0, 24.0]])   # [K, 2]
    >>> aoa = bearings_from_pose(jnp.array([15.0, 10.0, 0.3]), anchors)  # [K], device frame
    >>> times = jnp.linspace(0.0, 4.0, 200)                             # [N] seconds
    >>> turned = 1.5 * jnp.pi * times / 4.0                  # the pair's true orientations
    >>> # Noise-free relative channels of a pair 0.06 m apart at 5 GHz (0.06 m): [K, N].
    >>> relative = jnp.exp(2j * jnp.pi * jnp.cos(aoa[:, None] - turned[None, :]))
    >>> gyro = turned + 0.05 * times                         # a gyroscope drifting 0.05 rad/s
    >>> drift = 0.05                                         # (jaxloc.features.twist_drift)
    >>> fix = jax.jit(lambda h, o: sar_pose_fix(h, o, anchors, 0.06, 0.06, azimuth_grid(1.0),
    ...     num_peaks=3, min_separation=0.26, residual_std=0.087, outlier_cost=4.5))
    >>> sar = fix(relative, gyro - drift * times)
    >>> [round(float(v), 1) for v in sar.fix.pose]           # the device at (15, 10, 0.3)
    [14.9, 9.9, 0.3]
    >>> theta = jnp.pi / 2 - aoa              # a static pair's phase-difference angles [K]
    >>> mirrors, baseline = jax.jit(static_pair_pose_fix)(theta, anchors)   # [K, 2], BearingFix
    >>> mirrors.shape, [round(float(v), 1) for v in baseline.pose]
    ((4, 2), [15.0, 10.0, 0.3])
"""

from __future__ import annotations

from typing import NamedTuple

from jaxtyping import Array, Bool, Complex, Float

from jaxloc.features.twist_aoa import mirror_azimuths, sar_peaks
from jaxloc.solvers.bearings import BearingFix, bearing_pose_fix, bearing_pose_fix_candidates

__all__ = ["SarPoseFix", "sar_pose_fix", "static_pair_pose_fix"]


class SarPoseFix(NamedTuple):
    """The SAR peaks of every AP and the two fixes made from them.

    Fields:
        angles, values, valid: ``[K, P]`` the peaks' azimuths (device frame, radians),
            max-normalised spectrum values and validity (:func:`~jaxloc.features.sar_peaks`).
        fix: the MAP fix over the peak candidates.
        top_fix: the fix of the top peak of every AP.
    """

    angles: Float[Array, "K P"]
    values: Float[Array, "K P"]
    valid: Bool[Array, "K P"]
    fix: BearingFix
    top_fix: BearingFix


def sar_pose_fix(
    relative: Complex[Array, "K N"],
    orientations: Float[Array, "N"],
    anchors: Float[Array, "K 2"],
    radius: float,
    wavelength: float,
    azimuths: Float[Array, "A"],
    num_peaks: int,
    min_separation: float,
    residual_std: float,
    outlier_cost: float | None = None,
) -> SarPoseFix:
    """SAR peaks and pose fixes of one twist (module docstring).

    Args:
        relative: ``[K, N]`` relative channels of the SAR pair, phase offset removed.
        orientations: ``[N]`` orientations (radians), e.g. drift-compensated
            ``gyro - drift * times``.
        anchors: ``[K, 2]`` AP positions (metres).
        radius, wavelength: the pair's separation and the wavelength (metres).
        azimuths: ``[A]`` the spectrum grid (:func:`~jaxloc.features.azimuth_grid`).
        num_peaks, min_separation: ``P`` peaks per AP, at least ``min_separation``
            radians apart (static).
        residual_std: bearing residual std of the MAP score (radians, static).
        outlier_cost: MAP cost of leaving an AP out; ``None``: every AP is used.
    """
    angles, values, valid = sar_peaks(
        relative, orientations, radius, wavelength, azimuths, num_peaks, min_separation
    )
    fix, _ = bearing_pose_fix_candidates(
        angles, anchors, valid, values, residual_std, outlier_cost=outlier_cost
    )
    top_fix = bearing_pose_fix(angles[:, 0], anchors)
    return SarPoseFix(angles, values, valid, fix, top_fix)


def static_pair_pose_fix(
    theta: Float[Array, "K"], anchors: Float[Array, "K 2"]
) -> tuple[Float[Array, "K 2"], BearingFix]:
    """``(mirrors [K, 2], fix)``: the two mirror azimuths of each AP's phase-difference
    angle ``theta`` (radians from the pair's normal; the pair along the device's +x axis)
    and the fix over both as candidates (the best combination by RMS residual)."""
    mirrors = mirror_azimuths(theta)
    fix, _ = bearing_pose_fix_candidates(mirrors, anchors)
    return mirrors, fix
