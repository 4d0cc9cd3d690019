"""Receiver pose from compass azimuths to known beacons (the ``ble_uca_aoa`` conventions).

Compass azimuths (0 along map ``+y``, increasing clockwise; :mod:`jaxloc.io.ble_uca`)
are converted to the math convention of :func:`jaxloc.solvers.bearing_pose_fix`
(counter-clockwise from ``+x``), which solves for the pose. (:func:`compass_to_math` and
:func:`math_to_compass` live in :mod:`jaxloc.features.ble_snapshots`, re-exported here.)

Example:
    >>> beacon_xy = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 8.0], [0.0, 8.0]])   # [K, 2]
    >>> compass = np.arctan2(beacon_xy[:, 0] - 3.0, beacon_xy[:, 1] - 2.0)  # seen from (3, 2)
    >>> measured_azimuths = compass - 0.3          # by a receiver whose 0-deg axis is at 0.3
    >>> fix = solve_pose(measured_azimuths, beacon_xy)
    >>> [round(fix[name], 3) for name in ("x", "y", "heading", "rms_residual")]
    [3.0, 2.0, 0.3, 0.0]

:func:`pose_fix_summary` reports a fix against the true position (``None``: no fix).
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from jaxloc.features.ble_snapshots import compass_to_math, math_to_compass, wrap
from jaxloc.solvers.bearings import bearing_pose_fix

__all__ = ["bearing", "compass_to_math", "math_to_compass", "solve_pose"]


def bearing(origin, target) -> np.ndarray:
    """Compass bearing (radians; 0 along map ``+y``, clockwise) from ``origin [..., 2]`` to
    ``target [..., 2]``: ``atan2(dx, dy)``."""
    delta = np.asarray(target, np.float64) - np.asarray(origin, np.float64)
    return np.arctan2(delta[..., 0], delta[..., 1])


def solve_pose(measured, beacon_xy, weights=None, min_beacons: int = 3) -> dict:
    """Receiver ``(x, y, heading)`` from the compass azimuths ``measured [K]`` (radians,
    device frame, clockwise from the receiver's 0-deg axis) of beacons at
    ``beacon_xy [K, 2]``: :func:`jaxloc.solvers.bearing_pose_fix` (least squares over
    the wrapped residuals ``wrap(measured + heading - bearing((x, y) -> beacon))``) after
    converting to its math convention (device-frame azimuth ``-measured``, heading
    ``pi/2 - heading``). ``heading`` is the compass angle of the receiver's 0-deg axis.
    Beacons with a non-finite azimuth or a weight ``<= 0`` are left out; fewer than
    ``min_beacons`` (>= 3) left: a ``ValueError``.

    Returns ``{"x", "y", "heading", "rms_residual", "residuals" [K]}`` (residuals NaN
    for beacons left out).
    """
    measured = np.asarray(measured, np.float64).ravel()
    beacon_xy = np.asarray(beacon_xy, np.float64).reshape(-1, 2)
    if measured.shape[0] != beacon_xy.shape[0]:
        raise ValueError(
            f"solve_pose: {measured.shape[0]} azimuths for {beacon_xy.shape[0]} beacons"
        )
    w = np.ones_like(measured) if weights is None else np.asarray(weights, np.float64).ravel()
    ok = np.isfinite(measured) & np.isfinite(w) & (w > 0)
    if int(ok.sum()) < max(3, min_beacons):
        raise ValueError(
            f"solve_pose: {int(ok.sum())} usable beacon azimuths, need at least "
            f"{max(3, min_beacons)}"
        )
    m, b = measured[ok], beacon_xy[ok]
    fix = bearing_pose_fix(jnp.asarray(-m, jnp.float32), jnp.asarray(b, jnp.float32))
    if not bool(fix.valid):
        raise ValueError("solve_pose: the beacons' bearings give no well-posed fix")
    x, y, theta = (float(v) for v in np.asarray(fix.pose, np.float64))
    heading = float(wrap(np.pi / 2 - theta))
    residual = wrap(m + heading - bearing(np.array([x, y]), b))
    full = np.full(measured.shape, np.nan)
    full[ok] = residual
    return {
        "x": x,
        "y": y,
        "heading": heading,
        "rms_residual": float(np.sqrt(np.mean(residual**2))),
        "residuals": full,
    }


def pose_fix_summary(measured, beacon_xy, true_position) -> dict | None:
    """:func:`solve_pose` of the compass azimuths ``measured [K]`` (radians) of beacons at
    ``beacon_xy [K, 2]``, reported against the receiver's true ``(x, y)``
    ``true_position``, in degrees and metres: ``{"x", "y", "heading_deg",
    "rms_residual_deg", "position_error_m"}`` (the position error
    ``hypot(x - x_true, y - y_true)``); ``None`` where ``solve_pose`` finds no fix (fewer
    than three usable beacons, or no well-posed fix).

    Raises:
        ValueError: ``measured`` and ``beacon_xy`` do not hold one azimuth per beacon, or
            ``true_position`` is not two numbers (bad input, not "no fix").

    Example:
        >>> beacon_xy = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 8.0], [0.0, 8.0]])
        >>> compass = np.arctan2(beacon_xy[:, 0] - 3.0, beacon_xy[:, 1] - 2.0)
        >>> round(pose_fix_summary(compass, beacon_xy, (3.0, 2.5))["position_error_m"], 3)
        0.5
        >>> print(pose_fix_summary(compass[:2], beacon_xy[:2], (3.0, 2.5)))
        None
    """
    if np.size(beacon_xy) != 2 * np.size(measured):
        raise ValueError(
            f"measured [K] and beacon_xy [K, 2] must hold one azimuth per beacon, got shapes "
            f"{np.shape(measured)} and {np.shape(beacon_xy)}"
        )
    if np.shape(true_position) != (2,):
        raise ValueError(f"true_position must be (x, y), got {true_position!r}")
    try:
        pose = solve_pose(measured, beacon_xy)
    except ValueError:
        return None
    error = math.hypot(pose["x"] - true_position[0], pose["y"] - true_position[1])
    return {
        "x": pose["x"],
        "y": pose["y"],
        "heading_deg": math.degrees(pose["heading"]),
        "rms_residual_deg": math.degrees(pose["rms_residual"]),
        "position_error_m": error,
    }


__all__ += ["pose_fix_summary"]
