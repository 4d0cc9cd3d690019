"""Position fixes from ranges to anchors at known positions (trilateration, multilateration).

A device at ``x`` (``D = 2`` or ``3``) measures ranges ``d_k`` to anchors ``a_k``. The
model, with an optional constant offset ``b`` (a range bias, or a clock offset times the
signal speed: pseudoranges) and scale ``s``, and its residual are

    d_k = s ||x - a_k|| + b + noise,        r_k(x, b, s) = s ||x - a_k|| + b - d_k.

* :func:`two_range_fix`: two ranges in the plane in closed form. With ``L1`` at the
  origin and ``L2`` at ``(a, 0)`` of the anchors' own frame,
  ``x = (a^2 + d1^2 - d2^2) / (2a)`` and ``y = +-sqrt(d1^2 - x^2)``: both solutions,
  which :func:`nearest_solution` (a prior, or the last fix: continuity) or
  :func:`third_anchor_solution` (a third anchor's range) disambiguate.
* :func:`linear_multilateration`: the circle differences
  ``2 (a_k - a_0)^T x = |a_k|^2 - |a_0|^2 - d_k^2 + d_0^2`` solved by weighted least
  squares, ``a_0`` the anchors' centroid (differences against it are better
  conditioned than against one anchor). Exact for exact ranges; a start for
  :func:`range_fix`, which it biases under noise.
* :func:`range_fix`: Levenberg-Marquardt on ``sum_k w_k rho(r_k)`` with ``rho`` the
  squared (``l2``), Huber or Cauchy loss of scale ``c`` (iteratively reweighted:
  ``w = 1`` / ``min(1, c / |r|)`` / ``1 / (1 + (r / c)^2)``), over ``x`` and, as asked,
  ``b`` and ``s``. Its covariance is ``sigma^2 (J^T W J)^-1`` of the position block,
  ``sigma`` given or estimated from the weighted residuals.
* :func:`gdop`: the geometric dilution of precision ``sqrt(trace((H^T H)^-1))``,
  ``H``'s rows the unit vectors from the anchors to ``x`` (with a column of ones when
  a clock offset is solved too).

Missing ranges (``mask`` false, or a non-finite range) have zero weight. Too few anchors
for the unknowns is an error when the function is traced; too few usable ranges, anchors
all on one line (a plane in 3D), or an ill-conditioned or non-finite solution at runtime
give a fix flagged ``valid=False`` with finite fields, never NaN. Everything is
fixed-size: ``jit`` and ``vmap`` over epochs or devices, and :func:`range_fix` is
differentiable in the ranges (through its fixed number of iterations).

Example:
    >>> anchors = jnp.array([[0.0, 0.0], [10.0, 0.0], [10.0, 8.0], [0.0, 8.0]])
    >>> truth = jnp.array([3.0, 2.0])
    >>> ranges = jnp.linalg.norm(truth[None] - anchors, axis=-1) + 0.25   # a 0.25 m bias
    >>> fix = jax.jit(range_fix, static_argnames=("bias",))(anchors, ranges, bias="offset")
    >>> [round(float(v), 3) for v in fix.position], round(float(fix.offset), 3), bool(fix.valid)
    ([3.0, 2.0], 0.25, True)
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from jaxloc._validation import as_float, check_shape, static_int, static_number

__all__ = [
    "LOSSES",
    "RANGE_BIASES",
    "LinearFix",
    "RangeFix",
    "TwoRangeFix",
    "gdop",
    "linear_multilateration",
    "nearest_solution",
    "range_fix",
    "range_residuals",
    "third_anchor_solution",
    "two_range_fix",
]

LOSSES = ("l2", "huber", "cauchy")
"""The robust losses of :func:`range_fix`."""
RANGE_BIASES = ("none", "offset", "scale", "both")
"""The range-model terms :func:`range_fix` solves for besides the position."""

_FLAT = 1e-6  # anchors are on one line (plane) when their spread's singular values are
# below this fraction of the largest one


class TwoRangeFix(NamedTuple):
    """The two solutions of two ranges in the plane.

    Fields:
        solutions: ``[2, 2]``, the two mirror points (left, then right of the line
            from the first anchor to the second); both the point on that line when
            the circles do not meet (the ranges' noise) or touch.
        intersect: ``[]`` bool: the circles meet (``|d1 - d2| <= a <= d1 + d2``).
        valid: ``[]`` bool: finite ranges and distinct anchors.
    """

    solutions: Float[Array, "2 2"]
    intersect: Bool[Array, ""]
    valid: Bool[Array, ""]


class LinearFix(NamedTuple):
    """A linear least-squares multilateration.

    Fields:
        position: ``[D]``; the used anchors' centroid when not ``valid``.
        num_used: ``[]`` int32, ranges used.
        valid: ``[]`` bool: at least ``D + 1`` usable ranges from anchors not all on
            one line (plane).
    """

    position: Float[Array, "D"]
    num_used: Int[Array, ""]
    valid: Bool[Array, ""]


class RangeFix(NamedTuple):
    """A least-squares range fix.

    Fields:
        position: ``[D]``; the start when not ``valid``.
        offset: ``[]`` range offset ``b`` (0 unless solved for).
        scale: ``[]`` range scale ``s`` (1 unless solved for).
        covariance: ``[D, D]`` of the position; ``inf`` on the diagonal when not
            ``valid``.
        rms_residual: ``[]`` root-mean-square residual over the used ranges (metres);
            ``inf`` when not ``valid``.
        num_used: ``[]`` int32, ranges used.
        valid: ``[]`` bool: enough usable ranges for the unknowns (one more than
            them), anchors not all on one line (plane), a finite, well-conditioned
            solution.
    """

    position: Float[Array, "D"]
    offset: Float[Array, ""]
    scale: Float[Array, ""]
    covariance: Float[Array, "D D"]
    rms_residual: Float[Array, ""]
    num_used: Int[Array, ""]
    valid: Bool[Array, ""]


# ------------------------------------------------------------------ checks


def _inputs(anchors, ranges, mask, unknowns: int = 0):
    """Checked ``anchors [M, D]`` (``D`` 2 or 3), ``ranges [M]`` and the weights ``[M]``
    (1 for a usable range: in ``mask`` and finite), as floats of one dtype."""
    sizes: dict = {}
    shape = check_shape("anchors", anchors, "M D", dtype="real", sizes=sizes)
    check_shape("ranges", ranges, "M", dtype="real", sizes=sizes)
    if shape[1] not in (2, 3):
        raise ValueError(f"anchors must be [M, 2] or [M, 3] positions, got shape {shape}")
    if shape[0] < unknowns + 1:
        raise ValueError(
            f"anchors must number at least {unknowns + 1} for {unknowns} unknowns, got {shape[0]}"
        )
    dtype = jnp.result_type(as_float(anchors), as_float(ranges))
    anchors, ranges = jnp.asarray(anchors, dtype), jnp.asarray(ranges, dtype)
    usable = jnp.isfinite(ranges) & jnp.all(jnp.isfinite(anchors), axis=-1)
    if mask is not None:
        check_shape("mask", mask, "M", dtype="bool", sizes=sizes)
        usable = usable & jnp.asarray(mask)
    anchors = jnp.where(usable[:, None], anchors, 0.0)
    return anchors, jnp.where(usable, ranges, 0.0), usable.astype(dtype)


def _spread(anchors, weights):
    """Whether the weighted anchors span their space (not all on one line / plane), and
    their weighted centroid."""
    total = jnp.maximum(jnp.sum(weights), 1.0)
    centroid = weights @ anchors / total
    centred = (anchors - centroid[None, :]) * jnp.sqrt(weights)[:, None]
    smallest, largest = _eigen_extremes(centred.T @ centred)  # the singular values squared
    tiny = jnp.finfo(anchors.dtype).tiny
    spans = jnp.sqrt(jnp.maximum(smallest, 0.0)) > _FLAT * jnp.sqrt(jnp.maximum(largest, tiny))
    return spans, centroid


# ------------------------------------------------------------------ closed forms


def two_range_fix(anchors: Float[Array, "2 2"], ranges: Float[Array, "2"]) -> TwoRangeFix:
    """Both positions in the plane at ``ranges`` from two ``anchors`` (module doc)."""
    check_shape("anchors", anchors, "2 2", dtype="real", note="two (x, y) anchors")
    check_shape("ranges", ranges, "2", dtype="real")
    dtype = jnp.result_type(as_float(anchors), as_float(ranges))
    anchors, ranges = jnp.asarray(anchors, dtype), jnp.asarray(ranges, dtype)
    baseline = anchors[1] - anchors[0]
    a = jnp.linalg.norm(baseline)
    valid = jnp.all(jnp.isfinite(anchors)) & jnp.all(jnp.isfinite(ranges)) & (a > 0)
    a_safe = jnp.where(valid, a, 1.0)
    along = jnp.where(valid, baseline / a_safe, jnp.array([1.0, 0.0], dtype))
    normal = jnp.stack([-along[1], along[0]])
    d1, d2 = jnp.where(valid, ranges, 0.0)
    x = (a_safe**2 + d1**2 - d2**2) / (2.0 * a_safe)
    height_sq = d1**2 - x**2
    y = jnp.sqrt(jnp.maximum(height_sq, 0.0))
    base = jnp.where(valid, anchors[0], 0.0) + x * along
    solutions = jnp.stack([base + y * normal, base - y * normal])
    return TwoRangeFix(solutions, valid & (height_sq >= 0), valid)


def nearest_solution(solutions: Float[Array, "2 D"], reference: Float[Array, "D"]) -> Array:
    """The solution nearer ``reference`` (a prior, or the last fix), ``[D]``."""
    check_shape("solutions", solutions, "2 D", dtype="real")
    check_shape("reference", reference, "D", dtype="real")
    distances = jnp.linalg.norm(jnp.asarray(solutions) - jnp.asarray(reference)[None], axis=-1)
    return solutions[jnp.argmin(distances)]


def third_anchor_solution(
    solutions: Float[Array, "2 D"], anchor: Float[Array, "D"], distance: Float[Array, ""]
) -> Array:
    """The solution whose range to a third ``anchor`` is nearer the measured
    ``distance``, ``[D]``."""
    check_shape("solutions", solutions, "2 D", dtype="real")
    check_shape("anchor", anchor, "D", dtype="real")
    check_shape("distance", distance, "", dtype="real")
    offsets = jnp.asarray(solutions) - jnp.asarray(anchor)[None]
    mismatch = jnp.abs(jnp.linalg.norm(offsets, axis=-1) - distance)
    return solutions[jnp.argmin(mismatch)]


def linear_multilateration(
    anchors: Float[Array, "M D"], ranges: Float[Array, "M"], mask: Bool[Array, "M"] | None = None
) -> LinearFix:
    """Linear least-squares position from ``ranges`` to ``anchors`` (module doc)."""
    anchors, ranges, weights = _inputs(anchors, ranges, mask)
    dim = anchors.shape[1]
    spans, centroid = _spread(anchors, weights)
    total = jnp.maximum(jnp.sum(weights), 1.0)
    # ||x - a_k||^2 = d_k^2, less its weighted mean over k: linear in x.
    squared = jnp.sum(anchors**2, axis=-1) - ranges**2
    design = 2.0 * (anchors - centroid[None, :])
    target = squared - weights @ squared / total
    normal = (design * weights[:, None]).T @ design
    normal = normal + jnp.eye(dim, dtype=anchors.dtype) * jnp.finfo(anchors.dtype).eps
    position = _spd_solve(normal, (design * weights[:, None]).T @ target)
    num_used = jnp.sum(weights).astype(jnp.int32)
    valid = spans & (num_used >= dim + 1) & jnp.all(jnp.isfinite(position))
    return LinearFix(jnp.where(valid, position, centroid), num_used, valid)


# ------------------------------------------------------------------ least squares


def range_residuals(
    position: Float[Array, "D"],
    anchors: Float[Array, "M D"],
    ranges: Float[Array, "M"],
    offset: Float[Array, ""] = 0.0,
    scale: Float[Array, ""] = 1.0,
) -> Float[Array, "M"]:
    """``r_k = s ||x - a_k|| + b - d_k`` (module doc), ``[M]``."""
    distances = jnp.linalg.norm(jnp.asarray(position)[None] - jnp.asarray(anchors), axis=-1)
    return scale * distances + offset - ranges


def _spd_solve(a: Float[Array, "K K"], b: Array) -> Array:
    """``a^-1 b`` for a small symmetric positive definite ``a`` (``K`` static): Cholesky
    unrolled into elementwise operations, which fuse under ``vmap`` (LAPACK calls on many
    tiny matrices are slow on the CPU). A pivot that is not positive (a singular ``a``)
    is floored at the dtype's smallest normal number, giving a huge, finite step."""
    k = a.shape[-1]
    tiny = jnp.finfo(a.dtype).tiny
    low = [[None] * k for _ in range(k)]
    for j in range(k):
        low[j][j] = jnp.sqrt(jnp.maximum(a[j, j] - sum(low[j][m] ** 2 for m in range(j)), tiny))
        for i in range(j + 1, k):
            low[i][j] = (a[i, j] - sum(low[i][m] * low[j][m] for m in range(j))) / low[j][j]
    y: list = []
    for i in range(k):
        y.append((b[i] - sum(low[i][m] * y[m] for m in range(i))) / low[i][i])
    x: list = [None] * k
    for i in reversed(range(k)):
        x[i] = (y[i] - sum(low[m][i] * x[m] for m in range(i + 1, k))) / low[i][i]
    return jnp.stack(x)


def _eigen_extremes(a: Float[Array, "K K"]) -> tuple[Array, Array]:
    """The smallest and largest eigenvalues of a small symmetric ``a``: closed forms for
    ``K <= 3`` (the trigonometric solution of the characteristic cubic for 3), which fuse
    under ``vmap`` as :func:`_spd_solve` does; ``eigvalsh`` for larger ``K``."""
    k = a.shape[-1]
    if k == 1:
        return a[0, 0], a[0, 0]
    if k == 2:
        mean = 0.5 * (a[0, 0] + a[1, 1])
        radius = jnp.sqrt(0.25 * (a[0, 0] - a[1, 1]) ** 2 + a[0, 1] ** 2)
        return mean - radius, mean + radius
    if k == 3:
        q = jnp.trace(a) / 3.0
        off = a[0, 1] ** 2 + a[0, 2] ** 2 + a[1, 2] ** 2
        p = jnp.sqrt(((a[0, 0] - q) ** 2 + (a[1, 1] - q) ** 2 + (a[2, 2] - q) ** 2 + 2 * off) / 6)
        b = (a - q * jnp.eye(3, dtype=a.dtype)) / jnp.where(p > 0, p, 1.0)
        det = (
            b[0, 0] * (b[1, 1] * b[2, 2] - b[1, 2] * b[2, 1])
            - b[0, 1] * (b[1, 0] * b[2, 2] - b[1, 2] * b[2, 0])
            + b[0, 2] * (b[1, 0] * b[2, 1] - b[1, 1] * b[2, 0])
        )
        half_det = jnp.clip(det / 2.0, -1.0, 1.0)
        phi = jnp.arccos(half_det) / 3.0
        largest = q + 2.0 * p * jnp.cos(phi)
        smallest = q + 2.0 * p * jnp.cos(phi + 2.0 * jnp.pi / 3.0)
        return smallest, largest
    eigen = jnp.linalg.eigvalsh(a)
    return eigen[0], eigen[-1]


def _irls_weights(residuals, loss: str, c: float):
    if loss == "huber":
        return jnp.minimum(1.0, c / jnp.maximum(jnp.abs(residuals), 1e-30))
    if loss == "cauchy":
        return 1.0 / (1.0 + (residuals / c) ** 2)
    return jnp.ones_like(residuals)


def _cost(residuals, weights, loss: str, c: float):
    if loss == "huber":
        size = jnp.abs(residuals)
        rho = jnp.where(size <= c, 0.5 * residuals**2, c * (size - 0.5 * c))
    elif loss == "cauchy":
        rho = 0.5 * c**2 * jnp.log1p((residuals / c) ** 2)
    else:
        rho = 0.5 * residuals**2
    return jnp.sum(weights * rho)


def _unpack(params, dim: int, bias: str):
    offset = params[dim] if bias in ("offset", "both") else jnp.zeros((), params.dtype)
    scale = params[-1] if bias in ("scale", "both") else jnp.ones((), params.dtype)
    return params[:dim], offset, scale


def _jacobian(params, anchors, dim: int, bias: str):
    """Residuals ``[M]`` and their Jacobian ``[M, P]`` in the parameters."""
    position, offset, scale = _unpack(params, dim, bias)
    delta = position[None, :] - anchors
    norm = jnp.linalg.norm(delta, axis=-1)
    unit = delta / jnp.maximum(norm, jnp.finfo(delta.dtype).tiny)[:, None]
    columns = [scale * unit]
    if bias in ("offset", "both"):
        columns.append(jnp.ones_like(norm)[:, None])
    if bias in ("scale", "both"):
        columns.append(norm[:, None])
    return scale * norm + offset, jnp.concatenate(columns, axis=-1)


def range_fix(
    anchors: Float[Array, "M D"],
    ranges: Float[Array, "M"],
    initial: Float[Array, "D"] | None = None,
    mask: Bool[Array, "M"] | None = None,
    *,
    loss: str = "l2",
    loss_scale: float = 1.0,
    bias: str = "none",
    noise_std: float | None = None,
    iterations: int = 20,
) -> RangeFix:
    """Levenberg-Marquardt range fix (module doc).

    Args:
        anchors: ``[M, D]`` anchor positions, ``D`` 2 or 3.
        ranges: ``[M]`` measured ranges (metres); non-finite ones are not used.
        initial: ``[D]`` start; default the :func:`linear_multilateration` fix (the
            anchors' centroid when it has none).
        mask: ``[M]`` bool, the ranges to use (default all finite ones).
        loss: one of :data:`LOSSES`; ``loss_scale`` its ``c`` (metres).
        bias: one of :data:`RANGE_BIASES`: which of the offset ``b`` and scale ``s``
            are solved for with the position.
        noise_std: the ranges' noise ``sigma`` for the covariance (metres); default the
            weighted residuals' RMS over the degrees of freedom.
        iterations: Levenberg-Marquardt steps, a fixed count (one ``lax.scan``; a step
            that would raise the cost is not taken).

    Returns:
        A :class:`RangeFix`.

    Raises:
        ValueError: shapes, fewer anchors than the unknowns plus one, or a setting out
            of range (one line naming it).
    """
    if loss not in LOSSES:
        raise ValueError(f"loss must be one of {', '.join(LOSSES)}, got {loss!r}")
    if bias not in RANGE_BIASES:
        raise ValueError(f"bias must be one of {', '.join(RANGE_BIASES)}, got {bias!r}")
    c = static_number("loss_scale", loss_scale, low=0.0, low_open=True)
    iterations = static_int("iterations", iterations)
    if noise_std is not None:
        noise_std = static_number("noise_std", noise_std, low=0.0, low_open=True)
    dim = check_shape("anchors", anchors, "M D", dtype="real")[1]
    extra = {"none": 0, "offset": 1, "scale": 1, "both": 2}[bias]
    unknowns = dim + extra
    anchors, ranges, weights = _inputs(anchors, ranges, mask, unknowns)
    dtype = anchors.dtype
    spans, centroid = _spread(anchors, weights)
    if initial is None:
        start = linear_multilateration(anchors, ranges, weights > 0).position
    else:
        check_shape("initial", initial, f"{dim}", dtype="real")
        start = jnp.asarray(initial, dtype)
        start = jnp.where(jnp.all(jnp.isfinite(start)), start, centroid)
    extras = [jnp.zeros(1, dtype)] * (bias in ("offset", "both"))
    extras += [jnp.ones(1, dtype)] * (bias in ("scale", "both"))
    params = jnp.concatenate([start, *extras])
    eye = jnp.eye(unknowns, dtype=dtype)

    def total_cost(params):
        predicted, _ = _jacobian(params, anchors, dim, bias)
        return _cost(predicted - ranges, weights, loss, c)

    def step(state, _):
        params, damping = state
        predicted, jac = _jacobian(params, anchors, dim, bias)
        residuals = predicted - ranges
        w = weights * _irls_weights(residuals, loss, c)
        normal = (jac * w[:, None]).T @ jac
        gradient = jac.T @ (w * residuals)
        damped = normal + damping * (jnp.diag(jnp.diag(normal)) + 1e-12 * eye)
        candidate = params - _spd_solve(damped, gradient)
        better = jnp.all(jnp.isfinite(candidate)) & (total_cost(candidate) <= total_cost(params))
        params = jnp.where(better, candidate, params)
        damping = jnp.where(better, damping / 3.0, damping * 3.0)
        return (params, jnp.clip(damping, 1e-9, 1e9)), None

    (params, _), _ = jax.lax.scan(step, (params, jnp.asarray(1e-3, dtype)), None, iterations)

    predicted, jac = _jacobian(params, anchors, dim, bias)
    residuals = predicted - ranges
    w = weights * _irls_weights(residuals, loss, c)
    normal = (jac * w[:, None]).T @ jac
    num_used = jnp.sum(weights).astype(jnp.int32)
    dof = jnp.maximum(jnp.sum(weights) - unknowns, 1.0)
    variance = (
        jnp.asarray(noise_std**2, dtype)
        if noise_std is not None
        else jnp.sum(w * residuals**2) / dof
    )
    smallest, largest = _eigen_extremes(normal)
    conditioned = smallest > _FLAT * jnp.maximum(largest, jnp.finfo(dtype).tiny)
    covariance = variance * _spd_solve(normal, eye)[:dim, :dim]
    rms = jnp.sqrt(jnp.sum(weights * residuals**2) / jnp.maximum(jnp.sum(weights), 1.0))
    valid = spans & (num_used >= unknowns + 1) & conditioned
    valid = valid & jnp.all(jnp.isfinite(params)) & jnp.all(jnp.isfinite(covariance))
    position, offset, scale = _unpack(params, dim, bias)
    blank = jnp.diag(jnp.full(dim, jnp.inf, dtype))
    return RangeFix(
        position=jnp.where(valid, position, start),
        offset=jnp.where(valid, offset, 0.0),
        scale=jnp.where(valid, scale, 1.0),
        covariance=jnp.where(valid, covariance, blank),
        rms_residual=jnp.where(valid, rms, jnp.inf),
        num_used=num_used,
        valid=valid,
    )


def gdop(
    anchors: Float[Array, "M D"],
    position: Float[Array, "D"],
    mask: Bool[Array, "M"] | None = None,
    clock_offset: bool = False,
) -> Float[Array, ""]:
    """Geometric dilution of precision at ``position`` (module doc); ``inf`` where the
    geometry does not fix the unknowns (``clock_offset``: a solved range offset too)."""
    dim = check_shape("anchors", anchors, "M D", dtype="real")[1]
    check_shape("position", position, f"{dim}", dtype="real")
    anchors, _, weights = _inputs(anchors, jnp.zeros(jnp.shape(anchors)[0]), mask)
    position = jnp.asarray(position, anchors.dtype)
    delta = position[None, :] - anchors
    unit = delta / jnp.maximum(jnp.linalg.norm(delta, axis=-1), 1e-30)[:, None]
    design = jnp.concatenate([unit, jnp.ones_like(unit[:, :1])], -1) if clock_offset else unit
    normal = (design * weights[:, None]).T @ design
    eigen = jnp.linalg.eigvalsh(normal)
    conditioned = eigen[0] > _FLAT * jnp.maximum(eigen[-1], jnp.finfo(normal.dtype).tiny)
    eye = jnp.eye(normal.shape[0], dtype=normal.dtype)
    value = jnp.sqrt(jnp.trace(jnp.linalg.inv(normal + 1e-30 * eye)))
    return jnp.where(conditioned & jnp.isfinite(value), value, jnp.inf)
