"""Calibrating a wall-texture likelihood on the position along the wall.

The laser's wall lines fix the heading and the distance to a wall; the texture term of
:class:`jaxloc.sensors.WallTextureModel` must fix the position along it. Its temperature
``T``, the reliability weighting ``beta`` (``a_m = 1 + beta R_m^2``) and the outlier rate
are learnt here from frames at known poses: each true pose ``x_t`` is shifted by ``C``
offsets ``o_c`` (odd ``C``, ``o`` evenly spaced in ``[-R, R]``, ``o = 0`` in the middle)
along the wall, and the texture log-likelihoods ``l_c`` of the candidates are normalised
over them,

    p_t(c) = exp(l_c - logsumexp_c' l_c'),   nll_t = -log p_t(centre),
    soft_t = sum_c p_t(c) o_c   (the soft-argmin estimate of the along-wall error).

:func:`along_wall_nll` averages ``nll_t`` over the frames whose texture measures
(:meth:`WallTextureModel.texture_valid`) and then over the corridors of the data; it is
a loss for :func:`jaxloc.calibration.fit`. :func:`along_wall_summary` reports a model on
one corridor (before and after fitting), :func:`along_wall_report` with the model's
texture parameters; :func:`fit_along_wall` fits them with Adam.

Example:
    >>> import optax
    >>> from jaxloc import sim
    >>> from jaxloc.calibration import fit
    >>> from jaxloc.sensors import WallTextureModel, WallWindow
    >>> key_world, key_map, key_obs = jax.random.split(jax.random.key(0), 3)
    >>> scene = sim.corridor_world(key_world, length=8.0, width=2.0)    # textured walls
    >>> grid = sim.corridor_grid(8.0, 2.0, 0.02, margin=0.2)
    >>> rig = sim.LaserCameraRig.create(scene.world, grid, max_range=4.0, num_beams=121,
    ...                                 image_height=24, image_width=256)
    >>> window = WallWindow(width_m=1.6, num_columns=32)
    >>> world = rig.texture_map(key_map, sim.centre_line_poses(8.0, 2.0, 0.5),
    ...                         scene.world.segments[:4], window)       # a mapping run
    >>> poses = jnp.stack([jnp.linspace(2.0, 6.0, 8), jnp.full(8, 0.8), jnp.zeros(8)], 1)
    >>> observations = rig.observe(key_obs, poses, window)             # frames at known poses
    >>> candidates, offsets = along_wall_candidates(poses, 1.0, 41)
    >>> candidates.shape                                               # [T, C, 3]
    (8, 41, 3)
    >>> data = [(observations, candidates, offsets, world)]      # one corridor
    >>> model = WallTextureModel.create(temperature=0.05)
    >>> result = fit(model, along_wall_nll, data, optax.adam(0.05), 20,
    ...              trainable=("log_temperature", "log_range_weight", "texture_outlier_logit"))
    >>> [round(float(loss), 2) for loss in (result.losses[0], result.losses[-1])]
    [2.36, 1.89]
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jaxtyping import Array, Bool, Float, Scalar

from jaxloc._validation import static_number
from jaxloc.calibration.fit import fit

__all__ = [
    "TEXTURE_PARAMETERS",
    "along_wall_candidates",
    "along_wall_nll",
    "along_wall_report",
    "along_wall_summary",
    "along_wall_terms",
    "fit_along_wall",
]


def along_wall_candidates(
    poses: Float[Array, "T 3"],
    range_m: float,
    num_candidates: int,
    direction: tuple[float, float] = (1.0, 0.0),
) -> tuple[Float[Array, "T C 3"], Float[Array, " C"]]:
    """Candidate poses ``[T, C, 3]``: each pose shifted by ``o_c`` along ``direction``
    (a unit vector, the wall's), ``o = linspace(-range_m, range_m, C)``; and ``o`` ``[C]``.

    ``num_candidates`` should be odd so that the true pose (``o = 0``) is the middle one.
    """
    offsets = jnp.linspace(-range_m, range_m, num_candidates)
    axis = jnp.array([direction[0], direction[1], 0.0])
    shifted = poses[:, None, :] + offsets[None, :, None] * axis[None, None, :]
    return shifted, offsets


def along_wall_terms(
    model, observations, candidates: Float[Array, "T C 3"], offsets: Float[Array, " C"], world
) -> tuple[Float[Array, " T"], Float[Array, " T"], Bool[Array, " T"]]:
    """Per frame: ``nll_t`` of the true (middle) candidate, the soft-argmin offset
    ``soft_t`` and whether any texture wall measures (``model.texture_valid``).

    Args:
        model: a :class:`jaxloc.sensors.WallTextureModel` (or any model with
            ``texture_log_likelihood`` and ``texture_valid``).
        observations: stacked :class:`jaxloc.sensors.WallTextureObservation` ``[T]``.
        candidates, offsets: from :func:`along_wall_candidates`.
        world: the :class:`jaxloc.sensors.WallTextureMap`.
    """

    def frame(z, poses):
        log_p = model.texture_log_likelihood(z, poses, world)
        log_p = log_p - jax.scipy.special.logsumexp(log_p)
        centre = offsets.shape[0] // 2
        return -log_p[centre], jnp.sum(jnp.exp(log_p) * offsets)

    nll, estimate = jax.vmap(frame)(observations, candidates)
    measured = jnp.any(model.texture_valid(observations), axis=1)
    return nll, estimate, measured


def along_wall_nll(model, data: Sequence[tuple]) -> Scalar:
    """The calibration loss: the mean over ``data``'s corridors of the mean ``nll_t``
    over their measuring frames (0 for a corridor with none).

    Args:
        model: as :func:`along_wall_terms`.
        data: ``(observations, candidates, offsets, world)`` per corridor.
    """
    nll = []
    for observations, candidates, offsets, world in data:
        value, _, measured = along_wall_terms(model, observations, candidates, offsets, world)
        nll.append(jnp.sum(jnp.where(measured, value, 0.0)) / jnp.maximum(jnp.sum(measured), 1))
    return jnp.mean(jnp.stack(nll))


def along_wall_summary(
    model, observations, candidates: Float[Array, "T C 3"], offsets: Float[Array, " C"], world
) -> dict:
    """A model's texture term on one corridor (host side): over the measuring frames,
    ``nll`` (mean ``nll_t``) and ``soft_argmin_rms_m`` (RMS of ``soft_t``, ``None`` for
    both where no frame measures), and the ``measured_fraction`` of the frames.
    Arguments as :func:`along_wall_terms`."""
    nll, estimate, measured = along_wall_terms(model, observations, candidates, offsets, world)
    measured = np.asarray(measured)
    nll, estimate = np.asarray(nll)[measured], np.asarray(estimate)[measured]
    return {
        "nll": float(nll.mean()) if measured.any() else None,
        "soft_argmin_rms_m": float(np.sqrt(np.mean(estimate**2))) if measured.any() else None,
        "measured_fraction": float(measured.mean()),
    }


TEXTURE_PARAMETERS = ("log_temperature", "log_range_weight", "texture_outlier_logit")
"""The texture term's parameters of :class:`jaxloc.sensors.WallTextureModel`, the
``trainable`` of an along-wall calibration (``fit(..., trainable=TEXTURE_PARAMETERS)``)."""


def fit_along_wall(model, data: Sequence[tuple], learning_rate: float, steps: int):
    """The texture term of ``model`` fitted to ``data``: ``steps`` Adam updates
    (``learning_rate``) of :func:`along_wall_nll` over :data:`TEXTURE_PARAMETERS`, the
    other parameters fixed (:func:`jaxloc.calibration.fit`).

    Args:
        model: a :class:`jaxloc.sensors.WallTextureModel`.
        data: ``(observations, candidates, offsets, world)`` per training corridor.

    Returns:
        :class:`jaxloc.calibration.FitResult` (``params``: the fitted model, ``losses``).
        A second call with the same ``learning_rate`` and ``steps`` and data of the same
        shapes reuses the compiled update.

    Raises:
        ValueError: ``learning_rate`` not a positive number, ``steps`` not a positive
            integer (:func:`jaxloc.calibration.fit`).
    """
    optimizer = _adam(static_number("learning_rate", learning_rate, low=0.0, low_open=True))
    return fit(model, along_wall_nll, data, optimizer, steps, trainable=TEXTURE_PARAMETERS)


# One optax transformation per learning rate, so that fit's compiled update is reused.
_adam = functools.lru_cache(maxsize=16)(optax.adam)


def along_wall_report(
    model, observations, candidates: Float[Array, "T C 3"], offsets: Float[Array, " C"], world
) -> dict:
    """:func:`along_wall_summary` after the texture term's constrained parameters:
    ``temperature``, ``range_weight`` and ``texture_outlier`` (the outlier rate,
    ``sigmoid(texture_outlier_logit)``). Arguments as :func:`along_wall_terms`."""
    return {
        "temperature": float(model.temperature),
        "range_weight": float(model.range_weight),
        "texture_outlier": float(jax.nn.sigmoid(model.texture_outlier_logit)),
        **along_wall_summary(model, observations, candidates, offsets, world),
    }
