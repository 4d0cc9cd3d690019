"""Classical EM baseline for the beam model's intrinsic parameters.

This is ``learn_intrinsic_parameters`` of Thrun, Burgard & Fox, *Probabilistic
Robotics*, table 6.2: given measured ranges ``z_i`` and the ranges ``z*_i``
ray-cast at the known (true) poses, alternate

E-step (responsibilities, normalised in log space over the four components
``k in (hit, short, max, rand)``)::

    e_{k,i} = w_k p_k(z_i | z*_i) / sum_j w_j p_j(z_i | z*_i)

with ``p_k`` the model's own component densities
(:meth:`jaxloc.sensors.BeamModel.component_log_densities`: truncated normal,
truncated exponential, softened max-range half-normal, uniform), and

M-step (the book's closed forms; ``m_i`` the beam mask, ``|Z| = sum_i m_i``)::

    w_k          = sum_i m_i e_{k,i} / |Z|
    sigma_hit    = sqrt( sum_i m_i e_{hit,i} (z_i - z*_i)^2 / sum_i m_i e_{hit,i} )
    lambda_short = sum_i m_i e_{short,i} / sum_i m_i e_{short,i} z_i

Deviation from exact maximum likelihood (as in the book): the closed forms for
``sigma_hit`` and ``lambda_short`` are the maximisers for an *untruncated*
Gaussian and an *untruncated* exponential. They ignore the truncation
normalisers of the model's hit component (``eta = Phi((z_max - z*)/s) -
Phi(-z*/s)``) and short component (``1 - exp(-lambda z*)``), which the E-step and
the likelihood do include. So the M-step is not the exact maximiser of EM's
expected complete-data log-likelihood: EM's fixed point is slightly biased
(``lambda_short`` upwards when ``lambda z*`` is small, since a truncated
exponential has a smaller mean than ``1/lambda``), the usual monotone-likelihood
guarantee of EM does not strictly hold, and gradient descent on the exact
likelihood (:func:`beam_nll`) can end at a lower negative log-likelihood. The
mixture-weight update *is* exact. When ``z*`` lies several ``sigma_hit`` inside
``[0, z_max]`` and ``lambda_short z*`` is large the bias is small.

Readings are preprocessed exactly as the model does: ``inf``/``NaN`` readings
are scored as ``z_max``, readings are clipped to ``[0, z_max]`` and ``z*`` to
``[1e-3, z_max]``; the M-step uses these same preprocessed values. ``max_width``,
``max_range``, ``min_range`` and the other static fields are not fitted and are
kept unchanged.
"""

from __future__ import annotations

import numbers

import jax
import jax.numpy as jnp
from flax import struct
from jaxtyping import Array, Bool, Float, Int

from jaxloc.sensors.beam import BeamModel
from jaxloc.sensors.laser import valid_beams

__all__ = ["EMResult", "beam_nll", "em_beam_intrinsics"]

# Smallest mixture weight kept (a zero weight would become a -inf logit).
_MIN_WEIGHT = 1e-12
# Smallest sigma_hit / largest lambda_short the M-step may return.
_MIN_SIGMA = 1e-6
_TINY = 1e-30


@struct.dataclass
class EMResult:
    """Output of :func:`em_beam_intrinsics`.

    Attributes:
        model: the fitted :class:`BeamModel` (static fields of the input kept).
        nll_history: ``[num_iterations]`` mean negative log-likelihood per valid
            beam (exact mixture density) after each iteration; entries past
            ``iterations`` (early stop at ``tol``) are ``NaN``.
        iterations: number of EM iterations performed (int32 scalar).
    """

    model: BeamModel
    nll_history: Float[Array, "T"]
    iterations: Int[Array, ""]


def _check_inputs(model, ranges, expected_ranges, mask):
    if not isinstance(model, BeamModel):
        raise TypeError(f"model must be a BeamModel, got {type(model).__name__}")
    ranges = jnp.asarray(ranges)
    if not jnp.issubdtype(ranges.dtype, jnp.floating):
        ranges = ranges.astype(jnp.result_type(float))
    expected_ranges = jnp.asarray(expected_ranges, dtype=ranges.dtype)
    if ranges.ndim != 1 or ranges.shape[0] < 1:
        raise ValueError(f"ranges must be a non-empty 1-D array [K], got shape {ranges.shape}")
    if expected_ranges.shape != ranges.shape:
        raise ValueError(
            f"expected_ranges must have the shape of ranges {ranges.shape}, "
            f"got {expected_ranges.shape}"
        )
    if mask is None:
        # The beam model's invalid-return policy (jaxloc.sensors.laser): drop NaN
        # and readings <= min_range, keep no-return (inf / >= max_range) beams.
        mask = valid_beams(ranges, model.min_range, model.max_range, keep_no_return=True)
        mask = mask & ~jnp.isnan(expected_ranges)
    else:
        mask = jnp.asarray(mask)
        if mask.shape != ranges.shape:
            raise ValueError(f"mask must have the shape of ranges {ranges.shape}, got {mask.shape}")
        if mask.dtype != jnp.bool_:
            raise ValueError(f"mask must be boolean, got dtype {mask.dtype}")
    # Masked-out beams get harmless values so NaNs cannot leak into sums or gradients.
    z_max = model.max_range
    ranges = jnp.where(mask, ranges, z_max)
    expected_ranges = jnp.where(mask, expected_ranges, z_max)
    return ranges, expected_ranges, mask


def _mixture_log_density(model: BeamModel, log_components):
    """``log sum_k w_k p_k`` from ``[K, 4]`` component log densities (as the model does)."""
    log_w = jax.nn.log_softmax(model.mixture_logits)
    return jax.nn.logsumexp(log_components + log_w[None, :], axis=-1)


def _masked_mean_nll(log_density, mask):
    count = jnp.maximum(jnp.sum(mask), 1).astype(log_density.dtype)
    return -jnp.sum(jnp.where(mask, log_density, 0.0)) / count


def beam_nll(
    model: BeamModel,
    ranges: Float[Array, "K"],
    expected_ranges: Float[Array, "K"],
    mask: Bool[Array, "K"] | None = None,
) -> Float[Array, ""]:
    """Mean negative log-likelihood per valid beam of the full beam-model mixture.

    ``-(1/|Z|) sum_i m_i log p(z_i | z*_i)`` with ``p`` the model's exact density
    (:meth:`BeamModel.beam_log_density`: truncated components and the softened
    max-range spike; ``temperature`` is *not* applied). Differentiable w.r.t. the
    model's array fields (``mixture_logits``, ``log_sigma_hit``,
    ``log_lambda_short``); this is the objective gradient descent minimises and
    the one :func:`em_beam_intrinsics` reports.

    Args:
        model: the beam model.
        ranges: ``[K]`` measured ranges (no-return as ``inf``), flattened over scans.
        expected_ranges: ``[K]`` ray-cast ranges ``z*`` at the known poses.
        mask: ``[K]`` bool, beams to score; ``None`` applies the beam model's
            invalid-return policy (drop ``NaN`` and ``<= min_range``, keep no-return)
            and drops ``NaN`` ``z*``. An all-false mask gives 0.

    Returns:
        Scalar mean NLL (nats per beam).
    """
    ranges, expected_ranges, mask = _check_inputs(model, ranges, expected_ranges, mask)
    log_density = model.beam_log_density(ranges, expected_ranges)
    return _masked_mean_nll(log_density, mask)


def _preprocess(model: BeamModel, ranges, expected_ranges):
    """The same clipping the model applies inside ``component_log_densities``."""
    z_max = model.max_range
    z = jnp.clip(jnp.where(jnp.isfinite(ranges), ranges, z_max), 0.0, z_max)
    z_star = jnp.clip(expected_ranges, 1e-3, z_max)
    return z, z_star


def _m_step(model: BeamModel, log_components, z, z_star, mask):
    """One M-step from the current model's ``[K, 4]`` component log densities."""
    dtype = z.dtype
    log_w = jax.nn.log_softmax(model.mixture_logits).astype(dtype)
    log_joint = log_components + log_w[None, :]
    resp = jnp.exp(log_joint - jax.nn.logsumexp(log_joint, axis=-1, keepdims=True))
    resp = jnp.where(mask[:, None], resp, 0.0)  # [K, 4]
    count = jnp.sum(mask).astype(dtype)
    mass = jnp.sum(resp, axis=0)  # [4]

    weights = jnp.maximum(mass / jnp.maximum(count, 1.0), _MIN_WEIGHT)
    new_logits = jnp.log(weights) - jnp.log(jnp.sum(weights))

    e_hit, e_short = resp[:, 0], resp[:, 1]
    sq = jnp.sum(e_hit * jnp.square(z - z_star))
    sigma = jnp.sqrt(sq / jnp.maximum(mass[0], _TINY))
    new_log_sigma = jnp.where(
        (mass[0] > _TINY) & (sq > 0.0),
        jnp.log(jnp.maximum(sigma, _MIN_SIGMA)),
        model.log_sigma_hit.astype(dtype),
    )
    short_sum = jnp.sum(e_short * z)
    new_log_lambda = jnp.where(
        (mass[1] > _TINY) & (short_sum > _TINY),
        jnp.log(jnp.maximum(mass[1], _TINY)) - jnp.log(jnp.maximum(short_sum, _TINY)),
        model.log_lambda_short.astype(dtype),
    )

    has_data = count > 0
    return model.replace(
        mixture_logits=jnp.where(has_data, new_logits, model.mixture_logits).astype(
            model.mixture_logits.dtype
        ),
        log_sigma_hit=jnp.where(has_data, new_log_sigma, model.log_sigma_hit).astype(
            model.log_sigma_hit.dtype
        ),
        log_lambda_short=jnp.where(has_data, new_log_lambda, model.log_lambda_short).astype(
            model.log_lambda_short.dtype
        ),
    )


def em_beam_intrinsics(
    model: BeamModel,
    ranges: Float[Array, "K"],
    expected_ranges: Float[Array, "K"],
    mask: Bool[Array, "K"] | None = None,
    num_iterations: int = 100,
    tol: float = 1e-6,
) -> EMResult:
    """Fit ``z_hit, z_short, z_max, z_rand, sigma_hit, lambda_short`` by EM (table 6.2).

    See the module docstring for the E- and M-step equations and for why the
    book's closed-form M-step (which ignores the hit and short truncation
    normalisers) is biased and not guaranteed monotone for this truncated model.

    Runs at most ``num_iterations`` iterations in a ``lax.while_loop``, stopping
    early once the mean NLL per beam changes by less than ``tol`` (absolute, nats)
    in one iteration; ``tol=0`` runs all iterations. Jit-able
    (``num_iterations`` static) and vmap-able over datasets.

    Args:
        model: initial :class:`BeamModel`; its static fields (``max_range``,
            ``max_width``, ...) are kept, its array fields are re-estimated.
        ranges: ``[K]`` measured ranges (no-return as ``inf``), flattened over scans
            and beams.
        expected_ranges: ``[K]`` ray-cast ranges ``z*`` at the known (true) poses.
        mask: ``[K]`` bool, valid beams; ``None`` applies the beam model's
            invalid-return policy (see :func:`beam_nll`).
        num_iterations: maximum number of iterations (python int >= 1).
        tol: non-negative stopping tolerance on the per-iteration NLL change.

    Returns:
        :class:`EMResult` with the fitted model, ``nll_history [num_iterations]``
        (``beam_nll`` of the model after each iteration; ``NaN`` past
        ``iterations``) and ``iterations``.
    """
    if isinstance(num_iterations, bool) or not isinstance(num_iterations, numbers.Integral):
        raise ValueError(f"num_iterations must be a python int, got {num_iterations!r}")
    num_iterations = int(num_iterations)
    if num_iterations < 1:
        raise ValueError(f"num_iterations must be >= 1, got {num_iterations}")
    if isinstance(tol, numbers.Real) and not (tol >= 0.0):
        raise ValueError(f"tol must be a non-negative number, got {tol}")
    ranges, expected_ranges, mask = _check_inputs(model, ranges, expected_ranges, mask)
    z, z_star = _preprocess(model, ranges, expected_ranges)
    dtype = z.dtype
    tol = jnp.asarray(tol, dtype)

    log_components = model.component_log_densities(z, z_star).astype(dtype)
    nll0 = _masked_mean_nll(_mixture_log_density(model, log_components).astype(dtype), mask)
    history0 = jnp.full((num_iterations,), jnp.nan, dtype)

    def cond(carry):
        _, _, _, i, done, _ = carry
        return (i < num_iterations) & ~done

    def body(carry):
        current, comps, nll, i, _, history = carry
        new_model = _m_step(current, comps, z, z_star, mask)
        new_comps = new_model.component_log_densities(z, z_star).astype(dtype)
        new_nll = _masked_mean_nll(_mixture_log_density(new_model, new_comps).astype(dtype), mask)
        history = history.at[i].set(new_nll)
        done = jnp.abs(nll - new_nll) < tol
        return new_model, new_comps, new_nll, i + 1, done, history

    carry = (model, log_components, nll0, jnp.int32(0), jnp.asarray(False), history0)
    fitted, _, _, iterations, _, history = jax.lax.while_loop(cond, body, carry)
    return EMResult(model=fitted, nll_history=history, iterations=iterations)
