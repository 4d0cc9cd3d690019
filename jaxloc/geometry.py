"""SE(2) geometry on plain ``[..., 3]`` arrays ``(x, y, theta)``.

Poses broadcast like NumPy arrays: every function works on a single pose
``[3]`` or any batch ``[..., 3]``. Angles are radians; ``theta`` is not
required to be wrapped on input, outputs of group operations are wrapped by
:func:`wrap_angle`.

All functions have finite gradients everywhere, including at the angle wrap
(``wrap_angle`` has derivative 1) and at degenerate weighted means (the
"double where" trick, as in jaxlie).

Example:
    >>> import jax.numpy as jnp
    >>> a = jnp.array([1.0, 0.0, jnp.pi / 2])
    >>> b = jnp.array([1.0, 0.0, 0.0])
    >>> compose(a, b).round(4)  # one metre forward after turning left
    Array([1.    , 1.    , 1.5708], dtype=float32)
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

__all__ = [
    "wrap_angle",
    "wrap_angle_np",
    "canonical_angle",
    "compose",
    "inverse",
    "relative_pose",
    "transform_points",
    "circular_mean",
    "weighted_pose_mean",
    "weighted_pose_covariance",
    "weighted_pose_moments",
    "angle_difference",
    "atan2",
    "sincos",
    "bearings_from_pose",
    "safe_atan2",
]


_TWO_PI = 2.0 * math.pi


def wrap_angle(angle: Float[Array, "..."]) -> Float[Array, "..."]:
    """Wrap angles to ``[-pi, pi]``: ``a - 2 pi round(a / 2 pi)``; d/da = 1 everywhere.

    The same map as ``atan2(sin a, cos a)`` (to float rounding), without the
    transcendental functions, which cost about 7x more per element on XLA's CPU
    backend and sit on the hot path of every motion and estimator step. Both ends
    occur: ``round`` ties to even, so ``pi`` stays ``pi`` and ``-pi`` stays ``-pi``
    (use :func:`canonical_angle` where one value per direction is needed).
    Example: ``wrap_angle(3 pi / 2) = -pi / 2``, ``wrap_angle(-pi) = -pi``.
    """
    angle = jnp.asarray(angle)
    return angle - _TWO_PI * jnp.round(angle / _TWO_PI)


def wrap_angle_np(angle) -> np.ndarray:
    """:func:`wrap_angle` in NumPy, in the input's precision (float64 for host-side loaders)."""
    angle = np.asarray(angle)
    return angle - _TWO_PI * np.round(angle / _TWO_PI)


def canonical_angle(angle: Float[Array, "..."]) -> Float[Array, "..."]:
    """The one representative of ``angle`` (mod ``2 pi``) in ``(-pi, pi]``; d/da = 1.

    Unlike :func:`wrap_angle`, ``-pi`` maps to ``pi``: each direction gets a single
    value, as parameters such as a line's normal angle need.
    """
    return math.pi - jnp.mod(math.pi - angle, _TWO_PI)


def angle_difference(a: Float[Array, "..."], b: Float[Array, "..."]) -> Float[Array, "..."]:
    """Signed smallest difference ``wrap(a - b)``."""
    return wrap_angle(jnp.asarray(a) - jnp.asarray(b))


def compose(a: Float[Array, "... 3"], b: Float[Array, "... 3"]) -> Float[Array, "... 3"]:
    """Group product ``a (+) b``: pose ``b`` expressed in frame ``a``, mapped to the world.

    x = x_a + cos(t_a) x_b - sin(t_a) y_b,  y = y_a + sin(t_a) x_b + cos(t_a) y_b,
    t = wrap(t_a + t_b).
    """
    a = jnp.asarray(a)
    b = jnp.asarray(b)
    c, s = jnp.cos(a[..., 2]), jnp.sin(a[..., 2])
    x = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    y = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    return jnp.stack([x, y, wrap_angle(a[..., 2] + b[..., 2])], axis=-1)


def inverse(a: Float[Array, "... 3"]) -> Float[Array, "... 3"]:
    """Group inverse: ``compose(a, inverse(a)) == 0``."""
    a = jnp.asarray(a)
    c, s = jnp.cos(a[..., 2]), jnp.sin(a[..., 2])
    x = -(c * a[..., 0] + s * a[..., 1])
    y = -(-s * a[..., 0] + c * a[..., 1])
    return jnp.stack([x, y, wrap_angle(-a[..., 2])], axis=-1)


def relative_pose(a: Float[Array, "... 3"], b: Float[Array, "... 3"]) -> Float[Array, "... 3"]:
    """Pose of ``b`` in the frame of ``a``: ``inverse(a) (+) b``.

    This is the odometry increment between consecutive odometry poses.
    """
    a = jnp.asarray(a)
    b = jnp.asarray(b)
    c, s = jnp.cos(a[..., 2]), jnp.sin(a[..., 2])
    dx = b[..., 0] - a[..., 0]
    dy = b[..., 1] - a[..., 1]
    return jnp.stack(
        [c * dx + s * dy, -s * dx + c * dy, wrap_angle(b[..., 2] - a[..., 2])], axis=-1
    )


def transform_points(
    pose: Float[Array, "... 3"], points: Float[Array, "... P 2"]
) -> Float[Array, "... P 2"]:
    """Map points ``[..., P, 2]`` from the frame ``pose`` to the world frame."""
    pose = jnp.asarray(pose)
    points = jnp.asarray(points)
    c = jnp.cos(pose[..., 2])[..., None]
    s = jnp.sin(pose[..., 2])[..., None]
    x = pose[..., 0][..., None] + c * points[..., 0] - s * points[..., 1]
    y = pose[..., 1][..., None] + s * points[..., 0] + c * points[..., 1]
    return jnp.stack([x, y], axis=-1)


# atan(u) = u + u z q(z), z = u^2, on |u| <= tan(pi / 8): a relative-minimax fit (Lawson
# iterations on 4,000 Chebyshev nodes, float64) with maximum relative error 2.1e-8, below
# float32's epsilon. The float32 result's error is rounding only (tests/test_geometry.py
# measures it against NumPy's float64 arctan2).
_ATAN_Q = (-0.3333294913892327, 0.1997771003478803, -0.13877678818638697, 0.0805372293087272)
_TAN_PI_8 = math.tan(math.pi / 8)


@jax.custom_jvp
def _atan2_polynomial(y, x):
    ax = jnp.abs(x)
    ay = jnp.abs(y)
    hi = jnp.maximum(ax, ay)
    lo = jnp.minimum(ax, ay)
    # t = lo / hi in [0, 1]; 0 / 0 -> 0 and inf / inf -> 1 as atan2's special values need.
    t = jnp.where(hi == lo, jnp.where(hi > 0, 1.0, 0.0), lo / jnp.where(hi > 0, hi, 1.0))
    t = t.astype(x.dtype)
    far = t > _TAN_PI_8
    u = jnp.where(far, (t - 1.0) / (t + 1.0), t)  # atan(t) = pi/4 + atan(u) when far
    z = u * u
    q = _ATAN_Q[3]
    for c in _ATAN_Q[2::-1]:
        q = q * z + c
    angle = u + u * z * q
    angle = jnp.where(far, math.pi / 4 + angle, angle)
    angle = jnp.where(ay > ax, math.pi / 2 - angle, angle)
    angle = jnp.where(jnp.signbit(x), math.pi - angle, angle)
    return jnp.where(jnp.signbit(y), -angle, angle)


@_atan2_polynomial.defjvp
def _atan2_polynomial_jvp(primals, tangents):
    y, x = primals
    dy, dx = tangents
    squared = x * x + y * y
    nonzero = squared > 0
    scale = jnp.where(nonzero, 1.0 / jnp.where(nonzero, squared, 1.0), 0.0)
    return _atan2_polynomial(y, x), (x * dy - y * dx) * scale


def atan2(y: Float[Array, "..."], x: Float[Array, "..."]) -> Float[Array, "..."]:
    """``atan2(y, x)`` in ``[-pi, pi]``, several times faster than ``jnp.arctan2`` on the CPU.

    XLA's CPU ``atan2`` is a slow scalar routine (about 15 ns a float32 element on
    this project's machines, ``python -m experiments.bench --only histograms`` prints the
    comparison); this is range reduction to ``|u| <= tan(pi/8)`` plus a degree-9 odd
    polynomial, which vectorises. Float32 results are within a few float32 ulps of the
    exact value (the test bounds the error by 5e-7 rad); float64 inputs use
    ``jnp.arctan2``. Signed zeros and infinities follow IEEE ``atan2`` (``atan2(0, -0)
    = pi``, ``atan2(inf, inf) = pi/4``); NaN in, NaN out. The derivative is the exact
    ``(x dy - y dx) / (x^2 + y^2)``, 0 at the origin.
    """
    y = jnp.asarray(y)
    x = jnp.asarray(x)
    dtype = jnp.result_type(y, x, jnp.float32)
    if not jnp.issubdtype(dtype, jnp.floating):
        dtype = jnp.float32
    y, x = jnp.broadcast_arrays(y.astype(dtype), x.astype(dtype))
    if dtype == jnp.float64:
        return jnp.arctan2(y, x)
    if dtype != jnp.float32:  # float16 / bfloat16: compute in float32
        return _atan2_polynomial(y.astype(jnp.float32), x.astype(jnp.float32)).astype(dtype)
    return _atan2_polynomial(y, x)


# sin r = r + r z S(z), cos r = 1 - z / 2 + z^2 C(z), z = r^2, |r| <= pi / 4: relative-minimax
# fits (Lawson iterations, 6,000 Chebyshev nodes, float64) with maximum relative errors
# 3.8e-9 and 1.2e-10, below float32's epsilon. pi / 2 = P1 + P2 + P3 in pieces short
# enough that k P1 and k P2 are exact for the quadrant counts k of |x| < 1e4.
_SIN_S = (-0.16666654609539863, 0.008332160761451934, -0.0001951528314784127)
_COS_C = (0.04166664568295543, -0.001388731625353114, 2.443315697583861e-05)
_PIO2 = (1.5703125, 4.837512969970703125e-4, 7.54978995489188216e-8)


def _polynomial(z, coefficients):
    value = coefficients[-1]
    for c in coefficients[-2::-1]:
        value = value * z + c
    return value


@jax.custom_jvp
def _sincos_polynomial(x):
    k = jnp.round(x * (2.0 / math.pi))
    r = ((x - k * _PIO2[0]) - k * _PIO2[1]) - k * _PIO2[2]
    z = r * r
    sin_r = r + r * z * _polynomial(z, _SIN_S)
    cos_r = 1.0 - 0.5 * z + z * z * _polynomial(z, _COS_C)
    quadrant = jnp.mod(k, 4.0)
    swap = (quadrant == 1.0) | (quadrant == 3.0)
    sin_x = jnp.where(swap, cos_r, sin_r)
    cos_x = jnp.where(swap, sin_r, cos_r)
    sin_x = jnp.where(quadrant >= 2.0, -sin_x, sin_x)
    cos_x = jnp.where((quadrant == 1.0) | (quadrant == 2.0), -cos_x, cos_x)
    return sin_x, cos_x


@_sincos_polynomial.defjvp
def _sincos_polynomial_jvp(primals, tangents):
    (x,), (dx,) = primals, tangents
    sin_x, cos_x = _sincos_polynomial(x)
    return (sin_x, cos_x), (cos_x * dx, -sin_x * dx)


def sincos(x: Float[Array, "..."]) -> tuple[Float[Array, "..."], Float[Array, "..."]]:
    """``(sin x, cos x)``, several times faster than ``jnp.sin`` / ``jnp.cos`` on the CPU.

    XLA's CPU sine and cosine are scalar routines (``python -m experiments.bench --only aoa``
    shows what they cost the SAR spectra); this is a Cody-Waite reduction to
    ``|r| <= pi/4`` and two short polynomials, which vectorise. Float32 errors are a few
    ulps for ``|x| < 1e4`` (the test bounds them by ``3e-7`` absolute there) and grow
    slowly beyond; float64 inputs use ``jnp.sin`` / ``jnp.cos``; NaN and infinities give
    NaN. The derivatives are the exact ``(cos x, -sin x)``.
    """
    x = jnp.asarray(x)
    if not jnp.issubdtype(x.dtype, jnp.floating):
        x = x.astype(jnp.float32)
    if x.dtype == jnp.float64:
        return jnp.sin(x), jnp.cos(x)
    if x.dtype != jnp.float32:
        sin_x, cos_x = _sincos_polynomial(x.astype(jnp.float32))
        return sin_x.astype(x.dtype), cos_x.astype(x.dtype)
    return _sincos_polynomial(x)


def bearings_from_pose(
    pose: Float[Array, "... 3"], points: Float[Array, "K 2"]
) -> Float[Array, "... K"]:
    """Azimuths of ``points`` in the frame of ``pose``: ``wrap(atan2(p_y - y, p_x - x) - theta)``.

    Radians, counter-clockwise from the pose's +x axis, ``[..., K]`` (angles of arrival
    at a device; :mod:`jaxloc.solvers.bearings` inverts them).
    """
    pose = jnp.asarray(pose)
    points = jnp.asarray(points, pose.dtype)
    lead = (1,) * (pose.ndim - 1)
    dx = points[:, 0].reshape(lead + (-1,)) - pose[..., 0:1]
    dy = points[:, 1].reshape(lead + (-1,)) - pose[..., 1:2]
    return wrap_angle(atan2(dy, dx) - pose[..., 2:3])


def safe_atan2(y: Float[Array, "..."], x: Float[Array, "..."]) -> Float[Array, "..."]:
    """atan2 with a finite gradient at (0, 0), where it returns 0."""
    degenerate = (jnp.abs(x) + jnp.abs(y)) < 1e-30
    x_safe = jnp.where(degenerate, 1.0, x)
    y_safe = jnp.where(degenerate, 0.0, y)
    return jnp.where(degenerate, 0.0, jnp.arctan2(y_safe, x_safe))


def circular_mean(
    angles: Float[Array, "... N"],
    weights: Float[Array, "... N"] | None = None,
    axis: int = -1,
) -> Float[Array, "..."]:
    """Weighted circular mean ``atan2(sum w sin a, sum w cos a)``.

    Weights need not be normalised. Returns 0 (with a finite gradient) when the
    resultant vector vanishes, e.g. for two opposite angles.
    """
    angles = jnp.asarray(angles)
    if weights is None:
        weights = jnp.ones_like(angles)
    s = jnp.sum(weights * jnp.sin(angles), axis=axis)
    c = jnp.sum(weights * jnp.cos(angles), axis=axis)
    return safe_atan2(s, c)


def _normalised(weights: Float[Array, "N"] | None, n: int, dtype) -> Float[Array, "N"]:
    if weights is None:
        return jnp.full((n,), 1.0 / n, dtype=dtype)
    weights = jnp.asarray(weights, dtype=dtype)
    return weights / jnp.maximum(jnp.sum(weights), jnp.finfo(dtype).tiny)


def _pose_mean(poses: Float[Array, "N 3"], w: Float[Array, "N"]) -> Float[Array, "3"]:
    # w normalised: (sum w x, sum w y, atan2(sum w sin t, sum w cos t)).
    x, y, t = poses[:, 0], poses[:, 1], poses[:, 2]
    mean_t = safe_atan2(jnp.sum(w * jnp.sin(t)), jnp.sum(w * jnp.cos(t)))
    return jnp.stack([jnp.sum(w * x), jnp.sum(w * y), mean_t])


def _pose_covariance(
    poses: Float[Array, "N 3"], w: Float[Array, "N"], mean: Float[Array, "3"]
) -> Float[Array, "3 3"]:
    # The six distinct entries of sum_i w_i r_i r_i^T as plain weighted column sums (XLA
    # fuses them into one multi-output reduction instead of an [N, 3] x [N, 3] dot with a
    # strided operand).
    rx, ry = poses[:, 0] - mean[0], poses[:, 1] - mean[1]
    rt = wrap_angle(poses[:, 2] - mean[2])
    wx, wy, wt = w * rx, w * ry, w * rt
    sxx, sxy, sxt = jnp.sum(wx * rx), jnp.sum(wx * ry), jnp.sum(wx * rt)
    syy, syt, stt = jnp.sum(wy * ry), jnp.sum(wy * rt), jnp.sum(wt * rt)
    return jnp.stack(
        [jnp.stack([sxx, sxy, sxt]), jnp.stack([sxy, syy, syt]), jnp.stack([sxt, syt, stt])]
    )


def weighted_pose_mean(
    poses: Float[Array, "N 3"], weights: Float[Array, "N"] | None = None
) -> Float[Array, "3"]:
    """Weighted mean pose: arithmetic mean of (x, y), circular mean of theta.

    With ``w`` normalised, ``m = (sum w x, sum w y, atan2(sum w sin t, sum w cos t))``.
    ``weights`` are linear (not log) and need not sum to one; ``None``: equal weights.
    """
    poses = jnp.asarray(poses)
    return _pose_mean(poses, _normalised(weights, poses.shape[0], poses.dtype))


def weighted_pose_covariance(
    poses: Float[Array, "N 3"],
    weights: Float[Array, "N"] | None = None,
    mean: Float[Array, "3"] | None = None,
) -> Float[Array, "3 3"]:
    """Weighted covariance of poses about ``mean``, heading residuals wrapped.

    Sigma = sum_i w_i r_i r_i^T with r_i = (x_i - x, y_i - y, wrap(t_i - t)), ``w``
    normalised: the (biased) estimator particle filters use. ``mean`` defaults to
    :func:`weighted_pose_mean`.
    """
    poses = jnp.asarray(poses)
    w = _normalised(weights, poses.shape[0], poses.dtype)
    mean = _pose_mean(poses, w) if mean is None else jnp.asarray(mean, poses.dtype)
    return _pose_covariance(poses, w, mean)


def weighted_pose_moments(
    poses: Float[Array, "N 3"], weights: Float[Array, "N"] | None = None
) -> tuple[Float[Array, "3"], Float[Array, "3 3"]]:
    """:func:`weighted_pose_mean` and :func:`weighted_pose_covariance` at once.

    The same arithmetic as the two functions, with the weights normalised once; it is
    the particle filter's per-step estimate. ``weights`` are linear and need not sum to
    one.

    Returns:
        ``(mean [3], covariance [3, 3])``.
    """
    poses = jnp.asarray(poses)
    w = _normalised(weights, poses.shape[0], poses.dtype)
    mean = _pose_mean(poses, w)
    return mean, _pose_covariance(poses, w, mean)
