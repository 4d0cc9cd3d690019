"""Range-model parameters learned at known poses (supervised), by gradient descent.

For a range model with ``log_likelihood(z_t, poses [N, D], anchors) -> [N]``
(:class:`jaxloc.sensors.UwbRangeModel`) and epochs ``t`` of ranges ``z_t [L, K]`` (NaN:
missing) taken at known poses ``x_t``, the loss is the negative log-likelihood per
observed range,

    NLL(theta) = - sum_t log p_theta(z_t | x_t) / #{observed ranges},

minimised with :func:`jaxloc.calibration.fit` over the model's offset, scale, noise and
outlier weight (its tags and anchors stay fixed).

Example:
    >>> from jaxloc.sensors import UwbRangeModel
    >>> anchors = jnp.array([[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]])
    >>> poses = jax.random.uniform(jax.random.key(0), (200, 2), minval=0.5, maxval=3.5)
    >>> d = jnp.linalg.norm(poses[:, None] - anchors[None], axis=-1)[..., None]   # [T, L, 1]
    >>> z = 1.04 * d + 0.05 + 0.02 * jax.random.normal(jax.random.key(1), d.shape)
    >>> start = UwbRangeModel.create(range_std=0.1)
    >>> fitted = fit_range_model(start, z, poses, anchors, optax.adam(0.02), 600).params
    >>> round(float(fitted.scale), 2), round(float(fitted.offset), 2)
    (1.04, 0.05)
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import optax
from jaxtyping import Array, Float

from jaxloc._validation import check_shape
from jaxloc.calibration.fit import FitResult, fit

__all__ = ["RANGE_MODEL_PARAMETERS", "fit_range_model", "range_model_nll"]

RANGE_MODEL_PARAMETERS = ("offset", "log_scale", "log_std", "outlier_logit")
"""The leaves :func:`fit_range_model` trains by default."""


def range_model_nll(model: Any, data: tuple) -> Float[Array, ""]:
    """The module docstring's NLL; ``data = (ranges [T, L, K], poses [T, D], anchors)``."""
    ranges, poses, anchors = data
    per_epoch = jax.vmap(lambda z, pose: model.log_likelihood(z, pose[None], anchors)[0])
    count = jnp.maximum(jnp.sum(jnp.isfinite(ranges)), 1)
    return -jnp.sum(per_epoch(ranges, poses)) / count


def fit_range_model(
    model: Any,
    ranges: Float[Array, "T L K"],
    poses: Float[Array, "T D"],
    anchors: Float[Array, "L A"],
    optimizer: optax.GradientTransformation,
    steps: int,
    trainable=RANGE_MODEL_PARAMETERS,
    progress: bool = False,
) -> FitResult:
    """Fit ``model``'s ``trainable`` leaves to ranges taken at ``poses``.

    Args:
        model: the starting range model.
        ranges: ``[T, L, K]`` (``[T, L]`` for one tag); NaN where missing.
        poses: ``[T, 3]`` poses (or ``[T, 2]`` positions) of the epochs.
        anchors: ``[L, 2]`` or ``[L, 3]``.
        optimizer, steps, trainable, progress: as :func:`jaxloc.calibration.fit`.

    Raises:
        ValueError: ``ranges`` and ``poses`` of different lengths, or no range at all.
    """
    ranges, poses = jnp.asarray(ranges), jnp.asarray(poses)
    check_shape("poses", poses, "T D", dtype="real")
    if ranges.ndim not in (2, 3) or ranges.shape[0] != poses.shape[0]:
        raise ValueError(
            f"ranges must be [T, L, K] with T = {poses.shape[0]} (one epoch per pose), "
            f"got {ranges.shape}"
        )
    if not bool(jnp.any(jnp.isfinite(ranges))):
        raise ValueError("fit_range_model: no finite range to fit")
    data = (ranges, poses, jnp.asarray(anchors, poses.dtype))
    return fit(model, range_model_nll, data, optimizer, steps, trainable=trainable,
               progress=progress, description="range model")  # fmt: skip
