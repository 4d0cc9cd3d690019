"""Localization metrics: position / heading errors against a reference trajectory.

All functions are plain ``jnp`` (jit- and vmap-able over runs) on trajectories
``[T, 3]`` of ``(x, y, theta)``; heading errors are wrapped to ``[-pi, pi]``.

* ``position_rmse_m = sqrt(mean ||p_est - p_ref||^2)``
* ``heading_rmse_deg = sqrt(mean wrap(t_est - t_ref)^2)`` in degrees
* ``position_p95_m``: the 95th percentile of the position error
* ``diverged_fraction``: fraction of steps with position error > 0.5 m
* ``convergence_step``: the first step from which the error stays within
  (0.5 m, 10 deg) to the end; ``-1`` if it is not within them at the end.
* ``agreement_step``: without ground truth, the first step from which several
  independent runs agree within 0.5 m to the end.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from jaxloc import geometry

__all__ = [
    "position_errors",
    "heading_errors",
    "tracking_summary",
    "convergence_step",
    "agreement_step",
    "first_step_staying",
    "DIVERGED_THRESHOLD_M",
]

DIVERGED_THRESHOLD_M = 0.5
CONVERGED_HEADING_DEG = 10.0


def position_errors(
    estimate: Float[Array, "T 3"], reference: Float[Array, "T 3"]
) -> Float[Array, "T"]:
    """Euclidean position error per step, metres."""
    return jnp.linalg.norm(
        jnp.asarray(estimate)[..., :2] - jnp.asarray(reference)[..., :2], axis=-1
    )


def heading_errors(
    estimate: Float[Array, "T 3"], reference: Float[Array, "T 3"]
) -> Float[Array, "T"]:
    """Absolute wrapped heading error per step, radians."""
    return jnp.abs(
        geometry.angle_difference(jnp.asarray(estimate)[..., 2], jnp.asarray(reference)[..., 2])
    )


def tracking_summary(
    estimate: Float[Array, "T 3"], reference: Float[Array, "T 3"]
) -> dict[str, Float[Array, ""]]:
    """``position_rmse_m``, ``heading_rmse_deg``, ``position_p95_m``, ``diverged_fraction``."""
    pos = position_errors(estimate, reference)
    head = heading_errors(estimate, reference)
    return {
        "position_rmse_m": jnp.sqrt(jnp.mean(pos**2)),
        "heading_rmse_deg": jnp.degrees(jnp.sqrt(jnp.mean(head**2))),
        "position_p95_m": jnp.percentile(pos, 95.0),
        "diverged_fraction": jnp.mean(pos > DIVERGED_THRESHOLD_M),
    }


def converged_mask(
    estimate: Float[Array, "T 3"],
    reference: Float[Array, "T 3"],
    position_tolerance: float = DIVERGED_THRESHOLD_M,
    heading_tolerance_deg: float = CONVERGED_HEADING_DEG,
) -> Bool[Array, "T"]:
    """Steps whose error is within both tolerances."""
    return (position_errors(estimate, reference) <= position_tolerance) & (
        heading_errors(estimate, reference) <= math.radians(heading_tolerance_deg)
    )


def convergence_step(
    estimate: Float[Array, "T 3"],
    reference: Float[Array, "T 3"],
    position_tolerance: float = DIVERGED_THRESHOLD_M,
    heading_tolerance_deg: float = CONVERGED_HEADING_DEG,
) -> Int[Array, ""]:
    """First step from which the estimate stays within tolerance to the end, else ``-1``."""
    return first_step_staying(
        converged_mask(estimate, reference, position_tolerance, heading_tolerance_deg)
    )


def first_step_staying(ok: Bool[Array, "T"]) -> Int[Array, ""]:
    """First index from which ``ok`` holds to the end, ``-1`` if it fails at the end."""
    stays = jnp.flip(jnp.cumprod(jnp.flip(jnp.asarray(ok)).astype(jnp.int32))).astype(bool)
    return jnp.where(stays[-1], jnp.argmax(stays), -1).astype(jnp.int32)


def agreement_step(
    estimates: Float[Array, "B T 3"], position_tolerance: float = DIVERGED_THRESHOLD_M
) -> Int[Array, ""]:
    """Consistency without ground truth: the first step from which the estimates of
    ``B`` independent runs all lie within ``position_tolerance`` of each other (largest
    pairwise distance) to the end; ``-1`` if they disagree at the end."""
    xy = jnp.asarray(estimates)[..., :2]
    pairwise = jnp.linalg.norm(xy[:, None, :, :] - xy[None, :, :, :], axis=-1)  # [B, B, T]
    return first_step_staying(jnp.max(pairwise, axis=(0, 1)) <= position_tolerance)
