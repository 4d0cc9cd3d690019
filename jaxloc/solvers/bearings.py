"""Position and heading from bearings (angles of arrival) to anchors at known positions.

A device at ``p = (x, y)`` with heading ``theta`` measures, in its own frame
(counter-clockwise from its +x axis), the azimuth ``alpha_k`` towards anchor ``a_k``
(an access point, a beacon, a landmark). The model and its residual are

    alpha_k = wrap(atan2(a_k,y - y, a_k,x - x) - theta) + noise,
    r_k(x, y, theta) = wrap(alpha_k + theta - atan2(a_k,y - y, a_k,x - x)),

and the fix minimises ``sum_k w_k r_k^2`` (``w_k``: 1 for observed anchors, 0 for
missing ones). Three unknowns need at least three bearings; with fewer, or anchors all
on one line through the device, the fix is flagged invalid (never NaN).

**Initialisation without a prior.** For a fixed heading the problem is linear: the
anchor lies on the ray from ``p`` in world direction ``phi_k = alpha_k + theta``, so
``n_k . (a_k - p) = 0`` with the normal ``n_k = (-sin phi_k, cos phi_k)``, a 2 x 2
least-squares solve for ``p``. :func:`bearing_pose_fix` solves it on a grid of
``num_headings`` headings, keeps the heading whose solution has the smallest robust
cost ``sum_k w_k (1 - cos r_k)`` (the line solve ignores which side of the device an
anchor lies on; the wrapped residual does not), then refines ``(x, y, theta)`` with
Levenberg-Marquardt on the wrapped residuals. Everything is fixed-size and runs under
``jit`` and ``vmap`` (batch devices, or candidate combinations).

**Multipath.** A spectrum offers several peaks per anchor, and the strongest one is
not always the direct path. :func:`bearing_pose_fix_candidates` takes ``P`` candidate
azimuths per anchor and solves every combination (``P^K`` of them, one per choice of
peak at each anchor), returning the combination with the least residual.

Example:
    >>> anchors = jnp.array([[0.0, 0.0], [10.0, 0.0], [10.0, 8.0], [0.0, 8.0]])
    >>> truth = jnp.array([3.0, 2.0, 0.4])
    >>> alpha = bearings_from_pose(truth, anchors)             # [4]
    >>> fix = jax.jit(bearing_pose_fix)(alpha, anchors)        # BearingFix
    >>> [round(float(v), 3) for v in fix.pose], bool(fix.valid)
    ([3.0, 2.0, 0.4], True)
"""

from __future__ import annotations

import itertools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from jaxloc._validation import concrete, static_int, static_number
from jaxloc.geometry import bearings_from_pose, wrap_angle

__all__ = [
    "BearingFix",
    "bearing_pose_fix",
    "bearing_pose_fix_candidates",
    "bearing_residuals",
    "bearings_from_pose",
]


class BearingFix(NamedTuple):
    """A pose fix from bearings.

    Fields:
        pose: ``[3]`` ``(x, y, theta)``, ``theta`` wrapped to ``[-pi, pi]``; zeros when
            not ``valid``.
        rms_residual: ``[]`` root-mean-square wrapped residual over the used bearings
            (radians); ``inf`` when not ``valid``.
        num_used: ``[]`` int32, bearings used.
        valid: ``[]`` bool: at least 3 bearings, a finite, well-conditioned solution.
    """

    pose: Float[Array, "3"]
    rms_residual: Float[Array, ""]
    num_used: Int[Array, ""]
    valid: Bool[Array, ""]


def bearing_residuals(
    pose: Float[Array, "3"], bearings: Float[Array, "K"], anchors: Float[Array, "K 2"]
) -> Float[Array, "K"]:
    """``r_k = wrap(alpha_k + theta - atan2(a_k,y - y, a_k,x - x))``, ``[K]`` radians."""
    return wrap_angle(bearings - bearings_from_pose(pose, anchors))


def _check_inputs(name: str, bearings, anchors, mask):
    bearings = jnp.asarray(bearings)
    if not jnp.issubdtype(bearings.dtype, jnp.floating):
        bearings = bearings.astype(jnp.float32)
    anchors = jnp.asarray(anchors, bearings.dtype)
    if anchors.ndim != 2 or anchors.shape[1] != 2 or anchors.shape[0] < 1:
        raise ValueError(f"{name}: anchors must have shape [K, 2], got {tuple(anchors.shape)}")
    if bearings.shape[:1] != anchors.shape[:1]:
        raise ValueError(
            f"{name}: bearings must have one entry per anchor ({anchors.shape[0]}), "
            f"got shape {tuple(bearings.shape)}"
        )
    if mask is None:
        mask = jnp.ones(bearings.shape, bool)
    else:
        mask = jnp.asarray(mask, bool)
        if mask.shape != bearings.shape:
            raise ValueError(
                f"{name}: mask must have the bearings' shape {tuple(bearings.shape)}, "
                f"got {tuple(mask.shape)}"
            )
    for label, value in (("anchors", anchors), ("bearings", bearings)):
        known = concrete(value)
        if known is not None and not np.all(np.isfinite(known)):
            raise ValueError(f"{name}: {label} contain non-finite values")
    known_mask = concrete(mask)
    if known_mask is not None and mask.ndim == 1 and int(known_mask.sum()) < 3:
        raise ValueError(
            f"{name} needs at least 3 bearings for (x, y, heading), got {int(known_mask.sum())}"
        )
    return bearings, anchors, mask


def _line_solve(bearings, anchors, weights, theta):
    """Least-squares position for heading ``theta``: ``[2]`` and the normal matrix's
    smaller eigenvalue relative to its trace (0: degenerate)."""
    phi = bearings + theta
    normal = jnp.stack([-jnp.sin(phi), jnp.cos(phi)], axis=-1)  # [K, 2]
    a = jnp.einsum("k,ki,kj->ij", weights, normal, normal)
    b = jnp.einsum("k,ki,k->i", weights, normal, jnp.sum(normal * anchors, axis=-1))
    det = a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0]
    trace = a[0, 0] + a[1, 1]
    safe = jnp.abs(det) > 1e-9 * jnp.maximum(trace * trace, 1e-30)
    det = jnp.where(safe, det, 1.0)
    position = jnp.stack([a[1, 1] * b[0] - a[0, 1] * b[1], a[0, 0] * b[1] - a[1, 0] * b[0]]) / det
    return jnp.where(safe, position, 0.0), safe


def _robust_cost(pose, bearings, anchors, weights):
    return jnp.sum(weights * (1.0 - jnp.cos(bearing_residuals(pose, bearings, anchors))))


def _solve(bearings, anchors, weights, num_headings: int, iterations: int):
    dtype = bearings.dtype
    headings = jnp.linspace(-math.pi, math.pi, num_headings, endpoint=False, dtype=dtype)
    positions, safe = jax.vmap(lambda t: _line_solve(bearings, anchors, weights, t))(headings)
    poses = jnp.concatenate([positions, headings[:, None]], axis=1)
    costs = jax.vmap(lambda p: _robust_cost(p, bearings, anchors, weights))(poses)
    costs = jnp.where(safe, costs, jnp.inf)
    start = poses[jnp.argmin(costs)]

    def residuals(pose):
        return jnp.sqrt(weights) * bearing_residuals(pose, bearings, anchors)

    def step(_, state):
        pose, damping = state
        r = residuals(pose)
        jac = jax.jacfwd(residuals)(pose)  # [K, 3]
        jtj = jac.T @ jac
        g = jac.T @ r
        scaled = jtj + damping * jnp.diag(jnp.diag(jtj) + 1e-9)
        delta = jnp.linalg.solve(scaled, -g)
        trial = pose + delta
        better = jnp.sum(residuals(trial) ** 2) < jnp.sum(r**2)
        better = better & jnp.all(jnp.isfinite(trial))
        pose = jnp.where(better, trial, pose)
        damping = jnp.where(better, damping * 0.3, damping * 10.0)
        return pose, jnp.clip(damping, 1e-9, 1e9)

    pose, _ = jax.lax.fori_loop(0, iterations, step, (start, jnp.asarray(1e-3, dtype)))
    pose = pose.at[2].set(wrap_angle(pose[2]))
    used = jnp.sum(weights > 0).astype(jnp.int32)
    rms = jnp.sqrt(jnp.sum(residuals(pose) ** 2) / jnp.maximum(used, 1))
    # Conditioning of the final Gauss-Newton system (3 unknowns): a well-posed fix has
    # a clearly positive smallest singular value.
    jac = jax.jacfwd(residuals)(pose)
    singular = jnp.linalg.svd(jac, compute_uv=False)
    conditioned = singular[-1] > 1e-6 * jnp.maximum(singular[0], 1e-30)
    valid = (used >= 3) & jnp.all(jnp.isfinite(pose)) & jnp.any(safe) & conditioned
    return BearingFix(
        pose=jnp.where(valid, pose, 0.0),
        rms_residual=jnp.where(valid, rms, jnp.inf),
        num_used=used,
        valid=valid,
    )


def bearing_pose_fix(
    bearings: Float[Array, "K"],
    anchors: Float[Array, "K 2"],
    mask: Bool[Array, "K"] | None = None,
    num_headings: int = 72,
    iterations: int = 20,
) -> BearingFix:
    """``(x, y, theta)`` from device-frame azimuths to ``K >= 3`` known anchors.

    Grid-initialised (``num_headings`` headings, a linear solve each, see the module
    docstring), then ``iterations`` Levenberg-Marquardt steps on the wrapped residuals.

    Args:
        bearings: ``[K]`` azimuths (radians, counter-clockwise from the device's +x).
        anchors: ``[K, 2]`` anchor positions (metres).
        mask: optional ``[K]`` bool, false for a missing bearing.
        num_headings: heading grid for the initial guess (static).
        iterations: refinement steps (static).

    Raises:
        ValueError: shapes that do not match, non-finite inputs, fewer than 3 bearings
        (when ``mask`` / shapes are concrete; under ``jit`` the fix is flagged invalid).
    """
    num_headings = static_int("bearing_pose_fix num_headings", num_headings)
    iterations = static_int("bearing_pose_fix iterations", iterations, minimum=0)
    bearings, anchors, mask = _check_inputs("bearing_pose_fix", bearings, anchors, mask)
    if bearings.ndim != 1:
        raise ValueError(f"bearing_pose_fix: bearings must be [K], got {tuple(bearings.shape)}")
    weights = mask.astype(bearings.dtype)
    return _solve(jnp.where(mask, bearings, 0.0), anchors, weights, num_headings, iterations)


def bearing_pose_fix_candidates(
    candidates: Float[Array, "K P"],
    anchors: Float[Array, "K 2"],
    mask: Bool[Array, "K P"] | None = None,
    peak_values: Float[Array, "K P"] | None = None,
    residual_std: float = 0.1,
    outlier_cost: float | None = None,
    num_headings: int = 36,
    iterations: int = 15,
) -> tuple[BearingFix, Int[Array, "K"]]:
    """The best fix over every choice of one candidate azimuth per anchor.

    ``candidates[k, p]`` is the ``p``-th peak of anchor ``k``'s spectrum (``mask``
    false where a peak does not exist). Every combination ``c`` (one peak per anchor
    that has any; ``P^K`` in all, enumerated statically) is solved with
    :func:`bearing_pose_fix`'s method, and the valid fix with the smallest RMS residual
    wins. Anchors without any valid peak are left out. Returns ``(fix, choice [K])``:
    the chosen peak index per anchor (``-1`` for anchors left out).

    With ``peak_values`` (the spectrum's value at each peak, ``> 0``) the choice is a
    MAP one instead: the score is ``sum_k r_k^2 / (2 residual_std^2) - sum_k log
    v_k,c_k``, so a weak peak must fit clearly better than a strong one to be chosen.
    With only 3 anchors every combination fits exactly (3 equations, 3 unknowns) and
    only the peak values can decide.

    ``outlier_cost`` (MAP mode, with or without ``peak_values``) also lets an anchor be
    left out, at that cost in the score: an anchor whose direct path is blocked has no
    right peak at all, and one wrong bearing can pull the fix metres away. A cost ``c``
    drops an anchor when its best residual exceeds about ``sqrt(2 c) residual_std``
    (``c = 4.5``: 3 standard deviations). At least 3 anchors are always kept.

    Cost: ``P^K`` small solves (``3^5 = 243`` for five access points and three peaks;
    ``(P + 1)^K`` with ``outlier_cost``); keep ``P`` and ``K`` small.
    """
    num_headings = static_int("bearing_pose_fix_candidates num_headings", num_headings)
    residual_std = static_number(
        "bearing_pose_fix_candidates residual_std", residual_std, low=0.0, low_open=True
    )
    iterations = static_int("bearing_pose_fix_candidates iterations", iterations, minimum=0)
    if outlier_cost is not None:
        outlier_cost = static_number(
            "bearing_pose_fix_candidates outlier_cost", outlier_cost, low=0.0, low_open=True
        )
    candidates = jnp.asarray(candidates)
    if candidates.ndim != 2:
        raise ValueError(
            f"bearing_pose_fix_candidates: candidates must be [K, P], got {tuple(candidates.shape)}"
        )
    name = "bearing_pose_fix_candidates"
    candidates, anchors, mask = _check_inputs(name, candidates, anchors, mask)
    num_anchors, num_peaks = candidates.shape
    if num_peaks < 1:
        raise ValueError(f"{name}: candidates need at least one peak per anchor (P >= 1)")
    choices = num_peaks + (outlier_cost is not None)  # the last one: "left out"
    if choices**num_anchors > 100_000:
        raise ValueError(
            f"{name}: {choices}^{num_anchors} combinations are too many; keep fewer peaks"
        )
    known = concrete(mask)
    if known is not None and int(np.any(known, axis=1).sum()) < 3:
        raise ValueError(f"{name} needs at least 3 anchors with a candidate peak")
    if peak_values is None:
        log_values = jnp.zeros(candidates.shape, candidates.dtype)
    else:
        peak_values = jnp.asarray(peak_values, candidates.dtype)
        if peak_values.shape != candidates.shape:
            raise ValueError(
                f"{name}: peak_values must have the candidates' shape "
                f"{tuple(candidates.shape)}, got {tuple(peak_values.shape)}"
            )
        log_values = jnp.log(jnp.maximum(jnp.where(mask, peak_values, 1.0), 1e-30))
    combos = jnp.asarray(
        np.array(list(itertools.product(range(choices), repeat=num_anchors)), np.int32)
    )  # [C, K]
    has_peak = jnp.any(mask, axis=1)  # [K]
    rows = jnp.arange(num_anchors)

    def solve(combo):
        peak = jnp.minimum(combo, num_peaks - 1)
        dropped = combo == num_peaks  # only with outlier_cost
        chosen = candidates[rows, peak]
        chosen_ok = mask[rows, peak] & ~dropped
        # A combination may only pick valid peaks (or "left out") where the anchor has
        # any; anchors without peaks take index 0 (and are left out), so each
        # combination is counted once.
        allowed = jnp.all(jnp.where(has_peak, chosen_ok | dropped, combo == 0))
        weights = chosen_ok.astype(candidates.dtype)
        fix = _solve(jnp.where(chosen_ok, chosen, 0.0), anchors, weights, num_headings, iterations)
        if peak_values is None and outlier_cost is None:
            score = fix.rms_residual
        else:
            squared = fix.num_used * jnp.square(fix.rms_residual)
            prior = jnp.sum(jnp.where(chosen_ok, log_values[rows, peak], 0.0))
            score = squared / (2.0 * residual_std**2) - prior
            if outlier_cost is not None:
                score = score + outlier_cost * jnp.sum(dropped)
        return fix, allowed & fix.valid, score

    fixes, usable, scores = jax.vmap(solve)(combos)
    score = jnp.where(usable, scores, jnp.inf)
    best = jnp.argmin(score)
    fix = jax.tree_util.tree_map(lambda leaf: leaf[best], fixes)
    any_usable = jnp.any(usable)
    fix = fix._replace(valid=fix.valid & any_usable)
    chosen = combos[best]
    choice = jnp.where(has_peak & any_usable & (chosen < num_peaks), chosen, -1)
    return fix, choice
