"""One resampler protocol for classical and differentiable resampling.

A *particle resampler* maps a weighted particle set to a new one:

    resampler.resample(key, particles [N, D], log_weights [N], num_samples M)
        -> Resampled(particles [M, D], log_weights [M], ancestors [M])

with ``log_weights`` on input normalised (``logsumexp = 0``; entries may be
``-inf``) and on output normalised again. ``ancestors`` are the indices each new
particle was copied from (for the relaxed schemes that mix particles, the index
of the largest mixing weight). The filter (:func:`jaxloc.filters.particle_filter`)
accepts such an object, a scheme name of
:data:`jaxloc.filters.resampling.RESAMPLERS`, or an index function.

The schemes, and what flows back through them:

==================  ========================================  =============================
resampler           forward pass                              gradient
==================  ========================================  =============================
``Plain``           ``x_a``, uniform weights                  through ``x_a`` only (biased:
                                                              the choice of ``a`` is lost)
``StopGradient``    identical to ``Plain`` (same key)         ``w_a / stop_gradient(w_a)``
                                                              carries the score term
                                                              (Scibior & Wood 2021)
``Soft``            ``a ~ alpha w + (1 - alpha) / N``,        through ``w_a / q_a``
                    weights ``w_a / q_a`` (Karkus 2018)
``GumbelSoftmax``   ``x_j = sum_i s_ji x_i``,                 through the relaxed one-hot
                    ``s_j = softmax((log w + g_j) / tau)``    ``s_j`` (biased, low variance)
``OptimalTransport``  barycentric map of the entropic        through Sinkhorn
                    transport plan (Corenflos et al. 2021)    (see :mod:`.optimal_transport`)
==================  ========================================  =============================

Stop-gradient, in formulas: after resampling the new log-weight of particle
``j`` is ``log w_{a_j} - stop_gradient(log w_{a_j}) - log M``. Its value is
``-log M`` (so the forward pass is unchanged, bit for bit) while its gradient is
``grad log w_{a_j}``: the next evidence increment
``log sum_j w_j p(z | x_j)`` then differentiates to the weighted sum of the
lineages' score terms, which makes the gradient of the evidence estimate
``Z_hat`` unbiased (Scibior & Wood, "Differentiable particle filtering without
modifying the forward pass", 2021).

Log-weights that are not finite numbers mean the same in every scheme (see
:func:`jaxloc.filters.resampling.sanitize_log_weights`): ``NaN`` is zero weight,
``K`` entries at ``+inf`` share all the weight, and with no valid entry (all
``-inf`` or ``NaN``) the weights are taken as uniform. The output then holds no
``NaN``: for example ``Soft(0.5)`` with one ``NaN`` log-weight treats it as
``-inf`` (a copy of that particle, drawn from the uniform part of the proposal, gets
zero weight) and the other weights stay finite. Finite log-weights are used unchanged.

Every ``resample`` checks at trace time that ``particles`` is ``[N, D]``,
``log_weights`` is ``[N]`` with the same ``N`` and ``key`` is a PRNG key, and raises a
``ValueError`` naming the argument otherwise.

Angles: particles whose dimensions listed in ``angle_dims`` are headings are
mixed with a circular mean (``atan2`` of the weighted sines and cosines) by the
relaxed schemes, so a relaxed SE(2) particle stays a valid pose.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import lax
from jaxtyping import Array, Float, Int32

from jaxloc.filters import resampling as resampling_lib
from jaxloc.filters.optimal_transport import OptimalTransport
from jaxloc.filters.resampler_protocol import (
    ParticleResampler,
    Resampled,
    check_angle_dims,
    check_resample_arguments,
)

__all__ = [
    "GumbelSoftmax",
    "ParticleResampler",
    "Plain",
    "Resampled",
    "Soft",
    "StopGradient",
    "as_resampler",
    "convex_combination",
]


def _index_function(scheme):
    if isinstance(scheme, str):
        return resampling_lib.get_resampler(scheme)
    if callable(scheme):
        return scheme
    raise ValueError(f"scheme must be a resampler name or an index function, got {scheme!r}")


def convex_combination(
    mixing: Float[Array, "M N"], particles: Float[Array, "N D"], angle_dims: tuple[int, ...] = ()
) -> Float[Array, "M D"]:
    """``y_j = sum_i mixing_ji x_i`` (rows of ``mixing`` sum to 1), with a circular
    mean ``atan2(sum_i m_ji sin x_i, sum_i m_ji cos x_i)`` for the angle dimensions.

    Example:
        >>> x = jnp.array([[0.0, 3.0], [2.0, -3.0]])           # heading in dim 1, near +-pi
        >>> mixed = convex_combination(jnp.array([[0.5, 0.5]]), x, angle_dims=(1,))
        >>> [round(float(v), 4) for v in mixed[0]]              # heading pi, not 0
        [1.0, 3.1416]
    """
    mixed = mixing @ particles
    if not angle_dims:
        return mixed
    dims = jnp.asarray(angle_dims)
    angles = particles[:, dims]
    sines = mixing @ jnp.sin(angles)
    cosines = mixing @ jnp.cos(angles)
    # A zero resultant (opposite headings, equal mix) has a singular atan2 gradient.
    tiny = jnp.finfo(particles.dtype).tiny
    degenerate = (jnp.abs(sines) < tiny) & (jnp.abs(cosines) < tiny)
    heading = jnp.arctan2(jnp.where(degenerate, 0.0, sines), jnp.where(degenerate, 1.0, cosines))
    return mixed.at[:, dims].set(heading)


# Schemes whose ancestors are non-decreasing (see :mod:`jaxloc.filters.resampling`;
# residual ancestors are not sorted).
_SORTED_SCHEMES = frozenset({"systematic", "stratified", "multinomial"})


def _take_ancestors(values: Array, ancestors: Int32[Array, "M"], indices_sorted: bool) -> Array:
    """``values[ancestors]`` along the first axis, ``[M, ...]``.

    The same values as plain indexing; the flags only tell XLA what holds: the
    resampling schemes return indices in ``[0, N)`` (so no clamping is needed) and,
    for ``indices_sorted``, in non-decreasing order. The reverse-mode rule of the
    gather is a scatter-add into ``[N, ...]``, which the sorted hint lets XLA's
    CPU backend emit without the generic (serialised, conflict-handling) path.
    """
    return values.at[ancestors].get(
        indices_are_sorted=indices_sorted, unique_indices=False, mode="promise_in_bounds"
    )


class Plain:
    """Classical resampling: copy ``x_a`` with ``a`` from ``scheme``; uniform weights.

    Gradients flow through the copied particles but not through the choice of
    ancestors, so the gradient of the log-evidence is biased.
    """

    uniform_weights = True

    def __init__(self, scheme="systematic"):
        self.scheme = scheme
        self._index = _index_function(scheme)
        self._sorted = isinstance(scheme, str) and scheme in _SORTED_SCHEMES

    def _take(self, values, ancestors):
        """``values[ancestors]``; see :func:`_take_ancestors`."""
        return _take_ancestors(values, ancestors, self._sorted)

    def _resample(self, key, particles, log_weights, num_samples):
        """The resampled set and the sanitized log-weights it was drawn from."""
        particles, log_weights, num_samples = check_resample_arguments(
            key, particles, log_weights, num_samples
        )
        log_weights, _ = resampling_lib.sanitize_log_weights(log_weights)
        ancestors = self._index(key, log_weights, num_samples).astype(jnp.int32)
        uniform = jnp.full((num_samples,), -jnp.log(num_samples), log_weights.dtype)
        return Resampled(self._take(particles, ancestors), uniform, ancestors), log_weights

    def resample(self, key, particles, log_weights, num_samples):
        return self._resample(key, particles, log_weights, num_samples)[0]

    def __repr__(self):
        return f"{type(self).__name__}(scheme={self.scheme!r})"


class StopGradient(Plain):
    """Scibior & Wood (2021): the forward pass of ``Plain`` (same particles, same
    weights for the same key) with new log-weights
    ``log w_a - stop_gradient(log w_a) - log M`` that carry the score term."""

    def resample(self, key, particles, log_weights, num_samples):
        out, log_weights = self._resample(key, particles, log_weights, num_samples)
        chosen = self._take(log_weights, out.ancestors)
        return out._replace(log_weights=out.log_weights + (chosen - lax.stop_gradient(chosen)))


class Soft:
    """Soft resampling (Karkus, Hsu & Lee, "Particle filter networks", CoRL 2018).

    Ancestors are drawn from the mixture ``q = alpha w + (1 - alpha) / N`` and the
    new weights are the importance ratios ``w_a / q_a`` (normalised), through
    which gradients flow. ``alpha = 1`` is plain resampling (no gradient through
    the weights), ``alpha = 0`` keeps the weights and draws ancestors uniformly.
    """

    uniform_weights = False

    def __init__(self, alpha: float = 0.5, scheme="systematic"):
        alpha = float(alpha)
        if not 0.0 <= alpha <= 1.0:
            raise ValueError(f"soft resampling alpha must be in [0, 1], got {alpha}")
        self.alpha = alpha
        self.scheme = scheme
        self._index = _index_function(scheme)

    def resample(self, key, particles, log_weights, num_samples):
        particles, log_weights, num_samples = check_resample_arguments(
            key, particles, log_weights, num_samples
        )
        log_weights, _ = resampling_lib.sanitize_log_weights(log_weights)
        n = log_weights.shape[0]
        if self.alpha == 0.0:
            log_q = jnp.full_like(log_weights, -jnp.log(n))
        elif self.alpha == 1.0:
            log_q = log_weights
        else:
            log_q = jnp.logaddexp(
                jnp.log(self.alpha) + log_weights, jnp.log1p(-self.alpha) - jnp.log(n)
            )
        ancestors = self._index(key, lax.stop_gradient(log_q), num_samples).astype(jnp.int32)
        ratio = log_weights[ancestors] - log_q[ancestors]
        new_log_weights, _ = resampling_lib.normalize_log_weights(ratio)
        return Resampled(particles[ancestors], new_log_weights, ancestors)

    def __repr__(self):
        return f"Soft(alpha={self.alpha}, scheme={self.scheme!r})"


class GumbelSoftmax:
    """Gumbel-softmax relaxation of multinomial resampling (Jang et al. 2017).

    New particle ``j`` is ``sum_i s_ji x_i`` with the relaxed one-hot
    ``s_j = softmax((log w + g_j) / temperature)``, ``g_j`` i.i.d. Gumbel noise;
    the weights are uniform. As ``temperature -> 0`` this is multinomial
    resampling; larger temperatures mix particles (smoother, more biased).
    Memory and time are ``O(M N)``.
    """

    uniform_weights = True

    def __init__(self, temperature: float = 0.1, angle_dims=(2,)):
        temperature = float(temperature)
        if not temperature > 0.0:
            raise ValueError(f"Gumbel-softmax temperature must be > 0, got {temperature}")
        self.temperature = temperature
        self.angle_dims = check_angle_dims(angle_dims)

    def resample(self, key, particles, log_weights, num_samples):
        particles, log_weights, num_samples = check_resample_arguments(
            key, particles, log_weights, num_samples
        )
        n, dim = particles.shape
        if any(d >= dim for d in self.angle_dims):
            raise ValueError(f"angle_dims {self.angle_dims} out of range for {dim}-D particles")
        log_weights, _ = resampling_lib.sanitize_log_weights(log_weights)
        gumbel = jax.random.gumbel(key, (num_samples, n), log_weights.dtype)
        logits = (log_weights[None, :] + gumbel) / self.temperature
        mixing = jax.nn.softmax(logits, axis=1)
        new_particles = convex_combination(mixing, particles, self.angle_dims)
        ancestors = jnp.argmax(logits, axis=1).astype(jnp.int32)
        uniform = jnp.full((num_samples,), -jnp.log(num_samples), log_weights.dtype)
        return Resampled(new_particles, uniform, ancestors)

    def __repr__(self):
        return f"GumbelSoftmax(temperature={self.temperature}, angle_dims={self.angle_dims})"


def as_resampler(resampler, **options) -> ParticleResampler:
    """A :class:`ParticleResampler` from an object, a name or an index function.

    Names: the classical schemes (``"systematic"``, ``"multinomial"``,
    ``"stratified"``, ``"residual"``: :class:`Plain`), ``"stop_gradient"``,
    ``"soft"``, ``"gumbel"`` and ``"optimal_transport"`` (alias ``"ot"``);
    ``options`` go to the constructor (e.g. ``alpha=0.5``, ``epsilon=0.1``,
    ``scheme="multinomial"``).

    Raises:
        ValueError: unknown name or bad option (the message lists the known names).
    """
    if isinstance(resampler, ParticleResampler) and not isinstance(resampler, type):
        if options:
            raise ValueError("options are only accepted with a resampler name")
        return resampler
    if isinstance(resampler, str):
        name = resampler
        if name in resampling_lib.RESAMPLERS:
            return _construct(Plain, name, options)
        factories = {
            "stop_gradient": StopGradient,
            "soft": Soft,
            "gumbel": GumbelSoftmax,
        }
        if name in ("optimal_transport", "ot"):
            return _construct(OptimalTransport, name, options)
        if name in factories:
            return _construct(factories[name], name, options)
        known = sorted([*resampling_lib.RESAMPLERS, *factories, "optimal_transport", "ot"])
        raise ValueError(f"unknown resampler {name!r}; known resamplers: {', '.join(known)}")
    if callable(resampler):
        return Plain(resampler)
    raise ValueError(
        f"resampler must be a name, an index function or a resampler, got {resampler!r}"
    )


def _construct(factory, name, options):
    if factory is Plain:
        if options:
            raise ValueError(f"resampler {name!r} takes no options, got {sorted(options)}")
        return Plain(name)
    try:
        return factory(**options)
    except TypeError as error:
        raise ValueError(f"resampler {name!r}: {error}") from None
