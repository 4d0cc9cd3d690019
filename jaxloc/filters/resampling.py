"""Resampling schemes: ancestor indices drawn from unnormalised log-weights in O(N).

Every resampler has the signature ``resampler(key, log_weights, num_samples) ->
ancestors``: ``log_weights`` is ``[N]`` (unnormalised, entries may be ``-inf``),
``num_samples`` (``M``) is a static Python int, and ``ancestors`` is ``int32
[M]`` with values in ``[0, N)``, in non-decreasing order (residual: the
deterministic copies, then the residual draws). All four schemes are unbiased,
``E[count_i] = M w_i``, and differ in the variance of the offspring counts (Douc & Cappe,
"Comparison of resampling schemes for particle filtering", ISPA 2005; Hol,
Schon & Gustafsson, NSSPW 2006):

============  ==================================  ====================================
scheme        points ``u_j``, ``j = 0..M-1``      offspring count of particle ``i``
============  ==================================  ====================================
multinomial   sorted i.i.d. ``U[0, 1)``           ``Multinomial(M, w)``
stratified    ``(j + U_j) / M``, i.i.d. ``U_j``   ``floor(M w_i) - 1 .. ceil(M w_i) + 1``
systematic    ``(j + U) / M``, one ``U``          ``floor(M w_i)`` or ``ceil(M w_i)``
residual      ``floor(M w_i)`` copies, then       at least ``floor(M w_i)``
              multinomial on the remainder
============  ==================================  ====================================

Log-weights that are not finite numbers have one meaning in every resampler of
jaxloc (these schemes, and the particle resamplers of
:mod:`jaxloc.filters.differentiable` and :mod:`jaxloc.filters.optimal_transport`),
given by :func:`sanitize_log_weights`:

============================  ==================================================
log-weights                   taken as
============================  ==================================================
``-inf`` at some entries      zero weight: that particle is never chosen
``NaN`` at some entries       zero weight, like ``-inf``
``+inf`` at ``K`` entries     all the weight on those: each has ``1 / K``, the
                              finite entries get zero weight
no valid entry (all ``-inf``  uniform weights ``1 / N``; ``sanitize_log_weights``
or ``NaN``)                   returns the flag ``valid = False``
============================  ==================================================

Finite log-weights pass through this unchanged, bit for bit. The particle filter
reports a step with no valid weight as ``info.degenerate`` (and a step whose
observation gave no usable likelihood as ``info.invalid_observation``; see
:mod:`jaxloc.filters.particle_filter`).

Ancestor ``j`` is the particle whose cumulative-weight interval holds the
point: ``a_j = #{i : C_i <= u_j}`` with ``C_i = w_0 + ... + w_i``, i.e.
``searchsorted(C, u, side="right")``.

How it is O(N) (no sort, no binary search over ``N``):

1. *Exact fixed-point weights.* ``w_i`` is rounded to an integer number of units
   ``q_i = round(2^29 w_i)`` and the cumulative weights ``Q_i = q_0 + ... + q_i``
   are an integer prefix sum, exact in any summation order (XLA's parallel
   scans change the order): ``Q`` is non-decreasing, a zero-weight particle has
   ``Q_i = Q_{i-1}`` exactly (so it owns an empty interval and is never drawn),
   and the last entry is the exact total ``T``. A float32 cumulative sum has none
   of these guarantees, and its resolution near 1 is ``2^-24``, 32 times coarser
   than these units. Each particle's probability ``q_i / T`` is within about
   ``2^-30`` of ``w_i`` (for ``N = 10^6`` log-normal weights: mean relative
   error 1e-3, against 3e-2 for a float32 cumsum); particles with ``w_i <
   2^-30`` get no units and are never drawn.
2. *Count of points below each boundary.* For each particle ``i`` the number of
   points below its upper boundary, ``s_i = #{j : u_j < Q_i / T}``, has a
   closed form for systematic and stratified points, computed exactly in
   integer arithmetic from ``M Q_i = n_i T + r_i`` (``n_i = floor(M Q_i / T)``):
   systematic ``s_i = n_i + [r_i > U T]``, stratified
   ``s_i = n_i + [U_{n_i} T < r_i]``. For sorted multinomial points, ``s_i``
   is found inside the point's stratum (expected ``O(1)`` points each).
3. *Repeat.* ``a_j = #{i : s_i <= j}``: a scatter-add of ones at ``s_i``
   followed by a prefix sum over ``M``.

The cost is a few passes over ``N`` and ``M``; there is no data-dependent shape,
so every resampler works under ``jit`` and ``vmap``. Ancestors are integers and
carry no gradient (differentiable resamplers live elsewhere).

Limits, checked when tracing: ``N <= 2^26`` and ``M <= 2^23`` (the integer
arithmetic stays exact within int32); ``log_weights`` must be a floating-point
``[N]`` array and ``key`` a PRNG key.

Example:
    >>> import jax, jax.numpy as jnp
    >>> log_weights = jnp.log(jnp.array([0.1, 0.6, 0.0, 0.3]))
    >>> systematic(jax.random.key(0), log_weights, 10).tolist()  # 1, 6, 0, 3 copies
    [0, 1, 1, 1, 1, 1, 1, 3, 3, 3]
"""

from __future__ import annotations

import operator
from collections.abc import Callable

import jax
import jax.numpy as jnp
from jax import lax
from jaxtyping import Array, Bool, Float, Int32, PRNGKeyArray, Scalar

from jaxloc._validation import check_key, check_shape

__all__ = [
    "RESAMPLERS",
    "Resampler",
    "effective_sample_size",
    "get_resampler",
    "multinomial",
    "normalize_log_weights",
    "offspring_counts",
    "residual",
    "sanitize_log_weights",
    "stratified",
    "systematic",
]

Resampler = Callable[[PRNGKeyArray, Float[Array, "N"], int], Int32[Array, "M"]]

# Fixed-point resolution of the weights: 2^29 units in total. The bounds keep every
# intermediate of ``_scaled_divmod`` inside int32: T <= 2^29 + N/2 and |error| <= 2T.
_UNITS_TOTAL = 2**29
_MAX_PARTICLES = 2**26
_MAX_SAMPLES = 2**23


# --------------------------------------------------------------------------- weights


def _log_weights_array(log_weights) -> Array:
    """``log_weights`` as an array, checked to be a floating-point ``[N]`` vector."""
    log_weights = jnp.asarray(log_weights)
    check_shape("log_weights", log_weights, "N", note="(vmap for batches)")
    return log_weights


def sanitize_log_weights(
    log_weights: Float[Array, "N"],
) -> tuple[Float[Array, "N"], Bool[Array, ""]]:
    """The log-weights a resampler uses, and whether any entry carried weight.

    ``NaN`` is zero weight (``-inf``); if ``K >= 1`` entries are ``+inf`` they share
    all the weight (``-log K`` each, ``-inf`` elsewhere); if no entry is valid (all
    ``-inf`` or ``NaN``) the weights are uniform, ``-log N``, and ``valid`` is
    ``False``. Otherwise the log-weights are returned unchanged (values and
    gradients), and they need not be normalised.

    Args:
        log_weights: ``[N]`` unnormalised log-weights.

    Returns:
        ``(log_weights [N], valid [])``: no ``NaN`` and no ``+inf``, at least one
        finite entry; ``valid`` is ``False`` when no entry had weight.

    Example:
        >>> clean, valid = sanitize_log_weights(jnp.array([0.0, jnp.nan, jnp.inf, jnp.inf]))
        >>> clean.tolist(), bool(valid)  # the two +inf entries share the weight
        ([-inf, -inf, -0.6931471824645996, -0.6931471824645996], True)
        >>> clean, valid = sanitize_log_weights(jnp.array([-jnp.inf, jnp.nan]))
        >>> clean.tolist(), bool(valid)  # nothing valid: uniform, flagged
        ([-0.6931471824645996, -0.6931471824645996], False)
    """
    log_weights = _log_weights_array(log_weights)
    dtype = log_weights.dtype
    log_weights = jnp.where(jnp.isnan(log_weights), -jnp.inf, log_weights)
    infinite = log_weights == jnp.inf
    num_infinite = jnp.sum(infinite)
    valid = jnp.any(log_weights > -jnp.inf)
    share = -jnp.log(jnp.maximum(num_infinite, 1).astype(dtype))
    log_weights = jnp.where(num_infinite > 0, jnp.where(infinite, share, -jnp.inf), log_weights)
    uniform = jnp.full_like(log_weights, -jnp.log(log_weights.shape[0]))
    return jnp.where(valid, log_weights, uniform), valid


def normalize_log_weights(
    log_weights: Float[Array, "N"],
) -> tuple[Float[Array, "N"], Float[Scalar, ""]]:
    """Normalise log-weights: ``log w_i - logsumexp(log w)`` and the normaliser.

    Args:
        log_weights: ``[N]`` unnormalised log-weights; entries may be ``-inf``;
            ``NaN`` and ``+inf`` are read as :func:`sanitize_log_weights` reads them.

    Returns:
        ``(normalized_log_weights [N], log_normalizer [])``. If no entry carries
        weight (every one ``-inf`` or ``NaN``: a degenerate step) the weights are
        reset to uniform, ``-log N``, and ``log_normalizer`` is ``-inf``; no NaN in
        values or gradients. With ``+inf`` entries the weight is shared among them
        and ``log_normalizer`` is ``+inf``.

    Example:
        >>> normalize_log_weights(jnp.log(jnp.array([1.0, 3.0])))[0]  # log [0.25, 0.75]
        Array([-1.3862944 , -0.28768206], dtype=float32)
    """
    raw = _log_weights_array(log_weights)
    # The degenerate reset happens *before* logsumexp, so neither the values nor the
    # gradients of the discarded branch are NaN.
    log_weights, valid = sanitize_log_weights(raw)
    safe_normalizer = jax.nn.logsumexp(log_weights)
    log_normalizer = jnp.where(jnp.any(raw == jnp.inf), jnp.inf, safe_normalizer)
    return log_weights - safe_normalizer, jnp.where(valid, log_normalizer, -jnp.inf)


def effective_sample_size(log_weights: Float[Array, "N"]) -> Float[Scalar, ""]:
    """Kish's effective sample size ``1 / sum_i w_i^2`` of the normalised weights.

    Computed in log space as ``exp(2 logsumexp(log w) - logsumexp(2 log w))``, so
    unnormalised log-weights of any magnitude work. Ranges over ``[1, N]``; returns
    ``0`` when no log-weight carries weight (every one ``-inf`` or ``NaN``); ``K``
    entries at ``+inf`` give ``K`` (see :func:`sanitize_log_weights`).

    Example:
        >>> round(float(effective_sample_size(jnp.zeros(100))), 3)  # uniform weights
        100.0
    """
    log_weights, valid = sanitize_log_weights(log_weights)
    shifted = log_weights - jnp.max(log_weights)  # the maximum is finite after sanitizing
    log_ess = 2.0 * jax.nn.logsumexp(shifted) - jax.nn.logsumexp(2.0 * shifted)
    return jnp.where(valid, jnp.exp(log_ess), 0.0)


def offspring_counts(ancestors: Int32[Array, "M"], num_particles: int) -> Int32[Array, "N"]:
    """Number of times each particle appears in ``ancestors``: ``[N]``, sums to ``M``.

    Example:
        >>> offspring_counts(jnp.array([0, 0, 2]), 4).tolist()
        [2, 0, 1, 0]
    """
    return jnp.zeros(num_particles, jnp.int32).at[ancestors].add(1, mode="drop")


# --------------------------------------------------------------------------- helpers


def _check_sizes(log_weights: Array, num_samples: int, key=None) -> int:
    """Validate the static sizes, the dtype and the key at trace time; return
    ``num_samples`` as an int."""
    if key is not None:
        check_key("key", key)
    try:
        num_samples = operator.index(num_samples)
    except TypeError as error:
        raise ValueError(
            "num_samples must be a static Python int (mark it static under jit, e.g. "
            f"jax.jit(f, static_argnums=2)); got {type(num_samples).__name__}"
        ) from error
    if not 1 <= num_samples <= _MAX_SAMPLES:
        raise ValueError(f"num_samples must be in [1, {_MAX_SAMPLES}], got {num_samples}")
    if log_weights.ndim != 1:
        raise ValueError(
            f"log_weights must have shape [N] (vmap for batches), got {log_weights.shape}"
        )
    if not 1 <= log_weights.shape[0] <= _MAX_PARTICLES:
        raise ValueError(
            f"log_weights must hold 1 to {_MAX_PARTICLES} particles, got {log_weights.shape[0]}"
        )
    check_shape("log_weights", log_weights, "N")
    return num_samples


# Below this length XLA's cumsum (a reduce-window) is used directly. The blocked scan
# already pays off at N = 2000: the systematic step took ~2/3 of the time.
_BLOCKED_PREFIX_MIN_LENGTH = 2**8
_PREFIX_BLOCK = 8


def _prefix_sum(values: Int32[Array, "K"]) -> Int32[Array, "K"]:
    """Inclusive prefix sum of integers (exact, so any summation order gives the same).

    Long inputs use a blocked scan: sums of blocks of 8 (one pass), a recursive
    prefix sum over the block sums, then 8 running additions per block. On a
    2-core CPU at ``10^6`` it took about half the time of ``jnp.cumsum`` (a
    reduce-window) and was on par with ``lax.associative_scan`` on a stored
    input, but 3x faster than the latter when the input is computed in the same
    jit: XLA fuses the producer into each level of strided slices and evaluates
    it several times over.
    """
    length = values.shape[0]
    if length < _BLOCKED_PREFIX_MIN_LENGTH:
        return jnp.cumsum(values, dtype=values.dtype)
    blocks = jnp.pad(values, (0, -length % _PREFIX_BLOCK)).reshape(-1, _PREFIX_BLOCK)
    block_sums = jnp.sum(blocks, axis=1, dtype=values.dtype)
    running = _prefix_sum(block_sums) - block_sums  # exclusive prefix of the blocks
    columns = []
    for column in range(_PREFIX_BLOCK):
        running = running + blocks[:, column]
        columns.append(running)
    return jnp.stack(columns, axis=1).reshape(-1)[:length]


def _units_from_nonnegative(values: Float[Array, "N"]) -> Int32[Array, "N"]:
    """Round non-negative weights to fixed-point units summing to about ``2^29``.

    All-zero input is treated as uniform.
    """
    total = jnp.sum(values)
    values = jnp.where(total > 0, values, jnp.ones_like(values))
    scale = _UNITS_TOTAL / jnp.where(total > 0, total, values.shape[0])
    return jnp.round(values * scale).astype(jnp.int32)


def _fixed_point_weights(log_weights: Float[Array, "N"]) -> Int32[Array, "N"]:
    """Units ``q_i = round(2^29 w_i)`` of the normalised weights; ``-inf`` and ``NaN``
    give 0, ``+inf`` and no valid entry as :func:`sanitize_log_weights`.

    The heaviest particle always gets ``>= 2^29 / N >= 8`` units, so the total is
    positive; an input with no valid entry gives uniform units.
    """
    log_weights, _ = sanitize_log_weights(lax.stop_gradient(jnp.asarray(log_weights)))
    # After sanitizing, the maximum is finite.
    return _units_from_nonnegative(jnp.exp(log_weights - jnp.max(log_weights)))


def _scaled_divmod(
    cumulative: Int32[Array, "N"], num_samples: int, total: Int32[Scalar, ""]
) -> tuple[Int32[Array, "N"], Int32[Array, "N"]]:
    """Exact ``(n, r)`` with ``M Q = n T + r``, ``0 <= r < T``, in 32-bit integers.

    ``M Q`` overflows int32, so ``n`` is first estimated in float32 (error at most
    2 for ``M <= 2^23``) and then corrected twice using the remainder computed
    modulo ``2^32``: its true value lies in ``[-2T, 3T)``, inside int32.
    """
    ratio = cumulative.astype(jnp.float32) / total.astype(jnp.float32)
    estimate = jnp.clip(jnp.floor(num_samples * ratio), 0, num_samples).astype(jnp.int32)
    wrapped = jnp.uint32(num_samples) * cumulative.astype(jnp.uint32) - estimate.astype(
        jnp.uint32
    ) * total.astype(jnp.uint32)
    remainder = lax.bitcast_convert_type(wrapped, jnp.int32)
    quotient = estimate
    for _ in range(2):
        step = (remainder >= total).astype(jnp.int32) - (remainder < 0).astype(jnp.int32)
        quotient = quotient + step
        remainder = remainder - step * total
    return quotient, remainder


def _ancestors_from_points_below(
    points_below: Int32[Array, "N"], num_samples: int
) -> Int32[Array, "M"]:
    """``a_j = #{i : s_i <= j}`` for non-decreasing ``s`` in ``[0, M]`` with ``s_{N-1} = M``.

    Particle ``i`` receives the ``s_i - s_{i-1}`` slots ``[s_{i-1}, s_i)``: a
    scatter-add of ones at ``s_i`` then a prefix sum ("repeat" with a static size).
    """
    num_particles = points_below.shape[0]
    boundaries = (
        jnp.zeros(num_samples, jnp.int32)
        .at[points_below]
        .add(1, mode="drop", indices_are_sorted=True)
    )
    return jnp.minimum(_prefix_sum(boundaries), num_particles - 1)


def _uniform_to_units(uniform: Array, total: Int32[Scalar, ""]) -> Int32[Array, "..."]:
    """Map uniforms in ``[0, 1)`` to integers in ``[0, T)`` (monotone)."""
    scaled = jnp.floor(uniform.astype(jnp.float32) * total.astype(jnp.float32))
    # Clip in integers: float32(T - 1) may round up to T.
    return jnp.clip(scaled.astype(jnp.int32), 0, total - 1)


def _points_below_sorted(
    cumulative: Int32[Array, "N"], points: Int32[Array, "M"], total: Int32[Scalar, ""]
) -> Int32[Array, "N"]:
    """``s_i = #{j : p_j < Q_i}`` for sorted integer points ``p`` in ``[0, T]``.

    Points and boundaries are bucketed by the same monotone map ``b(x) = floor(M x /
    T)``; everything in a lower (higher) bucket is below (above) ``Q_i``, so only
    the points in ``Q_i``'s own bucket are compared, by a binary search whose
    length is ``log2`` of the fullest bucket (for uniform points: about 4 steps
    for ``M = 10^6``). Exact for any sorted ``p``. Points equal to ``T`` (unused
    slots) go to an extra bucket that no boundary ``Q_i <= T`` searches.
    """
    num_samples = points.shape[0]
    scale = num_samples / total.astype(jnp.float32)

    def bucket(x):
        index = jnp.clip(jnp.floor(x.astype(jnp.float32) * scale), 0, num_samples - 1)
        return index.astype(jnp.int32)

    point_buckets = jnp.where(points < total, bucket(points), num_samples)
    occupancy = (
        jnp.zeros(num_samples, jnp.int32)
        .at[point_buckets]
        .add(1, mode="drop", indices_are_sorted=True)
    )
    bucket_end = _prefix_sum(occupancy)
    own = bucket(cumulative)
    high = bucket_end[own]
    low = high - occupancy[own]

    def not_done(bounds):
        low, high = bounds
        return jnp.any(low < high)

    def halve(bounds):
        low, high = bounds
        active = low < high
        middle = (low + high) // 2
        below = points[jnp.minimum(middle, num_samples - 1)] < cumulative
        low = jnp.where(active & below, middle + 1, low)
        high = jnp.where(active & ~below, middle, high)
        return low, high

    low, _ = lax.while_loop(not_done, halve, (low, high))
    return low


def _uniforms(key: PRNGKeyArray, count: int) -> Float[Array, "K"]:
    """``count`` i.i.d. ``U[0, 1)`` float32 draws.

    Threefry generates pairs; an odd count is about 4x slower on CPU than the even
    count above it, so an even number is drawn and the last one dropped.
    """
    return jax.random.uniform(key, (count + count % 2,), jnp.float32)[:count]


def _sorted_uniforms(
    key: PRNGKeyArray, num_samples: int, num_valid: Int32[Scalar, ""] | None = None
) -> Float[Array, "M"]:
    """Sorted i.i.d. uniforms in O(M): ``u_j = (E_0 + ... + E_j) / (E_0 + ... + E_R)``.

    The order statistics of ``R`` uniforms are the partial sums of ``R + 1``
    standard exponentials divided by their total (Devroye 1986, ch. V.2). ``R =
    num_valid`` (default ``M``) may be traced: the first ``R`` entries are then the
    sorted sample (in ``[0, 1]``; 1 stands for "just below 1") and the rest are
    ``>= 1``. The partial sums are taken in exact fixed point, so the output is
    sorted whatever the summation order.
    """
    # Standard exponentials -log(1 - U); 1 - U lies in [2^-24, 1].
    exponentials = -jnp.log(1.0 - _uniforms(key, num_samples + 1))
    partial_sums = _prefix_sum(_units_from_nonnegative(exponentials))
    normalizer = partial_sums[-1] if num_valid is None else partial_sums[num_valid]
    return partial_sums[:-1].astype(jnp.float32) / normalizer.astype(jnp.float32)


# --------------------------------------------------------------------------- schemes


def _systematic_from_uniform(
    uniform: Float[Scalar, ""], log_weights: Float[Array, "N"], num_samples: int
) -> Int32[Array, "M"]:
    """Systematic ancestors for the points ``u_j = (j + U) / M`` (``U`` given)."""
    num_samples = _check_sizes(jnp.asarray(log_weights), num_samples)
    cumulative = _prefix_sum(_fixed_point_weights(log_weights))
    total = cumulative[-1]
    quotient, remainder = _scaled_divmod(cumulative, num_samples, total)
    # Points j T + V against boundary M Q_i = n_i T + r_i: n_i + [r_i > V] lie below.
    offset = _uniform_to_units(jnp.asarray(uniform), total)
    points_below = jnp.minimum(quotient + (remainder > offset), num_samples)
    return _ancestors_from_points_below(points_below, num_samples)


def _stratified_from_uniform(
    uniforms: Float[Array, "M"], log_weights: Float[Array, "N"], num_samples: int
) -> Int32[Array, "M"]:
    """Stratified ancestors for the points ``u_j = (j + U_j) / M`` (``U`` given)."""
    num_samples = _check_sizes(jnp.asarray(log_weights), num_samples)
    cumulative = _prefix_sum(_fixed_point_weights(log_weights))
    total = cumulative[-1]
    quotient, remainder = _scaled_divmod(cumulative, num_samples, total)
    # Strata below n_i lie below the boundary, strata above lie above; stratum n_i
    # lies below iff its offset V_{n_i} < r_i.
    offsets = _uniform_to_units(jnp.asarray(uniforms), total)
    in_range = quotient < num_samples
    own = offsets[jnp.minimum(quotient, num_samples - 1)]
    points_below = quotient + (in_range & (own < remainder))
    return _ancestors_from_points_below(points_below, num_samples)


def _multinomial_from_sorted_uniforms(
    sorted_uniforms: Float[Array, "M"], log_weights: Float[Array, "N"], num_samples: int
) -> Int32[Array, "M"]:
    """Ancestors ``searchsorted(C, u, "right")`` for sorted uniforms ``u`` (given)."""
    num_samples = _check_sizes(jnp.asarray(log_weights), num_samples)
    return _multinomial_from_units(sorted_uniforms, _fixed_point_weights(log_weights), num_samples)


def _multinomial_from_units(
    sorted_uniforms: Float[Array, "M"],
    units: Int32[Array, "N"],
    num_samples: int,
    num_valid: Int32[Scalar, ""] | None = None,
) -> Int32[Array, "M"]:
    """Merge sorted uniforms with the cumulative units; only the first ``num_valid``
    (default all) uniforms are points, the slots after them hold no valid ancestor."""
    cumulative = _prefix_sum(units)
    total = cumulative[-1]
    points = _uniform_to_units(sorted_uniforms, total)
    if num_valid is not None:
        # Unused slots become a sentinel T, above every boundary and outside every
        # bucket, so that they cost nothing in the merge.
        slot = jnp.arange(num_samples, dtype=jnp.int32)
        points = jnp.where(slot < num_valid, points, total)
    points_below = _points_below_sorted(cumulative, points, total)
    return _ancestors_from_points_below(points_below, num_samples)


def multinomial(
    key: PRNGKeyArray, log_weights: Float[Array, "N"], num_samples: int
) -> Int32[Array, "M"]:
    """Multinomial resampling: ``M`` i.i.d. draws from ``Categorical(w)``, in O(N + M).

    ``a_j = searchsorted(C, u_(j), "right")`` for the sorted uniforms
    ``u_(0) <= ... <= u_(M-1)``, generated in O(M) from exponential spacings and
    merged with the cumulative weights ``C`` bucket by bucket (expected O(1) work
    per particle). Offspring counts are ``Multinomial(M, w)``: ``Var = M w (1 - w)``.

    Args:
        key: a PRNG key.
        log_weights: ``[N]`` unnormalised log-weights; ``-inf`` is never drawn.
        num_samples: ``M``, a static Python int.

    Returns:
        ``int32 [M]`` ancestor indices in ``[0, N)``, non-decreasing.

    Example:
        >>> ancestors = multinomial(jax.random.key(0), jnp.zeros(5), 8)
        >>> ancestors.shape, ancestors.dtype
        ((8,), dtype('int32'))
    """
    log_weights = jnp.asarray(log_weights)
    num_samples = _check_sizes(log_weights, num_samples, key)
    return _multinomial_from_sorted_uniforms(
        _sorted_uniforms(key, num_samples), log_weights, num_samples
    )


def stratified(
    key: PRNGKeyArray, log_weights: Float[Array, "N"], num_samples: int
) -> Int32[Array, "M"]:
    """Stratified resampling (Kitagawa 1996): one uniform point per stratum, in O(N + M).

    Points ``u_j = (j + U_j) / M``, ``U_j ~ U[0, 1)`` i.i.d.; ``a_j =
    searchsorted(C, u_j, "right")``. A particle covering ``L = M w_i`` strata gets
    between the number of strata its interval contains and the number it touches,
    so ``floor(L) - 1 <= count <= ceil(L) + 1``; ``Var(count) = sum_j p_j (1 -
    p_j)`` with ``p_j`` the share of stratum ``j`` covered, at most the
    multinomial ``M w (1 - w)``.

    Args, returns: as :func:`multinomial`.

    Example:
        >>> stratified(jax.random.key(0), jnp.log(jnp.array([0.5, 0.5])), 4).tolist()
        [0, 0, 1, 1]
    """
    log_weights = jnp.asarray(log_weights)
    num_samples = _check_sizes(log_weights, num_samples, key)
    return _stratified_from_uniform(_uniforms(key, num_samples), log_weights, num_samples)


def systematic(
    key: PRNGKeyArray, log_weights: Float[Array, "N"], num_samples: int
) -> Int32[Array, "M"]:
    """Systematic (low-variance) resampling: one uniform for all strata, in O(N + M).

    Points ``u_j = (j + U) / M``, ``U ~ U[0, 1)``; ``a_j = searchsorted(C, u_j,
    "right")`` (Prob. Rob. table 4.4, "low variance sampler"). Every particle gets
    ``floor(M w_i)`` or ``ceil(M w_i)`` copies, the latter with probability
    ``frac(M w_i)``.

    Args, returns: as :func:`multinomial`.

    Example:
        >>> systematic(jax.random.key(0), jnp.log(jnp.array([0.25, 0.75])), 4).tolist()
        [0, 1, 1, 1]
    """
    log_weights = jnp.asarray(log_weights)
    num_samples = _check_sizes(log_weights, num_samples, key)
    uniform = jax.random.uniform(key, (), jnp.float32)
    return _systematic_from_uniform(uniform, log_weights, num_samples)


def residual(
    key: PRNGKeyArray, log_weights: Float[Array, "N"], num_samples: int
) -> Int32[Array, "M"]:
    """Residual resampling (Liu & Chen 1998) with a multinomial residual, in O(N + M).

    Particle ``i`` first gets ``n_i = floor(M w_i)`` copies (computed exactly from
    the fixed-point weights); the remaining ``R = M - sum_i n_i`` slots are filled
    by multinomial draws from the residual weights ``M w_i - n_i`` (normalised).
    With static shapes, ``M`` residual draws are made and the first ``R`` used.
    Offspring: ``n_i + Binomial(R, (M w_i - n_i) / R)``, so at least ``floor(M w_i)``.

    Output order: the deterministic copies (by particle) followed by the residual
    draws (sorted); neither part nor the whole is guaranteed sorted.

    Args, returns: as :func:`multinomial` (ancestors not sorted).

    Example:
        >>> residual(jax.random.key(0), jnp.zeros(4), 6).tolist()  # 1 copy each, 2 drawn
        [0, 1, 2, 3, 1, 3]
    """
    log_weights = jnp.asarray(log_weights)
    num_samples = _check_sizes(log_weights, num_samples, key)
    units = _fixed_point_weights(log_weights)
    total = jnp.sum(units)
    copies, remainder = _scaled_divmod(units, num_samples, total)
    copy_ends = _prefix_sum(copies)
    num_copies = copy_ends[-1]
    deterministic = _ancestors_from_points_below(copy_ends, num_samples)
    # Residual weights M w_i - n_i are remainder / T; renormalised to fresh units.
    residual_units = _units_from_nonnegative(remainder.astype(jnp.float32))
    num_residual = num_samples - num_copies
    uniforms = _sorted_uniforms(key, num_samples, num_residual)
    drawn = _multinomial_from_units(uniforms, residual_units, num_samples, num_residual)
    slot = jnp.arange(num_samples, dtype=jnp.int32)
    from_residual = drawn[jnp.clip(slot - num_copies, 0, num_samples - 1)]
    return jnp.where(slot < num_copies, deterministic, from_residual)


RESAMPLERS: dict[str, Resampler] = {
    "multinomial": multinomial,
    "systematic": systematic,
    "stratified": stratified,
    "residual": residual,
}


def get_resampler(name: str) -> Resampler:
    """The resampler called ``name`` in :data:`RESAMPLERS`.

    Raises:
        ValueError: for an unknown name; the message lists the known ones.

    Example:
        >>> get_resampler("systematic") is systematic
        True
    """
    try:
        return RESAMPLERS[name]
    except (KeyError, TypeError):
        known = ", ".join(sorted(RESAMPLERS))
        raise ValueError(f"unknown resampler {name!r}; known resamplers: {known}") from None
